//! A robot calibration session: the scene it happened in, the views it
//! produced, and the whole solve from views to result files.
//!
//! * [`Scene`]: the `[scene]` section of a pipeline.toml (and of a
//!   simulated recording's metadata): the rig's pose in the map, its lift
//!   axis and board, the nominal mount the paper assumes, and measurement
//!   noise. Parsed strictly.
//! * [`SessionAssembler`]: a step function over the pipeline's messages
//!   (sequencer commands, localization and odometry poses, lift states,
//!   corners per camera) that groups views into stations (a stop of the
//!   robot) and waypoints, as the extrinsics need them. Time comes only from
//!   the messages.
//! * [`solve`]: intrinsics per camera (one joint solve over all views),
//!   camera-to-camera (stereo, jointly with the intrinsics) and
//!   camera-to-base by the paper's method, SE(3) and fused; every method
//!   that cannot run says why instead of failing the whole result.
//!
//! The solver node and `rigcal solve-session` both call [`solve`], so a
//! replayed pipeline and the offline command give the same numbers.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use rigcal_math::calibrate::{calibrate, CalibrationOptions, ViewObservation};
use rigcal_math::extrinsics::{self, ExtrinsicView, JointKind, Method, NoiseModel, Planar, Rig};
use rigcal_math::stereo::stereo_calibrate;
use rigcal_math::{Board, Camera};
use rigcal_report::calibration::CalibrationFile;
use rigcal_report::extrinsics::{ExtrinsicEntry, SkippedMethod};
use serde::{Deserialize, Serialize};

pub use rigcal_pipeline::scene::{NoiseConfig, PoseConfig, RigConfig, SceneConfig};

/// The isometry of a configured pose (`R = Rz(yaw) Ry(pitch) Rx(roll)`).
pub fn pose_isometry(p: &PoseConfig) -> Isometry3<f64> {
    let [r, pitch, y] = p.rpy_deg;
    Isometry3::from_parts(
        Translation3::new(p.xyz_m[0], p.xyz_m[1], p.xyz_m[2]),
        UnitQuaternion::from_euler_angles(r.to_radians(), pitch.to_radians(), y.to_radians()),
    )
}

/// The configured form of an isometry (inverse of [`pose_isometry`]).
pub fn pose_config(t: &Isometry3<f64>) -> PoseConfig {
    let (r, p, y) = t.rotation.euler_angles();
    let v = t.translation.vector;
    PoseConfig {
        xyz_m: [v.x, v.y, v.z],
        rpy_deg: [r.to_degrees(), p.to_degrees(), y.to_degrees()],
    }
}

/// A validated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub rig: Rig,
    pub nominal_rotation: Option<UnitQuaternion<f64>>,
    pub noise: NoiseModel,
    pub board: Board,
}

/// Why a scene is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    #[error("[scene]: {0}")]
    Parse(String),
    #[error("[scene]: {0}")]
    Invalid(String),
}

/// A document holding a `[scene]` table; other tables (the rest of a
/// pipeline.toml) are left to their own parser.
#[derive(Deserialize)]
struct SceneDocument {
    scene: SceneConfig,
}

impl Scene {
    /// Parse the `[scene]` table of a TOML document (a scene file or a whole
    /// pipeline.toml; the scene itself is parsed strictly).
    pub fn from_toml(text: &str) -> Result<Self, SceneError> {
        let doc: SceneDocument =
            toml::from_str(text).map_err(|e| SceneError::Parse(e.to_string()))?;
        Self::from_config(&doc.scene)
    }

    /// Builds the scene of a `[scene]` config, checked with
    /// [`SceneConfig::validate`].
    pub fn from_config(c: &SceneConfig) -> Result<Self, SceneError> {
        c.validate().map_err(SceneError::Invalid)?;
        let lift_axis = Unit::new_normalize(Vector3::from(c.rig.lift_axis));
        let [lo, hi] = c.rig.height_range_m;
        let n = &c.noise;
        let b = c.board_or_default();
        let board = Board::new(b.cols as usize, b.rows as usize, b.square_m)
            .map_err(|e| SceneError::Invalid(format!("board: {e}")))?;
        Ok(Self {
            rig: Rig {
                map_from_rig: pose_isometry(&c.rig.map_from_rig),
                lift_axis,
                rig_from_board_at_zero: pose_isometry(&c.rig.rig_from_board_at_zero),
                height_range_m: (lo, hi),
            },
            nominal_rotation: c.nominal_mount.map(|p| pose_isometry(&p).rotation),
            noise: NoiseModel {
                corner_px: n.corner_px,
                loc_xy_m: n.loc_xy_m,
                loc_yaw_rad: n.loc_yaw_deg.to_radians(),
                odom_xy_m: n.odom_xy_m,
                odom_yaw_rad: n.odom_yaw_deg.to_radians(),
                lift_m: n.lift_m,
            },
            board,
        })
    }

    /// The scene as the TOML `[scene]` section (what [`Scene::from_toml`] reads).
    pub fn to_toml(&self) -> String {
        let pose = |name: &str, t: &Isometry3<f64>| {
            let p = pose_config(t);
            format!(
                "{name} = {{ xyz_m = {:?}, rpy_deg = {:?} }}\n",
                p.xyz_m, p.rpy_deg
            )
        };
        let mut s = String::from("[scene]\n");
        if let Some(r) = self.nominal_rotation {
            s += &pose(
                "nominal_mount",
                &Isometry3::from_parts(Translation3::identity(), r),
            );
        }
        s += &format!(
            "board = {{ cols = {}, rows = {}, square_m = {} }}\n",
            self.board.cols(),
            self.board.rows(),
            self.board.square_m()
        );
        s += "\n[scene.rig]\n";
        s += &pose("map_from_rig", &self.rig.map_from_rig);
        let a = self.rig.lift_axis;
        s += &format!("lift_axis = [{:?}, {:?}, {:?}]\n", a.x, a.y, a.z);
        s += &pose("rig_from_board_at_zero", &self.rig.rig_from_board_at_zero);
        s += &format!(
            "height_range_m = [{:?}, {:?}]\n",
            self.rig.height_range_m.0, self.rig.height_range_m.1
        );
        let n = &self.noise;
        s += &format!(
            "\n[scene.noise]\ncorner_px = {:?}\nloc_xy_m = {:?}\nloc_yaw_deg = {:?}\nodom_xy_m = {:?}\nodom_yaw_deg = {:?}\nlift_m = {:?}\n",
            n.corner_px,
            n.loc_xy_m,
            n.loc_yaw_rad.to_degrees(),
            n.odom_xy_m,
            n.odom_yaw_rad.to_degrees(),
            n.lift_m
        );
        s
    }
}

/// A message of the session, as the assembler needs it. Owned and
/// serializable, so the solver node can journal exactly what it will solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case", deny_unknown_fields)]
pub enum Event {
    /// The robot was sent to a waypoint: a new station begins.
    GoToWaypoint { waypoint: u32 },
    /// A localization (map) pose of the base: x, y (m), yaw (rad).
    Localization { x: f64, y: f64, yaw: f64 },
    /// A wheel-odometry pose of the base.
    Odometry { x: f64, y: f64, yaw: f64 },
    /// The lift reports its height.
    Lift { height_m: f64 },
    /// Corners of one camera's frame (row-major, `None` = not seen).
    Corners {
        camera: String,
        frame_seq: u64,
        image_size: [u32; 2],
        corners: Vec<Option<[f64; 2]>>,
    },
    /// Why a message of the session could not be used (goes into the
    /// result's notes, in stamp order).
    Note { text: String },
    /// The registered depth (camera z, m) at each corner of frame
    /// `frame_seq` of `camera`; paired by frame, whatever its stamp.
    CornerDepth {
        camera: String,
        frame_seq: u64,
        depth_m: Vec<Option<f64>>,
    },
}

impl Event {
    pub fn localization(p: Planar) -> Self {
        Self::Localization {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        }
    }

    pub fn odometry(p: Planar) -> Self {
        Self::Odometry {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        }
    }

    pub fn corners(
        camera: &str,
        frame_seq: u64,
        image_size: [u32; 2],
        corners: &[Option<Vector2<f64>>],
    ) -> Self {
        Self::Corners {
            camera: camera.to_string(),
            frame_seq,
            image_size,
            corners: corners.iter().map(|c| c.map(|v| [v.x, v.y])).collect(),
        }
    }

    /// Order among events with the same stamp: what a view depends on
    /// (waypoint, poses, lift) comes before the view.
    fn rank(&self) -> u8 {
        match self {
            Self::GoToWaypoint { .. } => 0,
            Self::Localization { .. } | Self::Odometry { .. } => 1,
            Self::Lift { .. } => 2,
            Self::Corners { .. } => 3,
            Self::CornerDepth { .. } => 4,
            Self::Note { .. } => 5,
        }
    }
}

/// Depth at each corner from a registered Depth16 image (little-endian
/// millimetres of camera z, 0 = no return), nearest pixel. Corners outside
/// the image or without a return get `None`; an image whose buffer does not
/// hold `width x height` samples gives `None` everywhere.
pub fn sample_depth16(
    pixels: &[u8],
    width: u32,
    height: u32,
    corners: &[Option<[f64; 2]>],
) -> Vec<Option<f64>> {
    let (w, h) = (width as usize, height as usize);
    let whole = w.checked_mul(h).and_then(|n| n.checked_mul(2)) == Some(pixels.len());
    corners
        .iter()
        .map(|c| {
            let [x, y] = (*c)?;
            if !whole || !(x.is_finite() && y.is_finite()) {
                return None;
            }
            let (u, v) = (x.round(), y.round());
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                return None;
            }
            let i = 2 * (v as usize * w + u as usize);
            let mm = u16::from_le_bytes([pixels[i], pixels[i + 1]]);
            (mm > 0).then_some(mm as f64 * 1e-3)
        })
        .collect()
}

/// Registered depth frames waiting for their corners, at most.
pub const MAX_PENDING_DEPTH: usize = 8;
/// Reference-camera frames whose corners wait for their depth, at most (a
/// session without depth must not grow by every frame).
pub const MAX_PENDING_CORNERS: usize = 64;

/// Pairs registered depth frames with the reference camera's corners of the
/// same frame (by sequence number), whichever arrives first, and gives the
/// [`Event::CornerDepth`] of the pair. Depth frames waiting for corners are
/// held, at most [`MAX_PENDING_DEPTH`] (the oldest is dropped: a frame whose
/// board was never found has no corners to come), and corners waiting for
/// depth at most [`MAX_PENDING_CORNERS`]. `T` is what the caller
/// wants back with a pair (the depth frame's id and stamp, say).
#[derive(Debug, Clone)]
pub struct DepthPairing<T> {
    camera: Option<String>,
    corners: BTreeMap<u64, Vec<Option<[f64; 2]>>>,
    pending: BTreeMap<u64, (T, u32, u32, Vec<u8>)>,
}

impl<T> DepthPairing<T> {
    /// `camera`: the reference camera the depth is registered to; `None`
    /// adopts the first camera whose corners arrive.
    pub fn new(camera: Option<String>) -> Self {
        Self {
            camera,
            corners: BTreeMap::new(),
            pending: BTreeMap::new(),
        }
    }

    pub fn camera(&self) -> Option<&str> {
        self.camera.as_deref()
    }

    /// Corners of `camera`'s frame `seq`; the pair's event when this
    /// frame's depth came first.
    pub fn corners(
        &mut self,
        camera: &str,
        seq: u64,
        corners: &[Option<[f64; 2]>],
    ) -> Option<(T, Event)> {
        if self.camera.get_or_insert_with(|| camera.to_string()) != camera {
            return None;
        }
        match self.pending.remove(&seq) {
            Some((tag, w, h, pixels)) => Some((tag, self.event(seq, &pixels, w, h, corners))),
            None => {
                self.corners.insert(seq, corners.to_vec());
                while self.corners.len() > MAX_PENDING_CORNERS {
                    self.corners.pop_first();
                }
                None
            }
        }
    }

    /// A Depth16 frame of frame `seq`: the pair's event when its corners
    /// are here, otherwise held.
    pub fn depth(
        &mut self,
        tag: T,
        seq: u64,
        width: u32,
        height: u32,
        pixels: &[u8],
    ) -> Option<(T, Event)> {
        if let Some(corners) = self.corners.remove(&seq) {
            return Some((tag, self.event(seq, pixels, width, height, &corners)));
        }
        self.pending
            .insert(seq, (tag, width, height, pixels.to_vec()));
        while self.pending.len() > MAX_PENDING_DEPTH {
            self.pending.pop_first();
        }
        None
    }

    fn event(
        &self,
        seq: u64,
        pixels: &[u8],
        width: u32,
        height: u32,
        corners: &[Option<[f64; 2]>],
    ) -> Event {
        Event::CornerDepth {
            camera: self.camera.clone().unwrap_or_default(),
            frame_seq: seq,
            depth_m: sample_depth16(pixels, width, height, corners),
        }
    }
}

/// The views of one camera.
#[derive(Debug, Clone, Default)]
pub struct CameraViews {
    pub image_size: [u32; 2],
    /// Every view with a board, in stamp order (intrinsics and
    /// camera-to-camera use them all), with its frame sequence number.
    pub all: Vec<(u64, ViewObservation)>,
    /// The views taken with a waypoint, localization and lift height known
    /// (the camera-to-base methods use them).
    pub views: Vec<ExtrinsicView>,
    /// Frame sequence number of each of `views`.
    pub frame_seq: Vec<u64>,
}

/// Groups stamped messages into views. See the crate docs.
///
/// Messages may arrive in any order (a detector adds latency to corners
/// that poses do not have): [`SessionAssembler::push`] only stores them, and
/// [`SessionAssembler::assemble`] replays them sorted by stamp (ties: what a
/// view depends on first, then arrival order). A view belongs to the last
/// waypoint command, localization pose and lift height stamped at or before
/// it.
#[derive(Debug, Clone, Default)]
pub struct SessionAssembler {
    events: Vec<(u64, Event)>,
    /// Why messages could not be used (for the result's notes).
    pub notes: Vec<String>,
}

/// What [`SessionAssembler::assemble`] made of the messages.
#[derive(Debug, Clone, Default)]
pub struct Assembled {
    pub cameras: BTreeMap<String, CameraViews>,
    pub notes: Vec<String>,
    /// Per camera: views without a waypoint, localization or lift height
    /// before them (fine at a desk; a gap in a robot session).
    pub without_context: BTreeMap<String, usize>,
}

impl SessionAssembler {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, stamp_ns: u64, event: Event) {
        self.events.push((stamp_ns, event));
    }

    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    pub fn assemble(&self) -> Assembled {
        let mut order: Vec<usize> = (0..self.events.len()).collect();
        order.sort_by_key(|&i| (self.events[i].0, self.events[i].1.rank(), i));
        let mut depth: BTreeMap<(&str, u64), &Vec<Option<f64>>> = BTreeMap::new();
        for (_, e) in &self.events {
            if let Event::CornerDepth {
                camera,
                frame_seq,
                depth_m,
            } = e
            {
                depth.insert((camera.as_str(), *frame_seq), depth_m);
            }
        }
        let mut out = Assembled {
            cameras: BTreeMap::new(),
            notes: self.notes.clone(),
            without_context: BTreeMap::new(),
        };
        let mut station: Option<usize> = None;
        let mut waypoint = 0usize;
        let mut localization: Option<Planar> = None;
        let mut odometry: Option<Planar> = None;
        let mut height_m: Option<f64> = None;

        for i in order {
            match &self.events[i].1 {
                Event::GoToWaypoint { waypoint: w } => {
                    station = Some(station.map_or(0, |s| s + 1));
                    waypoint = *w as usize;
                    localization = None;
                    odometry = None;
                }
                Event::Localization { x, y, yaw } => localization = Some(Planar::new(*x, *y, *yaw)),
                Event::Odometry { x, y, yaw } => odometry = Some(Planar::new(*x, *y, *yaw)),
                Event::Lift { height_m: h } => height_m = Some(*h),
                Event::Corners {
                    camera,
                    frame_seq,
                    image_size,
                    corners,
                } => {
                    let corners: Vec<Option<Vector2<f64>>> = corners
                        .iter()
                        .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
                        .collect();
                    let name = format!("{camera}-{frame_seq:04}");
                    let entry = out.cameras.entry(camera.clone()).or_default();
                    entry.image_size = *image_size;
                    entry.all.push((
                        *frame_seq,
                        ViewObservation {
                            name: name.clone(),
                            corners: corners.clone(),
                        },
                    ));
                    let (Some(station), Some(loc), Some(h)) = (station, localization, height_m)
                    else {
                        *out.without_context.entry(camera.clone()).or_default() += 1;
                        continue;
                    };
                    entry.views.push(ExtrinsicView {
                        name,
                        station,
                        waypoint,
                        map_from_base: loc,
                        odom_from_base: odometry,
                        lift_height_m: h,
                        corners,
                        corner_depth_m: depth
                            .get(&(camera.as_str(), *frame_seq))
                            .map(|d| d.to_vec()),
                    });
                    entry.frame_seq.push(*frame_seq);
                }
                Event::CornerDepth { .. } => {}
                Event::Note { text } => out.notes.push(text.clone()),
            }
        }
        out
    }
}

/// Everything a session solve produced.
#[derive(Debug, Clone)]
pub struct SessionResult {
    /// One calibration.json per camera (with its extrinsics entries).
    pub files: BTreeMap<String, CalibrationFile>,
    /// All extrinsics, for the per-run summary.
    pub extrinsics: Vec<ExtrinsicEntry>,
    pub skipped: Vec<SkippedMethod>,
    pub notes: Vec<String>,
    /// Cameras whose intrinsics failed, and why (they have no file).
    pub failed: BTreeMap<String, String>,
}

impl SessionResult {
    /// The run's summary document (`summary.json`): every extrinsic, every
    /// method that could not run and why, and the notes.
    pub fn summary_json(&self) -> String {
        let summary = serde_json::json!({
            "extrinsics": self.extrinsics,
            "extrinsics_skipped": self.skipped,
            "notes": self.notes,
        });
        serde_json::to_string_pretty(&summary).expect("a summary always serializes") + "\n"
    }
}

fn frame_name(camera: &str) -> String {
    format!("camera_{camera}")
}

/// The whole solve. `reference` is the camera whose base extrinsic is
/// estimated directly (the first camera if `None`). Without a scene (a desk
/// calibration, the bundled stereo pairs) the camera-to-base methods are
/// listed as skipped and the intrinsics and camera-to-camera still run.
pub fn solve(
    board: &Board,
    scene: Option<&Scene>,
    assembler: &SessionAssembler,
    options: &CalibrationOptions,
    reference: Option<&str>,
) -> SessionResult {
    let assembled = assembler.assemble();
    let mut files = BTreeMap::new();
    let mut extrinsics_all = Vec::new();
    let mut skipped = Vec::new();
    let mut notes = assembled.notes.clone();
    let mut failed = BTreeMap::new();
    if scene.is_some() {
        for (camera, n) in &assembled.without_context {
            notes.push(format!(
                "camera {camera}: {n} view(s) had no waypoint, localization or lift height before them; used for the intrinsics only"
            ));
        }
    }
    let mut cameras: BTreeMap<String, Camera> = BTreeMap::new();
    for (id, cv) in &assembled.cameras {
        let views: Vec<ViewObservation> = cv.all.iter().map(|(_, v)| v.clone()).collect();
        match calibrate(board, cv.image_size, &views, options) {
            Ok(cal) => {
                let names: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
                let mut f = CalibrationFile::new(&cal, &names, options);
                f.camera = Some(id.clone());
                cameras.insert(id.clone(), cal.camera);
                files.insert(id.clone(), f);
            }
            Err(e) => {
                let why = format!("camera {id}: intrinsics failed: {e}");
                notes.push(why.clone());
                failed.insert(id.clone(), why);
                for m in [Method::Paper, Method::Se3, Method::Fused, Method::Stereo] {
                    skipped.push(SkippedMethod::new(
                        m,
                        &frame_name(id),
                        format!("no intrinsics: {e}"),
                    ));
                }
            }
        }
    }
    let Some(reference) = reference
        .map(str::to_string)
        .or_else(|| cameras.keys().next().cloned())
    else {
        return SessionResult {
            files,
            extrinsics: extrinsics_all,
            skipped,
            notes,
            failed,
        };
    };
    let mut per_camera: BTreeMap<String, Vec<ExtrinsicEntry>> = BTreeMap::new();
    let child = frame_name(&reference);
    if scene.is_none() && cameras.contains_key(&reference) {
        for m in [Method::Paper, Method::Se3, Method::Fused] {
            skipped.push(SkippedMethod::new(
                m,
                &child,
                "no [scene] (rig geometry) configured",
            ));
        }
    }
    if let (Some(scene), Some(camera), Some(cv)) = (
        scene,
        cameras.get(&reference),
        assembled.cameras.get(&reference),
    ) {
        match scene.nominal_rotation {
            Some(nominal) => {
                match extrinsics::paper(camera, board, &scene.rig, &cv.views, &nominal, 1.0) {
                    Ok(e) => per_camera
                        .entry(reference.clone())
                        .or_default()
                        .push(ExtrinsicEntry::new(&e, "base", &child)),
                    Err(e) => {
                        skipped.push(SkippedMethod::new(Method::Paper, &child, e.to_string()))
                    }
                }
            }
            None => skipped.push(SkippedMethod::new(
                Method::Paper,
                &child,
                "no [scene] nominal_mount configured",
            )),
        }
        for (kind, method) in [
            (JointKind::Se3, Method::Se3),
            (JointKind::Fused, Method::Fused),
        ] {
            match extrinsics::joint(kind, camera, board, &scene.rig, &cv.views, &scene.noise) {
                Ok(e) => per_camera
                    .entry(reference.clone())
                    .or_default()
                    .push(ExtrinsicEntry::new(&e, "base", &child)),
                Err(e) => skipped.push(SkippedMethod::new(method, &child, e.to_string())),
            }
        }
        // Hand-eye from odometry: on planar motion the height is unobservable
        // (said as such); with the height the rig geometry gives (se3's z)
        // it recovers the rest.
        match extrinsics::hand_eye_from_odometry(camera, board, &cv.views, None) {
            Ok(e) => per_camera
                .entry(reference.clone())
                .or_default()
                .push(ExtrinsicEntry::new(&e, "base", &child)),
            Err(e) => {
                let height = per_camera
                    .get(&reference)
                    .and_then(|v| v.iter().find(|x| x.method == "se3"))
                    .map(|x| x.matrix[2][3]);
                let with_prior = height
                    .map(|h| extrinsics::hand_eye_from_odometry(camera, board, &cv.views, Some(h)));
                match with_prior {
                    Some(Ok(mut he)) => {
                        he.notes.insert(0, format!("without a height prior: {e}"));
                        per_camera
                            .entry(reference.clone())
                            .or_default()
                            .push(ExtrinsicEntry::new(&he, "base", &child));
                    }
                    Some(Err(e2)) => skipped.push(SkippedMethod::new(
                        Method::HandEye,
                        &child,
                        format!("{e}; with the rig's height as a prior: {e2}"),
                    )),
                    None => {
                        skipped.push(SkippedMethod::new(Method::HandEye, &child, e.to_string()))
                    }
                }
            }
        }
    }
    // Camera-to-camera: every other camera against the reference, frames
    // paired by sequence number.
    if let Some(ref_views) = assembled.cameras.get(&reference) {
        for (id, cv) in &assembled.cameras {
            if *id == reference {
                continue;
            }
            let child = frame_name(id);
            let mut a = Vec::new();
            let mut b = Vec::new();
            for (seq, view) in &ref_views.all {
                if let Some((_, other)) = cv.all.iter().find(|(s, _)| s == seq) {
                    a.push(view.clone());
                    b.push(other.clone());
                }
            }
            match stereo_calibrate(
                board,
                [ref_views.image_size, cv.image_size],
                [&a, &b],
                options,
            ) {
                Ok(s) => {
                    let entry = ExtrinsicEntry::new(&s.extrinsic, &frame_name(&reference), &child);
                    per_camera.entry(id.clone()).or_default().push(entry);
                }
                Err(e) => skipped.push(SkippedMethod::new(Method::Stereo, &child, e.to_string())),
            }
        }
    }
    for (id, entries) in per_camera {
        extrinsics_all.extend(entries.iter().cloned());
        if let Some(f) = files.get_mut(&id) {
            f.extrinsics = entries;
        }
    }
    for f in files.values_mut() {
        let child = frame_name(f.camera.as_deref().unwrap_or(""));
        f.extrinsics_skipped = skipped
            .iter()
            .filter(|s| s.child == child)
            .cloned()
            .collect();
    }
    SessionResult {
        files,
        extrinsics: extrinsics_all,
        skipped,
        notes,
        failed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = r#"
[scene]
nominal_mount = { xyz_m = [0, 0, 0], rpy_deg = [-90, 0, -90] }

[scene.rig]
map_from_rig = { xyz_m = [2.0, 0.0, 0.0] }
lift_axis = [0, 0, 1]
rig_from_board_at_zero = { xyz_m = [0.0, 0.12, 0.8], rpy_deg = [-90, 0, -90] }
height_range_m = [0.0, 0.3]
"#;

    #[test]
    fn configured_noise_defaults_are_the_solve_defaults() {
        let c = NoiseConfig::default();
        let n = NoiseModel::default();
        assert_eq!(
            NoiseModel {
                corner_px: c.corner_px,
                loc_xy_m: c.loc_xy_m,
                loc_yaw_rad: c.loc_yaw_deg.to_radians(),
                odom_xy_m: c.odom_xy_m,
                odom_yaw_rad: c.odom_yaw_deg.to_radians(),
                lift_m: c.lift_m,
            },
            n
        );
    }

    #[test]
    fn scenes_parse_strictly_and_round_trip() {
        let s = Scene::from_toml(SCENE).unwrap();
        let nominal = rigcal_math::synth::nominal_mount_rotation();
        assert!(s.nominal_rotation.unwrap().angle_to(&nominal) < 1e-12);
        let back = Scene::from_toml(&s.to_toml()).unwrap();
        assert!(back.rig.map_from_rig.translation.vector == s.rig.map_from_rig.translation.vector);
        assert!(
            back.rig
                .rig_from_board_at_zero
                .rotation
                .angle_to(&s.rig.rig_from_board_at_zero.rotation)
                < 1e-12
        );
        let err = Scene::from_toml(&SCENE.replace("lift_axis", "lift_axes")).unwrap_err();
        assert!(err.to_string().contains("lift_axes"), "{err}");
        let err = Scene::from_toml(&SCENE.replace("[0.0, 0.3]", "[0.3, 0.0]")).unwrap_err();
        assert!(err.to_string().contains("height_range_m"), "{err}");
    }

    #[test]
    fn a_simulated_session_solves_end_to_end() {
        let spec = rigcal_math::synth::SessionSpec::paper_like();
        let board = Board::new(9, 6, 0.03).unwrap();
        let s = rigcal_math::synth::session(&mut rigcal_math::synth::rng(3), &spec, &board);
        let scene = Scene {
            rig: spec.rig,
            nominal_rotation: Some(rigcal_math::synth::nominal_mount_rotation()),
            noise: spec.noise,
            board,
        };
        let mut asm = SessionAssembler::new();
        let mut last_station = usize::MAX;
        // Pushed in reverse: the assembler orders by stamp, not arrival.
        let mut events = Vec::new();
        for (i, v) in s.views.iter().enumerate() {
            let t = 1000 * i as u64;
            if v.station != last_station {
                last_station = v.station;
                events.push((
                    t,
                    Event::GoToWaypoint {
                        waypoint: v.waypoint as u32,
                    },
                ));
                events.push((t, Event::localization(v.map_from_base)));
            }
            events.push((
                t + 1,
                Event::Lift {
                    height_m: v.lift_height_m,
                },
            ));
            events.push((
                t + 2,
                Event::corners("rgb", i as u64, spec.image_size, &v.corners),
            ));
        }
        for (t, e) in events.into_iter().rev() {
            asm.push(t, e);
        }
        let r = solve(
            &scene.board,
            Some(&scene),
            &asm,
            &CalibrationOptions::default(),
            None,
        );
        let f = &r.files["rgb"];
        let methods: Vec<&str> = f.extrinsics.iter().map(|e| e.method.as_str()).collect();
        assert_eq!(methods, ["paper", "se3", "fused"]);
        let se3 = f.extrinsics[1].isometry();
        let (dt, _) = extrinsics::transform_error(&se3, &spec.base_from_camera);
        assert!(dt.norm() < 0.03, "{dt}");
    }

    #[test]
    fn depth_pairs_with_its_frame_whichever_comes_first_and_waits_bounded() {
        let pixels: Vec<u8> = (0..4 * 3).flat_map(|_| 1500u16.to_le_bytes()).collect();
        let corners = [Some([1.0, 1.0]), None];
        let depth_of = |e: &Event| match e {
            Event::CornerDepth {
                camera,
                frame_seq,
                depth_m,
            } => (camera.clone(), *frame_seq, depth_m.clone()),
            other => panic!("{other:?}"),
        };
        let mut p: DepthPairing<&str> = DepthPairing::new(None);
        // Depth first: held until the first camera's corners of its frame.
        assert!(p.depth("d7", 7, 4, 3, &pixels).is_none());
        let (tag, e) = p.corners("rgb", 7, &corners).unwrap();
        assert_eq!(tag, "d7");
        assert_eq!(depth_of(&e), ("rgb".into(), 7, vec![Some(1.5), None]));
        // Corners first; another camera's corners never pair.
        assert!(p.corners("ir", 8, &corners).is_none());
        assert!(p.corners("rgb", 8, &corners).is_none());
        assert_eq!(depth_of(&p.depth("d8", 8, 4, 3, &pixels).unwrap().1).1, 8);
        // Depth whose corners never come is dropped beyond the bound.
        for seq in 100..100 + MAX_PENDING_DEPTH as u64 + 1 {
            assert!(p.depth("x", seq, 4, 3, &pixels).is_none());
        }
        assert!(
            p.corners("rgb", 100, &corners).is_none(),
            "the oldest was dropped"
        );
        assert!(p.corners("rgb", 101, &corners).is_some());
    }
}

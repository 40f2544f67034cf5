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
use serde::Deserialize;

/// A pose in a config file: translation (m) and rotation
/// `R = Rz(yaw) Ry(pitch) Rx(roll)` (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    pub xyz_m: [f64; 3],
    #[serde(default)]
    pub rpy_deg: [f64; 3],
}

impl PoseConfig {
    pub fn isometry(&self) -> Isometry3<f64> {
        let [r, p, y] = self.rpy_deg;
        Isometry3::from_parts(
            Translation3::new(self.xyz_m[0], self.xyz_m[1], self.xyz_m[2]),
            UnitQuaternion::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians()),
        )
    }

    pub fn from_isometry(t: &Isometry3<f64>) -> Self {
        let (r, p, y) = t.rotation.euler_angles();
        let v = t.translation.vector;
        Self {
            xyz_m: [v.x, v.y, v.z],
            rpy_deg: [r.to_degrees(), p.to_degrees(), y.to_degrees()],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub map_from_rig: PoseConfig,
    pub lift_axis: [f64; 3],
    pub rig_from_board_at_zero: PoseConfig,
    pub height_range_m: [f64; 2],
}

/// Measurement noise (1 sigma) as configured.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    pub corner_px: f64,
    pub loc_xy_m: f64,
    pub loc_yaw_deg: f64,
    pub odom_xy_m: f64,
    pub odom_yaw_deg: f64,
    pub lift_m: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        let n = NoiseModel::default();
        Self {
            corner_px: n.corner_px,
            loc_xy_m: n.loc_xy_m,
            loc_yaw_deg: n.loc_yaw_rad.to_degrees(),
            odom_xy_m: n.odom_xy_m,
            odom_yaw_deg: n.odom_yaw_rad.to_degrees(),
            lift_m: n.lift_m,
        }
    }
}

/// The `[scene]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    pub rig: RigConfig,
    /// The mount rotation the paper's method assumes (its eq. 19), as a pose
    /// whose translation is ignored.
    #[serde(default)]
    pub nominal_mount: Option<PoseConfig>,
    #[serde(default)]
    pub noise: NoiseConfig,
    /// The board on the rig (default: the paper's 9x6, 30 mm).
    #[serde(default)]
    pub board: Option<BoardConfig>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardConfig {
    pub cols: usize,
    pub rows: usize,
    pub square_m: f64,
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneDocument {
    scene: SceneConfig,
}

impl Scene {
    /// Parse a TOML document that holds a `[scene]` table (and nothing else).
    pub fn from_toml(text: &str) -> Result<Self, SceneError> {
        let doc: SceneDocument =
            toml::from_str(text).map_err(|e| SceneError::Parse(e.to_string()))?;
        Self::from_config(&doc.scene)
    }

    pub fn from_config(c: &SceneConfig) -> Result<Self, SceneError> {
        let bad = |m: String| SceneError::Invalid(m);
        let axis = Vector3::from(c.rig.lift_axis);
        let lift_axis = Unit::try_new(axis, 1e-9)
            .ok_or_else(|| bad("rig.lift_axis must not be zero".into()))?;
        let [lo, hi] = c.rig.height_range_m;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(bad(format!(
                "rig.height_range_m [{lo}, {hi}] is not a range"
            )));
        }
        let n = &c.noise;
        for (name, v) in [
            ("noise.corner_px", n.corner_px),
            ("noise.loc_xy_m", n.loc_xy_m),
            ("noise.loc_yaw_deg", n.loc_yaw_deg),
            ("noise.odom_xy_m", n.odom_xy_m),
            ("noise.odom_yaw_deg", n.odom_yaw_deg),
            ("noise.lift_m", n.lift_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!(
                    "{name} must be a non-negative number, got {v}"
                )));
            }
        }
        let board = match &c.board {
            Some(b) => {
                Board::new(b.cols, b.rows, b.square_m).map_err(|e| bad(format!("board: {e}")))?
            }
            None => Board::new(9, 6, 0.03).expect("the paper's board"),
        };
        Ok(Self {
            rig: Rig {
                map_from_rig: c.rig.map_from_rig.isometry(),
                lift_axis,
                rig_from_board_at_zero: c.rig.rig_from_board_at_zero.isometry(),
                height_range_m: (lo, hi),
            },
            nominal_rotation: c.nominal_mount.map(|p| p.isometry().rotation),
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
            let p = PoseConfig::from_isometry(t);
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

/// The sequencer's view of the procedure, as the assembler needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event<'a> {
    /// The robot was sent to a waypoint: a new station begins.
    GoToWaypoint { waypoint: u32 },
    /// A localization (map) pose of the base.
    Localization { pose: Planar },
    /// A wheel-odometry pose of the base.
    Odometry { pose: Planar },
    /// The lift reports its height.
    Lift { height_m: f64 },
    /// Corners of one camera's frame (row-major, `None` = not seen).
    Corners {
        camera: &'a str,
        frame_seq: u64,
        image_size: [u32; 2],
        corners: &'a [Option<Vector2<f64>>],
    },
    /// A registered depth value per corner of the last frame of `camera`.
    CornerDepth {
        camera: &'a str,
        frame_seq: u64,
        depth_m: &'a [Option<f64>],
    },
}

/// The views of one camera.
#[derive(Debug, Clone, Default)]
pub struct CameraViews {
    pub image_size: [u32; 2],
    pub views: Vec<ExtrinsicView>,
    /// Frame sequence number of each view (pairs cameras by frame).
    pub frame_seq: Vec<u64>,
}

/// Groups messages into views. See the crate docs.
#[derive(Debug, Clone, Default)]
pub struct SessionAssembler {
    station: Option<usize>,
    waypoint: usize,
    localization: Option<Planar>,
    odometry: Option<Planar>,
    height_m: Option<f64>,
    pub cameras: BTreeMap<String, CameraViews>,
    /// Why messages could not be used (for the result's notes).
    pub notes: Vec<String>,
}

impl SessionAssembler {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, event: Event<'_>) {
        match event {
            Event::GoToWaypoint { waypoint } => {
                self.station = Some(self.station.map_or(0, |s| s + 1));
                self.waypoint = waypoint as usize;
                self.localization = None;
                self.odometry = None;
            }
            Event::Localization { pose } => self.localization = Some(pose),
            Event::Odometry { pose } => self.odometry = Some(pose),
            Event::Lift { height_m } => self.height_m = Some(height_m),
            Event::Corners {
                camera,
                frame_seq,
                image_size,
                corners,
            } => {
                let (Some(station), Some(loc), Some(h)) =
                    (self.station, self.localization, self.height_m)
                else {
                    self.notes.push(format!(
                        "{camera} frame {frame_seq}: no waypoint, localization or lift height before it; not used for the extrinsics"
                    ));
                    return;
                };
                let entry = self.cameras.entry(camera.to_string()).or_default();
                entry.image_size = image_size;
                entry.views.push(ExtrinsicView {
                    name: format!("{camera}#{frame_seq}"),
                    station,
                    waypoint: self.waypoint,
                    map_from_base: loc,
                    odom_from_base: self.odometry,
                    lift_height_m: h,
                    corners: corners.to_vec(),
                    corner_depth_m: None,
                });
                entry.frame_seq.push(frame_seq);
            }
            Event::CornerDepth {
                camera,
                frame_seq,
                depth_m,
            } => {
                if let Some(c) = self.cameras.get_mut(camera) {
                    if c.frame_seq.last() == Some(&frame_seq) {
                        if let Some(v) = c.views.last_mut() {
                            v.corner_depth_m = Some(depth_m.to_vec());
                        }
                    }
                }
            }
        }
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
    let mut files = BTreeMap::new();
    let mut extrinsics_all = Vec::new();
    let mut skipped = Vec::new();
    let mut notes = assembler.notes.clone();
    let mut cameras: BTreeMap<String, Camera> = BTreeMap::new();
    for (id, cv) in &assembler.cameras {
        let views: Vec<ViewObservation> = cv.views.iter().map(ExtrinsicView::observation).collect();
        match calibrate(board, cv.image_size, &views, options) {
            Ok(cal) => {
                let names: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
                let mut f = CalibrationFile::new(&cal, &names, options);
                f.camera = Some(id.clone());
                cameras.insert(id.clone(), cal.camera);
                files.insert(id.clone(), f);
            }
            Err(e) => {
                notes.push(format!("camera {id}: intrinsics failed: {e}"));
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
        assembler.cameras.get(&reference),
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
    if let Some(ref_views) = assembler.cameras.get(&reference) {
        for (id, cv) in &assembler.cameras {
            if *id == reference {
                continue;
            }
            let child = frame_name(id);
            let mut a = Vec::new();
            let mut b = Vec::new();
            for (k, seq) in ref_views.frame_seq.iter().enumerate() {
                if let Some(j) = cv.frame_seq.iter().position(|s| s == seq) {
                    a.push(ref_views.views[k].observation());
                    b.push(cv.views[j].observation());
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
        for (i, v) in s.views.iter().enumerate() {
            if v.station != last_station {
                last_station = v.station;
                asm.push(Event::GoToWaypoint {
                    waypoint: v.waypoint as u32,
                });
                asm.push(Event::Localization {
                    pose: v.map_from_base,
                });
            }
            asm.push(Event::Lift {
                height_m: v.lift_height_m,
            });
            asm.push(Event::Corners {
                camera: "rgb",
                frame_seq: i as u64,
                image_size: spec.image_size,
                corners: &v.corners,
            });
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
}

//! Camera-to-base extrinsics of a ground robot from views of a board on a
//! lift rig: the source paper's method and rigcal's full estimators.
//!
//! # Scene
//! ```text
//! map_from_board(h) = map_from_rig * Translation(lift_axis * h) * rig_from_board_at_zero
//! map_from_base * base_from_camera * camera_from_board = map_from_board(h)
//! ```
//! The robot base is planar (`x, y, yaw` on the map floor). Localization
//! measures `map_from_base` per *station* (a place and heading where the
//! robot stops: both lift heights at one waypoint share one station and one
//! localization error); wheel odometry measures the relative motion between
//! stations of one *waypoint* (in-place turns), precisely but only
//! relatively.
//!
//! # Methods
//! * [`paper`]: the paper's eq. 17-21. The camera position is
//!   `c_base - R_nominal c_camera` for the centroid of six corners, with
//!   `c_camera` from depth (or PnP without depth) and `c_base` from rig
//!   geometry and localization; the rotation is the configured nominal one;
//!   translations are z-score filtered and averaged. A misaligned mount puts
//!   `|c_camera| * angle` into the translation (17 mm per degree per metre).
//! * [`joint`] with [`JointKind::Se3`]: `base_from_camera` (6 DoF), every
//!   station's base pose (3 DoF, with its localization as a prior) and every
//!   lift height (with its prior), by robust nonlinear least squares on all
//!   corner reprojections. The 6x6 covariance is the marginal of the inverse
//!   information: with the station poses as unknowns, the localization error
//!   is in it (x, y and yaw can only be known to about
//!   `sigma_loc / sqrt(stations)`), not hidden as a bias.
//! * [`JointKind::Fused`]: the same plus relative-odometry factors between the
//!   stations of one waypoint. In-place turns then fix the camera's lever arm
//!   (x, y in the base frame) far better than localization; the yaw of the
//!   mount about the base's vertical axis stays as well known as the
//!   localization's heading allows (an in-place turn is invariant under a
//!   common rotation of all base headings and the mount), and the covariance
//!   says so.
//!
//! Rotation uncertainties (`roll_deg`, `pitch_deg`, `yaw_deg`) are standard
//! deviations of small rotations about the base frame's x, y and z axes (the
//! left-perturbation tangent of CONVENTIONS.md).

use nalgebra::{
    DVector, Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector2,
    Vector3, Vector6,
};

use crate::aggregate::zscore_filtered_mean;
use crate::lsq::{self, BlockProblem, Loss};
use crate::so3::{perturb_left, skew};
use crate::{pnp, Board, Camera};

/// A planar pose on the map floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planar {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Planar {
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw),
        )
    }

    /// `self^-1 * other`: `other` expressed in `self`'s frame.
    pub fn between(&self, other: &Planar) -> Planar {
        let (s, c) = self.yaw.sin_cos();
        let dx = other.x - self.x;
        let dy = other.y - self.y;
        Planar::new(
            c * dx + s * dy,
            -s * dx + c * dy,
            wrap_angle(other.yaw - self.yaw),
        )
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut w = a % t;
    if w > std::f64::consts::PI {
        w -= t;
    } else if w <= -std::f64::consts::PI {
        w += t;
    }
    w
}

/// The lift rig: where it stands on the map and how the board moves with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rig {
    pub map_from_rig: Isometry3<f64>,
    /// The lift's direction of travel in the rig frame.
    pub lift_axis: Unit<Vector3<f64>>,
    /// The board's pose in the rig frame at lift height 0.
    pub rig_from_board_at_zero: Isometry3<f64>,
    /// Valid lift heights, metres.
    pub height_range_m: (f64, f64),
}

impl Rig {
    pub fn map_from_board(&self, height_m: f64) -> Isometry3<f64> {
        self.map_from_rig
            * Translation3::from(self.lift_axis.into_inner() * height_m)
            * self.rig_from_board_at_zero
    }
}

/// One view of the board for the extrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtrinsicView {
    pub name: String,
    /// Views at one station share their localization measurement (and error).
    pub station: usize,
    /// Stations at one waypoint are linked by relative odometry.
    pub waypoint: usize,
    /// Localization: the measured base pose in the map.
    pub map_from_base: Planar,
    /// Wheel odometry: the base pose in the odometry frame, if recorded.
    pub odom_from_base: Option<Planar>,
    pub lift_height_m: f64,
    /// Row-major board corners (`None` = not seen).
    pub corners: Vec<Option<Vector2<f64>>>,
    /// Depth (camera z, metres) at each corner, when a depth image exists.
    pub corner_depth_m: Option<Vec<Option<f64>>>,
}

impl ExtrinsicView {
    /// The view as the intrinsics solver takes it (its corners only).
    pub fn observation(&self) -> crate::calibrate::ViewObservation {
        crate::calibrate::ViewObservation {
            name: self.name.clone(),
            corners: self.corners.clone(),
        }
    }
}

/// Measurement noise (1 sigma).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    pub corner_px: f64,
    pub loc_xy_m: f64,
    pub loc_yaw_rad: f64,
    pub odom_xy_m: f64,
    pub odom_yaw_rad: f64,
    pub lift_m: f64,
}

impl NoiseModel {
    /// Every measurement exact (noise-free simulations).
    pub fn exact() -> Self {
        Self {
            corner_px: 0.0,
            loc_xy_m: 0.0,
            loc_yaw_rad: 0.0,
            odom_xy_m: 0.0,
            odom_yaw_rad: 0.0,
            lift_m: 0.0,
        }
    }
}

impl Default for NoiseModel {
    fn default() -> Self {
        Self {
            corner_px: 0.3,
            loc_xy_m: 0.01,
            loc_yaw_rad: 0.5f64.to_radians(),
            odom_xy_m: 0.001,
            odom_yaw_rad: 0.05f64.to_radians(),
            lift_m: 0.0001,
        }
    }
}

/// Which estimate an [`Extrinsic`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Paper,
    Se3,
    Fused,
    HandEye,
    Stereo,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Se3 => "se3",
            Method::Fused => "fused",
            Method::HandEye => "hand_eye",
            Method::Stereo => "stereo",
        }
    }
}

/// Per-axis standard deviations: translation in mm, rotation in degrees
/// about the parent frame's axes. `None` where the method gives none.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisStdDev {
    pub x_mm: Option<f64>,
    pub y_mm: Option<f64>,
    pub z_mm: Option<f64>,
    pub roll_deg: Option<f64>,
    pub pitch_deg: Option<f64>,
    pub yaw_deg: Option<f64>,
}

impl AxisStdDev {
    /// From a left-tangent covariance `[dw, dt]` of `parent_from_child`.
    pub fn from_covariance(cov: &Matrix6<f64>, parent_from_child: &Isometry3<f64>) -> Self {
        let t = parent_from_child.translation.vector;
        // Translation moves by dt + dw x t.
        let mut j = nalgebra::SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(&t)));
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        let ct = j * cov * j.transpose();
        let sd = |v: f64| Some(v.max(0.0).sqrt());
        Self {
            x_mm: sd(ct[(0, 0)]).map(|v| v * 1e3),
            y_mm: sd(ct[(1, 1)]).map(|v| v * 1e3),
            z_mm: sd(ct[(2, 2)]).map(|v| v * 1e3),
            roll_deg: sd(cov[(0, 0)]).map(f64::to_degrees),
            pitch_deg: sd(cov[(1, 1)]).map(f64::to_degrees),
            yaw_deg: sd(cov[(2, 2)]).map(f64::to_degrees),
        }
    }
}

/// An estimated transform `parent_from_child`.
#[derive(Debug, Clone, PartialEq)]
pub struct Extrinsic {
    pub parent: String,
    pub child: String,
    pub method: Method,
    pub parent_from_child: Isometry3<f64>,
    /// Left-tangent covariance `[dw (rad), dt (m)]` in the parent frame.
    pub covariance: Option<Matrix6<f64>>,
    pub std_dev: AxisStdDev,
    pub notes: Vec<String>,
}

/// Why an extrinsic method could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExtrinsicError {
    #[error("{method} needs at least {need} usable views, got {got}")]
    TooFewViews {
        method: &'static str,
        need: usize,
        got: usize,
    },
    #[error("view '{view}': {reason}")]
    BadView { view: String, reason: String },
    #[error("the optimization failed: {0}")]
    SolveFailed(String),
    #[error("{0}")]
    Unobservable(String),
}

/// The error of an estimate against the truth: translation (m) and
/// rotation (rad, about the parent's x, y, z) components.
pub fn transform_error(
    est: &Isometry3<f64>,
    truth: &Isometry3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let dt = est.translation.vector - truth.translation.vector;
    let dr = (est.rotation * truth.rotation.inverse()).scaled_axis();
    (dt, dr)
}

/// The six corners the paper averages (indices 7, 14, 17, 24, 27, 34 of a
/// 9x6 board); for other boards, every corner.
pub fn paper_corner_indices(board: &Board) -> Vec<usize> {
    if board.cols() == 9 && board.rows() == 6 {
        vec![7, 14, 17, 24, 27, 34]
    } else {
        (0..board.corner_count()).collect()
    }
}

fn check_view(view: &ExtrinsicView, board: &Board, rig: &Rig) -> Result<(), String> {
    if view.corners.len() != board.corner_count() {
        return Err(format!(
            "{} corners for a {}x{} board",
            view.corners.len(),
            board.cols(),
            board.rows()
        ));
    }
    if !view.map_from_base.is_finite() {
        return Err("the robot pose is not finite".into());
    }
    if let Some(o) = view.odom_from_base {
        if !o.is_finite() {
            return Err("the odometry pose is not finite".into());
        }
    }
    let (lo, hi) = rig.height_range_m;
    // Lift encoders read a little past their end stops; beyond this it is a fault.
    const TOLERANCE_M: f64 = 0.002;
    if !(view.lift_height_m.is_finite()
        && view.lift_height_m >= lo - TOLERANCE_M
        && view.lift_height_m <= hi + TOLERANCE_M)
    {
        return Err(format!(
            "lift height {:.4} m is outside the rig's range [{lo:.3}, {hi:.3}] m",
            view.lift_height_m
        ));
    }
    Ok(())
}

/// Board pose in the camera from PnP on the visible corners.
fn board_pose(camera: &Camera, board: &Board, view: &ExtrinsicView) -> Option<Isometry3<f64>> {
    let obj = board.object_points();
    let (o, p): (Vec<Point3<f64>>, Vec<Vector2<f64>>) = view
        .corners
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.map(|c| (obj[i], c)))
        .unzip();
    if o.len() < 6 {
        return None;
    }
    pnp::planar_pose(camera, &o, &p)
        .ok()
        .map(|r| r.camera_from_board)
}

/// Views that passed the checks, and notes on those that did not.
fn usable<'a>(
    views: &'a [ExtrinsicView],
    board: &Board,
    rig: &Rig,
    notes: &mut Vec<String>,
) -> Vec<&'a ExtrinsicView> {
    views
        .iter()
        .filter(|v| match check_view(v, board, rig) {
            Ok(()) => true,
            Err(e) => {
                notes.push(format!("view '{}' not used: {e}", v.name));
                false
            }
        })
        .collect()
}

/// The paper's method (eq. 17-21): translation by vector addition with a
/// fixed nominal rotation, z-score filtered mean over the views.
pub fn paper(
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    nominal_base_from_camera: &UnitQuaternion<f64>,
    zscore: f64,
) -> Result<Extrinsic, ExtrinsicError> {
    let mut notes = vec![format!(
        "rotation fixed to the nominal mount (eq. 19), not estimated; a misaligned mount biases the translation by about 17 mm per degree per metre of range, which the standard deviations do not contain"
    )];
    let idx = paper_corner_indices(board);
    let obj = board.object_points();
    let mut translations = Vec::new();
    let mut used_depth = 0;
    for view in usable(views, board, rig, &mut notes) {
        let depth_points: Option<Vec<(usize, Vector3<f64>)>> =
            view.corner_depth_m.as_ref().and_then(|d| {
                let pts: Vec<(usize, Vector3<f64>)> = idx
                    .iter()
                    .filter_map(|&i| {
                        let px = view.corners[i]?;
                        let z = (*d.get(i)?)?;
                        if !(z.is_finite() && z > 0.0) {
                            return None;
                        }
                        let ray = camera.unproject(&px).ok()?;
                        (ray.z > 0.0).then(|| ray * (z / ray.z))
                    })
                    .zip(idx.iter())
                    .map(|(p, &i)| (i, p))
                    .collect();
                (pts.len() == idx.len()).then_some(pts)
            });
        let cam_points: Vec<(usize, Vector3<f64>)> = match depth_points {
            Some(p) => {
                used_depth += 1;
                p
            }
            None => match board_pose(camera, board, view) {
                Some(pose) => idx.iter().map(|&i| (i, (pose * obj[i]).coords)).collect(),
                None => {
                    notes.push(format!(
                        "view '{}' not used: no depth for the six corners and no PnP pose",
                        view.name
                    ));
                    continue;
                }
            },
        };
        let base_from_board =
            view.map_from_base.isometry().inverse() * rig.map_from_board(view.lift_height_m);
        let n = cam_points.len() as f64;
        let c_cam = cam_points.iter().fold(Vector3::zeros(), |a, (_, p)| a + p) / n;
        let c_base = cam_points.iter().fold(Vector3::zeros(), |a, (i, _)| {
            a + (base_from_board * obj[*i]).coords
        }) / n;
        translations.push(c_base - nominal_base_from_camera * c_cam);
    }
    if translations.len() < 1 {
        return Err(ExtrinsicError::TooFewViews {
            method: "the paper's method",
            need: 1,
            got: 0,
        });
    }
    if used_depth < translations.len() {
        notes.push(format!(
            "{} of {} views had no depth at the six corners; their board points came from PnP",
            translations.len() - used_depth,
            translations.len()
        ));
    }
    let mut t = Vector3::zeros();
    let mut sd = [0.0; 3];
    for k in 0..3 {
        let vals: Vec<f64> = translations.iter().map(|v| v[k]).collect();
        let f = zscore_filtered_mean(&vals, zscore).expect("finite translations");
        t[k] = f.mean;
        let kept: Vec<f64> = f.kept.iter().map(|&i| vals[i]).collect();
        let m = kept.len() as f64;
        let var = kept.iter().map(|v| (v - f.mean).powi(2)).sum::<f64>() / (m - 1.0).max(1.0);
        sd[k] = (var / m).sqrt();
    }
    notes.push(format!(
        "z-score filter |z| > {zscore} per axis over {} views; standard deviations are standard errors of the kept views' mean",
        translations.len()
    ));
    Ok(Extrinsic {
        parent: "base".into(),
        child: "camera".into(),
        method: Method::Paper,
        parent_from_child: Isometry3::from_parts(Translation3::from(t), *nominal_base_from_camera),
        covariance: None,
        std_dev: AxisStdDev {
            x_mm: Some(sd[0] * 1e3),
            y_mm: Some(sd[1] * 1e3),
            z_mm: Some(sd[2] * 1e3),
            roll_deg: None,
            pitch_deg: None,
            yaw_deg: None,
        },
        notes,
    })
}

/// Which joint estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Localization priors only.
    Se3,
    /// Localization priors plus relative odometry within each waypoint.
    Fused,
}

#[derive(Clone)]
struct JointState {
    base_from_camera: Isometry3<f64>,
    stations: Vec<Planar>,
    heights: Vec<f64>,
}

enum Block {
    Corner {
        view: usize,
        corner: usize,
    },
    Localization {
        station: usize,
    },
    Odometry {
        anchor: usize,
        station: usize,
        measured: Planar,
    },
    Lift {
        view: usize,
    },
}

struct JointProblem<'a> {
    camera: &'a Camera,
    rig: &'a Rig,
    object: Vec<Point3<f64>>,
    views: Vec<&'a ExtrinsicView>,
    view_station: Vec<usize>,
    station_loc: Vec<Planar>,
    noise: NoiseModel,
    corner_sigma: f64,
    blocks: Vec<Block>,
    params: Vec<Vec<usize>>,
    n_stations: usize,
}

impl JointProblem<'_> {
    fn station_offset(&self, s: usize) -> usize {
        6 + 3 * s
    }

    fn height_offset(&self, v: usize) -> usize {
        6 + 3 * self.n_stations + v
    }
}

impl BlockProblem for JointProblem<'_> {
    type State = JointState;

    fn dimension(&self) -> usize {
        6 + 3 * self.n_stations + self.views.len()
    }

    fn block_count(&self) -> usize {
        self.blocks.len()
    }

    fn block_parameters(&self, block: usize) -> &[usize] {
        &self.params[block]
    }

    fn block_is_robust(&self, block: usize) -> bool {
        matches!(self.blocks[block], Block::Corner { .. })
    }

    fn residuals(&self, s: &JointState, block: usize, out: &mut Vec<f64>) -> bool {
        match self.blocks[block] {
            Block::Corner { view, corner } => {
                let v = self.views[view];
                let base = s.stations[self.view_station[view]].isometry();
                let camera_from_board = (base * s.base_from_camera).inverse()
                    * self.rig.map_from_board(s.heights[view]);
                let Some(u) = self
                    .camera
                    .project(&(camera_from_board * self.object[corner]).coords)
                else {
                    return false;
                };
                let obs = v.corners[corner].expect("blocks exist only for seen corners");
                out.push((u.x - obs.x) / self.corner_sigma);
                out.push((u.y - obs.y) / self.corner_sigma);
            }
            Block::Localization { station } => {
                let e = &s.stations[station];
                let m = &self.station_loc[station];
                out.push((e.x - m.x) / self.noise.loc_xy_m);
                out.push((e.y - m.y) / self.noise.loc_xy_m);
                out.push(wrap_angle(e.yaw - m.yaw) / self.noise.loc_yaw_rad);
            }
            Block::Odometry {
                anchor,
                station,
                measured,
            } => {
                let rel = s.stations[anchor].between(&s.stations[station]);
                out.push((rel.x - measured.x) / self.noise.odom_xy_m);
                out.push((rel.y - measured.y) / self.noise.odom_xy_m);
                out.push(wrap_angle(rel.yaw - measured.yaw) / self.noise.odom_yaw_rad);
            }
            Block::Lift { view } => {
                out.push((s.heights[view] - self.views[view].lift_height_m) / self.noise.lift_m);
            }
        }
        true
    }

    fn retract(&self, s: &JointState, d: &DVector<f64>) -> JointState {
        let mut n = s.clone();
        let x = Vector6::from_iterator(d.rows(0, 6).iter().cloned());
        n.base_from_camera = perturb_left(&s.base_from_camera, &x);
        for (k, st) in n.stations.iter_mut().enumerate() {
            let o = self.station_offset(k);
            st.x += d[o];
            st.y += d[o + 1];
            st.yaw += d[o + 2];
        }
        for (v, h) in n.heights.iter_mut().enumerate() {
            *h += d[self.height_offset(v)];
        }
        n
    }

    fn retract_one(&self, s: &JointState, index: usize, step: f64) -> JointState {
        let mut n = s.clone();
        if index < 6 {
            let mut x = Vector6::zeros();
            x[index] = step;
            n.base_from_camera = perturb_left(&s.base_from_camera, &x);
        } else if index < 6 + 3 * self.n_stations {
            let k = (index - 6) / 3;
            match (index - 6) % 3 {
                0 => n.stations[k].x += step,
                1 => n.stations[k].y += step,
                _ => n.stations[k].yaw += step,
            }
        } else {
            n.heights[index - 6 - 3 * self.n_stations] += step;
        }
        n
    }

    /// Every coordinate is of order metres or radians: one small step.
    fn step(&self, _index: usize) -> f64 {
        1e-7
    }
}

/// Average of poses: chordal mean of rotations, mean of translations.
pub fn average_poses(poses: &[Isometry3<f64>]) -> Option<Isometry3<f64>> {
    if poses.is_empty() {
        return None;
    }
    let mut m = nalgebra::Matrix4::<f64>::zeros();
    let reference = poses[0].rotation;
    let mut t = Vector3::zeros();
    for p in poses {
        let mut q = p.rotation.into_inner().coords;
        if q.dot(&reference.into_inner().coords) < 0.0 {
            q = -q;
        }
        m += q * q.transpose();
        t += p.translation.vector;
    }
    let eig = m.symmetric_eigen();
    let q = eig.eigenvectors.column(eig.eigenvalues.imax()).into_owned();
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    Some(Isometry3::from_parts(
        Translation3::from(t / poses.len() as f64),
        rot,
    ))
}

/// Describe which mount directions an information matrix (6x6, left tangent
/// of `base_from_camera`) leaves unobservable.
fn unobservable_directions(info: &Matrix6<f64>) -> Vec<String> {
    let names = ["roll", "pitch", "yaw", "x", "y", "z"];
    let eig = info.symmetric_eigen();
    let max = eig.eigenvalues.max();
    let mut out = Vec::new();
    for k in 0..6 {
        if eig.eigenvalues[k] <= max * 1e-12 {
            let v = eig.eigenvectors.column(k);
            let parts: Vec<String> = (0..6)
                .filter(|&i| v[i].abs() > 0.2)
                .map(|i| format!("{:.2} {}", v[i], names[i]))
                .collect();
            out.push(parts.join(" + "));
        }
    }
    out
}

/// The joint estimators (b) and (d). `initial` overrides the initial mount
/// (else per-view PnP estimates are averaged).
pub fn joint(
    kind: JointKind,
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    noise: &NoiseModel,
) -> Result<Extrinsic, ExtrinsicError> {
    let method = match kind {
        JointKind::Se3 => Method::Se3,
        JointKind::Fused => Method::Fused,
    };
    let mut notes = Vec::new();
    let mut good = Vec::new();
    let mut initial = Vec::new();
    for v in usable(views, board, rig, &mut notes) {
        match board_pose(camera, board, v) {
            Some(cb) => {
                initial.push(
                    v.map_from_base.isometry().inverse()
                        * rig.map_from_board(v.lift_height_m)
                        * cb.inverse(),
                );
                good.push(v);
            }
            None => notes.push(format!(
                "view '{}' not used: too few corners for a board pose",
                v.name
            )),
        }
    }
    let need = 2;
    if good.len() < need {
        return Err(ExtrinsicError::TooFewViews {
            method: method.name(),
            need,
            got: good.len(),
        });
    }
    // Views whose board is not where the rig geometry says (a wrong lift
    // height, a moved rig, a mislabelled board): each view alone implies a
    // mount; one far from the consensus of the others (more than the
    // localization noise allows in x, y and yaw, more than 1 cm or 1 degree
    // in the directions the rig fixes) is dropped before the joint solve,
    // where it would spread its error over every other view.
    let consensus = median_pose(&initial);
    let tol_xy = 5.0 * noise.loc_xy_m + 0.01;
    let tol_yaw = 5.0 * noise.loc_yaw_rad + 1f64.to_radians();
    let mut k = 0;
    while k < good.len() {
        let (dt, dr) = transform_error(&initial[k], &consensus);
        let reason = if dt.z.abs() > 0.01 {
            Some(format!("height differs by {:.1} mm", dt.z * 1e3))
        } else if dr.x.abs().max(dr.y.abs()) > 1f64.to_radians() {
            Some(format!(
                "roll/pitch differ by {:.2}/{:.2} deg",
                dr.x.to_degrees(),
                dr.y.to_degrees()
            ))
        } else if dt.x.abs().max(dt.y.abs()) > tol_xy {
            Some(format!(
                "x/y differ by {:.1}/{:.1} mm",
                dt.x * 1e3,
                dt.y * 1e3
            ))
        } else if dr.z.abs() > tol_yaw {
            Some(format!("yaw differs by {:.2} deg", dr.z.to_degrees()))
        } else {
            None
        };
        match reason {
            Some(r) if good.len() > need => {
                notes.push(format!(
                    "view '{}' removed: its board is inconsistent with the rig geometry and the robot pose (the mount it implies alone: {r} from the other views')",
                    good[k].name
                ));
                good.remove(k);
                initial.remove(k);
            }
            _ => k += 1,
        }
    }
    joint_once(
        kind, method, camera, board, rig, &good, &initial, noise, notes,
    )
}

/// A robust reference pose: the per-component median translation and the
/// medoid rotation (the one closest to all others).
fn median_pose(poses: &[Isometry3<f64>]) -> Isometry3<f64> {
    let med = |k: usize| {
        let mut v: Vec<f64> = poses.iter().map(|p| p.translation.vector[k]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    // Rotation: the pose whose rotation is closest to all others (a medoid).
    let medoid = poses
        .iter()
        .min_by(|a, b| {
            let ca: f64 = poses.iter().map(|p| a.rotation.angle_to(&p.rotation)).sum();
            let cb: f64 = poses.iter().map(|p| b.rotation.angle_to(&p.rotation)).sum();
            ca.total_cmp(&cb)
        })
        .expect("non-empty");
    Isometry3::from_parts(Translation3::new(med(0), med(1), med(2)), medoid.rotation)
}

#[allow(clippy::too_many_arguments)]
fn joint_once(
    kind: JointKind,
    method: Method,
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    good: &[&ExtrinsicView],
    initial: &[Isometry3<f64>],
    noise: &NoiseModel,
    mut notes: Vec<String>,
) -> Result<Extrinsic, ExtrinsicError> {
    let start = average_poses(initial).expect("non-empty");

    // Stations in order of first appearance.
    let mut station_ids: Vec<usize> = Vec::new();
    let mut view_station = Vec::new();
    let mut station_loc = Vec::new();
    let mut station_views: Vec<Vec<usize>> = Vec::new();
    for (vi, v) in good.iter().enumerate() {
        let k = match station_ids.iter().position(|&s| s == v.station) {
            Some(k) => k,
            None => {
                station_ids.push(v.station);
                station_loc.push(v.map_from_base);
                station_views.push(Vec::new());
                station_ids.len() - 1
            }
        };
        view_station.push(k);
        station_views[k].push(vi);
    }
    let n_stations = station_ids.len();
    let object = board.object_points();
    let mut blocks = Vec::new();
    for (vi, v) in good.iter().enumerate() {
        for (ci, c) in v.corners.iter().enumerate() {
            if c.is_some() {
                blocks.push(Block::Corner {
                    view: vi,
                    corner: ci,
                });
            }
        }
        blocks.push(Block::Lift { view: vi });
    }
    for s in 0..n_stations {
        blocks.push(Block::Localization { station: s });
    }
    if kind == JointKind::Fused {
        let mut linked = 0;
        let mut waypoints: Vec<usize> = good.iter().map(|v| v.waypoint).collect();
        waypoints.sort_unstable();
        waypoints.dedup();
        for wp in waypoints {
            let stations: Vec<usize> = (0..n_stations)
                .filter(|&s| good[station_views[s][0]].waypoint == wp)
                .collect();
            let Some(&anchor) = stations.first() else {
                continue;
            };
            let Some(odom_anchor) = good[station_views[anchor][0]].odom_from_base else {
                continue;
            };
            for &s in &stations[1..] {
                if let Some(odom_s) = good[station_views[s][0]].odom_from_base {
                    blocks.push(Block::Odometry {
                        anchor,
                        station: s,
                        measured: odom_anchor.between(&odom_s),
                    });
                    linked += 1;
                }
            }
        }
        if linked == 0 {
            notes.push("no relative odometry between stations of a waypoint (no in-place turns recorded): the fused estimate equals se3".into());
        } else {
            notes.push(format!(
                "{linked} relative-odometry links between stations of one waypoint"
            ));
        }
    }

    // A zero sigma means "exact": floor it so whitening stays finite.
    let noise = NoiseModel {
        corner_px: noise.corner_px.max(1e-6),
        loc_xy_m: noise.loc_xy_m.max(1e-7),
        loc_yaw_rad: noise.loc_yaw_rad.max(1e-9),
        odom_xy_m: noise.odom_xy_m.max(1e-7),
        odom_yaw_rad: noise.odom_yaw_rad.max(1e-9),
        lift_m: noise.lift_m.max(1e-7),
    };
    let mut problem = JointProblem {
        camera,
        rig,
        object,
        views: good.to_vec(),
        view_station,
        station_loc: station_loc.clone(),
        noise,
        corner_sigma: noise.corner_px,
        blocks: Vec::new(),
        params: Vec::new(),
        n_stations,
    };
    problem.params = blocks
        .iter()
        .map(|b| match *b {
            Block::Corner { view, .. } => {
                let so = problem.station_offset(problem.view_station[view]);
                vec![
                    0,
                    1,
                    2,
                    3,
                    4,
                    5,
                    so,
                    so + 1,
                    so + 2,
                    problem.height_offset(view),
                ]
            }
            Block::Localization { station } => {
                let so = problem.station_offset(station);
                vec![so, so + 1, so + 2]
            }
            Block::Odometry {
                anchor, station, ..
            } => {
                let a = problem.station_offset(anchor);
                let b = problem.station_offset(station);
                vec![a, a + 1, a + 2, b, b + 1, b + 2]
            }
            Block::Lift { view } => vec![problem.height_offset(view)],
        })
        .collect();
    problem.blocks = blocks;
    let state0 = JointState {
        base_from_camera: start,
        stations: station_loc,
        heights: good.iter().map(|v| v.lift_height_m).collect(),
    };
    // Huber at 3 sigma on each corner's whitened residual.
    let loss = Loss::Huber(3.0);
    let mut sol = lsq::solve(&problem, state0, loss, 100)
        .ok_or_else(|| ExtrinsicError::SolveFailed("no finite cost".into()))?;
    // Re-weight the corners by the noise the fit shows, so priors and
    // reprojections are balanced by what the data say, then solve again.
    let corners = problem
        .blocks
        .iter()
        .filter(|b| matches!(b, Block::Corner { .. }))
        .count();
    let reproj_sq = reprojection_sum_squares(&problem, &sol.state) * problem.corner_sigma.powi(2);
    let dof = (2 * corners) as f64 - 6.0 - good.len() as f64;
    let fitted_sigma = (reproj_sq / dof.max(1.0)).sqrt();
    if fitted_sigma.is_finite()
        && fitted_sigma > 1e-6
        && ((fitted_sigma / problem.corner_sigma) - 1.0).abs() > 0.05
    {
        problem.corner_sigma = fitted_sigma;
        sol = lsq::solve(&problem, sol.state, loss, 100)
            .ok_or_else(|| ExtrinsicError::SolveFailed("no finite cost".into()))?;
    }
    notes.push(format!(
        "corner noise {:.3} px (from the fit), {} views at {} stations",
        fitted_sigma,
        good.len(),
        n_stations
    ));
    notes.push("the rig's pose in the map is not refined: a common shift of the rig and every base pose is invisible to the cameras, so it is only as known as the map".into());
    let x = sol.state.base_from_camera;
    let (covariance, std_dev) = match &sol.covariance {
        Some(c) => {
            let c6 = Matrix6::from_fn(|i, j| c[(i, j)]);
            (Some(c6), AxisStdDev::from_covariance(&c6, &x))
        }
        None => {
            // Marginal information of the mount: Schur complement of the rest.
            let info = &sol.information;
            let n = info.nrows();
            let hxx = info.view((0, 0), (6, 6)).into_owned();
            let hxr = info.view((0, 6), (6, n - 6)).into_owned();
            let hrr = info.view((6, 6), (n - 6, n - 6)).into_owned();
            let marginal = match lsq::information_inverse(&hrr) {
                Some(inv) => hxx - &hxr * inv * hxr.transpose(),
                None => hxx,
            };
            let m6 = Matrix6::from_fn(|i, j| marginal[(i, j)]);
            for d in unobservable_directions(&m6) {
                notes.push(format!("unobservable: {d}"));
            }
            (None, AxisStdDev::default())
        }
    };
    if !sol.converged {
        notes.push(format!("did not converge in {} iterations", sol.iterations));
    }
    Ok(Extrinsic {
        parent: "base".into(),
        child: "camera".into(),
        method,
        parent_from_child: x,
        covariance,
        std_dev,
        notes,
    })
}

fn reprojection_sum_squares(p: &JointProblem<'_>, s: &JointState) -> f64 {
    let mut buf = Vec::new();
    let mut sq = 0.0;
    for (b, block) in p.blocks.iter().enumerate() {
        if matches!(block, Block::Corner { .. }) {
            buf.clear();
            if p.residuals(s, b, &mut buf) {
                sq += buf.iter().map(|r| r * r).sum::<f64>();
            }
        }
    }
    sq
}

/// Hand-eye (method c) from a session: wheel-odometry base poses and PnP
/// board poses, with motions only within each waypoint (odometry drifts
/// between waypoints). A ground robot's planar motion leaves the camera
/// height unobservable: without `height_prior` this returns
/// [`ExtrinsicError::Unobservable`] naming the directions; with it (e.g. the
/// height the rig geometry gives), the mount.
pub fn hand_eye_from_odometry(
    camera: &Camera,
    board: &Board,
    views: &[ExtrinsicView],
    height_prior: Option<f64>,
) -> Result<Extrinsic, ExtrinsicError> {
    let mut groups: std::collections::BTreeMap<usize, (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>)> =
        Default::default();
    let mut used = 0;
    for v in views {
        let (Some(odom), Some(pose)) = (v.odom_from_base, board_pose(camera, board, v)) else {
            continue;
        };
        if !odom.is_finite() {
            continue;
        }
        let g = groups.entry(v.waypoint).or_default();
        g.0.push(odom.isometry());
        g.1.push(pose);
        used += 1;
    }
    let slices: Vec<(&[Isometry3<f64>], &[Isometry3<f64>])> = groups
        .values()
        .map(|(a, b)| (a.as_slice(), b.as_slice()))
        .collect();
    let he = crate::handeye::hand_eye_groups(&slices, height_prior).map_err(|e| match e {
        crate::handeye::HandEyeError::TooFewPoses { need, got } => ExtrinsicError::TooFewViews {
            method: "hand_eye",
            need,
            got,
        },
        crate::handeye::HandEyeError::NoRotation => ExtrinsicError::Unobservable(
            "the robot never turns at a waypoint, so no rotation is seen in relative odometry: the mount rotation is unobservable from motion".into(),
        ),
        other => ExtrinsicError::SolveFailed(other.to_string()),
    })?;
    match he.hand_from_camera {
        Some(x) => {
            let mut notes = vec![format!(
                "Park's AX = XB over {} relative motions within waypoints ({used} views)",
                he.pairs
            )];
            if he.planar {
                notes.push(format!(
                    "planar motion: the camera height is not observable from motion; fixed to {:.4} m",
                    height_prior.unwrap_or(f64::NAN)
                ));
            }
            notes.extend(he.unobservable.iter().map(|u| format!("weak: {u}")));
            Ok(Extrinsic {
                parent: "base".into(),
                child: "camera".into(),
                method: Method::HandEye,
                parent_from_child: x,
                covariance: None,
                std_dev: AxisStdDev::default(),
                notes,
            })
        }
        None => Err(ExtrinsicError::Unobservable(format!(
            "planar motion: unobservable {}",
            he.unobservable.join("; ")
        ))),
    }
}

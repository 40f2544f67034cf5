//! Camera-to-base extrinsics of a ground robot from views of a board on a
//! lift rig: the source paper's method and rigcal's full estimators.
//!
//! # Contract
//! Each estimator takes the calibrated camera, the board, the rig and the
//! views ([`ExtrinsicView`]: corners, localization and odometry poses, lift
//! height, optional depth) and returns `base_from_camera` as an
//! [`Extrinsic`] (with a covariance where the method has one, and notes on
//! every view left out and every assumption), or an [`ExtrinsicError`] that
//! says why it could not run (too few views, unobservable directions). Bad
//! views are notes, not failures; nothing panics on input.
//!
//! This module holds the shared types (poses, rig, views, noise, results)
//! and the view checks every estimator applies; each estimator lives in its
//! own file: `paper` ([`paper`]), `joint` ([`joint`], [`JointKind`]) and
//! `hand_eye` ([`hand_eye_from_odometry`]).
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
//!   `|c_camera| * angle` into the translation (17 mm per degree per metre);
//!   [`paper_with_bias_bound`] bounds that bias by the angle between an
//!   estimated rotation (`se3`'s) and the nominal one times the range, and
//!   folds it into the standard deviations.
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
//! * [`joint_bundle`]: either of the two as one bundle that also refines the
//!   camera's intrinsics: every view's board pose is the rig's board seen
//!   from the mount on its station's base, so the session's views constrain
//!   the intrinsics, and the mount's covariance, marginal over them, carries
//!   their uncertainty ([`joint`] holds them exact).
//!
//! * [`hand_eye_from_odometry`]: Park's AX = XB from wheel odometry and
//!   board poses, motions within each waypoint; the camera height needs a
//!   prior on a ground robot.
//!
//! Rotation uncertainties (`roll_deg`, `pitch_deg`, `yaw_deg`) are standard
//! deviations of small rotations about the base frame's x, y and z axes (the
//! left-perturbation tangent of CONVENTIONS.md).

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector2, Vector3,
};

use crate::so3::skew;
use crate::{pnp, Board, Camera};

mod hand_eye;
mod joint;
mod paper;

pub use hand_eye::hand_eye_from_odometry;
pub use joint::{joint, joint_bundle, joint_bundle_with_repeats, JointBundle, JointKind};
pub use paper::{paper, paper_corner_indices, paper_with_bias_bound};

/// A planar pose on the map floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planar {
    /// Metres along the map's x axis.
    pub x: f64,
    /// Metres along the map's y axis.
    pub y: f64,
    /// Heading about the vertical, radians (counter-clockwise from x).
    pub yaw: f64,
}

impl Planar {
    /// `x, y` in metres, `yaw` in radians.
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    /// The pose in 3-D: translation `(x, y, 0)`, rotation `yaw` about z.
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

    /// Whether every component is finite.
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
    /// The rig's pose on the map.
    pub map_from_rig: Isometry3<f64>,
    /// The lift's direction of travel in the rig frame.
    pub lift_axis: Unit<Vector3<f64>>,
    /// The board's pose in the rig frame at lift height 0.
    pub rig_from_board_at_zero: Isometry3<f64>,
    /// Valid lift heights, metres.
    pub height_range_m: (f64, f64),
}

impl Rig {
    /// The board's pose on the map at lift height `height_m` (metres).
    pub fn map_from_board(&self, height_m: f64) -> Isometry3<f64> {
        self.map_from_rig
            * Translation3::from(self.lift_axis.into_inner() * height_m)
            * self.rig_from_board_at_zero
    }
}

/// One view of the board for the extrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtrinsicView {
    /// The view's name (image or frame), used in notes and errors.
    pub name: String,
    /// Views at one station share their localization measurement (and error).
    pub station: usize,
    /// Stations at one waypoint are linked by relative odometry.
    pub waypoint: usize,
    /// Localization: the measured base pose in the map.
    pub map_from_base: Planar,
    /// Wheel odometry: the base pose in the odometry frame, if recorded.
    pub odom_from_base: Option<Planar>,
    /// The lift's measured height, metres.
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
    /// Corner detection, pixels per coordinate.
    pub corner_px: f64,
    /// Localization, metres per axis of the base position.
    pub loc_xy_m: f64,
    /// Localization heading, radians.
    pub loc_yaw_rad: f64,
    /// Relative wheel odometry between stations, metres per axis.
    pub odom_xy_m: f64,
    /// Relative wheel odometry heading, radians.
    pub odom_yaw_rad: f64,
    /// Lift height reading, metres.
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
    /// The source paper's eq. 17-21 ([`paper`]).
    Paper,
    /// Full 6-DoF joint solve with localization priors ([`JointKind::Se3`]).
    Se3,
    /// `Se3` plus relative odometry ([`JointKind::Fused`]).
    Fused,
    /// AX = XB from wheel odometry ([`hand_eye_from_odometry`]).
    HandEye,
    /// Camera to camera ([`crate::stereo`]).
    Stereo,
}

impl Method {
    /// The stable name files use (`"paper"`, `"se3"`, `"fused"`, `"hand_eye"`, `"stereo"`).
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
    /// Translation along the parent's x, mm.
    pub x_mm: Option<f64>,
    /// Translation along the parent's y, mm.
    pub y_mm: Option<f64>,
    /// Translation along the parent's z, mm.
    pub z_mm: Option<f64>,
    /// Small rotation about the parent's x, degrees.
    pub roll_deg: Option<f64>,
    /// Small rotation about the parent's y, degrees.
    pub pitch_deg: Option<f64>,
    /// Small rotation about the parent's z, degrees.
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
    /// The parent frame's name (`"base"`, a camera).
    pub parent: String,
    /// The child frame's name.
    pub child: String,
    /// Which estimator made it.
    pub method: Method,
    /// Maps child-frame points into the parent frame (metres).
    pub parent_from_child: Isometry3<f64>,
    /// Left-tangent covariance `[dw (rad), dt (m)]` in the parent frame.
    pub covariance: Option<Matrix6<f64>>,
    /// Per-axis standard deviations (from `covariance` where there is one).
    pub std_dev: AxisStdDev,
    /// What the caller should know: views left out, assumptions, weak directions.
    pub notes: Vec<String>,
}

impl AxisStdDev {
    /// `[x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg]`, NaN where `None`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.x_mm,
            self.y_mm,
            self.z_mm,
            self.roll_deg,
            self.pitch_deg,
            self.yaw_deg,
        ]
        .map(|s| s.unwrap_or(f64::NAN))
    }
}

impl Extrinsic {
    /// The error against `truth` over the reported standard deviation on
    /// the six axes of [`AxisStdDev`] (x, y, z, roll, pitch, yaw):
    /// [`axis_error`] over [`Self::std_dev`], which parameterises them alike
    /// (the translation's own error; the rotation `est * truth^-1` as a small
    /// rotation about the parent's axes, the left tangent of
    /// [`Self::covariance`]). NaN on an axis without a standard deviation;
    /// infinite (or NaN) where it is 0.
    pub fn error_over_sd(&self, truth: &Isometry3<f64>) -> [f64; 6] {
        let e = axis_error(&self.parent_from_child, truth);
        let sd = self.std_dev.to_array();
        std::array::from_fn(|k| e[k] / sd[k])
    }
}

/// Why an extrinsic method could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExtrinsicError {
    /// Too few views survived the checks.
    #[error("{method} needs at least {need} usable views, got {got}")]
    TooFewViews {
        /// The method's name as a sentence subject.
        method: &'static str,
        /// Views needed.
        need: usize,
        /// Usable views.
        got: usize,
    },
    /// A view that cannot be used at all.
    #[error("view '{view}': {reason}")]
    BadView {
        /// The view's name.
        view: String,
        /// Why, as a sentence.
        reason: String,
    },
    /// The solver found no finite cost or failed otherwise; the message says how.
    #[error("the optimization failed: {0}")]
    SolveFailed(String),
    /// The data cannot determine the mount; the message names the directions.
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

/// [`transform_error`] in the units and order of [`AxisStdDev`]:
/// `[x, y, z]` in mm, `[roll, pitch, yaw]` in degrees.
pub fn axis_error(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> [f64; 6] {
    let (dt, dr) = transform_error(est, truth);
    [
        dt.x * 1e3,
        dt.y * 1e3,
        dt.z * 1e3,
        dr.x.to_degrees(),
        dr.y.to_degrees(),
        dr.z.to_degrees(),
    ]
}

/// Why a view cannot be used (malformed corners, non-finite poses, a lift
/// height outside the rig's range), or `Ok`.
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

/// Board pose in the camera from PnP on the visible corners, with its fit:
/// the RMS reprojection error (px), the number of corners and the pose's
/// information for unit pixel noise ([`pnp::pose_information`]).
fn board_pose_fit(
    camera: &Camera,
    board: &Board,
    view: &ExtrinsicView,
) -> Option<(Isometry3<f64>, f64, usize, Matrix6<f64>)> {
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
    let fit = pnp::planar_pose(camera, &o, &p).ok()?;
    let info = pnp::pose_information(camera, &o, &fit.camera_from_board);
    Some((fit.camera_from_board, fit.rms_px, o.len(), info))
}

/// Board pose in the camera from PnP on the visible corners.
fn board_pose(camera: &Camera, board: &Board, view: &ExtrinsicView) -> Option<Isometry3<f64>> {
    board_pose_fit(camera, board, view).map(|(pose, ..)| pose)
}

/// Views that passed the checks, and notes on those that did not.
fn usable<'a>(
    views: &'a [ExtrinsicView],
    board: &Board,
    rig: &Rig,
    notes: &mut Vec<String>,
) -> Vec<&'a ExtrinsicView> {
    usable_indices(views, board, rig, notes)
        .into_iter()
        .map(|i| &views[i])
        .collect()
}

/// [`usable`] as indices into `views`.
fn usable_indices(
    views: &[ExtrinsicView],
    board: &Board,
    rig: &Rig,
    notes: &mut Vec<String>,
) -> Vec<usize> {
    (0..views.len())
        .filter(|&i| match check_view(&views[i], board, rig) {
            Ok(()) => true,
            Err(e) => {
                notes.push(format!("view '{}' not used: {e}", views[i].name));
                false
            }
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_over_sd_is_the_left_error_over_the_sd_per_axis() {
        // The truth turned 90 degrees about z: a rotation error about the
        // parent's x taken on the wrong side would read as one about y.
        let truth = Isometry3::from_parts(
            Translation3::new(0.3, -0.1, 0.8),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 90f64.to_radians()),
        );
        let est = Isometry3::from_parts(
            Translation3::new(0.303, -0.1, 0.799),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), (-0.2f64).to_radians())
                * truth.rotation,
        );
        let e = Extrinsic {
            parent: "base".into(),
            child: "camera".into(),
            method: Method::Se3,
            parent_from_child: est,
            covariance: None,
            std_dev: AxisStdDev {
                x_mm: Some(1.5),
                y_mm: Some(2.0),
                z_mm: Some(0.5),
                roll_deg: Some(0.1),
                pitch_deg: Some(0.1),
                yaw_deg: None,
            },
            notes: Vec::new(),
        };
        let r = e.error_over_sd(&truth);
        let want = [2.0, 0.0, -2.0, -2.0, 0.0];
        for k in 0..5 {
            assert!((r[k] - want[k]).abs() < 1e-9, "axis {k}: {r:?}");
        }
        assert!(r[5].is_nan(), "{r:?}");
        // The covariance's standard deviations are in the same frame: an
        // error drawn from it reads about 1 sd per axis.
        let cov =
            Matrix6::from_diagonal(&nalgebra::Vector6::new(1e-6, 4e-6, 9e-6, 1e-6, 1e-6, 1e-6));
        let sd = AxisStdDev::from_covariance(&cov, &truth);
        let est = crate::so3::perturb_left(
            &truth,
            &nalgebra::Vector6::new(1e-3, 0.0, 0.0, 0.0, 0.0, 0.0),
        );
        let e = Extrinsic {
            parent_from_child: est,
            covariance: Some(cov),
            std_dev: sd,
            ..e
        };
        let r = e.error_over_sd(&truth);
        assert!((r[3] - 1.0).abs() < 1e-6, "{r:?}");
        // The rotation moved the translation by w x t: (0, -0.8, -0.1) mm
        // against sds that carry the same term.
        let t = truth.translation.vector;
        let moved = nalgebra::Vector3::new(1e-3, 0.0, 0.0).cross(&t) * 1e3;
        let sd = sd.to_array();
        for k in 0..3 {
            // (to first order in the rotation: 4e-4 of an sd here)
            assert!((r[k] - moved[k] / sd[k]).abs() < 1e-3, "axis {k}: {r:?}");
        }
    }
}

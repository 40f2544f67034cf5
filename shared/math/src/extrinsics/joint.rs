//! rigcal's joint camera-to-base estimators (b) `se3` and (d) `fused`.
//!
//! Contract: [`joint`] solves `base_from_camera` (6 DoF), every station's
//! base pose (3 DoF, with its localization as a prior) and every lift height
//! (with its prior) by robust nonlinear least squares ([`crate::lsq`], Huber
//! at 3 sigma on every corner's whitened reprojection); with
//! [`JointKind::Fused`] also relative-odometry factors between the stations
//! of one waypoint. The 6x6 covariance is the marginal of the inverse
//! information, so the localization error is in it rather than hidden as a
//! bias. When the information is singular it returns no covariance and
//! notes the unobservable directions. Fewer than 2 usable views is
//! [`ExtrinsicError::TooFewViews`].
//!
//! Design: views whose board is not where the rig geometry says (each
//! view alone implies a mount; one far from the consensus of the others) are
//! dropped before the solve, where they would spread their error over every
//! other view; after a first solve the corners are re-weighted by the noise
//! the fit shows and the problem solved again, so priors and reprojections
//! are balanced by what the data say.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix6, Point3, Translation3, Vector2, Vector3, Vector6,
};

use super::{
    average_poses, board_pose_fit, transform_error, usable_indices, wrap_angle, AxisStdDev,
    Extrinsic, ExtrinsicError, ExtrinsicView, Method, NoiseModel, Planar, Rig,
};
use crate::calibrate::FixedParameters;
use crate::loss::RobustLoss;
use crate::lsq::{self, BlockProblem};
use crate::repeats::{RepeatPairs, Repeats};
use crate::so3::perturb_left;
use crate::{Board, Camera};

/// Which joint estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Localization priors only.
    Se3,
    /// Localization priors plus relative odometry within each waypoint.
    Fused,
}

/// The unknowns: the mount, every station's base pose, every view's lift
/// height and (in the bundle) the camera's free intrinsics.
#[derive(Clone)]
struct JointState {
    base_from_camera: Isometry3<f64>,
    stations: Vec<Planar>,
    heights: Vec<f64>,
    camera: Camera,
}

/// `camera` with `delta` added to parameter `index` of `[fx, fy, cx, cy, dist..]`.
fn add_to_parameter(camera: &mut Camera, index: usize, delta: f64) {
    match index {
        0 => camera.fx += delta,
        1 => camera.fy += delta,
        2 => camera.cx += delta,
        3 => camera.cy += delta,
        i => camera.distortion[i - 4] += delta,
    }
}

/// The free directions of the intrinsics in the parameter vector
/// `[fx, fy, cx, cy, dist..]`, as the intrinsics solve frees them: one per
/// free parameter, `fx` and `fy` together when the aspect ratio is fixed.
fn intrinsic_directions(camera: &Camera, fix: &FixedParameters) -> Vec<Vec<(usize, f64)>> {
    let mut dirs = Vec::new();
    if fix.aspect_ratio {
        let aspect = if camera.fx != 0.0 {
            camera.fy / camera.fx
        } else {
            1.0
        };
        dirs.push(vec![(0, 1.0), (1, aspect)]);
    } else {
        dirs.push(vec![(0, 1.0)]);
        dirs.push(vec![(1, 1.0)]);
    }
    if !fix.principal_point {
        dirs.push(vec![(2, 1.0)]);
        dirs.push(vec![(3, 1.0)]);
    }
    let names = camera.model.param_names();
    for (i, name) in names.iter().enumerate().skip(4) {
        let fixed =
            (fix.k3 && *name == "k3") || (fix.zero_tangential && (*name == "p1" || *name == "p2"));
        if !fixed {
            dirs.push(vec![(i, 1.0)]);
        }
    }
    dirs
}

/// One residual block of the joint problem.
enum Block {
    Corner {
        view: usize,
        corner: usize,
    },
    Localization {
        station: usize,
    },
    /// The relative odometry from station `from` to station `to`.
    Odometry {
        from: usize,
        to: usize,
        measured: Planar,
    },
    Lift {
        view: usize,
    },
}

/// The joint least-squares problem over [`JointState`].
struct JointProblem<'a> {
    rig: &'a Rig,
    /// Free directions of the intrinsics (empty: the camera is held fixed).
    intrinsics: Vec<Vec<(usize, f64)>>,
    object: Vec<Point3<f64>>,
    views: Vec<&'a ExtrinsicView>,
    view_station: Vec<usize>,
    station_loc: Vec<Planar>,
    noise: NoiseModel,
    corner_sigma: f64,
    /// Each view's corner sigma relative to `corner_sigma` (above 1 for
    /// views that repeat another's geometry, [`crate::repeats`]).
    view_scale: Vec<f64>,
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

    fn intrinsics_offset(&self) -> usize {
        6 + 3 * self.n_stations + self.views.len()
    }
}

impl BlockProblem for JointProblem<'_> {
    type State = JointState;

    fn dimension(&self) -> usize {
        self.intrinsics_offset() + self.intrinsics.len()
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
                let Some(u) = s
                    .camera
                    .project(&(camera_from_board * self.object[corner]).coords)
                else {
                    return false;
                };
                let obs = v.corners[corner].expect("blocks exist only for seen corners");
                let sigma = self.corner_sigma * self.view_scale[view];
                out.push((u.x - obs.x) / sigma);
                out.push((u.y - obs.y) / sigma);
            }
            Block::Localization { station } => {
                let e = &s.stations[station];
                let m = &self.station_loc[station];
                out.push((e.x - m.x) / self.noise.loc_xy_m);
                out.push((e.y - m.y) / self.noise.loc_xy_m);
                out.push(wrap_angle(e.yaw - m.yaw) / self.noise.loc_yaw_rad);
            }
            Block::Odometry { from, to, measured } => {
                let rel = s.stations[from].between(&s.stations[to]);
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
        let io = self.intrinsics_offset();
        for (k, dir) in self.intrinsics.iter().enumerate() {
            for &(i, w) in dir {
                add_to_parameter(&mut n.camera, i, w * d[io + k]);
            }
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
        } else if index < self.intrinsics_offset() {
            n.heights[index - 6 - 3 * self.n_stations] += step;
        } else {
            for &(i, w) in &self.intrinsics[index - self.intrinsics_offset()] {
                add_to_parameter(&mut n.camera, i, w * step);
            }
        }
        n
    }

    /// Poses and heights are of order metres or radians: one small step;
    /// focal lengths and the principal point are pixels (the residuals are
    /// linear in them), distortion coefficients of order 0.1.
    fn step(&self, index: usize) -> f64 {
        let io = self.intrinsics_offset();
        if index < io {
            1e-7
        } else if self.intrinsics[index - io].iter().any(|&(i, _)| i < 4) {
            1e-3
        } else {
            1e-6
        }
    }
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

/// The joint estimators (b) and (d) with the camera's intrinsics held
/// exactly at `camera`: right when the camera is known far better than the
/// session can tell (a camera calibrated on many more views); otherwise the
/// intrinsics' error reaches the mount and its covariance does not say so.
/// The session solve uses [`joint_bundle`]. The initial mount is the
/// average of the per-view PnP estimates.
pub fn joint(
    kind: JointKind,
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    noise: &NoiseModel,
) -> Result<Extrinsic, ExtrinsicError> {
    joint_impl(kind, camera, None, board, rig, views, noise, None).map(|b| b.extrinsic)
}

/// What [`joint_bundle`] estimated: the mount and the intrinsics it was
/// solved with.
#[derive(Debug, Clone)]
pub struct JointBundle {
    /// `base_from_camera` with its covariance, marginal over the intrinsics,
    /// the station poses and the lift heights.
    pub extrinsic: Extrinsic,
    /// The intrinsics refined with the mount (the session's views with
    /// their board poses tied to the rig, the mount and the robot poses).
    pub camera: Camera,
    /// Covariance of the full parameter vector `[fx, fy, cx, cy, dist..]`
    /// of `camera` (zero rows and columns for fixed parameters), marginal
    /// over everything else; `None` when the information is singular.
    pub intrinsics_covariance: Option<DMatrix<f64>>,
}

/// The joint estimators (b) and (d) as one bundle adjustment over the
/// camera's intrinsics (those `fix` leaves free, starting from `camera`,
/// usually the intrinsics-only calibration of the same views), the mount,
/// every station's base pose and every lift height. Each view's board pose
/// is then not free (as in the intrinsics solve) but the rig's board at the
/// lift height seen from the mount on the station's base, so the robot's
/// views constrain the intrinsics too, and the mount's covariance (the
/// marginal of the inverse information) carries the intrinsics'
/// uncertainty instead of treating them as exact. Which views repeat which
/// is searched from their corners ([`joint_bundle_with_repeats`] takes a
/// search made once for several solves).
pub fn joint_bundle(
    kind: JointKind,
    camera: &Camera,
    fix: &FixedParameters,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    noise: &NoiseModel,
) -> Result<JointBundle, ExtrinsicError> {
    joint_impl(kind, camera, Some(fix), board, rig, views, noise, None)
}

/// [`joint_bundle`] with `repeats`, the [`RepeatPairs::find`] of `views`'
/// corners (a session solve searches once for the intrinsics and both
/// bundles). A search of another number of views is not theirs: it is
/// ignored and the views searched afresh.
#[allow(clippy::too_many_arguments)]
pub fn joint_bundle_with_repeats(
    kind: JointKind,
    camera: &Camera,
    fix: &FixedParameters,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    noise: &NoiseModel,
    repeats: Option<&RepeatPairs>,
) -> Result<JointBundle, ExtrinsicError> {
    let repeats = repeats.filter(|r| r.views() == views.len());
    joint_impl(kind, camera, Some(fix), board, rig, views, noise, repeats)
}

#[allow(clippy::too_many_arguments)]
fn joint_impl(
    kind: JointKind,
    camera: &Camera,
    fix: Option<&FixedParameters>,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    noise: &NoiseModel,
    repeats: Option<&RepeatPairs>,
) -> Result<JointBundle, ExtrinsicError> {
    let method = match kind {
        JointKind::Se3 => Method::Se3,
        JointKind::Fused => Method::Fused,
    };
    let mut notes = Vec::new();
    let mut good = Vec::new();
    // Index in `views` of each of `good`.
    let mut good_index = Vec::new();
    let mut initial = Vec::new();
    // Per view: PnP's RMS (px), its corners and its pose information.
    let mut fits = Vec::new();
    for i in usable_indices(views, board, rig, &mut notes) {
        let v = &views[i];
        match board_pose_fit(camera, board, v) {
            Some((cb, rms, n, info)) => {
                initial.push(
                    v.map_from_base.isometry().inverse()
                        * rig.map_from_board(v.lift_height_m)
                        * cb.inverse(),
                );
                fits.push((rms, n, info));
                good.push(v);
                good_index.push(i);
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
    // mount; one far from the consensus of the others is dropped before the
    // joint solve, where it would spread its error over every other view.
    // Far means more than the localization noise allows in x, y and yaw,
    // and, in the directions the rig fixes (z, roll, pitch, tested together
    // as a 5-sigma ellipsoid), more than 1 cm / 1 degree combined with what
    // the view alone can tell: one view's PnP pins its board's tilt loosely
    // (a 0.25 px corner noise leaves about a degree on a small board at a
    // metre, i.e. centimetres of implied height, though tilt and height err
    // together), and a sound view is not an outlier. The noise is the
    // session's (the median PnP fit), not the view's own, so a view that
    // fits badly cannot widen its own tolerance.
    let consensus = median_pose(&initial);
    let tol_xy = 5.0 * noise.loc_xy_m + 0.01;
    let tol_yaw = 5.0 * noise.loc_yaw_rad + 1f64.to_radians();
    let sigma_px = {
        let mut s: Vec<f64> = fits
            .iter()
            .map(|&(rms, n, _)| rms / 2f64.sqrt() * (n as f64 / (n as f64 - 3.0)).sqrt())
            .filter(|s| s.is_finite())
            .collect();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied().unwrap_or(0.0)
    };
    let mut k = 0;
    while k < good.len() {
        let (dt, dr) = transform_error(&initial[k], &consensus);
        // (z, roll, pitch) against the view's own PnP covariance plus the
        // fixed tolerance as a 5-sigma ellipsoid (1 cm, 1 deg, 1 deg).
        let d = Vector3::new(dt.z, dr.x, dr.y);
        let floor = Matrix3::from_diagonal(&Vector3::new(
            (0.01f64 / 5.0).powi(2),
            (1f64.to_radians() / 5.0).powi(2),
            (1f64.to_radians() / 5.0).powi(2),
        ));
        let cov = implied_mount_covariance(&initial[k], &fits[k].2, sigma_px) + floor;
        let mahalanobis = cov
            .try_inverse()
            .map(|inv| (d.transpose() * inv * d)[(0, 0)].sqrt())
            .unwrap_or(0.0);
        let reason = if mahalanobis > 5.0 {
            Some(format!(
                "height differs by {:.1} mm, roll/pitch by {:.2}/{:.2} deg: {:.1} sd beyond what its corners and the rig's tolerance allow",
                dt.z * 1e3,
                dr.x.to_degrees(),
                dr.y.to_degrees(),
                mahalanobis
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
                good_index.remove(k);
                initial.remove(k);
                fits.remove(k);
            }
            _ => k += 1,
        }
    }
    let intrinsics = fix.map_or_else(Vec::new, |f| intrinsic_directions(camera, f));
    let pairs = match repeats {
        Some(r) => r.subset(&good_index),
        None => {
            let corners: Vec<&[Option<Vector2<f64>>]> =
                good.iter().map(|v| v.corners.as_slice()).collect();
            RepeatPairs::find(&corners)
        }
    };
    joint_once(
        kind, method, camera, intrinsics, board, rig, &good, &initial, noise, notes, &pairs,
    )
}

/// The covariance of (z, roll, pitch) (base frame; m, rad) of the mount
/// one view implies,
/// `base_from_camera = map_from_base^-1 * map_from_board * camera_from_board^-1`,
/// from its PnP alone: a left perturbation `[omega, v]` of the board pose
/// (`info`, its information for unit noise, times `sigma_px`) moves the
/// mount's rotation by `-R omega` and its translation by `-R v` (`R` its
/// rotation). Height and tilt are strongly correlated (a tilted board and a
/// shifted one look alike), so they are tested together. Zero when the
/// information is singular.
fn implied_mount_covariance(
    mount: &Isometry3<f64>,
    info: &Matrix6<f64>,
    sigma_px: f64,
) -> Matrix3<f64> {
    let Some(inv) = info.try_inverse() else {
        return Matrix3::zeros();
    };
    let r = mount.rotation.to_rotation_matrix().into_inner();
    let mut big = Matrix6::<f64>::zeros();
    big.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    big.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    let c = big * inv * big.transpose() * sigma_px.powi(2);
    let idx = [5, 0, 1];
    let m = Matrix3::from_fn(|i, j| c[(idx[i], idx[j])]);
    if m.iter().all(|v| v.is_finite()) {
        m
    } else {
        Matrix3::zeros()
    }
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
    intrinsics: Vec<Vec<(usize, f64)>>,
    board: &Board,
    rig: &Rig,
    good: &[&ExtrinsicView],
    initial: &[Isometry3<f64>],
    noise: &NoiseModel,
    mut notes: Vec<String>,
    pairs: &RepeatPairs,
) -> Result<JointBundle, ExtrinsicError> {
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
                        from: anchor,
                        to: s,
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
    let n_intrinsics = intrinsics.len();
    let mut problem = JointProblem {
        rig,
        intrinsics,
        object,
        views: good.to_vec(),
        view_station,
        station_loc: station_loc.clone(),
        noise,
        corner_sigma: noise.corner_px,
        view_scale: vec![1.0; good.len()],
        blocks: Vec::new(),
        params: Vec::new(),
        n_stations,
    };
    problem.params = blocks
        .iter()
        .map(|b| match *b {
            Block::Corner { view, .. } => {
                let so = problem.station_offset(problem.view_station[view]);
                let io = problem.intrinsics_offset();
                [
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
                .into_iter()
                .chain(io..io + n_intrinsics)
                .collect()
            }
            Block::Localization { station } => {
                let so = problem.station_offset(station);
                vec![so, so + 1, so + 2]
            }
            Block::Odometry { from, to, .. } => {
                let a = problem.station_offset(from);
                let b = problem.station_offset(to);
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
        camera: *camera,
    };
    // Huber at 3 sigma on each corner's whitened residual (lsq's residuals are
    // whitened, so the loss's parameter is in sigmas although it is named px).
    let loss = RobustLoss::Huber { threshold_px: 3.0 };
    let mut sol = lsq::solve(&problem, state0, loss, 100)
        .ok_or_else(|| ExtrinsicError::SolveFailed("no finite cost".into()))?;
    // Re-weight the corners by the noise the fit shows, so priors and
    // reprojections are balanced by what the data say, then solve again.
    // A fit weighted with a wrong corner noise leaves residuals that are
    // not the noise either (a too-large starting sigma lets the priors pull
    // the corners off), so this repeats until the noise settles.
    let corners = problem
        .blocks
        .iter()
        .filter(|b| matches!(b, Block::Corner { .. }))
        .count();
    let dof = (2 * corners) as f64 - 6.0 - good.len() as f64 - n_intrinsics as f64;
    let mut fitted_sigma = problem.corner_sigma;
    for _ in 0..5 {
        let reproj_sq =
            reprojection_sum_squares(&problem, &sol.state) * problem.corner_sigma.powi(2);
        fitted_sigma = (reproj_sq / dof.max(1.0)).sqrt();
        if !(fitted_sigma.is_finite()
            && fitted_sigma > 1e-6
            && ((fitted_sigma / problem.corner_sigma) - 1.0).abs() > 0.02)
        {
            break;
        }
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
    if let Some(effect) = repeat_design_effect(&problem, &sol.state, pairs) {
        notes.push(effect.note());
        problem.view_scale = effect.view_scale;
        sol = lsq::solve(&problem, sol.state, loss, 100)
            .ok_or_else(|| ExtrinsicError::SolveFailed("no finite cost".into()))?;
    }
    notes.push("the rig's pose in the map is not refined: a common shift of the rig and every base pose is invisible to the cameras, so it is only as known as the map".into());
    let x = sol.state.base_from_camera;
    let refined = sol.state.camera;
    let mut intrinsics_covariance = None;
    if n_intrinsics > 0 {
        let p = camera.params();
        let q = refined.params();
        let names = camera.model.param_names();
        let moved: Vec<String> = (0..4)
            .map(|i| format!("{} {:.2} -> {:.2}", names[i], p[i], q[i]))
            .collect();
        notes.push(format!(
            "intrinsics ({n_intrinsics} free parameters) refined with the mount, every view's board pose tied to the rig, the mount and its station's base pose: {}; the covariance is marginal over them",
            moved.join(", ")
        ));
    }
    let (covariance, std_dev) = match &sol.covariance {
        Some(c) => {
            let c6 = Matrix6::from_fn(|i, j| c[(i, j)]);
            if n_intrinsics > 0 {
                let np = camera.model.param_len();
                let io = problem.intrinsics_offset();
                let mut m = DMatrix::zeros(np, n_intrinsics);
                for (k, dir) in problem.intrinsics.iter().enumerate() {
                    for &(i, w) in dir {
                        m[(i, k)] = w;
                    }
                }
                let ci = c.view((io, io), (n_intrinsics, n_intrinsics)).into_owned();
                intrinsics_covariance = Some(&m * ci * m.transpose());
            }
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
    Ok(JointBundle {
        extrinsic: Extrinsic {
            parent: "base".into(),
            child: "camera".into(),
            method,
            parent_from_child: x,
            covariance,
            std_dev,
            notes,
        },
        camera: refined,
        intrinsics_covariance,
    })
}

/// [`crate::repeats`] of the problem's views at a state, `pairs` the
/// search of their corners.
fn repeat_design_effect(
    p: &JointProblem<'_>,
    s: &JointState,
    pairs: &RepeatPairs,
) -> Option<Repeats> {
    let mut residual: Vec<Vec<Option<Vector2<f64>>>> =
        vec![vec![None; p.object.len()]; p.views.len()];
    let mut buf = Vec::new();
    for (b, block) in p.blocks.iter().enumerate() {
        if let Block::Corner { view, corner } = *block {
            buf.clear();
            if p.residuals(s, b, &mut buf) {
                let sigma = p.corner_sigma * p.view_scale[view];
                residual[view][corner] = Some(Vector2::new(buf[0], buf[1]) * sigma);
            }
        }
    }
    let residual: Vec<&[Option<Vector2<f64>>]> = residual.iter().map(|r| r.as_slice()).collect();
    pairs.repeats(s.camera.fx, &residual)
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

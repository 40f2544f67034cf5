//! Partial views labelled from the session's own pose prior.
//!
//! A view whose board is partly out of the image comes back from the
//! detector as an unlabelled grid ([`crate::GridRecord`]). At a waypoint the
//! robot has also taken full views, so the board's pose at the partial view
//! is predictable: the full view's board pose (planar PnP with the
//! intrinsics), the mount (the se3 estimate from every full view), the lift
//! heights (the rig moves the board along its axis) and the relative wheel
//! odometry between the two stops. [`label_partial_views`] projects the
//! board's corners through that prediction, with an uncertainty in pixels
//! propagated from the odometry, the lift and the mount's standard
//! deviations, and hands the grid to `rigcal_detect::label_with_hint`,
//! which labels it only when the prediction singles out one labelling.
//! Labelled views join the camera's views; refusals go to the notes.
//!
//! Key design decision: the prediction is relative to a full view at the
//! same waypoint, never through the map: localization noise (centimetres,
//! half a degree) cancels, and only the turn's odometry (a millimetre, a
//! twentieth of a degree) and the mount's small error rotated by the turn
//! remain.

use nalgebra::Vector2;
use rigcal_math::calibrate::{calibrate_with_repeats, CalibrationOptions, ViewObservation};
use rigcal_math::extrinsics::{self, ExtrinsicView, JointKind};
use rigcal_math::pnp::planar_pose;
use rigcal_math::repeats::RepeatPairs;
use rigcal_math::{Board, Camera};

use crate::{CameraViews, Scene};

/// The smallest hint uncertainty, pixels: the corners' own noise and the
/// model's residual error at the image rim.
const MIN_SIGMA_PX: f64 = 1.0;

/// Labels `cv`'s unlabelled grids from the pose prior, adds the labelled
/// views to `cv` (all views and extrinsic views, in frame order) and says
/// in `notes` what was labelled and what was refused, and why. Without a
/// grid with robot context it does nothing; `camera` names the camera in
/// the notes.
pub(crate) fn label_partial_views(
    camera: &str,
    board: &Board,
    scene: &Scene,
    cv: &mut CameraViews,
    options: &CalibrationOptions,
    notes: &mut Vec<String>,
) {
    let candidates: Vec<usize> = (0..cv.unlabelled.len())
        .filter(|&i| cv.unlabelled[i].context.is_some())
        .collect();
    let without_context = cv.unlabelled.len() - candidates.len();
    if without_context > 0 {
        notes.push(format!(
            "camera {camera}: {without_context} partial view(s) the detector could not label alone had no waypoint, localization or lift height: not labelled"
        ));
    }
    if candidates.is_empty() {
        return;
    }
    let n = candidates.len();
    let not_labelled = |why: String| {
        format!("camera {camera}: {n} partial view(s) the detector could not label alone were not labelled: {why}")
    };
    let Ok(board_size) = rigcal_detect::BoardSize::new(board.cols(), board.rows()) else {
        notes.push(not_labelled(format!(
            "the detector cannot label a {}x{} board",
            board.cols(),
            board.rows()
        )));
        return;
    };
    let views: Vec<ViewObservation> = cv.all.iter().map(|(_, v)| v.clone()).collect();
    // One search of which full views repeat which, for both solves.
    let corners: Vec<&[Option<Vector2<f64>>]> =
        views.iter().map(|v| v.corners.as_slice()).collect();
    let pairs = RepeatPairs::find(&corners);
    let intrinsics =
        match calibrate_with_repeats(board, cv.image_size, &views, options, Some(&pairs)) {
            Ok(c) => c.camera,
            Err(e) => {
                notes.push(not_labelled(format!(
                    "no intrinsics from the full views: {e}"
                )));
                return;
            }
        };
    let bundle = match extrinsics::joint_bundle_with_repeats(
        JointKind::Se3,
        &intrinsics,
        &options.fix,
        board,
        &scene.rig,
        &cv.views,
        &scene.noise,
        crate::solve::extrinsic_view_pairs(&pairs, cv).as_ref(),
    ) {
        Ok(b) => b,
        Err(e) => {
            notes.push(not_labelled(format!(
                "no se3 mount from the full views: {e}"
            )));
            return;
        }
    };
    let prior = Prior {
        camera: &bundle.camera,
        base_from_camera: bundle.extrinsic.parent_from_child,
        mount_rot_rad: [
            bundle.extrinsic.std_dev.roll_deg,
            bundle.extrinsic.std_dev.pitch_deg,
            bundle.extrinsic.std_dev.yaw_deg,
        ]
        .iter()
        .map(|d| d.unwrap_or(1.0).to_radians())
        .fold(0.0, f64::max),
        mount_xy_m: [bundle.extrinsic.std_dev.x_mm, bundle.extrinsic.std_dev.y_mm]
            .iter()
            .map(|d| d.unwrap_or(20.0) * 1e-3)
            .fold(0.0, f64::max),
    };
    let mut labelled = Vec::new();
    let mut refused = Vec::new();
    for &i in &candidates {
        let u = &cv.unlabelled[i];
        let ctx = u.context.as_ref().expect("filtered above");
        let hint = match prior.hint(board, scene, &cv.views, ctx) {
            Ok(h) => h,
            Err(why) => {
                refused.push(format!("{}: {why}", u.name));
                continue;
            }
        };
        match rigcal_detect::label_with_hint(&u.grid.to_detector(), board_size, &hint) {
            Ok(corners) => {
                let mut full: Vec<Option<Vector2<f64>>> = vec![None; board.corner_count()];
                for c in &corners {
                    full[c.row * board.cols() + c.col] = Some(Vector2::new(c.x, c.y));
                }
                labelled.push((u.frame_seq, u.name.clone(), ctx.clone(), full));
            }
            Err(why) => refused.push(format!(
                "{}: {why} (hint sigma {:.1} px)",
                u.name, hint.sigma_px
            )),
        }
    }
    let added = labelled.len();
    for (seq, name, ctx, corners) in labelled {
        cv.all.push((
            seq,
            ViewObservation {
                name: name.clone(),
                corners: corners.clone(),
            },
        ));
        cv.views.push(ExtrinsicView { corners, ..ctx });
        cv.frame_seq.push(seq);
    }
    if added > 0 {
        // Frame order, as the detector saw them.
        cv.all.sort_by_key(|(seq, _)| *seq);
        let mut order: Vec<usize> = (0..cv.views.len()).collect();
        order.sort_by_key(|&k| cv.frame_seq[k]);
        cv.views = order.iter().map(|&k| cv.views[k].clone()).collect();
        cv.frame_seq = order.iter().map(|&k| cv.frame_seq[k]).collect();
    }
    notes.push(format!(
        "camera {camera}: {added} of {n} partial view(s) the detector could not label alone were labelled from the pose prior (a full view at the same waypoint, the se3 mount, the lift and the turn's odometry)"
    ));
    for r in refused {
        notes.push(format!("camera {camera}: partial view {r}; not used"));
    }
}

/// What the prediction of a partial view's board needs from the full views.
struct Prior<'a> {
    camera: &'a Camera,
    base_from_camera: nalgebra::Isometry3<f64>,
    /// The mount's largest rotation standard deviation, radians.
    mount_rot_rad: f64,
    /// The mount's larger horizontal standard deviation, metres.
    mount_xy_m: f64,
}

impl Prior<'_> {
    /// The predicted corners of the partial view `ctx` from the full view
    /// at its waypoint nearest in lift height (then in heading), with
    /// their uncertainty.
    fn hint(
        &self,
        board: &Board,
        scene: &Scene,
        full: &[ExtrinsicView],
        ctx: &ExtrinsicView,
    ) -> Result<rigcal_detect::LabellingHint, String> {
        let odom_u = ctx.odom_from_base.ok_or("no odometry pose at its stop")?;
        let reference = full
            .iter()
            .filter(|v| v.waypoint == ctx.waypoint && v.odom_from_base.is_some())
            .min_by(|a, b| {
                let key = |v: &ExtrinsicView| {
                    let o = v.odom_from_base.expect("filtered");
                    (
                        (v.lift_height_m - ctx.lift_height_m).abs(),
                        o.between(&odom_u).yaw.abs(),
                    )
                };
                key(a)
                    .partial_cmp(&key(b))
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .ok_or("no full view with odometry at its waypoint")?;
        let (object, pixels): (Vec<_>, Vec<_>) = reference
            .corners
            .iter()
            .enumerate()
            .filter_map(|(k, p)| {
                p.map(|p| (board.object_point(k / board.cols(), k % board.cols()), p))
            })
            .unzip();
        let pose = planar_pose(self.camera, &object, &pixels)
            .map_err(|e| format!("the board pose of full view {}: {e}", reference.name))?;
        let odom_f = reference.odom_from_base.expect("filtered");
        // base_f <- board at the full view's lift height, moved along the
        // rig's lift axis to the partial view's height.
        let base_f_from_board = self.base_from_camera
            * pose.camera_from_board
            * scene.rig.map_from_board(reference.lift_height_m).inverse()
            * scene.rig.map_from_board(ctx.lift_height_m);
        let base_f_from_base_u = odom_f.between(&odom_u);
        let camera_from_board =
            (base_f_from_base_u.isometry() * self.base_from_camera).inverse() * base_f_from_board;
        let predicted: Vec<Option<[f64; 2]>> = board
            .object_points()
            .iter()
            .map(|p| {
                let pc = (camera_from_board * p).coords;
                (pc.z > 0.0)
                    .then(|| self.camera.project(&pc))
                    .flatten()
                    .map(|u| [u.x, u.y])
            })
            .collect();
        let range_m = (camera_from_board * board.centre()).coords.z;
        if !(range_m.is_finite() && range_m > 0.0) {
            return Err("the predicted board is behind the camera".into());
        }
        // 1-sigma pixel error of the prediction: the turn's odometry, the
        // lift, the mount's error swung by the turn, and the full view's fit.
        let f = self.camera.camera_matrix()[(0, 0)];
        let turn = base_f_from_base_u.yaw.abs();
        let n = &scene.noise;
        let terms = [
            MIN_SIGMA_PX,
            pose.rms_px,
            f * n.odom_yaw_rad,
            f * n.odom_xy_m / range_m,
            f * 2.0 * n.lift_m / range_m,
            f * turn * self.mount_rot_rad,
            f * turn * self.mount_xy_m / range_m,
        ];
        let sigma_px = terms.iter().map(|t| t * t).sum::<f64>().sqrt();
        Ok(rigcal_detect::LabellingHint {
            predicted,
            sigma_px,
        })
    }
}

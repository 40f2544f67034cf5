//! The initial camera and view poses the Levenberg-Marquardt solve starts
//! from.
//!
//! Contract: [`initial_camera_and_poses`] returns a camera of the requested
//! model with the fixed parameters already at their held values, every
//! view's `camera_from_board` for it, and the `fy / fx` ratio a fixed
//! aspect holds; or [`CalibrationError::InitializationFailed`] naming what
//! had no solution. Given [`CalibrationOptions::initial`], that camera
//! (in the requested model) is the start, with only the held parameters
//! adjusted and no distortion estimate of its own.
//!
//! Design: Zhang's closed form from the views' homographies first; when it
//! gives no physical camera, a focal sweep with the principal point at the
//! image centre (and a [`CalibrationWarning::ClosedFormFallback`]). Radial
//! distortion then starts from Zhang's linear least squares for `k1, k2`
//! (not for Kannala-Brandt, whose coefficients are of another form),
//! discarded when wild.

use nalgebra::{Matrix3, Vector2};

use super::lm::SolverView;
use super::{CalibrationError, CalibrationOptions, CalibrationWarning, ViewObservation};
use crate::camera::{Camera, CameraModel};
use crate::zhang::{self, InitMethod};

/// The initial camera, how it was found, and the aspect ratio `fy / fx` a
/// fixed aspect holds (1 unless an initial camera is given); sets every
/// solver view's pose. `homographies[i]` is `solver_views[i]`'s board-to-image
/// homography; `views` are the caller's inputs (for names in errors).
pub(super) fn initial_camera_and_poses(
    solver_views: &mut [SolverView],
    homographies: &[Matrix3<f64>],
    views: &[ViewObservation],
    image_size: [u32; 2],
    options: &CalibrationOptions,
    warnings: &mut Vec<CalibrationWarning>,
) -> Result<(Camera, InitMethod, f64), CalibrationError> {
    let model = options.model;
    let (mut camera, init) = match options.initial {
        Some(c) => (c.with_model(model), InitMethod::Provided),
        None => {
            let (k, method) = match zhang::initial_intrinsics(homographies, image_size) {
                Some(found) => found,
                None => {
                    let pairs: Vec<_> = solver_views
                        .iter()
                        .map(|v| {
                            (
                                v.corners.iter().map(|c| c.1).collect(),
                                v.corners.iter().map(|c| c.2).collect(),
                            )
                        })
                        .collect();
                    let k = zhang::focal_sweep(&pairs, image_size).ok_or_else(|| {
                        CalibrationError::InitializationFailed(
                            "no focal length gives a board pose for the views".into(),
                        )
                    })?;
                    (k, InitMethod::FocalSweep)
                }
            };
            if method != InitMethod::Zhang {
                warnings.push(CalibrationWarning::ClosedFormFallback);
            }
            let mut c = Camera::from_params(model, &vec![0.0; model.param_len()])
                .expect("zero params are finite");
            c.fx = k.fx;
            c.fy = k.fy;
            c.cx = k.cx;
            c.cy = k.cy;
            (c, method)
        }
    };
    if options.fix.principal_point && options.initial.is_none() {
        camera.cx = (image_size[0] as f64 - 1.0) * 0.5;
        camera.cy = (image_size[1] as f64 - 1.0) * 0.5;
    }
    let aspect = if options.initial.is_some() {
        camera.fy / camera.fx
    } else {
        1.0
    };
    if options.fix.aspect_ratio {
        let f = 0.5 * (camera.fx + camera.fy / aspect);
        camera.fx = f;
        camera.fy = f * aspect;
    }
    if options.fix.zero_tangential && model.has_tangential() {
        camera.distortion[2] = 0.0;
        camera.distortion[3] = 0.0;
    }
    let k = camera.camera_matrix();
    for (sv, h) in solver_views.iter_mut().zip(homographies) {
        sv.pose = zhang::pose_from_homography(&k, h).ok_or_else(|| {
            CalibrationError::InitializationFailed(format!(
                "view '{}' has no pose for the initial intrinsics",
                views[sv.input_index].name
            ))
        })?;
    }
    if options.initial.is_none() && model != CameraModel::KannalaBrandt4 {
        init_radial_distortion(&mut camera, solver_views);
    }
    Ok((camera, init, aspect))
}

/// Zhang's linear least squares for k1, k2 with the initial poses.
fn init_radial_distortion(camera: &mut Camera, views: &[SolverView]) {
    let mut samples = Vec::new();
    for v in views {
        for (_, o, px) in &v.corners {
            let pc = v.pose * o;
            if pc.z <= 0.0 {
                continue;
            }
            let n = Vector2::new(pc.x / pc.z, pc.y / pc.z);
            let ideal = Vector2::new(camera.fx * n.x + camera.cx, camera.fy * n.y + camera.cy);
            samples.push((n, ideal, *px));
        }
    }
    let [k1, k2] = zhang::radial_distortion_init(&samples, camera.cx, camera.cy);
    // A wild linear estimate (e.g. from a near-degenerate set) is worse than none.
    if k1.abs() < 2.0 && k2.abs() < 10.0 {
        camera.distortion[0] = k1;
        camera.distortion[1] = k2;
    }
}

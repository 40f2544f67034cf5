//! Planar PnP: the pose of a board seen by a calibrated camera.
//!
//! The observed pixels are undistorted to normalized coordinates, a
//! homography board-plane -> normalized image is estimated and decomposed
//! (`K = I`), and the pose is refined by Levenberg-Marquardt on the pixel
//! reprojection error with the left-perturbation parameterization of
//! CONVENTIONS.md.
//!
//! ```
//! use nalgebra::{Isometry3, Vector3, Vector2};
//! use rigcal_math::{pnp, Board, Camera};
//! let cam = Camera::brown5(900.0, 900.0, 640.0, 360.0, [-0.2, 0.05, 0.0, 0.0, 0.0]);
//! let board = Board::new(9, 6, 0.03).unwrap();
//! let truth = Isometry3::new(Vector3::new(-0.1, -0.07, 0.6), Vector3::new(0.2, -0.3, 0.05));
//! let obj = board.object_points();
//! let px: Vec<Vector2<f64>> = obj.iter().map(|p| cam.project(&(truth * p).coords).unwrap()).collect();
//! let est = pnp::planar_pose(&cam, &obj, &px).unwrap();
//! assert!((est.camera_from_board.translation.vector - truth.translation.vector).norm() < 1e-9);
//! ```

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Vector2, Vector6};

use crate::camera::Camera;
use crate::homography::{self, HomographyError};
use crate::so3::{perturb_left, skew};
use crate::zhang::pose_from_homography;

/// Why a board pose could not be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PnpError {
    /// An object point has `z != 0`.
    #[error("the object points must be planar with z = 0")]
    NotPlanar,
    /// The board-to-image homography could not be estimated.
    #[error(transparent)]
    Homography(#[from] HomographyError),
    /// A pixel has no viewing ray under the camera's distortion.
    #[error("a corner at pixel ({u:.2}, {v:.2}) cannot be undistorted with this camera")]
    Unprojectable {
        /// The pixel's column.
        u: f64,
        /// The pixel's row.
        v: f64,
    },
    /// The homography gives no pose with the board in front of the camera.
    #[error("the homography does not decompose into a pose in front of the camera")]
    NoPose,
}

/// A board pose with its fit.
#[derive(Debug, Clone, Copy)]
pub struct PlanarPose {
    /// Maps board points (metres) into the camera frame.
    pub camera_from_board: Isometry3<f64>,
    /// RMS reprojection error, pixels (OpenCV's definition).
    pub rms_px: f64,
}

/// The pose of a planar (z = 0) set of object points from their pixels.
pub fn planar_pose(
    camera: &Camera,
    object: &[Point3<f64>],
    pixels: &[Vector2<f64>],
) -> Result<PlanarPose, PnpError> {
    if object.iter().any(|p| p.z.abs() > 1e-12) {
        return Err(PnpError::NotPlanar);
    }
    let plane: Vec<Vector2<f64>> = object.iter().map(|p| Vector2::new(p.x, p.y)).collect();
    let mut normalized = Vec::with_capacity(pixels.len());
    for px in pixels {
        let ray = camera
            .unproject(px)
            .map_err(|_| PnpError::Unprojectable { u: px.x, v: px.y })?;
        if ray.z <= 0.0 {
            return Err(PnpError::Unprojectable { u: px.x, v: px.y });
        }
        normalized.push(Vector2::new(ray.x / ray.z, ray.y / ray.z));
    }
    let h = homography::estimate(&plane, &normalized)?;
    let initial = pose_from_homography(&Matrix3::identity(), &h).ok_or(PnpError::NoPose)?;
    let (pose, rms) = refine_pose(camera, object, pixels, &initial);
    Ok(PlanarPose {
        camera_from_board: pose,
        rms_px: rms,
    })
}

fn reprojection_cost(
    camera: &Camera,
    object: &[Point3<f64>],
    pixels: &[Vector2<f64>],
    pose: &Isometry3<f64>,
) -> f64 {
    object
        .iter()
        .zip(pixels)
        .map(|(p, q)| match camera.project(&(pose * p).coords) {
            Some(u) => (q - u).norm_squared(),
            None => 1e12,
        })
        .sum()
}

/// Levenberg-Marquardt on the pose alone (camera fixed). Returns the pose and
/// its RMS reprojection error.
pub fn refine_pose(
    camera: &Camera,
    object: &[Point3<f64>],
    pixels: &[Vector2<f64>],
    initial: &Isometry3<f64>,
) -> (Isometry3<f64>, f64) {
    let mut pose = *initial;
    let mut cost = reprojection_cost(camera, object, pixels, &pose);
    let mut lambda = 1e-3;
    for _ in 0..100 {
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for (p, q) in object.iter().zip(pixels) {
            let Some((pixel, jp)) = reprojection_jacobian(camera, &pose, p) else {
                continue;
            };
            jtj += jp.transpose() * jp;
            jtr += jp.transpose() * (q - pixel);
        }
        let mut improved = false;
        for _ in 0..12 {
            let mut a = jtj;
            for i in 0..6 {
                a[(i, i)] *= 1.0 + lambda;
                a[(i, i)] += 1e-15;
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = perturb_left(&pose, &step);
            let c = reprojection_cost(camera, object, pixels, &cand);
            if c < cost {
                improved = (cost - c) > 1e-15 * cost.max(1e-300) && step.norm() > 1e-14;
                pose = cand;
                cost = c;
                lambda = (lambda * 0.2).max(1e-10);
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let rms = (cost / object.len().max(1) as f64).sqrt();
    (pose, rms)
}

/// The information matrix `J^T J` of a board pose for unit pixel noise:
/// the Jacobian of every corner's reprojection with respect to a left
/// perturbation `[omega, v]` of `pose` (rotation, then translation, in the
/// camera frame, as [`refine_pose`] steps). `sigma^2 * inverse` is the
/// pose's covariance for corners of noise `sigma` per coordinate.
pub fn pose_information(
    camera: &Camera,
    object: &[Point3<f64>],
    pose: &Isometry3<f64>,
) -> Matrix6<f64> {
    object
        .iter()
        .filter_map(|p| reprojection_jacobian(camera, pose, p))
        .fold(Matrix6::zeros(), |jtj, (_, jp)| jtj + jp.transpose() * jp)
}

/// A board point's pixel under `pose` and the pixel's Jacobian with respect
/// to a left perturbation `[omega, v]` of the pose; `None` when the point
/// does not project.
fn reprojection_jacobian(
    camera: &Camera,
    pose: &Isometry3<f64>,
    p: &Point3<f64>,
) -> Option<(Vector2<f64>, nalgebra::Matrix2x6<f64>)> {
    let pc = (pose * p).coords;
    let j = camera.project_with_jacobian(&pc)?;
    let mut jp = nalgebra::Matrix2x6::<f64>::zeros();
    jp.fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&(j.d_point * -skew(&pc)));
    jp.fixed_view_mut::<2, 3>(0, 3).copy_from(&j.d_point);
    Some((j.pixel, jp))
}

//! Undistortion and rectification maps: for every pixel of the output
//! image, where to sample the camera's image.
//!
//! [`rectify_map`] is OpenCV's `initUndistortRectifyMap` for every camera
//! model rigcal fits: an output pixel `(u, v)` is the ray
//! `R^T * K'^-1 * (u, v, 1)` of the rectified (or just undistorted) camera
//! `K'` rotated by `R`, and the map holds where the calibrated camera
//! projects that ray. With `R = I` and `K' = K` it is `cv2.undistort`'s
//! map; with a stereo rectification's `R1`, `P1` it is the left camera's
//! rectification map.

use nalgebra::{Matrix3, Vector3};

use crate::{Camera, MathError};

/// Where each output pixel samples the source image (OpenCV pixel
/// convention: the centre of the top-left pixel is `(0, 0)`).
#[derive(Debug, Clone, PartialEq)]
pub struct RemapTable {
    /// Output width in pixels.
    pub width: usize,
    /// Output height in pixels.
    pub height: usize,
    /// Row-major source coordinates, `width * height` pairs `[x, y]`;
    /// `[NaN, NaN]` where the ray is behind the camera (nothing to sample).
    pub source: Vec<[f32; 2]>,
}

impl RemapTable {
    /// The source coordinate of output pixel `(u, v)`.
    pub fn at(&self, u: usize, v: usize) -> [f32; 2] {
        self.source[v * self.width + u]
    }
}

/// The map of a camera seen through the rectifying rotation `r`
/// (`rectified_from_camera`, OpenCV's `R1`/`R2`) and the new camera matrix
/// `new_k` (the left 3x3 of `P1`/`P2`, or the camera's own `K` to undistort
/// only), for an output of `width x height` pixels.
///
/// Errors when `new_k` is not invertible or an output size is zero or
/// larger than 32768 on a side.
pub fn rectify_map(
    camera: &Camera,
    r: &Matrix3<f64>,
    new_k: &Matrix3<f64>,
    width: usize,
    height: usize,
) -> Result<RemapTable, MathError> {
    if width == 0 || height == 0 || width > 32_768 || height > 32_768 {
        return Err(MathError::InvalidCamera(format!(
            "an undistortion map of {width}x{height} pixels"
        )));
    }
    let inv_k = new_k
        .try_inverse()
        .filter(|m| m.iter().all(|v| v.is_finite()))
        .ok_or_else(|| {
            MathError::InvalidCamera("the new camera matrix is not invertible".into())
        })?;
    // camera_from_rectified, applied to the rectified camera's rays.
    let m = r.transpose() * inv_k;
    let mut source = Vec::with_capacity(width * height);
    for v in 0..height {
        for u in 0..width {
            let ray = m * Vector3::new(u as f64, v as f64, 1.0);
            let p = camera
                .project(&ray)
                .map_or([f32::NAN; 2], |p| [p.x as f32, p.y as f32]);
            source.push(p);
        }
    }
    Ok(RemapTable {
        width,
        height,
        source,
    })
}

/// The map that undistorts an image of `camera` and keeps its camera
/// matrix (what `cv2.undistort(image, K, D)` samples).
pub fn undistort_map(
    camera: &Camera,
    width: usize,
    height: usize,
) -> Result<RemapTable, MathError> {
    rectify_map(
        camera,
        &Matrix3::identity(),
        &camera.camera_matrix(),
        width,
        height,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn an_undistortion_map_samples_where_the_camera_projects_the_pinhole_ray() {
        let cam = Camera::brown5(
            500.0,
            502.0,
            319.0,
            241.0,
            [-0.28, 0.09, 0.001, -0.0005, 0.0],
        );
        let map = undistort_map(&cam, 640, 480).unwrap();
        for &(u, v) in &[(0usize, 0usize), (639, 479), (100, 300), (319, 241)] {
            let ray = Vector3::new((u as f64 - 319.0) / 500.0, (v as f64 - 241.0) / 502.0, 1.0);
            let p = cam.project(&ray).unwrap();
            let s = map.at(u, v);
            assert!((s[0] as f64 - p.x).abs() < 1e-3 && (s[1] as f64 - p.y).abs() < 1e-3);
        }
        // The principal point does not move.
        let c = map.at(319, 241);
        assert!((c[0] - 319.0).abs() < 1e-4 && (c[1] - 241.0).abs() < 1e-4);
    }

    #[test]
    fn a_map_inverts_the_distortion() {
        // Undistorted pixel -> sampled source pixel -> unproject gives back
        // the undistorted pixel's ray.
        let cam = Camera::kb4(400.0, 400.0, 320.0, 240.0, [0.02, -0.01, 0.003, -0.001]);
        let map = undistort_map(&cam, 640, 480).unwrap();
        let s = map.at(50, 60);
        let ray = cam
            .unproject(&Vector2::new(s[0] as f64, s[1] as f64))
            .unwrap();
        let back = Vector2::new(400.0 * ray.x / ray.z + 320.0, 400.0 * ray.y / ray.z + 240.0);
        assert!((back - Vector2::new(50.0, 60.0)).norm() < 1e-2, "{back}");
    }

    #[test]
    fn a_rotated_rectification_samples_behind_the_camera_as_nothing() {
        let cam = Camera::brown5(300.0, 300.0, 160.0, 120.0, [0.0; 5]);
        // Turned 180 degrees about y: every ray points backwards.
        let r = *nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI)
            .matrix();
        let map = rectify_map(&cam, &r, &cam.camera_matrix(), 320, 240).unwrap();
        assert!(map.at(160, 120)[0].is_nan());
        assert!(rectify_map(&cam, &r, &Matrix3::zeros(), 320, 240).is_err());
        assert!(undistort_map(&cam, 0, 240).is_err());
    }
}

//! Camera models: pinhole with Brown-Conrady (`brown5`), rational (`brown8`)
//! or Kannala-Brandt fisheye (`kb4`) distortion.
//!
//! A point `P = (X, Y, Z)` in the camera frame (x right, y down, z forward)
//! projects as
//!
//! ```text
//! x = X / Z, y = Y / Z                        (normalized coordinates)
//! (xd, yd) = distort(x, y)                    (model specific, below)
//! u = fx * xd + cx,  v = fy * yd + cy         (pixels; centre of the top-left pixel is (0, 0))
//! ```
//!
//! * `brown5` (OpenCV `k1 k2 p1 p2 k3`), with `r2 = x^2 + y^2`:
//!   `xd = x R + 2 p1 x y + p2 (r2 + 2 x^2)`, `yd = y R + p1 (r2 + 2 y^2) + 2 p2 x y`,
//!   `R = 1 + k1 r2 + k2 r2^2 + k3 r2^3`.
//! * `brown8` (OpenCV rational, `k1 k2 p1 p2 k3 k4 k5 k6`): the same with
//!   `R = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)`.
//! * `kb4` (OpenCV fisheye, `k1 k2 k3 k4`): `r = sqrt(x^2 + y^2)`, `theta = atan(r)`,
//!   `theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`,
//!   `(xd, yd) = (theta_d / r) (x, y)`.
//!
//! The parameter vector of a camera is `[fx, fy, cx, cy, distortion...]` in
//! that order (see [`Camera::params`]); Jacobians are with respect to it.
//! Skew is always zero (as in OpenCV's default).
//!
//! ```
//! use nalgebra::Vector3;
//! use rigcal_math::Camera;
//! let cam = Camera::brown5(900.0, 900.0, 640.0, 360.0, [-0.28, 0.07, 0.0, 0.0, 0.0]);
//! let px = cam.project(&Vector3::new(0.1, -0.05, 1.0)).unwrap();
//! let ray = cam.unproject(&px).unwrap();
//! assert!((ray / ray.z - Vector3::new(0.1, -0.05, 1.0)).norm() < 1e-9);
//! ```

use nalgebra::{Matrix2, Matrix2x3, SMatrix, Vector2, Vector3};

use crate::MathError;

/// Largest parameter count of any model (`brown8`: 4 + 8).
pub const MAX_PARAMS: usize = 12;

pub use rigcal_camera_model::CameraModel;

/// A camera: model, focal lengths, principal point and distortion
/// coefficients (OpenCV order; only the first `model.distortion_len()` are used).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The projection and distortion model.
    pub model: CameraModel,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (OpenCV convention: centre of the top-left pixel is 0).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion coefficients in OpenCV order, zero-padded past the model's count.
    pub distortion: [f64; 8],
}

/// Projection of one point with its Jacobians.
#[derive(Debug, Clone, Copy)]
pub struct ProjectionJacobian {
    /// The pixel.
    pub pixel: Vector2<f64>,
    /// d pixel / d point (camera frame).
    pub d_point: Matrix2x3<f64>,
    /// d pixel / d params; only the first `model.param_len()` columns are meaningful.
    pub d_params: SMatrix<f64, 2, MAX_PARAMS>,
}

/// Normalized coordinates below this depth are treated as behind the camera.
const MIN_DEPTH: f64 = 1e-9;
/// Iteration cap and tolerance (normalized units) of the undistortion.
const UNDISTORT_MAX_ITERATIONS: usize = 100;
const UNDISTORT_TOLERANCE: f64 = 1e-13;

impl Camera {
    /// A camera from its parameter vector `[fx, fy, cx, cy, dist...]`.
    pub fn from_params(model: CameraModel, params: &[f64]) -> Result<Self, MathError> {
        if params.len() != model.param_len() {
            return Err(MathError::InvalidCamera(format!(
                "model {model} takes {} parameters, got {}",
                model.param_len(),
                params.len()
            )));
        }
        if params.iter().any(|p| !p.is_finite()) {
            return Err(MathError::InvalidCamera(
                "camera parameters must be finite".into(),
            ));
        }
        let mut distortion = [0.0; 8];
        distortion[..model.distortion_len()].copy_from_slice(&params[4..]);
        Ok(Self {
            model,
            fx: params[0],
            fy: params[1],
            cx: params[2],
            cy: params[3],
            distortion,
        })
    }

    /// A Brown-Conrady camera with `[k1, k2, p1, p2, k3]`.
    pub fn brown5(fx: f64, fy: f64, cx: f64, cy: f64, dist: [f64; 5]) -> Self {
        let mut distortion = [0.0; 8];
        distortion[..5].copy_from_slice(&dist);
        Self {
            model: CameraModel::Brown5,
            fx,
            fy,
            cx,
            cy,
            distortion,
        }
    }

    /// A rational-model camera with `[k1, k2, p1, p2, k3, k4, k5, k6]`.
    pub fn brown8(fx: f64, fy: f64, cx: f64, cy: f64, dist: [f64; 8]) -> Self {
        Self {
            model: CameraModel::Brown8,
            fx,
            fy,
            cx,
            cy,
            distortion: dist,
        }
    }

    /// A Kannala-Brandt camera with `[k1, k2, k3, k4]`.
    pub fn kb4(fx: f64, fy: f64, cx: f64, cy: f64, dist: [f64; 4]) -> Self {
        let mut distortion = [0.0; 8];
        distortion[..4].copy_from_slice(&dist);
        Self {
            model: CameraModel::KannalaBrandt4,
            fx,
            fy,
            cx,
            cy,
            distortion,
        }
    }

    /// The parameter vector `[fx, fy, cx, cy, dist...]`.
    pub fn params(&self) -> Vec<f64> {
        let mut p = vec![self.fx, self.fy, self.cx, self.cy];
        p.extend_from_slice(self.distortion_coefficients());
        p
    }

    /// The model's distortion coefficients, OpenCV order.
    pub fn distortion_coefficients(&self) -> &[f64] {
        &self.distortion[..self.model.distortion_len()]
    }

    /// The 3x3 camera matrix `K` (zero skew).
    pub fn camera_matrix(&self) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// The same camera under `model`: itself when the model is the same,
    /// else with the distortion terms the two models share (none with kb4).
    pub fn with_model(&self, model: CameraModel) -> Self {
        if self.model == model {
            return *self;
        }
        let mut c = *self;
        c.model = model;
        c.distortion = [0.0; 8];
        let keep = self.model.distortion_len().min(model.distortion_len());
        if self.model != CameraModel::KannalaBrandt4 && model != CameraModel::KannalaBrandt4 {
            c.distortion[..keep].copy_from_slice(&self.distortion[..keep]);
        }
        c
    }

    /// Project a camera-frame point to pixels; `None` when it is not in front
    /// of the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z <= MIN_DEPTH || !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        let (xd, yd) = self.distort(p.x / p.z, p.y / p.z);
        Some(Vector2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Apply the distortion to normalized coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let d = distort_with_jacobian(self.model, &self.distortion, x, y, false);
        (d.xd, d.yd)
    }

    /// Project with the Jacobians with respect to the point and the parameters.
    pub fn project_with_jacobian(&self, p: &Vector3<f64>) -> Option<ProjectionJacobian> {
        if p.z <= MIN_DEPTH || !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        let iz = 1.0 / p.z;
        let (x, y) = (p.x * iz, p.y * iz);
        let d = distort_with_jacobian(self.model, &self.distortion, x, y, true);
        let pixel = Vector2::new(self.fx * d.xd + self.cx, self.fy * d.yd + self.cy);

        // d(x, y)/dP
        let dn_dp = Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
        let f = Matrix2::new(self.fx, 0.0, 0.0, self.fy);
        let d_point = f * d.d_xy * dn_dp;

        let mut d_params = SMatrix::<f64, 2, MAX_PARAMS>::zeros();
        d_params[(0, 0)] = d.xd;
        d_params[(1, 1)] = d.yd;
        d_params[(0, 2)] = 1.0;
        d_params[(1, 3)] = 1.0;
        for k in 0..self.model.distortion_len() {
            d_params[(0, 4 + k)] = self.fx * d.d_coeffs[(0, k)];
            d_params[(1, 4 + k)] = self.fy * d.d_coeffs[(1, k)];
        }
        Some(ProjectionJacobian {
            pixel,
            d_point,
            d_params,
        })
    }

    /// The viewing ray of a pixel, as a unit vector in the camera frame.
    ///
    /// Undistortion is iterative (Newton on the distortion map for the Brown
    /// models, on `theta_d(theta)` for `kb4`); it fails with
    /// [`MathError::UnprojectDiverged`] instead of returning an unconverged ray.
    pub fn unproject(&self, pixel: &Vector2<f64>) -> Result<Vector3<f64>, MathError> {
        let xd = (pixel.x - self.cx) / self.fx;
        let yd = (pixel.y - self.cy) / self.fy;
        let diverged = MathError::UnprojectDiverged {
            u: pixel.x,
            v: pixel.y,
            iterations: UNDISTORT_MAX_ITERATIONS,
        };
        if !(xd.is_finite() && yd.is_finite()) {
            return Err(diverged);
        }
        match self.model {
            CameraModel::KannalaBrandt4 => self.unproject_kb(xd, yd).ok_or(diverged),
            CameraModel::Brown5 | CameraModel::Brown8 => {
                let (x, y) = self.undistort_brown(xd, yd).ok_or(diverged)?;
                Ok(Vector3::new(x, y, 1.0).normalize())
            }
        }
    }

    /// Newton iteration on `distort(x, y) = (xd, yd)`, with step halving so
    /// that a step never increases the residual.
    fn undistort_brown(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let target = Vector2::new(xd, yd);
        let mut xy = target;
        let mut residual = {
            let (a, b) = self.distort(xy.x, xy.y);
            Vector2::new(a, b) - target
        };
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            if residual.norm() < UNDISTORT_TOLERANCE * (1.0 + target.norm()) {
                return self
                    .on_invertible_branch(xy.x, xy.y, xd, yd)
                    .then_some((xy.x, xy.y));
            }
            let d = distort_with_jacobian(self.model, &self.distortion, xy.x, xy.y, false);
            let step = d.d_xy.try_inverse()? * residual;
            let mut scale = 1.0;
            loop {
                let cand = xy - step * scale;
                let (a, b) = self.distort(cand.x, cand.y);
                let r = Vector2::new(a, b) - target;
                if r.norm() < residual.norm() || scale < 1e-6 {
                    xy = cand;
                    residual = r;
                    break;
                }
                scale *= 0.5;
            }
        }
        None
    }

    /// A root of the distortion map is only the undistorted point if it lies
    /// on the map's invertible branch: the map must not fold there (positive
    /// Jacobian determinant) and must not flip the point through the axis.
    fn on_invertible_branch(&self, x: f64, y: f64, xd: f64, yd: f64) -> bool {
        let d = distort_with_jacobian(self.model, &self.distortion, x, y, false);
        d.d_xy.determinant() > 0.0 && x * xd + y * yd >= 0.0
    }

    fn unproject_kb(&self, xd: f64, yd: f64) -> Option<Vector3<f64>> {
        let theta_d = (xd * xd + yd * yd).sqrt();
        if theta_d < 1e-15 {
            return Some(Vector3::z());
        }
        let k = &self.distortion;
        let mut theta = theta_d;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let t2 = theta * theta;
            let f = theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))) - theta_d;
            let df =
                1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
            if f.abs() < UNDISTORT_TOLERANCE * (1.0 + theta_d) {
                if !(0.0..std::f64::consts::PI).contains(&theta) || df <= 0.0 {
                    return None;
                }
                let (s, c) = theta.sin_cos();
                return Some(Vector3::new(s * xd / theta_d, s * yd / theta_d, c));
            }
            if df.abs() < 1e-12 {
                return None;
            }
            theta -= f / df;
        }
        None
    }
}

struct Distorted {
    xd: f64,
    yd: f64,
    /// d(xd, yd) / d(x, y)
    d_xy: Matrix2<f64>,
    /// d(xd, yd) / d(coefficients)
    d_coeffs: SMatrix<f64, 2, 8>,
}

fn distort_with_jacobian(
    model: CameraModel,
    k: &[f64; 8],
    x: f64,
    y: f64,
    coeffs: bool,
) -> Distorted {
    let mut d_coeffs = SMatrix::<f64, 2, 8>::zeros();
    match model {
        CameraModel::Brown5 | CameraModel::Brown8 => {
            let (k1, k2, p1, p2, k3) = (k[0], k[1], k[2], k[3], k[4]);
            let r2 = x * x + y * y;
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let num = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
            let dnum = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4;
            let (radial, dradial, inv_den) = if model == CameraModel::Brown8 {
                let (k4, k5, k6) = (k[5], k[6], k[7]);
                let den = 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
                let dden = k4 + 2.0 * k5 * r2 + 3.0 * k6 * r4;
                let inv = 1.0 / den;
                (num * inv, (dnum * den - num * dden) * inv * inv, inv)
            } else {
                (num, dnum, 1.0)
            };
            let xy2 = 2.0 * x * y;
            let xd = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2;
            let d_xy = Matrix2::new(
                radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
                2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
                2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
                radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x,
            );
            if coeffs {
                // k1, k2 (indices 0, 1), p1, p2 (2, 3), k3 (4), k4..k6 (5..7)
                for (col, rpow) in [(0usize, r2), (1, r4), (4, r6)] {
                    d_coeffs[(0, col)] = x * rpow * inv_den;
                    d_coeffs[(1, col)] = y * rpow * inv_den;
                }
                d_coeffs[(0, 2)] = xy2;
                d_coeffs[(1, 2)] = r2 + 2.0 * y * y;
                d_coeffs[(0, 3)] = r2 + 2.0 * x * x;
                d_coeffs[(1, 3)] = xy2;
                if model == CameraModel::Brown8 {
                    for (col, rpow) in [(5usize, r2), (6, r4), (7, r6)] {
                        d_coeffs[(0, col)] = -x * radial * rpow * inv_den;
                        d_coeffs[(1, col)] = -y * radial * rpow * inv_den;
                    }
                }
            }
            Distorted {
                xd,
                yd,
                d_xy,
                d_coeffs,
            }
        }
        CameraModel::KannalaBrandt4 => {
            let r2 = x * x + y * y;
            let r = r2.sqrt();
            if r < 1e-10 {
                // theta_d / r -> 1; the distortion is the identity to first order.
                return Distorted {
                    xd: x,
                    yd: y,
                    d_xy: Matrix2::identity(),
                    d_coeffs,
                };
            }
            let theta = r.atan();
            let t2 = theta * theta;
            let poly = 1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])));
            let theta_d = theta * poly;
            let dtheta_d =
                1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
            let s = theta_d / r;
            // ds/dr = (theta_d' * theta'(r) * r - theta_d) / r^2, theta'(r) = 1 / (1 + r^2)
            let ds_dr = (dtheta_d / (1.0 + r2) * r - theta_d) / r2;
            let (ux, uy) = (x / r, y / r);
            let d_xy = Matrix2::new(
                s + x * ds_dr * ux,
                x * ds_dr * uy,
                y * ds_dr * ux,
                s + y * ds_dr * uy,
            );
            if coeffs {
                let mut tp = theta * t2;
                for col in 0..4 {
                    d_coeffs[(0, col)] = ux * tp;
                    d_coeffs[(1, col)] = uy * tp;
                    tp *= t2;
                }
            }
            Distorted {
                xd: s * x,
                yd: s * y,
                d_xy,
                d_coeffs,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cameras() -> Vec<Camera> {
        vec![
            Camera::brown5(
                900.0,
                905.0,
                641.0,
                359.0,
                [-0.28, 0.09, 0.001, -0.0005, -0.01],
            ),
            Camera::brown8(
                900.0,
                905.0,
                641.0,
                359.0,
                [0.5, -0.1, 0.001, -0.0005, 0.01, 0.8, -0.05, 0.02],
            ),
            Camera::kb4(450.0, 451.0, 640.0, 360.0, [0.02, -0.01, 0.003, -0.001]),
        ]
    }

    fn points() -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for &x in &[-0.5, -0.2, 0.0, 0.13, 0.45] {
            for &y in &[-0.3, 0.0, 0.07, 0.28] {
                v.push(Vector3::new(x, y, 1.1));
            }
        }
        v
    }

    #[test]
    fn jacobians_match_finite_differences() {
        for cam in cameras() {
            for p in points() {
                let j = cam.project_with_jacobian(&p).unwrap();
                let h = 1e-6;
                for k in 0..3 {
                    let mut pp = p;
                    pp[k] += h;
                    let mut pm = p;
                    pm[k] -= h;
                    let fd = (cam.project(&pp).unwrap() - cam.project(&pm).unwrap()) / (2.0 * h);
                    let an = j.d_point.column(k);
                    assert!(
                        (fd - an).norm() < 1e-5 * (1.0 + an.norm()),
                        "{} d/dP{k} at {p:?}: fd {fd:?} analytic {an:?}",
                        cam.model
                    );
                }
                let params = cam.params();
                for k in 0..params.len() {
                    let step = 1e-7 * (1.0 + params[k].abs());
                    let mut a = params.clone();
                    a[k] += step;
                    let mut b = params.clone();
                    b[k] -= step;
                    let ca = Camera::from_params(cam.model, &a).unwrap();
                    let cb = Camera::from_params(cam.model, &b).unwrap();
                    let fd = (ca.project(&p).unwrap() - cb.project(&p).unwrap()) / (2.0 * step);
                    let an = j.d_params.column(k);
                    assert!(
                        (fd - an).norm() < 1e-5 * (1.0 + an.norm()),
                        "{} d/d{} at {p:?}: fd {fd:?} analytic {an:?}",
                        cam.model,
                        cam.model.param_names()[k]
                    );
                }
                assert_eq!(j.pixel, cam.project(&p).unwrap());
            }
        }
    }

    #[test]
    fn unproject_inverts_project() {
        for cam in cameras() {
            for p in points() {
                let px = cam.project(&p).unwrap();
                let ray = cam.unproject(&px).unwrap();
                let expect = p.normalize();
                assert!(
                    (ray - expect).norm() < 1e-10,
                    "{}: {ray:?} vs {expect:?}",
                    cam.model
                );
            }
        }
    }

    #[test]
    fn kb4_unprojects_beyond_ninety_degrees() {
        let cam = Camera::kb4(300.0, 300.0, 640.0, 360.0, [0.0, 0.0, 0.0, 0.0]);
        // theta_d = theta for zero coefficients: a pixel 1.8 rad from the axis.
        let px = Vector2::new(640.0 + 300.0 * 1.8, 360.0);
        let ray = cam.unproject(&px).unwrap();
        assert!((ray.x.atan2(ray.z) - 1.8).abs() < 1e-10);
    }

    #[test]
    fn unproject_reports_non_convergence_instead_of_a_wrong_ray() {
        // Strong barrel distortion folds over: beyond the fold no undistorted
        // point maps to the pixel, and we must say so.
        let cam = Camera::brown5(900.0, 900.0, 640.0, 360.0, [-0.9, 0.0, 0.0, 0.0, 0.0]);
        let err = cam.unproject(&Vector2::new(640.0 + 900.0 * 1.5, 360.0));
        assert!(
            matches!(err, Err(MathError::UnprojectDiverged { .. })),
            "{err:?}"
        );
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let cam = cameras()[0];
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam.project(&Vector3::new(f64::NAN, 0.0, 1.0)).is_none());
    }

    #[test]
    fn pixel_convention_principal_point_is_the_optical_axis() {
        let cam = Camera::brown5(500.0, 500.0, 0.0, 0.0, [0.0; 5]);
        // The centre of the top-left pixel is (0, 0).
        assert_eq!(
            cam.project(&Vector3::new(0.0, 0.0, 2.0)).unwrap(),
            Vector2::zeros()
        );
    }
}

//! Uncertainty of an intrinsic calibration: the parameter covariance,
//! standard deviations, projection uncertainty, and the degeneracy warnings
//! they lead to.
//!
//! Contract: at the solution, the covariance of the free coordinates is
//! `s^2 S^-1` (the intrinsics block of `s^2 (J^T D J)^-1`, with the poses
//! marginalized by the Schur complement), `D` the views' weights (`1 /`
//! the design effect of a view that repeats another's geometry,
//! [`crate::repeats`]; 1 otherwise), `s^2` the plain residual variance per
//! coordinate with the degrees of freedom removed (corners x 2 - free
//! intrinsics - 6 per view; the weights rescale the information, not the
//! noise estimate), `s` floored at
//! [`CalibrationOptions::min_sigma_px`]. It is mapped back to the full parameter vector;
//! fixed parameters have zero variance. A singular information matrix is a
//! warning and an infinite covariance, never a failure.
//!
//! Design: [`schur_inverse`] inverts by a Jacobi-scaled symmetric
//! eigen-decomposition rather than Cholesky, so that a near-degenerate data
//! set yields a huge variance that says how little is known.

use nalgebra::{DMatrix, Vector2};

use super::lm::{accumulate, Normals, ParamMat, ParamVec, Parameterization, SolverView};
use super::{Calibration, CalibrationOptions, CalibrationWarning};
use crate::camera::{Camera, MAX_PARAMS};

impl Calibration {
    /// Standard deviation of every parameter, in parameter-vector order (0 when fixed).
    pub fn std_devs(&self) -> Vec<f64> {
        (0..self.covariance.nrows())
            .map(|i| self.covariance[(i, i)].max(0.0).sqrt())
            .collect()
    }

    /// Standard deviation of a named parameter (`"fx"`, `"k1"`, ...).
    pub fn std_dev(&self, name: &str) -> Option<f64> {
        let i = self.camera.model.param_index(name)?;
        Some(self.covariance[(i, i)].max(0.0).sqrt())
    }

    /// 1-sigma uncertainty (pixels) of where the viewing ray of `pixel` lands
    /// in the image, from the intrinsics covariance: the ray is held fixed in
    /// the camera frame and re-projected with perturbed intrinsics,
    /// `Sigma_u = J Sigma_theta J^T`. Returns the square root of the largest
    /// eigenvalue of `Sigma_u` (the worst direction), or `None` when the pixel
    /// cannot be unprojected.
    pub fn projection_uncertainty_px(&self, pixel: &Vector2<f64>) -> Option<f64> {
        projection_uncertainty_px(&self.camera, &self.covariance, pixel)
    }

    /// Projection uncertainty over an `n x n` grid (as
    /// [`Self::projection_uncertainty_grid`]) with the camera's orientation
    /// re-fit, as mrcal reports it: a perturbation of the intrinsics that
    /// only turns every ray alike (a shifted principal point against a
    /// rotated camera, say) is not an error of the projection, because the
    /// camera's pose absorbs it. The intrinsics' effect on the grid's
    /// projections, `J_theta`, is taken less its least-squares fit by a
    /// small rotation of the rays over the whole grid, `J_w A`; each pixel's
    /// covariance is `(J_theta - J_w A) Sigma (J_theta - J_w A)^T` and the
    /// figure its worst direction. At most [`Self::projection_uncertainty_grid`]'s.
    pub fn aligned_projection_uncertainty_grid(&self, n: usize) -> Vec<(Vector2<f64>, f64)> {
        let [w, h] = self.image_size;
        let n = n.max(2);
        let k = self.camera.model.param_len();
        // Per grid point: pixel, J_theta (2 x k), J_w (2 x 3).
        let mut rows = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let p = Vector2::new(
                    (w as f64 - 1.0) * i as f64 / (n - 1) as f64,
                    (h as f64 - 1.0) * j as f64 / (n - 1) as f64,
                );
                let Ok(ray) = self.camera.unproject(&p) else {
                    continue;
                };
                if ray.z <= 0.0 {
                    continue;
                }
                let r = ray / ray.z;
                let Some(jac) = self.camera.project_with_jacobian(&r) else {
                    continue;
                };
                let jt = DMatrix::from_fn(2, k, |a, b| jac.d_params[(a, b)]);
                // d project(exp(w) r) / dw at w = 0: d_point * (-[r]x).
                let jw = jac.d_point * (-r.cross_matrix());
                rows.push((p, jt, DMatrix::from_fn(2, 3, |a, b| jw[(a, b)])));
            }
        }
        let mut ww = DMatrix::<f64>::zeros(3, 3);
        let mut wt = DMatrix::<f64>::zeros(3, k);
        for (_, jt, jw) in &rows {
            ww += jw.transpose() * jw;
            wt += jw.transpose() * jt;
        }
        let Some(a) = ww.try_inverse().map(|inv| inv * wt) else {
            return self.projection_uncertainty_grid(n);
        };
        rows.into_iter()
            .map(|(p, jt, jw)| {
                let d = jt - jw * &a;
                let s = &d * &self.covariance * d.transpose();
                let m = nalgebra::Matrix2::new(s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]);
                (p, m.symmetric_eigenvalues().max().max(0.0).sqrt())
            })
            .collect()
    }

    /// [`Self::projection_uncertainty_px`] over an `n x n` grid of pixels
    /// from `(0, 0)` to `(width - 1, height - 1)` (corners included), as
    /// `(pixel, uncertainty)`; pixels that cannot be unprojected are left
    /// out. calibration.json's `projection_uncertainty` is this with `n = 17`.
    pub fn projection_uncertainty_grid(&self, n: usize) -> Vec<(Vector2<f64>, f64)> {
        let [w, h] = self.image_size;
        let n = n.max(2);
        let mut grid = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let p = Vector2::new(
                    (w as f64 - 1.0) * i as f64 / (n - 1) as f64,
                    (h as f64 - 1.0) * j as f64 / (n - 1) as f64,
                );
                if let Some(u) = self.projection_uncertainty_px(&p) {
                    grid.push((p, u));
                }
            }
        }
        grid
    }
}

/// [`Calibration::projection_uncertainty_px`] for any camera and covariance
/// of its parameter vector `[fx, fy, cx, cy, dist..]` (a calibration read
/// back from its file, say): pixels, 1 sigma in the worst direction, of where
/// the fixed viewing ray of `pixel` lands. `None` when the pixel cannot be
/// unprojected or the covariance is not `param_len x param_len`; not finite
/// (or 0) when the covariance is not (a singular one).
pub fn projection_uncertainty_px(
    camera: &Camera,
    covariance: &DMatrix<f64>,
    pixel: &Vector2<f64>,
) -> Option<f64> {
    let n = camera.model.param_len();
    if covariance.nrows() != n || covariance.ncols() != n {
        return None;
    }
    let ray = camera.unproject(pixel).ok()?;
    if ray.z <= 0.0 {
        return None;
    }
    let j = camera.project_with_jacobian(&(ray / ray.z))?;
    let jd = DMatrix::from_fn(2, n, |r, c| j.d_params[(r, c)]);
    let s = &jd * covariance * jd.transpose();
    let m = nalgebra::Matrix2::new(s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]);
    Some(m.symmetric_eigenvalues().max().max(0.0).sqrt())
}

/// Covariance of the full parameter vector `[fx, fy, cx, cy, dist..]` and
/// the residual sigma per coordinate (pixels, dof-corrected) at the solution:
/// `s^2 M S^-1 M^T` with `S` the undamped Schur complement of the normal
/// equations with each view's information times its entry of
/// `view_weights` (all 1 when `None`) and `s` the unweighted residual sigma
/// floored at `options.min_sigma_px` (the returned sigma is
/// the measured one). Fixed parameters
/// get zero rows and columns. A singular `S` gives an infinite covariance
/// and [`CalibrationWarning::SingularCovariance`]; a corner that cannot be
/// projected leaves a zero covariance and a NaN sigma.
pub(super) fn parameter_covariance(
    camera: &Camera,
    views: &[SolverView],
    view_weights: Option<&[f64]>,
    param: &Parameterization,
    options: &CalibrationOptions,
    warnings: &mut Vec<CalibrationWarning>,
) -> (DMatrix<f64>, f64) {
    let n_params = camera.model.param_len();
    // Covariance of the free coordinates: s^2 S^-1 at the undamped solution.
    let mut covariance = DMatrix::zeros(n_params, n_params);
    let mut residual_sigma_px = f64::NAN;
    if let Some(normals) = accumulate(camera, views, view_weights, param, &options.loss) {
        let dof = normals.residual_count as f64 - param.free as f64 - 6.0 * views.len() as f64;
        let s2 = if dof > 0.0 {
            normals.weighted_sq / dof
        } else {
            f64::NAN
        };
        residual_sigma_px = s2.sqrt();
        // NaN stays NaN (no dof): `max` would hide it.
        let scale2 = if s2.is_nan() {
            s2
        } else {
            s2.max(options.min_sigma_px.max(0.0).powi(2))
        };
        if let Some(s_inv) = schur_inverse(&normals, param.free) {
            let cov_full = param.m * s_inv * param.m.transpose() * scale2;
            for r in 0..n_params {
                for c in 0..n_params {
                    covariance[(r, c)] = cov_full[(r, c)];
                }
            }
        } else {
            covariance.fill(f64::INFINITY);
            warnings.push(CalibrationWarning::SingularCovariance);
        }
    }
    for (i, &f) in param.fixed.iter().enumerate() {
        if f {
            covariance.row_mut(i).fill(0.0);
            covariance.column_mut(i).fill(0.0);
        }
    }

    (covariance, residual_sigma_px)
}

/// The warnings the solution's geometry and covariance call for, in this
/// order: nearly parallel views, an ill-conditioned focal length,
/// distortion parameters not distinguishable from zero. With a singular
/// covariance (already warned about) only the geometric one.
pub(super) fn degeneracy_warnings(
    camera: &Camera,
    views: &[SolverView],
    param: &Parameterization,
    options: &CalibrationOptions,
    covariance: &DMatrix<f64>,
    warnings: &mut Vec<CalibrationWarning>,
) {
    let n_params = camera.model.param_len();
    let normals: Vec<_> = views
        .iter()
        .map(|v| v.pose.rotation * nalgebra::Vector3::z())
        .collect();
    let mut max_angle: f64 = 0.0;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            max_angle = max_angle.max(a.dot(b).clamp(-1.0, 1.0).acos());
        }
    }
    if max_angle.to_degrees() < options.parallel_views_deg {
        warnings.push(CalibrationWarning::NearlyParallelViews {
            max_angle_deg: max_angle.to_degrees(),
        });
    }
    let std: Vec<f64> = (0..n_params)
        .map(|i| covariance[(i, i)].max(0.0).sqrt())
        .collect();
    // With a singular information matrix every parameter would be flagged:
    // the one warning above says it all.
    let singular = warnings.contains(&CalibrationWarning::SingularCovariance);
    if !singular && !(std[0] <= options.focal_rel_std_warning * camera.fx) {
        warnings.push(CalibrationWarning::IllConditionedFocalLength {
            fx: camera.fx,
            std_dev: std[0],
        });
    }
    let params = camera.params();
    for i in 4..n_params {
        if !singular && !param.fixed[i] && !(std[i] < params[i].abs()) {
            warnings.push(CalibrationWarning::UndeterminedParameter {
                name: camera.model.param_names()[i],
                value: params[i],
                std_dev: std[i],
            });
        }
    }
}

/// `S^-1` (free block, padded with zeros) of the undamped Schur complement.
fn schur_inverse(n: &Normals, free: usize) -> Option<ParamMat> {
    let mut s = n.u;
    for (v, w) in n.v.iter().zip(&n.w) {
        let vinv = v.cholesky()?.inverse();
        s -= w * vinv * w.transpose();
    }
    for i in free..MAX_PARAMS {
        for j in 0..MAX_PARAMS {
            s[(i, j)] = 0.0;
            s[(j, i)] = 0.0;
        }
        s[(i, i)] = 1.0;
    }
    // Jacobi scaling first: fx (~1e3 px) and k3 (~0.1) differ by orders of
    // magnitude, and an unscaled eigen-decomposition would call a merely
    // badly scaled S singular. Then a symmetric eigen-decomposition rather
    // than Cholesky: a near-singular S (a degenerate data set) must give a
    // huge variance, not a failure.
    let d = ParamVec::from_fn(|i, _| {
        let v = s[(i, i)];
        if v > 0.0 {
            1.0 / v.sqrt()
        } else {
            1.0
        }
    });
    let scaled = ParamMat::from_fn(|i, j| s[(i, j)] * d[i] * d[j]);
    let eig = scaled.symmetric_eigen();
    let max_ev = eig.eigenvalues.max();
    let mut inv = ParamMat::zeros();
    for k in 0..MAX_PARAMS {
        let ev = eig.eigenvalues[k];
        if ev <= max_ev * 1e-15 {
            return None;
        }
        let q = eig.eigenvectors.column(k);
        inv += q * q.transpose() / ev;
    }
    let mut inv = ParamMat::from_fn(|i, j| inv[(i, j)] * d[i] * d[j]);
    for i in free..MAX_PARAMS {
        inv[(i, i)] = 0.0;
    }
    Some(inv)
}

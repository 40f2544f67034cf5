//! The Levenberg-Marquardt solve over the free intrinsic coordinates and
//! every view's pose, by the Schur complement on the intrinsics.
//!
//! Contract: [`levenberg_marquardt`] moves the camera and the views' poses
//! to a local minimum of `sum rho(|observed - projected|)` (or stops at the
//! iteration limit and says so); fixed parameters never move. It fails only
//! with [`CalibrationError::Diverged`] (a non-finite cost or a corner that
//! cannot be projected at a linearization point).
//!
//! Unknowns: the free intrinsic coordinates `phi` (at most 12) and one pose
//! per view (6 each, left-perturbed, see CONVENTIONS.md). Residuals: observed
//! minus projected pixel of every visible corner. The Jacobian is block
//! sparse: a corner of view `i` depends on `phi` and pose `i` only. The normal
//! equations
//!
//! ```text
//! [ U    W_1 .. W_n ] [dphi]   [g_phi]
//! [ W_i^T  V_i      ] [dp_i] = [g_i  ]
//! ```
//!
//! are solved by the Schur complement on the intrinsics,
//! `S = U - sum W_i V_i^-1 W_i^T`, `S dphi = g_phi - sum W_i V_i^-1 g_i`,
//! `dp_i = V_i^-1 (g_i - W_i^T dphi)`: cost per iteration is linear in the
//! number of views and no dense Jacobian is ever formed. Damping is
//! Marquardt's (`diag *= 1 + lambda`).
//!
//! Fixed parameters (k3, aspect ratio, tangential = 0, principal point) are
//! expressed as a linear map from free coordinates to the parameter vector
//! ([`Parameterization`]), so fixing the aspect ratio moves `fx` and `fy`
//! together.

use nalgebra::{Isometry3, Matrix6, Point3, SMatrix, SVector, Vector2, Vector6};

use super::{CalibrationError, CalibrationOptions, FixedParameters};
use crate::camera::{Camera, CameraModel, MAX_PARAMS};
use crate::loss::RobustLoss;
use crate::so3::{perturb_left, skew};

/// Square matrix over the parameter vector (padded to the largest model).
pub(super) type ParamMat = SMatrix<f64, MAX_PARAMS, MAX_PARAMS>;
/// Vector over the parameter vector (padded to the largest model).
pub(super) type ParamVec = SVector<f64, MAX_PARAMS>;
type ParamPoseMat = SMatrix<f64, MAX_PARAMS, 6>;

/// The free-coordinate map: `params = params0 + M * phi`.
pub(super) struct Parameterization {
    /// Columns beyond `free` are zero.
    pub(super) m: ParamMat,
    /// Number of free coordinates.
    pub(super) free: usize,
    /// Per parameter (in the model's order): held fixed.
    pub(super) fixed: Vec<bool>,
}

impl Parameterization {
    /// `aspect` is the `fy / fx` held when the aspect ratio is fixed.
    pub(super) fn new(model: CameraModel, fix: &FixedParameters, aspect: f64) -> Self {
        let n = model.param_len();
        let mut m = ParamMat::zeros();
        let mut free = 0;
        let mut fixed = vec![false; n];
        let mut push = |m: &mut ParamMat, entries: &[(usize, f64)]| {
            for &(i, v) in entries {
                m[(i, free)] = v;
            }
            free += 1;
        };
        if fix.aspect_ratio {
            push(&mut m, &[(0, 1.0), (1, aspect)]);
        } else {
            push(&mut m, &[(0, 1.0)]);
            push(&mut m, &[(1, 1.0)]);
        }
        if fix.principal_point {
            fixed[2] = true;
            fixed[3] = true;
        } else {
            push(&mut m, &[(2, 1.0)]);
            push(&mut m, &[(3, 1.0)]);
        }
        for i in 4..n {
            let name = model.param_names()[i];
            let is_fixed =
                (fix.k3 && name == "k3") || (fix.zero_tangential && (name == "p1" || name == "p2"));
            if is_fixed {
                fixed[i] = true;
            } else {
                push(&mut m, &[(i, 1.0)]);
            }
        }
        Self { m, free, fixed }
    }
}

/// One view in the solver: its visible corners and pose.
pub(super) struct SolverView {
    /// Index of the view in the caller's input.
    pub(super) input_index: usize,
    /// (corner index, object point, observed pixel)
    pub(super) corners: Vec<(usize, Point3<f64>, Vector2<f64>)>,
    /// `camera_from_board`.
    pub(super) pose: Isometry3<f64>,
}

/// How one Levenberg-Marquardt run ended.
pub(super) struct LmOutcome {
    pub(super) iterations: usize,
    pub(super) converged: bool,
}

/// Sum of the loss over every corner, at `poses` when given (candidate
/// poses of a step) or else the views' own; infinite when a corner cannot
/// be projected.
fn robust_cost(
    camera: &Camera,
    views: &[SolverView],
    poses: Option<&[Isometry3<f64>]>,
    loss: &RobustLoss,
) -> f64 {
    let mut cost = 0.0;
    for (vi, v) in views.iter().enumerate() {
        let pose = poses.map_or(&v.pose, |p| &p[vi]);
        for (_, o, px) in &v.corners {
            match camera.project(&(pose * o).coords) {
                Some(u) => cost += loss.cost((px - u).norm_squared()),
                None => return f64::INFINITY,
            }
        }
    }
    cost
}

/// Accumulated normal equations.
pub(super) struct Normals {
    /// Intrinsics block `U` (free coordinates, padded to `MAX_PARAMS`).
    pub(super) u: ParamMat,
    pub(super) g_phi: ParamVec,
    /// Per view: pose block `V_i`, coupling `W_i`, gradient `g_i`.
    pub(super) v: Vec<Matrix6<f64>>,
    pub(super) w: Vec<ParamPoseMat>,
    pub(super) g_pose: Vec<Vector6<f64>>,
    /// Sum of the squared residual norms weighted by the loss (not by the
    /// views' weights: those rescale information, not the noise estimate).
    pub(super) weighted_sq: f64,
    /// Number of residual coordinates (2 per corner).
    pub(super) residual_count: usize,
}

/// The normal equations at the current camera and poses, IRLS-weighted by
/// `loss` and each view's information by its entry of `view_weights` (1
/// when `None` or missing); `None` when a corner cannot be projected.
pub(super) fn accumulate(
    camera: &Camera,
    views: &[SolverView],
    view_weights: Option<&[f64]>,
    param: &Parameterization,
    loss: &RobustLoss,
) -> Option<Normals> {
    let n = Normals {
        u: ParamMat::zeros(),
        g_phi: ParamVec::zeros(),
        v: Vec::with_capacity(views.len()),
        w: Vec::with_capacity(views.len()),
        g_pose: Vec::with_capacity(views.len()),
        weighted_sq: 0.0,
        residual_count: 0,
    };
    // Accumulate in the model's own parameter space (P = 8, 9 or 12, a
    // compile-time size so the per-corner products are unrolled) and map to
    // the free coordinates once per view (W) and once per call (U, g): the
    // per-corner loop dominates the solve time.
    match camera.model.param_len() {
        8 => accumulate_sized::<8>(camera, views, view_weights, param, loss, n),
        9 => accumulate_sized::<9>(camera, views, view_weights, param, loss, n),
        12 => accumulate_sized::<12>(camera, views, view_weights, param, loss, n),
        p => unreachable!("no camera model has {p} parameters"),
    }
}

fn accumulate_sized<const P: usize>(
    camera: &Camera,
    views: &[SolverView],
    view_weights: Option<&[f64]>,
    param: &Parameterization,
    loss: &RobustLoss,
    mut n: Normals,
) -> Option<Normals> {
    let m = param.m.fixed_view::<P, MAX_PARAMS>(0, 0).into_owned();
    let mt = m.transpose();
    let mut u_full = SMatrix::<f64, P, P>::zeros();
    let mut g_full = SVector::<f64, P>::zeros();
    for (k, view) in views.iter().enumerate() {
        let view_weight = view_weights.and_then(|w| w.get(k)).copied().unwrap_or(1.0);
        let mut v = Matrix6::zeros();
        let mut w = SMatrix::<f64, P, 6>::zeros();
        let mut g = Vector6::zeros();
        for (_, o, px) in &view.corners {
            let pc = (view.pose * o).coords;
            let j = camera.project_with_jacobian(&pc)?;
            let r = px - j.pixel;
            let loss_weight = loss.weight(r.norm_squared());
            let wt = loss_weight * view_weight;
            let mut jp = SMatrix::<f64, 2, 6>::zeros();
            jp.fixed_view_mut::<2, 3>(0, 0)
                .copy_from(&(j.d_point * -skew(&pc)));
            jp.fixed_view_mut::<2, 3>(0, 3).copy_from(&j.d_point);
            let jt = j.d_params.fixed_view::<2, P>(0, 0);
            let jt_w = jt.transpose() * wt;
            u_full += jt_w * jt;
            g_full += jt_w * r;
            w += jt_w * jp;
            let jp_t_w = jp.transpose() * wt;
            v += jp_t_w * jp;
            g += jp_t_w * r;
            n.weighted_sq += loss_weight * r.norm_squared();
            n.residual_count += 2;
        }
        n.v.push(v);
        n.w.push(mt * w);
        n.g_pose.push(g);
    }
    n.u = mt * u_full * m;
    n.g_phi = mt * g_full;
    Some(n)
}

/// Schur-complement solve of the (damped) normal equations. Returns the
/// intrinsic step and every pose step, or `None` when singular.
fn solve_normals(n: &Normals, free: usize, lambda: f64) -> Option<(ParamVec, Vec<Vector6<f64>>)> {
    let mut s = n.u;
    let mut rhs = n.g_phi;
    for i in 0..free {
        s[(i, i)] *= 1.0 + lambda;
    }
    let mut vinvs = Vec::with_capacity(n.v.len());
    for ((v, w), g) in n.v.iter().zip(&n.w).zip(&n.g_pose) {
        let mut vd = *v;
        for i in 0..6 {
            vd[(i, i)] *= 1.0 + lambda;
            vd[(i, i)] += 1e-12;
        }
        let vinv = vd.cholesky()?.inverse();
        let wvinv = w * vinv;
        s -= wvinv * w.transpose();
        rhs -= wvinv * g;
        vinvs.push(vinv);
    }
    // Pad the unused coordinates so S stays positive definite.
    for i in free..MAX_PARAMS {
        s[(i, i)] = 1.0;
        rhs[i] = 0.0;
    }
    let dphi = s.cholesky()?.solve(&rhs);
    let dposes = vinvs
        .iter()
        .zip(&n.w)
        .zip(&n.g_pose)
        .map(|((vinv, w), g)| vinv * (g - w.transpose() * dphi))
        .collect();
    Some((dphi, dposes))
}

fn apply_step(camera: &Camera, param: &Parameterization, dphi: &ParamVec) -> Option<Camera> {
    let dtheta = param.m * dphi;
    let mut p = camera.params();
    for (i, v) in p.iter_mut().enumerate() {
        *v += dtheta[i];
    }
    Camera::from_params(camera.model, &p).ok()
}

/// Levenberg-Marquardt from the current camera and poses, which it
/// updates in place. Fails only when the cost is not finite at the start or
/// a linearization point cannot be projected.
pub(super) fn levenberg_marquardt(
    camera: &mut Camera,
    views: &mut [SolverView],
    param: &Parameterization,
    options: &CalibrationOptions,
) -> Result<LmOutcome, CalibrationError> {
    let loss = &options.loss;
    let mut cost = robust_cost(camera, views, None, loss);
    if !cost.is_finite() {
        return Err(CalibrationError::Diverged);
    }
    let mut lambda = 1e-4;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < options.max_iterations {
        iterations += 1;
        let Some(normals) = accumulate(camera, views, None, param, loss) else {
            return Err(CalibrationError::Diverged);
        };
        let mut accepted = false;
        for _ in 0..20 {
            let Some((dphi, dposes)) = solve_normals(&normals, param.free, lambda) else {
                lambda *= 10.0;
                continue;
            };
            let Some(cand_camera) = apply_step(camera, param, &dphi) else {
                lambda *= 10.0;
                continue;
            };
            let cand_poses: Vec<Isometry3<f64>> = views
                .iter()
                .zip(&dposes)
                .map(|(v, d)| perturb_left(&v.pose, d))
                .collect();
            let c = robust_cost(&cand_camera, views, Some(&cand_poses), loss);
            if c.is_finite() && c <= cost {
                let decrease = cost - c;
                *camera = cand_camera;
                for (v, p) in views.iter_mut().zip(cand_poses) {
                    v.pose = p;
                }
                cost = c;
                lambda = (lambda / 3.0).max(1e-12);
                accepted = true;
                let step_small = dphi.norm() < 1e-12 * (1.0 + camera.fx.abs());
                if decrease <= 1e-12 * cost.max(1e-300) || step_small {
                    converged = true;
                }
                break;
            }
            lambda *= 4.0;
        }
        if !accepted {
            // No step decreases the cost at any damping: a minimum.
            converged = true;
        }
        if converged {
            break;
        }
    }
    Ok(LmOutcome {
        iterations,
        converged,
    })
}

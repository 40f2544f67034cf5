//! Intrinsic calibration of one camera from views of a planar board:
//! initialization (homographies, Zhang, linear distortion), then
//! Levenberg-Marquardt over the intrinsics and every view's pose, outlier
//! rejection, covariance and degeneracy checks.
//!
//! # The solver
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
//! expressed as a linear map from free coordinates to the parameter vector,
//! so fixing the aspect ratio moves `fx` and `fy` together.
//!
//! # Uncertainty
//! At the solution, the covariance of the free coordinates is
//! `s^2 S^-1` (the intrinsics block of `s^2 (J^T J)^-1`, with the poses
//! marginalized by the Schur complement), `s^2` the residual variance per
//! coordinate with the degrees of freedom removed. It is mapped back to the
//! full parameter vector; fixed parameters have zero variance.
//!
//! # Degenerate input
//! Fewer than 3 usable views is [`CalibrationError::TooFewViews`], listing
//! why each unusable view was dropped. Nearly parallel views, a poorly
//! determined focal length and parameters not distinguishable from zero are
//! [`CalibrationWarning`]s on an otherwise returned result: the covariance
//! says how little is known.

use nalgebra::{DMatrix, Isometry3, Matrix6, Point3, SMatrix, SVector, Vector2, Vector6};

use crate::camera::{Camera, CameraModel, MAX_PARAMS};
use crate::homography;
use crate::so3::{perturb_left, skew};
use crate::zhang::{self, InitMethod};
use crate::Board;

type ParamMat = SMatrix<f64, MAX_PARAMS, MAX_PARAMS>;
type ParamVec = SVector<f64, MAX_PARAMS>;
type ParamPoseMat = SMatrix<f64, MAX_PARAMS, 6>;

/// The corners seen in one view: `board.corner_count()` entries, row-major,
/// `None` where a corner was not seen.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewObservation {
    pub name: String,
    pub corners: Vec<Option<Vector2<f64>>>,
}

/// Which parameters are held fixed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FixedParameters {
    /// Hold `k3` at its initial value (zero unless an initial camera is given).
    pub k3: bool,
    /// Hold `fx / fy` at its initial value (1 unless an initial camera is given).
    pub aspect_ratio: bool,
    /// Hold `p1 = p2 = 0`.
    pub zero_tangential: bool,
    /// Hold `cx, cy` at their initial values (the image centre unless given).
    pub principal_point: bool,
}

/// A robust loss on the 2-D residual norm `e` (pixels).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub enum RobustLoss {
    /// Plain least squares.
    #[default]
    None,
    /// Quadratic up to `threshold_px`, linear beyond.
    Huber { threshold_px: f64 },
    /// `c^2 / 2 log(1 + (e / c)^2)`.
    Cauchy { scale_px: f64 },
}

impl RobustLoss {
    /// IRLS weight and loss value of a squared residual norm.
    fn weight_and_cost(&self, e2: f64) -> (f64, f64) {
        match *self {
            RobustLoss::None => (1.0, 0.5 * e2),
            RobustLoss::Huber { threshold_px: c } => {
                let e = e2.sqrt();
                if e <= c {
                    (1.0, 0.5 * e2)
                } else {
                    (c / e, c * e - 0.5 * c * c)
                }
            }
            RobustLoss::Cauchy { scale_px: c } => {
                let q = e2 / (c * c);
                (1.0 / (1.0 + q), 0.5 * c * c * (1.0 + q).ln())
            }
        }
    }
}

/// Iterative rejection of outlier corners and views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierRejection {
    pub enabled: bool,
    /// A corner is an outlier when its residual norm exceeds this many robust
    /// standard deviations (per coordinate) of all residuals.
    pub corner_sigmas: f64,
    /// ... and exceeds this many pixels (so noise-free data keeps its corners).
    pub corner_floor_px: f64,
    /// A view is an outlier when its RMS exceeds this multiple of the median
    /// view RMS and `view_floor_px`.
    pub view_rms_ratio: f64,
    pub view_floor_px: f64,
    /// Rounds of reject-and-resolve.
    pub max_rounds: usize,
}

impl Default for OutlierRejection {
    fn default() -> Self {
        Self {
            enabled: true,
            corner_sigmas: 5.0,
            corner_floor_px: 0.1,
            view_rms_ratio: 3.0,
            view_floor_px: 0.5,
            max_rounds: 5,
        }
    }
}

/// Options of [`calibrate`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationOptions {
    pub model: CameraModel,
    pub fix: FixedParameters,
    pub loss: RobustLoss,
    pub outliers: OutlierRejection,
    pub max_iterations: usize,
    /// Start from this camera instead of Zhang's closed form.
    pub initial: Option<Camera>,
    /// Views whose board normals all lie within this angle of each other are
    /// called nearly parallel (a focal-length degeneracy).
    pub parallel_views_deg: f64,
    /// A relative standard deviation of `fx` above this is called ill-conditioned.
    pub focal_rel_std_warning: f64,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            model: CameraModel::Brown5,
            fix: FixedParameters::default(),
            loss: RobustLoss::None,
            outliers: OutlierRejection::default(),
            max_iterations: 100,
            initial: None,
            parallel_views_deg: 20.0,
            focal_rel_std_warning: 0.01,
        }
    }
}

/// Why calibration could not produce a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("view '{view}' has {got} corners, the {cols}x{rows} board has {expected}")]
    WrongCornerCount {
        view: String,
        expected: usize,
        got: usize,
        cols: usize,
        rows: usize,
    },
    #[error("view '{view}' corner {corner} is not a finite pixel")]
    NonFiniteCorner { view: String, corner: usize },
    #[error("calibration needs at least {need} usable views, got {got}{}", format_rejected(.rejected))]
    TooFewViews {
        need: usize,
        got: usize,
        /// `(view, reason)` of every view that could not be used.
        rejected: Vec<(String, String)>,
    },
    #[error("the image size must be positive, got {0}x{1}")]
    InvalidImageSize(u32, u32),
    #[error("no initial intrinsics: {0}")]
    InitializationFailed(String),
    #[error("the optimization diverged (non-finite cost)")]
    Diverged,
}

fn format_rejected(rejected: &[(String, String)]) -> String {
    if rejected.is_empty() {
        return String::new();
    }
    let list: Vec<String> = rejected
        .iter()
        .map(|(v, r)| format!("'{v}': {r}"))
        .collect();
    format!(" (unusable: {})", list.join("; "))
}

/// Something the caller should know about a result.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationWarning {
    /// All board normals lie within `max_angle_deg` of each other: the focal
    /// length is confounded with the board distance.
    NearlyParallelViews { max_angle_deg: f64 },
    /// The focal length's relative standard deviation is large.
    IllConditionedFocalLength { fx: f64, std_dev: f64 },
    /// A distortion parameter is not distinguishable from zero.
    UndeterminedParameter {
        name: &'static str,
        value: f64,
        std_dev: f64,
    },
    /// Zhang's closed form was not physical; the principal point started at the image centre.
    ClosedFormFallback,
    /// The optimizer stopped at its iteration limit.
    NotConverged { iterations: usize },
    /// Some combination of parameters has no information at all.
    SingularCovariance,
}

impl CalibrationWarning {
    /// A stable identifier for files.
    pub fn code(&self) -> &'static str {
        match self {
            CalibrationWarning::NearlyParallelViews { .. } => "nearly_parallel_views",
            CalibrationWarning::IllConditionedFocalLength { .. } => "ill_conditioned_focal_length",
            CalibrationWarning::UndeterminedParameter { .. } => "undetermined_parameter",
            CalibrationWarning::ClosedFormFallback => "closed_form_fallback",
            CalibrationWarning::NotConverged { .. } => "not_converged",
            CalibrationWarning::SingularCovariance => "singular_covariance",
        }
    }
}

impl std::fmt::Display for CalibrationWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CalibrationWarning::NearlyParallelViews { max_angle_deg } => write!(
                f,
                "all views are nearly parallel (board normals within {max_angle_deg:.1} deg of each other): \
                 the focal length is poorly determined; add views with the board tilted 30-50 deg"
            ),
            CalibrationWarning::IllConditionedFocalLength { fx, std_dev } => write!(
                f,
                "the focal length is ill-conditioned: fx = {fx:.1} +- {std_dev:.1} px ({:.2}%)",
                100.0 * std_dev / fx
            ),
            CalibrationWarning::UndeterminedParameter { name, value, std_dev } => {
                let hint = match *name {
                    "p1" | "p2" => "; consider --zero-tangential",
                    "k3" => "; consider --fix-k3",
                    _ => "; consider a simpler model",
                };
                write!(f, "{name} = {value:.3e} +- {std_dev:.1e} is not distinguishable from zero{hint}")
            }
            CalibrationWarning::ClosedFormFallback => write!(
                f,
                "Zhang's closed form gave no physical camera; started from the image centre instead"
            ),
            CalibrationWarning::NotConverged { iterations } => {
                write!(f, "the optimizer did not converge within {iterations} iterations")
            }
            CalibrationWarning::SingularCovariance => write!(
                f,
                "the data do not determine every parameter (singular information matrix): fix parameters or use a simpler model"
            ),
        }
    }
}

/// A corner or view removed as an outlier (or unusable).
#[derive(Debug, Clone, PartialEq)]
pub struct Removal {
    pub view: String,
    /// The corner index, or `None` when the whole view was removed.
    pub corner: Option<usize>,
    /// Residual norm (corner) or view RMS, pixels, at removal; NaN if it never entered.
    pub residual_px: f64,
    pub reason: String,
}

/// The result of [`calibrate`].
#[derive(Debug, Clone)]
pub struct Calibration {
    pub camera: Camera,
    pub image_size: [u32; 2],
    /// Per input view: its board pose, `None` for views not used.
    pub camera_from_board: Vec<Option<Isometry3<f64>>>,
    /// Per input view: RMS of its used corners, `None` for views not used.
    pub view_rms_px: Vec<Option<f64>>,
    /// Per input view and corner: observed minus projected, for corners used.
    pub residuals: Vec<Vec<Option<Vector2<f64>>>>,
    /// OpenCV's RMS: sqrt(sum |r|^2 / corners used).
    pub rms_px: f64,
    pub corners_used: usize,
    /// Residual standard deviation per coordinate (dof-corrected), pixels.
    pub residual_sigma_px: f64,
    /// Covariance of the full parameter vector `[fx, fy, cx, cy, dist..]`.
    pub covariance: DMatrix<f64>,
    /// Which parameters were held fixed.
    pub fixed: Vec<bool>,
    pub removed: Vec<Removal>,
    pub warnings: Vec<CalibrationWarning>,
    pub iterations: usize,
    pub init: InitMethod,
}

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

    /// Number of views used in the final solve.
    pub fn views_used(&self) -> usize {
        self.camera_from_board
            .iter()
            .filter(|p| p.is_some())
            .count()
    }

    /// 1-sigma uncertainty (pixels) of where the viewing ray of `pixel` lands
    /// in the image, from the intrinsics covariance: the ray is held fixed in
    /// the camera frame and re-projected with perturbed intrinsics,
    /// `Sigma_u = J Sigma_theta J^T`. Returns the square root of the largest
    /// eigenvalue of `Sigma_u` (the worst direction), or `None` when the pixel
    /// cannot be unprojected.
    pub fn projection_uncertainty_px(&self, pixel: &Vector2<f64>) -> Option<f64> {
        let ray = self.camera.unproject(pixel).ok()?;
        if ray.z <= 0.0 {
            return None;
        }
        let j = self.camera.project_with_jacobian(&(ray / ray.z))?;
        let n = self.camera.model.param_len();
        let jd = DMatrix::from_fn(2, n, |r, c| j.d_params[(r, c)]);
        let s = &jd * &self.covariance * jd.transpose();
        let m = nalgebra::Matrix2::new(s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]);
        Some(m.symmetric_eigenvalues().max().max(0.0).sqrt())
    }
}

/// The free-coordinate map: `params = params0 + M * phi`.
struct Parameterization {
    /// Columns beyond `free` are zero.
    m: ParamMat,
    free: usize,
    fixed: Vec<bool>,
}

impl Parameterization {
    fn new(model: CameraModel, fix: &FixedParameters, aspect: f64) -> Self {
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
struct SolverView {
    input_index: usize,
    /// (corner index, object point, observed pixel)
    corners: Vec<(usize, Point3<f64>, Vector2<f64>)>,
    pose: Isometry3<f64>,
}

/// Calibrate one camera. `views` are the input views in order; each must
/// have `board.corner_count()` entries.
pub fn calibrate(
    board: &Board,
    image_size: [u32; 2],
    views: &[ViewObservation],
    options: &CalibrationOptions,
) -> Result<Calibration, CalibrationError> {
    if image_size[0] == 0 || image_size[1] == 0 {
        return Err(CalibrationError::InvalidImageSize(
            image_size[0],
            image_size[1],
        ));
    }
    let object = board.object_points();
    let mut removed = Vec::new();
    let mut rejected = Vec::new();
    let mut solver_views = Vec::new();
    let mut homographies = Vec::new();
    for (vi, view) in views.iter().enumerate() {
        if view.corners.len() != board.corner_count() {
            return Err(CalibrationError::WrongCornerCount {
                view: view.name.clone(),
                expected: board.corner_count(),
                got: view.corners.len(),
                cols: board.cols(),
                rows: board.rows(),
            });
        }
        let mut corners = Vec::new();
        for (ci, c) in view.corners.iter().enumerate() {
            if let Some(p) = c {
                if !(p.x.is_finite() && p.y.is_finite()) {
                    return Err(CalibrationError::NonFiniteCorner {
                        view: view.name.clone(),
                        corner: ci,
                    });
                }
                corners.push((ci, object[ci], *p));
            }
        }
        let plane: Vec<Vector2<f64>> = corners
            .iter()
            .map(|(_, o, _)| Vector2::new(o.x, o.y))
            .collect();
        let image: Vec<Vector2<f64>> = corners.iter().map(|(_, _, p)| *p).collect();
        // The plain DLT is enough to start from: the bundle adjustment refines it.
        match homography::dlt(&plane, &image) {
            Ok(h) => {
                homographies.push(h);
                solver_views.push(SolverView {
                    input_index: vi,
                    corners,
                    pose: Isometry3::identity(),
                });
            }
            Err(e) => {
                let reason = format!("no homography ({e})");
                removed.push(Removal {
                    view: view.name.clone(),
                    corner: None,
                    residual_px: f64::NAN,
                    reason: reason.clone(),
                });
                rejected.push((view.name.clone(), reason));
            }
        }
    }
    const MIN_VIEWS: usize = 3;
    if solver_views.len() < MIN_VIEWS {
        return Err(CalibrationError::TooFewViews {
            need: MIN_VIEWS,
            got: solver_views.len(),
            rejected,
        });
    }

    // Initial camera.
    let mut warnings = Vec::new();
    let model = options.model;
    let (mut camera, init) = match options.initial {
        Some(c) => (c.with_model(model), InitMethod::Provided),
        None => {
            let (k, method) = match zhang::initial_intrinsics(&homographies, image_size) {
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
    for (sv, h) in solver_views.iter_mut().zip(&homographies) {
        sv.pose = zhang::pose_from_homography(&k, h).ok_or_else(|| {
            CalibrationError::InitializationFailed(format!(
                "view '{}' has no pose for the initial intrinsics",
                views[sv.input_index].name
            ))
        })?;
    }
    if options.initial.is_none() && model != CameraModel::KannalaBrandt4 {
        init_radial_distortion(&mut camera, &solver_views);
    }

    let param = Parameterization::new(model, &options.fix, aspect);
    let mut total_iterations = 0;
    let mut converged = true;
    let mut rounds = 0;
    loop {
        let outcome = levenberg_marquardt(&mut camera, &mut solver_views, &param, options)?;
        total_iterations += outcome.iterations;
        converged &= outcome.converged;
        rounds += 1;
        if !options.outliers.enabled || rounds > options.outliers.max_rounds {
            break;
        }
        let dropped = reject_outliers(
            &camera,
            &mut solver_views,
            views,
            &options.outliers,
            &mut removed,
        );
        if !dropped {
            break;
        }
    }
    if !converged {
        warnings.push(CalibrationWarning::NotConverged {
            iterations: total_iterations,
        });
    }
    Ok(finish(
        camera,
        image_size,
        views,
        solver_views,
        &param,
        options,
        removed,
        warnings,
        total_iterations,
        init,
    ))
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

struct LmOutcome {
    iterations: usize,
    converged: bool,
}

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
                Some(u) => cost += loss.weight_and_cost((px - u).norm_squared()).1,
                None => return f64::INFINITY,
            }
        }
    }
    cost
}

/// Accumulated normal equations.
struct Normals {
    u: ParamMat,
    g_phi: ParamVec,
    v: Vec<Matrix6<f64>>,
    w: Vec<ParamPoseMat>,
    g_pose: Vec<Vector6<f64>>,
    weighted_sq: f64,
    residual_count: usize,
}

fn accumulate(
    camera: &Camera,
    views: &[SolverView],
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
        8 => accumulate_sized::<8>(camera, views, param, loss, n),
        9 => accumulate_sized::<9>(camera, views, param, loss, n),
        12 => accumulate_sized::<12>(camera, views, param, loss, n),
        p => unreachable!("no camera model has {p} parameters"),
    }
}

fn accumulate_sized<const P: usize>(
    camera: &Camera,
    views: &[SolverView],
    param: &Parameterization,
    loss: &RobustLoss,
    mut n: Normals,
) -> Option<Normals> {
    let m = param.m.fixed_view::<P, MAX_PARAMS>(0, 0).into_owned();
    let mt = m.transpose();
    let mut u_full = SMatrix::<f64, P, P>::zeros();
    let mut g_full = SVector::<f64, P>::zeros();
    for view in views {
        let mut v = Matrix6::zeros();
        let mut w = SMatrix::<f64, P, 6>::zeros();
        let mut g = Vector6::zeros();
        for (_, o, px) in &view.corners {
            let pc = (view.pose * o).coords;
            let j = camera.project_with_jacobian(&pc)?;
            let r = px - j.pixel;
            let (wt, _) = loss.weight_and_cost(r.norm_squared());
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
            n.weighted_sq += wt * r.norm_squared();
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

fn levenberg_marquardt(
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
        let Some(normals) = accumulate(camera, views, param, loss) else {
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

/// Remove outlier corners (all of them in one round) or else the single worst
/// outlier view. Returns whether anything was removed.
fn reject_outliers(
    camera: &Camera,
    views: &mut Vec<SolverView>,
    inputs: &[ViewObservation],
    rules: &OutlierRejection,
    removed: &mut Vec<Removal>,
) -> bool {
    let mut components = Vec::new();
    let mut view_rms = Vec::with_capacity(views.len());
    let mut norms: Vec<Vec<f64>> = Vec::with_capacity(views.len());
    for v in views.iter() {
        let mut sq = 0.0;
        let mut vn = Vec::with_capacity(v.corners.len());
        for (_, o, px) in &v.corners {
            let r = camera
                .project(&(v.pose * o).coords)
                .map_or(Vector2::repeat(f64::INFINITY), |u| px - u);
            components.push(r.x.abs());
            components.push(r.y.abs());
            sq += r.norm_squared();
            vn.push(r.norm());
        }
        view_rms.push((sq / v.corners.len().max(1) as f64).sqrt());
        norms.push(vn);
    }
    // A whole view first: a mislabelled or blurred board shows as one view
    // far worse than the rest, and its corners must not be nibbled away one
    // by one into something that fits.
    if views.len() > 3 {
        let med = median(&mut view_rms.clone());
        let view_threshold = (rules.view_rms_ratio * med).max(rules.view_floor_px);
        let (worst, &worst_rms) = view_rms
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("at least one view");
        if worst_rms > view_threshold {
            let v = views.remove(worst);
            removed.push(Removal {
                view: inputs[v.input_index].name.clone(),
                corner: None,
                residual_px: worst_rms,
                reason: format!(
                    "view RMS {worst_rms:.2} px exceeds {view_threshold:.2} px ({}x the median view)",
                    rules.view_rms_ratio
                ),
            });
            return true;
        }
    }
    // Robust sigma per coordinate from the median absolute residual.
    let sigma = 1.4826 * median(&mut components);
    let corner_threshold = (rules.corner_sigmas * sigma).max(rules.corner_floor_px);
    let mut any = false;
    for (v, vn) in views.iter_mut().zip(&norms) {
        // Keep at least a homography's worth of corners in a view.
        let outliers = vn.iter().filter(|&&e| e > corner_threshold).count();
        if outliers == 0 || v.corners.len() - outliers < 6 {
            continue;
        }
        let name = &inputs[v.input_index].name;
        let mut k = 0;
        v.corners.retain(|(ci, _, _)| {
            let e = vn[k];
            k += 1;
            if e > corner_threshold {
                removed.push(Removal {
                    view: name.clone(),
                    corner: Some(*ci),
                    residual_px: e,
                    reason: format!(
                        "residual {e:.2} px exceeds {corner_threshold:.2} px ({} sigma)",
                        rules.corner_sigmas
                    ),
                });
                false
            } else {
                true
            }
        });
        any = true;
    }
    any
}

fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

#[allow(clippy::too_many_arguments)]
fn finish(
    camera: Camera,
    image_size: [u32; 2],
    inputs: &[ViewObservation],
    views: Vec<SolverView>,
    param: &Parameterization,
    options: &CalibrationOptions,
    removed: Vec<Removal>,
    mut warnings: Vec<CalibrationWarning>,
    iterations: usize,
    init: InitMethod,
) -> Calibration {
    let n_params = camera.model.param_len();
    let mut camera_from_board = vec![None; inputs.len()];
    let mut view_rms_px = vec![None; inputs.len()];
    let mut residuals: Vec<Vec<Option<Vector2<f64>>>> =
        inputs.iter().map(|v| vec![None; v.corners.len()]).collect();
    let mut sq_total = 0.0;
    let mut corners_used = 0;
    for v in &views {
        let mut sq = 0.0;
        for (ci, o, px) in &v.corners {
            let r = camera
                .project(&(v.pose * o).coords)
                .map_or(Vector2::repeat(f64::NAN), |u| px - u);
            residuals[v.input_index][*ci] = Some(r);
            sq += r.norm_squared();
        }
        sq_total += sq;
        corners_used += v.corners.len();
        camera_from_board[v.input_index] = Some(v.pose);
        view_rms_px[v.input_index] = Some((sq / v.corners.len() as f64).sqrt());
    }
    let rms_px = (sq_total / corners_used.max(1) as f64).sqrt();

    // Covariance of the free coordinates: s^2 S^-1 at the undamped solution.
    let mut covariance = DMatrix::zeros(n_params, n_params);
    let mut residual_sigma_px = f64::NAN;
    if let Some(normals) = accumulate(&camera, &views, param, &options.loss) {
        let dof = normals.residual_count as f64 - param.free as f64 - 6.0 * views.len() as f64;
        let s2 = if dof > 0.0 {
            normals.weighted_sq / dof
        } else {
            f64::NAN
        };
        residual_sigma_px = s2.sqrt();
        if let Some(s_inv) = schur_inverse(&normals, param.free) {
            let cov_full = param.m * s_inv * param.m.transpose() * s2;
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

    // Degeneracy checks.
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

    Calibration {
        camera,
        image_size,
        camera_from_board,
        view_rms_px,
        residuals,
        rms_px,
        corners_used,
        residual_sigma_px,
        covariance,
        fixed: param.fixed.clone(),
        removed,
        warnings,
        iterations,
        init,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth;

    fn views_from(obs: Vec<Vec<Option<Vector2<f64>>>>) -> Vec<ViewObservation> {
        obs.into_iter()
            .enumerate()
            .map(|(i, corners)| ViewObservation {
                name: format!("view{i:02}"),
                corners,
            })
            .collect()
    }

    fn dataset(
        seed: u64,
        sigma: f64,
        spec: &synth::PoseSpec,
        n: usize,
    ) -> (Camera, Board, Vec<ViewObservation>) {
        let mut rng = synth::rng(seed);
        let camera = synth::default_camera();
        let board = Board::new(9, 6, 0.03).unwrap();
        let poses = synth::board_poses(&mut rng, &camera, [1280, 720], &board, spec, n);
        let obs = synth::observe(&mut rng, &camera, [1280, 720], &board, &poses, sigma);
        (camera, board, views_from(obs))
    }

    #[test]
    fn noise_free_data_is_recovered_exactly() {
        for model in [CameraModel::Brown5, CameraModel::Brown8] {
            let (truth, board, views) = dataset(1, 0.0, &synth::PoseSpec::default(), 15);
            let opts = CalibrationOptions {
                model,
                ..Default::default()
            };
            let cal = calibrate(&board, [1280, 720], &views, &opts).unwrap();
            assert!(cal.rms_px < 1e-6, "{model}: rms {}", cal.rms_px);
            assert!(
                (cal.camera.fx - truth.fx).abs() < 1e-4,
                "{model}: {:?}",
                cal.camera
            );
            assert!(
                (cal.camera.cy - truth.cy).abs() < 1e-4,
                "{model}: {:?}",
                cal.camera
            );
            assert!(cal.removed.is_empty());
        }
    }

    #[test]
    fn fisheye_model_recovers_a_kb4_camera() {
        let mut rng = synth::rng(5);
        let truth = Camera::kb4(600.0, 600.0, 640.0, 360.0, [0.05, -0.02, 0.004, -0.001]);
        let board = Board::new(9, 6, 0.03).unwrap();
        let poses = synth::board_poses(
            &mut rng,
            &truth,
            [1280, 720],
            &board,
            &synth::PoseSpec::default(),
            15,
        );
        let obs = synth::observe(&mut rng, &truth, [1280, 720], &board, &poses, 0.0);
        let opts = CalibrationOptions {
            model: CameraModel::KannalaBrandt4,
            ..Default::default()
        };
        let cal = calibrate(&board, [1280, 720], &views_from(obs), &opts).unwrap();
        assert!(cal.rms_px < 1e-6, "rms {}", cal.rms_px);
        assert!((cal.camera.fx - 600.0).abs() < 1e-3, "{:?}", cal.camera);
    }

    #[test]
    fn fixed_parameters_stay_fixed() {
        let (_, board, views) = dataset(2, 0.2, &synth::PoseSpec::default(), 12);
        let opts = CalibrationOptions {
            fix: FixedParameters {
                k3: true,
                aspect_ratio: true,
                zero_tangential: true,
                principal_point: true,
            },
            ..Default::default()
        };
        let cal = calibrate(&board, [1280, 720], &views, &opts).unwrap();
        let c = cal.camera;
        assert_eq!(c.distortion[4], 0.0);
        assert_eq!((c.distortion[2], c.distortion[3]), (0.0, 0.0));
        assert!((c.fx - c.fy).abs() < 1e-9);
        assert_eq!((c.cx, c.cy), (639.5, 359.5));
        for name in ["k3", "p1", "p2", "cx", "cy"] {
            assert_eq!(cal.std_dev(name), Some(0.0), "{name}");
        }
        assert!(cal.std_dev("fx").unwrap() > 0.0);
    }

    #[test]
    fn gross_outliers_are_removed_and_reported() {
        let (truth, board, mut views) = dataset(3, 0.2, &synth::PoseSpec::default(), 15);
        // Corrupt three corners and a whole view (a mislabelled board, shifted by one column).
        for (v, c) in [(0, 10), (4, 20), (9, 33)] {
            let p = views[v].corners[c].unwrap();
            views[v].corners[c] = Some(p + Vector2::new(8.0, -6.0));
        }
        let shifted: Vec<_> = views[7]
            .corners
            .iter()
            .enumerate()
            .map(|(i, _)| {
                if i % 9 < 8 {
                    views[7].corners[i + 1]
                } else {
                    views[7].corners[i]
                }
            })
            .collect();
        views[7].corners = shifted;
        let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
        let removed_corners: Vec<_> = cal
            .removed
            .iter()
            .filter_map(|r| r.corner.map(|c| (r.view.clone(), c)))
            .collect();
        for (v, c) in [(0, 10), (4, 20), (9, 33)] {
            assert!(
                removed_corners.contains(&(format!("view{v:02}"), c))
                    || cal.camera_from_board[v].is_none(),
                "corner {v}/{c} not removed: {:?}",
                cal.removed
            );
        }
        assert!(
            cal.camera_from_board[7].is_none(),
            "the shifted view must go: {:?}",
            cal.removed
        );
        assert!((cal.camera.fx - truth.fx).abs() < 5.0, "{:?}", cal.camera);
        assert!(cal.rms_px < 0.35, "rms {}", cal.rms_px);
    }

    #[test]
    fn robust_losses_converge_on_clean_data() {
        let (truth, board, views) = dataset(4, 0.3, &synth::PoseSpec::default(), 15);
        for loss in [
            RobustLoss::Huber { threshold_px: 1.0 },
            RobustLoss::Cauchy { scale_px: 1.0 },
        ] {
            let opts = CalibrationOptions {
                loss,
                ..Default::default()
            };
            let cal = calibrate(&board, [1280, 720], &views, &opts).unwrap();
            assert!(
                (cal.camera.fx - truth.fx).abs() < 10.0,
                "{loss:?}: {:?}",
                cal.camera
            );
        }
    }

    #[test]
    fn fronto_parallel_views_warn_and_report_large_uncertainty() {
        let (_, board, views) = dataset(6, 0.5, &synth::PoseSpec::fronto_parallel(5.0), 15);
        let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
        assert!(
            cal.warnings
                .iter()
                .any(|w| matches!(w, CalibrationWarning::NearlyParallelViews { .. })),
            "{:?}",
            cal.warnings
        );
        assert!(
            cal.std_dev("fx").unwrap() > 20.0,
            "sigma fx {:?}",
            cal.std_dev("fx")
        );
    }

    #[test]
    fn too_few_views_name_the_unusable_ones() {
        let (_, board, mut views) = dataset(7, 0.2, &synth::PoseSpec::default(), 4);
        // Make two views collinear: keep only their first row.
        for v in views.iter_mut().take(2) {
            for c in v.corners.iter_mut().skip(9) {
                *c = None;
            }
        }
        let err =
            calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap_err();
        match &err {
            CalibrationError::TooFewViews {
                need: 3,
                got: 2,
                rejected,
            } => {
                assert_eq!(rejected.len(), 2);
                assert!(
                    rejected[0].0 == "view00" && rejected[0].1.contains("collinear"),
                    "{rejected:?}"
                );
            }
            e => panic!("unexpected {e:?}"),
        }
        assert!(err.to_string().contains("view01"));
    }

    #[test]
    fn wrong_corner_counts_and_nan_are_errors() {
        let (_, board, mut views) = dataset(8, 0.2, &synth::PoseSpec::default(), 4);
        views[1].corners.pop();
        let err =
            calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap_err();
        assert!(
            matches!(err, CalibrationError::WrongCornerCount { got: 53, .. }),
            "{err}"
        );
        views[1].corners.push(Some(Vector2::new(f64::NAN, 1.0)));
        let err =
            calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap_err();
        assert_eq!(
            err,
            CalibrationError::NonFiniteCorner {
                view: "view01".into(),
                corner: 53
            }
        );
    }

    #[test]
    fn projection_uncertainty_grows_towards_the_corners() {
        let (_, board, views) = dataset(9, 0.3, &synth::PoseSpec::default(), 15);
        let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
        let centre = cal
            .projection_uncertainty_px(&Vector2::new(640.0, 360.0))
            .unwrap();
        let corner = cal
            .projection_uncertainty_px(&Vector2::new(5.0, 5.0))
            .unwrap();
        assert!(
            centre > 0.0 && corner > centre,
            "centre {centre} corner {corner}"
        );
    }
}

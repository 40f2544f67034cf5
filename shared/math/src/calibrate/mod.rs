//! Intrinsic calibration of one camera from views of a planar board.
//!
//! # Contract
//! [`calibrate`] takes the board, the image size and the corners seen in
//! each view, and returns the camera, every used view's board pose and
//! residuals, the parameter covariance and what was removed or is doubtful
//! ([`Calibration`]); or a [`CalibrationError`] when the input is malformed
//! (wrong corner count, a non-finite corner, a zero image size) or too thin
//! (fewer than 3 usable views, listing why each unusable view was dropped).
//! Nearly parallel views, a poorly determined focal length and parameters
//! not distinguishable from zero are [`CalibrationWarning`]s on an otherwise
//! returned result: the covariance says how little is known. Bad input
//! never panics.
//!
//! # Stages and where they live
//! 1. `init`: a homography per view (checked here, with the input), Zhang's closed form (or
//!    a focal sweep), a pose per view, linear radial distortion.
//! 2. `lm`: Levenberg-Marquardt over the free intrinsics and every view's
//!    pose, by the Schur complement on the intrinsics (cost linear in the
//!    number of views, no dense Jacobian), under the robust loss
//!    [`RobustLoss`] (the crate's one loss, [`crate::loss`]).
//! 3. `outliers`: reject a view or outlier corners, solve again, up to
//!    [`OutlierRejection::max_rounds`] times.
//! 4. `uncertainty`: covariance `s^2 S^-1` of the parameters (each view's
//!    information weighted by `1 /` its design effect when views repeat a
//!    geometry, [`crate::repeats`], kept in [`Calibration::repeats`]),
//!    standard deviations, projection uncertainty, degeneracy warnings.
//!
//! The key design decision: the bundle adjustment has its own solver with
//! analytic Jacobians and the Schur complement rather than the generic
//! [`crate::lsq`] engine, because it must stay fast for hundreds of views.
//!
//! ```
//! use rigcal_math::calibrate::{calibrate, CalibrationOptions, ViewObservation};
//! use rigcal_math::{synth, Board};
//!
//! let mut rng = synth::rng(1);
//! let truth = synth::default_camera();
//! let board = Board::new(9, 6, 0.03).unwrap();
//! let spec = synth::PoseSpec::default();
//! let poses = synth::board_poses(&mut rng, &truth, [1280, 720], &board, &spec, 10).unwrap();
//! let views: Vec<ViewObservation> = synth::observe(&mut rng, &truth, [1280, 720], &board, &poses, 0.0)
//!     .into_iter()
//!     .enumerate()
//!     .map(|(i, corners)| ViewObservation { name: format!("view{i}"), corners })
//!     .collect();
//! let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
//! assert!((cal.camera.fx - truth.fx).abs() < 1e-3);
//! assert!(cal.std_dev("fx").unwrap() >= 0.0);
//! ```

use nalgebra::{DMatrix, Isometry3, Vector2};

use crate::camera::{Camera, CameraModel};
use crate::homography;
use crate::repeats::{RepeatPairs, Repeats};
use crate::zhang::InitMethod;
use crate::Board;

mod init;
mod lm;
pub mod misfit;
mod outliers;
mod uncertainty;

pub use crate::loss::RobustLoss;
use lm::{levenberg_marquardt, Parameterization, SolverView};
use outliers::reject_outliers;
pub use outliers::OutlierRejection;
pub use uncertainty::projection_uncertainty_px;

/// The corners seen in one view: `board.corner_count()` entries, row-major,
/// `None` where a corner was not seen.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewObservation {
    /// The view's name (an image file name), used in removals and errors.
    pub name: String,
    /// Observed pixel of each board corner, row-major; `None` = not seen.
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

/// Options of [`calibrate`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationOptions {
    /// The camera model to fit.
    pub model: CameraModel,
    /// Parameters held at their initial values.
    pub fix: FixedParameters,
    /// Robust loss on each corner's 2-D residual norm, in pixels.
    pub loss: RobustLoss,
    /// Rules of the reject-and-resolve rounds.
    pub outliers: OutlierRejection,
    /// Iteration limit of each Levenberg-Marquardt run (one per round).
    pub max_iterations: usize,
    /// Start from this camera instead of Zhang's closed form.
    pub initial: Option<Camera>,
    /// Views whose board normals all lie within this angle of each other are
    /// called nearly parallel (a focal-length degeneracy).
    pub parallel_views_deg: f64,
    /// A relative standard deviation of `fx` above this is called ill-conditioned.
    pub focal_rel_std_warning: f64,
    /// The covariance is scaled by the residual sigma, but never by less
    /// than this (pixels per coordinate): how well a corner can be located
    /// at best. Without a floor, views that the model fits exactly (the same
    /// frame repeated, noise-free corners) would claim a calibration known
    /// to 0.00 px whatever their geometry.
    pub min_sigma_px: f64,
}

/// [`CalibrationOptions::min_sigma_px`]'s default: about what rigcal's
/// detector reaches on clean, sharp renders (0.016 px measured); real
/// images do worse, never better.
pub const MIN_SIGMA_PX: f64 = 0.02;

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
            min_sigma_px: MIN_SIGMA_PX,
        }
    }
}

/// Why calibration could not produce a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A view's corner list does not match the board.
    #[error("view '{view}' has {got} corners, the {cols}x{rows} board has {expected}")]
    WrongCornerCount {
        /// The view's name.
        view: String,
        /// `cols * rows`.
        expected: usize,
        /// Entries in the view's corner list.
        got: usize,
        /// Inner corners per board row.
        cols: usize,
        /// Inner corners per board column.
        rows: usize,
    },
    /// A seen corner has a NaN or infinite coordinate.
    #[error("view '{view}' corner {corner} is not a finite pixel")]
    NonFiniteCorner {
        /// The view's name.
        view: String,
        /// The corner's row-major index.
        corner: usize,
    },
    /// Fewer views than the closed form needs survived the checks.
    #[error("calibration needs at least {need} usable views, got {got}{}", format_rejected(.rejected))]
    TooFewViews {
        /// Views needed (3).
        need: usize,
        /// Usable views.
        got: usize,
        /// `(view, reason)` of every view that could not be used.
        rejected: Vec<(String, String)>,
    },
    /// Width or height is zero (`width, height` in pixels).
    #[error("the image size must be positive, got {0}x{1}")]
    InvalidImageSize(u32, u32),
    /// Neither Zhang's closed form nor the focal sweep gave a camera, or a
    /// view has no pose for it; the message says which.
    #[error("no initial intrinsics: {0}")]
    InitializationFailed(String),
    /// The cost became non-finite (a corner behind the camera).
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
    NearlyParallelViews {
        /// Largest angle between two views' board normals, degrees.
        max_angle_deg: f64,
    },
    /// The focal length's relative standard deviation is large.
    IllConditionedFocalLength {
        /// The estimated `fx`, pixels.
        fx: f64,
        /// Its standard deviation, pixels.
        std_dev: f64,
    },
    /// A distortion parameter is not distinguishable from zero.
    UndeterminedParameter {
        /// The parameter's name (`"k3"`, `"p1"`, ...).
        name: &'static str,
        /// Its estimate.
        value: f64,
        /// Its standard deviation (at least `|value|`).
        std_dev: f64,
    },
    /// Zhang's closed form was not physical; the principal point started at the image centre.
    ClosedFormFallback,
    /// The optimizer stopped at its iteration limit.
    NotConverged {
        /// Iterations run over every round.
        iterations: usize,
    },
    /// Some combination of parameters has no information at all.
    SingularCovariance,
    /// Views repeat the geometry of others (the same station on later runs)
    /// and their residuals correlate: the covariance counts them by their
    /// design effect ([`crate::repeats`]), not as independent views.
    RepeatedViews {
        /// Views that repeat another's geometry.
        views: usize,
        /// The geometries they repeat.
        stations: usize,
        /// Their residuals' intraclass correlation.
        rho: f64,
        /// What the used views are worth as independent views.
        effective_views: f64,
        /// Views used.
        used: usize,
    },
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
            CalibrationWarning::RepeatedViews { .. } => "repeated_views",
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
            CalibrationWarning::RepeatedViews { views, stations, rho, effective_views, used } => write!(
                f,
                "{views} views repeat the geometry of {stations} stations and their residuals correlate (intraclass correlation {rho:.2}): \
                 the {used} views count as {effective_views:.1} independent views in the covariance; views of new poses add more than repeats"
            ),
        }
    }
}

/// A corner or view removed as an outlier (or unusable).
#[derive(Debug, Clone, PartialEq)]
pub struct Removal {
    /// The view's name.
    pub view: String,
    /// The corner index, or `None` when the whole view was removed.
    pub corner: Option<usize>,
    /// Residual norm (corner) or view RMS, pixels, at removal; NaN if it never entered.
    pub residual_px: f64,
    /// Why, as a sentence with the threshold it exceeded.
    pub reason: String,
}

/// The result of [`calibrate`].
#[derive(Debug, Clone)]
pub struct Calibration {
    /// The calibrated camera.
    pub camera: Camera,
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// Per input view: its board pose, `None` for views not used.
    pub camera_from_board: Vec<Option<Isometry3<f64>>>,
    /// Per input view: RMS of its used corners, `None` for views not used.
    pub view_rms_px: Vec<Option<f64>>,
    /// Per input view and corner: observed minus projected, for corners used.
    pub residuals: Vec<Vec<Option<Vector2<f64>>>>,
    /// OpenCV's RMS: sqrt(sum |r|^2 / corners used).
    pub rms_px: f64,
    /// Corners in the final solve, over every used view.
    pub corners_used: usize,
    /// Residual standard deviation per coordinate (dof-corrected), pixels,
    /// as measured. The covariance is scaled by it, floored at
    /// [`CalibrationOptions::min_sigma_px`].
    pub residual_sigma_px: f64,
    /// Covariance of the full parameter vector `[fx, fy, cx, cy, dist..]`.
    pub covariance: DMatrix<f64>,
    /// Which parameters were held fixed.
    pub fixed: Vec<bool>,
    /// Views and corners left out, in the order they were removed.
    pub removed: Vec<Removal>,
    /// What the caller should know about the result.
    pub warnings: Vec<CalibrationWarning>,
    /// The used views that repeat another's geometry and how much their
    /// residuals correlate ([`crate::repeats`]), per input view (scale 1
    /// for views not used; [`Repeats::views`] counts the used ones): the
    /// covariance weights each used view's information by `1 / scale^2`.
    /// `None` when no used view repeats another or their residuals do not
    /// correlate. [`CalibrationWarning::RepeatedViews`] says the same.
    pub repeats: Option<Repeats>,
    /// Levenberg-Marquardt iterations over every round.
    pub iterations: usize,
    /// Where the initial intrinsics came from.
    pub init: InitMethod,
}

impl Calibration {
    /// Number of views used in the final solve.
    pub fn views_used(&self) -> usize {
        self.camera_from_board
            .iter()
            .filter(|p| p.is_some())
            .count()
    }
}

/// Calibrate one camera. `views` are the input views in order; each must
/// have `board.corner_count()` entries. Which views repeat which is
/// searched from their corners ([`calibrate_with_repeats`] takes a search
/// made once for several solves).
pub fn calibrate(
    board: &Board,
    image_size: [u32; 2],
    views: &[ViewObservation],
    options: &CalibrationOptions,
) -> Result<Calibration, CalibrationError> {
    calibrate_with_repeats(board, image_size, views, options, None)
}

/// [`calibrate`] with `repeats`, the [`RepeatPairs::find`] of `views`'
/// corners (a session solve searches once for the intrinsics and the
/// bundles). A search of another number of views is not theirs: it is
/// ignored and the views searched afresh.
pub fn calibrate_with_repeats(
    board: &Board,
    image_size: [u32; 2],
    views: &[ViewObservation],
    options: &CalibrationOptions,
    repeats: Option<&RepeatPairs>,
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

    let mut warnings = Vec::new();
    let (mut camera, init, aspect) = init::initial_camera_and_poses(
        &mut solver_views,
        &homographies,
        views,
        image_size,
        options,
        &mut warnings,
    )?;

    let param = Parameterization::new(options.model, &options.fix, aspect);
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
        repeats.filter(|r| r.views() == views.len()),
    ))
}

#[allow(clippy::too_many_arguments)]
/// The result at the solution: residuals and RMS per view, covariance and
/// warnings.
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
    pairs: Option<&RepeatPairs>,
) -> Calibration {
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

    // Views that repeat a geometry repeat its systematic error: each used
    // view's information is weighted by its design effect, as the bundle
    // weights it (exact when groups differ in size); the residual sigma
    // stays the plain fitted one.
    let used: Vec<usize> = views.iter().map(|v| v.input_index).collect();
    let pairs = match pairs {
        Some(p) => p.subset(&used),
        None => {
            let corners: Vec<&[Option<Vector2<f64>>]> =
                used.iter().map(|&i| inputs[i].corners.as_slice()).collect();
            RepeatPairs::find(&corners)
        }
    };
    let used_residuals: Vec<&[Option<Vector2<f64>>]> =
        used.iter().map(|&i| residuals[i].as_slice()).collect();
    let repeats = pairs.repeats(camera.fx, &used_residuals);
    let weights = repeats.as_ref().map(Repeats::view_weights);
    let (covariance, residual_sigma_px) = uncertainty::parameter_covariance(
        &camera,
        &views,
        weights.as_deref(),
        param,
        options,
        &mut warnings,
    );
    // Per input view from here on.
    let repeats = repeats.map(|r| {
        let mut view_scale = vec![1.0; inputs.len()];
        for (&i, &s) in used.iter().zip(&r.view_scale) {
            view_scale[i] = s;
        }
        warnings.push(CalibrationWarning::RepeatedViews {
            views: r.repeated_views,
            stations: r.groups,
            rho: r.rho,
            effective_views: r.effective_views,
            used: r.views,
        });
        Repeats { view_scale, ..r }
    });
    uncertainty::degeneracy_warnings(&camera, &views, param, options, &covariance, &mut warnings);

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
        repeats,
        iterations,
        init,
    }
}

#[cfg(test)]
mod tests;

//! `calibration.json`: one camera's calibration with its uncertainty.
//!
//! Keys (contract): `image_size`, `model`, `camera_matrix` (3x3 row-major),
//! `distortion` (OpenCV order), `rms_px` (OpenCV's definition),
//! `std_dev` (by parameter name), `views` (`{name, rms_px, used}`),
//! `removed`, `warnings`, `extrinsics`; plus the covariance, projection
//! uncertainty and solver details.

use nalgebra::Vector2;
use rigcal_math::aggregate::FilteredMean;
use rigcal_math::calibrate::{Calibration, CalibrationOptions, RobustLoss, ViewObservation};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// One input view in `views`, in input order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewEntry {
    /// The view's name as given (an image file name for `rigcal calibrate`,
    /// the name in corners.json, or what the pipeline named the frame).
    pub name: String,
    /// RMS reprojection error of this view's used corners after the final
    /// solve, pixels (OpenCV's definition, per view); `null` when the view
    /// was not used (too few corners, no homography, or removed as an
    /// outlier: see `removed`).
    pub rms_px: Option<f64>,
    /// Whether the view took part in the final solve (`rms_px` is not null).
    pub used: bool,
}

/// One entry of `removed`: a corner or a whole view the solver left out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemovedEntry {
    /// Name of the view (as in `views`).
    pub view: String,
    /// Corner index in the board's row-major order (`row * cols + col`),
    /// or null when the whole view was removed.
    pub corner: Option<usize>,
    /// At the time of removal: the corner's residual norm, or the view's
    /// RMS for a whole view, pixels; null when it never entered the solve
    /// (e.g. a view without a homography).
    pub residual_px: Option<f64>,
    /// Why, as a sentence for people (thresholds included).
    pub reason: String,
}

/// One entry of `warnings`: the result is usable but should be looked at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarningEntry {
    /// Stable machine-readable code, one of `nearly_parallel_views`,
    /// `ill_conditioned_focal_length`, `undetermined_parameter`,
    /// `closed_form_fallback`, `not_converged`, `singular_covariance`,
    /// `model_misfit`.
    pub code: String,
    /// The same warning as a sentence for people, with its figures and what
    /// to do about it; wording may change between versions, `code` does not.
    pub message: String,
}

/// `covariance`: the full covariance of the intrinsics, as the solver's
/// `s^2 (J^T J)^-1` at the solution (see `shared/math/CONVENTIONS.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Covariance {
    /// Row and column names, the parameter-vector order: `fx fy cx cy`
    /// then the model's distortion coefficients in OpenCV order.
    pub parameters: Vec<String>,
    /// Square, row-major, one row per entry of `parameters`; units are the
    /// parameters' (px^2 between `fx fy cx cy`, px between those and a
    /// distortion coefficient, unitless between coefficients). Rows and
    /// columns of fixed parameters are zero. When the normal equations are
    /// singular every other entry is null (infinite) and `warnings` has
    /// `singular_covariance`.
    pub matrix: Vec<Vec<f64>>,
}

/// `projection_uncertainty`: how far, 1-sigma in the worst direction, a
/// fixed viewing ray lands from where this calibration projects it, given
/// only the intrinsics covariance (pose and corner noise not included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProjectionUncertainty {
    /// At the principal point `(cx, cy)`, pixels; null when it cannot be
    /// unprojected.
    pub centre_px: f64,
    /// The largest over a 17x17 grid of pixels from `(0, 0)` to
    /// `(width - 1, height - 1)` (OpenCV pixel centres, corners included),
    /// pixels. Grid points that cannot be unprojected are skipped; null when
    /// none can.
    pub max_px: f64,
    /// Mean over the same grid points, pixels (0 when none can be
    /// unprojected).
    pub mean_px: f64,
}

/// `solver`: how the result was obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverInfo {
    /// The initializer of the intrinsics: `Zhang` (closed form),
    /// `CentredPrincipalPoint` or `FocalSweep` (fallbacks when the closed
    /// form is not physical, which also raise `closed_form_fallback`), or
    /// `Provided` (the caller's initial camera).
    pub init: String,
    /// Levenberg-Marquardt iterations, summed over every outlier-rejection
    /// round.
    pub iterations: usize,
    /// Names of the parameters held fixed (their `std_dev` is 0).
    pub fixed: Vec<String>,
    /// The robust loss: `none`, `huber:PX` or `cauchy:PX` with its
    /// threshold or scale in pixels.
    pub loss: String,
    /// Corners in the final solve, over all used views.
    pub corners_used: usize,
    /// Residual standard deviation per image coordinate, pixels,
    /// corrected for the degrees of freedom: `sqrt(sum of squared residual
    /// components (weighted by the loss) / (components - free intrinsics -
    /// 6 per used view))`, the `s` that scales the covariance; null when no
    /// degree of freedom is left.
    pub residual_sigma_px: f64,
}

/// One corner of [`ViewResiduals::corners`]: `[index, [x, y], [dx, dy]]`,
/// the corner's index in the board's row-major order, where it was observed
/// (pixels, OpenCV convention) and observed minus projected (pixels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CornerResidual(pub usize, pub [f64; 2], pub [f64; 2]);

/// `residuals` entry: the per-corner residuals of one used view after the
/// final solve (corners removed as outliers are not listed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewResiduals {
    /// The view's name (as in `views`).
    pub view: String,
    /// Every corner of the view that took part in the final solve.
    pub corners: Vec<CornerResidual>,
}

/// One input file of [`Provenance::inputs`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputFile {
    /// The path as the user gave it (not canonicalized).
    pub path: String,
    /// SHA-256 of the file's bytes, lower-case hex.
    pub sha256: String,
    /// The file's size in bytes.
    pub bytes: u64,
}

impl InputFile {
    /// The file at `path`, hashed (streamed: a recording never has to fit
    /// in memory); `path` is recorded as given.
    pub fn of(path: &std::path::Path) -> Result<Self, crate::ReportError> {
        use sha2::Digest;
        use std::io::Read;
        let io = |source| crate::ReportError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let mut hasher = sha2::Sha256::new();
        let mut buf = vec![0u8; 1 << 16];
        let mut bytes = 0u64;
        loop {
            let n = file.read(&mut buf).map_err(io)?;
            if n == 0 {
                break;
            }
            hasher.update(&buf[..n]);
            bytes += n as u64;
        }
        Ok(Self {
            path: path.display().to_string(),
            sha256: hex(&hasher.finalize()),
            bytes,
        })
    }

    /// `text` as if it were a file at `path` (a pipeline read from a
    /// recording's metadata, say): its hash and length.
    pub fn of_text(path: &str, text: &str) -> Self {
        use sha2::Digest;
        Self {
            path: path.to_string(),
            sha256: hex(&sha2::Sha256::digest(text.as_bytes())),
            bytes: text.len() as u64,
        }
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// `provenance`: what the result was computed from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// The pipeline configuration (`pipeline.toml`) the result was computed
    /// with, as a file; absent for `rigcal calibrate`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pipeline: Option<InputFile>,
    /// The pipeline configuration's text, as it was read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pipeline_text: Option<String>,
    /// The recording, images or corner files the views came from.
    #[serde(default)]
    pub inputs: Vec<InputFile>,
}

impl Provenance {
    /// The provenance of a session solve: the pipeline file it followed
    /// (`None` when it followed a recording's own pipeline, whose text is
    /// then `pipeline_text`), that pipeline's text, and the recordings,
    /// each hashed now.
    pub fn of_session(
        pipeline: Option<&std::path::Path>,
        pipeline_text: Option<&str>,
        inputs: &[std::path::PathBuf],
    ) -> Result<Self, crate::ReportError> {
        Ok(Self {
            pipeline: pipeline.map(InputFile::of).transpose()?,
            pipeline_text: pipeline_text.map(str::to_string),
            inputs: inputs
                .iter()
                .map(|p| InputFile::of(p))
                .collect::<Result<_, _>>()?,
        })
    }
}

/// The paper's z-score aggregation over runs, reported beside the joint solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
///
/// Written only with `rigcal calibrate --run-size N`; the joint solve, not
/// this, is the file's result.
pub struct Aggregation {
    /// Always `paper_zscore_mean`.
    pub method: String,
    /// A run's value of a parameter is dropped when its `|z|` exceeds this
    /// (`--zscore`).
    pub zscore_threshold: f64,
    /// Views per run (`--run-size`); the last run may have fewer.
    pub run_size: usize,
    /// Every run, in input order, including those that failed.
    pub runs: Vec<RunEntry>,
    /// Per parameter name: `{"mean", "spread", "kept_runs"}`: the
    /// z-score-filtered mean, the population standard deviation of all
    /// successful runs (the paper's eq. 21), and the indices into the
    /// successful runs whose value was kept. Non-finite figures are null.
    pub parameters: Map<String, Value>,
    /// 3x3 row-major from the means of `fx fy cx cy` (zero skew), OpenCV
    /// pixel convention.
    pub camera_matrix: [[f64; 3]; 3],
    /// Means of the distortion coefficients, OpenCV order.
    pub distortion: Vec<f64>,
}

/// One run of [`Aggregation::runs`]: a separate calibration of consecutive
/// views.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEntry {
    /// Names of the run's views, in input order.
    pub views: Vec<String>,
    /// The run's parameter vector `[fx, fy, cx, cy, distortion...]` (pixels
    /// for the first four, OpenCV order after); null when the run failed.
    pub params: Option<Vec<f64>>,
    /// The run's RMS reprojection error, pixels; null when it failed.
    pub rms_px: Option<f64>,
    /// Why the run could not be calibrated; null when it succeeded.
    pub error: Option<String>,
}

/// A whole `calibration.json` (the key table in the README is the
/// contract). Serialized in field order; [`CalibrationFile::to_json`] is the
/// one way files are written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFile {
    /// Version of rigcal that wrote the file (the workspace version).
    pub rigcal_version: String,
    /// The camera's id (`left`, `rgb`, ...; frame `camera_<id>`): set by
    /// the pipeline and `rigcal solve-session`, and by `rigcal calibrate
    /// --camera`; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<String>,
    /// `[width, height]` in pixels.
    pub image_size: [u32; 2],
    /// Camera model: `brown5`, `brown8` or `kb4`.
    pub model: String,
    /// `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, pixels, row-major; OpenCV
    /// pixel convention (the centre of the top-left pixel is `(0, 0)`).
    pub camera_matrix: [[f64; 3]; 3],
    /// Distortion coefficients in OpenCV order: `k1 k2 p1 p2 k3` (brown5),
    /// `k1 k2 p1 p2 k3 k4 k5 k6` (brown8), `k1 k2 k3 k4` (kb4, OpenCV
    /// fisheye).
    pub distortion: Vec<f64>,
    /// OpenCV's RMS reprojection error over the used corners, pixels:
    /// `sqrt(sum of squared 2-D residual norms / corners used)`.
    pub rms_px: f64,
    /// 1-sigma of every parameter by name (`fx`, `fy`, `cx`, `cy`, `k1`,
    /// ...), in the parameter's unit (pixels for the first four); 0 when
    /// held fixed, null when not finite.
    pub std_dev: Map<String, Value>,
    /// Every input view, in input order.
    pub views: Vec<ViewEntry>,
    /// Corners and views the outlier rejection (or the initializer) left
    /// out, in the order they were removed.
    pub removed: Vec<RemovedEntry>,
    /// Conditions that make the result doubtful; empty when there are none.
    pub warnings: Vec<WarningEntry>,
    /// Reprojection uncertainty from the intrinsics covariance.
    pub projection_uncertainty: ProjectionUncertainty,
    /// Whether the lens model fits the data (residual structure,
    /// cross-validation of two halves of the views); absent when not
    /// assessed. See [`ModelFit`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_fit: Option<ModelFit>,
    /// The full parameter covariance.
    pub covariance: Covariance,
    /// Initializer, iterations, fixed parameters, loss and residual sigma.
    pub solver: SolverInfo,
    /// With `--run-size`: the paper's per-run aggregation; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aggregation: Option<Aggregation>,
    /// Transforms whose child is this camera (see [`crate::extrinsics`]).
    /// Filled by the extrinsics solver; empty for a single-camera calibration.
    #[serde(default)]
    pub extrinsics: Vec<crate::extrinsics::ExtrinsicEntry>,
    /// Extrinsic methods that could not run, and why; omitted when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extrinsics_skipped: Vec<crate::extrinsics::SkippedMethod>,
    /// Per used view, the residual of every corner in the final solve.
    #[serde(default)]
    pub residuals: Vec<ViewResiduals>,
    /// The inputs the result was computed from; absent when unknown.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// calibration.json's `model_fit`: what
/// `rigcal_math::calibrate::misfit::assess_fit` found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFit {
    /// The model does not fit (a `model_misfit` warning says so too).
    pub misfit: bool,
    /// Normal score of the residuals' spatial structure over 8x6 bins of
    /// the image: about 0 when the model fits; above 3.5 calls a misfit.
    pub structure_z: Option<f64>,
    /// Normal score of the mean radial residual binned by distance from the
    /// principal point; same scale.
    pub radial_z: Option<f64>,
    /// The largest mean residual of a bin, pixels.
    pub max_bin_mean_px: Option<f64>,
    /// Two halves of the used views (alternating) solved alone and their
    /// projections compared where the views covered the image; absent with
    /// fewer than 6 used views.
    pub cross_validation: Option<CrossValidationEntry>,
    /// When `misfit`: a model whose residuals show no structure on the same
    /// views (`kb4`, `brown8`), if one does.
    pub better_model: Option<String>,
    /// With a `better_model`: the 90th percentile of its projections'
    /// difference from this model's where the views covered the image,
    /// pixels, after the best common rotation (halves of the views share a
    /// misfit's bias, so `cross_validation` misses most of it; this does
    /// not).
    #[serde(default)]
    pub model_difference_p90_px: Option<f64>,
    /// The estimate of this fit's projection error beyond what
    /// `projection_uncertainty` says, p90 over the covered image, pixels:
    /// the larger of half `cross_validation.diff_p90_px` and
    /// `model_difference_p90_px`.
    #[serde(default)]
    pub projection_error_p90_px: Option<f64>,
}

/// `model_fit.cross_validation`, pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossValidationEntry {
    /// Views in each half.
    pub views: [usize; 2],
    /// Median difference of the halves' projections (after the best common
    /// rotation of the rays).
    pub diff_p50_px: f64,
    /// 90th percentile of that difference.
    pub diff_p90_px: f64,
    /// Its largest value.
    pub diff_max_px: f64,
    /// 90th percentile of what corner noise alone predicts for it.
    pub noise_p90_px: f64,
}

impl CalibrationFile {
    /// Records `fit` as `model_fit`, with a `model_misfit` warning when it
    /// calls a misfit.
    pub fn set_model_fit(&mut self, fit: &rigcal_math::calibrate::misfit::FitAssessment) {
        let cv = fit.cross_validation.as_ref().map(|c| CrossValidationEntry {
            views: c.views,
            diff_p50_px: c.diff_p50_px,
            diff_p90_px: c.diff_p90_px,
            diff_max_px: c.diff_max_px,
            noise_p90_px: c.noise_p90_px,
        });
        if fit.misfit {
            let scores = fit.structure.as_ref().map_or(String::new(), |s| {
                format!(
                    " (structure score {:.1}, radial {}; above {} is a pattern, not noise)",
                    s.z,
                    s.radial_z.map_or("-".to_string(), |z| format!("{z:.1}")),
                    rigcal_math::calibrate::misfit::MISFIT_Z
                )
            });
            let halves = cv.as_ref().map_or(String::new(), |c| {
                let verdict = if c.diff_p90_px > c.noise_p90_px {
                    "more than noise alone predicts"
                } else {
                    "within what noise alone predicts"
                };
                format!(
                    "; two halves of the views disagree by {:.2} px (p90), {verdict} ({:.2} px)",
                    c.diff_p90_px, c.noise_p90_px
                )
            });
            let beyond_noise = fit.model_difference_p90_px.is_some()
                || cv.as_ref().is_some_and(|c| c.diff_p90_px > c.noise_p90_px);
            let effect = fit.projection_error_p90_px().filter(|_| beyond_noise).map_or(String::new(), |e| {
                format!(
                    "; the projection error this leaves is about {e:.2} px (p90), which the covariance does not include"
                )
            });
            let better = fit.better_model.as_ref().map_or(
                "; no other model fits these views better".to_string(),
                |(m, _)| format!("; {m} fits them: calibrate with --model {m}"),
            );
            self.warnings.push(WarningEntry {
                code: "model_misfit".into(),
                message: format!(
                    "the residuals have a pattern the {} model cannot follow{scores}{halves}{effect}{better}",
                    self.model
                ),
            });
        }
        self.model_fit = Some(ModelFit {
            misfit: fit.misfit,
            structure_z: fit.structure.as_ref().map(|s| s.z),
            radial_z: fit.structure.as_ref().and_then(|s| s.radial_z),
            max_bin_mean_px: fit.structure.as_ref().map(|s| s.max_bin_mean_px),
            cross_validation: cv,
            better_model: fit.better_model.as_ref().map(|(m, _)| m.to_string()),
            model_difference_p90_px: fit.model_difference_p90_px,
            projection_error_p90_px: fit.projection_error_p90_px(),
        });
    }
}

fn finite_or_null(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

impl CalibrationFile {
    /// The file of a calibration of `observations` (the input views, in the
    /// order they were calibrated).
    ///
    /// The views pair with the calibration's per-view results by position;
    /// if the lengths differ, `views` gets the shorter count.
    /// `camera`, `aggregation`, `extrinsics`, `extrinsics_skipped` and
    /// `provenance` start empty for the caller to fill. Non-finite figures (a
    /// singular covariance, say) are kept as they are and become null in
    /// [`Self::to_json`].
    pub fn new(
        cal: &Calibration,
        observations: &[ViewObservation],
        options: &CalibrationOptions,
    ) -> Self {
        let view_names: Vec<String> = observations.iter().map(|v| v.name.clone()).collect();
        let model = cal.camera.model;
        let names = model.param_names();
        let std = cal.std_devs();
        let mut std_dev = Map::new();
        for (n, s) in names.iter().zip(&std) {
            std_dev.insert((*n).to_string(), finite_or_null(*s));
        }
        let k = cal.camera.camera_matrix();
        let camera_matrix = [
            [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
            [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
            [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
        ];
        let views = view_names
            .iter()
            .zip(&cal.view_rms_px)
            .map(|(name, rms)| ViewEntry {
                name: name.clone(),
                rms_px: *rms,
                used: rms.is_some(),
            })
            .collect();
        let removed = cal
            .removed
            .iter()
            .map(|r| RemovedEntry {
                view: r.view.clone(),
                corner: r.corner,
                residual_px: r.residual_px.is_finite().then_some(r.residual_px),
                reason: r.reason.clone(),
            })
            .collect();
        let warnings = cal
            .warnings
            .iter()
            .map(|w| WarningEntry {
                code: w.code().to_string(),
                message: w.to_string(),
            })
            .collect();
        let grid: Vec<f64> = cal
            .projection_uncertainty_grid(17)
            .into_iter()
            .map(|(_, u)| u)
            .collect();
        let centre = cal
            .projection_uncertainty_px(&Vector2::new(cal.camera.cx, cal.camera.cy))
            .unwrap_or(f64::NAN);
        let projection_uncertainty = ProjectionUncertainty {
            centre_px: centre,
            max_px: grid.iter().cloned().fold(f64::NAN, f64::max),
            mean_px: grid.iter().sum::<f64>() / grid.len().max(1) as f64,
        };
        let covariance = Covariance {
            parameters: names.iter().map(|s| s.to_string()).collect(),
            matrix: (0..cal.covariance.nrows())
                .map(|r| {
                    (0..cal.covariance.ncols())
                        .map(|c| cal.covariance[(r, c)])
                        .collect()
                })
                .collect(),
        };
        let solver = SolverInfo {
            init: format!("{:?}", cal.init),
            iterations: cal.iterations,
            fixed: names
                .iter()
                .zip(&cal.fixed)
                .filter(|(_, f)| **f)
                .map(|(n, _)| n.to_string())
                .collect(),
            loss: match options.loss {
                RobustLoss::None => "none".into(),
                RobustLoss::Huber { threshold_px } => format!("huber:{threshold_px}"),
                RobustLoss::Cauchy { scale_px } => format!("cauchy:{scale_px}"),
            },
            corners_used: cal.corners_used,
            residual_sigma_px: cal.residual_sigma_px,
        };
        let residuals = observations
            .iter()
            .zip(&cal.residuals)
            .filter(|(_, r)| r.iter().any(Option::is_some))
            .map(|(obs, r)| ViewResiduals {
                view: obs.name.clone(),
                corners: obs
                    .corners
                    .iter()
                    .zip(r)
                    .enumerate()
                    .filter_map(|(i, (o, r))| match (o, r) {
                        (Some(o), Some(r)) => Some(CornerResidual(i, [o.x, o.y], [r.x, r.y])),
                        _ => None,
                    })
                    .collect(),
            })
            .collect();
        Self {
            rigcal_version: env!("CARGO_PKG_VERSION").to_string(),
            camera: None,
            image_size: cal.image_size,
            model: model.name().to_string(),
            camera_matrix,
            distortion: cal.camera.distortion_coefficients().to_vec(),
            rms_px: cal.rms_px,
            std_dev,
            views,
            removed,
            warnings,
            projection_uncertainty,
            model_fit: None,
            covariance,
            solver,
            aggregation: None,
            extrinsics: Vec::new(),
            extrinsics_skipped: Vec::new(),
            residuals,
            provenance: None,
        }
    }

    /// Pretty JSON with a trailing newline. Non-finite numbers become null.
    ///
    /// Deterministic: the same file gives the same bytes (keys in field
    /// order, `std_dev` in parameter order), which is what lets the pipeline
    /// and `rigcal solve-session` be compared byte for byte.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("calibration file serializes");
        s.push('\n');
        s
    }
}

/// The aggregation section from per-run results.
///
/// `filtered` is the z-score-filtered mean of each parameter of `model`, in
/// parameter-vector order (`[fx, fy, cx, cy, distortion...]`), one entry
/// per parameter; `threshold` is the `|z|` limit that produced it and
/// `run_size` the views per run, both only recorded. Panics when `filtered`
/// has fewer than four entries (the caller builds it from at least one
/// successful run, which always has them all).
pub fn aggregation_section(
    model: rigcal_math::CameraModel,
    run_size: usize,
    threshold: f64,
    runs: Vec<RunEntry>,
    filtered: &[FilteredMean],
) -> Aggregation {
    let names = model.param_names();
    let mut parameters = Map::new();
    for (n, f) in names.iter().zip(filtered) {
        let mut o = Map::new();
        o.insert("mean".into(), finite_or_null(f.mean));
        o.insert("spread".into(), finite_or_null(f.spread));
        o.insert("kept_runs".into(), Value::from(f.kept.clone()));
        parameters.insert((*n).to_string(), Value::Object(o));
    }
    let p: Vec<f64> = filtered.iter().map(|f| f.mean).collect();
    Aggregation {
        method: "paper_zscore_mean".into(),
        zscore_threshold: threshold,
        run_size,
        runs,
        parameters,
        camera_matrix: [[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]],
        distortion: p[4..].to_vec(),
    }
}

#[cfg(test)]
mod provenance_tests {
    use super::*;

    #[test]
    fn input_files_carry_their_sha256_and_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, "abc").unwrap();
        let f = InputFile::of(&p).unwrap();
        // SHA-256("abc"), FIPS 180-2's test vector.
        assert_eq!(
            f.sha256,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(f.bytes, 3);
        assert_eq!(f.path, p.display().to_string());
        assert_eq!(InputFile::of_text("x", "abc").sha256, f.sha256);
        let missing = InputFile::of(&dir.path().join("none")).unwrap_err();
        assert!(missing.to_string().contains("none"), "{missing}");
    }
}

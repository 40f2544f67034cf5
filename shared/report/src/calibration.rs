//! `calibration.json`: one camera's calibration with its uncertainty.
//!
//! Keys (contract): `image_size`, `model`, `camera_matrix` (3x3 row-major),
//! `distortion` (OpenCV order), `rms_px` (OpenCV's definition),
//! `std_dev` (by parameter name), `views` (`{name, rms_px, used}`),
//! `removed`, `warnings`, `extrinsics`; plus the covariance, projection
//! uncertainty and solver details.

use nalgebra::Vector2;
use rigcal_math::aggregate::FilteredMean;
use rigcal_math::calibrate::{Calibration, CalibrationOptions, RobustLoss};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewEntry {
    pub name: String,
    pub rms_px: Option<f64>,
    pub used: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemovedEntry {
    pub view: String,
    /// Corner index, or null when the whole view was removed.
    pub corner: Option<usize>,
    pub residual_px: Option<f64>,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarningEntry {
    pub code: String,
    pub message: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Covariance {
    pub parameters: Vec<String>,
    pub matrix: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProjectionUncertainty {
    /// 1-sigma, worst direction, at the image centre.
    pub centre_px: f64,
    /// The largest over a 17x17 grid spanning the image.
    pub max_px: f64,
    /// Mean over the same grid.
    pub mean_px: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverInfo {
    pub init: String,
    pub iterations: usize,
    pub fixed: Vec<String>,
    pub loss: String,
    pub corners_used: usize,
    pub residual_sigma_px: f64,
}

/// The paper's z-score aggregation over runs, reported beside the joint solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aggregation {
    pub method: String,
    pub zscore_threshold: f64,
    pub run_size: usize,
    pub runs: Vec<RunEntry>,
    /// Per parameter: the z-score-filtered mean and the runs it kept.
    pub parameters: Map<String, Value>,
    pub camera_matrix: [[f64; 3]; 3],
    pub distortion: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEntry {
    pub views: Vec<String>,
    pub params: Option<Vec<f64>>,
    pub rms_px: Option<f64>,
    pub error: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFile {
    pub rigcal_version: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<String>,
    pub image_size: [u32; 2],
    pub model: String,
    pub camera_matrix: [[f64; 3]; 3],
    pub distortion: Vec<f64>,
    pub rms_px: f64,
    pub std_dev: Map<String, Value>,
    pub views: Vec<ViewEntry>,
    pub removed: Vec<RemovedEntry>,
    pub warnings: Vec<WarningEntry>,
    pub projection_uncertainty: ProjectionUncertainty,
    pub covariance: Covariance,
    pub solver: SolverInfo,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aggregation: Option<Aggregation>,
    /// Filled by the extrinsics solver; empty for a single-camera calibration.
    #[serde(default)]
    pub extrinsics: Vec<crate::extrinsics::ExtrinsicEntry>,
    /// Extrinsic methods that could not run, and why.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extrinsics_skipped: Vec<crate::extrinsics::SkippedMethod>,
}

fn finite_or_null(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

impl CalibrationFile {
    /// The file of a calibration; `view_names` are the input views in order.
    pub fn new(cal: &Calibration, view_names: &[String], options: &CalibrationOptions) -> Self {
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
        let [w, h] = cal.image_size;
        let mut grid = Vec::new();
        for i in 0..17 {
            for j in 0..17 {
                let p = Vector2::new(
                    (w as f64 - 1.0) * i as f64 / 16.0,
                    (h as f64 - 1.0) * j as f64 / 16.0,
                );
                if let Some(u) = cal.projection_uncertainty_px(&p) {
                    grid.push(u);
                }
            }
        }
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
            covariance,
            solver,
            aggregation: None,
            extrinsics: Vec::new(),
            extrinsics_skipped: Vec::new(),
        }
    }

    /// Pretty JSON with a trailing newline. Non-finite numbers become null.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("calibration file serializes");
        s.push('\n');
        s
    }
}

/// The aggregation section from per-run results.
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

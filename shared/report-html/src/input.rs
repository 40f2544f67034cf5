//! Reading result files for the report, leniently: each key of
//! calibration.json and summary.json is read on its own, so a file of an
//! older version (no `residuals`, no `scene`) or with one unreadable key
//! still reports everything else, and says what is missing.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, Isometry3};
use rigcal_math::{Camera, CameraModel};
use rigcal_report::calibration::{
    InputFile, Provenance, RemovedEntry, ViewEntry, ViewResiduals, WarningEntry,
};
use rigcal_report::extrinsics::{ExtrinsicEntry, SkippedMethod};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::Value;

use crate::ReportHtmlError;

/// A camera's result file.
pub const CALIBRATION_FILE: &str = "calibration.json";
/// A pipeline run's summary file.
pub const SUMMARY_FILE: &str = "summary.json";

/// One camera's calibration, as far as its file could be read.
#[derive(Debug, Clone)]
pub(crate) struct CameraResult {
    /// The directory of its calibration.json.
    pub dir: PathBuf,
    /// The camera's id (`camera` in the file, else the directory's name).
    pub id: String,
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// The model's name as the file gives it.
    pub model: String,
    /// The camera, when the model, camera matrix and distortion read.
    pub camera: Option<Camera>,
    /// The file's `rigcal_version`, when present.
    pub rigcal_version: Option<String>,
    pub rms_px: Option<f64>,
    /// `std_dev` in file order; `None` for null.
    pub std_dev: Vec<(String, Option<f64>)>,
    pub views: Vec<ViewEntry>,
    pub removed: Vec<RemovedEntry>,
    pub warnings: Vec<WarningEntry>,
    /// The parameter covariance (null entries read as infinite), when its
    /// size fits the model.
    pub covariance: Option<DMatrix<f64>>,
    pub residual_sigma_px: Option<f64>,
    pub corners_used: Option<usize>,
    pub residuals: Vec<ViewResiduals>,
    pub extrinsics: Vec<ExtrinsicEntry>,
    pub skipped: Vec<SkippedMethod>,
    /// The recording, images or corner files `provenance` names (empty for
    /// a file without provenance).
    pub inputs: Vec<InputFile>,
    /// What could not be read or shown, as sentences naming the file.
    pub notes: Vec<String>,
}

/// summary.json's `scene` (see `rigcal_session::SceneSummary`).
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct SceneInput {
    pub reference: String,
    pub map_from_rig: [[f64; 4]; 4],
    pub board: BoardInput,
    pub stations: Vec<StationInput>,
    pub board_poses: Vec<BoardPoseInput>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct BoardInput {
    pub cols: usize,
    pub rows: usize,
    pub square_m: f64,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct StationInput {
    pub waypoint: usize,
    pub map_from_base: PlanarInput,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct PlanarInput {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_deg: f64,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct BoardPoseInput {
    pub lift_height_m: f64,
    pub map_from_board: [[f64; 4]; 4],
}

/// A pipeline run's summary.json, as far as it could be read.
#[derive(Debug, Clone, Default)]
pub(crate) struct SessionInput {
    pub extrinsics: Vec<ExtrinsicEntry>,
    pub skipped: Vec<SkippedMethod>,
    pub notes: Vec<String>,
    pub scene: Option<SceneInput>,
    /// What could not be read or shown.
    pub notes_for_report: Vec<String>,
}

/// Everything found in a result directory.
#[derive(Debug, Clone, Default)]
pub(crate) struct Results {
    pub cameras: Vec<CameraResult>,
    pub session: Option<SessionInput>,
    /// Camera files of a pipeline dir that could not be read, as sentences.
    pub unreadable: Vec<String>,
    /// The directory had a calibration.json of its own (not a pipeline dir).
    pub single: bool,
}

impl Results {
    /// A pipeline out dir (cameras in subdirectories), not one result.
    pub fn is_pipeline(&self) -> bool {
        !self.single
    }
}

/// `T` from `value[key]`; absent or null gives `None` silently, a value that
/// does not read gives `None` and a note.
fn key<T: DeserializeOwned>(
    value: &Value,
    k: &str,
    path: &Path,
    notes: &mut Vec<String>,
) -> Option<T> {
    match value.get(k) {
        None | Some(Value::Null) => None,
        Some(v) => match T::deserialize(v) {
            Ok(t) => Some(t),
            Err(e) => {
                notes.push(format!(
                    "{}: `{k}` does not read ({e}); left out",
                    path.display()
                ));
                None
            }
        },
    }
}

fn read_json(path: &Path) -> Result<Value, ReportHtmlError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportHtmlError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| ReportHtmlError::Format {
        path: path.to_path_buf(),
        message: format!("not valid JSON: {e}"),
    })
}

/// Reads `dir/calibration.json`.
pub(crate) fn read_camera(dir: &Path) -> Result<CameraResult, ReportHtmlError> {
    let path = dir.join(CALIBRATION_FILE);
    let v = read_json(&path)?;
    if !v.is_object() {
        return Err(ReportHtmlError::Format {
            path,
            message: "not a calibration.json (the document is not an object)".into(),
        });
    }
    let mut notes = Vec::new();
    let image_size: [u32; 2] =
        key(&v, "image_size", &path, &mut notes).ok_or_else(|| ReportHtmlError::Format {
            path: path.clone(),
            message: "no readable `image_size` ([width, height]): not a calibration.json".into(),
        })?;
    if image_size[0] == 0 || image_size[1] == 0 {
        return Err(ReportHtmlError::Format {
            path,
            message: format!("`image_size` {image_size:?} is empty"),
        });
    }
    let id = key::<String>(&v, "camera", &path, &mut notes).unwrap_or_else(|| {
        dir.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "camera".into())
    });
    let model: String = key(&v, "model", &path, &mut notes).unwrap_or_default();
    let k: Option<[[f64; 3]; 3]> = key(&v, "camera_matrix", &path, &mut notes);
    let distortion: Option<Vec<f64>> = key(&v, "distortion", &path, &mut notes);
    let camera = match (CameraModel::from_name(&model), k, &distortion) {
        (Some(m), Some(k), Some(d)) => {
            let mut params = vec![k[0][0], k[1][1], k[0][2], k[1][2]];
            params.extend_from_slice(d);
            match Camera::from_params(m, &params) {
                Ok(c) => Some(c),
                Err(e) => {
                    notes.push(format!(
                        "{}: the camera does not read ({e}): model plots left out",
                        path.display()
                    ));
                    None
                }
            }
        }
        _ => {
            notes.push(format!(
                "{}: no readable `model`, `camera_matrix` and `distortion`: the uncertainty and distortion plots are left out",
                path.display()
            ));
            None
        }
    };
    let std_dev = v
        .get("std_dev")
        .and_then(Value::as_object)
        .map(|o| o.iter().map(|(n, s)| (n.clone(), s.as_f64())).collect())
        .unwrap_or_default();
    let covariance = v
        .get("covariance")
        .and_then(|c| c.get("matrix"))
        .and_then(|m| Vec::<Vec<Option<f64>>>::deserialize(m).ok())
        .and_then(|rows| {
            let n = rows.len();
            let fits = camera.is_none_or(|c| c.model.param_len() == n);
            (fits && n > 0 && rows.iter().all(|r| r.len() == n))
                .then(|| DMatrix::from_fn(n, n, |r, c| rows[r][c].unwrap_or(f64::INFINITY)))
        });
    if covariance.is_none() {
        notes.push(format!(
            "{}: no readable `covariance` of the model's size: the projection-uncertainty map is left out",
            path.display()
        ));
    }
    let solver = v.get("solver").cloned().unwrap_or(Value::Null);
    let residuals: Vec<ViewResiduals> = key(&v, "residuals", &path, &mut notes).unwrap_or_default();
    if residuals.is_empty() {
        notes.push(format!(
            "{}: no `residuals` (a file from before rigcal wrote them, or no used view): the residual, histogram and coverage plots are left out",
            path.display()
        ));
    }
    Ok(CameraResult {
        dir: dir.to_path_buf(),
        id,
        image_size,
        model,
        camera,
        rigcal_version: key(&v, "rigcal_version", &path, &mut notes),
        rms_px: v.get("rms_px").and_then(Value::as_f64),
        std_dev,
        views: key(&v, "views", &path, &mut notes).unwrap_or_default(),
        removed: key(&v, "removed", &path, &mut notes).unwrap_or_default(),
        warnings: key(&v, "warnings", &path, &mut notes).unwrap_or_default(),
        covariance,
        residual_sigma_px: solver.get("residual_sigma_px").and_then(Value::as_f64),
        corners_used: solver
            .get("corners_used")
            .and_then(Value::as_u64)
            .map(|n| n as usize),
        residuals,
        extrinsics: key(&v, "extrinsics", &path, &mut notes).unwrap_or_default(),
        skipped: key(&v, "extrinsics_skipped", &path, &mut notes).unwrap_or_default(),
        inputs: key::<Provenance>(&v, "provenance", &path, &mut notes)
            .map(|p| p.inputs)
            .unwrap_or_default(),
        notes,
    })
}

/// Reads `path` (a summary.json); a file that is not JSON gives a session
/// with only that note.
fn read_session(path: &Path) -> SessionInput {
    let mut s = SessionInput::default();
    let v = match read_json(path) {
        Ok(v) => v,
        Err(e) => {
            s.notes_for_report.push(e.to_string());
            return s;
        }
    };
    let n = &mut s.notes_for_report;
    s.extrinsics = key(&v, "extrinsics", path, n).unwrap_or_default();
    s.skipped = key(&v, "extrinsics_skipped", path, n).unwrap_or_default();
    s.notes = key(&v, "notes", path, n).unwrap_or_default();
    s.scene = key(&v, "scene", path, n);
    if s.scene.is_none() {
        n.push(format!(
            "{}: no `scene` (no [scene] configured, or a summary from before rigcal wrote it): the session views are left out",
            path.display()
        ));
    }
    s
}

/// Everything in `dir`: its own calibration.json, or the camera
/// subdirectories and summary.json of a pipeline run.
pub(crate) fn read_results(dir: &Path) -> Result<Results, ReportHtmlError> {
    if dir.join(CALIBRATION_FILE).exists() {
        return Ok(Results {
            cameras: vec![read_camera(dir)?],
            session: None,
            unreadable: Vec::new(),
            single: true,
        });
    }
    let entries = std::fs::read_dir(dir).map_err(|source| ReportHtmlError::Read {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut subdirs: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.join(CALIBRATION_FILE).is_file())
        .collect();
    subdirs.sort();
    let summary = dir.join(SUMMARY_FILE);
    if subdirs.is_empty() && !summary.is_file() {
        return Err(ReportHtmlError::NotAResultDir {
            dir: dir.to_path_buf(),
        });
    }
    let mut results = Results::default();
    for d in subdirs {
        match read_camera(&d) {
            Ok(c) => results.cameras.push(c),
            Err(e) => results
                .unreadable
                .push(format!("{e}; that camera is left out of the report")),
        }
    }
    if summary.is_file() {
        results.session = Some(read_session(&summary));
    }
    Ok(results)
}

/// The isometry of a 4x4 row-major matrix (rotation re-orthonormalized).
pub(crate) fn isometry(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let mat = nalgebra::Matrix3::from_fn(|r, c| m[r][c]);
    let rot = nalgebra::Rotation3::from_matrix(&mat);
    Isometry3::from_parts(
        nalgebra::Translation3::new(m[0][3], m[1][3], m[2][3]),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    )
}

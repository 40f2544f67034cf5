//! calibration.json and summary.json as a [`ResultSet`], and the minimal
//! calibration.json `rigcal export --format json` makes from another
//! format.
//!
//! Reading takes only what the model holds (camera, model, image size,
//! camera matrix, distortion, RMS, `stereo` extrinsics), through
//! `serde_json::Value`: statistics a converted file leaves null do not stop
//! it.

use std::path::Path;

use rigcal_report::calibration::{
    CalibrationFile, Covariance, InputFile, ProjectionUncertainty, Provenance, SolverInfo,
};
use rigcal_report::extrinsics::ExtrinsicEntry;
use serde_json::Value;

use crate::{camera_result, files, CameraResult, ExportError, Layout, ResultSet, WriteReport};

fn field<'v>(path: &Path, v: &'v Value, key: &str) -> Result<&'v Value, ExportError> {
    v.get(key)
        .ok_or_else(|| ExportError::format(path, format!("`{key}` is missing")))
}

fn f64_of(path: &Path, v: &Value, what: &str) -> Result<f64, ExportError> {
    v.as_f64()
        .ok_or_else(|| ExportError::format(path, format!("`{what}` is not a number")))
}

/// One camera of a calibration.json document.
fn camera_of(path: &Path, v: &Value, fallback_id: &str) -> Result<CameraResult, ExportError> {
    let model_name = field(path, v, "model")?
        .as_str()
        .ok_or_else(|| ExportError::format(path, "`model` is not a string"))?;
    let model = rigcal_math::CameraModel::from_name(model_name)
        .ok_or_else(|| ExportError::format(path, format!("unknown camera model `{model_name}`")))?;
    let size = field(path, v, "image_size")?
        .as_array()
        .filter(|a| a.len() == 2)
        .and_then(|a| {
            Some([
                u32::try_from(a[0].as_u64()?).ok()?,
                u32::try_from(a[1].as_u64()?).ok()?,
            ])
        })
        .ok_or_else(|| ExportError::format(path, "`image_size` is not [width, height]"))?;
    let rows = field(path, v, "camera_matrix")?
        .as_array()
        .filter(|r| r.len() == 3)
        .ok_or_else(|| ExportError::format(path, "`camera_matrix` is not 3x3"))?;
    let mut k = [[0.0; 3]; 3];
    for (r, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|c| c.len() == 3)
            .ok_or_else(|| ExportError::format(path, "`camera_matrix` is not 3x3"))?;
        for (c, x) in row.iter().enumerate() {
            k[r][c] = f64_of(path, x, &format!("camera_matrix[{r}][{c}]"))?;
        }
    }
    let dist = field(path, v, "distortion")?
        .as_array()
        .ok_or_else(|| ExportError::format(path, "`distortion` is not a list"))?
        .iter()
        .enumerate()
        .map(|(i, x)| f64_of(path, x, &format!("distortion[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    let id = v
        .get("camera")
        .and_then(Value::as_str)
        .unwrap_or(fallback_id)
        .to_string();
    let rms = v.get("rms_px").and_then(Value::as_f64);
    camera_result(path, id, model, &k, &dist, size, rms)
}

fn entries(path: &Path, v: &Value) -> Result<Vec<ExtrinsicEntry>, ExportError> {
    match v.get("extrinsics") {
        None | Some(Value::Null) => Ok(Vec::new()),
        Some(e) => serde_json::from_value(e.clone())
            .map_err(|e| ExportError::format(path, format!("`extrinsics`: {e}"))),
    }
}

fn parse(path: &Path, text: &str) -> Result<Value, ExportError> {
    serde_json::from_str(text)
        .map_err(|e| ExportError::format(path, format!("not valid JSON: {e}")))
}

fn read_text(path: &Path) -> Result<String, ExportError> {
    std::fs::read_to_string(path).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A calibration.json (one camera; its stereo entries need the other
/// camera, so none are kept). A summary.json is refused with a hint.
pub fn read_file(path: &Path, text: &str) -> Result<ResultSet, ExportError> {
    let v = parse(path, text)?;
    if v.get("camera_matrix").is_none() && v.get("extrinsics").is_some() {
        return Err(ExportError::format(
            path,
            "a summary holds no intrinsics: give the result directory (it has each camera's calibration.json)",
        ));
    }
    let cam = camera_of(path, &v, "camera")?;
    let mut set = ResultSet {
        cameras: vec![cam],
        pairs: Vec::new(),
    };
    set.add_stereo_entries(&entries(path, &v)?);
    Ok(set)
}

/// A result directory: `DIR/calibration.json` (one camera), or
/// `DIR/<id>/calibration.json` for each camera with the stereo entries of
/// `DIR/summary.json` (or, without one, of the cameras' own files).
pub fn read_dir(dir: &Path) -> Result<ResultSet, ExportError> {
    let single = dir.join(files::CALIBRATION);
    if single.is_file() {
        return read_file(&single, &read_text(&single)?);
    }
    let mut subdirs: Vec<_> = std::fs::read_dir(dir)
        .map_err(|source| ExportError::Io {
            path: dir.to_path_buf(),
            source,
        })?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.join(files::CALIBRATION).is_file())
        .collect();
    subdirs.sort();
    if subdirs.is_empty() {
        return Err(ExportError::format(
            dir,
            "holds no calibration.json (neither in it nor in a camera's subdirectory)",
        ));
    }
    let mut set = ResultSet::default();
    let mut all_entries = Vec::new();
    for d in subdirs {
        let path = d.join(files::CALIBRATION);
        let v = parse(&path, &read_text(&path)?)?;
        let id = d
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        set.cameras.push(camera_of(&path, &v, &id)?);
        all_entries.extend(entries(&path, &v)?);
    }
    let summary = dir.join(files::SUMMARY);
    if summary.is_file() {
        let v = parse(&summary, &read_text(&summary)?)?;
        let e = entries(&summary, &v)?;
        set.add_stereo_entries(&e);
    }
    set.add_stereo_entries(&all_entries);
    Ok(set)
}

/// The model of a run's documents as written: `(camera id, calibration.json
/// text)` and the summary.json text (its `stereo` entries, then each
/// file's own). `dir` names the result in errors.
pub fn from_documents(
    dir: &Path,
    documents: &[(String, String)],
    summary: Option<&str>,
) -> Result<ResultSet, ExportError> {
    let mut set = ResultSet::default();
    let mut own = Vec::new();
    for (id, text) in documents {
        let path = dir.join(id).join(files::CALIBRATION);
        let v = parse(&path, text)?;
        set.cameras.push(camera_of(&path, &v, id)?);
        own.extend(entries(&path, &v)?);
    }
    if let Some(s) = summary {
        let path = dir.join(files::SUMMARY);
        set.add_stereo_entries(&entries(&path, &parse(&path, s)?)?);
    }
    set.add_stereo_entries(&own);
    Ok(set)
}

/// A calibration.json for a camera known only by its parameters (converted
/// from another format): the intrinsics, and the statistics it does not
/// have as null (RMS, sigma, projection uncertainty) or empty (views,
/// standard deviations, covariance). `source` goes into its provenance.
pub fn minimal_file(cam: &CameraResult, source: Option<InputFile>) -> CalibrationFile {
    let c = &cam.camera;
    CalibrationFile {
        rigcal_version: env!("CARGO_PKG_VERSION").to_string(),
        camera: Some(cam.id.clone()),
        image_size: cam.image_size,
        model: c.model.name().to_string(),
        camera_matrix: cam.camera_matrix(),
        distortion: c.distortion_coefficients().to_vec(),
        rms_px: cam.rms_px.unwrap_or(f64::NAN),
        std_dev: serde_json::Map::new(),
        views: Vec::new(),
        removed: Vec::new(),
        warnings: Vec::new(),
        projection_uncertainty: ProjectionUncertainty {
            centre_px: f64::NAN,
            max_px: f64::NAN,
            mean_px: f64::NAN,
        },
        model_fit: None,
        covariance: Covariance {
            parameters: c
                .model
                .param_names()
                .iter()
                .map(|s| s.to_string())
                .collect(),
            matrix: Vec::new(),
        },
        solver: SolverInfo {
            init: "Provided".into(),
            iterations: 0,
            fixed: Vec::new(),
            loss: "none".into(),
            corners_used: 0,
            residual_sigma_px: f64::NAN,
        },
        aggregation: None,
        extrinsics: Vec::new(),
        extrinsics_skipped: Vec::new(),
        residuals: Vec::new(),
        provenance: source.map(|s| Provenance {
            pipeline: None,
            pipeline_text: None,
            inputs: vec![s],
        }),
    }
}

/// `set` as calibration.json files ([`minimal_file`]; the right camera of
/// a pair carries the pair's `stereo` entry, as a run's files do) and, per
/// camera, a `summary.json` with every pair. `source` (the converted file)
/// goes into each file's provenance and the entries' notes.
pub fn write_minimal(
    dir: &Path,
    set: &ResultSet,
    layout: Layout,
    source: Option<InputFile>,
) -> WriteReport {
    let mut report = WriteReport::default();
    let note = match &source {
        Some(s) => format!("converted from {}; no uncertainty", s.path),
        None => "converted; no uncertainty".to_string(),
    };
    let entries: Vec<ExtrinsicEntry> = set.pairs.iter().map(|p| p.entry(&note)).collect();
    for cam in &set.cameras {
        let mut f = minimal_file(cam, source.clone());
        f.extrinsics = entries
            .iter()
            .filter(|e| e.child == cam.frame())
            .cloned()
            .collect();
        let path = match layout {
            Layout::Single => dir.join(files::CALIBRATION),
            Layout::PerCamera => dir.join(&cam.id).join(files::CALIBRATION),
        };
        report.write(path, &f.to_json());
    }
    if layout == Layout::PerCamera {
        let summary = serde_json::json!({
            "extrinsics": entries,
            "extrinsics_skipped": [],
            "notes": [note],
        });
        let text = serde_json::to_string_pretty(&summary).expect("a summary serializes") + "\n";
        report.write(dir.join(files::SUMMARY), &text);
    }
    report
}

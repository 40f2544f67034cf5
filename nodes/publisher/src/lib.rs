//! The publisher node: writes each camera's result to
//! `<out_dir>/<camera>/calibration.json`, atomically (temp file + rename,
//! `rigcal_report::write_atomic`), so a crash at any point leaves either the
//! previous file or the new one, never half of one. The run's summary
//! (a result flagged `FLAG_SUMMARY`) goes to `<out_dir>/summary.json`. It
//! exits once every
//! camera of the pipeline has a result, non-zero when one of them failed.
//! Then it writes the same results in the other formats
//! (`rigcal_export::write_derived_files`: `opencv.yaml`, `camera_info.yaml`,
//! `kalibr.yaml` per camera, the stereo and camchain files at the top),
//! computed from the documents it wrote, exactly as `rigcal solve-session`
//! computes them; a file that cannot be written is named and fails the run,
//! the calibration.json files stay.
//! (Publishing to zenoh / ROS 2 is the bridge's job, a later node.)

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, PortType};
use rigcal_runtime::{Runtime, RuntimeError, Wake};

/// Why the publisher ended.
#[derive(Debug, thiserror::Error)]
pub enum PublisherError {
    /// Opening or reading a port failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// A result file could not be written.
    #[error(transparent)]
    Write(#[from] rigcal_report::ReportError),
    /// Files of the other formats that could not be written (each named);
    /// the calibration.json files were written.
    #[error("{0}")]
    Derived(String),
    /// Cameras without a result: how many, and each with its reason.
    #[error("no result for {0} camera(s): {1}")]
    Failed(usize, String),
}

/// A camera without a result is the run's outcome, not a fault: the
/// results that came are written, and a restart would wait for ever for
/// ones the solver will not send again.
impl rigcal_runtime::NodeError for PublisherError {
    fn is_final(&self) -> bool {
        matches!(self, Self::Failed(..) | Self::Derived(_))
    }
}

/// The run's summary (every extrinsic and what could not run), in the
/// output directory.
pub const SUMMARY_FILE: &str = "summary.json";

/// Where a camera's result goes: `<out_dir>/<camera>/calibration.json`.
pub fn result_path(out_dir: &Path, camera: &str) -> PathBuf {
    out_dir.join(camera).join("calibration.json")
}

/// Handles one result: writes it (if ok) and returns the camera's outcome.
pub fn publish(
    out_dir: &Path,
    header: &ResultHeader,
    document: &[u8],
) -> Result<Result<PathBuf, String>, PublisherError> {
    let camera = header.camera_id.as_str();
    if header.ok == 0 {
        return Ok(Err(String::from_utf8_lossy(document).into_owned()));
    }
    let path = if header.flags & FLAG_SUMMARY != 0 {
        out_dir.join(SUMMARY_FILE)
    } else {
        result_path(out_dir, camera)
    };
    rigcal_report::write_atomic(&path, document)?;
    Ok(Ok(path))
}

/// Runs until every camera of the pipeline has a result (or the launcher
/// stops it); `Err(Failed)` names the cameras without one.
pub fn run(rt: Runtime) -> Result<(), PublisherError> {
    let out_dir = match &rt.config().params {
        NodeParams::Publisher(p) => p
            .out_dir
            .clone()
            .unwrap_or_else(|| rt.config().run.out_dir.clone()),
        _ => rt.config().run.out_dir.clone(),
    };
    let mut inputs = Vec::new();
    for p in rt.config().inputs.clone() {
        if p.ty == PortType::CalibrationResult {
            inputs.push(rt.slice_input::<ResultHeader>(&p.port)?);
        }
    }
    rt.report_ready();
    let cameras = rt.config().cameras.clone();
    let mut outcome: BTreeMap<String, Result<PathBuf, String>> = BTreeMap::new();
    // The documents written, for the other formats.
    let mut documents: BTreeMap<String, String> = BTreeMap::new();
    let mut summary: Option<String> = None;
    let listeners: Vec<_> = inputs.iter().map(|i| i.listener()).collect();
    // Every input is drained on every wake, timeouts included, and once
    // before the first wait: the solver's wait_for_consumers sees this
    // node's subscriber as soon as it exists, which is before its listener
    // does, so a result sent in between arrives without a notification
    // (the solver of a recording that ends at once publishes in that
    // window). Waiting only for notifications then waited for ever.
    loop {
        for input in &inputs {
            while let Some(sample) = input.receive()? {
                let header = *sample.user_header();
                // A running estimate (the solver's `progress` output) is
                // not a result.
                if header.is_progress() {
                    continue;
                }
                let r = publish(&out_dir, &header, sample.payload())?;
                if r.is_ok() {
                    let text = String::from_utf8_lossy(sample.payload()).into_owned();
                    if header.flags & FLAG_SUMMARY != 0 {
                        summary = Some(text);
                    } else {
                        documents.insert(header.camera_id.as_str().to_string(), text);
                    }
                }
                if header.flags & FLAG_SUMMARY != 0 {
                    if let Ok(path) = &r {
                        println!("wrote {}", path.display());
                    }
                    continue;
                }
                match &r {
                    Ok(path) => {
                        println!("camera `{}`: wrote {}", header.camera_id, path.display())
                    }
                    Err(e) => eprintln!("camera `{}`: no result: {e}", header.camera_id),
                }
                outcome.insert(header.camera_id.as_str().to_string(), r);
            }
        }
        rt.report_status(
            &format!("{}/{} results", outcome.len(), cameras.len()),
            false,
        );
        if cameras.iter().all(|c| outcome.contains_key(c)) {
            break;
        }
        if let Wake::Stop = rt.wait(&listeners, Duration::from_millis(100))? {
            break;
        }
    }
    let derived = write_derived(&out_dir, &documents, summary.as_deref());
    rt.report_status("done", true);
    let failed: Vec<String> = cameras
        .iter()
        .filter_map(|c| match outcome.get(c) {
            Some(Ok(_)) => None,
            Some(Err(e)) => Some(format!("{c} ({e})")),
            None => Some(format!("{c} (stopped before its result came)")),
        })
        .collect();
    if !failed.is_empty() {
        return Err(PublisherError::Failed(failed.len(), failed.join("; ")));
    }
    derived
}

/// The other formats of the documents written (`(camera, calibration.json
/// text)`, the summary), beside them.
pub fn write_derived(
    out_dir: &Path,
    documents: &BTreeMap<String, String>,
    summary: Option<&str>,
) -> Result<(), PublisherError> {
    if documents.is_empty() {
        return Ok(());
    }
    let docs: Vec<(String, String)> = documents
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let set = rigcal_export::json::from_documents(out_dir, &docs, summary)
        .map_err(|e| PublisherError::Derived(e.to_string()))?;
    let report =
        rigcal_export::write_derived_files(out_dir, &set, rigcal_export::Layout::PerCamera);
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    for p in &report.written {
        println!("wrote {}", p.display());
    }
    match report.failures().as_slice() {
        [] => Ok(()),
        f => Err(PublisherError::Derived(f.join("; "))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_are_written_atomically_and_failures_write_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let mut h = ResultHeader {
            version: ResultHeader::VERSION,
            encoding: ResultEncoding::Json.code(),
            seq: 0,
            stamp_ns: 0,
            camera_id: CameraId::new("left").unwrap(),
            flags: 0,
            ok: 1,
        };
        let p = publish(dir.path(), &h, b"{\"a\":1}").unwrap().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"{\"a\":1}");
        h.ok = 0;
        let e = publish(dir.path(), &h, b"too few views")
            .unwrap()
            .unwrap_err();
        assert_eq!(e, "too few views");
        // The earlier file is untouched by a failed result.
        assert_eq!(std::fs::read(&p).unwrap(), b"{\"a\":1}");
        let leftovers: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no temp files left behind");
    }
}

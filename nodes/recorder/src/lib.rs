//! The recorder node: taps any of the pipeline's topics into an MCAP
//! recording (`rigcal-recording`'s format), with the pipeline's text in its
//! metadata. It records until SIGINT/SIGTERM, then drains what is already
//! queued and writes the summary, so a run stopped by the launcher leaves a
//! complete file (a killed recorder leaves a truncated one, which still
//! replays).

use std::time::Duration;

use rigcal_messages::*;
use rigcal_pipeline::NodeParams;
use rigcal_recording::{RecordingError, RecordingWriter};
use rigcal_runtime::{AnyInput, Received, Runtime, RuntimeError, Wake};

/// Why the recorder node stopped.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// Opening or using its ports failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Writing the recording failed.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// `replay_pipeline` cannot be read or is not a pipeline.
    #[error("replay_pipeline {path}: {message}")]
    ReplayPipeline {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl rigcal_runtime::NodeError for RecorderError {
    fn is_final(&self) -> bool {
        matches!(self, Self::ReplayPipeline { .. })
    }
}

/// Writes one received message into the recording (a camera's result
/// also as CameraInfo).
fn record(w: &mut RecordingWriter, m: Received<'_>) -> Result<(), RecorderError> {
    match m {
        Received::Frame(h, pixels) => w.write_frame(h, pixels)?,
        Received::Result(h, document) => {
            w.write_result(h, document)?;
            if let Some(info) = camera_info(h, document) {
                w.write_camera_info(&info)?;
            }
        }
        Received::Corners(c) => w.write_corners(c)?,
        Received::Pose(p) => w.write_pose(p)?,
        Received::Lift(l) => w.write_lift(l)?,
        Received::Command(c) => w.write_command(c)?,
        Received::Ack(a) => w.write_ack(a)?,
    }
    Ok(())
}

/// A camera's successful result as CameraInfo (summaries, failures and
/// documents that do not parse as calibration.json give none).
fn camera_info(h: &ResultHeader, document: &[u8]) -> Option<rigcal_recording::CameraInfo> {
    if h.ok == 0 || h.is_end_of_stream() || h.is_progress() || h.flags & FLAG_SUMMARY != 0 {
        return None;
    }
    let f: rigcal_report::calibration::CalibrationFile = serde_json::from_slice(document).ok()?;
    Some(rigcal_recording::CameraInfo {
        camera: h.camera_id.as_str().to_string(),
        seq: h.seq,
        stamp_ns: h.stamp_ns,
        image_size: f.image_size,
        model: f.model,
        camera_matrix: f.camera_matrix,
        distortion: f.distortion,
    })
}

/// Records every input until SIGINT/SIGTERM, then finishes the file (its
/// summary section) so it reads back whole.
pub fn run(rt: Runtime) -> Result<(), RecorderError> {
    let (path, replay) = match &rt.config().params {
        NodeParams::Recorder(p) => (p.path.clone(), p.replay_pipeline.clone()),
        _ => (None, None),
    };
    let path = path.unwrap_or_else(|| rt.config().run.out_dir.join("recording.mcap"));
    // The pipeline the recording carries: this run's, or the one that
    // replays it.
    let (pipeline_text, pipeline_name) = match replay {
        None => (
            rt.config().pipeline_text.clone(),
            rt.config().pipeline_name.clone(),
        ),
        Some(p) => {
            let err = |message: String| RecorderError::ReplayPipeline {
                path: p.clone(),
                message,
            };
            let text = std::fs::read_to_string(&p).map_err(|e| err(e.to_string()))?;
            let parsed = rigcal_pipeline::parse(&text, &p).map_err(|e| err(e.to_string()))?;
            (text, parsed.name)
        }
    };
    if let Some(dir) = path.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let taps: Vec<AnyInput<'_>> = rt.any_inputs()?.into_iter().map(|(_, i)| i).collect();
    let mut writer = RecordingWriter::create(&path, &pipeline_text, &pipeline_name)?;
    rt.report_ready();
    let listeners: Vec<_> = taps.iter().map(|t| t.listener()).collect();
    loop {
        match rt.wait(&listeners, Duration::from_millis(500))? {
            Wake::Stop => break,
            Wake::Timeout => {}
            Wake::Ready(fired) => {
                for i in fired {
                    taps[i].drain(|m| record(&mut writer, m))?;
                }
            }
        }
        rt.report_status("recording", false);
    }
    // Whatever was delivered before the stop is still queued: keep it.
    for t in &taps {
        t.drain(|m| record(&mut writer, m))?;
    }
    writer.finish()?;
    rt.report_status("done", true);
    eprintln!("wrote {}", path.display());
    Ok(())
}

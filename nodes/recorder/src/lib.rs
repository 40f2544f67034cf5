//! The recorder node: taps any of the pipeline's topics into an MCAP
//! recording (`rigcal-recording`'s format), with the pipeline's text in its
//! metadata. It records until SIGINT/SIGTERM, then drains what is already
//! queued and writes the summary, so a run stopped by the launcher leaves a
//! complete file (a killed recorder leaves a truncated one, which still
//! replays).

use std::time::Duration;

use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, PortType};
use rigcal_recording::{RecordingError, RecordingWriter};
use rigcal_runtime::{Runtime, RuntimeError, Wake};

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

impl rigcal_runtime::NodeError for RecorderError {}

enum Tap<'rt> {
    Frame(rigcal_runtime::SliceInput<'rt, FrameHeader>),
    Result(rigcal_runtime::SliceInput<'rt, ResultHeader>),
    Corners(rigcal_runtime::Input<'rt, Corners>),
    Pose(rigcal_runtime::Input<'rt, Pose>),
    Lift(rigcal_runtime::Input<'rt, LiftState>),
    Command(rigcal_runtime::Input<'rt, Command>),
    Ack(rigcal_runtime::Input<'rt, Ack>),
}

impl Tap<'_> {
    fn listener(&self) -> &iceoryx2::port::listener::Listener<rigcal_runtime::Ipc> {
        match self {
            Tap::Frame(i) => i.listener(),
            Tap::Result(i) => i.listener(),
            Tap::Corners(i) => i.listener(),
            Tap::Pose(i) => i.listener(),
            Tap::Lift(i) => i.listener(),
            Tap::Command(i) => i.listener(),
            Tap::Ack(i) => i.listener(),
        }
    }

    /// Writes everything queued on this tap; returns how many.
    fn drain(&self, w: &mut RecordingWriter) -> Result<usize, RecorderError> {
        let mut n = 0;
        macro_rules! each {
            ($input:expr, $write:expr) => {
                while let Some(m) = $input.receive()? {
                    #[allow(clippy::redundant_closure_call)]
                    ($write)(w, m)?;
                    n += 1;
                }
            };
        }
        match self {
            Tap::Frame(i) => each!(
                i,
                |w: &mut RecordingWriter, s: rigcal_runtime::ports_sample::Frame| w
                    .write_frame(s.user_header(), s.payload())
            ),
            Tap::Result(i) => each!(
                i,
                |w: &mut RecordingWriter, s: rigcal_runtime::ports_sample::Result| {
                    w.write_result(s.user_header(), s.payload())?;
                    match camera_info(s.user_header(), s.payload()) {
                        Some(info) => w.write_camera_info(&info),
                        None => Ok(()),
                    }
                }
            ),
            Tap::Corners(i) => each!(i, |w: &mut RecordingWriter, m: Corners| w.write_corners(&m)),
            Tap::Pose(i) => each!(i, |w: &mut RecordingWriter, m: Pose| w.write_pose(&m)),
            Tap::Lift(i) => each!(i, |w: &mut RecordingWriter, m: LiftState| w.write_lift(&m)),
            Tap::Command(i) => each!(i, |w: &mut RecordingWriter, m: Command| w.write_command(&m)),
            Tap::Ack(i) => each!(i, |w: &mut RecordingWriter, m: Ack| w.write_ack(&m)),
        }
        Ok(n)
    }
}

/// A camera's successful result as CameraInfo (summaries, failures and
/// documents that do not parse as calibration.json give none).
fn camera_info(h: &ResultHeader, document: &[u8]) -> Option<rigcal_recording::CameraInfo> {
    if h.ok == 0 || h.is_end_of_stream() || h.flags & FLAG_SUMMARY != 0 {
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

pub fn run(rt: Runtime) -> Result<(), RecorderError> {
    let path = match &rt.config().params {
        NodeParams::Recorder(p) => p.path.clone(),
        _ => None,
    }
    .unwrap_or_else(|| rt.config().run.out_dir.join("recording.mcap"));
    if let Some(dir) = path.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let mut taps = Vec::new();
    for p in rt.config().inputs.clone() {
        let port = p.port.as_str();
        taps.push(match p.ty {
            PortType::Frame => Tap::Frame(rt.slice_input(port)?),
            PortType::CalibrationResult => Tap::Result(rt.slice_input(port)?),
            PortType::Corners => Tap::Corners(rt.input(port)?),
            PortType::Pose => Tap::Pose(rt.input(port)?),
            PortType::LiftState => Tap::Lift(rt.input(port)?),
            PortType::Command => Tap::Command(rt.input(port)?),
            PortType::Ack => Tap::Ack(rt.input(port)?),
        });
    }
    let mut writer = RecordingWriter::create(
        &path,
        &rt.config().pipeline_text,
        &rt.config().pipeline_name,
    )?;
    rt.report_ready();
    let listeners: Vec<_> = taps.iter().map(|t| t.listener()).collect();
    loop {
        match rt.wait(&listeners, Duration::from_millis(500))? {
            Wake::Stop => break,
            Wake::Timeout => {}
            Wake::Ready(fired) => {
                for i in fired {
                    taps[i].drain(&mut writer)?;
                }
            }
        }
        rt.report_status("recording", false);
    }
    // Whatever was delivered before the stop is still queued: keep it.
    for t in &taps {
        t.drain(&mut writer)?;
    }
    writer.finish()?;
    rt.report_status("done", true);
    eprintln!("wrote {}", path.display());
    Ok(())
}

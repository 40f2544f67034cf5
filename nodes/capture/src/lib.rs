//! The capture node (`capture`): live V4L2 cameras into shared-memory
//! frames; see `rigcal_pipeline::kinds::capture` for its params.
//!
//! Contract: every entry of `devices` becomes one [`stream::CameraStream`]
//! publishing on the output named by its camera. Each device is asked for
//! its width, height, fourcc and fps; what the driver sets is taken, logged
//! and shown in the node's status line. Frames carry the driver's sequence
//! numbers (made unique across reopens) and capture stamps; sequence gaps
//! are counted as dropped. A device that disappears is reported and
//! reopened with bounded exponential backoff; the node keeps running.
//!
//! Key design decisions:
//! * **one copy**: the driver's mmap buffer is converted straight into the
//!   loaned iceoryx2 payload (`SliceOutput::send_filled`), never staged;
//! * **one thread, `poll(2)` over every device's fd**, not a thread per
//!   device: the iceoryx2 ports of a node are not `Send`, and a thread per
//!   device would need a copy to hand frames to the publishing thread. Four
//!   devices at 30 fps are 120 wake-ups a second; the conversion (YUYV to
//!   RGB at 1280x720: a few ms) is the cost, and a pipeline that needs more
//!   cores runs one capture node per device;
//! * the device layer is a trait ([`device::DeviceLayer`]): the kernel
//!   ([`v4l2::KernelLayer`], a hand-written ioctl layer, see its docs for
//!   why), synthetic devices ([`fake::SyntheticLayer`], `fake = true`) and
//!   the unit tests' scripted fakes run the same loop.

pub mod convert;
pub mod device;
pub mod fake;
pub mod stream;
pub mod v4l2;

use std::time::{Duration, Instant};

use rigcal_messages::{CameraId, FrameHeader};
use rigcal_pipeline::NodeParams;
use rigcal_runtime::{Runtime, RuntimeError, SliceOutput};

use device::{DeviceLayer, Request, SourceFormat};
use stream::{CameraStream, FrameSink, Now, StreamConfig};

/// Why the capture node stopped.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// A port failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Started with another kind's params.
    #[error("the capture node was started with another kind's params")]
    WrongParams,
    /// A device entry that cannot be used.
    #[error("capture: {0}")]
    Config(String),
}

impl rigcal_runtime::NodeError for CaptureError {
    fn is_final(&self) -> bool {
        matches!(self, Self::Config(_) | Self::WrongParams)
    }
}

struct PortSink<'a, 'rt>(&'a SliceOutput<'rt, FrameHeader>);

impl FrameSink for PortSink<'_, '_> {
    fn send(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [u8]) -> FrameHeader,
    ) -> Result<(), String> {
        self.0.send_filled(len, fill).map_err(|e| e.to_string())
    }
}

/// The streams the params describe.
pub fn stream_configs(
    p: &rigcal_pipeline::kinds::capture::CaptureParams,
) -> Result<Vec<StreamConfig>, CaptureError> {
    p.devices
        .iter()
        .map(|d| {
            let format = SourceFormat::from_name(&d.fourcc).ok_or_else(|| {
                CaptureError::Config(format!(
                    "camera `{}`: unknown fourcc {:?}",
                    d.camera, d.fourcc
                ))
            })?;
            let camera = CameraId::new(&d.camera)
                .map_err(|_| CaptureError::Config(format!("bad camera id `{}`", d.camera)))?;
            Ok(StreamConfig {
                path: d.path.clone(),
                camera,
                request: Request {
                    width: d.width,
                    height: d.height,
                    format,
                    fps: d.fps,
                    buffers: p.buffers,
                },
                gray: d.format == "gray8",
                reopen_initial: Duration::from_millis(p.reopen_initial_ms),
                reopen_max: Duration::from_millis(p.reopen_max_ms),
            })
        })
        .collect()
}

/// Runs the devices until stopped.
pub fn run(rt: Runtime) -> Result<(), CaptureError> {
    let NodeParams::Capture(p) = rt.config().params.clone() else {
        return Err(CaptureError::WrongParams);
    };
    let configs = stream_configs(&p)?;
    let mut layer: Box<dyn DeviceLayer> = if p.fake {
        let b = rt.config().board;
        Box::new(fake::SyntheticLayer {
            cols: b.cols,
            rows: b.rows,
        })
    } else {
        Box::new(v4l2::KernelLayer)
    };
    let mut outputs = Vec::new();
    for c in &configs {
        outputs.push(rt.slice_output::<FrameHeader>(c.camera.as_str())?);
    }
    let mut streams: Vec<CameraStream> = configs.into_iter().map(CameraStream::new).collect();
    let clock_now = |rt: &Runtime| Now {
        run_ns: rt.now_ns(),
        monotonic_ns: fake::monotonic_now_ns(),
        instant: Instant::now(),
    };
    // First opens before ready, so the launcher's log shows the formats.
    for (s, out) in streams.iter_mut().zip(&outputs) {
        s.service(layer.as_mut(), clock_now(&rt), &mut PortSink(out));
    }
    rt.report_ready();
    let mut last_status = Instant::now() - Duration::from_secs(10);
    loop {
        let mut fds: Vec<libc::pollfd> = streams
            .iter()
            .filter_map(|s| s.poll_fd())
            .map(|fd| libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        let now = Instant::now();
        let mut timeout = Duration::from_millis(50);
        for s in &streams {
            if let Some(at) = s.retry_at() {
                timeout = timeout.min(at.saturating_duration_since(now));
            }
            if s.is_open() && s.poll_fd().is_none() {
                timeout = Duration::from_millis(1);
            }
        }
        // SAFETY: `fds` is a live array of `fds.len()` pollfds.
        unsafe {
            libc::poll(
                fds.as_mut_ptr(),
                fds.len() as libc::nfds_t,
                timeout.as_millis() as libc::c_int,
            )
        };
        if !rt.sleep(Duration::ZERO) {
            break;
        }
        // Every stream is serviced every turn: dequeue never blocks, and a
        // device that is not ready answers at once.
        for (s, out) in streams.iter_mut().zip(&outputs) {
            s.service(layer.as_mut(), clock_now(&rt), &mut PortSink(out));
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            let parts: Vec<String> = streams
                .iter()
                .map(|s| {
                    let n = s.negotiated.map_or("closed".to_string(), |n| {
                        format!("{}x{} {}", n.width, n.height, device::fourcc_name(n.fourcc))
                    });
                    format!(
                        "{} {n}{}: {} frames {} dropped {} bad {} reopens",
                        s.config().camera.as_str(),
                        if s.is_open() { "" } else { " (reopening)" },
                        s.stats.frames,
                        s.stats.dropped,
                        s.stats.bad,
                        s.stats.opens.saturating_sub(1)
                    )
                })
                .collect();
            rt.report_status(&parts.join("; "), true);
        }
    }
    for s in &streams {
        eprintln!(
            "camera {}: {} frames, {} dropped by the driver, {} bad, {} failures",
            s.config().camera.as_str(),
            s.stats.frames,
            s.stats.dropped,
            s.stats.bad,
            s.stats.failures
        );
    }
    rt.report_status("stopped", true);
    Ok(())
}

//! One camera's stream: open and negotiate, dequeue, number and stamp,
//! convert into a loaned frame, detect dropped frames, reopen a device that
//! disappeared.
//!
//! Contract:
//! * frame sequence numbers are the driver's, made unique for the whole
//!   run: a reopened device restarts its count at 0, so the stream adds an
//!   offset and its numbers keep rising. A jump of the driver's number is
//!   frames it dropped: the header's number jumps by as much (the
//!   detector's and solver's gap counters see it too) and
//!   [`StreamStats::dropped`] counts them;
//! * stamps are the driver's `CLOCK_MONOTONIC` capture time moved onto the
//!   run's clock (`run_now - (monotonic_now - driver_stamp)`), or the run's
//!   now when the driver gives none;
//! * a device that fails with [`DeviceError::Gone`] (or fails to open) is
//!   closed, reported and retried after a delay that doubles from the
//!   initial one up to a bound ([`Backoff`]); it never stops the node.

use std::time::{Duration, Instant};

use rigcal_messages::{CameraId, FrameHeader, PixelFormat};

use crate::convert;
use crate::device::{
    fourcc_name, Device, DeviceError, DeviceLayer, Negotiated, Request, SourceFormat,
};

/// Where a stream's frames go: one loaned shared-memory payload per frame.
pub trait FrameSink {
    /// Loans `len` bytes, lets `fill` write them and return the header, and
    /// sends; an error is the transport's text.
    fn send(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [u8]) -> FrameHeader,
    ) -> Result<(), String>;
}

/// Exponential backoff between reopen attempts, bounded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    initial: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    /// Starts at `initial`, doubles up to `max`.
    pub fn new(initial: Duration, max: Duration) -> Self {
        Self {
            initial,
            max: max.max(initial),
            next: initial,
        }
    }

    /// The delay before the next attempt (and doubles the one after).
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }

    /// Back to the initial delay (after a successful open).
    pub fn reset(&mut self) {
        self.next = self.initial;
    }
}

/// What one stream counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Frames published.
    pub frames: u64,
    /// Frames the driver dropped (sequence gaps).
    pub dropped: u64,
    /// Driver buffers refused (short, corrupt JPEG) or not sent.
    pub bad: u64,
    /// Times the device disappeared or failed to open.
    pub failures: u64,
    /// Successful opens (the first one included).
    pub opens: u64,
}

/// The fixed description of one stream.
#[derive(Debug, Clone)]
pub struct StreamConfig {
    /// The device node.
    pub path: String,
    /// The camera id its frames carry.
    pub camera: CameraId,
    /// What to ask of the driver.
    pub request: Request,
    /// Publish YUYV and MJPEG as Gray8 instead of RGB8.
    pub gray: bool,
    /// First reopen delay.
    pub reopen_initial: Duration,
    /// Longest reopen delay.
    pub reopen_max: Duration,
}

enum State {
    Open {
        device: Box<dyn Device>,
        src: SourceFormat,
        out: PixelFormat,
    },
    Closed {
        retry_at: Instant,
    },
}

/// One camera's stream (see the module docs).
pub struct CameraStream {
    config: StreamConfig,
    state: State,
    backoff: Backoff,
    last_driver_seq: Option<u32>,
    /// The header number of the last frame published (0: none yet).
    last_seq: u64,
    /// Header number = driver number + offset, within one open.
    offset: u64,
    scratch: Vec<u8>,
    reported_bad: bool,
    /// What it counted.
    pub stats: StreamStats,
    /// The format the driver set at the last open.
    pub negotiated: Option<Negotiated>,
}

/// A clock pair for stamping: run time now and `CLOCK_MONOTONIC` now, ns.
#[derive(Debug, Clone, Copy)]
pub struct Now {
    /// Run time (ns since the epoch, on the run's clock).
    pub run_ns: u64,
    /// `CLOCK_MONOTONIC`, ns.
    pub monotonic_ns: u64,
    /// The wall instant (for reopen scheduling).
    pub instant: Instant,
}

impl CameraStream {
    /// A closed stream that tries to open at once.
    pub fn new(config: StreamConfig) -> Self {
        let backoff = Backoff::new(config.reopen_initial, config.reopen_max);
        Self {
            config,
            state: State::Closed {
                retry_at: Instant::now(),
            },
            backoff,
            last_driver_seq: None,
            last_seq: 0,
            offset: 0,
            scratch: Vec::new(),
            reported_bad: false,
            stats: StreamStats::default(),
            negotiated: None,
        }
    }

    /// The stream's config.
    pub fn config(&self) -> &StreamConfig {
        &self.config
    }

    /// The fd to poll, when open and the device has one.
    pub fn poll_fd(&self) -> Option<std::os::fd::RawFd> {
        match &self.state {
            State::Open { device, .. } => device.poll_fd(),
            State::Closed { .. } => None,
        }
    }

    /// Whether the device is open.
    pub fn is_open(&self) -> bool {
        matches!(self.state, State::Open { .. })
    }

    /// When a closed stream tries again (`None`: open).
    pub fn retry_at(&self) -> Option<Instant> {
        match self.state {
            State::Closed { retry_at } => Some(retry_at),
            State::Open { .. } => None,
        }
    }

    /// A one-line description of the negotiated format.
    pub fn describe(&self) -> String {
        match &self.negotiated {
            Some(n) => format!(
                "{} {}: {}x{} {} at {} (asked {}x{} {} at {} fps)",
                self.config.camera.as_str(),
                self.config.path,
                n.width,
                n.height,
                fourcc_name(n.fourcc),
                n.fps()
                    .map_or("an unreported rate".into(), |f| format!("{f:.1} fps")),
                self.config.request.width,
                self.config.request.height,
                fourcc_name(self.config.request.format.fourcc()),
                self.config.request.fps
            ),
            None => format!(
                "{} {}: not open",
                self.config.camera.as_str(),
                self.config.path
            ),
        }
    }

    fn close(&mut self, now: Instant, why: &DeviceError) {
        self.stats.failures += 1;
        let delay = self.backoff.next_delay();
        eprintln!(
            "camera {}: {why}; reopening in {} ms",
            self.config.camera.as_str(),
            delay.as_millis()
        );
        self.state = State::Closed {
            retry_at: now + delay,
        };
        self.last_driver_seq = None;
        // The next open's numbers continue after the last one published.
        self.offset = self.last_seq;
    }

    fn try_open(&mut self, layer: &mut dyn DeviceLayer, now: Instant) {
        match layer.open(&self.config.path, &self.config.request) {
            Ok(device) => {
                let n = device.format();
                let Some(src) = SourceFormat::from_fourcc(n.fourcc) else {
                    let e = DeviceError::Unsupported {
                        path: self.config.path.clone(),
                        reason: format!(
                            "the driver set fourcc {}, which this node does not convert",
                            fourcc_name(n.fourcc)
                        ),
                    };
                    self.close(now, &e);
                    return;
                };
                let out = convert::output_format(src, self.config.gray);
                self.negotiated = Some(n);
                self.backoff.reset();
                self.stats.opens += 1;
                self.state = State::Open { device, src, out };
                eprintln!("camera {} -> {out:?}", self.describe());
            }
            Err(e) => self.close(now, &e),
        }
    }

    /// Does what is due: opens a closed device whose retry time came,
    /// publishes every frame an open device has ready. Never blocks.
    pub fn service(&mut self, layer: &mut dyn DeviceLayer, now: Now, sink: &mut dyn FrameSink) {
        if let State::Closed { retry_at } = self.state {
            if now.instant < retry_at {
                return;
            }
            self.try_open(layer, now.instant);
        }
        loop {
            let State::Open { device, src, out } = &mut self.state else {
                return;
            };
            let (src, out) = (*src, *out);
            let fmt = device.format();
            let camera = self.config.camera;
            let (last_driver_seq, offset) = (&mut self.last_driver_seq, self.offset);
            let (stats, scratch, last_seq) =
                (&mut self.stats, &mut self.scratch, &mut self.last_seq);
            let reported_bad = &mut self.reported_bad;
            let r = device.dequeue(&mut |frame| {
                // Gaps in the driver's numbering are its dropped frames;
                // a number that goes back restarts the count (no gap).
                if let Some(last) = *last_driver_seq {
                    let step = frame.sequence.wrapping_sub(last);
                    if step > 1 && step < u32::MAX / 2 {
                        stats.dropped += u64::from(step - 1);
                    }
                }
                *last_driver_seq = Some(frame.sequence);
                let seq = (offset + u64::from(frame.sequence) + 1).max(*last_seq + 1);
                let stamp = if frame.timestamp_ns == 0 {
                    now.run_ns
                } else {
                    now.run_ns
                        .saturating_sub(now.monotonic_ns.saturating_sub(frame.timestamp_ns))
                };
                if let Err(e) = convert::check(src, &fmt, frame.bytes) {
                    stats.bad += 1;
                    if !*reported_bad {
                        *reported_bad = true;
                        eprintln!(
                            "camera {}: frame {seq}: {e} (further bad frames are only counted)",
                            camera.as_str()
                        );
                    }
                    return;
                }
                let len = convert::output_len(out, fmt.width, fmt.height);
                let header = FrameHeader::new(seq, stamp, camera, fmt.width, fmt.height, out);
                let mut failed = None;
                let sent = sink.send(len, &mut |dst| {
                    if let Err(e) = convert::convert(src, &fmt, frame.bytes, out, dst, scratch) {
                        // Already loaned: send a frame without pixels so the
                        // detector answers it with "no board".
                        failed = Some(e);
                        return FrameHeader::new(seq, stamp, camera, 0, 0, out);
                    }
                    header
                });
                match (sent, failed) {
                    (Ok(()), None) => stats.frames += 1,
                    (Ok(()), Some(e)) => {
                        stats.bad += 1;
                        eprintln!(
                            "camera {}: frame {seq}: {e}; sent without pixels",
                            camera.as_str()
                        );
                    }
                    (Err(e), _) => {
                        stats.bad += 1;
                        if !*reported_bad {
                            *reported_bad = true;
                            eprintln!("camera {}: frame {seq} not sent: {e}", camera.as_str());
                        }
                    }
                }
                *last_seq = seq;
            });
            match r {
                Ok(true) => {}
                Ok(false) => return,
                Err(e) => {
                    self.close(now.instant, &e);
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::DriverFrame;
    use std::cell::RefCell;
    use std::collections::VecDeque;
    use std::rc::Rc;

    /// What a scripted device does on one dequeue.
    enum Step {
        Frame(u32),
        Unplug,
    }

    /// A scripted device layer: opens fail while `failing_opens > 0`; the
    /// driver sets `sets` instead of what was asked.
    struct Scripted {
        sets: Option<(u32, u32, u32)>,
        failing_opens: Rc<RefCell<u32>>,
        steps: Rc<RefCell<VecDeque<Step>>>,
        asked: Vec<Request>,
    }

    struct ScriptedDevice {
        format: Negotiated,
        steps: Rc<RefCell<VecDeque<Step>>>,
        pixels: Vec<u8>,
    }

    impl DeviceLayer for Scripted {
        fn open(&mut self, path: &str, r: &Request) -> Result<Box<dyn Device>, DeviceError> {
            self.asked.push(*r);
            let mut failing = self.failing_opens.borrow_mut();
            if *failing > 0 {
                *failing -= 1;
                return Err(DeviceError::from_io(
                    path,
                    "open",
                    std::io::Error::from_raw_os_error(libc::ENOENT),
                ));
            }
            let (w, h, fourcc) = self.sets.unwrap_or((r.width, r.height, r.format.fourcc()));
            let bpp = SourceFormat::from_fourcc(fourcc).map_or(1, |f| f.bytes_per_pixel());
            Ok(Box::new(ScriptedDevice {
                format: Negotiated {
                    width: w,
                    height: h,
                    fourcc,
                    bytes_per_line: w * bpp,
                    interval: (1, 15),
                },
                steps: self.steps.clone(),
                pixels: vec![200; (w * h * bpp) as usize],
            }))
        }
    }

    impl Device for ScriptedDevice {
        fn format(&self) -> Negotiated {
            self.format
        }
        fn poll_fd(&self) -> Option<std::os::fd::RawFd> {
            None
        }
        fn dequeue(&mut self, f: &mut dyn FnMut(DriverFrame<'_>)) -> Result<bool, DeviceError> {
            match self.steps.borrow_mut().pop_front() {
                None => Ok(false),
                Some(Step::Frame(sequence)) => {
                    f(DriverFrame {
                        bytes: &self.pixels,
                        sequence,
                        timestamp_ns: 1_000,
                    });
                    Ok(true)
                }
                Some(Step::Unplug) => Err(DeviceError::from_io(
                    "/dev/video9",
                    "VIDIOC_DQBUF",
                    std::io::Error::from_raw_os_error(libc::ENODEV),
                )),
            }
        }
    }

    #[derive(Default)]
    struct Collect(Vec<(FrameHeader, usize)>);
    impl FrameSink for Collect {
        fn send(
            &mut self,
            len: usize,
            fill: &mut dyn FnMut(&mut [u8]) -> FrameHeader,
        ) -> Result<(), String> {
            let mut buf = vec![0u8; len];
            let h = fill(&mut buf);
            self.0.push((h, len));
            Ok(())
        }
    }

    fn config(format: SourceFormat) -> StreamConfig {
        StreamConfig {
            path: "/dev/video9".into(),
            camera: CameraId::new("ir_left").unwrap(),
            request: Request {
                width: 1280,
                height: 720,
                format,
                fps: 30,
                buffers: 4,
            },
            gray: false,
            reopen_initial: Duration::from_millis(100),
            reopen_max: Duration::from_millis(400),
        }
    }

    fn now(instant: Instant) -> Now {
        Now {
            run_ns: 5_000_000,
            monotonic_ns: 3_000,
            instant,
        }
    }

    fn layer(steps: Vec<Step>, failing: u32, sets: Option<(u32, u32, u32)>) -> Scripted {
        Scripted {
            sets,
            failing_opens: Rc::new(RefCell::new(failing)),
            steps: Rc::new(RefCell::new(steps.into())),
            asked: Vec::new(),
        }
    }

    #[test]
    fn the_driver_format_is_taken_and_reported() {
        // Asked 1280x720 YUYV; the driver sets 640x480 GREY (an IR node).
        let grey = SourceFormat::Grey.fourcc();
        let mut l = layer(vec![Step::Frame(0)], 0, Some((640, 480, grey)));
        let mut s = CameraStream::new(config(SourceFormat::Yuyv));
        let mut sink = Collect::default();
        s.service(&mut l, now(Instant::now()), &mut sink);
        assert_eq!(l.asked[0].width, 1280);
        let n = s.negotiated.unwrap();
        assert_eq!((n.width, n.height, n.fourcc), (640, 480, grey));
        let (h, len) = sink.0[0];
        assert_eq!(
            (h.width, h.height, h.pixel_format()),
            (640, 480, Ok(PixelFormat::Gray8))
        );
        assert_eq!(len, 640 * 480);
        // Stamp: run now minus the driver's age of the frame (3000 - 1000 ns).
        assert_eq!(h.stamp_ns, 5_000_000 - 2_000);
        assert!(
            s.describe()
                .contains("640x480 GREY at 15.0 fps (asked 1280x720 YUYV at 30 fps)"),
            "{}",
            s.describe()
        );
        // A fourcc the node cannot convert: refused, retried later.
        let mut l = layer(vec![], 0, Some((640, 480, u32::from_le_bytes(*b"NV12"))));
        let mut s = CameraStream::new(config(SourceFormat::Yuyv));
        s.service(&mut l, now(Instant::now()), &mut sink);
        assert!(!s.is_open());
        assert_eq!(s.stats.failures, 1);
    }

    #[test]
    fn sequence_gaps_are_counted_as_dropped_frames() {
        let steps = [0, 1, 2, 5, 6, 10].map(Step::Frame).into_iter().collect();
        let mut l = layer(steps, 0, None);
        let mut s = CameraStream::new(config(SourceFormat::Grey));
        let mut sink = Collect::default();
        s.service(&mut l, now(Instant::now()), &mut sink);
        let seqs: Vec<u64> = sink.0.iter().map(|(h, _)| h.seq).collect();
        assert_eq!(seqs, [1, 2, 3, 6, 7, 11]);
        assert_eq!(s.stats.dropped, 2 + 3);
        assert_eq!(s.stats.frames, 6);
    }

    #[test]
    fn an_unplugged_device_is_reopened_with_bounded_backoff() {
        let steps = vec![Step::Frame(0), Step::Frame(1), Step::Unplug];
        // After the unplug, three opens fail before it comes back.
        let mut l = layer(steps, 0, None);
        let mut s = CameraStream::new(config(SourceFormat::Grey));
        let mut sink = Collect::default();
        let t0 = Instant::now();
        s.service(&mut l, now(t0), &mut sink);
        assert_eq!(s.stats.failures, 1);
        *l.failing_opens.borrow_mut() = 3;
        let mut delays = vec![s.retry_at().unwrap() - t0];
        let mut t = t0;
        while !s.is_open() {
            t = s.retry_at().unwrap();
            s.service(&mut l, now(t), &mut sink);
            if let Some(r) = s.retry_at() {
                delays.push(r - t);
            }
        }
        let ms: Vec<u128> = delays.iter().map(|d| d.as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 400], "doubling, bounded by reopen_max");
        assert_eq!((s.stats.failures, s.stats.opens), (4, 2));
        // The reopened device counts from 0 again; our numbers keep rising.
        l.steps
            .borrow_mut()
            .extend([Step::Frame(0), Step::Frame(1)]);
        s.service(&mut l, now(t), &mut sink);
        let seqs: Vec<u64> = sink.0.iter().map(|(h, _)| h.seq).collect();
        assert_eq!(seqs, [1, 2, 3, 4]);
        assert_eq!(s.stats.dropped, 0);
        // A fresh disappearance starts from the initial delay again.
        l.steps.borrow_mut().push_back(Step::Unplug);
        s.service(&mut l, now(t), &mut sink);
        assert_eq!((s.retry_at().unwrap() - t).as_millis(), 100);
    }

    #[test]
    fn backoff_doubles_up_to_its_bound() {
        let mut b = Backoff::new(Duration::from_millis(50), Duration::from_millis(300));
        let d: Vec<u128> = (0..5).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(d, [50, 100, 200, 300, 300]);
        b.reset();
        assert_eq!(b.next_delay().as_millis(), 50);
    }
}

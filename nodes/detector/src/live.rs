//! The live detector loop: a worker pool fed by [`LatestPerCamera`].
//!
//! Contract: see [`crate::pool`] for which frames are detected. The main
//! thread owns the iceoryx2 ports (they are not `Send`): it drains every
//! input on each wake-up, so the transport queues never overflow; a frame
//! that waits is held as its borrowed shared-memory sample, and copied once
//! into a pooled buffer when a worker takes it (or at once when it is
//! protected). Workers get jobs over a bounded crossbeam channel of
//! `threads` slots and return corners over another; at most `threads`
//! frames are at workers, so neither channel ever blocks. It reports the
//! capture-to-corners latency (run clock at publish minus the frame's
//! stamp) and writes `<out_dir>/detector-stats.json` every 5 s and at stop.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rigcal_messages::*;
use rigcal_pipeline::{DetectorParams, PortType};
use rigcal_runtime::{Runtime, SliceSample, Wake};

use crate::pool::{LatestPerCamera, Reorder};
use crate::{DetectorNodeError, DetectorStep};

/// A frame waiting for a worker.
enum Held {
    /// Still in shared memory (may be dropped: no copy yet).
    Borrowed(SliceSample<FrameHeader>),
    /// Copied out (protected frames and end-of-stream markers).
    Owned(FrameHeader, Vec<u8>),
}

struct Job {
    header: FrameHeader,
    pixels: Vec<u8>,
}

struct Done {
    header: FrameHeader,
    corners: Corners,
    pixels: Vec<u8>,
}

/// Capture-to-corners latencies in 0.1 ms buckets up to 10 s (constant
/// memory over any run length).
struct LatencyHistogram {
    buckets: Vec<u64>,
    count: u64,
    max_us: u64,
}

const BUCKET_US: u64 = 100;

impl LatencyHistogram {
    fn new() -> Self {
        Self {
            buckets: vec![0; 100_000],
            count: 0,
            max_us: 0,
        }
    }

    fn add(&mut self, us: u64) {
        let i = ((us / BUCKET_US) as usize).min(self.buckets.len() - 1);
        self.buckets[i] += 1;
        self.count += 1;
        self.max_us = self.max_us.max(us);
    }

    /// The `q` quantile, ms (upper edge of its bucket).
    fn quantile_ms(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return ((i as u64 + 1) * BUCKET_US) as f64 / 1000.0;
            }
        }
        self.max_us as f64 / 1000.0
    }
}

#[derive(Default, Clone, Copy)]
struct CameraCounts {
    received: u64,
    detected: u64,
    found: u64,
}

struct LiveStats {
    cameras: HashMap<CameraId, CameraCounts>,
    latency: LatencyHistogram,
    started: Instant,
}

impl LiveStats {
    fn json(&self, sched: &LatestPerCamera<Held>, rt: &Runtime, threads: usize) -> String {
        let mut cams = serde_json::Map::new();
        let (mut rx, mut det, mut found) = (0, 0, 0);
        let mut sorted: Vec<_> = self.cameras.iter().collect();
        sorted.sort_by_key(|(c, _)| c.as_str().to_string());
        for (c, n) in sorted {
            rx += n.received;
            det += n.detected;
            found += n.found;
            cams.insert(
                c.as_str().to_string(),
                serde_json::json!({
                    "received": n.received,
                    "detected": n.detected,
                    "found": n.found,
                    "dropped": sched.dropped.get(c).copied().unwrap_or(0),
                }),
            );
        }
        let doc = serde_json::json!({
            "threads": threads,
            "seconds": self.started.elapsed().as_secs_f64(),
            "received": rx,
            "detected": det,
            "found": found,
            "dropped": sched.dropped_total(),
            "protected": sched.protected_frames,
            "sequence_gaps": rt.stats().dropped.load(std::sync::atomic::Ordering::Relaxed),
            "latency_ms": {
                "count": self.latency.count,
                "p50": self.latency.quantile_ms(0.5),
                "p99": self.latency.quantile_ms(0.99),
                "max": self.latency.max_us as f64 / 1000.0,
            },
            "cameras": cams,
        });
        serde_json::to_string_pretty(&doc).unwrap_or_default() + "\n"
    }
}

fn write_stats(rt: &Runtime, text: &str) {
    let dir = &rt.config().run.out_dir;
    let _ = std::fs::create_dir_all(dir);
    let tmp = dir.join(".detector-stats.json.tmp");
    if std::fs::write(&tmp, text).is_ok() {
        let _ = std::fs::rename(&tmp, dir.join("detector-stats.json"));
    }
}

/// Runs the live loop until SIGINT/SIGTERM.
pub fn run(
    rt: &Runtime,
    step: DetectorStep,
    params: &DetectorParams,
) -> Result<(), DetectorNodeError> {
    let threads = params.threads.max(1);
    let mut inputs = Vec::new();
    let mut commands = None;
    for p in rt.config().inputs.clone() {
        match p.ty {
            PortType::Frame => inputs.push(rt.slice_input::<FrameHeader>(&p.port)?),
            PortType::Command => commands = Some(rt.input::<Command>(&p.port)?),
            _ => {}
        }
    }
    let out_port = rt
        .config()
        .outputs
        .iter()
        .find(|p| p.ty == PortType::Corners)
        .map(|p| p.port.clone())
        .unwrap_or_default();
    let output = rt.output::<Corners>(&out_port)?;

    let step = Arc::new(step);
    let (job_tx, job_rx) = crossbeam_channel::bounded::<Job>(threads);
    let (done_tx, done_rx) = crossbeam_channel::bounded::<Done>(threads);
    let workers: Vec<_> = (0..threads)
        .map(|i| {
            let (rx, tx, step) = (job_rx.clone(), done_tx.clone(), step.clone());
            std::thread::Builder::new()
                .name(format!("detect-{i}"))
                .spawn(move || {
                    for job in rx {
                        let corners = step.process(&job.header, &job.pixels);
                        let done = Done {
                            header: job.header,
                            corners,
                            pixels: job.pixels,
                        };
                        if tx.send(done).is_err() {
                            break;
                        }
                    }
                })
        })
        .collect::<Result<_, _>>()
        .map_err(|e| rigcal_runtime::RuntimeError::Setup {
            node: rt.node_id().to_string(),
            what: format!("cannot start a detector worker: {e}"),
        })?;
    drop((job_rx, done_tx));
    rt.report_ready();

    let mut listeners: Vec<_> = inputs.iter().map(|i| i.listener()).collect();
    if let Some(c) = &commands {
        listeners.push(c.listener());
    }
    let mut sched = LatestPerCamera::<Held>::new(params.capture_window_ms * 1_000_000);
    let mut reorder = Reorder::<(FrameHeader, Corners)>::default();
    let mut free: Vec<Vec<u8>> = Vec::new();
    let mut stats = LiveStats {
        cameras: HashMap::new(),
        latency: LatencyHistogram::new(),
        started: Instant::now(),
    };
    let mut last_write = Instant::now();
    let own = |h: Held| match h {
        Held::Borrowed(s) => Held::Owned(*s.user_header(), s.payload().to_vec()),
        owned => owned,
    };
    'run: loop {
        let busy = reorder.in_flight() > 0;
        let timeout = Duration::from_millis(if busy { 2 } else { 200 });
        if rt.wait(&listeners, timeout)? == Wake::Stop {
            break 'run;
        }
        if let Some(c) = &commands {
            while let Some(cmd) = c.receive()? {
                if cmd.kind() == Ok(CommandKind::CaptureNow) {
                    sched.capture_request(cmd.stamp_ns, &mut |h| own(h));
                }
            }
        }
        for input in &inputs {
            while let Some(sample) = input.receive()? {
                let h = *sample.user_header();
                stats.cameras.entry(h.camera_id).or_default().received += 1;
                let protected =
                    h.is_end_of_stream() || sched.wants_protection(h.camera_id, h.stamp_ns);
                let item = if protected {
                    own(Held::Borrowed(sample))
                } else {
                    Held::Borrowed(sample)
                };
                // A displaced frame is released here (counted in `sched`).
                drop(sched.offer(h.camera_id, h.seq, h.stamp_ns, item, protected));
            }
        }
        // Finished frames, then new work for the free workers.
        while let Ok(done) = done_rx.try_recv() {
            free.push(done.pixels);
            let cam = done.header.camera_id;
            for (header, corners) in
                reorder.finished(cam, done.header.seq, (done.header, done.corners))
            {
                if !header.is_end_of_stream() {
                    let now = rt.now_ns();
                    stats
                        .latency
                        .add(now.saturating_sub(header.stamp_ns) / 1_000);
                    let c = stats.cameras.entry(cam).or_default();
                    c.detected += 1;
                    c.found += corners.found as u64;
                }
                output.send(corners)?;
            }
        }
        while reorder.in_flight() < threads {
            let Some((cam, seq, held)) = sched.next() else {
                break;
            };
            let job = match held {
                Held::Owned(header, pixels) => Job { header, pixels },
                Held::Borrowed(sample) => {
                    let mut pixels = free.pop().unwrap_or_default();
                    pixels.clear();
                    pixels.extend_from_slice(sample.payload());
                    Job {
                        header: *sample.user_header(),
                        pixels,
                    }
                }
            };
            reorder.dispatched(cam, seq);
            if job_tx.send(job).is_err() {
                break 'run; // a worker panicked: the node fails below
            }
        }
        rt.report_status(
            &format!(
                "running: {} detected, {} dropped, {} protected, latency p50 {:.1} ms p99 {:.1} ms",
                stats.latency.count,
                sched.dropped_total(),
                sched.protected_frames,
                stats.latency.quantile_ms(0.5),
                stats.latency.quantile_ms(0.99)
            ),
            false,
        );
        if last_write.elapsed() >= Duration::from_secs(5) {
            last_write = Instant::now();
            write_stats(rt, &stats.json(&sched, rt, threads));
        }
    }
    drop(job_tx);
    let text = stats.json(&sched, rt, threads);
    write_stats(rt, &text);
    eprint!("live detector: {text}");
    for w in workers {
        if let Err(e) = w.join() {
            std::panic::resume_unwind(e);
        }
    }
    rt.report_status("stopped", true);
    Ok(())
}

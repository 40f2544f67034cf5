//! Transport benchmark: a source publishing 1280x720 RGB8 and 1280x720
//! Depth16 frames at a fixed rate to two subscriber processes, first over
//! iceoryx2 through `rigcal-runtime`'s ports (zero-copy shared memory, event
//! service + WaitSet wake-ups, exactly what the pipeline nodes use), then
//! the same frames over a zenoh loopback session (TCP on 127.0.0.1, peer
//! mode, no scouting), in the same run.
//!
//! ```text
//! transport-bench [--seconds 60] [--fps 30] [--only iceoryx2|zenoh] [--json FILE]
//! ```
//!
//! What is measured, per transport:
//! - publish-to-receive latency: the source stamps each frame with
//!   CLOCK_MONOTONIC *after* the frame's bytes are in the transport's buffer
//!   (iceoryx2: copied into the loaned shared-memory slice; zenoh: copied
//!   into the message buffer), the subscriber subtracts that from the clock
//!   when its wait returns with the frame. The copy is timed apart.
//! - drops: frames the subscribers never saw (sequence gaps + missing tail).
//! - CPU: user + system time of each process (from `wait4`'s rusage) over
//!   the wall time, as a share of one core; for the source, the time spent
//!   copying frames is reported apart.
//!
//! Every process is a child of this one (`transport-bench role ...`), so the
//! accounting covers exactly one role each.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

const W: u32 = 1280;
const H: u32 = 720;

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Deterministic frame content (so nothing can be elided).
fn frames() -> (Vec<u8>, Vec<u8>) {
    let rgb: Vec<u8> = (0..(W * H * 3) as usize)
        .map(|i| (i * 7 % 251) as u8)
        .collect();
    let depth: Vec<u8> = (0..(W * H * 2) as usize)
        .map(|i| (i * 13 % 241) as u8)
        .collect();
    (rgb, depth)
}

struct Args {
    seconds: f64,
    fps: f64,
    only: Option<String>,
    json: Option<String>,
}

fn parse_args() -> anyhow::Result<(Option<Vec<String>>, Args)> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    if argv.first().map(String::as_str) == Some("role") {
        return Ok((
            Some(argv[1..].to_vec()),
            Args {
                seconds: 0.0,
                fps: 0.0,
                only: None,
                json: None,
            },
        ));
    }
    let mut a = Args {
        seconds: 60.0,
        fps: 30.0,
        only: None,
        json: None,
    };
    let mut it = argv.into_iter();
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "--seconds" => a.seconds = v()?.parse()?,
            "--fps" => a.fps = v()?.parse()?,
            "--only" => a.only = Some(v()?),
            "--json" => a.json = Some(v()?),
            "-h" | "--help" => {
                println!("transport-bench [--seconds 60] [--fps 30] [--only iceoryx2|zenoh] [--json FILE]");
                std::process::exit(0);
            }
            other => bail!("unknown argument {other:?}"),
        }
    }
    Ok((None, a))
}

fn main() -> anyhow::Result<()> {
    let (role, args) = parse_args()?;
    if let Some(role) = role {
        return run_role(&role);
    }
    let mut reports = Vec::new();
    for transport in ["iceoryx2", "zenoh"] {
        if args.only.as_deref().is_some_and(|o| o != transport) {
            continue;
        }
        eprintln!(
            "{transport}: {} s at {} fps, RGB8 + Depth16 1280x720 to 2 subscribers ...",
            args.seconds, args.fps
        );
        reports.push(run_transport(transport, &args)?);
    }
    let mut json = String::from("[\n");
    for (i, r) in reports.iter().enumerate() {
        println!("{}", r.table());
        json.push_str(&r.json());
        json.push_str(if i + 1 < reports.len() { ",\n" } else { "\n" });
    }
    json.push(']');
    if let Some(p) = &args.json {
        std::fs::write(p, json).with_context(|| format!("writing {p}"))?;
    }
    Ok(())
}

#[derive(Default, Debug)]
struct SinkReport {
    received: u64,
    drops: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    cpu_share: f64,
}

struct Report {
    transport: String,
    sent: u64,
    seconds: f64,
    source_cpu_share: f64,
    source_copy_share: f64,
    copy_us_median: f64,
    sinks: Vec<SinkReport>,
}

impl Report {
    fn table(&self) -> String {
        let mut s = format!(
            "{}: {} frames sent in {:.1} s; source CPU {:.2}% of a core, of which copying frames {:.2}% (median copy {:.0} us per frame)\n",
            self.transport,
            self.sent,
            self.seconds,
            self.source_cpu_share * 100.0,
            self.source_copy_share * 100.0,
            self.copy_us_median
        );
        for (i, k) in self.sinks.iter().enumerate() {
            s.push_str(&format!(
                "  subscriber {i}: received {} dropped {}  latency p50 {:.1} us  p99 {:.1} us  max {:.1} us  CPU {:.2}% of a core\n",
                k.received,
                k.drops,
                k.p50_us,
                k.p99_us,
                k.max_us,
                k.cpu_share * 100.0
            ));
        }
        s
    }

    fn json(&self) -> String {
        let sinks: Vec<String> = self
            .sinks
            .iter()
            .map(|k| format!("{{\"received\":{},\"drops\":{},\"p50_us\":{:.2},\"p99_us\":{:.2},\"max_us\":{:.2},\"cpu_share\":{:.5}}}", k.received, k.drops, k.p50_us, k.p99_us, k.max_us, k.cpu_share))
            .collect();
        format!(
            "  {{\"transport\":\"{}\",\"sent\":{},\"seconds\":{:.3},\"source_cpu_share\":{:.5},\"source_copy_share\":{:.5},\"copy_us_median\":{:.2},\"subscribers\":[{}]}}",
            self.transport,
            self.sent,
            self.seconds,
            self.source_cpu_share,
            self.source_copy_share,
            self.copy_us_median,
            sinks.join(",")
        )
    }
}

/// Waits for a child and returns (stdout lines, user+sys CPU seconds).
fn reap(mut child: Child) -> anyhow::Result<(Vec<String>, f64)> {
    let stdout = child.stdout.take().context("no stdout")?;
    let lines: Vec<String> = BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
        .collect();
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = child.id() as i32;
    if unsafe { libc::wait4(pid, &mut status, 0, &mut usage) } != pid {
        bail!("wait4 failed");
    }
    if !libc::WIFEXITED(status) || libc::WEXITSTATUS(status) != 0 {
        bail!(
            "a benchmark process failed (status {status}): {}",
            lines.join("\n")
        );
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Ok((lines, secs(usage.ru_utime) + secs(usage.ru_stime)))
}

fn spawn_role(args: &[String]) -> anyhow::Result<Child> {
    let exe = std::env::current_exe()?;
    Ok(Command::new(exe)
        .arg("role")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?)
}

fn run_transport(transport: &str, args: &Args) -> anyhow::Result<Report> {
    let tag = format!("tb{}_", std::process::id());
    let root = std::env::temp_dir().join(format!("rigcal-transport-bench-{}", std::process::id()));
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0")?;
        l.local_addr()?.port().to_string()
    };
    let common = |role: &str, id: &str| -> Vec<String> {
        vec![
            transport.into(),
            role.into(),
            id.into(),
            tag.clone(),
            root.display().to_string(),
            port.clone(),
            args.seconds.to_string(),
            args.fps.to_string(),
        ]
    };
    let mut sinks = Vec::new();
    for id in ["0", "1"] {
        let mut c = spawn_role(&common("sink", id))?;
        // Each sink says `ready` once subscribed; read it before the source starts.
        let stdout = c.stdout.take().context("no stdout")?;
        let mut reader = BufReader::new(stdout);
        let mut line = String::new();
        reader.read_line(&mut line)?;
        if line.trim() != "ready" {
            bail!("{transport} sink {id} did not get ready: {line:?}");
        }
        c.stdout = Some(reader.into_inner());
        sinks.push(c);
    }
    let t0 = Instant::now();
    let source = spawn_role(&common("source", "s"))?;
    let (src_lines, src_cpu) = reap(source)?;
    let wall = t0.elapsed().as_secs_f64();
    let kv = |lines: &[String], key: &str| -> f64 {
        lines
            .iter()
            .find_map(|l| l.strip_prefix(&format!("{key}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN)
    };
    let sent = kv(&src_lines, "sent") as u64;
    let copy_total_s = kv(&src_lines, "copy_total_s");
    let copy_median_us = kv(&src_lines, "copy_median_us");
    let send_seconds = kv(&src_lines, "seconds");
    let mut reports = Vec::new();
    for c in sinks {
        let (lines, cpu) = reap(c)?;
        reports.push(SinkReport {
            received: kv(&lines, "received") as u64,
            drops: kv(&lines, "drops") as u64,
            p50_us: kv(&lines, "p50_us"),
            p99_us: kv(&lines, "p99_us"),
            max_us: kv(&lines, "max_us"),
            cpu_share: cpu / wall,
        });
    }
    rigcal_runtime::remove_run_resources(&rigcal_pipeline::Iceoryx2Isolation {
        prefix: tag.clone(),
        root: root.clone(),
    });
    let _ = std::fs::remove_dir_all(&root);
    // A frame a subscriber did not get is a drop, wherever it was lost.
    for r in &mut reports {
        r.drops = sent.saturating_sub(r.received);
    }
    Ok(Report {
        transport: transport.into(),
        sent,
        seconds: send_seconds,
        source_cpu_share: src_cpu / wall,
        source_copy_share: copy_total_s / wall,
        copy_us_median: copy_median_us,
        sinks: reports,
    })
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// What a sink prints when done.
fn sink_summary(mut lat_ns: Vec<u64>, received: u64, drops: u64) {
    lat_ns.sort_unstable();
    println!("received={received}");
    println!("drops={drops}");
    println!("p50_us={}", percentile(&lat_ns, 0.50));
    println!("p99_us={}", percentile(&lat_ns, 0.99));
    println!(
        "max_us={}",
        lat_ns.last().map_or(f64::NAN, |v| *v as f64 / 1000.0)
    );
}

/// Per-stream sequence tracking: gaps, and the tail that never came.
#[derive(Default)]
struct Seqs {
    next: [u64; 2],
    drops: u64,
    received: u64,
    ended: [bool; 2],
}

impl Seqs {
    fn observe(&mut self, stream: usize, seq: u64, end: bool) {
        if seq > self.next[stream] {
            self.drops += seq - self.next[stream];
        }
        self.next[stream] = self.next[stream].max(seq + 1);
        if end {
            self.ended[stream] = true;
            // The end marker carries the count sent; it is not a frame.
            self.next[stream] = seq;
        } else {
            self.received += 1;
        }
    }
    fn done(&self) -> bool {
        self.ended[0] && self.ended[1]
    }
}

fn run_role(a: &[String]) -> anyhow::Result<()> {
    let [transport, role, id, prefix, root, port, seconds, fps] = a else {
        bail!("bad role arguments {a:?}")
    };
    let seconds: f64 = seconds.parse()?;
    let fps: f64 = fps.parse()?;
    match (transport.as_str(), role.as_str()) {
        ("iceoryx2", "source") => iox::source(prefix, root, seconds, fps),
        ("iceoryx2", "sink") => iox::sink(prefix, root, id, seconds),
        ("zenoh", "source") => zen::source(port, seconds, fps),
        ("zenoh", "sink") => zen::sink(port, seconds),
        _ => bail!("unknown role {transport} {role}"),
    }
}

/// The source's schedule: `fps` ticks a second for `seconds`, sending
/// `send(stream, seq)` for both streams each tick; then the end markers.
fn paced(
    seconds: f64,
    fps: f64,
    mut send: impl FnMut(usize, u64, bool) -> anyhow::Result<Duration>,
) -> anyhow::Result<()> {
    let ticks = (seconds * fps).round() as u64;
    let period = Duration::from_secs_f64(1.0 / fps);
    let t0 = Instant::now();
    let mut copies = Vec::with_capacity(ticks as usize * 2);
    for k in 0..ticks {
        let due = period * k as u32;
        let el = t0.elapsed();
        if due > el {
            std::thread::sleep(due - el);
        }
        copies.push(send(0, k, false)?);
        copies.push(send(1, k, false)?);
    }
    let elapsed = t0.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(200));
    send(0, ticks, true)?;
    send(1, ticks, true)?;
    std::thread::sleep(Duration::from_millis(300));
    let total: f64 = copies.iter().map(Duration::as_secs_f64).sum();
    copies.sort();
    println!("sent={}", ticks * 2);
    println!("seconds={elapsed}");
    println!("copy_total_s={total}");
    println!(
        "copy_median_us={}",
        copies
            .get(copies.len() / 2)
            .map_or(f64::NAN, |d| d.as_secs_f64() * 1e6)
    );
    std::io::stdout().flush()?;
    Ok(())
}

mod iox {
    use super::*;
    use rigcal_messages::{CameraId, FrameHeader, PixelFormat, FLAG_END_OF_STREAM};
    use rigcal_pipeline::*;
    use rigcal_runtime::{Runtime, Wake};

    fn port(name: &str, bytes: u64) -> ResolvedPort {
        ResolvedPort {
            port: name.into(),
            producer: format!("source/{name}"),
            service: format!("rigcal/bench/{name}"),
            ty: PortType::Frame,
            max_bytes: bytes,
            queue_depth: 4,
            subscribers: 2,
            history: 0,
            consumers: 2,
        }
    }

    fn node(id: &str, prefix: &str, root: &str, source: bool) -> ResolvedNode {
        let ports = vec![
            port("rgb", (W * H * 3) as u64),
            port("depth", (W * H * 2) as u64),
        ];
        let (inputs, outputs) = if source {
            (vec![], ports)
        } else {
            (ports, vec![])
        };
        ResolvedNode {
            pipeline_name: "bench".into(),
            pipeline_text: String::new(),
            node_id: id.into(),
            kind: NodeKind::Detector,
            mode: Mode::Live,
            params: NodeParams::Detector(DetectorParams::default()),
            board: BoardSpec {
                cols: 9,
                rows: 6,
                square_m: 0.03,
            },
            cameras: vec!["rgb".into(), "depth".into()],
            inputs,
            outputs,
            run: RunContext {
                run_id: "bench".into(),
                out_dir: root.into(),
                run_dir: root.into(),
                iceoryx2: Iceoryx2Isolation {
                    prefix: prefix.into(),
                    root: root.into(),
                },
            },
        }
    }

    pub fn source(prefix: &str, root: &str, seconds: f64, fps: f64) -> anyhow::Result<()> {
        let rt = Runtime::open(node("source", prefix, root, true))?;
        let outs = [
            rt.slice_output::<FrameHeader>("rgb")?,
            rt.slice_output::<FrameHeader>("depth")?,
        ];
        let t0 = Instant::now();
        while outs.iter().any(|o| o.subscriber_count() < 2) {
            if t0.elapsed() > Duration::from_secs(10) {
                bail!("subscribers did not connect");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let (rgb, depth) = frames();
        let cams = [CameraId::new("rgb")?, CameraId::new("depth")?];
        let fmt = [PixelFormat::Rgb8, PixelFormat::Depth16];
        let data = [&rgb, &depth];
        paced(seconds, fps, |s, seq, end| {
            let t = Instant::now();
            if end {
                let mut h = FrameHeader::end_of_stream(seq, now_ns(), cams[s]);
                h.flags = FLAG_END_OF_STREAM;
                outs[s].send_copy(h, &[])?;
                return Ok(Duration::ZERO);
            }
            let mut copied = Duration::ZERO;
            outs[s].send_copy_then(data[s], || {
                copied = t.elapsed();
                FrameHeader::new(seq, now_ns(), cams[s], W, H, fmt[s])
            })?;
            Ok(copied)
        })?;
        Ok(())
    }

    pub fn sink(prefix: &str, root: &str, id: &str, seconds: f64) -> anyhow::Result<()> {
        let rt = Runtime::open(node(&format!("sink{id}"), prefix, root, false))?;
        let ins = [
            rt.slice_input::<FrameHeader>("rgb")?,
            rt.slice_input::<FrameHeader>("depth")?,
        ];
        println!("ready");
        std::io::stdout().flush()?;
        let listeners = [ins[0].listener(), ins[1].listener()];
        let mut seqs = Seqs::default();
        let mut lat = Vec::with_capacity((seconds * 70.0) as usize);
        let deadline = Instant::now() + Duration::from_secs_f64(seconds + 20.0);
        while !seqs.done() && Instant::now() < deadline {
            match rt.wait(&listeners, Duration::from_millis(200))? {
                Wake::Stop => break,
                Wake::Timeout => {}
                Wake::Ready(_) => {
                    for (s, inp) in ins.iter().enumerate() {
                        while let Some(sample) = inp.receive()? {
                            let t = now_ns();
                            let h = *sample.user_header();
                            // Touch the pixels as a consumer would (first and last byte).
                            let p = sample.payload();
                            std::hint::black_box((p.first(), p.last()));
                            if !h.is_end_of_stream() {
                                lat.push(t.saturating_sub(h.stamp_ns));
                            }
                            seqs.observe(s, h.seq, h.is_end_of_stream());
                        }
                    }
                }
            }
        }
        let missing_tail: u64 = (0..2).map(|s| if seqs.ended[s] { 0 } else { 1 }).sum();
        sink_summary(lat, seqs.received, seqs.drops + missing_tail);
        Ok(())
    }
}

mod zen {
    use super::*;
    use std::sync::{Arc, Mutex};
    use zenoh::Wait;

    fn config(port: &str, listen: bool) -> anyhow::Result<zenoh::Config> {
        let mut c = zenoh::Config::default();
        let e = |e: Box<dyn std::error::Error + Send + Sync>| anyhow::anyhow!("zenoh config: {e}");
        c.insert_json5("mode", "\"peer\"").map_err(e)?;
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(e)?;
        let ep = format!("[\"tcp/127.0.0.1:{port}\"]");
        if listen {
            c.insert_json5("listen/endpoints", &ep).map_err(e)?;
        } else {
            c.insert_json5("connect/endpoints", &ep).map_err(e)?;
        }
        Ok(c)
    }

    const KEYS: [&str; 2] = ["rigcal/bench/rgb", "rigcal/bench/depth"];

    pub fn source(port: &str, seconds: f64, fps: f64) -> anyhow::Result<()> {
        let session = zenoh::open(config(port, true)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh open: {e}"))?;
        let pubs = [
            session
                .declare_publisher(KEYS[0])
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?,
            session
                .declare_publisher(KEYS[1])
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        ];
        // Sinks connect to us; give routing a moment to learn both.
        std::thread::sleep(Duration::from_millis(1500));
        let (rgb, depth) = frames();
        let data = [&rgb, &depth];
        paced(seconds, fps, |s, seq, end| {
            let t = Instant::now();
            let body: &[u8] = if end { &[] } else { data[s] };
            let mut buf = Vec::with_capacity(body.len() + 17);
            buf.extend_from_slice(&seq.to_le_bytes());
            buf.extend_from_slice(&[0u8; 8]);
            buf.push(end as u8);
            buf.extend_from_slice(body);
            let copied = t.elapsed();
            buf[8..16].copy_from_slice(&now_ns().to_le_bytes());
            pubs[s]
                .put(buf)
                .wait()
                .map_err(|e| anyhow::anyhow!("zenoh put: {e}"))?;
            Ok(if end { Duration::ZERO } else { copied })
        })?;
        drop(pubs);
        session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }

    pub fn sink(port: &str, seconds: f64) -> anyhow::Result<()> {
        let session = zenoh::open(config(port, false)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh open: {e}"))?;
        let state = Arc::new(Mutex::new((Seqs::default(), Vec::<u64>::new())));
        let mut subs = Vec::new();
        for (s, key) in KEYS.iter().enumerate() {
            let st = state.clone();
            subs.push(
                session
                    .declare_subscriber(*key)
                    .callback(move |sample| {
                        let t = now_ns();
                        let bytes = sample.payload().to_bytes();
                        if bytes.len() < 17 {
                            return;
                        }
                        let seq = u64::from_le_bytes(bytes[0..8].try_into().unwrap());
                        let stamp = u64::from_le_bytes(bytes[8..16].try_into().unwrap());
                        let end = bytes[16] != 0;
                        std::hint::black_box((bytes.first(), bytes.last()));
                        let mut g = st.lock().unwrap();
                        if !end {
                            g.1.push(t.saturating_sub(stamp));
                        }
                        g.0.observe(s, seq, end);
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("{e}"))?,
            );
        }
        println!("ready");
        std::io::stdout().flush()?;
        let deadline = Instant::now() + Duration::from_secs_f64(seconds + 20.0);
        while Instant::now() < deadline {
            if state.lock().unwrap().0.done() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        drop(subs);
        let (seqs, lat) = std::mem::take(&mut *state.lock().unwrap());
        let missing_tail: u64 = (0..2).map(|s| if seqs.ended[s] { 0 } else { 1 }).sum();
        sink_summary(lat, seqs.received, seqs.drops + missing_tail);
        let _ = session.close().wait();
        Ok(())
    }
}

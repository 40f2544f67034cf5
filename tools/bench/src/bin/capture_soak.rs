//! `capture_soak --minutes N`: the live capture -> detector pipeline under
//! load, for N minutes (a benchmark, not a test).
//!
//! It writes a live pipeline (a `capture` node with `fake = true`: three
//! synthetic 1280x720 cameras at 30 fps each, RGB from YUYV and two GREY
//! IR cameras, showing a 9x6 board; a `detector` with `--threads`
//! workers; a `recorder` taking the corners), runs it with `rigcal run`
//! (so capture -> detector goes through iceoryx2 the real way), and
//! reports:
//! * frames published by the capture node, detected and dropped by the
//!   detector (latest-frame-per-camera drops, and transport sequence gaps);
//! * capture-to-corners latency p50 and p99 (the detector's histogram:
//!   run clock at publish minus the frame's driver stamp);
//! * RSS of every process of the run and `/dev/shm` use, after the
//!   warm-up and at the end.
//!
//! Needs `cargo build --release -p rigcal -p rigcal-capture -p
//! rigcal-detector -p rigcal-recorder` first (it runs `target/release/rigcal`
//! from beside its own binary unless `--rigcal` says otherwise).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Parser;

#[derive(Parser)]
#[command(about = "Soak the live capture -> detector pipeline with synthetic cameras")]
struct Args {
    /// Minutes to run after the warm-up.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Seconds of warm-up before the start figures are taken.
    #[arg(long, default_value_t = 15)]
    warmup_s: u64,
    /// Detector worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Frames per second per camera.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Image width, pixels.
    #[arg(long, default_value_t = 1280)]
    width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// The rigcal binary (default: beside this one).
    #[arg(long)]
    rigcal: Option<PathBuf>,
    /// Keep the run's folder here (default: a temporary one, removed).
    #[arg(long)]
    keep: Option<PathBuf>,
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

const PREFIX: &str = "rigcal_soak_";

fn pipeline(dir: &Path, a: &Args) -> String {
    let (w, h, fps) = (a.width, a.height, a.fps);
    let dev = |path: &str, cam: &str, fourcc: &str| {
        format!(
            "{{ path = \"{path}\", camera = \"{cam}\", width = {w}, height = {h}, fourcc = \"{fourcc}\", fps = {fps} }}"
        )
    };
    format!(
        r#"# Written by capture_soak: synthetic cameras -> detector -> recorder.
[pipeline]
name = "capture-soak"
mode = "live"

[runtime]
iceoryx2_prefix = "{PREFIX}"
iceoryx2_root = "{root}"
out_dir = "{out}"

[board]
cols = 9
rows = 6
square_m = 0.03

[[cameras]]
id = "rgb"

[[cameras]]
id = "ir_left"

[[cameras]]
id = "ir_right"

[nodes.capture]
kind = "capture"
params = {{ fake = true, devices = [{d0}, {d1}, {d2}] }}
outputs.rgb = {{ type = "Frame", max_bytes = {rgb_bytes}, queue_depth = 2, subscribers = 2 }}
outputs.ir_left = {{ type = "Frame", max_bytes = {ir_bytes}, queue_depth = 2, subscribers = 2 }}
outputs.ir_right = {{ type = "Frame", max_bytes = {ir_bytes}, queue_depth = 2, subscribers = 2 }}

[nodes.detector]
kind = "detector"
params = {{ threads = {threads} }}
inputs = {{ rgb = "capture/rgb", ir_left = "capture/ir_left", ir_right = "capture/ir_right" }}
outputs.corners = {{ type = "Corners", queue_depth = 16, subscribers = 2 }}

[nodes.recorder]
kind = "recorder"
inputs = {{ corners = "detector/corners" }}
"#,
        root = dir.join("iox2").display(),
        out = dir.join("out").display(),
        d0 = dev("/dev/video0", "rgb", "YUYV"),
        d1 = dev("/dev/video2", "ir_left", "GREY"),
        d2 = dev("/dev/video4", "ir_right", "GREY"),
        rgb_bytes = w * h * 3,
        ir_bytes = w * h,
        threads = a.threads,
    )
}

/// Every descendant of `root` (pid, name, RSS kB).
fn descendants(root: u32) -> Vec<(u32, String, u64)> {
    let mut parent: BTreeMap<u32, u32> = BTreeMap::new();
    if let Ok(rd) = std::fs::read_dir("/proc") {
        for e in rd.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
                continue;
            };
            // pid (comm) state ppid ...: comm may hold spaces; split after ')'.
            if let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) {
                if let Some(ppid) = rest.split_whitespace().nth(1).and_then(|s| s.parse().ok()) {
                    parent.insert(pid, ppid);
                }
            }
        }
    }
    let mut out = Vec::new();
    let mut frontier = vec![root];
    while let Some(p) = frontier.pop() {
        let status = std::fs::read_to_string(format!("/proc/{p}/status")).unwrap_or_default();
        let field = |k: &str| {
            status
                .lines()
                .find(|l| l.starts_with(k))
                .and_then(|l| l.split_whitespace().nth(1))
                .map(str::to_string)
        };
        let name = field("Name:").unwrap_or_default();
        let rss = field("VmRSS:").and_then(|v| v.parse().ok()).unwrap_or(0);
        out.push((p, name, rss));
        frontier.extend(parent.iter().filter(|(_, &pp)| pp == p).map(|(&c, _)| c));
    }
    out
}

/// `/dev/shm`: (bytes used by the whole filesystem, bytes of files whose
/// name starts with the soak's prefix).
fn shm_use() -> (u64, u64) {
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let used = if unsafe { libc::statvfs(c"/dev/shm".as_ptr(), &mut st) } == 0 {
        (st.f_blocks - st.f_bfree) as u64 * st.f_frsize as u64
    } else {
        0
    };
    let mut ours = 0;
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        use std::os::unix::fs::MetadataExt;
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().contains(PREFIX) {
                ours += e.metadata().map(|m| m.blocks() * 512).unwrap_or(0);
            }
        }
    }
    (used, ours)
}

#[derive(serde::Serialize)]
struct Snapshot {
    at_s: f64,
    rss_kb: BTreeMap<String, u64>,
    shm_used_bytes: u64,
    shm_soak_bytes: u64,
}

fn snapshot(pid: u32, t0: Instant) -> Snapshot {
    let mut rss_kb = BTreeMap::new();
    for (p, name, rss) in descendants(pid) {
        rss_kb.insert(format!("{name}[{p}]"), rss);
    }
    let (shm_used_bytes, shm_soak_bytes) = shm_use();
    Snapshot {
        at_s: t0.elapsed().as_secs_f64(),
        rss_kb,
        shm_used_bytes,
        shm_soak_bytes,
    }
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let rigcal = match &a.rigcal {
        Some(r) => r.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("locating target/release")?
            .join("rigcal"),
    };
    if !rigcal.exists() {
        bail!(
            "{} not found: cargo build --release -p rigcal -p rigcal-capture -p rigcal-detector -p rigcal-recorder",
            rigcal.display()
        );
    }
    let tmp = tempfile::tempdir()?;
    let dir = a.keep.clone().unwrap_or_else(|| tmp.path().to_path_buf());
    std::fs::create_dir_all(&dir)?;
    let pipeline_path = dir.join("pipeline.toml");
    std::fs::write(&pipeline_path, pipeline(&dir, &a))?;
    let log_path = dir.join("run.log");
    let log = std::fs::File::create(&log_path)?;
    eprintln!(
        "capture_soak: 3 x {} fps {}x{}, detector threads {}, {} min after {} s warm-up; log {}",
        a.fps,
        a.width,
        a.height,
        a.threads,
        a.minutes,
        a.warmup_s,
        log_path.display()
    );
    let mut child = Command::new(&rigcal)
        .arg("run")
        .arg(&pipeline_path)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {}", rigcal.display()))?;
    let pid = child.id();
    let t0 = Instant::now();
    let stats_path = dir.join("out").join("detector-stats.json");
    let read_stats = || -> Option<serde_json::Value> {
        serde_json::from_str(&std::fs::read_to_string(&stats_path).ok()?).ok()
    };
    std::thread::sleep(Duration::from_secs(a.warmup_s));
    if let Some(status) = child.try_wait()? {
        bail!(
            "rigcal run ended during the warm-up ({status}); see {}",
            log_path.display()
        );
    }
    let start = snapshot(pid, t0);
    let start_stats = read_stats();
    let mut samples = vec![];
    let run_for = Duration::from_secs_f64(a.minutes * 60.0);
    let t_start = Instant::now();
    while t_start.elapsed() < run_for {
        std::thread::sleep(Duration::from_secs(10).min(run_for.saturating_sub(t_start.elapsed())));
        if let Some(status) = child.try_wait()? {
            bail!(
                "rigcal run ended early ({status}); see {}",
                log_path.display()
            );
        }
        let s = snapshot(pid, t0);
        let total: u64 = s.rss_kb.values().sum();
        if let Some(st) = read_stats() {
            eprintln!(
                "  {:>6.0} s: detected {} dropped {} p50 {} ms p99 {} ms; RSS total {} kB; /dev/shm soak {} kB",
                s.at_s, st["detected"], st["dropped"], st["latency_ms"]["p50"], st["latency_ms"]["p99"], total, s.shm_soak_bytes / 1024
            );
        }
        samples.push(s);
    }
    let end = snapshot(pid, t0);
    // SAFETY: signals the child we started.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait()?.is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    if child.try_wait()?.is_none() {
        let _ = child.kill();
        let _ = child.wait();
    }
    let final_stats = read_stats().context("the detector wrote no detector-stats.json")?;
    let log_text = std::fs::read_to_string(&log_path).unwrap_or_default();
    let capture_lines: Vec<String> = log_text
        .lines()
        .filter(|l| l.contains("dropped by the driver"))
        .map(|l| l.trim().to_string())
        .collect();

    let min_max = |f: &dyn Fn(&Snapshot) -> u64| {
        let v: Vec<u64> = samples.iter().map(f).collect();
        (
            v.iter().copied().min().unwrap_or(0),
            v.iter().copied().max().unwrap_or(0),
        )
    };
    let rss_total = |s: &Snapshot| s.rss_kb.values().sum::<u64>();
    println!(
        "capture_soak results ({} min, 3 x {} fps {}x{}, {} detector threads)",
        a.minutes, a.fps, a.width, a.height, a.threads
    );
    for l in &capture_lines {
        println!("  {l}");
    }
    println!(
        "  detector: received {} detected {} (board found in {}) dropped {} (latest-frame) sequence gaps {} protected {}",
        final_stats["received"], final_stats["detected"], final_stats["found"], final_stats["dropped"], final_stats["sequence_gaps"], final_stats["protected"]
    );
    if let Some(s) = &start_stats {
        println!(
            "  during the measured window: detected {} dropped {}",
            final_stats["detected"].as_u64().unwrap_or(0) - s["detected"].as_u64().unwrap_or(0),
            final_stats["dropped"].as_u64().unwrap_or(0) - s["dropped"].as_u64().unwrap_or(0)
        );
    }
    println!(
        "  capture-to-corners latency: p50 {} ms p99 {} ms max {} ms ({} frames)",
        final_stats["latency_ms"]["p50"],
        final_stats["latency_ms"]["p99"],
        final_stats["latency_ms"]["max"],
        final_stats["latency_ms"]["count"]
    );
    println!("  per camera: {}", final_stats["cameras"]);
    println!("  RSS kB at start -> end:");
    for (name, kb) in &start.rss_kb {
        println!(
            "    {name}: {kb} -> {}",
            end.rss_kb
                .get(name)
                .map_or("gone".into(), |v| v.to_string())
        );
    }
    let (lo, hi) = min_max(&rss_total);
    println!(
        "    total: {} -> {} (min {lo} max {hi} over {} samples)",
        rss_total(&start),
        rss_total(&end),
        samples.len()
    );
    let (slo, shi) = min_max(&|s| s.shm_soak_bytes);
    println!(
        "  /dev/shm: the run's files {} kB -> {} kB (min {} max {}); whole /dev/shm used {} kB -> {} kB",
        start.shm_soak_bytes / 1024,
        end.shm_soak_bytes / 1024,
        slo / 1024,
        shi / 1024,
        start.shm_used_bytes / 1024,
        end.shm_used_bytes / 1024
    );
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "minutes": a.minutes, "fps": a.fps, "width": a.width, "height": a.height, "threads": a.threads,
            "detector": final_stats, "detector_at_start": start_stats, "capture": capture_lines,
            "start": start, "end": end, "samples": samples,
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")?;
    }
    if a.keep.is_none() {
        drop(tmp);
    }
    Ok(())
}

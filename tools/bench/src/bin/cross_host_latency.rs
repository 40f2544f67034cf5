//! `cross_host_latency [--messages N] [--rate-hz R]`: the latency a
//! pipeline edge across hosts adds, over zenoh on 127.0.0.1, beside the
//! local iceoryx2 edge in the same run (a benchmark, not a test).
//!
//! One producer sends `Corners` (the detector -> solver edge's type) on an
//! iceoryx2 output with two consumers: a local input (the all-iceoryx2
//! edge) and the real `rigcal-zenoh-tx` process, which puts each message on
//! zenoh (TCP, 127.0.0.1, scouting off) to the real `rigcal-zenoh-rx`
//! process, which sends it on iceoryx2 to a second input. Both inputs are
//! read by the producer's own thread, so the two latencies of one message
//! (send to receive, wall clock) are taken on one clock: side by side, the
//! same message, the same wake-ups. Messages go one at a time (the next
//! once both copies of the previous arrived, then at the rate), so a
//! latency is a message's own, not a queue's.
//!
//! Prints median, p90 and p99 of both edges and their ratio (zenoh /
//! iceoryx2). Needs `cargo build --release -p rigcal-zenoh-bridge
//! -p rigcal-bench` (it runs the bridge binaries from beside its own
//! unless `--bin-dir` says otherwise).

use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Parser;
use rigcal_math::calibrate::misfit::percentile;
use rigcal_messages::{CameraId, Corners, FrameHeader, PixelFormat, MAX_CORNERS};
use rigcal_pipeline::kinds::zenoh_bridge::{ZenohRxParams, ZenohTxParams};
use rigcal_pipeline::kinds::zenoh_session::ZenohSessionParams;
use rigcal_pipeline::*;
use rigcal_runtime::Runtime;

#[derive(Parser)]
#[command(
    about = "Latency of a pipeline edge over zenoh on 127.0.0.1 beside the local iceoryx2 edge"
)]
struct Args {
    /// Messages measured (after the warm-up).
    #[arg(long, default_value_t = 2000)]
    messages: usize,
    /// Messages per second.
    #[arg(long, default_value_t = 100.0)]
    rate_hz: f64,
    /// Messages sent and not counted first (connections, caches).
    #[arg(long, default_value_t = 100)]
    warmup: usize,
    /// Where rigcal-zenoh-tx and rigcal-zenoh-rx are (default: beside this binary).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn port(name: &str, producer: &str, consumers: usize) -> ResolvedPort {
    ResolvedPort {
        port: name.into(),
        producer: producer.into(),
        service: format!("rigcal/{producer}"),
        ty: PortType::Corners,
        max_bytes: 0,
        queue_depth: 16,
        subscribers: 4,
        history: 0,
        consumers,
    }
}

fn node(
    iso: &Iceoryx2Isolation,
    dir: &Path,
    id: &str,
    params: NodeParams,
    inputs: Vec<ResolvedPort>,
    outputs: Vec<ResolvedPort>,
) -> ResolvedNode {
    ResolvedNode {
        cameras: vec!["left".into()],
        inputs,
        outputs,
        ..rigcal_runtime::testing::resolved_node(
            id,
            params,
            rigcal_runtime::testing::run_context(dir, iso.clone(), Clock::starting_now(1.0)),
        )
    }
}

/// The bridge halves; killed (SIGINT, then waited for) on drop.
struct Halves(Vec<Child>);

impl Drop for Halves {
    fn drop(&mut self) {
        for c in &mut self.0 {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
        }
        for c in &mut self.0 {
            let _ = c.wait();
        }
    }
}

fn start(bin_dir: &Path, binary: &str, cfg: &ResolvedNode, dir: &Path) -> anyhow::Result<Child> {
    let exe = bin_dir.join(binary);
    if !exe.exists() {
        bail!(
            "{} is not built: cargo build --release -p rigcal-zenoh-bridge",
            exe.display()
        );
    }
    let path = dir.join(format!("{}.json", cfg.node_id));
    std::fs::write(&path, cfg.to_json())?;
    Process::new(&exe)
        .arg("--config")
        .arg(&path)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Median, p90, p99 of `v`, µs.
fn quantiles(v: &[f64]) -> [f64; 3] {
    let mut v = v.to_vec();
    [0.5, 0.9, 0.99].map(|q| percentile(&mut v, q))
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if a.messages == 0 || !(a.rate_hz > 0.0) {
        bail!("--messages must be at least 1 and --rate-hz positive");
    }
    let bin_dir = match &a.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("the bench binary has no folder")?
            .to_path_buf(),
    };
    let dir = tempfile::tempdir()?;
    let iso = Iceoryx2Isolation {
        prefix: format!("rigcal_xhost{}_", std::process::id()),
        root: dir.path().join("iox2"),
    };
    std::fs::create_dir_all(dir.path().join("run"))?;
    let zport = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{zport}");
    let key = "rigcal/bench/corners".to_string();
    let tx = node(
        &iso,
        dir.path(),
        "tx",
        NodeParams::ZenohTx(ZenohTxParams {
            key: key.clone(),
            zenoh: ZenohSessionParams {
                listen: vec![endpoint.clone()],
                ..Default::default()
            },
        }),
        vec![port("in", "bench/corners", 2)],
        vec![],
    );
    let rx = node(
        &iso,
        dir.path(),
        "rx",
        NodeParams::ZenohRx(ZenohRxParams {
            key,
            zenoh: ZenohSessionParams {
                connect: vec![endpoint.clone()],
                ..Default::default()
            },
        }),
        vec![],
        vec![port("out", "rx/out", 1)],
    );
    // The producer and both consumers, one iceoryx2 node, one thread.
    let rt = Runtime::open(node(
        &iso,
        dir.path(),
        "bench",
        NodeParams::Recorder(Default::default()),
        vec![
            port("local", "bench/corners", 2),
            port("remote", "rx/out", 1),
        ],
        vec![port("corners", "bench/corners", 2)],
    ))?;
    let out = rt.output::<Corners>("corners")?;
    let local = rt.input::<Corners>("local")?;
    let remote = rt.input::<Corners>("remote")?;
    let halves = Halves(vec![
        start(&bin_dir, "rigcal-zenoh-tx", &tx, dir.path())?,
        start(&bin_dir, "rigcal-zenoh-rx", &rx, dir.path())?,
    ]);
    if !out.await_consumers(Duration::from_secs(30)) {
        bail!("the zenoh-tx half never subscribed");
    }
    let camera = CameraId::new("left").expect("a camera id");
    let frame = FrameHeader::new(0, 0, camera, 640, 480, PixelFormat::Gray8);
    let mut message = Corners::empty(&frame, 9, 6);
    message.found = 1;
    message.count = 54;
    for (i, c) in message
        .corners
        .iter_mut()
        .take(54.min(MAX_CORNERS))
        .enumerate()
    {
        c.x = 100.0 + 10.0 * (i % 9) as f64;
        c.y = 80.0 + 10.0 * (i / 9) as f64;
        c.valid = 1;
    }
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let listeners = [local.listener(), remote.listener()];
    let (mut lat_local, mut lat_zenoh) = (Vec::new(), Vec::new());
    let mut lost = 0usize;
    let total = a.warmup + a.messages;
    let t_start = Instant::now();
    for i in 0..total {
        let next = Instant::now() + period;
        message.frame_seq = i as u64 + 1;
        message.stamp_ns = wall_ns();
        out.send(message)?;
        let (mut got_local, mut got_zenoh) = (None, None);
        // The first message waits for the bridge to connect.
        let limit = if i == 0 {
            Duration::from_secs(30)
        } else {
            Duration::from_secs(2)
        };
        let end = Instant::now() + limit;
        while (got_local.is_none() || got_zenoh.is_none()) && Instant::now() < end {
            rt.wait(&listeners, Duration::from_millis(50))?;
            for (input, slot) in [(&local, &mut got_local), (&remote, &mut got_zenoh)] {
                while let Some(c) = input.receive()? {
                    if c.frame_seq == message.frame_seq {
                        *slot = Some(wall_ns().saturating_sub(c.stamp_ns) as f64 / 1e3);
                    }
                }
            }
        }
        match (got_local, got_zenoh) {
            (Some(l), Some(z)) if i >= a.warmup => {
                lat_local.push(l);
                lat_zenoh.push(z);
            }
            (Some(_), Some(_)) => {}
            _ if i == 0 => bail!("the first message did not cross the zenoh edge within 30 s"),
            _ => lost += 1,
        }
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    // Ports and node first, then the run's files (iceoryx2 warns about
    // files removed under live ports).
    let _ = listeners;
    drop((local, remote, out));
    drop(halves);
    drop(rt);
    rigcal_runtime::remove_run_resources(&iso);
    let (l, z) = (quantiles(&lat_local), quantiles(&lat_zenoh));
    let ratio = [0, 1, 2].map(|k| z[k] / l[k]);
    println!(
        "cross-host edge: {} Corners messages ({} bytes each) at {} Hz after {} warm-up, {:.1} s, {lost} not received within 2 s",
        lat_local.len(),
        std::mem::size_of::<Corners>(),
        a.rate_hz,
        a.warmup,
        t_start.elapsed().as_secs_f64()
    );
    println!(
        "  iceoryx2 local edge:       median {:8.1} us, p90 {:8.1} us, p99 {:8.1} us",
        l[0], l[1], l[2]
    );
    println!(
        "  zenoh edge, 127.0.0.1 TCP: median {:8.1} us, p90 {:8.1} us, p99 {:8.1} us",
        z[0], z[1], z[2]
    );
    println!(
        "  ratio zenoh / iceoryx2:    median {:8.1}x,   p90 {:8.1}x,   p99 {:8.1}x",
        ratio[0], ratio[1], ratio[2]
    );
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "messages": lat_local.len(),
            "message_bytes": std::mem::size_of::<Corners>(),
            "rate_hz": a.rate_hz,
            "lost": lost,
            "iceoryx2_us": {"median": l[0], "p90": l[1], "p99": l[2]},
            "zenoh_us": {"median": z[0], "p90": z[1], "p99": z[2]},
            "ratio": {"median": ratio[0], "p90": ratio[1], "p99": ratio[2]},
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)?;
    }
    Ok(())
}

//! Transport benchmark: a source publishing 1280x720 RGB8 and 1280x720
//! Depth16 frames at a fixed rate to two subscriber processes, over each
//! transport in turn, in the same run:
//!
//! 1. `floor (pipe)`: no transport at all, the wake-up floor. The source
//!    writes only a CLOCK_MONOTONIC stamp (with stream id and sequence
//!    number, 32 bytes) into a pipe per subscriber, which blocks in `read()`;
//!    no frame is copied. This is the lowest publish-to-receive latency any
//!    event-driven transport can have on this machine with this placement:
//!    one cross-process wake-up after the period's sleep. The others are
//!    read against it (the `x floor` columns). Its two streams differ in
//!    kind: the RGB8 record is the first thing after the period's sleep,
//!    the Depth16 record follows it at once, on a CPU the subscribers have
//!    just run on. The transports copy a frame (hundreds of microseconds)
//!    before each stamp, so neither of their streams gets that second case
//!    for free; the floor's RGB8 row is the closer bound for both.
//! 2. `iceoryx2`, through `rigcal-runtime`'s ports (zero-copy shared memory,
//!    event service + WaitSet wake-ups, exactly what the pipeline nodes use).
//! 3. `zenoh`: the same frames over a zenoh loopback TCP session.
//! 4. `zenoh-shm`: zenoh again, the source writing each frame into a buffer
//!    from its own shared-memory provider, so zenoh sends a reference to it
//!    over the loopback socket instead of the bytes.
//!
//! ```text
//! rigcal-transport-bench [--seconds 60] [--fps 30]
//!                        [--only floor,iceoryx2,zenoh,zenoh-shm]
//!                        [--cpus LIST] [--rt-priority N] [--json FILE]
//! ```
//!
//! The transports run one after the other, in the order above, each for
//! `--seconds`, with fresh processes each time; the floor goes first so the
//! machine's own wake-up cost is measured next to the transports it bounds.
//!
//! What is measured, per transport, stream and subscriber:
//! - publish-to-receive latency: the source stamps each frame with
//!   CLOCK_MONOTONIC (vDSO, ~60 ns here) *after* the frame's bytes are in the
//!   transport's buffer (iceoryx2: copied into the loaned shared-memory
//!   slice; zenoh: copied into the message buffer; zenoh-shm: copied into
//!   the allocated shared-memory buffer), the subscriber subtracts that from
//!   the clock when the frame is in its hands. The copy is timed apart, and
//!   so is the publish call (stamp to `send` returning, which includes
//!   waking the subscribers). iceoryx2's subscribers also print where the
//!   latency goes: from the stamp to their WaitSet wait returning (the
//!   publish, the notification, the wake-up), and from there to the frame
//!   in hand (consuming the notification, `receive`).
//! - drops: frames a subscriber never saw.
//! - CPU: user + system time of each process (from `wait4`'s rusage) over
//!   the wall time, as a share of one core; the transport's share is the
//!   source's minus its copying, plus the subscribers'.
//!
//! Placement (`--cpus`, `--rt-priority`) is what `rigcal-runtime` offers
//! every node ([`rigcal_runtime::Scheduling`]): the bench hands it to each
//! process through the same environment a launcher would, the source at
//! `SCHED_FIFO` N and the subscribers at N+1 (a consumer preempts its
//! producer), and applies it to every transport alike, the floor included.
//!
//! zenoh is configured for a fair comparison: peer mode, TCP on 127.0.0.1
//! only, multicast and gossip scouting off, reliable, congestion control
//! `Block` (a full queue stalls the publisher instead of dropping, as
//! iceoryx2's subscribers here never lose a frame either), express (no
//! batching delay). zenoh is built with `shared-memory`, which by default
//! would move every large payload into shared memory on its own; the plain
//! `zenoh` run turns shared memory off so its frames cross the socket, and
//! `zenoh-shm` turns the implicit copy off so only the source's own buffers
//! travel as references (each subscriber counts the samples that arrived as
//! one; the summary prints that count).
//!
//! Every process is a child of this one (`rigcal-transport-bench role ...`),
//! so the accounting covers exactly one role each.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use rigcal_runtime::Scheduling;

const W: u32 = 1280;
const H: u32 = 720;
const STREAMS: [&str; 2] = ["RGB8", "Depth16"];
const SUBSCRIBERS: usize = 2;

/// What carries the frames, in the order a run measures them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    /// No transport: a stamp through a pipe, the machine's wake-up floor.
    Floor,
    Iceoryx2,
    Zenoh,
    ZenohShm,
}

impl Transport {
    const ALL: [Transport; 4] = [
        Transport::Floor,
        Transport::Iceoryx2,
        Transport::Zenoh,
        Transport::ZenohShm,
    ];

    /// The name on the command line, in role arguments and in the JSON.
    fn name(self) -> &'static str {
        match self {
            Transport::Floor => "floor",
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Zenoh => "zenoh",
            Transport::ZenohShm => "zenoh-shm",
        }
    }

    /// The name in the table, which says what the floor is made of.
    fn label(self) -> &'static str {
        match self {
            Transport::Floor => "floor (pipe)",
            other => other.name(),
        }
    }

    fn from_name(name: &str) -> anyhow::Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == name)
            .with_context(|| {
                let all: Vec<&str> = Self::ALL.iter().map(|t| t.name()).collect();
                format!("{name:?} is not a transport ({})", all.join(", "))
            })
    }
}

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Deterministic frame content (so nothing can be elided).
fn frames() -> [Vec<u8>; 2] {
    let rgb: Vec<u8> = (0..(W * H * 3) as usize)
        .map(|i| (i * 7 % 251) as u8)
        .collect();
    let depth: Vec<u8> = (0..(W * H * 2) as usize)
        .map(|i| (i * 13 % 241) as u8)
        .collect();
    [rgb, depth]
}

struct Args {
    seconds: f64,
    fps: f64,
    /// The transports to run; all when `--only` is absent.
    only: Vec<Transport>,
    json: Option<String>,
    /// Placement of the source; the subscribers get one priority more.
    source: Scheduling,
}

impl Args {
    fn sink_scheduling(&self) -> Scheduling {
        Scheduling {
            cpus: self.source.cpus.clone(),
            realtime_priority: self.source.realtime_priority.map(|p| p + 1),
        }
    }

    fn placement(&self) -> String {
        let cpus = self
            .source
            .cpus
            .as_ref()
            .map(|c| format!("pinned to CPU {c:?}"))
            .unwrap_or_else(|| "no CPU pinning".into());
        let prio = self
            .source
            .realtime_priority
            .map(|p| format!("SCHED_FIFO {p} (source) / {} (subscribers)", p + 1))
            .unwrap_or_else(|| "default fair scheduling".into());
        format!("{cpus}, {prio}")
    }
}

const USAGE: &str = "rigcal-transport-bench [--seconds 60] [--fps 30] \
[--only floor,iceoryx2,zenoh,zenoh-shm] [--cpus LIST] [--rt-priority N] [--json FILE]

  --only LIST       run only these transports (comma-separated), still in the order above;
                    floor is the wake-up floor: a stamp through a pipe, no transport at all;
                    zenoh-shm: zenoh sending references into the source's shared memory
  --cpus LIST       pin every process to these CPUs (taskset syntax: 0 or 0,1 or 0-1)
  --rt-priority N   SCHED_FIFO: source at N, subscribers at N+1 (1..98; needs CAP_SYS_NICE)";

fn parse_args() -> anyhow::Result<(Option<Vec<String>>, Args)> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut a = Args {
        seconds: 60.0,
        fps: 30.0,
        only: Transport::ALL.to_vec(),
        json: None,
        source: Scheduling::default(),
    };
    if argv.first().map(String::as_str) == Some("role") {
        return Ok((Some(argv[1..].to_vec()), a));
    }
    let (mut cpus, mut prio) = (None, None);
    let mut it = argv.into_iter();
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "--seconds" => a.seconds = v()?.parse()?,
            "--fps" => a.fps = v()?.parse()?,
            "--only" => {
                let list = v()?;
                let named = list
                    .split(',')
                    .map(|t| Transport::from_name(t.trim()))
                    .collect::<anyhow::Result<Vec<_>>>()
                    .context("--only")?;
                a.only = Transport::ALL
                    .into_iter()
                    .filter(|t| named.contains(t))
                    .collect();
            }
            "--json" => a.json = Some(v()?),
            "--cpus" => cpus = Some(v()?),
            "--rt-priority" => prio = Some(v()?),
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument {other:?}\n{USAGE}"),
        }
    }
    // Checked here: a NaN, negative or zero duration would panic later in
    // `Duration::from_secs_f64`.
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 86_400.0) {
        bail!(
            "--seconds takes a duration from above 0 to 86400, not {}",
            a.seconds
        );
    }
    if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 1000.0) {
        bail!("--fps takes a rate from above 0 to 1000, not {}", a.fps);
    }
    if a.seconds * a.fps < 1.0 {
        bail!("--seconds {} at --fps {} sends no frame", a.seconds, a.fps);
    }
    a.source =
        Scheduling::parse(cpus.as_deref(), prio.as_deref()).context("--cpus / --rt-priority")?;
    if a.source.realtime_priority == Some(99) {
        bail!("--rt-priority 99 leaves no higher priority for the subscribers");
    }
    Ok((None, a))
}

/// The machine's CPU time so far from /proc/stat, all CPUs, in seconds:
/// (busy: user + nice + system + irq + softirq, stolen by the hypervisor).
/// `None` where /proc/stat cannot be read.
fn machine_cpu_s() -> Option<(f64, f64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let jiffies: Vec<f64> = stat
        .lines()
        .next()?
        .strip_prefix("cpu ")?
        .split_whitespace()
        .map(|v| v.parse().ok())
        .collect::<Option<_>>()?;
    let [user, nice, system, _idle, _iowait, irq, softirq, steal, ..] = jiffies[..] else {
        return None;
    };
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(((user + nice + system + irq + softirq) / hz, steal / hz))
}

/// What the rest of the machine did while one transport ran: the CPU
/// busy outside the bench's processes, and the CPU the hypervisor stole,
/// each as a share of one core. The load average lags by minutes and
/// cannot tell which transport a compile in the background overlapped;
/// this can.
#[derive(Debug, Clone, Copy)]
struct Elsewhere {
    busy_share: f64,
    steal_share: f64,
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn main() -> anyhow::Result<()> {
    let (role, args) = parse_args()?;
    if let Some(role) = role {
        return run_role(&role);
    }
    let load_before = load_average();
    let mut reports = Vec::new();
    for &transport in &args.only {
        eprintln!(
            "{}: {} s at {} fps, RGB8 + Depth16 1280x720 to {SUBSCRIBERS} subscribers ({}) ...",
            transport.label(),
            args.seconds,
            args.fps,
            args.placement()
        );
        reports.push(run_transport(transport, &args)?);
    }
    let load_after = load_average();
    println!(
        "{} s at {} fps; {}; load average (1/5/15 min) {load_before} before, {load_after} after",
        args.seconds,
        args.fps,
        args.placement()
    );
    println!("{}", table(&reports));
    for r in &reports {
        println!("{}", r.summary());
    }
    if let Some(p) = &args.json {
        let body: Vec<String> = reports.iter().map(Report::json).collect();
        let json = format!(
            "{{\"seconds\":{},\"fps\":{},\"placement\":\"{}\",\"load_before\":\"{load_before}\",\"load_after\":\"{load_after}\",\"transports\":[\n{}\n]}}\n",
            args.seconds,
            args.fps,
            args.placement(),
            body.join(",\n")
        );
        std::fs::write(p, json).with_context(|| format!("writing {p}"))?;
    }
    Ok(())
}

/// Latency percentiles of one stream at one subscriber, in microseconds.
#[derive(Default, Debug, Clone, Copy)]
struct Latency {
    received: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

impl Latency {
    fn of(mut ns: Vec<u64>) -> Self {
        ns.sort_unstable();
        Self {
            received: ns.len() as u64,
            p50_us: percentile(&ns, 0.50),
            p99_us: percentile(&ns, 0.99),
            max_us: ns.last().map_or(f64::NAN, |v| *v as f64 / 1000.0),
        }
    }

    fn lines(&self, key: &str) -> String {
        format!(
            "{key}.received={}\n{key}.p50_us={}\n{key}.p99_us={}\n{key}.max_us={}",
            self.received, self.p50_us, self.p99_us, self.max_us
        )
    }

    fn parse(kv: &Kv, key: &str) -> Self {
        Self {
            received: kv.get(&format!("{key}.received")) as u64,
            p50_us: kv.get(&format!("{key}.p50_us")),
            p99_us: kv.get(&format!("{key}.p99_us")),
            max_us: kv.get(&format!("{key}.max_us")),
        }
    }

    fn json(&self) -> String {
        format!(
            "{{\"received\":{},\"p50_us\":{:.2},\"p99_us\":{:.2},\"max_us\":{:.2}}}",
            self.received, self.p50_us, self.p99_us, self.max_us
        )
    }
}

#[derive(Debug)]
struct SinkReport {
    streams: [Latency; 2],
    drops: u64,
    cpu_share: f64,
    /// zenoh-shm only: the frames that arrived as a shared-memory reference
    /// rather than as bytes.
    shm_samples: Option<u64>,
}

struct Report {
    transport: Transport,
    elsewhere: Option<Elsewhere>,
    /// Frames sent per stream.
    sent: u64,
    seconds: f64,
    source_cpu_share: f64,
    source_copy_share: f64,
    /// Per stream: median copy into the transport's buffer, and the publish
    /// call (stamp to send returned) p50 / p99, in microseconds.
    copy_us_median: [f64; 2],
    publish_us: [(f64, f64); 2],
    sinks: Vec<SinkReport>,
}

impl Report {
    /// The transport's CPU: the source without its copying, plus the
    /// subscribers.
    fn transport_cpu_share(&self) -> f64 {
        self.source_cpu_share - self.source_copy_share
            + self.sinks.iter().map(|k| k.cpu_share).sum::<f64>()
    }

    fn summary(&self) -> String {
        let mut s = format!(
            "{}: {} frames per stream in {:.1} s; source CPU {:.2}% of a core, of which copying {:.2}%; \
             subscribers {}; transport total {:.2}% of a core\n",
            self.transport.label(),
            self.sent,
            self.seconds,
            self.source_cpu_share * 100.0,
            self.source_copy_share * 100.0,
            self.sinks
                .iter()
                .map(|k| format!("{:.2}%", k.cpu_share * 100.0))
                .collect::<Vec<_>>()
                .join(" + "),
            self.transport_cpu_share() * 100.0,
        );
        if let Some(e) = self.elsewhere {
            s.push_str(&format!(
                "  meanwhile outside the bench: {:.1}% of a core busy, {:.1}% stolen by the hypervisor\n",
                e.busy_share * 100.0,
                e.steal_share * 100.0
            ));
        }
        for (k, sink) in self.sinks.iter().enumerate() {
            if let Some(n) = sink.shm_samples {
                let all: u64 = sink.streams.iter().map(|l| l.received).sum();
                s.push_str(&format!(
                    "  subscriber {k}: {n} of the {all} frames it received arrived as a shared-memory reference\n"
                ));
            }
        }
        for (i, name) in STREAMS.iter().enumerate() {
            s.push_str(&format!(
                "  {name}: copy into the transport median {:.0} us; publish call p50 {:.1} us, p99 {:.1} us\n",
                self.copy_us_median[i], self.publish_us[i].0, self.publish_us[i].1
            ));
        }
        s
    }

    fn json(&self) -> String {
        let sinks: Vec<String> = self
            .sinks
            .iter()
            .map(|k| {
                let shm = k
                    .shm_samples
                    .map(|n| format!(",\"shm_samples\":{n}"))
                    .unwrap_or_default();
                format!(
                    "{{\"drops\":{},\"cpu_share\":{:.5},\"rgb8\":{},\"depth16\":{}{shm}}}",
                    k.drops,
                    k.cpu_share,
                    k.streams[0].json(),
                    k.streams[1].json()
                )
            })
            .collect();
        format!(
            "  {{\"transport\":\"{}\",\"sent_per_stream\":{},\"seconds\":{:.3},\"source_cpu_share\":{:.5},\"source_copy_share\":{:.5},\"transport_cpu_share\":{:.5},\
             \"copy_us_median\":{{\"rgb8\":{:.2},\"depth16\":{:.2}}},\"publish_call_us\":{{\"rgb8\":[{:.2},{:.2}],\"depth16\":[{:.2},{:.2}]}},\"elsewhere\":{},\"subscribers\":[{}]}}",
            self.transport.name(),
            self.sent,
            self.seconds,
            self.source_cpu_share,
            self.source_copy_share,
            self.transport_cpu_share(),
            self.copy_us_median[0],
            self.copy_us_median[1],
            self.publish_us[0].0,
            self.publish_us[0].1,
            self.publish_us[1].0,
            self.publish_us[1].1,
            self.elsewhere.map_or("null".into(), |e| format!(
                "{{\"busy_share\":{:.5},\"steal_share\":{:.5}}}",
                e.busy_share, e.steal_share
            )),
            sinks.join(",")
        )
    }
}

/// Every transport side by side: one row per stream and subscriber, with
/// its p50 and p99 over the floor's at the same stream and subscriber when
/// the floor ran, and how busy the rest of the machine was meanwhile.
fn table(reports: &[Report]) -> String {
    let floor = reports.iter().find(|r| r.transport == Transport::Floor);
    let mut s = String::from(
        "transport     stream    sub  received  drops   p50 us   p99 us   max us  p50 x floor  p99 x floor  elsewhere %\n",
    );
    for r in reports {
        for (i, name) in STREAMS.iter().enumerate() {
            for (k, sink) in r.sinks.iter().enumerate() {
                let l = sink.streams[i];
                let over = |of: fn(&Latency) -> f64| {
                    floor
                        .and_then(|f| f.sinks.get(k))
                        .map(|f| format!("{:.2}", of(&l) / of(&f.streams[i])))
                        .unwrap_or_else(|| "-".into())
                };
                s.push_str(&format!(
                    "{:<13} {:<9} {:>3} {:>9} {:>6} {:>8.1} {:>8.1} {:>8.1} {:>12} {:>12} {:>12}\n",
                    r.transport.label(),
                    name,
                    k,
                    l.received,
                    r.sent.saturating_sub(l.received),
                    l.p50_us,
                    l.p99_us,
                    l.max_us,
                    over(|l| l.p50_us),
                    over(|l| l.p99_us),
                    r.elsewhere
                        .map_or("?".into(), |e| format!("{:.1}", e.busy_share * 100.0)),
                ));
            }
        }
    }
    if floor.is_some() {
        s.push_str(
            "floor (pipe): a 32-byte stamp written into a pipe per subscriber, which blocks in read(); \
             no frame, no transport.\n  It is the lowest latency any event-driven transport can have \
             on this machine with this placement; x floor: a row's percentile over the floor's.\n  \
             Its Depth16 record follows the RGB8 one at once (a warm wake-up); RGB8, the first after \
             the period's sleep, is the closer bound for frames that are copied before they are sent.\n",
        );
    }
    s.push_str(
        "elsewhere %: CPU busy outside the bench's processes while that transport ran, in % of one core \
         (from /proc/stat; a compile in the background shows here).\n",
    );
    s
}

/// `key=value` lines a role printed.
struct Kv(Vec<String>);

impl Kv {
    fn get(&self, key: &str) -> f64 {
        self.0
            .iter()
            .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN)
    }
}

/// Waits for a child and returns (stdout lines, user+sys CPU seconds).
fn reap(mut child: Child) -> anyhow::Result<(Kv, f64)> {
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
    Ok((Kv(lines), secs(usage.ru_utime) + secs(usage.ru_stime)))
}

/// Starts a role with its placement in the environment, as a launcher
/// would give a node.
fn spawn_role(args: &[String], placement: &Scheduling) -> anyhow::Result<Child> {
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.arg("role")
        .args(args)
        .env_remove(rigcal_runtime::CPUS_VAR)
        .env_remove(rigcal_runtime::RT_PRIORITY_VAR)
        .envs(placement.env())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    Ok(cmd.spawn()?)
}

/// One transport's processes and files. Dropping it ends the subscribers
/// still running (a run that failed half-way must not leave one waiting
/// out its deadline, or on the floor blocked in `open()` for ever) and
/// removes the run's files, on every path out of [`run_transport`].
struct Run {
    tag: String,
    root: std::path::PathBuf,
    sinks: Vec<Child>,
}

impl Drop for Run {
    fn drop(&mut self) {
        for c in &mut self.sinks {
            let _ = c.kill();
            let _ = c.wait();
        }
        rigcal_runtime::remove_run_resources(&rigcal_pipeline::Iceoryx2Isolation {
            prefix: self.tag.clone(),
            root: self.root.clone(),
        });
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn run_transport(transport: Transport, args: &Args) -> anyhow::Result<Report> {
    let mut run = Run {
        tag: format!("tb{}_", std::process::id()),
        root: std::env::temp_dir().join(format!("rigcal-transport-bench-{}", std::process::id())),
        sinks: Vec::new(),
    };
    let (tag, root) = (run.tag.clone(), run.root.clone());
    let (machine_before, whole) = (machine_cpu_s(), Instant::now());
    // zenoh: a free loopback port per subscriber.
    let mut ports = Vec::new();
    for _ in 0..SUBSCRIBERS {
        let l = std::net::TcpListener::bind("127.0.0.1:0")?;
        ports.push(l.local_addr()?.port().to_string());
    }
    let ports = ports.join(",");
    if transport == Transport::Floor {
        floor::make_pipes(&root)?;
    }
    let common = |role: &str, id: &str| -> Vec<String> {
        vec![
            transport.name().into(),
            role.into(),
            id.into(),
            tag.clone(),
            root.display().to_string(),
            ports.clone(),
            args.seconds.to_string(),
            args.fps.to_string(),
        ]
    };
    for id in 0..SUBSCRIBERS {
        run.sinks.push(spawn_role(
            &common("sink", &id.to_string()),
            &args.sink_scheduling(),
        )?);
        let c = run.sinks.last_mut().context("no sink")?;
        // Each sink says `ready` once subscribed; read it before the source starts.
        let stdout = c.stdout.take().context("no stdout")?;
        let mut reader = BufReader::new(stdout);
        let mut line = String::new();
        reader.read_line(&mut line)?;
        if line.trim() != "ready" {
            bail!(
                "{} sink {id} did not get ready: {line:?}",
                transport.label()
            );
        }
        c.stdout = Some(reader.into_inner());
    }
    let t0 = Instant::now();
    let source = spawn_role(&common("source", "s"), &args.source)?;
    let (src, src_cpu) = reap(source)?;
    let wall = t0.elapsed().as_secs_f64();
    let sent = src.get("sent") as u64;
    let mut reports = Vec::new();
    let mut bench_cpu_s = src_cpu;
    while !run.sinks.is_empty() {
        let (kv, cpu) = reap(run.sinks.remove(0))?;
        bench_cpu_s += cpu;
        let streams = [Latency::parse(&kv, "rgb8"), Latency::parse(&kv, "depth16")];
        reports.push(SinkReport {
            // A frame a subscriber did not get is a drop, wherever it was lost.
            drops: streams
                .iter()
                .map(|l| sent.saturating_sub(l.received))
                .sum(),
            streams,
            cpu_share: cpu / wall,
            shm_samples: (transport == Transport::ZenohShm).then(|| kv.get("shm_samples") as u64),
        });
    }
    // Every bench process of this transport started and ended in this window.
    let elsewhere = machine_before.zip(machine_cpu_s()).map(|(b, a)| {
        let window = whole.elapsed().as_secs_f64();
        Elsewhere {
            busy_share: ((a.0 - b.0 - bench_cpu_s) / window).max(0.0),
            steal_share: (a.1 - b.1) / window,
        }
    });
    drop(run);
    Ok(Report {
        transport,
        elsewhere,
        sent,
        seconds: src.get("seconds"),
        source_cpu_share: src_cpu / wall,
        source_copy_share: src.get("copy_total_s") / wall,
        copy_us_median: [
            src.get("rgb8.copy_median_us"),
            src.get("depth16.copy_median_us"),
        ],
        publish_us: [
            (
                src.get("rgb8.publish_p50_us"),
                src.get("rgb8.publish_p99_us"),
            ),
            (
                src.get("depth16.publish_p50_us"),
                src.get("depth16.publish_p99_us"),
            ),
        ],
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

/// What a sink collects: latencies per stream, and which streams ended.
#[derive(Default)]
struct SinkLog {
    latency_ns: [Vec<u64>; 2],
    ended: [bool; 2],
}

impl SinkLog {
    fn with_capacity(frames: usize) -> Self {
        Self {
            latency_ns: [Vec::with_capacity(frames), Vec::with_capacity(frames)],
            ended: [false; 2],
        }
    }

    fn observe(&mut self, stream: usize, stamp_ns: u64, received_ns: u64, end: bool) {
        if end {
            self.ended[stream] = true;
        } else {
            self.latency_ns[stream].push(received_ns.saturating_sub(stamp_ns));
        }
    }

    fn done(&self) -> bool {
        self.ended.iter().all(|e| *e)
    }

    /// Prints the summary the harness parses.
    fn print(self) {
        let [rgb, depth] = self.latency_ns;
        println!("{}", Latency::of(rgb).lines("rgb8"));
        println!("{}", Latency::of(depth).lines("depth16"));
    }
}

fn run_role(a: &[String]) -> anyhow::Result<()> {
    let [transport, role, id, prefix, root, ports, seconds, fps] = a else {
        bail!("bad role arguments {a:?}")
    };
    let seconds: f64 = seconds.parse()?;
    let fps: f64 = fps.parse()?;
    let transport = Transport::from_name(transport)?;
    let source = match role.as_str() {
        "source" => true,
        "sink" => false,
        other => bail!("unknown role {other:?}"),
    };
    match transport {
        // The iceoryx2 roles get their placement from `Runtime::open`, as
        // every node does.
        Transport::Iceoryx2 if source => iox::source(prefix, root, seconds, fps),
        Transport::Iceoryx2 => iox::sink(prefix, root, id, seconds),
        _ => {
            // The same placement by hand; for zenoh before the session
            // starts its threads, so they inherit it.
            Scheduling::from_env()?.apply()?;
            let shm = transport == Transport::ZenohShm;
            match transport {
                Transport::Floor if source => floor::source(root, seconds, fps),
                Transport::Floor => floor::sink(root, id.parse()?, seconds),
                _ if source => zen::source(ports, seconds, fps, shm),
                _ => zen::sink(ports, id.parse()?, seconds, shm),
            }
        }
    }
}

/// What one `send` took: the copy into the transport's buffer, and the
/// publish call after the stamp.
struct Sent {
    copy: Duration,
    publish: Duration,
}

/// The source's schedule: `fps` ticks a second for `seconds`, sending
/// `send(stream, seq, end)` for both streams each tick; then the end markers.
fn paced(
    seconds: f64,
    fps: f64,
    mut send: impl FnMut(usize, u64, bool) -> anyhow::Result<Sent>,
) -> anyhow::Result<()> {
    let ticks = (seconds * fps).round() as u64;
    let period = Duration::from_secs_f64(1.0 / fps);
    let t0 = Instant::now();
    let mut copies: [Vec<Duration>; 2] = Default::default();
    let mut publishes: [Vec<u64>; 2] = Default::default();
    for k in 0..ticks {
        let due = period * k as u32;
        let el = t0.elapsed();
        if due > el {
            std::thread::sleep(due - el);
        }
        for s in 0..2 {
            let sent = send(s, k, false)?;
            copies[s].push(sent.copy);
            publishes[s].push(sent.publish.as_nanos() as u64);
        }
    }
    let elapsed = t0.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(200));
    send(0, ticks, true)?;
    send(1, ticks, true)?;
    std::thread::sleep(Duration::from_millis(300));
    let total: f64 = copies.iter().flatten().map(Duration::as_secs_f64).sum();
    println!("sent={ticks}");
    println!("seconds={elapsed}");
    println!("copy_total_s={total}");
    for (s, key) in ["rgb8", "depth16"].iter().enumerate() {
        copies[s].sort();
        publishes[s].sort_unstable();
        let median = copies[s]
            .get(copies[s].len() / 2)
            .map_or(f64::NAN, |d| d.as_secs_f64() * 1e6);
        println!("{key}.copy_median_us={median}");
        println!("{key}.publish_p50_us={}", percentile(&publishes[s], 0.50));
        println!("{key}.publish_p99_us={}", percentile(&publishes[s], 0.99));
    }
    std::io::stdout().flush()?;
    Ok(())
}

/// The wake-up floor: what is left of a transport when the frame is taken
/// away. A named pipe (FIFO: the kernel's pipe, found by path) per
/// subscriber; the source writes one fixed-size record per stream and tick
/// into each, the subscriber blocks in `read()`.
mod floor {
    use super::*;
    use std::ffi::CString;
    use std::fs::File;
    use std::io::{ErrorKind, Read};
    use std::os::unix::ffi::OsStrExt;
    use std::path::{Path, PathBuf};

    /// stream, seq, stamp_ns, end flag: four little-endian u64s. Under
    /// PIPE_BUF, so each write is atomic and each read gets a whole record.
    const RECORD: usize = 32;

    fn pipe_path(root: impl AsRef<Path>, sink: usize) -> PathBuf {
        root.as_ref().join(format!("floor-{sink}.fifo"))
    }

    /// The harness makes the FIFOs before any role starts.
    pub fn make_pipes(root: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(root).with_context(|| format!("creating {}", root.display()))?;
        for k in 0..SUBSCRIBERS {
            let path = pipe_path(root, k);
            let c = CString::new(path.as_os_str().as_bytes())?;
            if unsafe { libc::mkfifo(c.as_ptr(), 0o600) } != 0 {
                let e = std::io::Error::last_os_error();
                return Err(e).with_context(|| format!("mkfifo {}", path.display()));
            }
        }
        Ok(())
    }

    fn encode(stream: usize, seq: u64, stamp_ns: u64, end: bool) -> [u8; RECORD] {
        let mut r = [0u8; RECORD];
        for (i, v) in [stream as u64, seq, stamp_ns, end as u64]
            .iter()
            .enumerate()
        {
            r[i * 8..i * 8 + 8].copy_from_slice(&v.to_le_bytes());
        }
        r
    }

    fn decode(r: &[u8; RECORD]) -> [u64; 4] {
        let mut v = [0u64; 4];
        for (i, v) in v.iter_mut().enumerate() {
            *v = u64::from_le_bytes(r[i * 8..i * 8 + 8].try_into().unwrap());
        }
        v
    }

    pub fn source(root: &str, seconds: f64, fps: f64) -> anyhow::Result<()> {
        // Each open waits for its subscriber to open the other end, so once
        // both are open everyone is connected.
        let pipes = (0..SUBSCRIBERS)
            .map(|k| {
                let path = pipe_path(root, k);
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .with_context(|| format!("opening {}", path.display()))
            })
            .collect::<anyhow::Result<Vec<File>>>()?;
        paced(seconds, fps, |s, seq, end| {
            // As the transports do: stamp once, then wake every subscriber.
            let stamped = Instant::now();
            let record = encode(s, seq, now_ns(), end);
            for mut pipe in &pipes {
                pipe.write_all(&record)?;
            }
            Ok(Sent {
                copy: Duration::ZERO,
                publish: stamped.elapsed(),
            })
        })
    }

    pub fn sink(root: &str, id: usize, seconds: f64) -> anyhow::Result<()> {
        let path = pipe_path(root, id);
        // Ready before the open, which blocks until the source opens its
        // end; opening read-only (not read-write) means a source that dies
        // ends this read loop with EOF instead of leaving it blocked.
        println!("ready");
        std::io::stdout().flush()?;
        let mut pipe = File::open(&path).with_context(|| format!("opening {}", path.display()))?;
        let mut log = SinkLog::with_capacity((seconds * 31.0) as usize);
        let mut record = [0u8; RECORD];
        while !log.done() {
            match pipe.read_exact(&mut record) {
                Ok(()) => {}
                Err(e) if e.kind() == ErrorKind::UnexpectedEof => break,
                Err(e) => return Err(e).context("reading the floor pipe"),
            }
            let t = now_ns();
            let [stream, _seq, stamp_ns, end] = decode(&record);
            if stream >= STREAMS.len() as u64 {
                bail!("floor record for stream {stream}");
            }
            log.observe(stream as usize, stamp_ns, t, end != 0);
        }
        log.print();
        Ok(())
    }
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
            subscribers: SUBSCRIBERS,
            history: 0,
            consumers: SUBSCRIBERS,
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
            scene: None,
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
                clock: Default::default(),
                inputs: Default::default(),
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
        while outs.iter().any(|o| o.subscriber_count() < SUBSCRIBERS) {
            if t0.elapsed() > Duration::from_secs(10) {
                bail!("subscribers did not connect");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let data = frames();
        let cams = [CameraId::new("rgb")?, CameraId::new("depth")?];
        let fmt = [PixelFormat::Rgb8, PixelFormat::Depth16];
        paced(seconds, fps, |s, seq, end| {
            if end {
                let mut h = FrameHeader::end_of_stream(seq, now_ns(), cams[s]);
                h.flags = FLAG_END_OF_STREAM;
                outs[s].send_copy(h, &[])?;
                return Ok(Sent {
                    copy: Duration::ZERO,
                    publish: Duration::ZERO,
                });
            }
            let t = Instant::now();
            let mut stamped = t;
            outs[s].send_copy_then(&data[s], || {
                stamped = Instant::now();
                FrameHeader::new(seq, now_ns(), cams[s], W, H, fmt[s])
            })?;
            Ok(Sent {
                copy: stamped - t,
                publish: stamped.elapsed(),
            })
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
        let mut log = SinkLog::with_capacity((seconds * 31.0) as usize);
        let deadline = Instant::now() + Duration::from_secs_f64(seconds + 20.0);
        // Per stream, (stamp -> the wait returned, the wait returned -> the
        // frame in hand): where a frame's latency goes.
        let mut split: [Vec<(u64, u64)>; 2] = [Vec::new(), Vec::new()];
        while !log.done() && Instant::now() < deadline {
            match rt.wait(&listeners, Duration::from_millis(200))? {
                Wake::Stop => break,
                Wake::Timeout => {}
                // As the pipeline's nodes read: only the inputs that fired.
                Wake::Ready(fired) => {
                    let woke = now_ns();
                    for s in fired {
                        while let Some(sample) = ins[s].receive()? {
                            let t = now_ns();
                            let h = *sample.user_header();
                            if !h.is_end_of_stream() {
                                split[s].push((
                                    woke.saturating_sub(h.stamp_ns),
                                    t.saturating_sub(woke),
                                ));
                            }
                            // Touch the pixels as a consumer would (first and last byte).
                            let p = sample.payload();
                            std::hint::black_box((p.first(), p.last()));
                            log.observe(s, h.stamp_ns, t, h.is_end_of_stream());
                        }
                    }
                }
            }
        }
        for (stream, v) in split.iter().enumerate() {
            if v.is_empty() {
                continue;
            }
            let pct = |mut x: Vec<u64>, f: f64| {
                x.sort_unstable();
                x[((x.len() - 1) as f64 * f) as usize] as f64 / 1e3
            };
            let wake: Vec<u64> = v.iter().map(|x| x.0).collect();
            let take: Vec<u64> = v.iter().map(|x| x.1).collect();
            eprintln!(
                "iceoryx2 subscriber {id} {}: publish stamp -> wait returned p50 {:.1} / p99 {:.1} us; wait returned -> frame in hand p50 {:.1} / p99 {:.1} us",
                STREAMS[stream],
                pct(wake.clone(), 0.5),
                pct(wake, 0.99),
                pct(take.clone(), 0.5),
                pct(take, 0.99),
            );
        }
        log.print();
        Ok(())
    }
}

mod zen {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::{Arc, Condvar, Mutex};
    use zenoh::bytes::ZBytes;
    use zenoh::qos::CongestionControl;
    use zenoh::shm::{
        BlockOn, GarbageCollect, PosixShmProviderBackend, ShmProvider, ShmProviderBuilder, ZShmMut,
    };
    use zenoh::Wait;

    /// The source's own shared memory, sized for a few ticks of both
    /// streams in flight: a subscriber returns a buffer as soon as its
    /// callback is done with the sample.
    pub struct ShmPool(ShmProvider<PosixShmProviderBackend>);

    impl ShmPool {
        const TICKS_IN_FLIGHT: usize = 4;

        pub fn new(data: &[Vec<u8>; 2]) -> anyhow::Result<Self> {
            let tick: usize = data.iter().map(|d| d.len() + HEADER).sum();
            let backend = PosixShmProviderBackend::builder(tick * Self::TICKS_IN_FLIGHT)
                .wait()
                .map_err(|e| anyhow::anyhow!("zenoh shared-memory pool: {e}"))?;
            Ok(Self(ShmProviderBuilder::backend(backend).wait()))
        }

        /// A buffer of `len` bytes; when the pool is full, reclaims what
        /// the subscribers have returned and waits for more.
        pub fn alloc(&self, len: usize) -> anyhow::Result<ZShmMut> {
            self.0
                .alloc(len)
                .with_policy::<BlockOn<GarbageCollect>>()
                .wait()
                .map_err(|e| anyhow::anyhow!("zenoh shared-memory alloc of {len} bytes: {e}"))
        }
    }

    /// A message being filled: plain bytes, or a shared-memory buffer that
    /// zenoh sends as a reference.
    enum Message {
        Bytes(Vec<u8>),
        Shm(ZShmMut),
    }

    impl Message {
        fn bytes_mut(&mut self) -> &mut [u8] {
            match self {
                Message::Bytes(v) => v,
                Message::Shm(b) => b,
            }
        }

        fn into_payload(self) -> ZBytes {
            match self {
                Message::Bytes(v) => v.into(),
                Message::Shm(b) => b.into(),
            }
        }
    }

    /// Each subscriber listens on its own loopback port (`ports` is
    /// `P0,P1`); the source, started last, connects to all of them, so no
    /// one waits out a connect retry.
    ///
    /// Shared memory is either off (`shm` false: the frames cross the
    /// socket) or limited to buffers the source allocated itself: zenoh's
    /// implicit copy of large payloads into its own pool is off, so a frame
    /// that did not arrive as a reference shows in the subscriber's count.
    /// Its internals are set up when the session opens, not at the first
    /// frame.
    fn config(ports: &str, sink: Option<usize>, shm: bool) -> anyhow::Result<zenoh::Config> {
        let mut c = zenoh::Config::default();
        let e = |e: Box<dyn std::error::Error + Send + Sync>| anyhow::anyhow!("zenoh config: {e}");
        c.insert_json5("mode", "\"peer\"").map_err(e)?;
        c.insert_json5("transport/shared_memory/enabled", &shm.to_string())
            .map_err(e)?;
        c.insert_json5(
            "transport/shared_memory/transport_optimization/enabled",
            "false",
        )
        .map_err(e)?;
        if shm {
            c.insert_json5("transport/shared_memory/mode", "\"init\"")
                .map_err(e)?;
        }
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(e)?;
        c.insert_json5("scouting/gossip/enabled", "false")
            .map_err(e)?;
        let endpoint = |p: &str| format!("\"tcp/127.0.0.1:{p}\"");
        let ports: Vec<&str> = ports.split(',').collect();
        match sink {
            Some(i) => {
                let port = ports.get(i).context("no port for this subscriber")?;
                c.insert_json5("listen/endpoints", &format!("[{}]", endpoint(port)))
                    .map_err(e)?;
            }
            None => {
                let all: Vec<String> = ports.iter().map(|p| endpoint(p)).collect();
                c.insert_json5("listen/endpoints", "[]").map_err(e)?;
                c.insert_json5("connect/endpoints", &format!("[{}]", all.join(",")))
                    .map_err(e)?;
            }
        }
        Ok(c)
    }

    const KEYS: [&str; 2] = ["rigcal/bench/rgb", "rigcal/bench/depth"];
    /// seq (8 bytes), stamp (8), end-of-stream flag (1), then the pixels.
    const HEADER: usize = 17;

    pub fn source(ports: &str, seconds: f64, fps: f64, shm: bool) -> anyhow::Result<()> {
        let session = zenoh::open(config(ports, None, shm)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh open: {e}"))?;
        let t0 = Instant::now();
        while session.info().peers_zid().wait().count() < SUBSCRIBERS {
            if t0.elapsed() > Duration::from_secs(10) {
                bail!("zenoh subscribers did not connect");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut pubs = Vec::new();
        for key in KEYS {
            pubs.push(
                session
                    .declare_publisher(key)
                    // Stall rather than drop when the queue is full; no
                    // batching delay.
                    .congestion_control(CongestionControl::Block)
                    .express(true)
                    .wait()
                    .map_err(|e| anyhow::anyhow!("{e}"))?,
            );
        }
        // Connected; give the subscribers' declarations a moment to arrive.
        std::thread::sleep(Duration::from_millis(500));
        let data = frames();
        let pool = shm.then(|| ShmPool::new(&data)).transpose()?;
        paced(seconds, fps, |s, seq, end| {
            let t = Instant::now();
            let body: &[u8] = if end { &[] } else { &data[s] };
            let len = body.len() + HEADER;
            let mut message = match &pool {
                Some(pool) => {
                    let mut b = pool.alloc(len)?;
                    b[HEADER..].copy_from_slice(body);
                    Message::Shm(b)
                }
                // A fresh, uninitialised Vec, as the plain run always had
                // (a zeroed one could cost a memset the copy does not).
                None => {
                    let mut v = Vec::with_capacity(len);
                    v.extend_from_slice(&[0; HEADER]);
                    v.extend_from_slice(body);
                    Message::Bytes(v)
                }
            };
            let buf = message.bytes_mut();
            buf[..8].copy_from_slice(&seq.to_le_bytes());
            buf[16] = end as u8;
            let stamped = Instant::now();
            buf[8..16].copy_from_slice(&now_ns().to_le_bytes());
            pubs[s]
                .put(message.into_payload())
                .wait()
                .map_err(|e| anyhow::anyhow!("zenoh put: {e}"))?;
            Ok(Sent {
                copy: if end { Duration::ZERO } else { stamped - t },
                publish: stamped.elapsed(),
            })
        })?;
        drop(pubs);
        session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }

    pub fn sink(ports: &str, id: usize, seconds: f64, shm: bool) -> anyhow::Result<()> {
        let session = zenoh::open(config(ports, Some(id), shm)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh open: {e}"))?;
        let state = Arc::new((
            Mutex::new(SinkLog::with_capacity((seconds * 31.0) as usize)),
            Condvar::new(),
        ));
        let shm_frames = Arc::new(AtomicU64::new(0));
        let mut subs = Vec::new();
        for (s, key) in KEYS.iter().enumerate() {
            let st = state.clone();
            let shm_frames = shm_frames.clone();
            subs.push(
                session
                    .declare_subscriber(*key)
                    .callback(move |sample| {
                        let t = now_ns();
                        let bytes = sample.payload().to_bytes();
                        if bytes.len() < HEADER {
                            return;
                        }
                        let stamp = u64::from_le_bytes(bytes[8..16].try_into().unwrap());
                        let end = bytes[16] != 0;
                        std::hint::black_box((bytes.first(), bytes.last()));
                        if !end && sample.payload().as_shm().is_some() {
                            shm_frames.fetch_add(1, Ordering::Relaxed);
                        }
                        let (log, done) = &*st;
                        let mut log = log.lock().unwrap();
                        log.observe(s, stamp, t, end);
                        if log.done() {
                            done.notify_all();
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("{e}"))?,
            );
        }
        println!("ready");
        std::io::stdout().flush()?;
        let (log, done) = &*state;
        let timeout = Duration::from_secs_f64(seconds + 20.0);
        let guard = done
            .wait_timeout_while(log.lock().unwrap(), timeout, |l| !l.done())
            .unwrap()
            .0;
        drop(guard);
        drop(subs);
        let log = std::mem::take(&mut *log.lock().unwrap());
        log.print();
        if shm {
            println!("shm_samples={}", shm_frames.load(Ordering::Relaxed));
        }
        let _ = session.close().wait();
        Ok(())
    }
}

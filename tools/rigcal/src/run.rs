//! `rigcal run [PIPELINE] [--recording PATH] [--out DIR]`: the foreground
//! launcher of a pipeline.
//!
//! It validates the pipeline (the same function as `rigcal check`), checks
//! that every node's executable and the recording exist before anything
//! starts, takes the run's lock, removes what a killed earlier run left in
//! its iceoryx2 isolation (and says what), spawns one process per node in
//! dependency order with its resolved section (`--config NODE.json`), waits
//! for each to report ready, prefixes every log line with the node's id,
//! shows a status line per node and a progress bar over the recording,
//! restarts crashed nodes per their policy with backoff, forwards Ctrl-C
//! (SIGTERM, a grace period, then SIGKILL), makes its children die with it
//! (PR_SET_PDEATHSIG) and exits non-zero when a required node failed.
//!
//! Key design decision: the run is over when every node that finishes on its
//! own (replay: recording sent; publisher: every camera's result written)
//! has exited successfully; the long-running stages (detector, solver,
//! recorder) are then stopped gracefully. Nodes talk to the launcher only
//! through a line protocol on stdout (`@rigcal ready|status|progress`), so a
//! node needs no extra IPC to be supervised.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use crossbeam_channel::{Receiver, Sender};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rigcal_pipeline::{
    Iceoryx2Isolation, NodeKind, NodeParams, Pipeline, RestartPolicy, RunContext,
};

#[derive(clap::Args)]
pub struct RunArgs {
    /// The pipeline file. Default: `pipeline.toml`, or with `--recording
    /// DIR` of a session folder, the folder's own `DIR/pipeline.toml`.
    pub pipeline: Option<PathBuf>,
    /// Replay this recording (an .mcap file, a session folder holding
    /// `session.mcap`, or a folder of images) instead of the one the
    /// pipeline names.
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// Write results here instead of the pipeline's `runtime.out_dir`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Internal: run one node of a pipeline in this process (the launcher
    /// starts nodes this way when `exec` is not set in pipeline.toml).
    #[arg(long, hide = true, requires = "config")]
    pub node: Option<String>,
    /// Internal: the node's resolved config (with `--node`).
    #[arg(long, hide = true)]
    pub config: Option<PathBuf>,
}

/// `rigcal run --node KIND --config NODE.json`: one node, in this process.
/// The node libraries are linked into `rigcal`, so `cargo run -p rigcal --
/// run` works without building the standalone node binaries.
fn run_node(kind: &str, config: &Path) -> anyhow::Result<ExitCode> {
    // Name the process like the standalone binary (ps, top, the tests).
    if let Ok(name) = std::ffi::CString::new(format!("rigcal-{kind}")) {
        unsafe { libc::prctl(libc::PR_SET_NAME, name.as_ptr() as libc::c_ulong, 0, 0, 0) };
    }
    let bin = format!("rigcal-{kind}");
    Ok(match kind {
        "replay" => rigcal_runtime::node_main_with_config(&bin, config, rigcal_replay::run),
        "detector" => rigcal_runtime::node_main_with_config(&bin, config, rigcal_detector::run),
        "solver" => rigcal_runtime::node_main_with_config(&bin, config, rigcal_solver::run),
        "publisher" => rigcal_runtime::node_main_with_config(&bin, config, rigcal_publisher::run),
        "recorder" => rigcal_runtime::node_main_with_config(&bin, config, rigcal_recorder::run),
        other => anyhow::bail!("unknown node kind {other:?}"),
    })
}

/// What a child's output thread reports.
enum Event {
    Line { node: usize, text: String },
}

#[derive(Debug, Clone, PartialEq)]
enum State {
    Starting,
    Running,
    Done,
    Failed(String),
    WaitingRestart(Instant),
    Stopped,
}

struct Supervised {
    id: String,
    kind: NodeKind,
    exe: NodeExe,
    config_path: PathBuf,
    restart: RestartPolicy,
    max_restarts: u32,
    required: bool,
    /// Placement for the node's process (`RIGCAL_CPUS`, `RIGCAL_RT_PRIORITY`).
    scheduling: Vec<(&'static str, String)>,
    child: Option<Child>,
    state: State,
    restarts: u32,
    started_at: Instant,
    status: String,
    bar: ProgressBar,
}

impl Supervised {
    /// Nodes that end by themselves when their work is done.
    fn finishes_on_its_own(&self) -> bool {
        matches!(self.kind, NodeKind::Replay | NodeKind::Publisher)
    }
}

pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    if let (Some(kind), Some(config)) = (&args.node, &args.config) {
        return run_node(kind, config);
    }
    let Some(pipeline) = load_pipeline(&args)? else {
        return Ok(ExitCode::FAILURE);
    };
    let out_dir = match &args.out {
        Some(o) => o.clone(),
        None => pipeline.resolve_path(&pipeline.runtime.out_dir),
    };
    let out_dir = std::path::absolute(&out_dir).unwrap_or(out_dir);

    // Everything that can be checked before a process starts is checked now.
    let exes = resolve_executables(&pipeline)?;
    check_recordings(&pipeline)?;

    let iso = isolation(&pipeline);
    std::fs::create_dir_all(&iso.root)
        .with_context(|| format!("creating the iceoryx2 root {}", iso.root.display()))?;
    let _lock = RunLock::acquire(&iso)?;
    remove_stale_resources(&iso);

    let run_dir = out_dir.join(".run");
    if run_dir.exists() {
        std::fs::remove_dir_all(&run_dir)
            .with_context(|| format!("clearing {}", run_dir.display()))?;
    }
    std::fs::create_dir_all(run_dir.join("nodes"))
        .with_context(|| format!("creating {}", run_dir.display()))?;
    let run = RunContext {
        run_id: format!(
            "{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis())
                .unwrap_or(0)
        ),
        out_dir: out_dir.clone(),
        run_dir: run_dir.clone(),
        iceoryx2: iso.clone(),
    };

    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;

    let mut sup = Supervisor::new(&pipeline, &run, &exes)?;
    let runtime = &pipeline.runtime;
    let mut outcome = sup.start_all(Duration::from_millis(runtime.ready_timeout_ms), &stop);
    if outcome == Outcome::Running {
        outcome = sup.supervise(Duration::from_millis(runtime.restart_backoff_ms), &stop);
    }
    sup.stop_all(Duration::from_millis(runtime.grace_ms));
    sup.finish();

    rigcal_runtime::remove_run_resources(&iso);
    if outcome == Outcome::Completed {
        let _ = std::fs::remove_dir_all(&run_dir);
    }
    sup.report();
    Ok(match outcome {
        Outcome::Failed(f) => {
            eprintln!("rigcal run: failed: {f}");
            ExitCode::FAILURE
        }
        Outcome::Interrupted => ExitCode::from(130),
        Outcome::Running | Outcome::Completed => {
            eprintln!("rigcal run: done; results in {}", out_dir.display());
            ExitCode::SUCCESS
        }
    })
}

/// The pipeline to run: `PIPELINE`, a session folder's own, or the default,
/// with `--recording` in place of its source. `None` when it does not
/// parse (the error is printed).
fn load_pipeline(args: &RunArgs) -> anyhow::Result<Option<Pipeline>> {
    let loaded = match (&args.pipeline, &args.recording) {
        (Some(p), _) => rigcal_pipeline::load(p),
        (None, Some(rec)) => match recorded_pipeline(rec) {
            Some((text, path)) => {
                eprintln!("rigcal run: the session's pipeline {}", path.display());
                rigcal_pipeline::parse(&text, &path)
            }
            None => rigcal_pipeline::load(Path::new(DEFAULT_PIPELINE)),
        },
        (None, None) => rigcal_pipeline::load(Path::new(DEFAULT_PIPELINE)),
    };
    let mut pipeline = match loaded {
        Ok(p) => p,
        Err(e) => {
            eprintln!("rigcal run: {e}");
            return Ok(None);
        }
    };
    if let Some(rec) = &args.recording {
        let rec = std::path::absolute(rec).unwrap_or_else(|_| rec.clone());
        pipeline
            .override_recording(&rec)
            .map_err(anyhow::Error::msg)?;
    }
    Ok(Some(pipeline))
}

/// A killed earlier run leaves shared memory and node files behind:
/// removes them and says what.
fn remove_stale_resources(iso: &Iceoryx2Isolation) {
    let dead = rigcal_runtime::cleanup_dead_nodes(iso).unwrap_or_else(|e| {
        eprintln!("rigcal run: warning: {e}");
        Vec::new()
    });
    let removed = rigcal_runtime::remove_run_resources(iso);
    if dead.is_empty() && removed.is_empty() {
        return;
    }
    eprintln!(
        "rigcal run: removed stale iceoryx2 resources of an earlier run (prefix {:?}, root {}): {} dead node(s) [{}], {} leftover file(s)",
        iso.prefix,
        iso.root.display(),
        dead.len(),
        dead.join(", "),
        removed.len()
    );
    for p in &removed {
        eprintln!("rigcal run:   removed {}", p.display());
    }
}

/// How a run ends.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    /// Still going (between the phases).
    Running,
    /// Every node that finishes on its own has.
    Completed,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// A required node failed, or could not start.
    Failed(String),
}

/// The launcher's view of the run: the node processes, their log lines
/// (one reader thread per stream, over a channel) and the terminal display.
struct Supervisor {
    nodes: Vec<Supervised>,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    multi: MultiProgress,
    progress: ProgressBar,
}

impl Supervisor {
    /// Writes every active node's resolved config into the run directory
    /// and prepares its status line; starts nothing.
    fn new(
        pipeline: &Pipeline,
        run: &RunContext,
        exes: &BTreeMap<String, NodeExe>,
    ) -> anyhow::Result<Self> {
        let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(4));
        let progress = multi.add(ProgressBar::new(0));
        progress.set_style(
            ProgressStyle::with_template("recording [{bar:30}] {pos}/{len} messages {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let (tx, rx) = crossbeam_channel::bounded::<Event>(1024);
        let mut nodes = Vec::new();
        for node in pipeline.active_nodes() {
            let resolved = pipeline
                .resolve_node(&node.id, run)
                .with_context(|| format!("resolving node `{}`", node.id))?;
            let config_path = run.run_dir.join("nodes").join(format!("{}.json", node.id));
            std::fs::write(&config_path, resolved.to_json())
                .with_context(|| format!("writing {}", config_path.display()))?;
            let bar = multi.add(ProgressBar::new_spinner());
            bar.set_style(
                ProgressStyle::with_template("  {prefix:>10} {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            bar.set_prefix(node.id.clone());
            nodes.push(Supervised {
                id: node.id.clone(),
                kind: node.kind,
                exe: exes[&node.id].clone(),
                config_path,
                restart: node.restart,
                max_restarts: node.max_restarts,
                required: node.required,
                scheduling: scheduling_env(node),
                child: None,
                state: State::Starting,
                restarts: 0,
                started_at: Instant::now(),
                status: String::new(),
                bar,
            });
        }
        Ok(Self {
            nodes,
            tx,
            rx,
            multi,
            progress,
        })
    }

    fn log(&self, text: String) {
        if self.multi.is_hidden() {
            eprintln!("{text}");
        } else {
            let _ = self.multi.println(text);
        }
    }

    /// Handles the log lines that arrive within `wait` (and any queued).
    fn pump(&mut self, wait: Duration) {
        if let Ok(ev) = self.rx.recv_timeout(wait) {
            self.handle(ev);
            while let Ok(ev) = self.rx.try_recv() {
                self.handle(ev);
            }
        }
    }

    fn handle(&mut self, ev: Event) {
        let Event::Line { node, text } = ev;
        let n = &mut self.nodes[node];
        let Some(body) = text.strip_prefix("@rigcal ") else {
            let line = format!("[{}] {text}", n.id);
            self.log(line);
            return;
        };
        let mut words = body.splitn(2, ' ');
        match (words.next(), words.next()) {
            (Some("ready"), _) => {
                if n.state == State::Starting {
                    n.state = State::Running;
                }
                n.bar.set_message("ready");
            }
            (Some("status"), Some(s)) => {
                n.status = s.to_string();
                n.bar.set_message(s.to_string());
            }
            (Some("progress"), Some(s)) => {
                let mut it = s.split(' ').filter_map(|v| v.parse::<u64>().ok());
                if let (Some(done), Some(total)) = (it.next(), it.next()) {
                    // 0: a recording whose length is not known up front.
                    self.progress
                        .set_length(if total == 0 { done } else { total });
                    self.progress.set_position(done);
                }
            }
            _ => {
                let line = format!("[{}] {text}", n.id);
                self.log(line);
            }
        }
    }

    /// Starts the nodes in dependency order, each one ready before the
    /// next.
    fn start_all(&mut self, ready_timeout: Duration, stop: &AtomicBool) -> Outcome {
        for i in 0..self.nodes.len() {
            if let Err(e) = spawn(&mut self.nodes[i], i, &self.tx) {
                return Outcome::Failed(e.to_string());
            }
            let t0 = Instant::now();
            while self.nodes[i].state == State::Starting {
                self.pump(Duration::from_millis(20));
                let n = &mut self.nodes[i];
                if let Some(status) = n.child.as_mut().and_then(|c| c.try_wait().ok().flatten()) {
                    return Outcome::Failed(format!(
                        "node `{}` exited before it was ready ({})",
                        n.id,
                        describe(status)
                    ));
                }
                if stop.load(Ordering::Relaxed) {
                    self.log("rigcal run: interrupted while starting: stopping the nodes".into());
                    return Outcome::Interrupted;
                }
                if t0.elapsed() > ready_timeout {
                    return Outcome::Failed(format!(
                        "node `{}` did not report ready within {} ms",
                        n.id,
                        ready_timeout.as_millis()
                    ));
                }
            }
        }
        Outcome::Running
    }

    /// Watches the nodes until the run completes, a required node fails or
    /// a stop signal arrives; restarts crashed nodes per their policy.
    fn supervise(&mut self, backoff: Duration, stop: &AtomicBool) -> Outcome {
        loop {
            self.pump(Duration::from_millis(25));
            if stop.load(Ordering::Relaxed) {
                self.log("rigcal run: interrupted: stopping the nodes".into());
                return Outcome::Interrupted;
            }
            for i in 0..self.nodes.len() {
                if let Some(failure) = self.step(i, backoff) {
                    return Outcome::Failed(failure);
                }
            }
            let mut finite = self
                .nodes
                .iter()
                .filter(|n| n.finishes_on_its_own())
                .peekable();
            if finite.peek().is_some()
                && finite.all(|n| matches!(n.state, State::Done | State::Failed(_)))
            {
                return Outcome::Completed;
            }
        }
    }

    /// One look at node `i`: restarts it when its backoff is over, or
    /// handles its exit. Returns the run's failure, if this is one.
    fn step(&mut self, i: usize, backoff: Duration) -> Option<String> {
        if let State::WaitingRestart(at) = self.nodes[i].state {
            if Instant::now() >= at {
                let n = &self.nodes[i];
                self.log(format!(
                    "rigcal run: restarting node `{}` ({} of at most {})",
                    n.id, n.restarts, n.max_restarts
                ));
                if let Err(e) = spawn(&mut self.nodes[i], i, &self.tx) {
                    return Some(e.to_string());
                }
            }
            return None;
        }
        let n = &mut self.nodes[i];
        let status = n.child.as_mut().and_then(|c| c.try_wait().ok().flatten())?;
        n.child = None;
        let ok = status.success();
        // A node that says its work is over is not restarted: a rerun
        // cannot change the outcome.
        let finished = status.code() == Some(i32::from(rigcal_runtime::EXIT_FINISHED_INCOMPLETE));
        let restart = !finished
            && match n.restart {
                RestartPolicy::Never => false,
                RestartPolicy::OnFailure => !ok,
                RestartPolicy::Always => !(ok && n.finishes_on_its_own()),
            };
        if ok && !restart {
            n.state = State::Done;
            n.bar.finish_with_message(format!("done ({})", n.status));
            return None;
        }
        if restart && n.restarts < n.max_restarts {
            n.restarts += 1;
            let delay = backoff
                .saturating_mul(1 << (n.restarts - 1).min(5))
                .min(Duration::from_secs(2));
            n.state = State::WaitingRestart(Instant::now() + delay);
            n.bar
                .set_message(format!("crashed ({}), restarting", describe(status)));
            let line = format!(
                "rigcal run: node `{}` {} after {:.1} s; restart in {} ms",
                n.id,
                describe(status),
                n.started_at.elapsed().as_secs_f64(),
                delay.as_millis()
            );
            self.log(line);
            return None;
        }
        let why = format!(
            "node `{}` {}{}",
            n.id,
            describe(status),
            if restart {
                format!(" (gave up after {} restarts)", n.restarts)
            } else {
                String::new()
            }
        );
        n.bar
            .finish_with_message(format!("failed: {}", describe(status)));
        n.state = State::Failed(why.clone());
        if n.required {
            return Some(why);
        }
        self.log(format!("rigcal run: {why} (not required: the run goes on)"));
        None
    }

    /// Stops what still runs: SIGTERM, `grace`, then SIGKILL.
    fn stop_all(&mut self, grace: Duration) {
        for n in self.nodes.iter_mut() {
            if let Some(c) = &n.child {
                unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            }
            if matches!(n.state, State::WaitingRestart(_)) {
                n.state = State::Stopped;
            }
        }
        let t0 = Instant::now();
        loop {
            self.pump(Duration::from_millis(20));
            let mut alive = false;
            for n in self.nodes.iter_mut() {
                let Some(c) = n.child.as_mut() else { continue };
                match c.try_wait() {
                    Ok(Some(status)) => {
                        n.child = None;
                        if n.state != State::Done && !matches!(n.state, State::Failed(_)) {
                            n.state = State::Stopped;
                            n.bar
                                .finish_with_message(format!("stopped ({})", describe(status)));
                        }
                    }
                    _ => alive = true,
                }
            }
            if !alive {
                return;
            }
            if t0.elapsed() > grace {
                break;
            }
        }
        for i in 0..self.nodes.len() {
            let Some(mut c) = self.nodes[i].child.take() else {
                continue;
            };
            self.log(format!(
                "rigcal run: node `{}` did not stop within {} ms: killing it",
                self.nodes[i].id,
                grace.as_millis()
            ));
            let _ = c.kill();
            let _ = c.wait();
            self.nodes[i].state = State::Stopped;
        }
    }

    /// Shows the last log lines of the stopped nodes and clears the display.
    fn finish(&mut self) {
        // The reader threads end with their processes; once they have (and
        // this sender is gone) the channel holds what they read last.
        let (unused, _) = crossbeam_channel::bounded(0);
        drop(std::mem::replace(&mut self.tx, unused));
        while let Ok(ev) = self.rx.recv_timeout(Duration::from_millis(200)) {
            self.handle(ev);
        }
        self.progress.finish_and_clear();
        let _ = self.multi.clear();
    }

    /// One line per node: how it ended, its restarts, its last status.
    fn report(&self) {
        for n in &self.nodes {
            let restarts = if n.restarts > 0 {
                format!(", {} restart(s)", n.restarts)
            } else {
                String::new()
            };
            let state = match &n.state {
                State::Done => "done".to_string(),
                State::Stopped => "stopped".to_string(),
                State::Failed(why) => format!("FAILED: {why}"),
                other => format!("{other:?}"),
            };
            eprintln!(
                "rigcal run: {:>10}: {state}{restarts}; last status: {}",
                n.id, n.status
            );
        }
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => "exited cleanly".into(),
        (Some(c), _) if c == i32::from(rigcal_runtime::EXIT_FINISHED_INCOMPLETE) => {
            format!("finished without all its results (exit {c}; its log says which)")
        }
        (Some(c), _) => format!("exited with code {c}"),
        (_, Some(s)) => format!("was killed by signal {s}"),
        _ => "ended".into(),
    }
}

/// The environment that places a node's process where `pipeline.toml`
/// says (applied by `rigcal_runtime::Runtime::open`).
fn scheduling_env(node: &rigcal_pipeline::Node) -> Vec<(&'static str, String)> {
    let mut env = Vec::new();
    if let Some(cpus) = &node.cpus {
        let list: Vec<String> = cpus.iter().map(u32::to_string).collect();
        env.push((rigcal_runtime::CPUS_VAR, list.join(",")));
    }
    if let Some(p) = node.rt_priority {
        env.push((rigcal_runtime::RT_PRIORITY_VAR, p.to_string()));
    }
    env
}

fn spawn(n: &mut Supervised, index: usize, tx: &Sender<Event>) -> anyhow::Result<()> {
    let mut cmd = match &n.exe {
        NodeExe::File(path) => Command::new(path),
        NodeExe::BuiltIn(kind) => {
            let mut c =
                Command::new(std::env::current_exe().context("locating the rigcal binary")?);
            c.args(["run", "--node", kind]);
            c
        }
    };
    cmd.envs(n.scheduling.iter().map(|(k, v)| (k, v)));
    cmd.arg("--config")
        .arg(&n.config_path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // Die with the launcher, whatever kills it.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            // Own process group: Ctrl-C reaches the launcher, which forwards
            // it with a grace period, instead of hitting every node at once.
            libc::setpgid(0, 0);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("node `{}`: cannot start {:?}", n.id, n.exe))?;
    let stdout = child
        .stdout
        .take()
        .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>);
    let stderr = child
        .stderr
        .take()
        .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>);
    for stream in [stdout, stderr].into_iter().flatten() {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines() {
                let Ok(text) = line else { break };
                if tx.send(Event::Line { node: index, text }).is_err() {
                    break;
                }
            }
        });
    }
    n.child = Some(child);
    n.state = State::Starting;
    n.started_at = Instant::now();
    n.bar.set_message("starting");
    Ok(())
}

/// Finds each active node's executable: a path (relative to the pipeline
/// file) when `exec` has a slash, else beside the `rigcal` binary, else on
/// `PATH`.
/// How a node is started.
#[derive(Debug, Clone)]
enum NodeExe {
    /// `rigcal run --node KIND`: the node library linked into `rigcal`.
    BuiltIn(String),
    /// A separate executable named by `exec`.
    File(PathBuf),
}

fn resolve_executables(p: &Pipeline) -> anyhow::Result<BTreeMap<String, NodeExe>> {
    let here = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf));
    let path_dirs: Vec<PathBuf> = std::env::var_os("PATH")
        .map(|v| std::env::split_paths(&v).collect())
        .unwrap_or_default();
    let mut out = BTreeMap::new();
    let mut missing = Vec::new();
    for n in p.active_nodes() {
        if !n.exec_from_file {
            // Built in: this very binary runs the node (`run --node KIND`).
            out.insert(n.id.clone(), NodeExe::BuiltIn(n.kind.name().to_string()));
            continue;
        }
        let candidates: Vec<PathBuf> = if n.exec.contains('/') {
            vec![p.resolve_path(Path::new(&n.exec))]
        } else {
            here.iter()
                .chain(&path_dirs)
                .map(|d| d.join(&n.exec))
                .collect()
        };
        match candidates.into_iter().find(|c| is_executable(c)) {
            Some(c) => {
                out.insert(n.id.clone(), NodeExe::File(c));
            }
            None => missing.push(format!(
                "{}:{}: node `{}`: executable `{}` not found ({})",
                p.path.display(),
                n.line,
                n.id,
                n.exec,
                if n.exec.contains('/') { "no such file".to_string() } else { "looked beside rigcal and on PATH; build it with `cargo build --release --workspace`".to_string() }
            )),
        }
    }
    if !missing.is_empty() {
        bail!("{}", missing.join("\n"));
    }
    Ok(out)
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

const DEFAULT_PIPELINE: &str = "pipeline.toml";

/// The pipeline of a session folder (`DIR/pipeline.toml` beside
/// `DIR/session.mcap`, as `rigcal synth session` writes them), which
/// replays that session. A bare recording gets the default pipeline.
fn recorded_pipeline(recording: &Path) -> Option<(String, PathBuf)> {
    rigcal_recording::session_recording(recording)?;
    let path = recording.join(crate::synth::SESSION_PIPELINE);
    std::fs::read_to_string(&path).ok().map(|t| (t, path))
}

/// Fails early, naming the file, when a replay source is missing, not a
/// recording, of the wrong schema (as far as a finished recording's summary
/// says), empty, or matches no images. Recordings are not read here: a
/// damaged one replays up to the damage and the replay node says where.
fn check_recordings(p: &Pipeline) -> anyhow::Result<()> {
    for n in p.active_nodes() {
        let NodeParams::Replay(params) = &n.params else {
            continue;
        };
        let mut params = params.clone();
        params.source = p.resolve_path(&params.source);
        let cameras: Vec<String> = p.cameras.iter().map(|c| c.id.clone()).collect();
        match rigcal_replay::plan(&params, &cameras) {
            Ok(plan) => {
                if plan.is_empty() {
                    bail!(
                        "node `{}`: recording {} holds nothing to replay",
                        n.id,
                        params.source.display()
                    );
                }
            }
            Err(e) => bail!("node `{}` (params.source): {e}", n.id),
        }
    }
    Ok(())
}

fn isolation(p: &Pipeline) -> Iceoryx2Isolation {
    let prefix =
        std::env::var("RIGCAL_IOX2_PREFIX").unwrap_or_else(|_| p.runtime.iceoryx2_prefix.clone());
    let root = std::env::var_os("RIGCAL_IOX2_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| p.resolve_path(&p.runtime.iceoryx2_root));
    let root = std::path::absolute(&root).unwrap_or(root);
    Iceoryx2Isolation { prefix, root }
}

/// One launcher per isolation at a time: an flock on `<root>.lock`, released
/// by the kernel when the launcher dies, however it dies.
// The file is held only for its lock; dropping it unlocks.
struct RunLock(#[allow(dead_code)] std::fs::File);

impl RunLock {
    fn acquire(iso: &Iceoryx2Isolation) -> anyhow::Result<Self> {
        use std::os::fd::AsRawFd;
        let path = iso.root.with_extension("lock");
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("opening the run lock {}", path.display()))?;
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            bail!(
                "another `rigcal run` is using the iceoryx2 prefix {:?} under {} (lock {}); stop it, or give this run its own with RIGCAL_IOX2_PREFIX / RIGCAL_IOX2_ROOT",
                iso.prefix,
                iso.root.display(),
                path.display()
            );
        }
        Ok(Self(file))
    }
}

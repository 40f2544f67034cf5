//! The launcher's supervision of a running pipeline: the node processes,
//! their log lines and protocol lines (one reader thread per stream, over a
//! bounded channel), the terminal display, restarts per policy, and the
//! graceful stop.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use crossbeam_channel::{Receiver, Sender};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rigcal_pipeline::{Lifecycle, NodeKind, Pipeline, RestartPolicy, RunContext};
use rigcal_runtime::StatusLine;

use super::preflight::NodeExe;
use super::restart::{decide, Decision, Exit};
use super::spawn::spawn;

/// What a child's output thread reports.
pub(super) enum Event {
    Line { node: usize, text: String },
}

#[derive(Debug, Clone, PartialEq)]
pub(super) enum State {
    Starting,
    Running,
    Done,
    Failed(String),
    WaitingRestart(Instant),
    Stopped,
}

pub(super) struct Supervised {
    pub(super) id: String,
    pub(super) kind: NodeKind,
    pub(super) exe: NodeExe,
    pub(super) config_path: PathBuf,
    pub(super) restart: RestartPolicy,
    pub(super) max_restarts: u32,
    pub(super) required: bool,
    /// The nodes that reach this one's server outside the ports (the lift
    /// bridge and the simulated camera of a simulated rig), by index: on
    /// stop this node is signalled only once they are gone.
    pub(super) clients: Vec<usize>,
    /// Placement for the node's process (`RIGCAL_CPUS`, `RIGCAL_RT_PRIORITY`).
    pub(super) scheduling: Vec<(&'static str, String)>,
    pub(super) child: Option<Child>,
    pub(super) state: State,
    pub(super) restarts: u32,
    pub(super) started_at: Instant,
    pub(super) status: String,
    pub(super) bar: ProgressBar,
}

impl Supervised {
    /// Nodes that end by themselves when their work is done.
    pub(super) fn finishes_on_its_own(&self) -> bool {
        self.kind.lifecycle() == Lifecycle::FinishesOnItsOwn
    }
}

/// How a run ends.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Outcome {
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
pub(super) struct Supervisor {
    nodes: Vec<Supervised>,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    multi: MultiProgress,
    progress: ProgressBar,
    /// Named bars of the nodes (`node/name`), made on first use.
    bars: BTreeMap<String, ProgressBar>,
}

impl Supervisor {
    /// Writes every active node's resolved config into the run directory
    /// and prepares its status line; starts nothing.
    pub(super) fn new(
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
                clients: Vec::new(),
                scheduling: scheduling_env(node),
                child: None,
                state: State::Starting,
                restarts: 0,
                started_at: Instant::now(),
                status: String::new(),
                bar,
            });
        }
        let active: Vec<&rigcal_pipeline::Node> = pipeline.active_nodes().collect();
        for (i, server) in active.iter().enumerate() {
            nodes[i].clients = active
                .iter()
                .enumerate()
                .filter(|(_, c)| c.services.contains(&server.id))
                .map(|(j, _)| j)
                .collect();
        }
        Ok(Self {
            nodes,
            tx,
            rx,
            multi,
            progress,
            bars: BTreeMap::new(),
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
        match StatusLine::parse(&text) {
            Some(StatusLine::Ready) => {
                if n.state == State::Starting {
                    n.state = State::Running;
                }
                n.bar.set_message("ready");
            }
            Some(StatusLine::Status(s)) => {
                n.bar.set_message(s.clone());
                n.status = s;
            }
            Some(StatusLine::Bar { name, done, total }) => {
                let key = format!("{}/{name}", n.id);
                let multi = &self.multi;
                let bar = self.bars.entry(key).or_insert_with(|| {
                    let b = multi.add(ProgressBar::new(total));
                    b.set_style(
                        ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len}")
                            .unwrap_or_else(|_| ProgressStyle::default_bar()),
                    );
                    b.set_prefix(name.clone());
                    b
                });
                bar.set_length(total);
                bar.set_position(done);
            }
            Some(StatusLine::Progress { done, total }) => {
                // 0: a recording whose length is not known up front.
                self.progress
                    .set_length(if total == 0 { done } else { total });
                self.progress.set_position(done);
            }
            None => {
                let line = format!("[{}] {text}", n.id);
                self.log(line);
            }
        }
    }

    /// Starts the nodes in dependency order, each one ready before the
    /// next.
    pub(super) fn start_all(&mut self, ready_timeout: Duration, stop: &AtomicBool) -> Outcome {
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
    pub(super) fn supervise(&mut self, backoff: Duration, stop: &AtomicBool) -> Outcome {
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
        let exit = Exit {
            success: status.success(),
            finished_incomplete: status.code()
                == Some(i32::from(rigcal_runtime::EXIT_FINISHED_INCOMPLETE)),
        };
        let decision = decide(
            n.restart,
            n.kind.lifecycle(),
            exit,
            n.restarts,
            n.max_restarts,
            backoff,
        );
        let gave_up = match decision {
            Decision::Done => {
                n.state = State::Done;
                n.bar.finish_with_message(format!("done ({})", n.status));
                return None;
            }
            Decision::Restart { attempt, delay } => {
                n.restarts = attempt;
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
            Decision::Fail { gave_up } => gave_up,
        };
        let why = format!(
            "node `{}` {}{}",
            n.id,
            describe(status),
            if gave_up {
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

    /// Stops what still runs: SIGTERM, `grace`, then SIGKILL, clients
    /// before their servers. A node serving others outside the ports (a
    /// simulated rig) is signalled once its clients have exited or were
    /// killed, so the lift bridge's last `POST /stop` still finds the rig;
    /// every node gets its own `grace` from its signal.
    pub(super) fn stop_all(&mut self, grace: Duration) {
        for n in self.nodes.iter_mut() {
            if matches!(n.state, State::WaitingRestart(_)) {
                n.state = State::Stopped;
            }
        }
        let mut signalled: Vec<Option<Instant>> = vec![None; self.nodes.len()];
        loop {
            for i in 0..self.nodes.len() {
                let clients_gone = self.nodes[i]
                    .clients
                    .iter()
                    .all(|&c| self.nodes[c].child.is_none());
                if signalled[i].is_none() && clients_gone {
                    if let Some(c) = &self.nodes[i].child {
                        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                        signalled[i] = Some(Instant::now());
                    }
                }
            }
            self.pump(Duration::from_millis(20));
            let mut alive = false;
            for i in 0..self.nodes.len() {
                let n = &mut self.nodes[i];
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
                    _ if signalled[i].is_some_and(|t| t.elapsed() > grace) => {
                        let mut c = n.child.take().expect("checked above");
                        let _ = c.kill();
                        let _ = c.wait();
                        n.state = State::Stopped;
                        let line = format!(
                            "rigcal run: node `{}` did not stop within {} ms: killed it",
                            n.id,
                            grace.as_millis()
                        );
                        self.log(line);
                    }
                    _ => alive = true,
                }
            }
            if !alive {
                return;
            }
        }
    }

    /// Shows the last log lines of the stopped nodes and clears the display.
    pub(super) fn finish(&mut self) {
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
    pub(super) fn report(&self) {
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

pub(super) fn describe(status: ExitStatus) -> String {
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

//! The node runtime: what every pipeline process stands on.
//!
//! Contract: [`Runtime::open`] takes a node's [`ResolvedNode`] (written by the
//! launcher, or built in memory by a test), creates an iceoryx2 node isolated
//! by the run's prefix and root path, and opens typed ports by name. Every
//! port's QoS (queue depth, subscriber count, history, largest payload) comes
//! from the resolved config, never from iceoryx2's defaults, and both ends of
//! a connection open the service with the same values. Beside each
//! publish-subscribe service lives an event service (`<service>/event`): a
//! publisher notifies after each send, and [`Runtime::wait`] blocks in an
//! iceoryx2 WaitSet on the listeners until data arrives, a timeout passes or
//! SIGINT/SIGTERM asks the node to stop — no busy polling. The WaitSet is
//! built once per list of listeners and reused, so a wake-up is one
//! `epoll_wait`. Where the process runs (CPU affinity, `SCHED_FIFO`) comes
//! from its environment; see [`Scheduling`].
//!
//! Key design decision: a schema skew between two builds fails when the port
//! opens (iceoryx2 compares the versioned type name, size and alignment and
//! we turn its refusal into [`RuntimeError::SchemaSkew`]); a message that
//! still carries another version is dropped and counted, never interpreted.
//!
//! The launcher reads a small line protocol on each node's stdout
//! (`@rigcal ready`, `@rigcal status ...`, `@rigcal progress ...`); see
//! [`Runtime::report_ready`].
//!
//! ```no_run
//! use rigcal_runtime::{Runtime, Wake};
//! # fn f(cfg: rigcal_pipeline::ResolvedNode) -> Result<(), rigcal_runtime::RuntimeError> {
//! let rt = Runtime::open(cfg)?;
//! let corners = rt.input::<rigcal_messages::Corners>("corners")?;
//! rt.report_ready();
//! loop {
//!     match rt.wait(&[corners.listener()], std::time::Duration::from_secs(1))? {
//!         Wake::Stop => break,
//!         Wake::Timeout => continue,
//!         Wake::Ready(_) => while let Some(c) = corners.receive()? { let _ = c.count; },
//!     }
//! }
//! # Ok(()) }
//! ```

mod any_input;
mod ports;
mod scheduling;
mod status_line;
pub mod testing;

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueListenerId;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
pub use rigcal_pipeline::Clock;
use rigcal_pipeline::{Iceoryx2Isolation, ResolvedNode, ResolvedPort};

pub use any_input::{AnyInput, Received};
pub use scheduling::{Scheduling, SchedulingError, CPUS_VAR, RT_PRIORITY_VAR};
pub use status_line::StatusLine;

pub use ports::{
    sample_types as ports_sample, Input, Output, PortMessage, Sequenced, SliceInput, SliceOutput,
    SliceSample,
};

/// The iceoryx2 service flavour every node uses (inter-process).
pub type Ipc = ipc::Service;

/// Why the runtime could not do what a node asked. Every variant names the
/// node and, where there is one, the port and its service.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("node `{node}`: {what}")]
    /// The node could not start: its config, iceoryx2 node or signal handling failed.
    Setup {
        /// The node's id.
        node: String,
        /// What failed.
        what: String,
    },
    #[error("node `{node}`: port `{port}` is not in its resolved config (ports: {known})")]
    /// The node asked for a port its resolved config does not have.
    NoSuchPort {
        /// The node's id.
        node: String,
        /// The port asked for.
        port: String,
        /// The ports the node has.
        known: String,
    },
    #[error(
        "node `{node}`: port `{port}` carries {declared} but the node opened it as {requested}"
    )]
    /// The node opened a port as another message type than `pipeline.toml` declares.
    WrongPortType {
        /// The node's id.
        node: String,
        /// The port.
        port: String,
        /// The type `pipeline.toml` declares.
        declared: String,
        /// The type the node asked for.
        requested: &'static str,
    },
    #[error(
        "node `{node}`: port `{port}`: service `{service}` exists with another message layout than {type_name} \
         (a node of another build is running: schema skew)"
    )]
    /// The port's service exists with another layout of its type (a node of another build).
    SchemaSkew {
        /// The node's id.
        node: String,
        /// The port.
        port: String,
        /// The iceoryx2 service name.
        service: String,
        /// The type name this build uses.
        type_name: &'static str,
    },
    #[error(
        "node `{node}`: port `{port}` (service `{service}`): a payload of {len} bytes exceeds the port's max_bytes = {max_bytes}; \
         raise `max_bytes` of `outputs.{port}` in the pipeline (the same payload would be refused again)"
    )]
    /// A message larger than its output's `max_bytes`: a configuration the
    /// same message would meet again, so no restart cures it.
    PayloadTooLarge {
        /// The node's id.
        node: String,
        /// The port.
        port: String,
        /// The iceoryx2 service name.
        service: String,
        /// The payload's size.
        len: usize,
        /// The port's configured limit.
        max_bytes: u64,
    },
    #[error("node `{node}`: port `{port}` (service `{service}`): {what}")]
    /// iceoryx2 refused an operation on a port (open, loan, send, receive).
    Port {
        /// The node's id.
        node: String,
        /// The port.
        port: String,
        /// The iceoryx2 service name.
        service: String,
        /// What failed, with iceoryx2's error.
        what: String,
    },
}

/// Why [`Runtime::wait`] returned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Wake {
    /// These listeners (indices into the slice passed to `wait`) fired.
    Ready(Vec<usize>),
    /// The timeout passed with no listener firing.
    Timeout,
    /// SIGINT or SIGTERM: stop gracefully.
    Stop,
}

/// The iceoryx2 configuration of a run: its own prefix and root path, so
/// concurrent runs (and tests) never see each other's resources.
pub fn iceoryx2_config(iso: &Iceoryx2Isolation) -> Result<Config, String> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(iso.prefix.as_bytes()).map_err(|e| {
        format!(
            "iceoryx2 prefix {:?} is not a valid file name: {e:?}",
            iso.prefix
        )
    })?;
    let mut root = iso.root.to_string_lossy().into_owned();
    if !root.ends_with('/') {
        root.push('/');
    }
    let root_path = Path::new(root.as_bytes())
        .map_err(|e| format!("iceoryx2 root {:?} is not a valid path: {e:?}", iso.root))?;
    config.global.set_root_path(&root_path);
    Ok(config)
}

/// Counters the launcher shows per node.
#[derive(Debug, Default)]
pub struct Stats {
    /// Messages delivered to the node (version-checked).
    pub received: AtomicU64,
    /// Messages sent by the node.
    pub sent: AtomicU64,
    /// Messages lost: of another layout version, or missing from a sequence (gaps).
    pub dropped: AtomicU64,
}

/// An open node: its iceoryx2 node, its resolved config and its counters.
pub struct Runtime {
    node: Node<Ipc>,
    config: ResolvedNode,
    stats: Stats,
    last_status: std::cell::Cell<Instant>,
    waits: std::cell::RefCell<WaitSets>,
}

impl Runtime {
    /// Creates the iceoryx2 node of `config.node_id` in the run's isolation,
    /// after applying the CPU affinity and scheduling class the environment
    /// asks for ([`Scheduling::from_env`]).
    pub fn open(config: ResolvedNode) -> Result<Self, RuntimeError> {
        let setup = |what: String| RuntimeError::Setup {
            node: config.node_id.clone(),
            what,
        };
        Scheduling::from_env()
            .and_then(|s| s.apply())
            .map_err(|e| setup(format!("scheduling: {e}")))?;
        std::fs::create_dir_all(&config.run.iceoryx2.root).map_err(|e| {
            setup(format!(
                "cannot create the iceoryx2 root {}: {e}",
                config.run.iceoryx2.root.display()
            ))
        })?;
        let ice = iceoryx2_config(&config.run.iceoryx2).map_err(setup)?;
        let name =
            NodeName::new(&config.node_id).map_err(|e| setup(format!("bad node name: {e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&ice)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| setup(format!("cannot create the iceoryx2 node: {e:?}")))?;
        Ok(Self {
            node,
            config,
            stats: Stats::default(),
            last_status: std::cell::Cell::new(Instant::now()),
            waits: Default::default(),
        })
    }

    /// Reads the resolved config the launcher wrote (`--config FILE`).
    pub fn load_config(path: &std::path::Path) -> Result<ResolvedNode, RuntimeError> {
        let setup = |what: String| RuntimeError::Setup {
            node: path.display().to_string(),
            what,
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| setup(format!("cannot read node config {}: {e}", path.display())))?;
        ResolvedNode::from_json(&text)
            .map_err(|e| setup(format!("node config {} is malformed: {e}", path.display())))
    }

    /// The node's resolved config, as the launcher wrote it.
    pub fn config(&self) -> &ResolvedNode {
        &self.config
    }

    /// The node's id in `pipeline.toml`.
    pub fn node_id(&self) -> &str {
        &self.config.node_id
    }

    /// The iceoryx2 node, for opening services the runtime does not wrap.
    pub fn iceoryx2_node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The node's message counters.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The run's scratch directory (journals), created on first use.
    pub fn run_dir(&self) -> Result<PathBuf, RuntimeError> {
        let dir = self.config.run.run_dir.clone();
        std::fs::create_dir_all(&dir).map_err(|e| RuntimeError::Setup {
            node: self.config.node_id.clone(),
            what: format!("cannot create run directory {}: {e}", dir.display()),
        })?;
        Ok(dir)
    }

    fn port_config(&self, port: &str, outputs: bool) -> Result<&ResolvedPort, RuntimeError> {
        let list = if outputs {
            &self.config.outputs
        } else {
            &self.config.inputs
        };
        list.iter()
            .find(|p| p.port == port)
            .ok_or_else(|| RuntimeError::NoSuchPort {
                node: self.config.node_id.clone(),
                port: port.to_string(),
                known: list
                    .iter()
                    .map(|p| p.port.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Blocks until one of `listeners` fires, `timeout` passes, or a
    /// termination signal arrives. Drains the fired listeners' events.
    ///
    /// The WaitSet for a given list of listeners is built on the first call
    /// and reused by every later call with the same list (a node's loop
    /// passes the same inputs each time), so a wake-up costs one
    /// `epoll_wait` and the drain, not a new epoll instance and its
    /// attachments.
    pub fn wait(
        &self,
        listeners: &[&Listener<Ipc>],
        timeout: Duration,
    ) -> Result<Wake, RuntimeError> {
        let err = |what: String| RuntimeError::Setup {
            node: self.config.node_id.clone(),
            what,
        };
        if listeners.is_empty() {
            return match self.node.wait(timeout) {
                Ok(()) => Ok(Wake::Timeout),
                Err(_) => Ok(Wake::Stop),
            };
        }
        let mut waits = self.waits.borrow_mut();
        let set = waits.get_or_attach(listeners).map_err(err)?;
        let mut fired = Vec::new();
        let result = set
            .waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    fired.extend(set.ids.iter().position(|a| *a == id));
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| err(format!("WaitSet wait failed: {e:?}")))?;
        drop(waits);
        for &i in &fired {
            // Consume the notifications; the data is read from the subscriber.
            let _ = listeners[i].try_wait(|_| {});
        }
        use iceoryx2::waitset::WaitSetRunResult as R;
        Ok(match result {
            R::TerminationRequest | R::Interrupt => Wake::Stop,
            _ if fired.is_empty() => Wake::Timeout,
            _ => Wake::Ready(fired),
        })
    }

    /// Sleeps up to `d`; `false` when a termination signal arrived.
    pub fn sleep(&self, d: Duration) -> bool {
        self.node.wait(d).is_ok()
    }

    /// The run's clock; take "now" from it, never from the wall.
    pub fn clock(&self) -> Clock {
        self.config.run.clock
    }

    /// Run time now (ns since the Unix epoch, on the run's clock).
    pub fn now_ns(&self) -> u64 {
        self.config.run.clock.now_ns()
    }

    /// Sleeps `d` of run time (shorter on the wall when the clock is fast);
    /// `false` when a termination signal arrived.
    pub fn sleep_run(&self, d: Duration) -> bool {
        self.sleep(self.config.run.clock.wall_duration(d))
    }

    /// Tells the launcher the node's ports are open.
    pub fn report_ready(&self) {
        StatusLine::Ready.emit();
    }

    /// A named progress bar of this node (`runs`, `views`), `done` of `total`.
    pub fn report_bar(&self, name: &str, done: u64, total: u64) {
        StatusLine::Bar {
            name: name.to_string(),
            done,
            total,
        }
        .emit();
    }

    /// Progress over the recording, `done` of `total`.
    pub fn report_progress(&self, done: u64, total: u64) {
        StatusLine::Progress { done, total }.emit();
    }

    /// Emits the status line at most once a second (or now with `force`).
    pub fn report_status(&self, state: &str, force: bool) {
        if !force && self.last_status.get().elapsed() < Duration::from_millis(500) {
            return;
        }
        self.last_status.set(Instant::now());
        StatusLine::Status(format!(
            "in={} out={} drops={} state={state}",
            self.stats.received.load(Ordering::Relaxed),
            self.stats.sent.load(Ordering::Relaxed),
            self.stats.dropped.load(Ordering::Relaxed)
        ))
        .emit();
    }
}

/// The WaitSets [`Runtime::wait`] has built, one per list of listeners it
/// was called with (most recently used first, at most
/// [`WaitSets::CAPACITY`]).
#[derive(Default)]
struct WaitSets(Vec<AttachedWaitSet>);

/// A WaitSet with a fixed list of listeners attached.
///
/// The attachment guards are forgotten rather than kept: a guard borrows its
/// listener, which lives in an `Input` that borrows the `Runtime`, so it
/// cannot be stored here. Forgetting one only leaves the listener's socket
/// registered in this WaitSet's epoll instance; the kernel drops that
/// registration when the socket closes, and the whole instance goes when
/// this entry is evicted or the runtime is dropped. An entry is only used
/// for the exact listeners (by their system-wide unique ids) it was built
/// for, all of which are alive whenever `wait` is called with them.
struct AttachedWaitSet {
    key: Vec<UniqueListenerId>,
    /// Boxed: iceoryx2 puts the WaitSet's address into the attachment ids it
    /// reports, so it must not move when the `Runtime` does.
    waitset: Box<WaitSet<Ipc>>,
    /// Attachment id of `key[i]`.
    ids: Vec<WaitSetAttachmentId<Ipc>>,
}

impl WaitSets {
    /// More distinct listener lists than a node's loops use.
    const CAPACITY: usize = 4;

    fn get_or_attach(&mut self, listeners: &[&Listener<Ipc>]) -> Result<&AttachedWaitSet, String> {
        let ids = || listeners.iter().map(|l| l.id());
        match self.0.iter().position(|w| w.key.iter().copied().eq(ids())) {
            Some(0) => {}
            Some(i) => {
                let hit = self.0.remove(i);
                self.0.insert(0, hit);
            }
            None => {
                let waitset = Box::new(
                    WaitSetBuilder::new()
                        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
                        .create::<Ipc>()
                        .map_err(|e| format!("cannot create a WaitSet: {e:?}"))?,
                );
                let mut attachments = Vec::with_capacity(listeners.len());
                for l in listeners {
                    let guard = waitset
                        .attach_notification(*l)
                        .map_err(|e| format!("cannot attach a listener to the WaitSet: {e:?}"))?;
                    attachments.push(WaitSetAttachmentId::from_guard(&guard));
                    std::mem::forget(guard);
                }
                let entry = AttachedWaitSet {
                    key: ids().collect(),
                    waitset,
                    ids: attachments,
                };
                self.0.insert(0, entry);
                self.0.truncate(Self::CAPACITY);
            }
        }
        Ok(&self.0[0])
    }
}

/// Removes every resource of a run's isolation: `/dev/shm/<prefix>*` and the
/// iceoryx2 root directory. Only call it when no node of the run is alive
/// (the launcher holds the run's lock). Returns what it removed.
pub fn remove_run_resources(iso: &Iceoryx2Isolation) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    if iso.prefix.is_empty() {
        return removed; // never sweep all of /dev/shm
    }
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&iso.prefix)
                && std::fs::remove_file(e.path()).is_ok()
            {
                removed.push(e.path());
            }
        }
    }
    if let Ok(entries) = std::fs::read_dir(&iso.root) {
        for e in entries.flatten() {
            let p = e.path();
            let ok = if p.is_dir() {
                std::fs::remove_dir_all(&p).is_ok()
            } else {
                std::fs::remove_file(&p).is_ok()
            };
            if ok {
                removed.push(p);
            }
        }
    }
    removed.sort();
    removed
}

/// Cleans the iceoryx2 resources of dead nodes in `iso` (processes that
/// were killed), as iceoryx2 itself knows them. Returns the dead nodes'
/// names.
pub fn cleanup_dead_nodes(iso: &Iceoryx2Isolation) -> Result<Vec<String>, String> {
    let mut config = iceoryx2_config(iso)?;
    config.global.node.cleanup_dead_nodes_on_creation = false;
    let mut dead = Vec::new();
    Node::<Ipc>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            use iceoryx2::node::NodeView;
            let name = view
                .details()
                .as_ref()
                .map(|d| d.name().to_string())
                .unwrap_or_else(|| "?".into());
            let _ = view.blocking_remove_stale_resources(Duration::from_secs(1));
            dead.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| {
        format!(
            "cannot list the iceoryx2 nodes under {}: {e:?}",
            iso.root.display()
        )
    })?;
    Ok(dead)
}

/// The exit status of a node that finished its work without all of it
/// (the publisher with a camera that has no result): running it again
/// cannot change that, so the launcher does not restart it whatever its
/// policy, and a run whose required node ends so fails.
pub const EXIT_FINISHED_INCOMPLETE: u8 = 3;

/// A node's error. `is_final` says the node's work is over and a restart
/// cannot help (it exits [`EXIT_FINISHED_INCOMPLETE`]); anything else is a
/// fault that a restart may cure (exit 1).
pub trait NodeError: std::fmt::Display {
    /// Whether the node's work is over so a restart cannot help; default `false`.
    fn is_final(&self) -> bool {
        false
    }
}

/// The whole `main` of a node binary: reads `--config FILE` (the resolved
/// section the launcher wrote), opens the runtime, calls `run`, and maps an
/// error to a message naming the node and a non-zero exit code. A node that
/// was asked to stop (SIGINT/SIGTERM) and stopped cleanly exits 0.
pub fn node_main<E: NodeError>(
    binary: &str,
    run: impl FnOnce(Runtime) -> Result<(), E>,
) -> std::process::ExitCode {
    let mut args = std::env::args().skip(1);
    let mut config_path = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--config" => config_path = args.next(),
            "--help" | "-h" => {
                println!("usage: {binary} --config NODE.json\n\nStarted by `rigcal run`, which writes NODE.json (the node's resolved pipeline section).");
                return std::process::ExitCode::SUCCESS;
            }
            other => {
                eprintln!(
                    "{binary}: unexpected argument {other:?} (usage: {binary} --config NODE.json)"
                );
                return std::process::ExitCode::from(2);
            }
        }
    }
    let Some(path) = config_path else {
        eprintln!("{binary}: missing --config NODE.json (nodes are started by `rigcal run`)");
        return std::process::ExitCode::from(2);
    };
    node_main_with_config(binary, std::path::Path::new(&path), run)
}

/// [`node_main`] after argument parsing: for multi-call binaries that run a
/// node given its resolved config file.
pub fn node_main_with_config<E: NodeError>(
    binary: &str,
    path: &std::path::Path,
    run: impl FnOnce(Runtime) -> Result<(), E>,
) -> std::process::ExitCode {
    let config = match Runtime::load_config(path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{binary}: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let node = config.node_id.clone();
    let rt = match Runtime::open(config) {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("{binary}: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match run(rt) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{binary} (node `{node}`): error: {e}");
            if e.is_final() {
                std::process::ExitCode::from(EXIT_FINISHED_INCOMPLETE)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}

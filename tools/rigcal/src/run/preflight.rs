//! Everything `rigcal run` checks and prepares before a process starts:
//! each node's executable, the recordings, the run's iceoryx2 isolation, its
//! lock, and what a killed earlier run left behind.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use rigcal_pipeline::{Build, Iceoryx2Isolation, NodeParams, Pipeline};

use super::built_in;

/// Finds each active node's executable: a path (relative to the pipeline
/// file) when `exec` has a slash, else beside the `rigcal` binary, else on
/// `PATH`.
/// How a node is started.
#[derive(Debug, Clone)]
pub(super) enum NodeExe {
    /// `rigcal run --node KIND`: the node library linked into `rigcal`.
    BuiltIn(String),
    /// A separate executable named by `exec`.
    File(PathBuf),
}

pub(super) fn resolve_executables(p: &Pipeline) -> anyhow::Result<BTreeMap<String, NodeExe>> {
    let here = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf));
    let path_dirs: Vec<PathBuf> = std::env::var_os("PATH")
        .map(|v| std::env::split_paths(&v).collect())
        .unwrap_or_default();
    let mut out = BTreeMap::new();
    let mut missing = Vec::new();
    for n in p.active_nodes() {
        if !n.exec_from_file && built_in::is_built_in(n.kind) {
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
                how_to_build(n)
            )),
        }
    }
    if !missing.is_empty() {
        bail!("{}", missing.join("\n"));
    }
    Ok(out)
}

/// Why an executable was not found, and how to build it.
fn how_to_build(n: &rigcal_pipeline::Node) -> String {
    if n.exec.contains('/') {
        return "no such file".into();
    }
    match n.kind.build() {
        Build::ExecOnly { package } if !n.exec_from_file => format!(
            "a {} node runs only as its own binary, which is not beside rigcal nor on PATH; build it with `cargo build --release -p {package}`",
            n.kind
        ),
        _ => "looked beside rigcal and on PATH; build it with `cargo build --release --workspace`".into(),
    }
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// The pipeline of a session folder (`DIR/pipeline.toml` beside
/// `DIR/session.mcap`, as `rigcal synth session` writes them), which
/// replays that session. A bare recording gets the default pipeline.
pub(super) fn recorded_pipeline(recording: &Path) -> Option<(String, PathBuf)> {
    rigcal_recording::session_recording(recording)?;
    let path = recording.join(crate::synth::SESSION_PIPELINE);
    std::fs::read_to_string(&path).ok().map(|t| (t, path))
}

/// Fails early, naming the file, when a replay source is missing, not a
/// recording, of the wrong schema (as far as a finished recording's summary
/// says), empty, or matches no images. Recordings are not read here: a
/// damaged one replays up to the damage and the replay node says where.
pub(super) fn check_recordings(p: &Pipeline) -> anyhow::Result<()> {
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

pub(super) fn isolation(p: &Pipeline) -> Iceoryx2Isolation {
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
pub(super) struct RunLock(#[allow(dead_code)] std::fs::File);

impl RunLock {
    pub(super) fn acquire(iso: &Iceoryx2Isolation) -> anyhow::Result<Self> {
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

/// A killed earlier run leaves shared memory and node files behind:
/// removes them and says what.
pub(super) fn remove_stale_resources(iso: &Iceoryx2Isolation) {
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

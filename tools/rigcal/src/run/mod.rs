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

mod built_in;
mod preflight;
mod restart;
mod spawn;
mod supervisor;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rigcal_pipeline::{Pipeline, RunContext};

use preflight::{
    check_recordings, isolation, recorded_pipeline, remove_stale_resources, resolve_executables,
    RunLock,
};
use supervisor::{Outcome, Supervisor};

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

pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    if let (Some(kind), Some(config)) = (&args.node, &args.config) {
        return built_in::run_node(kind, config);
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
        clock: rigcal_pipeline::Clock::starting_now(pipeline.runtime.clock_rate),
        inputs: run_inputs(&pipeline, session_own_pipeline(&args)),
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

const DEFAULT_PIPELINE: &str = "pipeline.toml";

/// Whether the run follows a session folder's own pipeline (`rigcal run
/// --recording DIR` without a PIPELINE): the text the session's recording
/// carries too, so it is part of the recording, not a pipeline file of its
/// own; `rigcal solve-session --recording DIR/session.mcap` records it the
/// same way.
fn session_own_pipeline(args: &RunArgs) -> bool {
    args.pipeline.is_none()
        && args
            .recording
            .as_ref()
            .is_some_and(|r| recorded_pipeline(r).is_some())
}

/// The files the run reads, for the results' provenance: the pipeline file
/// (as given; none for a session's own pipeline, see
/// [`session_own_pipeline`]) and each replay node's recording as the file
/// replay opens (a session folder's `session.mcap`; folders of images are
/// not listed).
fn run_inputs(pipeline: &Pipeline, session_own: bool) -> rigcal_pipeline::RunInputs {
    let recordings = pipeline
        .active_nodes()
        .filter_map(|n| match &n.params {
            rigcal_pipeline::NodeParams::Replay(p) => Some(pipeline.resolve_path(&p.source)),
            _ => None,
        })
        .filter_map(|src| {
            rigcal_recording::session_recording(&src).or(src.is_file().then_some(src))
        })
        .collect();
    rigcal_pipeline::RunInputs {
        pipeline: (!session_own).then(|| pipeline.path.clone()),
        recordings,
    }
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

//! The solver node: accumulates every message of a calibration session —
//! corners per camera, and on a robot the sequencer's waypoint commands,
//! localization and odometry poses, lift states and registered depth —
//! journals each before acknowledging it, and when every camera's stream
//! ended (or reached `target_views`) solves the whole session at once:
//! intrinsics per camera, camera-to-camera, and with a `[scene]` the
//! camera-to-base extrinsic by every method (`rigcal_session::solve`).
//!
//! Contract: messages become session events through
//! [`rigcal_session::Intake`], the one intake `rigcal solve-session` also
//! uses (min_corners, duplicates, depth pairing, notes), and the solve is
//! `rigcal_session::solve` with the options `rigcal calibrate` builds from
//! the same settings, so a pipeline run, the offline session solve and
//! `rigcal calibrate` on the same views give the same numbers. Views are
//! associated with poses and lift heights by stamp, not by arrival (the
//! detector delays corners; poses are not delayed), and enter the solve in
//! stamp order whatever order, or how many times, they arrived in.
//!
//! Results: one `CalibrationResult` per camera (its calibration.json with
//! the extrinsics whose child it is), preceded by the run's summary (flag
//! `FLAG_SUMMARY`: every extrinsic, every method that could not run and
//! why, and the notes).
//!
//! Key design decision: the journal (`<run_dir>/<node>.journal.jsonl`, one
//! JSON line per accepted message or end of stream) is written and flushed
//! *before* the acknowledgement goes out. Replay in lockstep resends what
//! was not acknowledged, so a solver killed at any instant and restarted
//! by the launcher reloads the journal, ignores the duplicates, and loses
//! nothing. (A flushed write survives the death of the process; surviving
//! a power cut would also need an fsync, which a calibration run does not
//! warrant per message.) One exception: a depth frame that arrives before
//! its camera's corners is held in memory until they come (bounded), and is
//! lost if the solver dies in between; the journal keeps depth only as the
//! sampled value at each corner.
//!
//! Modules: [`journal`] (the append-only file), [`step`] (the step function
//! over messages), [`mod@run`] (ports, acknowledgements, publishing).

pub mod journal;
pub mod run;
pub mod step;

pub use journal::{Journal, JournalEntry};
pub use run::run;
pub use step::{CameraResult, Message, Outcome, Results, SolverStep};

use std::path::PathBuf;

/// Why the solver node stopped.
#[derive(Debug, thiserror::Error)]
pub enum SolverNodeError {
    /// Opening or using a port failed.
    #[error(transparent)]
    Runtime(#[from] rigcal_runtime::RuntimeError),
    /// The node was started with another kind's params.
    #[error("this node's params are not solver params")]
    WrongParams,
    /// The pipeline's board is not a usable board.
    #[error("board: {0}")]
    Board(String),
    /// The `[scene]` cannot be used.
    #[error("{0}")]
    Scene(String),
    /// The journal could not be opened or written.
    #[error("journal {path}: {source}")]
    Journal {
        /// The journal file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The result's consumers did not connect in time.
    #[error("result output `{port}`: {consumers} consumer(s) expected, {connected} connected after {waited_ms} ms")]
    ConsumersMissing {
        /// The result output.
        port: String,
        /// Consumers the pipeline wires to it.
        consumers: usize,
        /// Consumers connected when the wait ended.
        connected: usize,
        /// How long it waited (ms).
        waited_ms: u64,
    },
}

impl rigcal_runtime::NodeError for SolverNodeError {
    /// A result too large for its port would be solved and refused again on
    /// every restart; the journal keeps the views for the run after the
    /// port is widened.
    fn is_final(&self) -> bool {
        matches!(
            self,
            SolverNodeError::Runtime(rigcal_runtime::RuntimeError::PayloadTooLarge { .. })
        )
    }
}

//! `pipeline.toml`: parsed strictly into typed structs, then validated as a
//! graph.
//!
//! Contract: [`load`] (or [`parse`]) returns a [`Pipeline`] only when the file
//! is well-formed TOML, has no unknown key anywhere (every struct denies
//! unknown fields), every node's `params` match its kind, and the graph is
//! sound: every input names an existing `node/output` that is active in the
//! pipeline's mode, the producer's type is one the consuming port accepts,
//! every output has a consumer, and subscriber counts cover the consumers.
//! Every error names the file, the line and the `node.port` (or key) it is
//! about. The launcher, `rigcal check` and the tests all call this one
//! function; nothing else validates a pipeline.
//!
//! Key design decision: the contract of every node kind (its typed params,
//! the ports it accepts and needs, the modes it runs in, its lifecycle) lives
//! here, one module per kind in [`kinds`](crate::kinds), and not in the node crates, so that
//! `rigcal check` can reject a miswired pipeline without linking any node,
//! and the nodes receive an already-resolved [`ResolvedNode`]. This crate
//! links no solver code (no `rigcal-math`, `rigcal-session`, nalgebra).
//!
//! ```
//! let text = r#"
//! [pipeline]
//! name = "demo"
//! mode = "replay"
//! [board]
//! cols = 9
//! rows = 6
//! square_m = 0.025
//! [[cameras]]
//! id = "left"
//! [nodes.replay]
//! kind = "replay"
//! params = { source = "images", cameras = { left = "left*.jpg" } }
//! outputs.left = { type = "Frame", max_bytes = 307200, queue_depth = 2, subscribers = 1 }
//! [nodes.detector]
//! kind = "detector"
//! inputs = { left = "replay/left" }
//! outputs.corners = { type = "Corners", queue_depth = 4, subscribers = 1 }
//! [nodes.solver]
//! kind = "solver"
//! inputs = { corners = "detector/corners" }
//! outputs.result = { type = "CalibrationResult", max_bytes = 65536, queue_depth = 4, subscribers = 1 }
//! [nodes.publisher]
//! kind = "publisher"
//! inputs = { result = "solver/result" }
//! "#;
//! let pipeline = rigcal_pipeline::parse(text, "demo.toml".as_ref()).unwrap();
//! let order: Vec<_> = pipeline.start_order().iter().map(|n| n.to_string()).collect();
//! assert_eq!(order, ["replay", "detector", "solver", "publisher"]);
//! ```

pub mod clock;
mod graph;
pub mod kinds;
mod model;
mod resolve;
pub mod scene;

use std::path::{Path, PathBuf};

pub use clock::Clock;
pub use graph::{GraphError, GraphErrorKind};
pub use kinds::detector::DetectorParams;
pub use kinds::publisher::PublisherParams;
pub use kinds::recorder::RecorderParams;
pub use kinds::replay::{Pace, ReplayParams, DEFAULT_BASE_FRAME, DEPTH_STREAM, POSE_STREAMS};
pub use kinds::sequencer::{FaultPolicy, PlanCamera, SequencerParams, TurnsConfig, WaypointConfig};
pub use kinds::sim_camera::{SimCameraParams, SimCameraUnit};
pub use kinds::sim_robot::{CreepFault, SimRobotParams};
pub use kinds::solver::SolverParams;
pub use kinds::{Build, Kind, Lifecycle, NodeKind, NodeParams};
pub use model::*;
pub use resolve::*;
pub use rigcal_camera_model::CameraModel;
pub use scene::{NoiseConfig, PoseConfig, RigConfig, SceneConfig};

/// Why a pipeline could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The file cannot be read.
    #[error("cannot read pipeline file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not TOML, an unknown key, or a value of the wrong type.
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message, prefixed with the dotted key.
        message: String,
    },
    /// Well-formed, but the graph is not sound.
    #[error("{path}: {} error(s) in the pipeline graph:\n{}", .errors.len(), list(.path, .errors))]
    Graph {
        /// The file.
        path: PathBuf,
        /// Every error found, by line.
        errors: Vec<GraphError>,
    },
}

fn list(path: &Path, errors: &[GraphError]) -> String {
    errors
        .iter()
        .map(|e| format!("  {}:{}: {}", path.display(), e.line, e))
        .collect::<Vec<_>>()
        .join("\n")
}

impl PipelineError {
    /// The graph errors, empty for read and syntax errors.
    pub fn graph_errors(&self) -> &[GraphError] {
        match self {
            Self::Graph { errors, .. } => errors,
            _ => &[],
        }
    }
}

/// Reads, parses and validates a pipeline file.
pub fn load(path: &Path) -> Result<Pipeline, PipelineError> {
    let text = std::fs::read_to_string(path).map_err(|source| PipelineError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

/// Parses and validates pipeline text; `path` is used in messages and to
/// resolve relative paths.
pub fn parse(text: &str, path: &Path) -> Result<Pipeline, PipelineError> {
    let raw: model::RawPipeline = toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map(|s| line_col(text, s.start)).unwrap_or((0, 0));
        let message = e.message().trim().to_string();
        let message = match key_path_at(text, line, column) {
            Some(key) => format!("{key}: {message}"),
            None => message,
        };
        PipelineError::Syntax {
            path: path.to_path_buf(),
            line,
            column,
            message,
        }
    })?;
    graph::validate(raw, text, path).map_err(|errors| PipelineError::Graph {
        path: path.to_path_buf(),
        errors,
    })
}

/// The dotted key a syntax error at `line` is about: the nearest table
/// header above it plus the key written on the line, e.g. `nodes.detector.thread`.
fn key_path_at(text: &str, line: usize, column: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?.trim();
    let header_of = |l: &str| {
        let l = l.trim();
        (l.starts_with('[') && !l.starts_with("[[") || l.starts_with("[[")).then(|| {
            l.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string()
        })
    };
    if let Some(h) = header_of(here) {
        return Some(h);
    }
    let mut key = here
        .split_once('=')
        .map(|(k, _)| k.trim().trim_matches('"').to_string())
        .filter(|k| !k.is_empty() && !k.contains(['{', '}', '#']));
    // Inside an inline table (`outputs.x = { queue_depth = "eight" }`):
    // add the inner key written last before the error's column.
    let raw_line = lines[line - 1];
    let before = raw_line
        .get(..column.saturating_sub(1).min(raw_line.len()))
        .unwrap_or("");
    if let Some(open) = before.find('{') {
        let inner = &before[open + 1..];
        let inner_key = inner
            .rsplit([',', '{'])
            .find_map(|part| {
                part.split_once('=')
                    .map(|(k, _)| k.trim().trim_matches('"').to_string())
            })
            .filter(|k| !k.is_empty());
        if let (Some(k), Some(ik)) = (&key, inner_key) {
            key = Some(format!("{k}.{ik}"));
        }
    }
    let table = lines[..line - 1].iter().rev().find_map(|l| header_of(l));
    match (table, key) {
        (Some(t), Some(k)) => Some(format!("{t}.{k}")),
        (Some(t), None) => Some(t),
        (None, k) => k,
    }
}

/// 1-based line and column of a byte offset.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rfind('\n').map_or(offset, |i| offset - i - 1) + 1;
    (line, column)
}

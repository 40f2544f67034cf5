//! `recorder`: taps any topics into an MCAP recording that carries the
//! pipeline's text (or, with `replay_pipeline`, the pipeline that replays
//! it), so it replays on the same topics. A service.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::PortType;

/// The `params` of a recorder node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderParams {
    /// The MCAP file to write; default: `<out_dir>/recording.mcap`.
    pub path: Option<PathBuf>,
    /// A pipeline file the recording carries as its pipeline instead of
    /// this run's: the one that replays it (a simulated session's, as
    /// `rigcal synth session` writes). It must parse as a pipeline.
    pub replay_pipeline: Option<PathBuf>,
}

impl Kind for RecorderParams {
    const OUTPUTS: &'static [PortType] = &[];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Ok(&PortType::ALL)
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        if node.inputs.is_empty() {
            findings.missing_port(node, "input (what to record)", PortType::Frame);
        }
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        self.path = self.path.as_deref().map(abs);
        self.replay_pipeline = self.replay_pipeline.as_deref().map(abs);
    }
}

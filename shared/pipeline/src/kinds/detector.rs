//! `detector`: finds the board's corners in every camera's frames with a
//! worker pool, and publishes one `Corners` message per frame (found or
//! not) on its one output. A service.
//!
//! In live mode the pool keeps only the latest frame per camera when it
//! falls behind (and counts what it dropped); frames answering the
//! sequencer's capture requests (an optional `commands` input, Command)
//! are never dropped. In replay and sim every frame is detected.

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::PortType;

/// The `params` of a detector node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorParams {
    /// Worker threads of the detector pool.
    pub threads: usize,
    /// Live mode: besides the first frame of every camera at or after a
    /// capture request, frames stamped up to this long after it are
    /// protected from dropping too, ms (0: only that first frame).
    pub capture_window_ms: u64,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self {
            threads: 1,
            capture_window_ms: 0,
        }
    }
}

impl Kind for DetectorParams {
    const OUTPUTS: &'static [PortType] = &[PortType::Corners];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        match port {
            "commands" => Ok(&[PortType::Command]),
            _ => Ok(&[PortType::Frame]),
        }
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        if !node.has_input(PortType::Frame) {
            findings.missing_port(node, "input", PortType::Frame);
        }
        let corners = node
            .outputs
            .iter()
            .filter(|o| o.spec.ty == PortType::Corners)
            .count();
        if corners != 1 {
            findings.missing_port(node, "output (exactly one)", PortType::Corners);
        }
    }
}

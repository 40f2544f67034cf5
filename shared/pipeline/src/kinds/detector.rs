//! `detector`: finds the board's corners in every camera's frames with a
//! worker pool, and publishes one `Corners` message per frame (found or
//! not) on its one output. A service.

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::PortType;

/// The `params` of a detector node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorParams {
    /// Worker threads of the detector pool.
    pub threads: usize,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self { threads: 1 }
    }
}

impl Kind for DetectorParams {
    const OUTPUTS: &'static [PortType] = &[PortType::Corners];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Ok(&[PortType::Frame])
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

//! `publisher`: writes every `CalibrationResult` it receives to files
//! (`<out>/<camera>/calibration.json`, `<out>/summary.json`). Finishes on
//! its own once every camera's result is written.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, Lifecycle, NodeView};
use crate::model::PortType;

/// The `params` of a publisher node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PublisherParams {
    /// Where result files go; default: the run's `out_dir`.
    pub out_dir: Option<PathBuf>,
}

impl Kind for PublisherParams {
    const LIFECYCLE: Lifecycle = Lifecycle::FinishesOnItsOwn;
    const OUTPUTS: &'static [PortType] = &[];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Ok(&[PortType::CalibrationResult])
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        if !node.has_input(PortType::CalibrationResult) {
            findings.missing_port(node, "input", PortType::CalibrationResult);
        }
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        self.out_dir = self.out_dir.as_deref().map(abs);
    }
}

//! `ros2-publisher`: each camera's result to ROS 2 over zenoh, in
//! rmw_zenoh's format: `sensor_msgs/msg/CameraInfo` on
//! `/rigcal/<camera>/camera_info`, latched (transient-local: a late
//! subscriber gets the last one), and the base-to-camera and
//! camera-to-camera transforms on `/tf_static`. Input `CalibrationResult`;
//! the files are still written by the `publisher`. A service (it keeps the
//! latched results available); exec-only (`rigcal-ros2-publisher`).

use serde::{Deserialize, Serialize};

use super::zenoh_session::ZenohSessionParams;
use super::{Build, Findings, Kind, NodeView};
use crate::model::PortType;

/// The `params` of a ros2-publisher node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2PublisherParams {
    /// The ROS 2 domain id.
    pub domain: u32,
    /// The ROS 2 node name our liveliness tokens announce.
    pub node_name: String,
    /// The `tf` name of rigcal's `base` frame.
    pub base_frame: String,
    /// Type hashes by type name, overriding Jazzy's.
    pub type_hashes: std::collections::BTreeMap<String, String>,
    /// The zenoh session.
    pub zenoh: ZenohSessionParams,
}

impl Default for Ros2PublisherParams {
    fn default() -> Self {
        Self {
            domain: 0,
            node_name: "rigcal_results".into(),
            base_frame: "base_link".into(),
            type_hashes: Default::default(),
            zenoh: ZenohSessionParams::default(),
        }
    }
}

impl Kind for Ros2PublisherParams {
    const BUILD: Build = Build::ExecOnly {
        package: "rigcal-ros2-publisher",
    };
    const OUTPUTS: &'static [PortType] = &[];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Ok(&[PortType::CalibrationResult])
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        if !node.has_input(PortType::CalibrationResult) {
            findings.missing_port(node, "input", PortType::CalibrationResult);
        }
        if let Err(e) = self.zenoh.validate() {
            findings.bad_param(format!("{}.params.zenoh", node.id), node.line, e);
        }
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&std::path::Path) -> std::path::PathBuf) {
        self.zenoh.resolve_paths(abs);
    }
}

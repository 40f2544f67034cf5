//! `odometry`: the robot's ROS 2 poses in, its goals out, over zenoh in
//! rmw_zenoh's format. It subscribes to the robot's odometry and
//! localization topics (defaults: `/odom` `nav_msgs/msg/Odometry` to the
//! `odom` output, `/amcl_pose` `geometry_msgs/msg/PoseWithCovarianceStamped`
//! to the `map` output), republishes each as a `Pose` with its covariance,
//! and publishes the sequencer's `GoToWaypoint` commands (input `goal`) as
//! `geometry_msgs/msg/PoseStamped` on `goal_topic` (`/goal_pose`, which
//! Nav2 listens to). Live mode; a service; exec-only (`rigcal-odometry`).
//!
//! Poses that are stale (older than `max_age_ms`), not finite, or jump
//! (more than `max_jump_m` or `max_jump_rad` from the previous one of
//! their stream) are reported on stderr and in the status line; non-finite
//! ones are dropped, stale and jumping ones passed on, reported.

use serde::{Deserialize, Serialize};

use super::zenoh_session::ZenohSessionParams;
use super::{Build, Findings, Kind, NodeView};
use crate::model::{Mode, PortType};

/// One ROS 2 topic read into a `Pose` output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseTopic {
    /// The ROS 2 topic (`/odom`).
    pub topic: String,
    /// Its type: `nav_msgs/msg/Odometry` or
    /// `geometry_msgs/msg/PoseWithCovarianceStamped`.
    #[serde(rename = "type")]
    pub ty: String,
    /// The output the poses go to; its name is the stream's frame (`odom`
    /// or `map`).
    pub output: String,
}

/// The `params` of an odometry node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryParams {
    /// The ROS 2 domain id (`ROS_DOMAIN_ID`).
    pub domain: u32,
    /// The ROS 2 node name our liveliness tokens announce.
    pub node_name: String,
    /// The topics read.
    pub topics: Vec<PoseTopic>,
    /// Where goals go.
    pub goal_topic: String,
    /// The goal's `header.frame_id`.
    pub goal_frame: String,
    /// A pose older than this (against the run's clock) is stale, ms.
    pub max_age_ms: u64,
    /// A topic silent this long is reported (the robot's peer may be gone), ms.
    pub silence_ms: u64,
    /// A step larger than this between two poses of a stream is a jump, m.
    pub max_jump_m: f64,
    /// A rotation larger than this between two poses is a jump, rad.
    pub max_jump_rad: f64,
    /// Type hashes by type name, overriding Jazzy's
    /// (`"nav_msgs/msg/Odometry" = "RIHS01_..."`).
    pub type_hashes: std::collections::BTreeMap<String, String>,
    /// The zenoh session.
    pub zenoh: ZenohSessionParams,
}

/// The types the odometry node reads.
pub const POSE_TOPIC_TYPES: [&str; 2] = [
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
];

impl Default for OdometryParams {
    fn default() -> Self {
        Self {
            domain: 0,
            node_name: "rigcal_odometry".into(),
            topics: vec![
                PoseTopic {
                    topic: "/odom".into(),
                    ty: POSE_TOPIC_TYPES[0].into(),
                    output: "odom".into(),
                },
                PoseTopic {
                    topic: "/amcl_pose".into(),
                    ty: POSE_TOPIC_TYPES[1].into(),
                    output: "map".into(),
                },
            ],
            goal_topic: "/goal_pose".into(),
            goal_frame: "map".into(),
            max_age_ms: 500,
            silence_ms: 2000,
            max_jump_m: 0.5,
            max_jump_rad: 0.5,
            type_hashes: Default::default(),
            zenoh: ZenohSessionParams::default(),
        }
    }
}

impl Kind for OdometryParams {
    const MODES: &'static [Mode] = &[Mode::Live];
    const BUILD: Build = Build::ExecOnly {
        package: "rigcal-odometry",
    };
    const OUTPUTS: &'static [PortType] = &[PortType::Pose];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        match port {
            "goal" => Ok(&[PortType::Command]),
            _ => Err("accepts only a `goal` input (Command)"),
        }
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let p = |k: &str| format!("{}.params.{k}", node.id);
        if let Err(e) = self.zenoh.validate() {
            findings.bad_param(p("zenoh"), node.line, e);
        }
        if self.topics.is_empty() {
            findings.bad_param(p("topics"), node.line, "reads no topic");
        }
        for t in &self.topics {
            if !POSE_TOPIC_TYPES.contains(&t.ty.as_str()) {
                findings.bad_param(
                    p("topics"),
                    node.line,
                    format!(
                        "topic {}: type {:?} is not one of {}",
                        t.topic,
                        t.ty,
                        POSE_TOPIC_TYPES.join(", ")
                    ),
                );
            }
            if !matches!(t.output.as_str(), "odom" | "map") {
                findings.bad_param(
                    p("topics"),
                    node.line,
                    format!(
                        "topic {}: output {:?} must be \"odom\" or \"map\" (it is the pose's frame)",
                        t.topic, t.output
                    ),
                );
            } else if !node.outputs.iter().any(|o| o.name == t.output) {
                findings.bad_param(
                    p("topics"),
                    node.line,
                    format!(
                        "topic {} goes to output `{}`, which the node does not declare",
                        t.topic, t.output
                    ),
                );
            }
        }
        if !(self.max_jump_m > 0.0 && self.max_jump_rad > 0.0) {
            findings.bad_param(p("max_jump_m"), node.line, "jump limits must be positive");
        }
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&std::path::Path) -> std::path::PathBuf) {
        self.zenoh.resolve_paths(abs);
    }
}

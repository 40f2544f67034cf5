//! `replay`: publishes an MCAP recording or a folder of images on the same
//! topics the live sources use, paced by the recorded stamps or in lockstep
//! with the consumer's acknowledgements. Finishes on its own once the
//! recording is sent; replay mode only.
//!
//! A bag recorded elsewhere (a robot's own topics) replays through
//! `topics`, which maps each topic to a camera id or to a pose stream
//! (`"odom"`: wheel odometry, `"map"`: localization), e.g. `topics = {
//! "/camera/color/image_raw" = "rgb", "/odom" = "odom", "/amcl_pose" =
//! "map" }`; a pose stream no topic feeds comes from `/tf` (the transform
//! to `base_frame`). Without `topics` the recording's `/rigcal/` topics are
//! read, as always.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, Lifecycle, NodeView};
use crate::graph::GraphErrorKind;
use crate::model::{Mode, PortType};

/// The pose stream names a `topics` entry may map to: wheel odometry and
/// localization (the `odom` and `map` frames of `rigcal_messages::PoseFrame`).
pub const POSE_STREAMS: [&str; 2] = ["odom", "map"];

/// The default `base_frame`: the robot base's tf frame.
pub const DEFAULT_BASE_FRAME: &str = "base_link";

fn default_base_frame(s: &str) -> bool {
    s == DEFAULT_BASE_FRAME
}

/// The id of registered depth frames: a replay output of this name carries
/// the recording's depth stream, not a camera's images.
pub const DEPTH_STREAM: &str = "depth";

/// How replay paces what it publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Pace {
    /// By the recorded stamps, scaled by `speed`.
    #[default]
    Recorded,
    /// One message at a time: the next goes out once the consumer on the
    /// `ack` input acknowledged the previous one (resent on timeout, so a
    /// restarted consumer loses nothing). Deterministic.
    Lockstep,
}

/// The `params` of a replay node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayParams {
    /// An MCAP recording, or a folder of images.
    pub source: PathBuf,
    /// Folder sources: camera id -> file-name pattern (`*` wildcard), e.g.
    /// `left = "left*.jpg"`. Files are taken in name order.
    pub cameras: BTreeMap<String, String>,
    /// Folder sources: an optional poses file (JSON lines of `Pose` fields).
    pub poses: Option<PathBuf>,
    /// Recorded stamps or lockstep.
    pub pace: Pace,
    /// Playback speed factor for `pace = "recorded"`.
    pub speed: f64,
    /// Folder sources: stamp step between consecutive images, ms.
    pub frame_interval_ms: u64,
    /// Lockstep: resend a message when no acknowledgement came in this time.
    pub ack_timeout_ms: u64,
    /// Wait at most this long for every output's consumers to connect.
    pub connect_timeout_ms: u64,
    /// At least this much wall time between two messages, in either pace
    /// (emulates a camera's rate in lockstep runs; 0: as fast as allowed).
    pub min_interval_ms: u64,
    /// MCAP bags recorded elsewhere: topic -> camera id, or -> `"odom"` /
    /// `"map"` (a pose stream). Only these topics (and `/tf`, for a pose
    /// stream none of them feeds) are read; empty: the `/rigcal/` topics.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub topics: BTreeMap<String, String>,
    /// With `topics`: the tf frame of the robot base, whose transforms from
    /// `odom` and `map` on `/tf` are the base poses.
    #[serde(skip_serializing_if = "default_base_frame")]
    pub base_frame: String,
}

impl Default for ReplayParams {
    fn default() -> Self {
        Self {
            source: PathBuf::new(),
            cameras: BTreeMap::new(),
            poses: None,
            pace: Pace::Recorded,
            speed: 1.0,
            frame_interval_ms: 100,
            ack_timeout_ms: 3_000,
            connect_timeout_ms: 10_000,
            min_interval_ms: 0,
            topics: BTreeMap::new(),
            base_frame: DEFAULT_BASE_FRAME.to_string(),
        }
    }
}

impl Kind for ReplayParams {
    const MODES: &'static [Mode] = &[Mode::Replay];
    const LIFECYCLE: Lifecycle = Lifecycle::FinishesOnItsOwn;
    const OUTPUTS: &'static [PortType] = &[
        PortType::Frame,
        PortType::Corners,
        PortType::Pose,
        PortType::LiftState,
        PortType::Command,
    ];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        if port == "ack" {
            Ok(&[PortType::Ack])
        } else {
            Err("accepts only an `ack` input (Ack)")
        }
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let id = node.id;
        let line = node.line;
        // A Frame output is a camera's, or the registered depth stream
        // (`depth`, recorded under that id).
        for o in node.outputs {
            if o.spec.ty == PortType::Frame
                && !node.cameras.contains(&o.name)
                && o.name != DEPTH_STREAM
            {
                findings.unknown_camera(node, format!("{id}.{}", o.name), o.line, &o.name);
            }
        }
        if !node.has_output(PortType::Frame) && !node.has_output(PortType::Corners) {
            findings.missing_port(node, "output", PortType::Frame);
        }
        if self.pace == Pace::Lockstep {
            match node.inputs.iter().find(|p| p.ty == PortType::Ack) {
                None => findings.push(
                    format!("{id}.ack"),
                    line,
                    GraphErrorKind::MissingPort {
                        port: "input (pace = \"lockstep\" waits for acknowledgements)",
                        ty: PortType::Ack,
                    },
                ),
                Some(ack) => {
                    // In lockstep every message waits for its
                    // acknowledgement, so what goes past the detector must
                    // reach the acknowledging node itself.
                    for o in node.outputs.iter().filter(|o| {
                        matches!(
                            o.spec.ty,
                            PortType::Pose | PortType::LiftState | PortType::Command
                        )
                    }) {
                        if !node.read_by(&ack.from_node, &o.name) {
                            findings.bad_param(
                                format!("{id}.{}", o.name),
                                o.line,
                                format!(
                                    "in lockstep each {} waits for its acknowledgement, but `{}` (which sends the acks) does not read this output",
                                    o.spec.ty, ack.from_node
                                ),
                            );
                        }
                    }
                }
            }
        }
        if self.source.as_os_str().is_empty() {
            findings.bad_param(
                format!("{id}.params.source"),
                line,
                "`source` (an MCAP file or a folder of images) is required",
            );
        }
        if let Some(poses) = &self.poses {
            let message = if self.source.extension().is_some_and(|e| e == "mcap") {
                Some("a poses file goes beside a folder of images; a recording carries its own poses".to_string())
            } else if !node.has_output(PortType::Pose) {
                Some(format!(
                    "{} needs a Pose output to be sent on",
                    poses.display()
                ))
            } else {
                None
            };
            if let Some(message) = message {
                findings.bad_param(format!("{id}.params.poses"), line, message);
            }
        }
        if !(self.speed.is_finite() && self.speed > 0.0) {
            findings.bad_param(
                format!("{id}.params.speed"),
                line,
                format!("speed must be positive, got {}", self.speed),
            );
        }
        for cam in self.cameras.keys() {
            if !node.cameras.contains(cam) {
                findings.unknown_camera(node, format!("{id}.params.cameras.{cam}"), line, cam);
            }
        }
        self.check_topics(node, findings);
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        self.source = abs(&self.source);
        self.poses = self.poses.as_deref().map(abs);
    }
}

impl ReplayParams {
    /// `topics`: each target a pose stream or a configured camera, and no
    /// stream fed by two topics. (A folder `source` with `topics` is the
    /// replay node's error: whether a path is a bag is known only there.)
    fn check_topics(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let (id, line) = (node.id, node.line);
        let mut by_target: BTreeMap<&str, &str> = BTreeMap::new();
        for (topic, target) in &self.topics {
            let key = format!("{id}.params.topics.\"{topic}\"");
            if !POSE_STREAMS.contains(&target.as_str()) && !node.cameras.contains(target) {
                findings.unknown_camera(node, key.clone(), line, target);
            }
            if let Some(other) = by_target.insert(target, topic) {
                findings.bad_param(
                    key.clone(),
                    line,
                    format!("\"{other}\" already maps to {target:?}; each camera or pose stream takes one topic"),
                );
            }
        }
        if self.base_frame.is_empty() {
            findings.bad_param(
                format!("{id}.params.base_frame"),
                line,
                "`base_frame` (the tf frame of the robot base) is empty",
            );
        }
    }
}

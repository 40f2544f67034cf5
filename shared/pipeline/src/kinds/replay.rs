//! `replay`: publishes an MCAP recording or a folder of images on the same
//! topics the live sources use, paced by the recorded stamps or in lockstep
//! with the consumer's acknowledgements. Finishes on its own once the
//! recording is sent; replay mode only.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, Lifecycle, NodeView};
use crate::graph::GraphErrorKind;
use crate::model::{Mode, PortType};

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
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        self.source = abs(&self.source);
        self.poses = self.poses.as_deref().map(abs);
    }
}

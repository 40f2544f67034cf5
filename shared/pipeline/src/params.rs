//! Typed `params` of every node kind. Defaults live in `impl Default`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::model::NodeKind;

/// The parameters of one node, by kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum NodeParams {
    Replay(ReplayParams),
    Detector(DetectorParams),
    Solver(SolverParams),
    Publisher(PublisherParams),
    Recorder(RecorderParams),
}

impl NodeParams {
    /// Parses a node's `params` table as the kind's struct.
    pub(crate) fn from_table(kind: NodeKind, table: toml::Table) -> Result<Self, String> {
        let value = toml::Value::Table(table);
        let r = match kind {
            NodeKind::Replay => value.try_into().map(Self::Replay),
            NodeKind::Detector => value.try_into().map(Self::Detector),
            NodeKind::Solver => value.try_into().map(Self::Solver),
            NodeKind::Publisher => value.try_into().map(Self::Publisher),
            NodeKind::Recorder => value.try_into().map(Self::Recorder),
        };
        r.map_err(|e: toml::de::Error| e.message().trim().to_string())
    }
}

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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Camera model: brown5 | brown8 | kb4 (as `rigcal calibrate --model`).
    pub model: String,
    pub fix_k3: bool,
    /// Solve a camera once it has this many accepted views (None: at the end
    /// of the recording only).
    pub target_views: Option<usize>,
    /// Views need at least this many corners to be accepted.
    pub min_corners: usize,
    /// The camera whose base extrinsic is estimated directly and against
    /// which the others' camera-to-camera poses are given; a `Frame` input
    /// (Depth16) is depth registered to it. Default: the first of
    /// `[[cameras]]`.
    pub reference: Option<String>,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            model: "brown5".into(),
            fix_k3: false,
            target_views: None,
            min_corners: 6,
            reference: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PublisherParams {
    /// Where result files go; default: the run's `out_dir`.
    pub out_dir: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderParams {
    /// The MCAP file to write; default: `<out_dir>/recording.mcap`.
    pub path: Option<PathBuf>,
}

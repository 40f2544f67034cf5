//! The typed structs `pipeline.toml` is parsed into.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use toml::Spanned;

use crate::kinds::{NodeKind, NodeParams};
use crate::scene::SceneConfig;

/// Whether the pipeline runs on live sources or on a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// `mode = "live"`: sources read live devices.
    Live,
    /// `mode = "replay"`: sources read a recording.
    Replay,
    /// `mode = "sim"`: a simulated robot, lift rig and camera stand in for
    /// the hardware, on the runtime's (possibly faster) clock.
    Sim,
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Live => "live",
            Self::Replay => "replay",
            Self::Sim => "sim",
        })
    }
}

/// What the launcher does when a node exits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never restart; a failure of a required node fails the run.
    Never,
    /// Restart after a non-zero exit or a signal (with backoff).
    #[default]
    OnFailure,
    /// Restart after any exit until the run is over.
    Always,
}

/// The message type of a port; each names one wire type of `rigcal_messages`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PortType {
    /// `FrameHeader` in the user header, pixels as the `[u8]` payload.
    Frame,
    /// `Corners`.
    Corners,
    /// `Pose`.
    Pose,
    /// `LiftState`.
    LiftState,
    /// `Command`.
    Command,
    /// `ResultHeader` in the user header, the document as the `[u8]` payload.
    CalibrationResult,
    /// `Ack`.
    Ack,
}

impl PortType {
    /// Every port type.
    pub const ALL: [PortType; 7] = [
        Self::Frame,
        Self::Corners,
        Self::Pose,
        Self::LiftState,
        Self::Command,
        Self::CalibrationResult,
        Self::Ack,
    ];

    /// Variable-size payloads need an explicit `max_bytes`.
    pub const fn is_slice(self) -> bool {
        matches!(self, Self::Frame | Self::CalibrationResult)
    }
    /// The name `pipeline.toml` uses (`type = "Frame"`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Frame => "Frame",
            Self::Corners => "Corners",
            Self::Pose => "Pose",
            Self::LiftState => "LiftState",
            Self::Command => "Command",
            Self::CalibrationResult => "CalibrationResult",
            Self::Ack => "Ack",
        }
    }
}

impl fmt::Display for PortType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPipeline {
    /// `[pipeline]`: name and mode.
    pub pipeline: PipelineSection,
    #[serde(default)]
    pub runtime: RuntimeSection,
    /// `[board]`.
    pub board: Spanned<BoardSpec>,
    /// `[[cameras]]`.
    pub cameras: Spanned<Vec<CameraSpec>>,
    /// The robot calibration scene (rig geometry, nominal mount, noise).
    #[serde(default)]
    pub scene: Option<Spanned<SceneConfig>>,
    /// `[nodes.<id>]`.
    pub nodes: BTreeMap<String, RawNode>,
}

/// `[pipeline]`: what the pipeline is called and how it runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineSection {
    /// The pipeline's name (`[pipeline] name`).
    pub name: String,
    /// Whether it runs on live sources or on a recording.
    pub mode: Mode,
}

/// How the launcher runs the pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeSection {
    /// Prefix of every iceoryx2 resource of this pipeline (shared memory in
    /// `/dev/shm`, files in the root). `RIGCAL_IOX2_PREFIX` overrides it.
    pub iceoryx2_prefix: String,
    /// Directory of iceoryx2's node and service files; `RIGCAL_IOX2_ROOT`
    /// overrides it. Relative paths are relative to the pipeline file.
    pub iceoryx2_root: PathBuf,
    /// Where results go (`rigcal run --out` overrides it).
    pub out_dir: PathBuf,
    /// How long a node may take to report ready.
    pub ready_timeout_ms: u64,
    /// How long nodes get to stop after Ctrl-C before they are killed.
    pub grace_ms: u64,
    /// First restart delay; doubles per restart of the same node.
    pub restart_backoff_ms: u64,
    /// How fast the run's clock goes against the wall: 1 is real time; a
    /// simulated pipeline (`mode = "sim"`) may run faster (e.g. 20).
    pub clock_rate: f64,
}

impl Default for RuntimeSection {
    fn default() -> Self {
        Self {
            iceoryx2_prefix: "rigcal_".into(),
            iceoryx2_root: PathBuf::from("/tmp/rigcal-iceoryx2"),
            out_dir: PathBuf::from("out"),
            ready_timeout_ms: 10_000,
            grace_ms: 3_000,
            restart_backoff_ms: 100,
            clock_rate: 1.0,
        }
    }
}

/// The calibration board as written in the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardSpec {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side, metres.
    pub square_m: f64,
}

impl BoardSpec {
    /// Rejects a board no detector or solve can use (fewer than 2x2 inner
    /// corners, more than a `Corners` message holds, a square that is not a
    /// positive length).
    pub fn validate(&self) -> Result<(), String> {
        if self.cols < 2 || self.rows < 2 {
            return Err(format!(
                "a board needs at least 2x2 inner corners, got {}x{}",
                self.cols, self.rows
            ));
        }
        if self.cols.saturating_mul(self.rows) > MAX_BOARD_CORNERS {
            return Err(format!(
                "{}x{} inner corners exceed the {MAX_BOARD_CORNERS} a Corners message holds",
                self.cols, self.rows
            ));
        }
        if !(self.square_m.is_finite() && self.square_m > 0.0) {
            return Err(format!(
                "the square size must be a positive number of metres, got {}",
                self.square_m
            ));
        }
        Ok(())
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        self.cols as usize * self.rows as usize
    }
}

/// The largest board a Corners message carries.
pub const MAX_BOARD_CORNERS: u32 = 256;

/// One camera of the rig (`[[cameras]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// The id (`[[cameras]] id`, or the node's key in `[nodes]`).
    pub id: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawNode {
    /// `kind = "..."`.
    pub kind: Spanned<NodeKind>,
    /// `exec`: the executable, instead of `rigcal-<kind>`.
    pub exec: Option<String>,
    /// `modes`: the modes the node runs in (default: all its kind supports).
    pub modes: Option<Spanned<Vec<Mode>>>,
    #[serde(default)]
    pub restart: RestartPolicy,
    /// `max_restarts` (default 5).
    pub max_restarts: Option<u32>,
    /// `required` (default true): whether its failure fails the run.
    pub required: Option<bool>,
    /// CPUs the node's process may run on (its affinity).
    pub cpus: Option<Spanned<Vec<u32>>>,
    /// `SCHED_FIFO` priority, 1 to 99.
    pub rt_priority: Option<Spanned<u8>>,
    /// `params`, parsed by the kind.
    pub params: Option<Spanned<toml::Table>>,
    #[serde(default)]
    pub inputs: BTreeMap<String, Spanned<RawInput>>,
    #[serde(default)]
    pub outputs: BTreeMap<String, Spanned<OutputSpec>>,
}

/// How an edge travels: `transport` on an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// Shared memory on this host (the default).
    #[default]
    Iceoryx2,
    /// Over zenoh: the launcher bridges the edge (iceoryx2 -> zenoh on the
    /// producer's side, zenoh -> iceoryx2 on the consumer's), so the two
    /// ends may run on different hosts.
    Zenoh,
}

/// An input as written: `port = "node/output"`, or
/// `port = { from = "node/output", transport = "zenoh", endpoint = "tcp/HOST:PORT", zenoh = { ... } }`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct RawInput {
    /// `node/output`.
    pub from: String,
    /// How the edge travels.
    pub transport: Transport,
    /// The bridged edge's zenoh endpoint (the producer's side listens on
    /// it, the consumer's side connects to it).
    pub endpoint: Option<String>,
    /// Further zenoh session settings of both sides (TLS, access control).
    pub zenoh: Option<crate::kinds::zenoh_session::ZenohSessionParams>,
}

impl<'de> Deserialize<'de> for RawInput {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Table {
            from: String,
            #[serde(default)]
            transport: Transport,
            endpoint: Option<String>,
            zenoh: Option<crate::kinds::zenoh_session::ZenohSessionParams>,
        }
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = RawInput;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("\"node/output\" or a table { from = \"node/output\", transport = \"zenoh\", endpoint = \"tcp/HOST:PORT\" }")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<RawInput, E> {
                Ok(RawInput {
                    from: v.to_string(),
                    transport: Transport::Iceoryx2,
                    endpoint: None,
                    zenoh: None,
                })
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<RawInput, A::Error> {
                let t = Table::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
                Ok(RawInput {
                    from: t.from,
                    transport: t.transport,
                    endpoint: t.endpoint,
                    zenoh: t.zenoh,
                })
            }
        }
        d.deserialize_any(V)
    }
}

/// One output port and its iceoryx2 QoS, all explicit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// `type`: the message type the port carries.
    #[serde(rename = "type")]
    pub ty: PortType,
    /// Largest payload in bytes (Frame: stride x height; CalibrationResult:
    /// the JSON document). Required for those, rejected for fixed-size types.
    pub max_bytes: Option<u64>,
    /// Samples each subscriber buffers before the oldest is dropped.
    pub queue_depth: usize,
    /// Subscribers the service admits (at least the number of consumers).
    pub subscribers: usize,
    /// Samples a late subscriber receives on connect.
    #[serde(default)]
    pub history: usize,
}

/// A validated pipeline.
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// The file it came from (for messages).
    pub path: PathBuf,
    /// Directory relative paths are resolved against.
    pub base_dir: PathBuf,
    /// The exact text that was parsed (recordings embed it).
    pub text: String,
    /// The name (of the pipeline, or of the output port).
    pub name: String,
    /// Whether it runs on live sources or on a recording.
    pub mode: Mode,
    /// `[runtime]`.
    pub runtime: RuntimeSection,
    /// The board, validated.
    pub board: BoardSpec,
    /// The cameras, in file order.
    pub cameras: Vec<CameraSpec>,
    /// The `[scene]` section, validated ([`SceneConfig::validate`]).
    pub scene: Option<SceneConfig>,
    /// Every node of the file, active or not, in file (alphabetical) order.
    pub nodes: Vec<Node>,
    /// Indices into `nodes` of the active nodes, producers first.
    pub(crate) order: Vec<usize>,
}

impl Pipeline {
    /// Active node ids in start order (producers before consumers; feedback
    /// edges such as acknowledgements do not count).
    pub fn start_order(&self) -> Vec<&str> {
        self.order
            .iter()
            .map(|&i| self.nodes[i].id.as_str())
            .collect()
    }

    /// Active nodes in start order.
    pub fn active_nodes(&self) -> impl Iterator<Item = &Node> {
        self.order.iter().map(|&i| &self.nodes[i])
    }

    /// The node `id`, active or not.
    pub fn node(&self, id: &str) -> Option<&Node> {
        self.nodes.iter().find(|n| n.id == id)
    }

    pub(crate) fn node_mut(&mut self, id: &str) -> Option<&mut Node> {
        self.nodes.iter_mut().find(|n| n.id == id)
    }

    /// Resolves a path of the file against its directory.
    pub fn resolve_path(&self, p: &std::path::Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

/// A validated node.
#[derive(Debug, Clone)]
pub struct Node {
    /// The id (`[[cameras]] id`, or the node's key in `[nodes]`).
    pub id: String,
    /// The node's kind.
    pub kind: NodeKind,
    /// The node's executable: `exec` from the file, or `rigcal-<kind>`.
    pub exec: String,
    /// True when the file names `exec`; otherwise the launcher may run the
    /// node inside its own multi-call binary (`rigcal run --node KIND`).
    pub exec_from_file: bool,
    /// The modes the node runs in.
    pub modes: Vec<Mode>,
    /// Whether it runs in the pipeline's mode.
    pub active: bool,
    /// What the launcher does when it exits.
    pub restart: RestartPolicy,
    /// Restarts before the launcher gives up.
    pub max_restarts: u32,
    /// Whether its failure fails the run.
    pub required: bool,
    /// CPUs the node may run on; `None`: the launcher's own.
    pub cpus: Option<Vec<u32>>,
    /// `SCHED_FIFO` priority; `None`: the normal (fair) class.
    pub rt_priority: Option<u8>,
    /// Its typed params.
    pub params: NodeParams,
    /// Its inputs, resolved against their producers.
    pub inputs: Vec<Input>,
    /// Its outputs.
    pub outputs: Vec<Output>,
    /// The active nodes whose server it reaches outside the ports (a lift
    /// bridge's simulated rig; see [`crate::kinds::Kind::reaches`]): they
    /// start before it, and the launcher stops it before them.
    pub services: Vec<String>,
    /// Line of the node's `kind` key.
    pub line: usize,
}

/// A validated input port: `port = "from_node/from_output"`.
#[derive(Debug, Clone, PartialEq)]
pub struct Input {
    /// The port's name in the node.
    pub port: String,
    /// The producing node.
    pub from_node: String,
    /// The producer's output.
    pub from_output: String,
    /// The message type.
    pub ty: PortType,
    /// Line of the port in the file.
    pub line: usize,
    /// `Some` when the edge goes over zenoh (`transport = "zenoh"`).
    pub zenoh: Option<ZenohEdge>,
}

/// A bridged edge's zenoh side.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohEdge {
    /// The endpoint the producer's bridge listens on and the consumer's
    /// bridge connects to (`tcp/127.0.0.1:7450`).
    pub endpoint: String,
    /// Further session settings of both bridges (TLS, access control).
    pub session: crate::kinds::zenoh_session::ZenohSessionParams,
}

/// A validated output port of a node.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// The port's name in the node.
    pub name: String,
    /// Type and QoS.
    pub spec: OutputSpec,
    /// Line of the port in the file.
    pub line: usize,
}

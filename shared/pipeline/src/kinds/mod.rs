//! The node kinds this build knows, each one self-contained unit.
//!
//! Contract: a kind is a module of this directory holding its typed `params`
//! struct (serde, `Default`, strict) and an `impl Kind` for it: the modes it
//! runs in, its lifecycle (finishes on its own or is a service), how it is
//! built (inside the multi-call `rigcal` binary or only as its own
//! executable), the input and output types its ports accept, and a `check`
//! of its params and required ports against the graph. The generic graph
//! rules (references resolve, types agree, modes agree, nothing dangles,
//! subscriber counts, cycles) live in `graph.rs` and call into the kind.
//!
//! Key design decision: adding a kind is its module here, one line in the
//! [`kinds!`] list below, and its node crate (`nodes/<kind>`, binary
//! `rigcal-<kind>`): nothing else in the workspace names kinds. The list
//! generates [`NodeKind`] and [`NodeParams`], so the name in
//! `pipeline.toml`, the params type and the contract cannot drift apart.

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::graph::GraphErrorKind;
use crate::model::{Input, Mode, Output, PortType};

pub mod capture;
pub mod detector;
pub mod lift;
pub mod odometry;
pub mod publisher;
pub mod recorder;
pub mod replay;
pub mod ros2_publisher;
pub mod sequencer;
pub mod sim_camera;
pub mod sim_rig;
pub mod sim_robot;
pub mod solver;
pub mod zenoh_bridge;
pub mod zenoh_session;

/// Whether a node ends by itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lifecycle {
    /// Ends when its work is done (replay: the recording sent; publisher:
    /// every camera's result written). The run is over when all of these
    /// have exited successfully.
    FinishesOnItsOwn,
    /// Runs until the launcher stops it (detector, solver, recorder, device
    /// drivers).
    Service,
}

/// How a kind's process is built and started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Build {
    /// Linked into the multi-call `rigcal` binary (`rigcal run --node
    /// KIND`), and also built as `rigcal-<kind>`.
    MultiCall,
    /// Only its own executable `rigcal-<kind>`, built from the crate
    /// `package`: the kind pulls heavy dependencies (zenoh, V4L2 bindings)
    /// that building `rigcal` must not compile.
    ExecOnly {
        /// The cargo package that builds `rigcal-<kind>`.
        package: &'static str,
    },
}

/// The contract of one node kind, implemented by its params struct.
pub trait Kind:
    Default + Clone + PartialEq + fmt::Debug + Serialize + DeserializeOwned + Sized
{
    /// Modes a node of this kind can run in.
    const MODES: &'static [Mode] = &[Mode::Live, Mode::Replay, Mode::Sim];
    /// Whether it ends by itself.
    const LIFECYCLE: Lifecycle = Lifecycle::Service;
    /// How it is built.
    const BUILD: Build = Build::MultiCall;
    /// The types its outputs may carry (empty: it has no outputs).
    const OUTPUTS: &'static [PortType];

    /// The types input port `port` accepts, or, when the kind has no such
    /// port, a phrase saying which inputs it accepts ("accepts only an `ack`
    /// input (Ack)").
    fn input_types(port: &str) -> Result<&'static [PortType], &'static str>;

    /// The kind's own rules, checked on an active node once its ports are
    /// resolved: params, required ports, params that depend on ports.
    fn check(&self, node: &NodeView<'_>, findings: &mut Findings);

    /// Makes the params' paths absolute (`abs` resolves against the
    /// pipeline file's directory).
    fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        let _ = abs;
    }

    /// The address the node serves other nodes on outside its ports (the
    /// simulated rig's HTTP), if any: its clients start after it and stop
    /// before it.
    fn serves(&self) -> Option<std::net::SocketAddr> {
        None
    }

    /// The `(host, port)` servers its params reach outside its ports (the
    /// lift bridge's rig): a node of the pipeline serving one of them is
    /// started before it and stopped after it.
    fn reaches(&self) -> Vec<(String, u16)> {
        Vec::new()
    }
}

/// What a kind's [`Kind::check`] sees of its node and the graph.
pub struct NodeView<'a> {
    /// The node's id.
    pub id: &'a str,
    /// Line of the node's `kind` key.
    pub line: usize,
    /// The resolved inputs.
    pub inputs: &'a [Input],
    /// The outputs.
    pub outputs: &'a [Output],
    /// The ids of `[[cameras]]`.
    pub cameras: &'a BTreeSet<String>,
    /// Whether the pipeline has a `[scene]`.
    pub has_scene: bool,
    /// Every node's id and resolved inputs (to ask who reads what).
    pub(crate) graph: &'a [(&'a str, &'a [Input])],
}

impl NodeView<'_> {
    /// Whether some input carries `ty`.
    pub fn has_input(&self, ty: PortType) -> bool {
        self.inputs.iter().any(|p| p.ty == ty)
    }

    /// Whether some output carries `ty`.
    pub fn has_output(&self, ty: PortType) -> bool {
        self.outputs.iter().any(|o| o.spec.ty == ty)
    }

    /// Whether node `consumer` has an input reading this node's `output`.
    pub fn read_by(&self, consumer: &str, output: &str) -> bool {
        self.graph
            .iter()
            .filter(|(id, _)| *id == consumer)
            .flat_map(|(_, inputs)| inputs.iter())
            .any(|i| i.from_node == self.id && i.from_output == output)
    }

    /// The camera ids, for messages.
    pub fn camera_list(&self) -> Vec<String> {
        self.cameras.iter().cloned().collect()
    }
}

/// The errors a check found.
#[derive(Debug, Default)]
pub struct Findings {
    pub(crate) errors: Vec<(String, usize, GraphErrorKind)>,
}

impl Findings {
    /// One error about `subject` (`node`, `node.port`, `node.params.key`)
    /// at `line`.
    pub fn push(&mut self, subject: impl Into<String>, line: usize, kind: GraphErrorKind) {
        self.errors.push((subject.into(), line, kind));
    }

    /// A bad parameter value.
    pub fn bad_param(
        &mut self,
        subject: impl Into<String>,
        line: usize,
        message: impl Into<String>,
    ) {
        self.push(
            subject,
            line,
            GraphErrorKind::BadParams {
                message: message.into(),
            },
        );
    }

    /// A port the node must have and lacks (`port`: "input", "output", ...).
    pub fn missing_port(&mut self, node: &NodeView<'_>, port: &'static str, ty: PortType) {
        self.push(node.id, node.line, GraphErrorKind::MissingPort { port, ty });
    }

    /// A camera id that is not in `[[cameras]]`.
    pub fn unknown_camera(
        &mut self,
        node: &NodeView<'_>,
        subject: String,
        line: usize,
        camera: &str,
    ) {
        self.push(
            subject,
            line,
            GraphErrorKind::UnknownCamera {
                camera: camera.to_string(),
                known: node.camera_list(),
            },
        );
    }
}

/// "outputs Frame, Corners or Pose" / "has no outputs".
pub(crate) fn outputs_phrase(types: &[PortType]) -> String {
    let names: Vec<&str> = types.iter().map(|t| t.name()).collect();
    match names.split_last() {
        None => "has no outputs".into(),
        Some((last, [])) => format!("outputs {last}"),
        Some((last, rest)) => format!("outputs {} or {last}", rest.join(", ")),
    }
}

/// Generates [`NodeKind`] and [`NodeParams`] from the one list of kinds.
macro_rules! kinds {
    ($($(#[doc = $doc:literal])* $variant:ident = $name:literal => $params:ty),+ $(,)?) => {
        /// The node kinds this build knows; see the [module docs](self).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum NodeKind {
            $($(#[doc = $doc])* $variant,)+
        }

        /// The typed `params` of one node, by kind.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "kind")]
        pub enum NodeParams {
            $($(#[doc = $doc])* #[serde(rename = $name)] $variant($params),)+
        }

        impl NodeKind {
            /// Every kind, in the order of the list.
            pub const ALL: &'static [NodeKind] = &[$(NodeKind::$variant),+];
            const NAMES: &'static [&'static str] = &[$($name),+];

            /// The kind's name in `pipeline.toml`.
            pub const fn name(self) -> &'static str {
                match self { $(NodeKind::$variant => $name,)+ }
            }
            /// Modes a node of this kind can run in.
            pub fn supported_modes(self) -> &'static [Mode] {
                match self { $(NodeKind::$variant => <$params as Kind>::MODES,)+ }
            }
            /// Whether a node of this kind ends by itself.
            pub fn lifecycle(self) -> Lifecycle {
                match self { $(NodeKind::$variant => <$params as Kind>::LIFECYCLE,)+ }
            }
            /// How the kind is built.
            pub fn build(self) -> Build {
                match self { $(NodeKind::$variant => <$params as Kind>::BUILD,)+ }
            }
            /// The types its outputs may carry.
            pub fn output_types(self) -> &'static [PortType] {
                match self { $(NodeKind::$variant => <$params as Kind>::OUTPUTS,)+ }
            }
            /// The types input `port` accepts (see [`Kind::input_types`]).
            pub fn input_types(self, port: &str) -> Result<&'static [PortType], &'static str> {
                match self { $(NodeKind::$variant => <$params as Kind>::input_types(port),)+ }
            }
            /// The kind of a name.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|k| k.name() == name)
            }
            /// Parses a node's `params` table as the kind's struct.
            pub(crate) fn parse_params(self, table: toml::Table) -> Result<NodeParams, String> {
                let value = toml::Value::Table(table);
                let r = match self {
                    $(NodeKind::$variant => value.try_into::<$params>().map(NodeParams::$variant),)+
                };
                r.map_err(|e: toml::de::Error| e.message().trim().to_string())
            }
            /// The kind's default params.
            pub(crate) fn default_params(self) -> NodeParams {
                match self { $(NodeKind::$variant => NodeParams::$variant(<$params>::default()),)+ }
            }
        }

        impl NodeParams {
            /// The kind these params belong to.
            pub fn kind(&self) -> NodeKind {
                match self { $(NodeParams::$variant(_) => NodeKind::$variant,)+ }
            }
            pub(crate) fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
                match self { $(NodeParams::$variant(p) => p.check(node, findings),)+ }
            }
            pub(crate) fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
                match self { $(NodeParams::$variant(p) => p.resolve_paths(abs),)+ }
            }
            /// See [`Kind::serves`].
            pub fn serves(&self) -> Option<std::net::SocketAddr> {
                match self { $(NodeParams::$variant(p) => p.serves(),)+ }
            }
            /// See [`Kind::reaches`].
            pub fn reaches(&self) -> Vec<(String, u16)> {
                match self { $(NodeParams::$variant(p) => p.reaches(),)+ }
            }
        }
    };
}

kinds! {
    /// Publishes a recording or a folder of images on the live topics.
    Replay = "replay" => replay::ReplayParams,
    /// Finds the board's corners in frames.
    Detector = "detector" => detector::DetectorParams,
    /// Intrinsics, camera-to-camera and camera-to-base from corners, poses,
    /// lift states and depth.
    Solver = "solver" => solver::SolverParams,
    /// Writes every result to files.
    Publisher = "publisher" => publisher::PublisherParams,
    /// Taps topics into an MCAP recording.
    Recorder = "recorder" => recorder::RecorderParams,
    /// Drives the on-robot procedure: goals, lift moves, captures, verdicts.
    Sequencer = "sequencer" => sequencer::SequencerParams,
    /// A simulated mobile base (sim mode).
    SimRobot = "sim-robot" => sim_robot::SimRobotParams,
    /// Simulated cameras rendering the board (sim mode).
    SimCamera = "sim-camera" => sim_camera::SimCameraParams,
    /// Drives the lift rig over HTTP and publishes its state.
    Lift = "lift" => lift::LiftParams,
    /// The simulated lift rig: the rig's HTTP contract on the run's clock.
    SimRig = "sim-rig" => sim_rig::SimRigParams,
    /// Live V4L2 cameras (color, IR, depth of one RGB-D unit).
    Capture = "capture" => capture::CaptureParams,
    /// The robot's ROS 2 odometry and localization in, goals out (zenoh).
    Odometry = "odometry" => odometry::OdometryParams,
    /// Each camera's result to ROS 2: latched CameraInfo and `/tf_static` (zenoh).
    Ros2Publisher = "ros2-publisher" => ros2_publisher::Ros2PublisherParams,
    /// The producer's half of an edge over zenoh (iceoryx2 to zenoh).
    ZenohTx = "zenoh-tx" => zenoh_bridge::ZenohTxParams,
    /// The consumer's half of an edge over zenoh (zenoh to iceoryx2).
    ZenohRx = "zenoh-rx" => zenoh_bridge::ZenohRxParams,
}

impl NodeKind {
    /// The executable of this kind: `rigcal-<kind>`.
    pub fn default_exec(self) -> String {
        format!("rigcal-{}", self.name())
    }
}

impl fmt::Display for NodeKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for NodeKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for NodeKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Self::from_name(&name).ok_or_else(|| serde::de::Error::unknown_variant(&name, Self::NAMES))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_and_params() {
        for &k in NodeKind::ALL {
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
            assert_eq!(serde_json::from_str::<NodeKind>(&json).unwrap(), k);
            let params = k.default_params();
            assert_eq!(params.kind(), k);
            let p = serde_json::to_value(&params).unwrap();
            assert_eq!(p["kind"], k.name());
            assert_eq!(serde_json::from_value::<NodeParams>(p).unwrap(), params);
            assert_eq!(k.parse_params(toml::Table::new()).unwrap(), params);
        }
        let err = serde_json::from_str::<NodeKind>("\"lidar\"").unwrap_err();
        assert!(err.to_string().contains("unknown variant `lidar`"), "{err}");
    }

    #[test]
    fn the_ends_of_the_run_finish_on_their_own() {
        let finishing: Vec<&str> = NodeKind::ALL
            .iter()
            .filter(|k| k.lifecycle() == Lifecycle::FinishesOnItsOwn)
            .map(|k| k.name())
            .collect();
        // The sources that end (a recording, the procedure) and the sink.
        assert_eq!(finishing, ["replay", "publisher", "sequencer"]);
    }

    #[test]
    fn outputs_phrases_read_as_english() {
        use PortType::*;
        assert_eq!(outputs_phrase(&[]), "has no outputs");
        assert_eq!(outputs_phrase(&[Corners]), "outputs Corners");
        assert_eq!(
            outputs_phrase(&[Frame, Pose, Ack]),
            "outputs Frame, Pose or Ack"
        );
    }
}

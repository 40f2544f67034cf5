//! What a node process receives: its section of the pipeline, resolved
//! against the graph and the run (service names, QoS of both ends, absolute
//! paths, the run's iceoryx2 isolation). The launcher writes it as JSON and
//! passes `--config FILE`; tests build it in memory.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::kinds::{NodeKind, NodeParams};
use crate::model::*;
use crate::scene::SceneConfig;

/// The iceoryx2 isolation of one run: every resource it creates is named with
/// `prefix` and lives under `root` (plus `/dev/shm/<prefix>*`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Iceoryx2Isolation {
    /// Prefix of every resource name.
    pub prefix: String,
    /// Directory of iceoryx2's node and service files.
    pub root: PathBuf,
}

/// Where one run of a pipeline lives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunContext {
    /// Unique per `rigcal run`; a restarted node sees the same id.
    pub run_id: String,
    /// Where results go.
    pub out_dir: PathBuf,
    /// Scratch space of the run (journals, resolved configs): `<out>/.run`.
    pub run_dir: PathBuf,
    /// The run's iceoryx2 isolation.
    pub iceoryx2: Iceoryx2Isolation,
    /// The run's clock: every node takes its time from it.
    #[serde(default)]
    pub clock: crate::Clock,
    /// What the run reads, for its results' provenance.
    #[serde(default)]
    pub inputs: RunInputs,
}

/// The files a run reads, for its results' provenance (the solver hashes
/// them into calibration.json's `provenance`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunInputs {
    /// The pipeline file the run follows, as given to `rigcal run` (or the
    /// default `pipeline.toml`); none when the run follows a session
    /// folder's own pipeline, which its recording carries.
    #[serde(default)]
    pub pipeline: Option<PathBuf>,
    /// The recordings the run's replay nodes play, as the files read (a
    /// session folder as its `session.mcap`).
    #[serde(default)]
    pub recordings: Vec<PathBuf>,
}

/// A port of a node, with the service it maps to and the QoS both ends use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolvedPort {
    /// The port's name in the node (`left`, `corners`, ...).
    pub port: String,
    /// `node/output` of the producer (for outputs: this node's own).
    pub producer: String,
    /// The iceoryx2 service name; its event service is `<service>/event`.
    pub service: String,
    /// The message type.
    pub ty: PortType,
    /// Largest payload, bytes (0 for fixed-size types).
    pub max_bytes: u64,
    /// Samples each subscriber buffers.
    pub queue_depth: usize,
    /// Subscribers the service admits.
    pub subscribers: usize,
    /// Samples a late subscriber receives on connect.
    pub history: usize,
    /// Active node inputs that read this output (a producer waits for them
    /// to connect before it sends what they must not miss).
    pub consumers: usize,
}

/// Everything one node process needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolvedNode {
    /// `[pipeline] name`.
    pub pipeline_name: String,
    /// The pipeline file's text (recordings embed it).
    pub pipeline_text: String,
    /// This node's id.
    pub node_id: String,
    /// This node's kind.
    pub kind: NodeKind,
    /// The pipeline's mode.
    pub mode: Mode,
    /// Its params, paths made absolute.
    pub params: NodeParams,
    /// The board.
    pub board: BoardSpec,
    /// The camera ids of `[[cameras]]`, in file order.
    pub cameras: Vec<String>,
    /// The pipeline's `[scene]`, when it has one.
    #[serde(default)]
    pub scene: Option<SceneConfig>,
    /// Its inputs.
    pub inputs: Vec<ResolvedPort>,
    /// Its outputs.
    pub outputs: Vec<ResolvedPort>,
    /// The run it belongs to.
    pub run: RunContext,
}

impl ResolvedNode {
    /// The input `port`.
    pub fn input(&self, port: &str) -> Option<&ResolvedPort> {
        self.inputs.iter().find(|p| p.port == port)
    }
    /// The output `port`.
    pub fn output(&self, port: &str) -> Option<&ResolvedPort> {
        self.outputs.iter().find(|p| p.port == port)
    }
    /// The JSON the launcher writes for the node (`--config NODE.json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a resolved node always serializes")
    }
    /// Reads what [`ResolvedNode::to_json`] wrote.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}

/// The iceoryx2 service name of `node/output`.
pub fn service_name(node: &str, output: &str) -> String {
    format!("rigcal/{node}/{output}")
}

fn port(pipeline: &Pipeline, node: &str, o: &Output, port: &str) -> ResolvedPort {
    let consumers = pipeline
        .active_nodes()
        .flat_map(|n| &n.inputs)
        .filter(|i| i.from_node == node && i.from_output == o.name)
        .count();
    ResolvedPort {
        consumers,
        port: port.to_string(),
        producer: format!("{node}/{}", o.name),
        service: service_name(node, &o.name),
        ty: o.spec.ty,
        max_bytes: o.spec.max_bytes.unwrap_or(0),
        queue_depth: o.spec.queue_depth,
        subscribers: o.spec.subscribers,
        history: o.spec.history,
    }
}

impl Pipeline {
    /// The resolved section of node `id` for `run`; `None` if no such node.
    pub fn resolve_node(&self, id: &str, run: &RunContext) -> Option<ResolvedNode> {
        let node = self.node(id)?;
        let inputs = node
            .inputs
            .iter()
            .filter_map(|i| {
                let producer = self.node(&i.from_node)?;
                let out = producer.outputs.iter().find(|o| o.name == i.from_output)?;
                Some(port(self, &producer.id, out, &i.port))
            })
            .collect();
        let outputs = node
            .outputs
            .iter()
            .map(|o| port(self, &node.id, o, &o.name))
            .collect();
        let mut params = node.params.clone();
        let abs = |p: &Path| self.resolve_path(p);
        params.resolve_paths(&abs);
        Some(ResolvedNode {
            pipeline_name: self.name.clone(),
            pipeline_text: self.text.clone(),
            node_id: node.id.clone(),
            kind: node.kind,
            mode: self.mode,
            params,
            board: self.board,
            cameras: self.cameras.iter().map(|c| c.id.clone()).collect(),
            scene: self.scene.clone(),
            inputs,
            outputs,
            run: run.clone(),
        })
    }

    /// `rigcal run --recording PATH`: points the (one) active replay node at
    /// another source.
    pub fn override_recording(&mut self, path: &Path) -> Result<(), String> {
        let replays: Vec<String> = self
            .active_nodes()
            .filter(|n| n.kind == NodeKind::Replay)
            .map(|n| n.id.clone())
            .collect();
        match replays.as_slice() {
            [one] => {
                let node = self.node_mut(one).expect("listed above");
                if let NodeParams::Replay(p) = &mut node.params {
                    p.source = path.to_path_buf();
                }
                Ok(())
            }
            [] => Err(format!(
                "--recording needs a replay node, and {} has none active in {} mode",
                self.path.display(),
                self.mode
            )),
            many => Err(format!(
                "--recording is ambiguous: {} has {} replay nodes ({})",
                self.path.display(),
                many.len(),
                many.join(", ")
            )),
        }
    }
}

//! Graph validation: the one function that decides whether a pipeline is
//! sound. It collects every error it finds instead of stopping at the first,
//! so `rigcal check` shows a whole miswiring at once.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

use toml::Spanned;

use crate::kinds::{outputs_phrase, Findings, NodeKind, NodeParams, NodeView};
use crate::line_col;
use crate::model::*;

/// One thing wrong with the graph, at `line` of the file, about `subject`
/// (`node.port`, `node` or a top-level key).
#[derive(Debug, Clone, PartialEq)]
pub struct GraphError {
    /// What the error is about: `node.port`, `node.params.key`, `node` or a top-level key.
    pub subject: String,
    /// Line of the file.
    pub line: usize,
    /// What is wrong.
    pub kind: GraphErrorKind,
}

/// What is wrong with a node's ports or the wiring between nodes.
#[derive(Debug, Clone, PartialEq)]
pub enum GraphErrorKind {
    /// An input that is not `node/output`.
    BadInputRef {
        /// What the file says.
        value: String,
    },
    /// An input naming a node that does not exist.
    UnknownNode {
        /// The named node.
        node: String,
        /// The nodes there are.
        known: Vec<String>,
    },
    /// An input naming an output its producer does not have.
    UnknownOutput {
        /// The producer.
        node: String,
        /// The named output.
        output: String,
        /// The producer's outputs.
        known: Vec<String>,
    },
    /// The producer's type is not one the port accepts.
    TypeMismatch {
        /// What the port accepts.
        expected: Vec<PortType>,
        /// What the producer sends.
        got: PortType,
        /// `node/output` of the producer.
        producer: String,
    },
    /// An active node reads a producer that does not run in this mode.
    ModeMismatch {
        /// The producer.
        producer: String,
        /// The pipeline's mode.
        mode: Mode,
    },
    /// The kind cannot run in a mode the node lists (or the pipeline's).
    KindNotInMode {
        /// The node's kind.
        kind: NodeKind,
        /// The mode.
        mode: Mode,
    },
    /// The node's `modes` leave out the pipeline's mode.
    NodeNotInMode {
        /// The pipeline's mode.
        mode: Mode,
    },
    /// An output no active node reads.
    Dangling,
    /// An output admits fewer subscribers than read it.
    TooFewSubscribers {
        /// `subscribers` in the file.
        declared: usize,
        /// Active inputs reading it.
        consumers: usize,
    },
    /// A QoS value that must be at least 1.
    BadQos {
        /// Which (`queue_depth`, `subscribers`).
        what: &'static str,
    },
    /// A variable-size output without `max_bytes`.
    MissingMaxBytes {
        /// Its type.
        ty: PortType,
    },
    /// A fixed-size output with `max_bytes`.
    UnneededMaxBytes {
        /// Its type.
        ty: PortType,
    },
    /// A port the kind requires is missing.
    MissingPort {
        /// Which port ("input", "output (exactly one)", ...).
        port: &'static str,
        /// Its type.
        ty: PortType,
    },
    /// A port the kind does not have.
    UnexpectedPort {
        /// What the kind accepts, as a phrase ("outputs Corners").
        accepts: String,
    },
    /// A bad `params` value (or one that contradicts the ports).
    BadParams {
        /// Why.
        message: String,
    },
    /// A bad `[board]`.
    BadBoard {
        /// Why.
        message: String,
    },
    /// A bad `[[cameras]]` entry.
    BadCamera {
        /// Why.
        message: String,
    },
    /// A bad `[scene]`, or one missing where robot inputs need it.
    BadScene {
        /// Why.
        message: String,
    },
    /// A camera id that is not in `[[cameras]]`.
    UnknownCamera {
        /// The id used.
        camera: String,
        /// The ids of `[[cameras]]`.
        known: Vec<String>,
    },
    /// The graph has a cycle (acknowledgements excepted).
    Cycle {
        /// The nodes on it, first repeated at the end.
        path: Vec<String>,
    },
    /// An id with characters outside a-z, 0-9, `_`, `-`.
    BadId,
    /// No node runs in the pipeline's mode.
    NoNodes,
}

impl fmt::Display for GraphError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use GraphErrorKind::*;
        write!(f, "{}: ", self.subject)?;
        let names = |v: &[String]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        match &self.kind {
            BadInputRef { value } => write!(f, "input {value:?} must name a producer as \"node/output\""),
            UnknownNode { node, known } => write!(f, "input names node `{node}`, which does not exist (nodes: {})", names(known)),
            UnknownOutput { node, output, known } => write!(f, "input names `{node}/{output}`, but node `{node}` has no output `{output}` (its outputs: {})", names(known)),
            TypeMismatch { expected, got, producer } => write!(
                f,
                "types disagree: `{producer}` produces {got}, but this port accepts {}",
                expected.iter().map(|t| t.name()).collect::<Vec<_>>().join(" or ")
            ),
            ModeMismatch { producer, mode } => write!(f, "its producer `{producer}` does not run in {mode} mode"),
            KindNotInMode { kind, mode } => write!(f, "a {kind} node cannot run in {mode} mode"),
            NodeNotInMode { mode } => write!(f, "`modes` does not include the pipeline's mode ({mode}); remove the node or add the mode"),
            Dangling => write!(f, "output dangles: no active node reads it"),
            TooFewSubscribers { declared, consumers } => write!(f, "declares {declared} subscriber(s) but {consumers} node input(s) read it"),
            BadQos { what } => write!(f, "{what} must be at least 1"),
            MissingMaxBytes { ty } => write!(f, "a {ty} output needs `max_bytes` (its largest payload)"),
            UnneededMaxBytes { ty } => write!(f, "a {ty} output has a fixed size; remove `max_bytes`"),
            MissingPort { port, ty } => write!(f, "needs a{} {ty} {port}", if ty.name().starts_with(['A', 'E', 'I', 'O', 'U']) { "n" } else { "" }),
            UnexpectedPort { accepts } => write!(f, "this node kind {accepts}"),
            BadParams { message } => write!(f, "bad params: {message}"),
            BadBoard { message } => write!(f, "{message}"),
            BadCamera { message } => write!(f, "{message}"),
            BadScene { message } => write!(f, "{message}"),
            UnknownCamera { camera, known } => write!(f, "camera `{camera}` is not in [[cameras]] ({})", names(known)),
            Cycle { path } => write!(f, "the graph has a cycle: {}", path.join(" -> ")),
            BadId => write!(f, "ids may hold only a-z, 0-9, '_' and '-', and start with a letter"),
            NoNodes => write!(f, "no node runs in this mode"),
        }
    }
}

struct Ctx<'a> {
    text: &'a str,
    errors: Vec<GraphError>,
}

impl Ctx<'_> {
    fn line<T>(&self, s: &Spanned<T>) -> usize {
        line_col(self.text, s.span().start).0
    }
    fn push(&mut self, subject: impl Into<String>, line: usize, kind: GraphErrorKind) {
        self.errors.push(GraphError {
            subject: subject.into(),
            line,
            kind,
        });
    }
}

/// The zenoh side of an input, checked: `endpoint` is required with
/// `transport = "zenoh"` and meaningless without it.
fn zenoh_edge(raw: &crate::model::RawInput) -> Result<Option<ZenohEdge>, String> {
    match raw.transport {
        Transport::Iceoryx2 => {
            if raw.endpoint.is_some() || raw.zenoh.is_some() {
                return Err(
                    "`endpoint` and `zenoh` belong to an input with transport = \"zenoh\"".into(),
                );
            }
            Ok(None)
        }
        Transport::Zenoh => {
            let Some(endpoint) = raw.endpoint.clone() else {
                return Err("transport = \"zenoh\" needs `endpoint = \"tcp/HOST:PORT\"` (the producer's side listens on it, the consumer's side connects)".into());
            };
            let session = raw.zenoh.clone().unwrap_or_default();
            let mut probe = session.clone();
            probe.listen.push(endpoint.clone());
            probe.validate()?;
            Ok(Some(ZenohEdge { endpoint, session }))
        }
    }
}

fn valid_id(id: &str) -> bool {
    id.starts_with(|c: char| c.is_ascii_lowercase())
        && id.len() <= 32
        && id
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-')
}

pub(crate) fn validate(
    raw: RawPipeline,
    text: &str,
    path: &Path,
) -> Result<Pipeline, Vec<GraphError>> {
    let mut cx = Ctx {
        text,
        errors: Vec::new(),
    };
    let mode = raw.pipeline.mode;

    // The clock: faster than real time only where nothing real is driven.
    let rate = raw.runtime.clock_rate;
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) || (mode != Mode::Sim && rate != 1.0) {
        let line = text
            .lines()
            .position(|l| l.trim_start().starts_with("clock_rate"))
            .map_or(1, |i| i + 1);
        cx.errors.push(GraphError {
            subject: "runtime.clock_rate".into(),
            line,
            kind: GraphErrorKind::BadScene {
                message: format!(
                    "[runtime] clock_rate = {rate}: must be 1 outside mode = \"sim\", and in (0, 1000] there"
                ),
            },
        });
    }

    // Board and cameras.
    let board = *raw.board.get_ref();
    let board_line = cx.line(&raw.board);
    if let Err(message) = board.validate() {
        let subject = if message.contains("square") {
            "board.square_m"
        } else {
            "board"
        };
        cx.push(subject, board_line, GraphErrorKind::BadBoard { message });
    }
    let cameras_line = cx.line(&raw.cameras);
    let cameras = raw.cameras.into_inner();
    let mut camera_ids = BTreeSet::new();
    for c in &cameras {
        if !valid_id(&c.id) {
            cx.push(
                format!("cameras.{}", c.id),
                cameras_line,
                GraphErrorKind::BadId,
            );
        }
        if c.id == crate::DEPTH_STREAM {
            cx.push(
                format!("cameras.{}", c.id),
                cameras_line,
                GraphErrorKind::BadCamera {
                    message: format!(
                        "camera id `{}` is reserved for the registered depth stream",
                        crate::DEPTH_STREAM
                    ),
                },
            );
        }
        if !camera_ids.insert(c.id.clone()) {
            cx.push(
                format!("cameras.{}", c.id),
                cameras_line,
                GraphErrorKind::BadCamera {
                    message: "camera id appears twice".into(),
                },
            );
        }
    }
    if cameras.is_empty() {
        cx.push(
            "cameras",
            cameras_line,
            GraphErrorKind::BadCamera {
                message: "list at least one camera".into(),
            },
        );
    }

    // The scene: its own strict parse happened above; here its meaning.
    let scene_line = raw.scene.as_ref().map(|s| cx.line(s));
    let scene = raw.scene.map(Spanned::into_inner);
    if let (Some(sc), Some(line)) = (&scene, scene_line) {
        if let Err(message) = sc.validate() {
            cx.push(
                "scene",
                line,
                GraphErrorKind::BadScene {
                    message: format!("[scene]: {message}"),
                },
            );
        }
        if let Some(b) = &sc.board {
            if (b.cols, b.rows) != (board.cols, board.rows) || b.square_m != board.square_m {
                cx.push(
                    "scene.board",
                    line,
                    GraphErrorKind::BadScene {
                        message: format!(
                            "{}x{} with {} m squares contradicts [board] ({}x{}, {} m); leave it out or make them agree",
                            b.cols, b.rows, b.square_m, board.cols, board.rows, board.square_m
                        ),
                    },
                );
            }
        }
    }

    // Nodes, one by one.
    let mut nodes = Vec::new();
    let mut bad_params = BTreeSet::new();
    for (id, rn) in &raw.nodes {
        let line = cx.line(&rn.kind);
        let kind = *rn.kind.get_ref();
        if !valid_id(id) {
            cx.push(id.clone(), line, GraphErrorKind::BadId);
        }
        let modes = match &rn.modes {
            Some(m) => m.get_ref().clone(),
            None => kind.supported_modes().to_vec(),
        };
        let mode_line = rn.modes.as_ref().map_or(line, |m| cx.line(m));
        for m in &modes {
            if !kind.supported_modes().contains(m) {
                cx.push(
                    format!("{id}.modes"),
                    mode_line,
                    GraphErrorKind::KindNotInMode { kind, mode: *m },
                );
            }
        }
        let active = modes.contains(&mode);
        if !active && rn.modes.is_none() {
            // A kind that cannot run in this mode and did not say so.
            cx.push(
                id.clone(),
                line,
                GraphErrorKind::KindNotInMode { kind, mode },
            );
        }
        let (params_table, params_line) = match &rn.params {
            Some(p) => (p.get_ref().clone(), cx.line(p)),
            None => (toml::Table::new(), line),
        };
        let params = match kind.parse_params(params_table) {
            Ok(p) => p,
            Err(message) => {
                cx.push(
                    format!("{id}.params"),
                    params_line,
                    GraphErrorKind::BadParams { message },
                );
                bad_params.insert(id.clone());
                // Keep the node (with default params) so its ports still
                // resolve and one bad key does not cascade into more errors.
                kind.default_params()
            }
        };
        if let Some(c) = &rn.cpus {
            if c.get_ref().is_empty() || c.get_ref().iter().any(|&cpu| cpu >= 1024) {
                cx.push(
                    format!("{id}.cpus"),
                    cx.line(c),
                    GraphErrorKind::BadParams {
                        message: format!(
                            "cpus must list at least one CPU, each below 1024, got {:?}",
                            c.get_ref()
                        ),
                    },
                );
            }
        }
        if let Some(p) = &rn.rt_priority {
            if !(1..=99).contains(p.get_ref()) {
                cx.push(
                    format!("{id}.rt_priority"),
                    cx.line(p),
                    GraphErrorKind::BadParams {
                        message: format!(
                            "rt_priority is a SCHED_FIFO priority, 1 to 99, got {}",
                            p.get_ref()
                        ),
                    },
                );
            }
        }
        let mut outputs = Vec::new();
        let accepted = kind.output_types();
        for (name, spec) in &rn.outputs {
            let oline = cx.line(spec);
            let s = spec.get_ref().clone();
            let subject = format!("{id}.{name}");
            if !valid_id(name) {
                cx.push(subject.clone(), oline, GraphErrorKind::BadId);
            }
            if !accepted.contains(&s.ty) {
                cx.push(
                    subject.clone(),
                    oline,
                    GraphErrorKind::UnexpectedPort {
                        accepts: outputs_phrase(accepted),
                    },
                );
            }
            if s.queue_depth == 0 {
                cx.push(
                    subject.clone(),
                    oline,
                    GraphErrorKind::BadQos {
                        what: "queue_depth",
                    },
                );
            }
            if s.subscribers == 0 {
                cx.push(
                    subject.clone(),
                    oline,
                    GraphErrorKind::BadQos {
                        what: "subscribers",
                    },
                );
            }
            match (s.ty.is_slice(), s.max_bytes) {
                (true, None) | (true, Some(0)) => cx.push(
                    subject.clone(),
                    oline,
                    GraphErrorKind::MissingMaxBytes { ty: s.ty },
                ),
                (false, Some(_)) => cx.push(
                    subject.clone(),
                    oline,
                    GraphErrorKind::UnneededMaxBytes { ty: s.ty },
                ),
                _ => {}
            }
            outputs.push(Output {
                name: name.clone(),
                spec: s,
                line: oline,
            });
        }
        nodes.push((id.clone(), rn, kind, modes, active, params, outputs, line));
    }

    // Inputs: resolve against the producers.
    let by_id: BTreeMap<&str, usize> = nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.0.as_str(), i))
        .collect();
    let node_names: Vec<String> = nodes.iter().map(|n| n.0.clone()).collect();
    let mut consumers: BTreeMap<(String, String), usize> = BTreeMap::new();
    let mut all_inputs = Vec::new();
    for (id, rn, kind, _, active, _, _, _) in &nodes {
        let mut inputs = Vec::new();
        for (port, raw) in &rn.inputs {
            let iline = cx.line(raw);
            let subject = format!("{id}.{port}");
            let from = &raw.get_ref().from;
            let zenoh = match zenoh_edge(raw.get_ref()) {
                Ok(z) => z,
                Err(message) => {
                    cx.push(subject, iline, GraphErrorKind::BadParams { message });
                    continue;
                }
            };
            let Some((pn, po)) = from.split_once('/') else {
                cx.push(
                    subject,
                    iline,
                    GraphErrorKind::BadInputRef {
                        value: from.clone(),
                    },
                );
                continue;
            };
            let Some(&pi) = by_id.get(pn) else {
                cx.push(
                    subject,
                    iline,
                    GraphErrorKind::UnknownNode {
                        node: pn.into(),
                        known: node_names.clone(),
                    },
                );
                continue;
            };
            let producer = &nodes[pi];
            let Some(out) = producer.6.iter().find(|o| o.name == po) else {
                let known = producer.6.iter().map(|o| o.name.clone()).collect();
                cx.push(
                    subject,
                    iline,
                    GraphErrorKind::UnknownOutput {
                        node: pn.into(),
                        output: po.into(),
                        known,
                    },
                );
                continue;
            };
            match kind.input_types(port) {
                Err(accepts) => cx.push(
                    subject.clone(),
                    iline,
                    GraphErrorKind::UnexpectedPort {
                        accepts: accepts.to_string(),
                    },
                ),
                Ok(acc) if !acc.contains(&out.spec.ty) => cx.push(
                    subject.clone(),
                    iline,
                    GraphErrorKind::TypeMismatch {
                        expected: acc.to_vec(),
                        got: out.spec.ty,
                        producer: from.clone(),
                    },
                ),
                _ => {}
            }
            if *active && !producer.4 {
                cx.push(
                    subject.clone(),
                    iline,
                    GraphErrorKind::ModeMismatch {
                        producer: pn.into(),
                        mode,
                    },
                );
            }
            if *active {
                *consumers
                    .entry((pn.to_string(), po.to_string()))
                    .or_default() += 1;
            }
            inputs.push(Input {
                port: port.clone(),
                from_node: pn.into(),
                from_output: po.into(),
                ty: out.spec.ty,
                line: iline,
                zenoh,
            });
        }
        all_inputs.push(inputs);
    }

    // Each kind's own rules: params, required ports, params that depend on
    // ports.
    let graph: Vec<(&str, &[Input])> = nodes
        .iter()
        .zip(&all_inputs)
        .map(|(n, inputs)| (n.0.as_str(), inputs.as_slice()))
        .collect();
    for (i, (id, _, _, _, active, params, outputs, line)) in nodes.iter().enumerate() {
        if !active {
            continue;
        }
        if !bad_params.contains(id) {
            let view = NodeView {
                id,
                line: *line,
                inputs: &all_inputs[i],
                outputs,
                cameras: &camera_ids,
                has_scene: scene.is_some(),
                graph: &graph,
            };
            let mut findings = Findings::default();
            params.check(&view, &mut findings);
            for (subject, line, kind) in findings.errors {
                cx.push(subject, line, kind);
            }
        }
        // Outputs: consumers and subscriber counts.
        for o in outputs {
            let n = consumers
                .get(&(id.clone(), o.name.clone()))
                .copied()
                .unwrap_or(0);
            if n == 0 {
                cx.push(format!("{id}.{}", o.name), o.line, GraphErrorKind::Dangling);
            } else if o.spec.subscribers < n {
                cx.push(
                    format!("{id}.{}", o.name),
                    o.line,
                    GraphErrorKind::TooFewSubscribers {
                        declared: o.spec.subscribers,
                        consumers: n,
                    },
                );
            }
        }
    }

    // Start order: producers first; Ack and Command edges are feedback (the
    // sequencer commands the nodes it listens to) and do not order.
    let active: Vec<usize> = (0..nodes.len()).filter(|&i| nodes[i].4).collect();
    if active.is_empty() && !nodes.is_empty() {
        cx.push("nodes", 1, GraphErrorKind::NoNodes);
    }
    // A node reaching another's server outside the ports (the lift bridge
    // and the simulated camera reach the simulated rig over HTTP) starts
    // after it, and the launcher stops it first.
    let services: Vec<Vec<usize>> = nodes
        .iter()
        .map(|n| {
            let reaches = n.5.reaches();
            active
                .iter()
                .copied()
                .filter(|&s| {
                    nodes[s].5.serves().is_some_and(|addr| {
                        reaches
                            .iter()
                            .any(|(host, port)| serves_at(addr, host, *port))
                    })
                })
                .collect()
        })
        .collect();
    let order = topo_order(
        &nodes.iter().map(|n| n.0.clone()).collect::<Vec<_>>(),
        &active,
        &all_inputs,
        &services,
        &by_id,
    )
    .unwrap_or_else(|cycle| {
        let line = nodes[by_id[cycle[0].as_str()]].7;
        cx.push(
            cycle[0].clone(),
            line,
            GraphErrorKind::Cycle { path: cycle },
        );
        Vec::new()
    });

    if !cx.errors.is_empty() {
        cx.errors.sort_by_key(|e| e.line);
        return Err(cx.errors);
    }
    let service_ids: Vec<Vec<String>> = services
        .iter()
        .map(|s| s.iter().map(|&i| nodes[i].0.clone()).collect())
        .collect();
    let mut out_nodes = Vec::new();
    for (((id, rn, kind, modes, active, params, outputs, line), inputs), services) in
        nodes.into_iter().zip(all_inputs).zip(service_ids)
    {
        out_nodes.push(Node {
            id,
            kind,
            exec: rn.exec.clone().unwrap_or_else(|| kind.default_exec()),
            exec_from_file: rn.exec.is_some(),
            modes,
            active,
            restart: rn.restart,
            max_restarts: rn.max_restarts.unwrap_or(5),
            required: rn.required.unwrap_or(true),
            cpus: rn.cpus.as_ref().map(|c| c.get_ref().clone()),
            rt_priority: rn.rt_priority.as_ref().map(|p| *p.get_ref()),
            params,
            inputs,
            outputs,
            services,
            line,
        });
    }
    Ok(Pipeline {
        path: path.to_path_buf(),
        base_dir: path
            .parent()
            .map(|p| {
                if p.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    p
                }
            })
            .unwrap_or(Path::new("."))
            .to_path_buf(),
        text: text.to_string(),
        name: raw.pipeline.name,
        mode,
        runtime: raw.runtime,
        board,
        cameras,
        scene,
        nodes: out_nodes,
        order,
    })
    .map(bridge_zenoh_edges)
}

/// Every active input with `transport = "zenoh"` becomes a bridged edge:
/// the producer's output feeds a `zenoh-tx-<consumer>-<port>` node that
/// listens on the input's endpoint, and the input reads the `out` output
/// of a `zenoh-rx-<consumer>-<port>` node that connects to it (the
/// producer's QoS), so the launcher runs the bridges as ordinary nodes.
fn bridge_zenoh_edges(mut p: Pipeline) -> Pipeline {
    use crate::kinds::zenoh_bridge::{ZenohRxParams, ZenohTxParams};
    let mut tx_after: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    let mut rx_before: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    let mut added = Vec::new();
    let base = p.nodes.len();
    for ni in 0..p.nodes.len() {
        if !p.nodes[ni].active {
            continue;
        }
        for ii in 0..p.nodes[ni].inputs.len() {
            let inp = p.nodes[ni].inputs[ii].clone();
            let Some(edge) = inp.zenoh.clone() else {
                continue;
            };
            let consumer = p.nodes[ni].id.clone();
            let Some(pi) = p.nodes.iter().position(|n| n.id == inp.from_node) else {
                continue;
            };
            let producer = &p.nodes[pi];
            let Some(out) = producer.outputs.iter().find(|o| o.name == inp.from_output) else {
                continue;
            };
            // The pipeline's name is free text; node and port ids are
            // already plain, so only the name is made a plain key chunk.
            let mut name: String = p
                .name
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect();
            if name.is_empty() {
                name = "pipeline".into();
            }
            let key = format!(
                "rigcal/{name}/{}/{}/{consumer}/{}",
                inp.from_node, inp.from_output, inp.port
            );
            let mut tx_session = edge.session.clone();
            tx_session.listen.push(edge.endpoint.clone());
            let mut rx_session = edge.session.clone();
            rx_session.connect.push(edge.endpoint.clone());
            let bridge = |kind: NodeKind, id: String, params: NodeParams| Node {
                exec: kind.default_exec(),
                id,
                kind,
                exec_from_file: false,
                modes: producer.modes.clone(),
                active: true,
                restart: RestartPolicy::OnFailure,
                max_restarts: 5,
                required: true,
                cpus: None,
                rt_priority: None,
                params,
                inputs: Vec::new(),
                outputs: Vec::new(),
                services: Vec::new(),
                line: inp.line,
            };
            let mut tx = bridge(
                NodeKind::ZenohTx,
                format!("zenoh-tx-{consumer}-{}", inp.port),
                NodeParams::ZenohTx(ZenohTxParams {
                    key: key.clone(),
                    zenoh: tx_session,
                }),
            );
            tx.inputs.push(Input {
                port: "in".into(),
                zenoh: None,
                ..inp.clone()
            });
            let mut rx = bridge(
                NodeKind::ZenohRx,
                format!("zenoh-rx-{consumer}-{}", inp.port),
                NodeParams::ZenohRx(ZenohRxParams {
                    key,
                    zenoh: rx_session,
                }),
            );
            rx.outputs.push(Output {
                name: "out".into(),
                spec: out.spec.clone(),
                line: out.line,
            });
            let rx_id = rx.id.clone();
            tx_after.entry(pi).or_default().push(base + added.len());
            added.push(tx);
            rx_before.entry(ni).or_default().push(base + added.len());
            added.push(rx);
            let input = &mut p.nodes[ni].inputs[ii];
            input.from_node = rx_id;
            input.from_output = "out".into();
        }
    }
    if added.is_empty() {
        return p;
    }
    p.nodes.extend(added);
    let mut order = Vec::new();
    for &i in &p.order {
        order.extend(rx_before.get(&i).into_iter().flatten());
        order.push(i);
        order.extend(tx_after.get(&i).into_iter().flatten());
    }
    p.order = order;
    p
}

/// Whether a server listening on `addr` is the one `host:port` reaches: the
/// same port, and the same IP (a loopback IP for `localhost`; any, for a
/// server on the unspecified address).
fn serves_at(addr: std::net::SocketAddr, host: &str, port: u16) -> bool {
    addr.port() == port
        && (addr.ip().is_unspecified()
            || host.parse::<std::net::IpAddr>().ok() == Some(addr.ip())
            || (host == "localhost" && addr.ip().is_loopback()))
}

fn topo_order(
    ids: &[String],
    active: &[usize],
    inputs: &[Vec<Input>],
    services: &[Vec<usize>],
    by_id: &BTreeMap<&str, usize>,
) -> Result<Vec<usize>, Vec<String>> {
    // 0 = unvisited, 1 = on stack, 2 = done. Depth-first over producers.
    let mut state = vec![0u8; ids.len()];
    let mut order = Vec::new();
    fn visit(
        i: usize,
        ids: &[String],
        inputs: &[Vec<Input>],
        services: &[Vec<usize>],
        by_id: &BTreeMap<&str, usize>,
        active: &[usize],
        state: &mut [u8],
        order: &mut Vec<usize>,
        stack: &mut Vec<usize>,
    ) -> Result<(), Vec<String>> {
        match state[i] {
            2 => return Ok(()),
            1 => {
                let start = stack.iter().position(|&s| s == i).unwrap_or(0);
                let mut path: Vec<String> =
                    stack[start..].iter().map(|&s| ids[s].clone()).collect();
                path.push(ids[i].clone());
                return Err(path);
            }
            _ => {}
        }
        state[i] = 1;
        stack.push(i);
        for inp in &inputs[i] {
            if matches!(inp.ty, PortType::Ack | PortType::Command) {
                continue;
            }
            if let Some(&p) = by_id.get(inp.from_node.as_str()) {
                if active.contains(&p) {
                    visit(p, ids, inputs, services, by_id, active, state, order, stack)?;
                }
            }
        }
        for &p in &services[i] {
            visit(p, ids, inputs, services, by_id, active, state, order, stack)?;
        }
        stack.pop();
        state[i] = 2;
        order.push(i);
        Ok(())
    }
    let mut stack = Vec::new();
    for &i in active {
        visit(
            i, ids, inputs, services, by_id, active, &mut state, &mut order, &mut stack,
        )?;
    }
    Ok(order)
}

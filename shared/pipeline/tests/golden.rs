//! Golden pipeline cases: every `valid-*.toml` must load; every
//! `invalid-*.toml` must fail, and its error must name what the file's
//! `# expect:` lines say (the subject `node.port` and the reason) at the line
//! its `# line:` header gives.

use std::path::{Path, PathBuf};

fn cases(prefix: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/cases");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_str().unwrap().starts_with(prefix))
        .collect();
    v.sort();
    assert!(
        !v.is_empty(),
        "no {prefix}*.toml cases in {}",
        dir.display()
    );
    v
}

#[test]
fn valid_cases_load() {
    for path in cases("valid-") {
        let p = rigcal_pipeline::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(!p.start_order().is_empty(), "{}", path.display());
    }
}

#[test]
fn invalid_cases_name_their_error() {
    for path in cases("invalid-") {
        let text = std::fs::read_to_string(&path).unwrap();
        let expects: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("# expect: "))
            .collect();
        let line: usize = text
            .lines()
            .find_map(|l| l.strip_prefix("# line: "))
            .unwrap_or_else(|| panic!("{} lacks a `# line:` header", path.display()))
            .parse()
            .unwrap();
        assert!(
            !expects.is_empty(),
            "{} lacks `# expect:` lines",
            path.display()
        );
        let err = match rigcal_pipeline::load(&path) {
            Ok(_) => panic!("{} loaded but must fail", path.display()),
            Err(e) => e,
        };
        let msg = err.to_string();
        for want in &expects {
            assert!(
                msg.contains(want),
                "{}: error does not name {want:?}:\n{msg}",
                path.display()
            );
        }
        let name = path.file_name().unwrap().to_str().unwrap();
        assert!(msg.contains(name), "error does not name the file: {msg}");
        let at = format!("{name}:{line}:");
        assert!(
            msg.contains(&at),
            "{}: error is not at line {line}:\n{msg}",
            path.display()
        );
    }
}

#[test]
fn graph_errors_are_all_reported_at_once() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/cases/valid-stereo-lockstep.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("replay/left", "replay/nope")
        .replace("queue_depth = 8", "queue_depth = 0");
    let err = rigcal_pipeline::parse(&text, Path::new("x.toml")).unwrap_err();
    let subjects: Vec<&str> = err
        .graph_errors()
        .iter()
        .map(|e| e.subject.as_str())
        .collect();
    assert!(subjects.contains(&"detector.left"), "{subjects:?}");
    assert!(subjects.contains(&"detector.corners"), "{subjects:?}");
    assert!(
        subjects.contains(&"replay.left"),
        "the orphaned output dangles too: {subjects:?}"
    );
}

#[test]
fn resolution_gives_both_ends_the_same_service_and_qos() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/cases/valid-stereo-lockstep.toml");
    let p = rigcal_pipeline::load(&path).unwrap();
    let run = rigcal_pipeline::RunContext {
        run_id: "r1".into(),
        out_dir: "/o".into(),
        run_dir: "/o/.run".into(),
        iceoryx2: rigcal_pipeline::Iceoryx2Isolation {
            prefix: "t_".into(),
            root: "/tmp/x".into(),
        },
        clock: Default::default(),
        inputs: Default::default(),
    };
    let det = p.resolve_node("detector", &run).unwrap();
    let rep = p.resolve_node("replay", &run).unwrap();
    let a = det.input("left").unwrap();
    let b = rep.output("left").unwrap();
    assert_eq!(a.service, b.service);
    assert_eq!(
        (a.max_bytes, a.queue_depth, a.subscribers),
        (b.max_bytes, b.queue_depth, b.subscribers)
    );
    let rigcal_pipeline::NodeParams::Replay(params) = &rep.params else {
        panic!()
    };
    assert!(params.source.is_absolute() || params.source.starts_with(path.parent().unwrap()));
    let back = rigcal_pipeline::ResolvedNode::from_json(&det.to_json()).unwrap();
    assert_eq!(back, det);
    assert_eq!(
        p.start_order(),
        ["replay", "detector", "solver", "publisher"]
    );
}

/// `transport = "zenoh"` on an input: the launcher's pipeline gets a tx half
/// after the producer (listening on the endpoint) and an rx half before the
/// consumer (connecting to it), and the consumer reads the rx half.
#[test]
fn a_zenoh_edge_becomes_two_bridge_nodes() {
    use rigcal_pipeline::NodeParams;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/cases/valid-zenoh-edge.toml");
    let p = rigcal_pipeline::load(&path).unwrap();
    let order = p.start_order();
    let at = |id: &str| {
        order
            .iter()
            .position(|n| *n == id)
            .unwrap_or_else(|| panic!("{id} not in {order:?}"))
    };
    assert!(at("detector") < at("zenoh-tx-solver-corners"), "{order:?}");
    assert!(at("zenoh-rx-solver-corners") < at("solver"), "{order:?}");
    let solver = p.node("solver").unwrap();
    assert_eq!(solver.inputs[0].from_node, "zenoh-rx-solver-corners");
    assert_eq!(solver.inputs[0].from_output, "out");
    let tx = p.node("zenoh-tx-solver-corners").unwrap();
    assert_eq!(tx.inputs[0].from_node, "detector");
    assert_eq!(tx.inputs[0].from_output, "corners");
    let (NodeParams::ZenohTx(txp), NodeParams::ZenohRx(rxp)) = (
        &tx.params,
        &p.node("zenoh-rx-solver-corners").unwrap().params,
    ) else {
        panic!("the bridges have the wrong params");
    };
    assert_eq!(txp.key, rxp.key);
    assert_eq!(txp.key, "rigcal/stereo/detector/corners/solver/corners");
    assert_eq!(txp.zenoh.listen, ["tcp/127.0.0.1:7450"]);
    assert_eq!(rxp.zenoh.connect, ["tcp/127.0.0.1:7450"]);
    assert!(
        !txp.zenoh.scouting && !rxp.zenoh.scouting,
        "scouting is off by default"
    );
    let rx = p.node("zenoh-rx-solver-corners").unwrap();
    assert_eq!(
        rx.outputs[0].spec,
        p.node("detector").unwrap().outputs[0].spec
    );
}

/// The simulated rig serves the lift bridge and the simulated camera over
/// HTTP, outside the ports: the graph knows them as its clients, so it
/// starts before them (and the launcher stops it after them); a lift
/// pointed at another address is no client of it.
#[test]
fn the_clients_of_a_simulated_rig_start_after_it() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipeline.sim.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let p = rigcal_pipeline::parse(&text, &path).unwrap();
    let order = p.start_order();
    let at = |id: &str| order.iter().position(|n| *n == id).unwrap();
    assert!(
        at("rig") < at("lift") && at("rig") < at("camera"),
        "{order:?}"
    );
    assert_eq!(p.node("lift").unwrap().services, ["rig"]);
    assert_eq!(p.node("camera").unwrap().services, ["rig"]);
    assert!(p.node("sequencer").unwrap().services.is_empty());

    let elsewhere = text.replace(
        "base_url = \"http://127.0.0.1:18080\"",
        "base_url = \"http://127.0.0.1:18081\"",
    );
    assert_ne!(elsewhere, text);
    let p = rigcal_pipeline::parse(&elsewhere, &path).unwrap();
    assert!(p.node("lift").unwrap().services.is_empty());
    let localhost = text.replace(
        "base_url = \"http://127.0.0.1:18080\"",
        "base_url = \"http://localhost:18080\"",
    );
    let p = rigcal_pipeline::parse(&localhost, &path).unwrap();
    assert_eq!(p.node("lift").unwrap().services, ["rig"]);
}

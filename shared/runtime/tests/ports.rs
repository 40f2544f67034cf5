//! Two nodes in one process, each with its own iceoryx2 node, talking over
//! real shared memory in an isolated prefix and root.

use std::time::{Duration, Instant};

use rigcal_messages::*;
use rigcal_pipeline::*;
use rigcal_runtime::{Runtime, RuntimeError, Wake};

fn isolation(tag: &str, root: &std::path::Path) -> Iceoryx2Isolation {
    Iceoryx2Isolation {
        prefix: format!("rct{}_{tag}_", std::process::id()),
        root: root.to_path_buf(),
    }
}

/// Removes the run's shared memory even when a test fails.
struct Sweep(Iceoryx2Isolation);
impl Drop for Sweep {
    fn drop(&mut self) {
        rigcal_runtime::remove_run_resources(&self.0);
    }
}

fn port(name: &str, ty: PortType, max_bytes: u64) -> ResolvedPort {
    ResolvedPort {
        port: name.into(),
        producer: format!("src/{name}"),
        service: format!("rigcal/src/{name}"),
        ty,
        max_bytes,
        queue_depth: 4,
        subscribers: 1,
        history: 0,
        consumers: 1,
    }
}

fn node(
    id: &str,
    iso: &Iceoryx2Isolation,
    inputs: Vec<ResolvedPort>,
    outputs: Vec<ResolvedPort>,
) -> ResolvedNode {
    ResolvedNode {
        mode: Mode::Replay,
        cameras: vec!["left".into()],
        inputs,
        outputs,
        ..rigcal_runtime::testing::resolved_node(
            id,
            NodeParams::Detector(DetectorParams::default()),
            rigcal_runtime::testing::run_context(&iso.root, iso.clone(), Default::default()),
        )
    }
}

#[test]
fn frames_travel_as_loaned_slices_and_wake_the_waitset() {
    let dir = tempfile::tempdir().unwrap();
    let iso = isolation("frames", dir.path());
    let _sweep = Sweep(iso.clone());
    let src = Runtime::open(node(
        "src",
        &iso,
        vec![],
        vec![port("left", PortType::Frame, 64)],
    ))
    .unwrap();
    let dst = Runtime::open(node(
        "dst",
        &iso,
        vec![port("left", PortType::Frame, 64)],
        vec![],
    ))
    .unwrap();
    let out = src.slice_output::<FrameHeader>("left").unwrap();
    let inp = dst.slice_input::<FrameHeader>("left").unwrap();
    assert_eq!(out.subscriber_count(), 1);

    // Nothing sent: the wait times out, bounded.
    let t = Instant::now();
    assert_eq!(
        dst.wait(&[inp.listener()], Duration::from_millis(50))
            .unwrap(),
        Wake::Timeout
    );
    assert!(t.elapsed() < Duration::from_secs(2));

    for seq in [0u64, 1, 3] {
        let h = FrameHeader::new(
            seq,
            seq * 10,
            CameraId::new("left").unwrap(),
            8,
            4,
            PixelFormat::Gray8,
        );
        out.send_with(h, h.payload_len(), |buf| {
            buf.iter_mut()
                .enumerate()
                .for_each(|(i, b)| *b = i as u8 + seq as u8)
        })
        .unwrap();
    }
    assert!(
        matches!(dst.wait(&[inp.listener()], Duration::from_secs(5)).unwrap(), Wake::Ready(v) if v == [0])
    );
    let mut got = Vec::new();
    while let Some(s) = inp.receive().unwrap() {
        assert_eq!(s.payload().len(), 32);
        assert_eq!(s.payload()[5], 5 + s.user_header().seq as u8);
        got.push(s.user_header().seq);
    }
    assert_eq!(got, [0, 1, 3]);
    // seq 2 never came: one drop, counted.
    assert_eq!(
        dst.stats()
            .dropped
            .load(std::sync::atomic::Ordering::Relaxed),
        1
    );

    // A payload over max_bytes is refused with the port named.
    let big = FrameHeader::new(
        4,
        0,
        CameraId::new("left").unwrap(),
        100,
        100,
        PixelFormat::Gray8,
    );
    let err = out
        .send_copy(big, &vec![0u8; 10_000])
        .unwrap_err()
        .to_string();
    assert!(err.contains("left") && err.contains("max_bytes"), "{err}");
}

#[test]
fn fixed_messages_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let iso = isolation("corners", dir.path());
    let _sweep = Sweep(iso.clone());
    let src = Runtime::open(node(
        "src",
        &iso,
        vec![],
        vec![port("c", PortType::Corners, 0)],
    ))
    .unwrap();
    let dst = Runtime::open(node(
        "dst",
        &iso,
        vec![port("c", PortType::Corners, 0)],
        vec![],
    ))
    .unwrap();
    let out = src.output::<Corners>("c").unwrap();
    let inp = dst.input::<Corners>("c").unwrap();
    let h = FrameHeader::new(
        7,
        70,
        CameraId::new("left").unwrap(),
        640,
        480,
        PixelFormat::Gray8,
    );
    let mut c = Corners::empty(&h, 9, 6);
    c.corners[3] = Corner {
        x: 1.5,
        y: 2.5,
        quality: 0.9,
        valid: 1,
    };
    c.count = 1;
    out.send(c).unwrap();
    assert!(matches!(
        dst.wait(&[inp.listener()], Duration::from_secs(5)).unwrap(),
        Wake::Ready(_)
    ));
    let r = inp.receive().unwrap().unwrap();
    assert_eq!(r, c);
    assert_eq!(r.points()[3], Some((1.5, 2.5)));
}

/// `wait` keeps one WaitSet per list of listeners across calls: every call
/// still reports exactly the inputs that fired, by their index in the list
/// it was given, whichever lists a node alternates between, and a runtime
/// whose inputs were dropped and reopened is not confused by the old ones.
#[test]
fn waits_reuse_their_waitset_and_report_the_right_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let iso = isolation("waits", dir.path());
    let _sweep = Sweep(iso.clone());
    let ports = || {
        vec![
            port("a", PortType::Corners, 0),
            port("b", PortType::Corners, 0),
        ]
    };
    let src = Runtime::open(node("src", &iso, vec![], ports())).unwrap();
    let dst = Runtime::open(node("dst", &iso, ports(), vec![])).unwrap();
    let outs = [
        src.output::<Corners>("a").unwrap(),
        src.output::<Corners>("b").unwrap(),
    ];
    let send = |i: usize, seq: u64| {
        let h = FrameHeader::new(
            seq,
            seq,
            CameraId::new("left").unwrap(),
            8,
            8,
            PixelFormat::Gray8,
        );
        outs[i].send(Corners::empty(&h, 9, 6)).unwrap();
    };
    let short = Duration::from_millis(20);
    let long = Duration::from_secs(5);
    for round in 0..2 {
        let ins = [
            dst.input::<Corners>("a").unwrap(),
            dst.input::<Corners>("b").unwrap(),
        ];
        let both = [ins[0].listener(), ins[1].listener()];
        let swapped = [ins[1].listener(), ins[0].listener()];
        for k in 0..5u64 {
            let seq = round * 100 + k * 4;
            send(1, seq);
            assert_eq!(dst.wait(&both, long).unwrap(), Wake::Ready(vec![1]));
            assert_eq!(ins[1].receive().unwrap().unwrap().frame_seq, seq);
            // The same input under another index in another list.
            send(1, seq + 1);
            assert_eq!(dst.wait(&swapped, long).unwrap(), Wake::Ready(vec![0]));
            assert_eq!(ins[1].receive().unwrap().unwrap().frame_seq, seq + 1);
            send(0, seq + 2);
            assert_eq!(
                dst.wait(&[ins[0].listener()], long).unwrap(),
                Wake::Ready(vec![0])
            );
            assert_eq!(ins[0].receive().unwrap().unwrap().frame_seq, seq + 2);
            send(0, seq + 3);
            send(1, seq + 3);
            let Wake::Ready(mut fired) = dst.wait(&both, long).unwrap() else {
                panic!("both inputs were sent to")
            };
            fired.sort();
            assert_eq!(fired, [0, 1]);
            assert!(ins[0].receive().unwrap().is_some());
            assert!(ins[1].receive().unwrap().is_some());
            // Drained: nothing left to wake for.
            assert_eq!(dst.wait(&both, short).unwrap(), Wake::Timeout);
        }
    }
}

#[test]
fn wrong_port_type_and_unknown_ports_name_the_port() {
    let dir = tempfile::tempdir().unwrap();
    let iso = isolation("types", dir.path());
    let _sweep = Sweep(iso.clone());
    let rt = Runtime::open(node(
        "n",
        &iso,
        vec![port("c", PortType::Corners, 0)],
        vec![],
    ))
    .unwrap();
    let e = rt.input::<Pose>("c").err().unwrap().to_string();
    assert!(
        e.contains("`c`") && e.contains("Corners") && e.contains("Pose"),
        "{e}"
    );
    let e = rt.input::<Corners>("nope").err().unwrap().to_string();
    assert!(e.contains("nope") && e.contains("ports: c"), "{e}");
}

#[test]
fn schema_skew_fails_at_open() {
    use iceoryx2::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let iso = isolation("skew", dir.path());
    let _sweep = Sweep(iso.clone());
    std::fs::create_dir_all(&iso.root).unwrap();
    let cfg = rigcal_runtime::iceoryx2_config(&iso).unwrap();
    let other = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .unwrap();
    // Another build's idea of the same service: a different layout.
    let _svc = other
        .service_builder(&"rigcal/src/c".try_into().unwrap())
        .publish_subscribe::<u64>()
        .create()
        .unwrap();
    let rt = Runtime::open(node(
        "n",
        &iso,
        vec![port("c", PortType::Corners, 0)],
        vec![],
    ))
    .unwrap();
    match rt.input::<Corners>("c") {
        Err(RuntimeError::SchemaSkew {
            port, type_name, ..
        }) => {
            assert_eq!(port, "c");
            assert_eq!(type_name, "rigcal/Corners/v1");
        }
        Err(e) => panic!("expected a schema skew, got {e}"),
        Ok(_) => panic!("a skewed service opened"),
    }
}

#[test]
fn isolation_keeps_runs_apart() {
    let dir = tempfile::tempdir().unwrap();
    let a = isolation("iso_a", dir.path());
    let b = isolation("iso_b", dir.path());
    let (_sa, _sb) = (Sweep(a.clone()), Sweep(b.clone()));
    let src = Runtime::open(node("src", &a, vec![], vec![port("c", PortType::Ack, 0)])).unwrap();
    let dst = Runtime::open(node("dst", &b, vec![port("c", PortType::Ack, 0)], vec![])).unwrap();
    let out = src.output::<Ack>("c").unwrap();
    let inp = dst.input::<Ack>("c").unwrap();
    assert_eq!(
        out.subscriber_count(),
        0,
        "a subscriber of another prefix must not connect"
    );
    out.send(Ack {
        version: Ack::VERSION,
        flags: 0,
        seq: 1,
        camera_id: CameraId::new("x").unwrap(),
    })
    .unwrap();
    assert_eq!(
        dst.wait(&[inp.listener()], Duration::from_millis(100))
            .unwrap(),
        Wake::Timeout
    );
    assert!(inp.receive().unwrap().is_none());
}

#[test]
fn run_resources_can_be_removed_completely() {
    let dir = tempfile::tempdir().unwrap();
    let iso = isolation("sweep", dir.path());
    let _sweep = Sweep(iso.clone());
    {
        let src =
            Runtime::open(node("src", &iso, vec![], vec![port("c", PortType::Ack, 0)])).unwrap();
        let _out = src.output::<Ack>("c").unwrap();
    }
    let removed = rigcal_runtime::remove_run_resources(&iso);
    assert!(!removed.is_empty());
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&iso.prefix))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    assert_eq!(std::fs::read_dir(&iso.root).unwrap().count(), 0);
}

//! The ROS 2 nodes at the node level, against a plain zenoh session of the
//! test's own on 127.0.0.1 (free port, scouting off) and real iceoryx2
//! (the sandbox's prefix and root).
//!
//! * `goal_commands_*`: the `rigcal-odometry` binary, started on a resolved
//!   config as the launcher starts it, takes `GoToWaypoint` commands on its
//!   `goal` input from this test over iceoryx2 and puts each on
//!   `/goal_pose` as `geometry_msgs/msg/PoseStamped` under rmw_zenoh's key;
//!   the test's subscriber decodes the CDR by hand from the message
//!   definition and compares. Non-finite goals are refused, reported by
//!   name and never published.
//! * `bridge_rx_*`: the `rigcal-zenoh-rx` binary, this test its zenoh tx
//!   side and its iceoryx2 consumer: a sample of the wrong size, one
//!   without the time attachment and one of another type are each reported
//!   naming the edge's key and dropped; the tx side vanishing (its session
//!   closed) is reported; the good messages before and after cross
//!   unchanged, and the bridge keeps going until it is stopped.

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

use rigcal_messages::{Command, CommandKind, Pose, WireType};
use rigcal_pipeline::kinds::odometry::OdometryParams;
use rigcal_pipeline::kinds::zenoh_bridge::ZenohRxParams;
use rigcal_pipeline::kinds::zenoh_session::ZenohSessionParams;
use rigcal_pipeline::*;
use rigcal_runtime::Runtime;
use rigcal_tests::*;
use zenoh::Wait;

const T: Duration = Duration::from_secs(60);

/// Jazzy's RIHS01 hash of `geometry_msgs/msg/PoseStamped` (rosbags'
/// `hash_rihs01` of Jazzy's definition), written out here so the key is
/// checked against the number, not against our own table.
const POSE_STAMPED_KEY: &str = "0/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8";

/// A zenoh peer that `listen`s on or `connect`s to `127.0.0.1:port` only,
/// scouting off.
fn zenoh_peer(side: &str, port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", r#""peer""#.to_string()),
        (
            &format!("{side}/endpoints"),
            format!(r#"["tcp/127.0.0.1:{port}"]"#),
        ),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

/// Port `name` of a node, on output `producer` (`node/output`).
fn port(name: &str, producer: &str, ty: PortType) -> ResolvedPort {
    ResolvedPort {
        port: name.into(),
        producer: producer.into(),
        service: format!("rigcal/{producer}"),
        ty,
        max_bytes: 0,
        queue_depth: 16,
        subscribers: 2,
        history: 0,
        consumers: 1,
    }
}

/// A node's resolved config in the sandbox's iceoryx2 isolation, as the
/// launcher writes it.
fn node(
    sb: &Sandbox,
    id: &str,
    params: NodeParams,
    inputs: Vec<ResolvedPort>,
    outputs: Vec<ResolvedPort>,
) -> ResolvedNode {
    let iso = Iceoryx2Isolation {
        prefix: sb.prefix.clone(),
        root: sb.iox_root(),
    };
    ResolvedNode {
        inputs,
        outputs,
        ..rigcal_runtime::testing::resolved_node(
            id,
            params,
            rigcal_runtime::testing::run_context(sb.dir.path(), iso, Clock::starting_now(1.0)),
        )
    }
}

/// Starts a node binary on its config; its stdout and stderr are collected
/// by threads (so neither pipe fills) and returned by [`Started::stop`].
struct Started {
    child: Child,
    out: std::thread::JoinHandle<String>,
    err: std::thread::JoinHandle<String>,
}

fn start(binary: &str, config: &ResolvedNode, dir: &Path) -> Started {
    let path = dir.join(format!("{}.json", config.node_id));
    std::fs::write(&path, config.to_json()).unwrap();
    let mut child = Process::new(bin(binary))
        .arg("--config")
        .arg(&path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let collect = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    };
    let out = collect(Box::new(child.stdout.take().unwrap()));
    let err = collect(Box::new(child.stderr.take().unwrap()));
    Started { child, out, err }
}

impl Started {
    /// SIGINT, then waits (bounded): (exit success, stdout, stderr).
    fn stop(mut self) -> (bool, String, String) {
        kill(self.child.id(), libc::SIGINT);
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if t0.elapsed() > T {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "the node did not stop within {T:?}:\n{}",
                    self.err.join().unwrap()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        (
            status.success(),
            self.out.join().unwrap(),
            self.err.join().unwrap(),
        )
    }
}

/// Polls the liveliness tokens under `@ros2_lv/0/` until one contains
/// every part of `want` (what `ros2 topic list` reads); bounded.
fn wait_for_token(s: &zenoh::Session, want: &[&str]) -> String {
    let end = Instant::now() + T;
    loop {
        let replies = s
            .liveliness()
            .get("@ros2_lv/0/**")
            .timeout(Duration::from_secs(1))
            .wait()
            .unwrap();
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let k = sample.key_expr().as_str();
                if want.iter().all(|w| k.contains(w)) {
                    return k.to_string();
                }
            }
        }
        assert!(
            Instant::now() < end,
            "no liveliness token with {want:?} within {T:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn goal(seq: u64, stamp_ns: u64, waypoint: u32, x: f64, y: f64, yaw: f64) -> Command {
    Command {
        version: Command::VERSION,
        kind: CommandKind::GoToWaypoint.code(),
        seq,
        stamp_ns,
        lift_height_mm: 0.0,
        waypoint,
        _reserved: 0,
        x,
        y,
        yaw,
    }
}

/// A `geometry_msgs/msg/PoseStamped` read by hand from its definition:
/// CDR_LE header `00 01 00 00`; `std_msgs/Header` (int32 sec, uint32
/// nanosec, string frame_id: u32 length with the NUL, the bytes, the NUL);
/// then `Pose` (position x y z, orientation x y z w: float64s aligned to 8
/// from the end of the encapsulation).
#[derive(Debug, PartialEq)]
struct PoseStamped {
    sec: i32,
    nanosec: u32,
    frame_id: String,
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
}

fn pose_stamped(b: &[u8]) -> PoseStamped {
    assert_eq!(&b[..4], &[0, 1, 0, 0], "CDR_LE encapsulation");
    let body = &b[4..];
    let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    let len = u32_at(8) as usize;
    assert_eq!(body[12 + len - 1], 0, "frame_id ends with its NUL");
    let frame_id = String::from_utf8(body[12..12 + len - 1].to_vec()).unwrap();
    let mut o = (12 + len).next_multiple_of(8);
    let mut f = [0.0f64; 7];
    for v in &mut f {
        *v = f64::from_le_bytes(body[o..o + 8].try_into().unwrap());
        o += 8;
    }
    assert_eq!(o, body.len(), "PoseStamped has nothing after the pose");
    PoseStamped {
        sec: u32_at(0) as i32,
        nanosec: u32_at(4),
        frame_id,
        position: [f[0], f[1], f[2]],
        orientation_xyzw: [f[3], f[4], f[5], f[6]],
    }
}

#[test]
fn goal_commands_over_iceoryx2_reach_goal_pose_and_non_finite_ones_are_refused() {
    let sb = Sandbox::new("goal");
    let zport = free_port();
    let zs = zenoh_peer("listen", zport);
    let sub = zs.declare_subscriber("0/goal_pose/**").wait().unwrap();

    let params = OdometryParams {
        silence_ms: 60_000,
        zenoh: ZenohSessionParams {
            connect: vec![format!("tcp/127.0.0.1:{zport}")],
            ..Default::default()
        },
        ..Default::default()
    };
    let robot = node(
        &sb,
        "robot",
        NodeParams::Odometry(params),
        vec![port("goal", "seq/commands", PortType::Command)],
        vec![
            port("odom", "robot/odom", PortType::Pose),
            port("map", "robot/map", PortType::Pose),
        ],
    );
    // This test is the sequencer: the producer of the `goal` input, there
    // before the node starts, as the launcher starts producers first.
    let rt = Runtime::open(node(
        &sb,
        "seq",
        NodeParams::Recorder(Default::default()),
        vec![],
        vec![port("commands", "seq/commands", PortType::Command)],
    ))
    .unwrap();
    let commands = rt.output::<Command>("commands").unwrap();
    std::fs::create_dir_all(sb.path("run")).unwrap();
    let started = start("rigcal-odometry", &robot, &sb.path("run"));
    if !wait_until(T, || commands.subscriber_count() > 0) {
        let (_, out, err) = started.stop();
        panic!("the odometry node never subscribed to its goal input:\n{out}\n{err}");
    }
    // Our goal publisher as `ros2 topic list` sees it: the link is up.
    let token = wait_for_token(
        &zs,
        &["/MP/", "/rigcal_odometry/", "/%goal_pose/", "PoseStamped_"],
    );
    println!("goal publisher token: {token}");

    let stamp = 1_765_432_100_123_456_789;
    let sent = [
        goal(1, stamp, 3, 1.25, -0.5, 0.75),
        goal(2, stamp + 1, 4, f64::NAN, 0.0, 0.0),
        goal(3, stamp + 2, 5, 0.0, 0.0, f64::INFINITY),
        goal(4, stamp + 1_000_000_000, 6, 2.0, 0.25, -3.0),
    ];
    for c in sent {
        commands.send(c).unwrap();
    }
    // Not a goal: ignored by the node.
    let mut lift = goal(5, stamp, 0, 0.0, 0.0, 0.0);
    lift.kind = CommandKind::LiftTo.code();
    commands.send(lift).unwrap();

    let mut got = Vec::new();
    let end = Instant::now() + T;
    while got.len() < 2 && Instant::now() < end {
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) {
            got.push(s);
        }
    }
    // Anything more (a refused goal published after all) comes soon after.
    let quiet = Instant::now() + Duration::from_secs(1);
    while Instant::now() < quiet {
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) {
            got.push(s);
        }
    }
    let (ok, _out, err) = started.stop();
    println!("{err}");
    assert!(ok, "the odometry node failed:\n{err}");
    assert_eq!(got.len(), 2, "two finite goals, two samples:\n{err}");

    for (sample, c) in got.iter().zip([sent[0], sent[3]]) {
        assert_eq!(sample.key_expr().as_str(), POSE_STAMPED_KEY);
        let p = pose_stamped(&sample.payload().to_bytes());
        let (s, w) = (c.yaw / 2.0).sin_cos();
        assert_eq!(
            p,
            PoseStamped {
                sec: (c.stamp_ns / 1_000_000_000) as i32,
                nanosec: (c.stamp_ns % 1_000_000_000) as u32,
                frame_id: "map".into(),
                position: [c.x, c.y, 0.0],
                orientation_xyzw: [0.0, 0.0, s, w],
            },
            "goal {}",
            c.seq
        );
        // rmw_zenoh's attachment: sequence number, source time, GID.
        let a = sample.attachment().expect("rmw_zenoh's attachment");
        let a = a.to_bytes();
        assert_eq!(a.len(), 33, "{a:?}");
        assert_eq!(a[16], 0x10, "a 16-byte GID follows");
    }
    let seqs: Vec<i64> = got
        .iter()
        .map(|s| i64::from_le_bytes(s.attachment().unwrap().to_bytes()[..8].try_into().unwrap()))
        .collect();
    assert_eq!(seqs, [1, 2], "numbered per publisher from 1");

    for report in [
        "goal 2 (waypoint 4) is not finite (x NaN, y 0, yaw 0): not sent to /goal_pose",
        "goal 3 (waypoint 5) is not finite (x 0, y 0, yaw inf): not sent to /goal_pose",
        "goal 1 (waypoint 3) -> /goal_pose",
        "goal 4 (waypoint 6) -> /goal_pose",
    ] {
        assert!(err.contains(report), "no {report:?} in:\n{err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    drop(commands);
    drop(rt);
    rigcal_runtime::remove_run_resources(&Iceoryx2Isolation {
        prefix: sb.prefix.clone(),
        root: sb.iox_root(),
    });
}

fn pose(seq: u64, x: f64) -> Pose {
    Pose {
        version: Pose::VERSION,
        frame: 2,
        seq,
        stamp_ns: 1_000 + seq,
        position: [x, -x, 0.5],
        orientation_xyzw: [0.0, 0.0, 0.6, 0.8],
        covariance: [1e-4; 36],
    }
}

/// A pose's bytes, as the tx side puts them.
fn pose_bytes(p: &Pose) -> Vec<u8> {
    // SAFETY: Pose is repr(C) plain data without padding (u32, u32, then
    // u64s and f64s), so all its bytes are initialized.
    unsafe {
        std::slice::from_raw_parts((p as *const Pose).cast::<u8>(), std::mem::size_of::<Pose>())
    }
    .to_vec()
}

fn now_ns() -> [u8; 8] {
    (std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64)
        .to_le_bytes()
}

/// The tx side of an edge: its liveliness token and a publisher that the
/// rx side matched (bounded wait).
fn tx_side(
    s: &zenoh::Session,
    key: &str,
) -> (
    zenoh::liveliness::LivelinessToken,
    zenoh::pubsub::Publisher<'static>,
) {
    let token = s
        .liveliness()
        .declare_token(format!("{key}/tx"))
        .wait()
        .unwrap();
    let publisher = s
        .declare_publisher(format!("{key}/{}", Pose::TYPE_NAME))
        .wait()
        .unwrap();
    assert!(
        wait_until(T, || publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())),
        "the rx side never subscribed"
    );
    (token, publisher)
}

#[test]
fn bridge_rx_reports_bad_samples_and_a_vanished_tx_side_and_keeps_going() {
    let sb = Sandbox::new("zrx");
    let zport = free_port();
    let key = "rigcal/edge/test";
    let rx = node(
        &sb,
        "rx",
        NodeParams::ZenohRx(ZenohRxParams {
            key: key.into(),
            zenoh: ZenohSessionParams {
                listen: vec![format!("tcp/127.0.0.1:{zport}")],
                ..Default::default()
            },
        }),
        vec![],
        vec![port("poses", "rx/poses", PortType::Pose)],
    );
    // This test is the edge's consumer (the solver, say).
    let rt = Runtime::open(node(
        &sb,
        "solver",
        NodeParams::Recorder(Default::default()),
        vec![port("poses", "rx/poses", PortType::Pose)],
        vec![],
    ))
    .unwrap();
    let poses = rt.input::<Pose>("poses").unwrap();
    std::fs::create_dir_all(sb.path("run")).unwrap();
    let started = start("rigcal-zenoh-rx", &rx, &sb.path("run"));
    let mut got = Vec::new();
    let mut receive = |n: usize| {
        let end = Instant::now() + T;
        while got.len() < n && Instant::now() < end {
            while let Some(p) = poses.receive().unwrap() {
                got.push(p);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    };

    let zs = zenoh_peer("connect", zport);
    let (token, publisher) = tx_side(&zs, key);
    let good = [pose(1, 0.25), pose(2, -1.5), pose(3, 7.0)];
    let t = now_ns();
    publisher
        .put(pose_bytes(&good[0]))
        .attachment(t.to_vec())
        .wait()
        .unwrap();
    // Wrong size, no attachment, another type: each dropped, reported.
    publisher
        .put(vec![7u8; 10])
        .attachment(t.to_vec())
        .wait()
        .unwrap();
    publisher.put(pose_bytes(&good[1])).wait().unwrap();
    zs.put(format!("{key}/rigcal/Pose/v0"), pose_bytes(&good[1]))
        .attachment(t.to_vec())
        .wait()
        .unwrap();
    publisher
        .put(pose_bytes(&good[1]))
        .attachment(now_ns().to_vec())
        .wait()
        .unwrap();
    receive(2);
    // The tx side vanishes (its session, and with it its token, gone) and
    // comes back on a new session: the rx side, still running, bridges on.
    drop(publisher);
    drop(token);
    zs.close().wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let zs = zenoh_peer("connect", zport);
    let (_token, publisher) = tx_side(&zs, key);
    publisher
        .put(pose_bytes(&good[2]))
        .attachment(now_ns().to_vec())
        .wait()
        .unwrap();
    receive(3);
    std::thread::sleep(Duration::from_millis(300));
    while let Some(p) = poses.receive().unwrap() {
        got.push(p);
    }
    let (ok, _out, err) = started.stop();
    println!("{err}");
    assert!(ok, "the rx side failed:\n{err}");
    assert_eq!(
        got, good,
        "exactly the good poses, unchanged, in order:\n{err}"
    );
    let full = format!("{key}/{}", Pose::TYPE_NAME);
    let size = std::mem::size_of::<Pose>();
    for report in [
        format!("zenoh-rx: {full}: 10 bytes, not the {size} of rigcal/Pose/v1: dropped"),
        format!("zenoh-rx: a message on {full} without the bridge's 8-byte time attachment: dropped"),
        format!("zenoh-rx: a message on {key}/rigcal/Pose/v0, not {full} (another message type or rigcal build on the other side): dropped"),
        format!("zenoh-rx: {full}: the tx side is gone"),
        format!("zenoh-rx: {full}: 3 messages bridged; added latency"),
    ] {
        assert!(err.contains(&report), "no {report:?} in:\n{err}");
    }
    assert_eq!(
        err.matches("the tx side is there").count(),
        2,
        "there, gone, there again:\n{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    zs.close().wait().unwrap();
    drop(poses);
    drop(rt);
    rigcal_runtime::remove_run_resources(&Iceoryx2Isolation {
        prefix: sb.prefix.clone(),
        root: sb.iox_root(),
    });
}

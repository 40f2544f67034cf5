//! ROS 2 over zenoh against clients nobody here wrote: the Python
//! `eclipse-zenoh` package as a stand-in ROS 2 peer, speaking rmw_zenoh's
//! wire format (key expressions, the 33-byte attachment, liveliness
//! tokens), and `rosbags`' CDR (de)serializer, both from the test venv
//! (`.ci/python-venv`). Everything on 127.0.0.1, free ports, scouting off.
//!
//! * `odometry_ingest_*`: the peer publishes `/odom` (Odometry) and
//!   `/amcl_pose` (PoseWithCovarianceStamped); the `odometry` node's `Pose`
//!   outputs, recorded by a `recorder`, hold exactly those poses. Bad input
//!   in the middle (malformed CDR, a wrong type hash, a NaN pose, a jump)
//!   and the peer vanishing each get a report naming the topic, and the
//!   node keeps going.
//! * `results_*`: the default pipeline with a `ros2-publisher` node; the
//!   peer subscribes to our CameraInfo and `/tf_static` like rmw_zenoh's
//!   transient-local subscriptions, decodes them with rosbags and gets the
//!   values of calibration.json. Then `rigcal publish OUT` serves the same
//!   result and a subscriber that joins late still gets it (latched).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(300);

fn peer(py: &Path, script: &str, args: &[&str]) -> Child {
    Command::new(py)
        .arg(repo().join("tests/python").join(script))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// Waits (bounded) for a peer to print its first line (`peer: ready`, or
/// whatever it says first) so it listens before we connect.
fn first_line(child: &mut Child) -> String {
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut r = BufReader::new(out);
        let mut line = String::new();
        let _ = r.read_line(&mut line);
        let _ = tx.send(line);
        let mut rest = String::new();
        while r.read_line(&mut rest).map(|n| n > 0).unwrap_or(false) {
            print!("{rest}");
            rest.clear();
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .expect("the Python peer said nothing within 60 s")
}

/// The ROS 2 results peer (`ros2_results_peer.py`) listening on a free
/// loopback port for `cameras`' CameraInfo and `/tf_static`, ready: it,
/// its port and the file it writes what it got to.
fn results_peer(py: &Path, sb: &Sandbox, cameras: &[&str]) -> (Child, u16, PathBuf) {
    let port = free_port();
    let got = sb.path("live.json");
    let listen = format!("tcp/127.0.0.1:{port}");
    let mut args = vec!["--listen", &listen, got.to_str().unwrap()];
    args.extend_from_slice(cameras);
    let mut tool = peer(py, "ros2_results_peer.py", &args);
    assert!(first_line(&mut tool).contains("ready"));
    (tool, port, got)
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn odometry_pipeline(port: u16, recording: &Path) -> String {
    format!(
        r#"
[pipeline]
name = "ros2-ingest"
mode = "live"

[board]
cols = 9
rows = 6
square_m = 0.03

[[cameras]]
id = "left"

[nodes.robot]
kind = "odometry"
params = {{ max_age_ms = 5000, silence_ms = 1500, max_jump_m = 2.0, zenoh = {{ connect = ["tcp/127.0.0.1:{port}"] }} }}
outputs.odom = {{ type = "Pose", queue_depth = 64, subscribers = 1 }}
outputs.map = {{ type = "Pose", queue_depth = 64, subscribers = 1 }}

[nodes.recorder]
kind = "recorder"
params = {{ path = {recording:?} }}
inputs = {{ odom = "robot/odom", map = "robot/map" }}
"#
    )
}

#[test]
fn odometry_ingest_receives_rmw_zenoh_poses_and_reports_bad_input() {
    let Some(py) = test_python("odometry_ingest") else {
        return;
    };
    let sb = Sandbox::new("ros2odom");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let recording = sb.path("poses.mcap");
    let (sent_first, sent_again) = (sb.path("first.json"), sb.path("again.json"));
    let mut robot = peer(
        &py,
        "ros2_odometry_peer.py",
        &[&endpoint, sent_first.to_str().unwrap(), "first"],
    );
    let pipeline = sb.pipeline("pipeline.toml", &odometry_pipeline(port, &recording));
    let run = sb.spawn_pipeline(&pipeline, &sb.path("out"));
    let launcher = run.id();
    // The peer waits for our subscriber tokens, publishes good and bad
    // poses, then vanishes.
    let said = first_line(&mut robot);
    assert!(said.contains("found subscriber tokens"), "{said}");
    assert!(
        wait_bounded(robot, T).status.success(),
        "the Python peer failed"
    );
    // Long enough for the silence report (silence_ms = 1500).
    std::thread::sleep(Duration::from_millis(2500));
    // The robot comes back on the same endpoint: our session reconnects
    // by itself and the node, still running, passes the new poses on.
    let mut robot = peer(
        &py,
        "ros2_odometry_peer.py",
        &[&endpoint, sent_again.to_str().unwrap(), "again"],
    );
    let said = first_line(&mut robot);
    assert!(said.contains("found subscriber tokens"), "{said}");
    assert!(
        wait_bounded(robot, T).status.success(),
        "the Python peer failed the second time"
    );
    kill(launcher, libc::SIGINT);
    let out = wait_bounded(run, T);
    let err = stderr(&out);
    println!("{err}");
    for report in [
        "/odom: malformed nav_msgs/msg/Odometry",
        "/odom: type hash RIHS01_0000",
        "/odom: pose stamped",
        "is not finite",
        "/odom: pose jumped",
        "/odom: ROS 2 publisher `fake_robot`",
        "is gone",
        "/odom: nothing for 1500 ms since the last pose",
        "/amcl_pose: nothing for 1500 ms since the last pose",
        "/odom: poses again",
    ] {
        assert!(err.contains(report), "no report {report:?} in:\n{err}");
    }
    assert!(!err.contains("panicked"), "{err}");

    let rec = rigcal_recording::read_recording(&recording).unwrap();
    assert_eq!(rec.damage, None);
    let (first, again) = (json(&sent_first), json(&sent_again));
    let mut got = std::collections::BTreeMap::<&str, Vec<rigcal_messages_pose::PoseRow>>::new();
    for item in &rec.items {
        if let rigcal_recording::ReplayItem::Pose(p) = item {
            let frame = match p.frame {
                1 => "map",
                2 => "odom",
                f => panic!("pose of frame {f}"),
            };
            got.entry(frame)
                .or_default()
                .push(rigcal_messages_pose::PoseRow::of(p));
        }
    }
    for frame in ["odom", "map"] {
        let want: Vec<&serde_json::Value> = first[frame]
            .as_array()
            .unwrap()
            .iter()
            .chain(again[frame].as_array().unwrap())
            .collect();
        let have = got.get(frame).cloned().unwrap_or_default();
        assert_eq!(have.len(), want.len(), "{frame}: {have:?} vs {want:?}");
        for (i, (h, w)) in have.iter().zip(want).enumerate() {
            assert_eq!(h.seq, i as u64 + 1, "{frame} numbered per stream");
            assert_eq!(h.stamp_ns, w["stamp_ns"].as_u64().unwrap(), "{frame} #{i}");
            assert_eq!(h.x, w["x"].as_f64().unwrap(), "{frame} #{i}");
            assert_eq!(h.y, w["y"].as_f64().unwrap(), "{frame} #{i}");
            let yaw = w["yaw"].as_f64().unwrap();
            assert!((h.qz - (yaw / 2.0).sin()).abs() < 1e-15, "{frame} #{i}");
            assert!((h.qw - (yaw / 2.0).cos()).abs() < 1e-15, "{frame} #{i}");
            let scale = if frame == "odom" { 1e-3 } else { 1e-2 };
            assert_eq!(h.cov_first, scale, "{frame} #{i} covariance[0]");
            assert_eq!(h.cov_last, scale * 36.0, "{frame} #{i} covariance[35]");
        }
    }
    println!(
        "odometry ingest: {} odom and {} map poses received as sent (across the peer vanishing and coming back); bad input reported",
        got["odom"].len(),
        got["map"].len()
    );
}

/// The few fields of a recorded pose the test compares.
mod rigcal_messages_pose {
    #[derive(Debug, Clone)]
    pub struct PoseRow {
        pub seq: u64,
        pub stamp_ns: u64,
        pub x: f64,
        pub y: f64,
        pub qz: f64,
        pub qw: f64,
        pub cov_first: f64,
        pub cov_last: f64,
    }
    impl PoseRow {
        pub fn of(p: &rigcal_messages::Pose) -> Self {
            Self {
                seq: p.seq,
                stamp_ns: p.stamp_ns,
                x: p.position[0],
                y: p.position[1],
                qz: p.orientation_xyzw[2],
                qw: p.orientation_xyzw[3],
                cov_first: p.covariance[0],
                cov_last: p.covariance[35],
            }
        }
    }
}

/// rmw_zenoh's attachment as zenoh-ext's deserializer read it: a sequence
/// number from 1, a recent source timestamp, a 16-byte GID.
fn check_attachment(a: &serde_json::Value, what: &str) {
    assert!(a.get("error").is_none(), "{what}: attachment: {a}");
    assert!(a["seq"].as_i64().unwrap() >= 1, "{what}: {a}");
    assert_eq!(a["gid_len"], 16, "{what}: {a}");
    let age = a["age_s"].as_f64().unwrap();
    assert!(
        (-5.0..600.0).contains(&age),
        "{what}: source timestamp {age} s old"
    );
}

/// What `ros2 topic list -v` shows of our topics, read from the liveliness
/// tokens as rmw_zenoh reads them: a publisher (`MP`) of each topic, of its
/// DDS type, with the hash rosbags computes from Jazzy's definitions, and
/// latched (durability 1 = transient local, depth 1).
fn check_graph(got: &serde_json::Value, cameras: &[&str]) {
    let graph = got["graph"].as_array().unwrap();
    assert!(
        graph
            .iter()
            .any(|e| e["kind"] == "NN" && e["node"] == "rigcal_results"),
        "no node token: {graph:?}"
    );
    let mut topics: Vec<(String, &str)> = cameras
        .iter()
        .map(|c| {
            (
                format!("/rigcal/{c}/camera_info"),
                "sensor_msgs/msg/CameraInfo",
            )
        })
        .collect();
    topics.push(("/tf_static".into(), "tf2_msgs/msg/TFMessage"));
    for (topic, ty) in &topics {
        let (pkg, name) = (
            ty.split('/').next().unwrap(),
            ty.rsplit('/').next().unwrap(),
        );
        let e = graph
            .iter()
            .find(|e| e["kind"] == "MP" && e["topic"] == *topic)
            .unwrap_or_else(|| panic!("no publisher token for {topic}: {graph:?}"));
        assert_eq!(e["type"], format!("{pkg}::msg::dds_::{name}_"), "{topic}");
        assert_eq!(e["hash"], got["hashes"][ty], "{topic}: type hash");
        assert_eq!(e["durability"], "1", "{topic}: latched");
        assert_eq!(e["depth"], "1", "{topic}");
        assert_eq!(e["node"], "rigcal_results", "{topic}");
    }
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Equal to 1e-12 relative: the published values and calibration.json's are
/// the same solve, written through two paths (the result document, the
/// files), which may differ in the last bit.
fn close(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: {got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() <= 1e-12 * w.abs().max(1e-300),
            "{what}: {got:?} vs {want:?}"
        );
    }
}

/// The CameraInfo the peer decoded matches a camera's calibration.json;
/// `/tf_static` holds the left-from-right transform of summary.json.
fn check_results(got: &serde_json::Value, out: &Path, what: &str) {
    for cam in ["left", "right"] {
        let file = json(&out.join(cam).join("calibration.json"));
        let info = &got["camera_info"][cam];
        assert_eq!(info["frame_id"], format!("camera_{cam}"), "{what}");
        assert_eq!(info["width"], file["image_size"][0], "{what}");
        assert_eq!(info["height"], file["image_size"][1], "{what}");
        assert_eq!(info["distortion_model"], "plumb_bob", "{what}");
        let d: Vec<f64> = file["distortion"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        close(&floats(&info["d"]), &d, &format!("{what} {cam} d"));
        let k: Vec<f64> = file["camera_matrix"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        let got_k: Vec<f64> = info["k"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        close(&got_k, &k, &format!("{what} {cam} k"));
        check_attachment(&info["attachment"], &format!("{what}: {cam} CameraInfo"));
    }
    let summary = json(&out.join("summary.json"));
    let pair = summary["extrinsics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["parent"] == "camera_left" && e["child"] == "camera_right")
        .expect("summary.json has the stereo pair");
    let tf = got["tf_static"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["parent"] == "camera_left" && t["child"] == "camera_right")
        .unwrap_or_else(|| panic!("{what}: no camera_left -> camera_right on /tf_static: {got}"));
    check_attachment(&got["tf_static_attachment"], &format!("{what}: /tf_static"));
    let m = &pair["matrix"];
    for i in 0..3 {
        let want = m[i][3].as_f64().unwrap();
        let have = tf["t"][i].as_f64().unwrap();
        assert!(
            (want - have).abs() < 1e-15,
            "{what}: translation {i}: {have} vs {want}"
        );
    }
    // The quaternion rotates the x axis onto the matrix's first column.
    let q: Vec<f64> = (0..4).map(|i| tf["q"][i].as_f64().unwrap()).collect();
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    let col0 = [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y + z * w),
        2.0 * (x * z - y * w),
    ];
    for (i, c) in col0.iter().enumerate() {
        let want = m[i][0].as_f64().unwrap();
        assert!((c - want).abs() < 1e-12, "{what}: rotation: {c} vs {want}");
    }
}

/// `rigcal publish OUT` serving a finished result on a free port, and a
/// subscriber that joins after it published (so it gets the latched
/// samples): what the subscriber got. `rigcal publish` is then stopped with
/// Ctrl-C and must exit cleanly.
fn published_to_a_late_subscriber(
    sb: &Sandbox,
    py: &Path,
    out: &Path,
    cameras: &[&str],
) -> serde_json::Value {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut publish = sb
        .rigcal(&["publish", out.to_str().unwrap(), "--listen", &endpoint])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = first_line(&mut publish);
    assert!(said.contains("Ctrl-C to stop"), "{said}");
    std::thread::sleep(Duration::from_millis(500));
    let got = sb.path("late.json");
    let mut args = vec!["--connect", &endpoint, got.to_str().unwrap()];
    args.extend(cameras);
    let late = peer(py, "ros2_results_peer.py", &args);
    assert!(
        wait_bounded(late, T).status.success(),
        "the late subscriber got nothing"
    );
    kill(publish.id(), libc::SIGINT);
    let o = wait_bounded(publish, T);
    assert!(o.status.success(), "{}", stderr(&o));
    json(&got)
}

#[test]
fn results_reach_a_ros2_subscriber_and_rigcal_publish_latches_them() {
    let Some(py) = test_python("results") else {
        return;
    };
    let sb = Sandbox::new("ros2res");
    let (tool, port, got_live) = results_peer(&py, &sb, &["left", "right"]);
    let text = default_pipeline_with(&[(
        "outputs.result = { type = \"CalibrationResult\", max_bytes = 1048576, queue_depth = 4, subscribers = 2, history = 2 }",
        "outputs.result = { type = \"CalibrationResult\", max_bytes = 1048576, queue_depth = 4, subscribers = 3, history = 2 }",
    )]) + &format!(
        r#"
[nodes.ros2]
kind = "ros2-publisher"
params = {{ zenoh = {{ connect = ["tcp/127.0.0.1:{port}"] }} }}
inputs = {{ result = "solver/result" }}
"#
    );
    let pipeline = sb.pipeline("pipeline.toml", &text);
    let out_dir = sb.path("out");
    let run = sb.run_pipeline(&pipeline, &out_dir, T);
    assert!(run.status.success(), "{}", stderr(&run));
    let status = wait_bounded(tool, T).status;
    assert!(
        status.success(),
        "the Python subscriber got nothing: {}",
        stderr(&run)
    );
    check_results(&json(&got_live), &out_dir, "ros2-publisher node");

    // `rigcal publish` on the finished result; the subscriber joins late.
    let late = published_to_a_late_subscriber(&sb, &py, &out_dir, &["left", "right"]);
    check_results(&late, &out_dir, "rigcal publish, late subscriber");
    check_graph(&late, &["left", "right"]);
    println!("results: CameraInfo and /tf_static decoded by rosbags, live and latched");
}

/// calibration.json without `provenance` (which hashes the pipeline file,
/// and the two pipeline files differ by the one edge).
fn result_without_provenance(dir: &Path, cam: &str) -> serde_json::Value {
    let mut v = json(&dir.join(cam).join("calibration.json"));
    v.as_object_mut().unwrap().remove("provenance");
    v
}

#[test]
fn detector_to_solver_over_zenoh_gives_the_same_result() {
    let sb = Sandbox::new("zedge");
    let port = free_port();
    let base = sb.pipeline("base.toml", &default_pipeline_with(&[]));
    let bridged = sb.pipeline(
        "bridged.toml",
        &default_pipeline_with(&[(
            r#"inputs = { corners = "detector/corners" }"#,
            &format!(
                r#"inputs = {{ corners = {{ from = "detector/corners", transport = "zenoh", endpoint = "tcp/127.0.0.1:{port}" }} }}"#
            ),
        )]),
    );
    let check = sb.run(&["check", bridged.to_str().unwrap()], T);
    assert!(check.status.success(), "{}", stderr(&check));
    let (out_a, out_b) = (sb.path("iceoryx2"), sb.path("zenoh"));
    let a = sb.run_pipeline(&base, &out_a, T);
    assert!(a.status.success(), "{}", stderr(&a));
    let b = sb.run_pipeline(&bridged, &out_b, T);
    let err = stderr(&b);
    assert!(b.status.success(), "{err}");
    for cam in ["left", "right"] {
        assert_eq!(
            result_without_provenance(&out_a, cam),
            result_without_provenance(&out_b, cam),
            "camera {cam}: the bridged edge changed the result"
        );
    }
    let mut sa = json(&out_a.join("summary.json"));
    let mut sb_ = json(&out_b.join("summary.json"));
    sa.as_object_mut().unwrap().remove("provenance");
    sb_.as_object_mut().unwrap().remove("provenance");
    assert_eq!(sa, sb_, "summary.json");
    let latency: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("added latency"))
        .collect();
    assert!(
        !latency.is_empty(),
        "the rx half printed no latency:\n{err}"
    );
    for l in latency {
        println!("cross-host edge over loopback: {l}");
    }
}

/// The transform `tf` (as the peer decoded it) is `entry`'s matrix: the
/// translation to the bit, the quaternion's rotation matrix to 1e-12.
fn check_transform(tf: &serde_json::Value, entry: &serde_json::Value, what: &str) {
    let m = &entry["matrix"];
    let at = |i: usize, j: usize| m[i][j].as_f64().unwrap();
    for i in 0..3 {
        let have = tf["t"][i].as_f64().unwrap();
        assert!(
            (at(i, 3) - have).abs() < 1e-15,
            "{what}: translation {i}: {have} vs {}",
            at(i, 3)
        );
    }
    let q: Vec<f64> = (0..4).map(|i| tf["q"][i].as_f64().unwrap()).collect();
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    assert!(
        ((x * x + y * y + z * z + w * w) - 1.0).abs() < 1e-12,
        "{what}: {q:?} is not a unit quaternion"
    );
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    for (i, row) in r.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            assert!(
                (v - at(i, j)).abs() < 1e-12,
                "{what}: rotation ({i}, {j}): {v} vs {}",
                at(i, j)
            );
        }
    }
}

/// `/tf_static` as the peer decoded it holds base_link -> camera_rgb and
/// camera_rgb -> camera_ir_left, each once, with the values of the best
/// entry of that pair in the child camera's calibration.json (`fused`
/// before `se3` before ... `paper`: the one the publisher takes), which
/// summary.json lists too; no frame is left named rigcal's `base`.
fn check_session_transforms(got: &serde_json::Value, out: &Path, what: &str) {
    let tf = got["tf_static"].as_array().unwrap();
    check_attachment(&got["tf_static_attachment"], &format!("{what}: /tf_static"));
    let summary = json(&out.join("summary.json"));
    for (parent, file_parent, child, cam) in [
        ("base_link", "base", "camera_rgb", "rgb"),
        ("camera_rgb", "camera_rgb", "camera_ir_left", "ir_left"),
    ] {
        let file = json(&out.join(cam).join("calibration.json"));
        let entry = file["extrinsics"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["parent"] == file_parent && e["child"] == child)
            .min_by_key(|e| {
                // The contract (docs/ros2.md): the best estimate of a pair.
                ["fused", "se3", "stereo", "hand_eye", "paper"]
                    .iter()
                    .position(|m| e["method"] == *m)
                    .unwrap_or(5)
            })
            .unwrap_or_else(|| {
                panic!("{what}: no {file_parent} -> {child} in {cam}/calibration.json")
            });
        assert!(
            summary["extrinsics"]
                .as_array()
                .unwrap()
                .iter()
                .any(|e| e["parent"] == file_parent
                    && e["child"] == child
                    && e["matrix"] == entry["matrix"]),
            "{what}: summary.json lacks {cam}'s {file_parent} -> {child}"
        );
        let mine: Vec<&serde_json::Value> = tf
            .iter()
            .filter(|t| t["parent"] == parent && t["child"] == child)
            .collect();
        assert_eq!(mine.len(), 1, "{what}: {parent} -> {child} once: {tf:?}");
        check_transform(
            mine[0],
            entry,
            &format!("{what}: {parent} -> {child} ({})", entry["method"]),
        );
        println!(
            "{what}: /tf_static {parent} -> {child} = {cam}/calibration.json's {} entry",
            entry["method"]
        );
        if parent == "base_link" {
            assert_ne!(entry["method"], "paper", "{what}: a full solve exists");
        }
        check_attachment(
            &got["camera_info"][cam]["attachment"],
            &format!("{what}: {cam} CameraInfo"),
        );
        assert_eq!(got["camera_info"][cam]["frame_id"], child, "{what}");
    }
    assert!(
        tf.iter()
            .all(|t| t["parent"] != "base" && t["child"] != "base"),
        "{what}: rigcal's `base` frame went out unrenamed: {tf:?}"
    );
}

#[test]
fn a_session_result_puts_base_to_camera_and_camera_to_camera_on_tf_static() {
    let Some(py) = test_python("session_tf_static") else {
        return;
    };
    let sb = Sandbox::new("ros2tf");
    let dir = sb.synth_session("21", &["--cameras", "rgb,ir_left"]);
    let (tool, port, got_live) = results_peer(&py, &sb, &["rgb", "ir_left"]);
    // The session's own pipeline plus a ros2-publisher on the solver's
    // results, beside it so its relative paths resolve as before.
    let own = String::from_utf8(read(&dir.join("pipeline.toml"))).unwrap();
    let result = "outputs.result = { type = \"CalibrationResult\", max_bytes = 1048576, queue_depth = 8, subscribers = 2, history = 8 }";
    assert!(own.contains(result), "{own}");
    let text = own.replace(
        result,
        &result.replace("subscribers = 2", "subscribers = 3"),
    ) + &format!(
        r#"
[nodes.ros2]
kind = "ros2-publisher"
params = {{ zenoh = {{ connect = ["tcp/127.0.0.1:{port}"] }} }}
inputs = {{ result = "solver/result" }}
"#
    );
    let pipeline = dir.join("pipeline-ros2.toml");
    std::fs::write(&pipeline, text).unwrap();
    let out = sb.path("out");
    let run = sb.run_pipeline(&pipeline, &out, T);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        wait_bounded(tool, T).status.success(),
        "the Python subscriber got nothing: {}",
        stderr(&run)
    );
    check_session_transforms(&json(&got_live), &out, "ros2-publisher node");

    // `rigcal publish` on the finished session result, a late subscriber.
    let late = published_to_a_late_subscriber(&sb, &py, &out, &["rgb", "ir_left"]);
    check_session_transforms(&late, &out, "rigcal publish, late subscriber");
    println!("session: base_link -> camera_rgb and camera_rgb -> camera_ir_left on /tf_static, live and latched");
}

//! `rigcal synth session`: the simulator plus the recorder. The recording
//! holds what a live session would, the rendered images are detectable,
//! and truth.json names the transforms and the views kept.

mod common;
use common::*;

use std::path::Path;

use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayImage};
use rigcal_messages::{CommandKind, PixelFormat, PoseFrame, FLAG_END_OF_STREAM};
use rigcal_recording::{read_recording, ReplayItem};

#[test]
fn a_session_recording_replays_with_truth() {
    let out = tempfile::tempdir().unwrap();
    let status = rigcal()
        .args([
            "synth",
            "session",
            "--seed",
            "4",
            "--cameras",
            "rgb,ir_left",
            "--corner-noise",
            "0.3",
            "--out",
        ])
        .arg(out.path())
        .status()
        .unwrap();
    assert!(status.success());
    let rec = read_recording(&out.path().join("session.mcap")).unwrap();
    assert!(rec.damage.is_none());
    assert!(rec
        .pipeline_toml
        .as_deref()
        .unwrap()
        .contains("[scene.rig]"));
    let mut frames = std::collections::BTreeMap::<String, usize>::new();
    let (mut map_poses, mut odom_poses, mut lifts, mut corners) = (0, 0, 0, 0);
    let (mut goals, mut captures) = (0, 0);
    let mut detected = 0;
    let config = DetectorConfig::new(BoardSize::new(9, 6).unwrap());
    for item in &rec.items {
        match item {
            ReplayItem::Frame { header, .. } if header.flags & FLAG_END_OF_STREAM != 0 => {}
            ReplayItem::Frame { header, pixels } => {
                *frames.entry(header.camera_id.to_string()).or_default() += 1;
                if header.camera_id.as_str() == "ir_left"
                    && header.pixel_format().unwrap() == PixelFormat::Gray8
                {
                    let img = GrayImage::new(
                        pixels,
                        header.width as usize,
                        header.height as usize,
                        header.stride as usize,
                    )
                    .unwrap();
                    if detect_chessboard(&img, &config).found {
                        detected += 1;
                    }
                }
            }
            ReplayItem::Pose(p) => match p.frame().unwrap() {
                PoseFrame::Map => map_poses += 1,
                PoseFrame::Odom => odom_poses += 1,
                PoseFrame::Truth => panic!("a session recording carries no truth poses"),
            },
            ReplayItem::Lift(_) => lifts += 1,
            ReplayItem::Corners(c) if !c.is_end_of_stream() => corners += 1,
            ReplayItem::Command(c) => match c.kind().unwrap() {
                CommandKind::GoToWaypoint => goals += 1,
                CommandKind::CaptureNow => captures += 1,
                _ => {}
            },
            _ => {}
        }
    }
    // 5 waypoints x 2 heights, one station per waypoint; every capture
    // renders every camera and depth, with both cameras' true corners.
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("truth.json")).unwrap())
            .unwrap();
    let views = truth["views"].as_array().unwrap();
    assert_eq!(views.len(), 10, "{truth}");
    assert_eq!(goals, 5);
    assert!(captures >= 10, "{captures} captures");
    let n = frames.get("rgb").copied().unwrap_or(0);
    assert_eq!(n, captures, "{frames:?}");
    assert_eq!(frames.get("ir_left"), Some(&n), "{frames:?}");
    assert_eq!(frames.get("depth"), Some(&n), "{frames:?}");
    assert_eq!(corners, 2 * n);
    // Poses stream on the run's clock; the lift reports as it moves.
    assert!(
        map_poses >= 5 && odom_poses >= 5 && lifts >= 10,
        "{map_poses} {odom_poses} {lifts}"
    );
    assert!(
        detected >= 8,
        "the detector found the board in {detected} of {n} IR frames"
    );
    // Every view kept names the frames it was taken in.
    for v in views {
        let seq = v["frame_seq"].as_u64().unwrap();
        assert!(seq >= 1 && seq as usize <= n, "{v}");
    }
    let children: Vec<&str> = truth["extrinsics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["child"].as_str().unwrap())
        .collect();
    assert_eq!(children, ["camera_rgb", "camera_ir_left", "camera_ir_left"]);
    assert_eq!(truth["extrinsics"][0]["parent"], "base");
    assert_eq!(truth["cameras"]["rgb"]["model"], "brown5");
}

#[test]
fn bad_arguments_are_named() {
    let out = tempfile::tempdir().unwrap();
    for (args, expect) in [
        (vec!["--loc-noise", "10,0.5"], "--loc-noise"),
        (vec!["--camera-in-base", "1 2 3"], "--camera-in-base"),
        (vec!["--cameras", "thermal"], "thermal"),
        (vec!["--turns=10,400"], "--turns"),
        (vec!["--corner-noise=-1"], "--corner-noise"),
    ] {
        let o = rigcal()
            .args(["synth", "session", "--out"])
            .arg(out.path().join("x"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(expect) && !err.contains("panicked"),
            "{err}"
        );
    }
    assert!(!Path::new(&out.path().join("x/session.mcap")).exists());
}

/// Simulate, then solve offline: every method's estimate is near the truth
/// and the camera-to-camera transform matches the simulated unit.
#[test]
fn a_simulated_session_solves_to_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let status = rigcal()
        .args([
            "synth",
            "session",
            "--seed",
            "9",
            "--cameras",
            "rgb,ir_left",
            "--turns=-20,20",
            "--out",
        ])
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(status.success());
    let out = dir.path().join("out");
    let status = rigcal()
        .args(["solve-session", "--recording"])
        .arg(dir.path().join("session.mcap"))
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let read = |p: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let truth = read(dir.path().join("truth.json"));
    let summary = read(out.join("summary.json"));
    let t = |e: &serde_json::Value, k: usize| e["matrix"][k][3].as_f64().unwrap();
    let find =
        |doc: &serde_json::Value, parent: &str, child: &str, method: &str| -> serde_json::Value {
            doc["extrinsics"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e["parent"] == parent && e["child"] == child && e["method"] == method)
                .unwrap_or_else(|| panic!("no {parent}->{child} {method} in {doc}"))
                .clone()
        };
    let true_mount = find(&truth, "base", "camera_rgb", "truth");
    for method in ["se3", "fused"] {
        let e = find(&summary, "base", "camera_rgb", method);
        for (k, key) in [(0, "x_mm"), (1, "y_mm"), (2, "z_mm")] {
            let err_mm = (t(&e, k) - t(&true_mount, k)).abs() * 1e3;
            let sd = e["std_dev"][key].as_f64().unwrap();
            assert!(
                err_mm < 4.0 * sd + 0.5,
                "{method} {key}: error {err_mm} mm, sd {sd} mm"
            );
        }
    }
    let paper = find(&summary, "base", "camera_rgb", "paper");
    assert!(
        paper["std_dev"]["roll_deg"].is_null(),
        "the paper's rotation is assumed, not estimated"
    );
    let stereo = find(&summary, "camera_rgb", "camera_ir_left", "stereo");
    let true_rel = find(&truth, "camera_rgb", "camera_ir_left", "truth");
    for k in 0..3 {
        assert!(
            (t(&stereo, k) - t(&true_rel, k)).abs() < 0.001,
            "camera-to-camera axis {k}"
        );
    }
    let rgb = read(out.join("rgb/calibration.json"));
    assert_eq!(rgb["extrinsics"].as_array().unwrap().len(), 3);
    let fx = rgb["camera_matrix"][0][0].as_f64().unwrap();
    assert!((fx / 900.0 - 1.0).abs() < 0.01, "fx {fx}");
}

//! A simulated robot session through the real pipeline: `rigcal synth
//! session`, then `rigcal run --recording DIR` (replay -> detector ->
//! solver with depth, poses, lift states and commands -> publisher) gives
//! camera-to-base and camera-to-camera with uncertainties, the same bytes
//! as the offline `rigcal solve-session`, and survives a killed solver.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rigcal_tests::*;
use serde_json::Value;

const T: Duration = Duration::from_secs(180);

fn synth(sb: &Sandbox, seed: &str) -> PathBuf {
    sb.synth_session(seed, &["--cameras", "rgb,ir_left"])
}

fn json(p: &Path) -> Value {
    serde_json::from_slice(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn entry<'a>(doc: &'a Value, parent: &str, child: &str, method: &str) -> &'a Value {
    doc["extrinsics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["parent"] == parent && e["child"] == child && e["method"] == method)
        .unwrap_or_else(|| panic!("no {method} {parent} -> {child} in {doc:#}"))
}

fn translation(e: &Value) -> [f64; 3] {
    let m = &e["matrix"];
    [0, 1, 2].map(|i| m[i][3].as_f64().unwrap())
}

#[test]
fn a_simulated_session_replays_end_to_end_like_the_offline_solve() {
    let sb = Sandbox::new("session");
    let dir = synth(&sb, "11");
    let out = sb.path("out");
    let o = sb.run(
        &[
            "run",
            "--recording",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    assert!(log.contains("the session's pipeline"), "{log}");

    let summary = json(&out.join("summary.json"));
    let truth = json(&dir.join("truth.json"));
    let true_mount = translation(entry(&truth, "base", "camera_rgb", "truth"));
    for method in ["paper", "se3", "fused"] {
        entry(&summary, "base", "camera_rgb", method);
    }
    // SE(3): the height is fixed by the rig to well under a millimetre;
    // x and y within four of the standard deviations it reports.
    let se3 = entry(&summary, "base", "camera_rgb", "se3");
    let t = translation(se3);
    let sd = &se3["std_dev"];
    assert!(
        (t[2] - true_mount[2]).abs() < 1e-3,
        "z {t:?} vs {true_mount:?}"
    );
    for (i, key) in [(0, "x_mm"), (1, "y_mm")] {
        let s = sd[key].as_f64().unwrap() * 1e-3;
        assert!(s > 0.0 && s < 0.02, "{key} {s}");
        assert!(
            (t[i] - true_mount[i]).abs() < 4.0 * s,
            "{key}: {} vs {} (sd {s})",
            t[i],
            true_mount[i]
        );
    }
    // Camera-to-camera from the frames both cameras saw.
    let stereo = entry(&summary, "camera_rgb", "camera_ir_left", "stereo");
    let true_stereo = translation(entry(&truth, "camera_rgb", "camera_ir_left", "truth"));
    let s = translation(stereo);
    let err = (0..3)
        .map(|i| (s[i] - true_stereo[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 1e-3, "stereo {s:?} vs {true_stereo:?}");
    // Each camera's calibration.json holds the extrinsics of which it is the child.
    let rgb = json(&out.join("rgb/calibration.json"));
    let ir = json(&out.join("ir_left/calibration.json"));
    assert!(rgb["extrinsics"]
        .as_array()
        .unwrap()
        .iter()
        .all(|e| e["child"] == "camera_rgb"));
    entry(&ir, "camera_rgb", "camera_ir_left", "stereo");

    // The offline solve of the same recording gives the same bytes.
    let offline = sb.path("offline");
    let o = sb.run(
        &[
            "solve-session",
            "--recording",
            dir.join("session.mcap").to_str().unwrap(),
            "--out",
            offline.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "summary.json",
        "rgb/calibration.json",
        "ir_left/calibration.json",
    ] {
        assert!(
            read(&out.join(f)) == read(&offline.join(f)),
            "{f}: the pipeline and solve-session disagree"
        );
    }
}

#[test]
fn a_solver_killed_mid_session_loses_no_pose_lift_or_view() {
    let sb = Sandbox::new("session_kill");
    let dir = synth(&sb, "12");
    // The session's own pipeline, slowed so the kill lands mid-run.
    let text = std::fs::read_to_string(dir.join("pipeline.toml")).unwrap();
    let slow = text.replace(
        "ack_timeout_ms = 3000 }",
        "ack_timeout_ms = 800, min_interval_ms = 15 }",
    );
    assert_ne!(slow, text, "the session pipeline changed shape");
    let pipeline = dir.join("slow.toml");
    std::fs::write(&pipeline, slow).unwrap();
    let reference = sb.path("undisturbed");
    let o = sb.run_pipeline(&pipeline, &reference, T);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = sb.path("disturbed");
    let child = sb.spawn_pipeline(&pipeline, &out);
    let launcher = child.id();
    let journal = out.join(".run").join("solver.journal.jsonl");
    assert!(
        wait_until(T, || lines_in(&journal) >= 25),
        "the journal never reached 25 lines"
    );
    let pids = children_named(launcher, "rigcal-solver");
    assert_eq!(pids.len(), 1, "{pids:?}");
    kill(pids[0], libc::SIGKILL);
    let o = wait_bounded(child, T);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    assert!(log.contains("[solver] resuming from"), "{log}");
    for f in [
        "summary.json",
        "rgb/calibration.json",
        "ir_left/calibration.json",
    ] {
        assert!(
            read(&out.join(f)) == read(&reference.join(f)),
            "{f}: the killed solver changed the result\n{log}"
        );
    }
}

/// The true pixel of board corner `index` in the view of frame `seq`, from
/// `truth.json` (true lens, mount, base pose and lift height).
fn true_corner(truth: &Value, seq: usize, index: usize) -> [f64; 2] {
    use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
    let iso = |m: &Value| {
        let g = |r: usize, c: usize| m[r][c].as_f64().unwrap();
        let r = Matrix3::from_fn(|i, j| g(i, j));
        Isometry3::from_parts(
            Translation3::new(g(0, 3), g(1, 3), g(2, 3)),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
        )
    };
    let c = &truth["cameras"]["rgb"];
    let k = |r: usize, c_: usize| c["camera_matrix"][r][c_].as_f64().unwrap();
    let d: Vec<f64> = c["distortion"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let camera = rigcal_math::Camera::brown5(
        k(0, 0),
        k(1, 1),
        k(0, 2),
        k(1, 2),
        [d[0], d[1], d[2], d[3], d[4]],
    );
    let mount = iso(&entry(truth, "base", "camera_rgb", "truth")["matrix"]);
    let rig = &truth["rig"];
    let axis = Vector3::new(
        rig["lift_axis"][0].as_f64().unwrap(),
        rig["lift_axis"][1].as_f64().unwrap(),
        rig["lift_axis"][2].as_f64().unwrap(),
    );
    let view = truth["views"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["frame_seq"] == seq as u64)
        .unwrap_or_else(|| panic!("no view of frame {seq} in truth.json"));
    let p = &view["true_map_from_base"];
    let base = rigcal_math::extrinsics::Planar::new(
        p[0].as_f64().unwrap(),
        p[1].as_f64().unwrap(),
        p[2].as_f64().unwrap(),
    );
    let h = view["true_lift_height_m"].as_f64().unwrap();
    let map_from_board = rigcal_math::extrinsics::Rig {
        map_from_rig: iso(&rig["map_from_rig"]),
        lift_axis: nalgebra::Unit::new_normalize(axis),
        rig_from_board_at_zero: iso(&rig["rig_from_board_at_zero"]),
        height_range_m: (0.0, 1.0),
    }
    .map_from_board(h);
    let camera_from_board = (base.isometry() * mount).inverse() * map_from_board;
    let board = rigcal_math::Board::new(9, 6, 0.03).unwrap();
    let q = board.object_point(index / 9, index % 9);
    let u = camera.project(&(camera_from_board * q).coords).unwrap();
    [u.x, u.y]
}

#[test]
fn a_turned_session_labels_its_partial_views_from_the_pose_prior() {
    // At +-35 degrees the turned views see part of the board (or none of
    // it): the detector refuses the partial ones alone, the solve labels
    // them from a full view at the waypoint, the mount and the odometry.
    let sb = Sandbox::new("session_hint");
    let dir = sb.synth_session("21", &["--turns=-35,35", "--odom-noise", "1mm,0.05deg"]);
    let out = sb.path("out");
    let o = sb.run(
        &[
            "run",
            "--recording",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = json(&out.join("summary.json"));
    let notes: Vec<&str> = summary["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    let note = notes
        .iter()
        .find(|n| n.contains("labelled from the pose prior"))
        .unwrap_or_else(|| panic!("no hint note in {notes:?}"));
    // "camera rgb: N of M partial view(s) ..."
    let counts: Vec<usize> = note
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .take(2)
        .collect();
    assert!(counts[1] >= 8 && counts[0] == counts[1], "{note}");
    let cal = json(&out.join("rgb/calibration.json"));
    let used = cal["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["used"] == true)
        .count();
    assert!(used >= 10 + counts[0], "{used} views used; {note}");
    // Every corner the solve used is the true corner of its label.
    let truth = json(&dir.join("truth.json"));
    let mut checked = 0;
    for v in cal["residuals"].as_array().unwrap() {
        let name = v["view"].as_str().unwrap();
        let seq: usize = name.rsplit('-').next().unwrap().parse().unwrap();
        for c in v["corners"].as_array().unwrap() {
            let index = c[0].as_u64().unwrap() as usize;
            let [x, y] = [c[1][0].as_f64().unwrap(), c[1][1].as_f64().unwrap()];
            let t = true_corner(&truth, seq, index);
            assert!(
                (x - t[0]).hypot(y - t[1]) < 1.0,
                "{name} corner {index} at ({x:.1}, {y:.1}), truly at ({:.1}, {:.1})",
                t[0],
                t[1]
            );
            checked += 1;
        }
    }
    assert!(checked > 54 * 10, "{checked} corners checked");
    assert!(
        cal["removed"].as_array().unwrap().is_empty(),
        "{:#}",
        cal["removed"]
    );
    // The offline solve takes the same path.
    let offline = sb.path("offline");
    let o = sb.run(
        &[
            "solve-session",
            "--recording",
            dir.join("session.mcap").to_str().unwrap(),
            "--out",
            offline.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["summary.json", "rgb/calibration.json"] {
        assert!(
            read(&out.join(f)) == read(&offline.join(f)),
            "{f}: the pipeline and solve-session disagree"
        );
    }
}

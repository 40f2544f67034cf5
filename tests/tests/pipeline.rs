//! The default pipeline, run as real processes: it reproduces `rigcal
//! calibrate`, is deterministic, and leaves nothing behind.

use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(120);

fn camera_matrix(path: &std::path::Path) -> Vec<f64> {
    let v: serde_json::Value = serde_json::from_slice(&read(path)).unwrap();
    v["camera_matrix"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
        .collect()
}

#[test]
fn default_pipeline_equals_rigcal_calibrate_and_is_byte_identical_twice() {
    let sb = Sandbox::new("default");
    let (a, b) = (sb.path("a"), sb.path("b"));
    for out in [&a, &b] {
        let o = sb.run(&["run", "pipeline.toml", "--out", out.to_str().unwrap()], T);
        assert!(o.status.success(), "{}", stderr(&o));
        // A clean exit leaves nothing of the run behind.
        assert!(sb.shm_leftovers().is_empty(), "{:?}", sb.shm_leftovers());
        assert_eq!(
            std::fs::read_dir(sb.iox_root()).unwrap().count(),
            0,
            "iceoryx2 root not empty"
        );
        assert!(!out.join(".run").exists());
    }
    for cam in ["left", "right"] {
        let (fa, fb) = (
            a.join(cam).join("calibration.json"),
            b.join(cam).join("calibration.json"),
        );
        assert!(
            read(&fa) == read(&fb),
            "{cam}: two runs of the same recording differ"
        );

        // `rigcal calibrate` on the same images.
        let mut images: Vec<String> = std::fs::read_dir(repo().join("data/opencv-stereo-640x480"))
            .unwrap()
            .flatten()
            .map(|e| e.path().display().to_string())
            .filter(|p| p.rsplit('/').next().unwrap().starts_with(cam) && p.ends_with(".jpg"))
            .collect();
        images.sort();
        let cal_out = sb.path(&format!("cal-{cam}"));
        let mut args = vec![
            "calibrate",
            "--board",
            "9x6",
            "--square",
            "30mm",
            "--out",
            cal_out.to_str().unwrap(),
        ];
        args.extend(images.iter().map(String::as_str));
        let o = sb.run(&args, T);
        assert!(o.status.success(), "{}", stderr(&o));
        let k_cli = camera_matrix(&cal_out.join("calibration.json"));
        let k_run = camera_matrix(&fa);
        for (x, y) in k_cli.iter().zip(&k_run) {
            let rel = if *x == 0.0 {
                y.abs()
            } else {
                ((x - y) / x).abs()
            };
            assert!(
                rel <= 1e-9,
                "{cam}: K differs: pipeline {k_run:?} vs calibrate {k_cli:?}"
            );
        }
    }
}

/// The default pipeline also reports the left-to-right transform of the
/// stereo pair: about 100 mm (OpenCV's stereoCalibrate: 100.1 mm; Bouguet's
/// toolbox: 99.8 mm), with a standard deviation.
#[test]
fn default_pipeline_reports_the_stereo_baseline() {
    let sb = Sandbox::new("stereo");
    let out = sb.path("out");
    let o = sb.run(&["run", "pipeline.toml", "--out", out.to_str().unwrap()], T);
    assert!(o.status.success(), "{}", stderr(&o));
    let right: serde_json::Value =
        serde_json::from_slice(&read(&out.join("right/calibration.json"))).unwrap();
    let e = &right["extrinsics"][0];
    assert_eq!(
        (
            e["parent"].as_str(),
            e["child"].as_str(),
            e["method"].as_str()
        ),
        (Some("camera_left"), Some("camera_right"), Some("stereo"))
    );
    let t: Vec<f64> = (0..3)
        .map(|k| e["matrix"][k][3].as_f64().unwrap())
        .collect();
    let baseline_mm = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() * 1e3;
    assert!(
        (baseline_mm - 100.1).abs() < 0.5,
        "baseline {baseline_mm} mm"
    );
    let sd = e["std_dev"]["x_mm"].as_f64().unwrap();
    assert!(sd > 0.0 && sd < 0.5, "sigma x {sd} mm");
    let left: serde_json::Value =
        serde_json::from_slice(&read(&out.join("left/calibration.json"))).unwrap();
    assert!(
        left["extrinsics"].as_array().unwrap().is_empty(),
        "the reference camera has no camera-to-camera entry"
    );
}

#[test]
fn check_accepts_the_default_pipeline() {
    let sb = Sandbox::new("check");
    let o = sb.run(&["check"], T);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("is valid") && stdout.contains("detector"),
        "{stdout}"
    );
}

/// `cpus` in a node's table places its process: the launcher passes it,
/// the runtime applies it to every thread. The CPU is the last this test
/// may use (the launcher and its nodes inherit that set), so the check
/// reads back a change wherever more than one CPU is allowed.
#[test]
fn a_node_runs_on_the_cpus_its_table_names() {
    let allowed = |pid: u32| {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
                    .map(|v| v.trim().to_string())
            })
    };
    // A list such as `0-3` or `0,2`: its last number is the last CPU.
    let mine = allowed(std::process::id()).unwrap();
    let cpu = mine.rsplit([',', '-']).next().unwrap().to_string();
    if mine == cpu {
        eprintln!("only CPU {cpu} is allowed here: pinning to it changes nothing");
    }
    let sb = Sandbox::new("cpus");
    let cpus_line = format!("kind = \"detector\"\ncpus = [{cpu}]\n");
    let text = default_pipeline_with(&[
        (
            "ack_timeout_ms = 1500 }",
            "ack_timeout_ms = 1500, min_interval_ms = 40 }",
        ),
        ("kind = \"detector\"\n", &cpus_line),
    ]);
    let p = sb.pipeline("pinned.toml", &text);
    let out = sb.path("out");
    let child = sb.spawn_pipeline(&p, &out);
    let launcher = child.id();
    let mut seen = None;
    let pinned = wait_until(Duration::from_secs(30), || {
        let pids = children_named(launcher, "rigcal-detector");
        seen = pids.first().and_then(|&p| allowed(p));
        seen.as_deref() == Some(cpu.as_str())
    });
    let o = wait_bounded(child, T);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(pinned, "the detector's affinity was {seen:?}, not {cpu}");
}

/// A result document larger than its port's `max_bytes` (a pipeline sized
/// for fewer views than it got) is a configuration the same result meets
/// again: the solver stops once, names the port, its limit and the fix, and
/// the launcher does not re-solve it on restart after restart.
#[test]
fn a_result_larger_than_its_port_stops_the_solver_once_and_names_the_port() {
    let sb = Sandbox::new("toolarge");
    let text = default_pipeline_with(&[(
        "outputs.result = { type = \"CalibrationResult\", max_bytes = 1048576",
        "outputs.result = { type = \"CalibrationResult\", max_bytes = 4096",
    )]);
    let pipeline = sb.pipeline("pipeline.toml", &text);
    let out = sb.path("out");
    let o = sb.run_pipeline(&pipeline, &out, T);
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("exceeds the port's max_bytes = 4096")
            && err.contains("raise `max_bytes` of `outputs.result`"),
        "{err}"
    );
    assert!(!err.contains("restarting node `solver`"), "{err}");
    assert!(
        out.join(".run/solver.journal.jsonl").exists(),
        "the views are journaled for the next run: {err}"
    );
}

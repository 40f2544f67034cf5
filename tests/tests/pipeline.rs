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

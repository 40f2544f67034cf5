//! `rigcal calibrate` end to end: the real binary on the committed fixtures
//! and on bad input.

mod common;
use common::*;

use std::path::{Path, PathBuf};

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// OpenCV's calibrateCamera and rigcal solve the same problem on the same
/// corners (data/fixtures, made by tools/bench/opencv_corners.py): K and the
/// RMS must agree to 0.1%. (Outlier rejection is off: OpenCV has none.)
#[test]
fn matches_opencv_on_the_bundled_left_images() {
    for side in ["left", "right"] {
        let out = tempfile::tempdir().unwrap();
        let corners = repo().join(format!("data/fixtures/opencv-{side}-corners.json"));
        let status = rigcal()
            .args(["calibrate", "--no-outlier-rejection", "--corners"])
            .arg(&corners)
            .arg("--out")
            .arg(out.path())
            .status()
            .unwrap();
        assert!(status.success());
        let ours = read_json(&out.path().join("calibration.json"));
        let cv = read_json(&repo().join(format!("data/fixtures/opencv-{side}-calibration.json")));
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        let (a, b) = (
            ours["rms_px"].as_f64().unwrap(),
            cv["rms_px"].as_f64().unwrap(),
        );
        // Ours may only be lower (a better minimum), never higher.
        assert!(a <= b * 1.001, "{side}: rms {a} vs OpenCV {b}");
        for (r, c) in [(0, 0), (1, 1), (0, 2), (1, 2)] {
            let x = ours["camera_matrix"][r][c].as_f64().unwrap();
            let y = cv["camera_matrix"][r][c].as_f64().unwrap();
            assert!(rel(x, y) < 1e-3, "{side}: K[{r}][{c}] {x} vs OpenCV {y}");
        }
        for key in ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"] {
            assert!(ours["std_dev"][key].as_f64().unwrap() > 0.0, "{key}");
        }
        assert_eq!(ours["views"].as_array().unwrap().len(), 13);
        assert_eq!(ours["model"], "brown5");
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn fixture_with(edit: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut doc = read_json(&repo().join("data/fixtures/opencv-left-corners.json"));
    edit(&mut doc);
    serde_json::to_string(&doc).unwrap()
}

fn fails_naming(args: &[&str], file: &Path, expect: &[&str]) {
    let out_dir = tempfile::tempdir().unwrap();
    let out = rigcal()
        .arg("calibrate")
        .args(args)
        .arg("--corners")
        .arg(file)
        .arg("--out")
        .arg(out_dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "must fail: {stderr}");
    assert_eq!(
        out.status.code(),
        Some(1),
        "an error exit, not a panic: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    for e in expect {
        assert!(stderr.contains(e), "stderr lacks '{e}': {stderr}");
    }
    assert!(!out_dir.path().join("calibration.json").exists());
}

#[test]
fn bad_corner_files_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        dir.path(),
        "malformed.json",
        "{\"image_size\": [640, 480], \"views\": [",
    );
    fails_naming(&[], &f, &["malformed.json", "not a corners.json"]);

    let f = write(
        dir.path(),
        "count.json",
        &fixture_with(|d| {
            d["views"][2]["corners"].as_array_mut().unwrap().pop();
        }),
    );
    fails_naming(&[], &f, &["count.json", "left03.jpg", "53"]);

    // JSON has no NaN; an overflowing literal is the way a NaN/inf arrives.
    let text = fixture_with(|_| {}).replacen("244.4052734375", "1e999", 1);
    let f = write(dir.path(), "inf.json", &text);
    fails_naming(&[], &f, &["inf.json"]);

    let f = write(
        dir.path(),
        "few.json",
        &fixture_with(|d| {
            let v = d["views"].as_array_mut().unwrap();
            v.truncate(2);
        }),
    );
    fails_naming(&[], &f, &["few.json", "at least 3 usable views, got 2"]);

    // Every view collinear: keep the first board row only.
    let f = write(
        dir.path(),
        "collinear.json",
        &fixture_with(|d| {
            for v in d["views"].as_array_mut().unwrap() {
                for c in v["corners"].as_array_mut().unwrap().iter_mut().skip(9) {
                    *c = serde_json::Value::Null;
                }
            }
        }),
    );
    fails_naming(&[], &f, &["collinear.json", "left01.jpg", "collinear"]);

    let f = write(dir.path(), "ok.json", &fixture_with(|_| {}));
    fails_naming(&["--board", "7x5"], &f, &["ok.json", "9x6", "7x5"]);
    let missing = dir.path().join("missing.json");
    fails_naming(&[], &missing, &["missing.json"]);
}

#[test]
fn square_sizes_need_units() {
    let out = rigcal()
        .args(["calibrate", "--board", "9x6", "--square", "30", "x.png"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs a unit"));
}

#[test]
fn paper_aggregation_is_reported_beside_the_joint_solve() {
    let out = tempfile::tempdir().unwrap();
    let corners = repo().join("data/fixtures/opencv-left-corners.json");
    let status = rigcal()
        .args(["calibrate", "--fix-k3", "--run-size", "4", "--corners"])
        .arg(&corners)
        .arg("--out")
        .arg(out.path())
        .status()
        .unwrap();
    assert!(status.success());
    let doc = read_json(&out.path().join("calibration.json"));
    let agg = &doc["aggregation"];
    assert_eq!(agg["runs"].as_array().unwrap().len(), 4);
    let fx = agg["camera_matrix"][0][0].as_f64().unwrap();
    let joint = doc["camera_matrix"][0][0].as_f64().unwrap();
    assert!(
        (fx - joint).abs() < 0.05 * joint,
        "aggregated {fx} vs joint {joint}"
    );
}

/// The whole desk workflow on the bundled images: detect, calibrate, write
/// the result and the detected corners.
#[test]
fn calibrates_the_bundled_left_images() {
    let out = tempfile::tempdir().unwrap();
    let images: Vec<PathBuf> = (1..=14)
        .filter(|i| *i != 10)
        .map(|i| repo().join(format!("data/opencv-stereo-640x480/left{i:02}.jpg")))
        .collect();
    let status = rigcal()
        .args(["calibrate", "--board", "9x6", "--square", "30mm", "--out"])
        .arg(out.path())
        .args(&images)
        .status()
        .unwrap();
    assert!(status.success());
    let cal = read_json(&out.path().join("calibration.json"));
    let used = cal["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["used"] == true)
        .count();
    assert_eq!(used, 13);
    // Our corners fit better than OpenCV's cornerSubPix corners (0.409 px).
    assert!(cal["rms_px"].as_f64().unwrap() < 0.3, "{}", cal["rms_px"]);
    let fx = cal["camera_matrix"][0][0].as_f64().unwrap();
    assert!((fx - 536.07).abs() < 5.0, "fx {fx}");
    let corners = read_json(&out.path().join("corners.json"));
    assert_eq!(corners["views"].as_array().unwrap().len(), 13);
}

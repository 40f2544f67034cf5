//! Stereo calibration: synthetic ground truth and the bundled OpenCV pairs.

use std::path::Path;

use nalgebra::{Isometry3, Vector2, Vector3};
use rigcal_math::calibrate::{CalibrationOptions, ViewObservation};
use rigcal_math::stereo::stereo_calibrate;
use rigcal_math::synth::{self, PoseSpec};
use rigcal_math::{Board, Camera};

fn load(path: &Path) -> Vec<ViewObservation> {
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    doc["views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| ViewObservation {
            name: v["name"].as_str().unwrap().to_string(),
            corners: v["corners"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| {
                    c.as_array()
                        .map(|p| Vector2::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
                })
                .collect(),
        })
        .collect()
}

#[test]
fn bundled_opencv_pairs_give_a_100_mm_baseline() {
    let fixtures = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/fixtures"));
    let left = load(&fixtures.join("opencv-left-corners.json"));
    let right = load(&fixtures.join("opencv-right-corners.json"));
    let board = Board::new(9, 6, 0.03).unwrap();
    let s = stereo_calibrate(
        &board,
        [[640, 480]; 2],
        [&left, &right],
        &CalibrationOptions::default(),
    )
    .unwrap();
    println!(
        "baseline {:.2} +- {:.2} mm, t = {:?}, rms {:.3} px, {} frames",
        s.baseline_m * 1e3,
        s.baseline_std_m * 1e3,
        s.extrinsic.parent_from_child.translation.vector.as_slice(),
        s.rms_px,
        s.frames_used
    );
    assert!(
        (s.baseline_m - 0.1001).abs() < 0.001,
        "baseline {} m",
        s.baseline_m
    );
    assert!(
        s.baseline_std_m > 0.0 && s.baseline_std_m < 0.001,
        "sigma {}",
        s.baseline_std_m
    );
}

#[test]
fn synthetic_rig_is_recovered_with_honest_sigma() {
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam0 = synth::default_camera();
    let cam1 = Camera::brown5(905.0, 903.0, 636.0, 362.0, [-0.18, 0.04, 0.0, 0.0, 0.0]);
    let rel = Isometry3::new(
        Vector3::new(0.05, 0.001, -0.002),
        Vector3::new(0.002, -0.01, 0.003),
    );
    let mut sq = 0.0;
    let mut sd = 0.0;
    let n = 12;
    for seed in 0..n {
        let mut rng = synth::rng(300 + seed);
        let poses = synth::board_poses(
            &mut rng,
            &cam0,
            [1280, 720],
            &board,
            &PoseSpec::default(),
            15,
        )
        .unwrap();
        // Keep frames that camera 1 sees whole too.
        let obs0 = synth::observe(&mut rng, &cam0, [1280, 720], &board, &poses, 0.3);
        let poses1: Vec<_> = poses.iter().map(|p| rel.inverse() * p).collect();
        let obs1 = synth::observe(&mut rng, &cam1, [1280, 720], &board, &poses1, 0.3);
        let to_views = |o: Vec<Vec<Option<Vector2<f64>>>>| -> Vec<ViewObservation> {
            o.into_iter()
                .enumerate()
                .map(|(i, corners)| ViewObservation {
                    name: format!("f{i}"),
                    corners,
                })
                .collect()
        };
        let (v0, v1) = (to_views(obs0), to_views(obs1));
        let s = stereo_calibrate(
            &board,
            [[1280, 720]; 2],
            [&v0, &v1],
            &CalibrationOptions::default(),
        )
        .unwrap();
        let e = s.extrinsic.parent_from_child.translation.vector.x - rel.translation.vector.x;
        sq += e * e;
        sd += (s.extrinsic.std_dev.x_mm.unwrap() * 1e-3).powi(2);
    }
    let (rmse, rms_sd) = ((sq / n as f64).sqrt(), (sd / n as f64).sqrt());
    assert!(rmse < 0.001, "baseline x RMSE {rmse} m");
    assert!(
        (0.6..1.6).contains(&(rms_sd / rmse)),
        "sigma {rms_sd} vs RMSE {rmse}"
    );
}

#[test]
fn without_outlier_rejection_matches_opencv_stereo_calibrate() {
    // tools/bench/opencv_stereo.py: OpenCV 5.1 stereoCalibrate on the same
    // fixtures (all corners) gives a 100.14 mm baseline.
    let fixtures = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/fixtures"));
    let left = load(&fixtures.join("opencv-left-corners.json"));
    let right = load(&fixtures.join("opencv-right-corners.json"));
    let board = Board::new(9, 6, 0.03).unwrap();
    let mut opts = CalibrationOptions::default();
    opts.outliers.enabled = false;
    let s = stereo_calibrate(&board, [[640, 480]; 2], [&left, &right], &opts).unwrap();
    println!(
        "all corners: baseline {:.3} +- {:.3} mm, rms {:.3} px",
        s.baseline_m * 1e3,
        s.baseline_std_m * 1e3,
        s.rms_px
    );
    assert!(
        (s.baseline_m - 0.10014).abs() < 0.0002,
        "baseline {}",
        s.baseline_m
    );
}

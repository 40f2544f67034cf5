//! Hand-eye on the real ETH recordings (data/ethz-handeye-*), against
//! OpenCV's calibrateHandEye (Park) on the same pose selection
//! (data/fixtures/opencv-handeye-*.json, made by tools/bench/opencv_handeye.py).

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use rigcal_math::handeye::hand_eye;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// `t, x, y, z, qx, qy, qz, qw` per line.
fn load(path: &Path) -> Vec<(f64, Isometry3<f64>)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
            let q = UnitQuaternion::from_quaternion(Quaternion::new(v[7], v[4], v[5], v[6]));
            (
                v[0],
                Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), q),
            )
        })
        .collect()
}

fn check(folder: &str, stem: &str, fixture: &str) {
    let dir = repo().join("data").join(folder);
    let bh = load(&dir.join(format!("{stem}_B_H.csv")));
    let we = load(&dir.join(format!("{stem}_W_E.csv")));
    let doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("data/fixtures").join(fixture)).unwrap(),
    )
    .unwrap();
    let poses = doc["poses"].as_u64().unwrap() as usize;
    let max_dt = doc["max_dt_s"].as_f64().unwrap();
    let step = we.len() / poses;
    let (mut hands, mut targets) = (Vec::new(), Vec::new());
    for k in 0..poses {
        let (t, eye_in_world) = we[k * step];
        let (j, _) = bh
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 .0 - t).abs().total_cmp(&(b.1 .0 - t).abs()))
            .unwrap();
        if (bh[j].0 - t).abs() > max_dt {
            continue;
        }
        hands.push(bh[j].1);
        targets.push(eye_in_world.inverse());
    }
    assert_eq!(hands.len() as u64, doc["pairs_used"].as_u64().unwrap());
    let he = hand_eye(&hands, &targets, None).unwrap();
    assert!(!he.planar);
    let est = he.hand_from_camera.unwrap();
    let r: Vec<Vec<f64>> =
        serde_json::from_value(doc["hand_from_camera_rotation"].clone()).unwrap();
    let t: Vec<f64> =
        serde_json::from_value(doc["hand_from_camera_translation_m"].clone()).unwrap();
    let cv_r = Matrix3::from_fn(|i, j| r[i][j]);
    let cv_q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&cv_r));
    let dt = (est.translation.vector - Vector3::new(t[0], t[1], t[2])).norm();
    let dr = est.rotation.angle_to(&cv_q).to_degrees();
    println!(
        "{folder}: {} poses, |dt| = {:.3} mm, rotation {dr:.4} deg",
        hands.len(),
        dt * 1e3
    );
    assert!(dt < 0.01, "{folder}: translation differs by {dt} m");
    assert!(dr < 0.2, "{folder}: rotation differs by {dr} deg");
}

#[test]
fn agrees_with_opencv_park_on_the_sr300_arm() {
    check(
        "ethz-handeye-sr300-arm",
        "robot_arm",
        "opencv-handeye-sr300-arm.json",
    );
}

#[test]
fn agrees_with_opencv_park_on_the_primesense_vicon() {
    check(
        "ethz-handeye-primesense-vicon",
        "prime_sense_1",
        "opencv-handeye-primesense-vicon.json",
    );
}

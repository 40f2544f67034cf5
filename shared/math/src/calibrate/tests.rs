//! Tests of [`super::calibrate`] on seeded synthetic data: exact recovery,
//! fixed parameters, outliers, robust losses, degenerate and malformed input.

use super::*;
use crate::synth;

fn views_from(obs: Vec<Vec<Option<Vector2<f64>>>>) -> Vec<ViewObservation> {
    obs.into_iter()
        .enumerate()
        .map(|(i, corners)| ViewObservation {
            name: format!("view{i:02}"),
            corners,
        })
        .collect()
}

fn dataset(
    seed: u64,
    sigma: f64,
    spec: &synth::PoseSpec,
    n: usize,
) -> (Camera, Board, Vec<ViewObservation>) {
    let mut rng = synth::rng(seed);
    let camera = synth::default_camera();
    let board = Board::new(9, 6, 0.03).unwrap();
    let poses = synth::board_poses(&mut rng, &camera, [1280, 720], &board, spec, n).unwrap();
    let obs = synth::observe(&mut rng, &camera, [1280, 720], &board, &poses, sigma);
    (camera, board, views_from(obs))
}

#[test]
fn noise_free_data_is_recovered_exactly() {
    for model in [CameraModel::Brown5, CameraModel::Brown8] {
        let (truth, board, views) = dataset(1, 0.0, &synth::PoseSpec::default(), 15);
        let opts = CalibrationOptions {
            model,
            ..Default::default()
        };
        let cal = calibrate(&board, [1280, 720], &views, &opts).unwrap();
        assert!(cal.rms_px < 1e-6, "{model}: rms {}", cal.rms_px);
        assert!(
            (cal.camera.fx - truth.fx).abs() < 1e-4,
            "{model}: {:?}",
            cal.camera
        );
        assert!(
            (cal.camera.cy - truth.cy).abs() < 1e-4,
            "{model}: {:?}",
            cal.camera
        );
        assert!(cal.removed.is_empty());
    }
}

#[test]
fn fisheye_model_recovers_a_kb4_camera() {
    let mut rng = synth::rng(5);
    let truth = Camera::kb4(600.0, 600.0, 640.0, 360.0, [0.05, -0.02, 0.004, -0.001]);
    let board = Board::new(9, 6, 0.03).unwrap();
    let poses = synth::board_poses(
        &mut rng,
        &truth,
        [1280, 720],
        &board,
        &synth::PoseSpec::default(),
        15,
    )
    .unwrap();
    let obs = synth::observe(&mut rng, &truth, [1280, 720], &board, &poses, 0.0);
    let opts = CalibrationOptions {
        model: CameraModel::KannalaBrandt4,
        ..Default::default()
    };
    let cal = calibrate(&board, [1280, 720], &views_from(obs), &opts).unwrap();
    assert!(cal.rms_px < 1e-6, "rms {}", cal.rms_px);
    assert!((cal.camera.fx - 600.0).abs() < 1e-3, "{:?}", cal.camera);
}

#[test]
fn fixed_parameters_stay_fixed() {
    let (_, board, views) = dataset(2, 0.2, &synth::PoseSpec::default(), 12);
    let opts = CalibrationOptions {
        fix: FixedParameters {
            k3: true,
            aspect_ratio: true,
            zero_tangential: true,
            principal_point: true,
        },
        ..Default::default()
    };
    let cal = calibrate(&board, [1280, 720], &views, &opts).unwrap();
    let c = cal.camera;
    assert_eq!(c.distortion[4], 0.0);
    assert_eq!((c.distortion[2], c.distortion[3]), (0.0, 0.0));
    assert!((c.fx - c.fy).abs() < 1e-9);
    assert_eq!((c.cx, c.cy), (639.5, 359.5));
    for name in ["k3", "p1", "p2", "cx", "cy"] {
        assert_eq!(cal.std_dev(name), Some(0.0), "{name}");
    }
    assert!(cal.std_dev("fx").unwrap() > 0.0);
}

#[test]
fn gross_outliers_are_removed_and_reported() {
    let (truth, board, mut views) = dataset(3, 0.2, &synth::PoseSpec::default(), 15);
    // Corrupt three corners and a whole view (a mislabelled board, shifted by one column).
    for (v, c) in [(0, 10), (4, 20), (9, 33)] {
        let p = views[v].corners[c].unwrap();
        views[v].corners[c] = Some(p + Vector2::new(8.0, -6.0));
    }
    let shifted: Vec<_> = views[7]
        .corners
        .iter()
        .enumerate()
        .map(|(i, _)| {
            if i % 9 < 8 {
                views[7].corners[i + 1]
            } else {
                views[7].corners[i]
            }
        })
        .collect();
    views[7].corners = shifted;
    let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
    let removed_corners: Vec<_> = cal
        .removed
        .iter()
        .filter_map(|r| r.corner.map(|c| (r.view.clone(), c)))
        .collect();
    for (v, c) in [(0, 10), (4, 20), (9, 33)] {
        assert!(
            removed_corners.contains(&(format!("view{v:02}"), c))
                || cal.camera_from_board[v].is_none(),
            "corner {v}/{c} not removed: {:?}",
            cal.removed
        );
    }
    assert!(
        cal.camera_from_board[7].is_none(),
        "the shifted view must go: {:?}",
        cal.removed
    );
    assert!((cal.camera.fx - truth.fx).abs() < 5.0, "{:?}", cal.camera);
    assert!(cal.rms_px < 0.35, "rms {}", cal.rms_px);
}

#[test]
fn robust_losses_converge_on_clean_data() {
    let (truth, board, views) = dataset(4, 0.3, &synth::PoseSpec::default(), 15);
    for loss in [
        RobustLoss::Huber { threshold_px: 1.0 },
        RobustLoss::Cauchy { scale_px: 1.0 },
    ] {
        let opts = CalibrationOptions {
            loss,
            ..Default::default()
        };
        let cal = calibrate(&board, [1280, 720], &views, &opts).unwrap();
        assert!(
            (cal.camera.fx - truth.fx).abs() < 10.0,
            "{loss:?}: {:?}",
            cal.camera
        );
    }
}

#[test]
fn fronto_parallel_views_warn_and_report_large_uncertainty() {
    let (_, board, views) = dataset(6, 0.5, &synth::PoseSpec::fronto_parallel(5.0), 15);
    let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
    assert!(
        cal.warnings
            .iter()
            .any(|w| matches!(w, CalibrationWarning::NearlyParallelViews { .. })),
        "{:?}",
        cal.warnings
    );
    assert!(
        cal.std_dev("fx").unwrap() > 20.0,
        "sigma fx {:?}",
        cal.std_dev("fx")
    );
}

#[test]
fn too_few_views_name_the_unusable_ones() {
    let (_, board, mut views) = dataset(7, 0.2, &synth::PoseSpec::default(), 4);
    // Make two views collinear: keep only their first row.
    for v in views.iter_mut().take(2) {
        for c in v.corners.iter_mut().skip(9) {
            *c = None;
        }
    }
    let err = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap_err();
    match &err {
        CalibrationError::TooFewViews {
            need: 3,
            got: 2,
            rejected,
        } => {
            assert_eq!(rejected.len(), 2);
            assert!(
                rejected[0].0 == "view00" && rejected[0].1.contains("collinear"),
                "{rejected:?}"
            );
        }
        e => panic!("unexpected {e:?}"),
    }
    assert!(err.to_string().contains("view01"));
}

#[test]
fn wrong_corner_counts_and_nan_are_errors() {
    let (_, board, mut views) = dataset(8, 0.2, &synth::PoseSpec::default(), 4);
    views[1].corners.pop();
    let err = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap_err();
    assert!(
        matches!(err, CalibrationError::WrongCornerCount { got: 53, .. }),
        "{err}"
    );
    views[1].corners.push(Some(Vector2::new(f64::NAN, 1.0)));
    let err = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap_err();
    assert_eq!(
        err,
        CalibrationError::NonFiniteCorner {
            view: "view01".into(),
            corner: 53
        }
    );
}

#[test]
fn projection_uncertainty_grows_towards_the_corners() {
    let (_, board, views) = dataset(9, 0.3, &synth::PoseSpec::default(), 15);
    let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
    let centre = cal
        .projection_uncertainty_px(&Vector2::new(640.0, 360.0))
        .unwrap();
    let corner = cal
        .projection_uncertainty_px(&Vector2::new(5.0, 5.0))
        .unwrap();
    assert!(
        centre > 0.0 && corner > centre,
        "centre {centre} corner {corner}"
    );
}

#[test]
fn noise_free_corners_are_not_claimed_known_better_than_the_sigma_floor() {
    // The model fits noise-free corners exactly, so the measured residual
    // sigma is ~0; the covariance must still be that of corners located to
    // `min_sigma_px`, the same as data with that much noise would give.
    let (_, board, exact) = dataset(7, 0.0, &synth::PoseSpec::default(), 15);
    let cal = calibrate(&board, [1280, 720], &exact, &CalibrationOptions::default()).unwrap();
    assert!(cal.residual_sigma_px < 1e-6, "{}", cal.residual_sigma_px);
    let (_, _, noisy) = dataset(7, MIN_SIGMA_PX, &synth::PoseSpec::default(), 15);
    let reference = calibrate(&board, [1280, 720], &noisy, &CalibrationOptions::default()).unwrap();
    let (sd, sd_ref) = (cal.std_dev("fx").unwrap(), reference.std_dev("fx").unwrap());
    assert!(
        (sd / sd_ref - 1.0).abs() < 0.25,
        "fx sd {sd} with noise-free corners, {sd_ref} with {MIN_SIGMA_PX} px noise"
    );
    // Above the floor the measured sigma scales the covariance as before.
    let (_, _, rough) = dataset(7, 0.3, &synth::PoseSpec::default(), 15);
    let rough = calibrate(&board, [1280, 720], &rough, &CalibrationOptions::default()).unwrap();
    let ratio = rough.std_dev("fx").unwrap() / sd_ref;
    assert!(
        (ratio / (rough.residual_sigma_px / reference.residual_sigma_px) - 1.0).abs() < 0.25,
        "ratio {ratio}"
    );
}

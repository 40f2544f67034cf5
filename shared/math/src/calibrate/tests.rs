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

/// `views` searched for repeats and found none: the plain covariance.
fn no_repeats(views: &[ViewObservation]) -> crate::repeats::RepeatPairs {
    let none: Vec<&[Option<Vector2<f64>>]> = vec![&[]; views.len()];
    crate::repeats::RepeatPairs::find(&none)
}

#[test]
fn repeated_views_weigh_as_the_views_they_repeat() {
    // Six board poses with one draw of noise each, seen 5, 1, 3, 1, 2 and 4
    // times: the copies repeat their pose's error exactly (rho 1), so
    // together they are worth one view of it, however many there are.
    let (_, board, distinct) = dataset(21, 0.3, &synth::PoseSpec::default(), 6);
    let copies = [5, 1, 3, 1, 2, 4];
    let repeated: Vec<ViewObservation> = distinct
        .iter()
        .zip(copies)
        .flat_map(|(v, k)| std::iter::repeat_n(v.clone(), k))
        .collect();
    let opts = CalibrationOptions::default();
    let single = calibrate(&board, [1280, 720], &distinct, &opts).unwrap();
    assert!(single.repeats.is_none());
    let cal = calibrate(&board, [1280, 720], &repeated, &opts).unwrap();
    let r = cal.repeats.as_ref().expect("the copies repeat");
    assert_eq!((r.views, r.groups, r.repeated_views), (16, 4, 14));
    assert!((r.rho - 1.0).abs() < 1e-9, "{}", r.rho);
    assert!(
        (r.effective_views - 6.0).abs() < 1e-6,
        "{}",
        r.effective_views
    );
    assert!(cal.warnings.iter().any(|w| matches!(
        w,
        CalibrationWarning::RepeatedViews {
            views: 14,
            stations: 4,
            used: 16,
            ..
        }
    )));
    // Per view: the information of the copies of one pose adds up to one
    // view's. The sigma is each data set's own (the copies' residual sum
    // and degrees of freedom both grow), so compare the covariances per
    // unit variance; the copies also pull the estimate toward the poses
    // seen most, which moves the Jacobians a little.
    let per_unit = |c: &Calibration| &c.covariance / c.residual_sigma_px.powi(2);
    let (a, b) = (per_unit(&cal), per_unit(&single));
    let plain = calibrate_with_repeats(
        &board,
        [1280, 720],
        &repeated,
        &opts,
        Some(&no_repeats(&repeated)),
    )
    .unwrap();
    assert!(plain.repeats.is_none());
    let whole = per_unit(&plain) * (16.0 / r.effective_views);
    let mut worst = [0.0f64; 2];
    for i in 0..9 {
        let rel = |x: &DMatrix<f64>| (x[(i, i)] / b[(i, i)] - 1.0).abs();
        println!(
            "{}: per-view weights {:+.4}, whole-covariance scaling {:+.4}",
            cal.camera.model.param_names()[i],
            a[(i, i)] / b[(i, i)] - 1.0,
            whole[(i, i)] / b[(i, i)] - 1.0
        );
        worst = [worst[0].max(rel(&a)), worst[1].max(rel(&whole))];
    }
    assert!(worst[0] < 0.02, "per-view weights off by {}", worst[0]);
    // Scaling the whole covariance by views / effective views (exact only
    // when every pose repeats alike) misses by far more here.
    assert!(worst[1] > 5.0 * worst[0], "{worst:?}");
    // The residual sigma is the plain fitted one, weights or not.
    assert_eq!(cal.residual_sigma_px, plain.residual_sigma_px);
}

#[test]
fn uniformly_repeated_views_scale_the_covariance_by_their_design_effect() {
    let (_, board, distinct) = dataset(22, 0.3, &synth::PoseSpec::default(), 6);
    let repeated: Vec<ViewObservation> = distinct
        .iter()
        .flat_map(|v| std::iter::repeat_n(v.clone(), 3))
        .collect();
    let opts = CalibrationOptions::default();
    let cal = calibrate(&board, [1280, 720], &repeated, &opts).unwrap();
    let plain = calibrate_with_repeats(
        &board,
        [1280, 720],
        &repeated,
        &opts,
        Some(&no_repeats(&repeated)),
    )
    .unwrap();
    let r = cal.repeats.as_ref().expect("the copies repeat");
    let d = r.design_effect();
    assert!((d - 3.0).abs() < 1e-9, "{d}");
    // Up to the inversion's rounding (2e-9 measured).
    for i in 0..9 {
        let ratio = cal.covariance[(i, i)] / plain.covariance[(i, i)];
        assert!((ratio / d - 1.0).abs() < 1e-7, "{i}: {ratio} vs {d}");
    }
}

//! The lens-model misfit check on seeded trials (a smaller version of
//! tools/bench's `model_misfit`, which gives the 200-trial figures):
//! brown5 fitted to a wide KB4 lens is called a misfit, names kb4 and
//! estimates its projection error within a factor of 2 of the truth (in
//! the bench, 98% fire and 95% are within 2x);
//! brown5 fitted to a brown5 lens is not.

use rigcal_math::calibrate::misfit::{aligned_projection_difference, assess_fit, covered_grid};
use rigcal_math::calibrate::{calibrate, CalibrationOptions, ViewObservation};
use rigcal_math::camera::CameraModel;
use rigcal_math::synth::{self, PoseSpec};
use rigcal_math::{Board, Camera};

const SIZE: [u32; 2] = [1280, 720];

fn views(seed: u64, truth: &Camera, board: &Board, sigma: f64) -> Vec<ViewObservation> {
    let mut rng = synth::rng(seed);
    let poses = synth::board_poses(&mut rng, truth, SIZE, board, &PoseSpec::default(), 20).unwrap();
    synth::observe(&mut rng, truth, SIZE, board, &poses, sigma)
        .into_iter()
        .enumerate()
        .map(|(i, corners)| ViewObservation {
            name: format!("v{i}"),
            corners,
        })
        .collect()
}

#[test]
fn brown5_on_a_wide_kb4_lens_is_a_misfit_and_kb4_is_named() {
    let board = Board::new(9, 6, 0.03).unwrap();
    let options = CalibrationOptions::default();
    let mut fired = 0;
    // Wide lenses over the bench's range (f 430-560 px on 1280x720).
    for seed in 0..10u64 {
        let f = 430.0 + 13.0 * seed as f64;
        let sign = if seed % 2 == 0 { 1.0 } else { -1.0 };
        let truth = Camera::kb4(
            f,
            f * 1.002,
            640.0 + 7.0 * sign,
            360.0 - 5.0 * sign,
            [0.04 * sign, -0.015 * sign, 0.006, -0.002 * sign],
        );
        let vs = views(seed, &truth, &board, 0.2);
        let cal = calibrate(&board, SIZE, &vs, &options).unwrap();
        let fit = assess_fit(&board, &vs, &options, &cal, None);
        let mut truth_err: Vec<f64> =
            aligned_projection_difference(&truth, &cal.camera, &covered_grid(&cal, &vs, 17))
                .into_iter()
                .map(|(_, d)| d)
                .collect();
        truth_err.sort_by(f64::total_cmp);
        let true_p90 = truth_err[(truth_err.len() - 1) * 9 / 10];
        if !fit.misfit {
            continue;
        }
        fired += 1;
        assert_eq!(
            fit.better_model.map(|(m, _)| m),
            Some(CameraModel::KannalaBrandt4)
        );
        let est = fit.projection_error_p90_px().unwrap();
        assert!(
            (0.5..=2.0).contains(&(est / true_p90)),
            "seed {seed}: estimated {est:.2} px against a true {true_p90:.2} px"
        );
    }
    assert!(fired >= 9, "fired in {fired} of 10");
}

#[test]
fn brown5_on_a_brown5_lens_is_no_misfit() {
    let board = Board::new(9, 6, 0.03).unwrap();
    let options = CalibrationOptions::default();
    for seed in 0..5 {
        let truth = synth::default_camera();
        let vs = views(100 + seed, &truth, &board, 0.2);
        let cal = calibrate(&board, SIZE, &vs, &options).unwrap();
        let fit = assess_fit(&board, &vs, &options, &cal, None);
        assert!(!fit.misfit, "seed {seed}: {fit:?}");
        assert!(fit.better_model.is_none());
        assert!(fit.cross_validation.is_some());
    }
}

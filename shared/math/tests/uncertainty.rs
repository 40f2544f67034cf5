//! The solver's reported uncertainty against the empirical spread over
//! seeded trials (a smaller version of tools/bench's Monte Carlo, which
//! gives the 200-trial figures).

use rigcal_math::calibrate::{calibrate, CalibrationOptions, CalibrationWarning, ViewObservation};
use rigcal_math::synth::{self, PoseSpec};
use rigcal_math::Board;

fn trial(
    seed: u64,
    spec: &PoseSpec,
    sigma: f64,
) -> (Vec<f64>, Vec<f64>, Vec<CalibrationWarning>, Vec<f64>) {
    let mut rng = synth::rng(seed);
    let truth = synth::default_camera();
    let board = Board::new(9, 6, 0.03).unwrap();
    let poses = synth::board_poses(&mut rng, &truth, [1280, 720], &board, spec, 15).unwrap();
    let views: Vec<ViewObservation> =
        synth::observe(&mut rng, &truth, [1280, 720], &board, &poses, sigma)
            .into_iter()
            .enumerate()
            .map(|(i, corners)| ViewObservation {
                name: format!("v{i}"),
                corners,
            })
            .collect();
    let cal = calibrate(&board, [1280, 720], &views, &CalibrationOptions::default()).unwrap();
    (
        cal.camera.params(),
        cal.std_devs(),
        cal.warnings,
        truth.params(),
    )
}

#[test]
fn reported_sigma_matches_the_empirical_spread() {
    let n = 60;
    let mut sq_err = [0.0; 4];
    let mut sq_sigma = [0.0; 4];
    for seed in 0..n {
        let (p, sd, _, truth) = trial(500 + seed, &PoseSpec::default(), 0.3);
        for i in 0..4 {
            sq_err[i] += (p[i] - truth[i]).powi(2);
            sq_sigma[i] += sd[i].powi(2);
        }
    }
    for i in 0..4 {
        let ratio = (sq_sigma[i] / sq_err[i]).sqrt();
        // 60 trials: the RMSE itself is uncertain by about 1/sqrt(2*60) = 9%.
        assert!(
            (0.7..1.4).contains(&ratio),
            "parameter {i}: sigma/RMSE = {ratio}"
        );
    }
}

#[test]
fn fronto_parallel_sets_warn_and_stay_honest() {
    let mut ratios = Vec::new();
    for seed in 0..40 {
        let (p, sd, warnings, truth) = trial(900 + seed, &PoseSpec::fronto_parallel(5.0), 0.5);
        assert!(
            warnings
                .iter()
                .any(|w| matches!(w, CalibrationWarning::NearlyParallelViews { .. })),
            "seed {seed}: {warnings:?}"
        );
        assert!(sd[0].is_finite());
        ratios.push((p[0] - truth[0]).abs() / sd[0]);
    }
    ratios.sort_by(|a, b| a.total_cmp(b));
    let median = ratios[ratios.len() / 2];
    assert!(median <= 2.0, "median |fx error|/sigma = {median}");
    assert!(
        ratios[ratios.len() - 1] <= 4.0,
        "max |fx error|/sigma = {}",
        ratios[ratios.len() - 1]
    );
}

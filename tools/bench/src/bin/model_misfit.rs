//! Monte Carlo of the lens-model misfit check (`rigcal_math::calibrate::misfit`).
//!
//! `model_misfit --trials 200` fits brown5 to views simulated through two
//! kinds of lens and prints, per kind, how often `model_misfit` fires and
//! how the halves' cross-validation difference compares with the fit's true
//! projection error over the image (both p90 over a 17x17 grid, after the
//! best common rotation):
//! * **kb4**: a wide-angle Kannala-Brandt lens (equidistant-like, 1280x720,
//!   f 430-560 px, random k1..k4), which brown5 cannot represent;
//! * **brown5**: a brown5 lens (the default camera with random k1, k2, p1,
//!   p2), which it can.
//!
//! Each trial: 20 views (tilt up to 50 deg, board 0.35-0.8 m), corner noise
//! drawn in 0.1-0.3 px.

use clap::Parser;
use rand::Rng;
use rigcal_math::calibrate::misfit::{
    aligned_projection_difference, assess_fit, covered_grid, percentile,
};
use rigcal_math::calibrate::{calibrate, CalibrationOptions, ViewObservation};
use rigcal_math::synth::{board_poses, observe, rng, PoseSpec};
use rigcal_math::{Board, Camera};

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 200)]
    trials: u64,
    #[arg(long, default_value_t = 20)]
    views: usize,
}

const SIZE: [u32; 2] = [1280, 720];

fn lens(kind: &str, r: &mut impl Rng) -> Camera {
    match kind {
        "kb4" => {
            let f = r.random_range(430.0..560.0);
            Camera::kb4(
                f,
                f * r.random_range(0.995..1.005),
                640.0 + r.random_range(-15.0..15.0),
                360.0 + r.random_range(-15.0..15.0),
                [
                    r.random_range(-0.05..0.05),
                    r.random_range(-0.02..0.02),
                    r.random_range(-0.01..0.01),
                    r.random_range(-0.005..0.005),
                ],
            )
        }
        _ => Camera::brown5(
            900.0 + r.random_range(-50.0..50.0),
            900.0 + r.random_range(-50.0..50.0),
            640.0 + r.random_range(-15.0..15.0),
            360.0 + r.random_range(-15.0..15.0),
            [
                r.random_range(-0.3..0.0),
                r.random_range(0.0..0.1),
                r.random_range(-0.002..0.002),
                r.random_range(-0.002..0.002),
                0.0,
            ],
        ),
    }
}

fn median(v: &mut [f64]) -> f64 {
    percentile(v, 0.5)
}

fn p90(v: &mut [f64]) -> f64 {
    percentile(v, 0.9)
}

fn main() {
    let args = Args::parse();
    let board = Board::new(9, 6, 0.03).unwrap();
    let options = CalibrationOptions::default();
    for kind in ["kb4", "brown5"] {
        let (mut fired, mut solved, mut within2, mut within2_est) = (0, 0, 0, 0);
        let mut est_ratios = vec![];
        let mut cv_noise = vec![];
        let (mut zs, mut ratios, mut cvs, mut trues, mut rms) =
            (vec![], vec![], vec![], vec![], vec![]);
        let mut rzs = vec![];
        let mut better = std::collections::BTreeMap::<String, usize>::new();
        for t in 0..args.trials {
            let mut r = rng(1000 + t);
            let truth = lens(kind, &mut r);
            let noise = r.random_range(0.1..0.3);
            let poses = board_poses(
                &mut r,
                &truth,
                SIZE,
                &board,
                &PoseSpec::default(),
                args.views,
            )
            .unwrap();
            let views: Vec<ViewObservation> = observe(&mut r, &truth, SIZE, &board, &poses, noise)
                .into_iter()
                .enumerate()
                .map(|(i, corners)| ViewObservation {
                    name: format!("v{i}"),
                    corners,
                })
                .collect();
            let Ok(cal) = calibrate(&board, SIZE, &views, &options) else {
                continue;
            };
            solved += 1;
            let a = assess_fit(&board, &views, &options, &cal, None);
            fired += usize::from(a.misfit);
            if let Some((m, _)) = a.better_model {
                *better.entry(m.to_string()).or_default() += 1;
            }
            zs.push(a.structure.as_ref().map_or(f64::NAN, |s| s.z));
            rzs.push(
                a.structure
                    .as_ref()
                    .and_then(|s| s.radial_z)
                    .unwrap_or(f64::NAN),
            );
            rms.push(cal.rms_px / noise);
            let mut true_err: Vec<f64> =
                aligned_projection_difference(&truth, &cal.camera, &covered_grid(&cal, &views, 17))
                    .into_iter()
                    .map(|(_, d)| d)
                    .collect();
            let true_p90 = p90(&mut true_err);
            trues.push(true_p90);
            if let Some(cv) = &a.cross_validation {
                cv_noise.push(cv.diff_p90_px / cv.noise_p90_px);
                cvs.push(cv.diff_p90_px);
                // Each half has half the views, and the difference of two
                // such fits is sqrt(2) times one: twice the full fit's error.
                let ratio = cv.diff_p90_px / 2.0 / true_p90;
                ratios.push(ratio);
                within2 += usize::from((0.5..=2.0).contains(&ratio));
            }
            if let Some(e) = a.projection_error_p90_px() {
                let ratio = e / true_p90;
                est_ratios.push(ratio);
                within2_est += usize::from((0.5..=2.0).contains(&ratio));
            }
        }
        println!(
            "{kind}: {solved} of {} solved; model_misfit fired in {fired} ({:.1}%); structure z median {:.1}, radial z median {:.1}; rms/noise median {:.2}",
            args.trials,
            100.0 * fired as f64 / solved.max(1) as f64,
            median(&mut zs),
            median(&mut rzs),
            median(&mut rms)
        );
        println!(
            "{kind}: true projection error p90 median {:.3} px; cross-validation p90 median {:.3} px; (cv/2)/true median {:.2}, within a factor of 2 in {within2} of {}",
            median(&mut trues),
            median(&mut cvs),
            median(&mut ratios),
            ratios.len()
        );
        println!(
            "{kind}: projection_error_p90_px (max of cv/2 and the better model's difference) / true median {:.2} (p10 {:.2}, p90 {:.2}), within a factor of 2 in {within2_est} of {}",
            median(&mut est_ratios),
            est_ratios[est_ratios.len() / 10],
            est_ratios[est_ratios.len() * 9 / 10],
            est_ratios.len()
        );
        cv_noise.sort_by(f64::total_cmp);
        println!(
            "{kind}: halves' difference / noise-only prediction (p90s): p5 {:.2}, median {:.2}, p95 {:.2}",
            cv_noise[cv_noise.len() / 20],
            cv_noise[cv_noise.len() / 2],
            cv_noise[cv_noise.len() * 19 / 20]
        );
        println!("{kind}: better model named: {better:?}");
    }
}

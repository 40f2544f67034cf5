//! Is the detector's corner noise as harmful to the mount as white noise of
//! the same size? (the diagnosis behind mount_uncertainty's detector-level
//! figures).
//!
//! `detector_noise_effect [--seeds 12] [--turns -15,15]`: per seed a
//! session is rendered as `rigcal synth session` renders it (blur 0.8 px,
//! noise 2 grey levels) and the corners found by the detector; its error
//! at each corner is the found position less the true one. Each of these
//! corner sets is calibrated and solved by the se3 bundle:
//! - `detector`: the detector's corners;
//! - `white`: the true corners plus white noise of 0.0157 px (the
//!   detector's measured RMS error per coordinate on these renders);
//! - `flipped`: each corner's detector error with a random sign (sizes and
//!   axes kept, any correlation between corners gone);
//! - `shuffled`: the session's detector errors dealt out over its corners
//!   at random (the distribution kept, any pattern gone);
//! - `view_perm`: each view takes another view's detector errors, corner by
//!   corner (the pattern within a view kept, its tie to that view's
//!   geometry and to the other views gone).
//!
//! It prints, per set, the RMS of error / reported sd per axis, fx of the
//! bundle and fx of the intrinsics-only calibration (`cal_fx`); and for the
//! detector's errors: the RMS per coordinate and of each view's mean, the
//! within-view long-run variance over the board grid relative to the
//! plain variance (Bartlett weights over row and column lags up to 1 and
//! 2; 1 for white noise, below 1 when neighbours' errors cancel), and how
//! the views' mean errors add up in a session (variance of their sum over
//! the sum of their variances; 1 for independent views).
use nalgebra::Vector2;
use rand::seq::SliceRandom;
use rand::Rng;
use rigcal_detect::render::{render_view, RenderParams};
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayImage};
use rigcal_math::calibrate::{calibrate, CalibrationOptions};
use rigcal_math::extrinsics::{joint_bundle, ExtrinsicView, JointKind, NoiseModel};
use rigcal_math::synth::{self, SessionSpec};
use rigcal_math::Board;

#[derive(clap::Parser)]
struct Args {
    /// Number of sessions.
    #[arg(long, default_value_t = 12)]
    seeds: u64,
    /// In-place turns at each waypoint, degrees.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "-15,15"
    )]
    turns: Vec<f64>,
}

const COLS: usize = 9;
const ROWS: usize = 6;
const SETS: [&str; 5] = ["detector", "white", "flipped", "shuffled", "view_perm"];

/// Per coordinate: sum over lag pairs within a view of the Bartlett-weighted
/// products, and the plain sum of squares (lag 0), for lags up to `l`.
fn long_run(errors: &[Vec<Option<Vector2<f64>>>], l: i64) -> [f64; 2] {
    let (mut lr, mut plain) = ([0.0; 2], [0.0; 2]);
    for e in errors {
        for r in 0..ROWS as i64 {
            for c in 0..COLS as i64 {
                let Some(a) = e[(r * COLS as i64 + c) as usize] else {
                    continue;
                };
                for k in 0..2 {
                    plain[k] += a[k] * a[k];
                }
                for dr in -l..=l {
                    for dc in -l..=l {
                        let (r2, c2) = (r + dr, c + dc);
                        if (dr, dc) == (0, 0)
                            || !(0..ROWS as i64).contains(&r2)
                            || !(0..COLS as i64).contains(&c2)
                        {
                            continue;
                        }
                        let Some(b) = e[(r2 * COLS as i64 + c2) as usize] else {
                            continue;
                        };
                        let w = (1.0 - dr.abs() as f64 / (l + 1) as f64)
                            * (1.0 - dc.abs() as f64 / (l + 1) as f64);
                        for k in 0..2 {
                            lr[k] += w * a[k] * b[k];
                        }
                    }
                }
            }
        }
    }
    [0, 1].map(|k| 1.0 + lr[k] / plain[k])
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let board = Board::new(COLS, ROWS, 0.03).unwrap();
    let mut spec = SessionSpec::paper_like();
    spec.turns_rad = args.turns.iter().map(|t| t.to_radians()).collect();
    spec.noise = NoiseModel {
        corner_px: 0.0,
        ..NoiseModel::default()
    };
    let cfg = DetectorConfig::new(BoardSize::new(COLS, ROWS).unwrap());
    let start = NoiseModel {
        corner_px: 0.25,
        ..NoiseModel::default()
    };
    let options = CalibrationOptions::default();
    let n = args.seeds;
    let mut acc = [[0.0f64; 8]; SETS.len()];
    // The detector's error vs truth: every coordinate, and each view's mean.
    let (mut err_sq, mut err_n, mut mean_sq, mut views_n) = (0.0f64, 0usize, 0.0f64, 0usize);
    let mut all_errors: Vec<Vec<Option<Vector2<f64>>>> = Vec::new();
    // Per coordinate: sum over sessions of (sum of the views' means)^2, and
    // of the sum of the views' means squared.
    let (mut sum_sq, mut sq_sum) = ([0.0f64; 2], [0.0f64; 2]);
    let mut nrng = synth::rng(4242);
    for seed in 0..n {
        let s = synth::session(&mut synth::rng(700 + seed), &spec, &board);
        let mut truths: Vec<Vec<Option<Vector2<f64>>>> = Vec::new();
        let mut errors: Vec<Vec<Option<Vector2<f64>>>> = Vec::new();
        let mut session_sum = Vector2::zeros();
        for vi in 0..s.views.len() {
            let cam_from_board = (s.true_map_from_base[vi].isometry() * spec.base_from_camera)
                .inverse()
                * spec.rig.map_from_board(s.true_heights_m[vi]);
            let p = RenderParams {
                blur_sigma: 0.8,
                noise_sigma: 2.0,
                ..RenderParams::clean()
            };
            let r = render_view(
                &spec.camera,
                &board,
                &cam_from_board,
                1280,
                720,
                &p,
                seed * 1000 + vi as u64,
            );
            let img = GrayImage::new(&r.image.data, 1280, 720, 1280).unwrap();
            let d = detect_chessboard(&img, &cfg);
            let mut found = vec![None; COLS * ROWS];
            for k in &d.corners {
                found[k.row * COLS + k.col] = Some(Vector2::new(k.x, k.y));
            }
            let truth: Vec<Option<Vector2<f64>>> = r
                .corners
                .iter()
                .map(|t| t.map(|[x, y]| Vector2::new(x, y)))
                .collect();
            let e: Vec<Option<Vector2<f64>>> = found
                .iter()
                .zip(&truth)
                .map(|(f, t)| Some(f.as_ref()? - t.as_ref()?))
                .collect();
            let seen: Vec<Vector2<f64>> = e.iter().flatten().copied().collect();
            if !seen.is_empty() {
                err_sq += seen.iter().map(|v| v.norm_squared()).sum::<f64>();
                err_n += 2 * seen.len();
                let mean = seen.iter().sum::<Vector2<f64>>() / seen.len() as f64;
                mean_sq += mean.norm_squared();
                views_n += 2;
                session_sum += mean;
                for k in 0..2 {
                    sq_sum[k] += mean[k] * mean[k];
                }
            }
            truths.push(truth);
            errors.push(e);
        }
        for k in 0..2 {
            sum_sq[k] += session_sum[k] * session_sum[k];
        }
        // The five corner sets, as errors added to the truth.
        let white: Vec<Vec<Option<Vector2<f64>>>> = errors
            .iter()
            .map(|e| {
                e.iter()
                    .map(|v| {
                        v.map(|_| {
                            Vector2::new(
                                0.0157 * synth::standard_normal(&mut nrng),
                                0.0157 * synth::standard_normal(&mut nrng),
                            )
                        })
                    })
                    .collect()
            })
            .collect();
        let flipped: Vec<Vec<Option<Vector2<f64>>>> = errors
            .iter()
            .map(|e| {
                e.iter()
                    .map(|v| v.map(|v| if nrng.random_bool(0.5) { -v } else { v }))
                    .collect()
            })
            .collect();
        let mut pool: Vec<Vector2<f64>> = errors.iter().flatten().flatten().copied().collect();
        pool.shuffle(&mut nrng);
        let mut next = pool.into_iter();
        let shuffled: Vec<Vec<Option<Vector2<f64>>>> = errors
            .iter()
            .map(|e| e.iter().map(|v| v.and_then(|_| next.next())).collect())
            .collect();
        let mut order: Vec<usize> = (0..errors.len()).collect();
        order.shuffle(&mut nrng);
        // A corner the donor did not see keeps the view's own error.
        let view_perm: Vec<Vec<Option<Vector2<f64>>>> = errors
            .iter()
            .zip(&order)
            .map(|(e, &donor)| {
                e.iter()
                    .zip(&errors[donor])
                    .map(|(own, theirs)| own.map(|own| theirs.unwrap_or(own)))
                    .collect()
            })
            .collect();
        all_errors.extend(errors.iter().cloned());
        for (w, set) in [&errors, &white, &flipped, &shuffled, &view_perm]
            .iter()
            .enumerate()
        {
            let mut views = s.views.clone();
            for (vi, v) in views.iter_mut().enumerate() {
                v.corners = truths[vi]
                    .iter()
                    .zip(&set[vi])
                    .map(|(t, e)| Some(t.as_ref()? + e.as_ref()?))
                    .collect();
            }
            let obs: Vec<_> = views.iter().map(ExtrinsicView::observation).collect();
            let cal = calibrate(&board, spec.image_size, &obs, &options).unwrap();
            let b = joint_bundle(
                JointKind::Se3,
                &cal.camera,
                &options.fix,
                &board,
                &spec.rig,
                &views,
                &start,
            )
            .unwrap();
            let [x, y, z, roll, pitch, yaw] = b.extrinsic.error_over_sd(&spec.base_from_camera);
            let r = [
                x,
                y,
                z,
                roll,
                pitch,
                yaw,
                (b.camera.fx - spec.camera.fx)
                    / b.intrinsics_covariance.as_ref().unwrap()[(0, 0)].sqrt(),
                (cal.camera.fx - spec.camera.fx) / cal.std_dev("fx").unwrap(),
            ];
            for k in 0..8 {
                acc[w][k] += r[k] * r[k];
            }
        }
    }
    println!(
        "detector error vs truth: RMS per coordinate {:.4} px; RMS of each view's mean error per coordinate {:.4} px ({} views)",
        (err_sq / err_n.max(1) as f64).sqrt(),
        (mean_sq / views_n.max(1) as f64).sqrt(),
        views_n / 2
    );
    for l in [1, 2] {
        let d = long_run(&all_errors, l);
        println!(
            "detector error, within-view long-run / plain variance (Bartlett, lags <= {l}): x {:.2} y {:.2}",
            d[0], d[1]
        );
    }
    println!(
        "detector error, views' mean errors in a session: variance of the sum / sum of the variances: x {:.2} y {:.2}",
        sum_sq[0] / sq_sum[0].max(f64::MIN_POSITIVE),
        sum_sq[1] / sq_sum[1].max(f64::MIN_POSITIVE)
    );
    for (w, name) in SETS.iter().enumerate() {
        println!(
            "{name}: error/sd RMS x y z roll pitch yaw fx cal_fx: {:?}",
            acc[w].map(|a| ((a / n as f64).sqrt() * 100.0).round() / 100.0)
        );
    }
}

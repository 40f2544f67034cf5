//! Is the detector's corner noise as harmful to the mount as white noise of
//! the same size? (the diagnosis behind mount_uncertainty's detector-level
//! figures).
//!
//! `detector_noise_effect [--seeds 12]`: per seed a session with +-15 deg
//! turns is rendered as `rigcal synth session` renders it (blur 0.8 px,
//! noise 2 grey levels), the corners found by the detector, and the same
//! views again with the true corners plus white noise of 0.0157 px (the
//! detector's measured RMS error per coordinate on these renders). Each set
//! is calibrated and solved by the se3 bundle; it prints the RMS of error /
//! reported sd per axis, fx of the bundle and fx of the intrinsics-only
//! calibration (`cal_fx`), for both.
use nalgebra::Vector2;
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

fn main() {
    let args = <Args as clap::Parser>::parse();
    let board = Board::new(9, 6, 0.03).unwrap();
    let mut spec = SessionSpec::paper_like();
    spec.turns_rad = args.turns.iter().map(|t| t.to_radians()).collect();
    spec.noise = NoiseModel {
        corner_px: 0.0,
        ..NoiseModel::default()
    };
    let cfg = DetectorConfig::new(BoardSize::new(9, 6).unwrap());
    let start = NoiseModel {
        corner_px: 0.25,
        ..NoiseModel::default()
    };
    let options = CalibrationOptions::default();
    let n = args.seeds;
    let mut acc = [[0.0f64; 8]; 2];
    // The detector's error vs truth: every coordinate, and each view's mean.
    let (mut err_sq, mut err_n, mut mean_sq, mut views_n) = (0.0f64, 0usize, 0.0f64, 0usize);
    let mut nrng = synth::rng(4242);
    for seed in 0..n {
        let s = synth::session(&mut synth::rng(700 + seed), &spec, &board);
        let mut det = s.views.clone();
        let mut white = s.views.clone();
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
            let mut c = vec![None; 54];
            for k in &d.corners {
                c[k.row * 9 + k.col] = Some(Vector2::new(k.x, k.y));
            }
            let mut mean = Vector2::zeros();
            let mut k = 0;
            for (d, t) in c.iter().zip(&r.corners) {
                if let (Some(d), Some([x, y])) = (d, t) {
                    let e = d - Vector2::new(*x, *y);
                    err_sq += e.norm_squared();
                    err_n += 2;
                    mean += e;
                    k += 1;
                }
            }
            if k > 0 {
                mean_sq += (mean / k as f64).norm_squared();
                views_n += 2;
            }
            det[vi].corners = c;
            white[vi].corners = r
                .corners
                .iter()
                .map(|t| {
                    t.map(|[x, y]| {
                        Vector2::new(
                            x + 0.0157 * synth::standard_normal(&mut nrng),
                            y + 0.0157 * synth::standard_normal(&mut nrng),
                        )
                    })
                })
                .collect();
        }
        for (w, views) in [&det, &white].iter().enumerate() {
            let obs: Vec<_> = views.iter().map(ExtrinsicView::observation).collect();
            let cal = calibrate(&board, spec.image_size, &obs, &options).unwrap();
            let b = joint_bundle(
                JointKind::Se3,
                &cal.camera,
                &options.fix,
                &board,
                &spec.rig,
                views,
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
    for (w, name) in ["detector", "white"].iter().enumerate() {
        println!(
            "{name}: error/sd RMS x y z roll pitch yaw fx cal_fx: {:?}",
            acc[w].map(|a| ((a / n as f64).sqrt() * 100.0).round() / 100.0)
        );
    }
}

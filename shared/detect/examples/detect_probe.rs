//! A probe for tuning the detector on hard rendered views:
//! `detect_probe [noise=SIGMA] [blur=SIGMA] [vig=V] [grad=LEVELS] [dark=LEVEL] [light=LEVEL]`
//! starts from `RenderParams::hard()`, applies the overrides (see
//! `rigcal_detect::render::RenderParams` for their units), renders four
//! seeded 1280x720 views of the 9x6 board (tilt up to 45 deg) through
//! `issue_camera()` and prints, per view, the corners found, their RMS and
//! mean error against the truth (pixels), the sharpness and the mean
//! `sigma_px`. Environment: `RS` / `RR` override `refine_smooth_sigma` /
//! `max_refine_radius` (pixels), `LOOP=N` runs N extra detections per view
//! (for a profiler). Unknown keys are ignored; a malformed argument panics
//! (a developer tool, not product input).
use rigcal_detect::render::{issue_camera, render_view, RenderParams};
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig};
use rigcal_math::{synth, Board};
fn main() {
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam = issue_camera();
    let spec = synth::PoseSpec {
        max_tilt_deg: 45.0,
        margin_px: 30.0,
        ..synth::PoseSpec::default()
    };
    let poses =
        synth::board_poses(&mut synth::rng(202), &cam, [1280, 720], &board, &spec, 4).unwrap();
    let args: Vec<String> = std::env::args().collect();
    let mut p = RenderParams::hard();
    for a in &args[1..] {
        let (k, v) = a.split_once('=').unwrap();
        let v: f64 = v.parse().unwrap();
        match k {
            "noise" => p.noise_sigma = v,
            "blur" => p.blur_sigma = v,
            "vig" => p.vignette = v,
            "grad" => p.gradient = v,
            "dark" => p.dark = v,
            "light" => p.light = v,
            _ => {}
        }
    }
    let mut cfg = DetectorConfig::new(BoardSize::new(9, 6).unwrap());
    if let Ok(v) = std::env::var("RS") {
        cfg.refine_smooth_sigma = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("RR") {
        cfg.max_refine_radius = v.parse().unwrap();
    }
    for (k, pose) in poses.iter().enumerate() {
        let v = render_view(&cam, &board, pose, 1280, 720, &p, 5 + k as u64);
        for _ in 0..std::env::var("LOOP")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
        {
            let _ = detect_chessboard(&v.image.view(), &cfg);
        }
        let d = detect_chessboard(&v.image.view(), &cfg);
        let mut e2 = vec![];
        let mut mean = (0.0, 0.0);
        for c in &d.corners {
            let t = v.corners[c.row * 9 + c.col].unwrap();
            let (dx, dy) = (c.x - t[0], c.y - t[1]);
            mean.0 += dx;
            mean.1 += dy;
            e2.push(dx * dx + dy * dy);
        }
        let n = e2.len() as f64;
        let sig = d.corners.iter().map(|c| c.sigma_px).sum::<f64>() / n;
        println!(
            "view {k} n {} rms {:.4} mean ({:.3},{:.3}) sharp {:?} sigma {sig:.4}",
            e2.len(),
            (e2.iter().sum::<f64>() / n).sqrt(),
            mean.0 / n,
            mean.1 / n,
            d.sharpness
        );
    }
}

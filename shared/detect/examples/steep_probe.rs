//! A probe for the corner errors of the steep sets:
//! `steep_probe [hard|clean] [SEED] [THRESHOLD_PX]` renders
//! `rigcal_detect::render::steep_set(recipe, SEED, 15)` (defaults: hard,
//! 505, as `detect_bench`'s steep-hard set) and, per view, prints the
//! corners found, their RMS and worst error against the truth, the view's
//! settings (JPEG, motion blur and its direction), and every corner whose
//! error exceeds THRESHOLD_PX (default 0.3): label, error vector, the
//! directions and lengths of its board axes in the image and its
//! `sigma_px`. With `VARIANTS=1` in the environment, each view's pose is
//! also re-rendered with one setting removed at a time (no JPEG, no motion
//! blur, no noise, no clutter, none of them) and its RMS and worst error
//! printed: which setting the errors follow. A developer tool: a malformed
//! argument panics.
use rigcal_detect::render::{render_view, steep_set, steep_spec, RenderParams, SteepRecipe};
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig};

fn errors(view: &rigcal_detect::render::RenderedView, cfg: &DetectorConfig) -> (usize, f64, f64) {
    let d = detect_chessboard(&view.image.view(), cfg);
    let e: Vec<f64> = d
        .corners
        .iter()
        .map(|c| {
            let t = view.corners[c.row * 9 + c.col].unwrap();
            (c.x - t[0]).hypot(c.y - t[1])
        })
        .collect();
    let n = e.len();
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / n.max(1) as f64).sqrt();
    (n, rms, e.iter().cloned().fold(0.0, f64::max))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let recipe = match args.get(1).map(String::as_str) {
        Some("clean") => SteepRecipe::Clean,
        _ => SteepRecipe::Hard,
    };
    let seed: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(505);
    let thr: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(0.3);
    let cfg = DetectorConfig::new(BoardSize::new(9, 6).unwrap());
    let (camera, board, _) = steep_spec();
    let set = steep_set(recipe, seed, 15);
    let (mut all2, mut alln, mut found, mut worst) = (0.0, 0usize, 0, 0.0f64);
    for (k, sv) in set.iter().enumerate() {
        let v = &sv.view;
        let d = detect_chessboard(&v.image.view(), &cfg);
        let p = &sv.params;
        let mut e2 = vec![];
        let mut lines = vec![];
        for c in &d.corners {
            let t = v.corners[c.row * 9 + c.col].unwrap();
            let (dx, dy) = (c.x - t[0], c.y - t[1]);
            let e = dx.hypot(dy);
            e2.push(e * e);
            worst = worst.max(e);
            if e > thr {
                let axis = |dr: i32, dc: i32| -> String {
                    let (r, cc) = (c.row as i32 + dr, c.col as i32 + dc);
                    if r < 0 || cc < 0 || r >= 6 || cc >= 9 {
                        return "-".into();
                    }
                    let q = v.corners[(r * 9 + cc) as usize].unwrap();
                    let (ax, ay) = (q[0] - t[0], q[1] - t[1]);
                    format!("{:.1}@{:.0}", ax.hypot(ay), ay.atan2(ax).to_degrees())
                };
                lines.push(format!(
                    "   ({},{}) err {:.2} ({:+.2},{:+.2}) dir {:.0} | col+ {} col- {} row+ {} row- {} | sigma {:.3}",
                    c.row,
                    c.col,
                    e,
                    dx,
                    dy,
                    dy.atan2(dx).to_degrees(),
                    axis(0, 1),
                    axis(0, -1),
                    axis(1, 0),
                    axis(-1, 0),
                    c.sigma_px
                ));
            }
        }
        // Set figures over full boards only, as `detect_vs_opencv.py`'s.
        if d.found {
            found += 1;
            all2 += e2.iter().sum::<f64>();
            alln += e2.len();
        }
        let n = e2.len();
        println!(
            "view {k:2} n {n:2} found {} rms {:.3} sq {:.1} jpeg {:?} mb {:.1}@{:.0} clutter {} sharp {:?}",
            d.found,
            (e2.iter().sum::<f64>() / n.max(1) as f64).sqrt(),
            sv.min_square_px,
            p.jpeg_quality,
            p.motion_blur_px,
            p.motion_blur_angle.to_degrees(),
            p.background_clutter,
            d.sharpness.map(|s| (s * 100.0).round() / 100.0)
        );
        for l in lines {
            println!("{l}");
        }
        if std::env::var("VARIANTS").is_ok() && n > 0 {
            let base = sv.params.clone();
            let variants: [(&str, RenderParams); 5] = [
                (
                    "no jpeg",
                    RenderParams {
                        jpeg_quality: None,
                        ..base.clone()
                    },
                ),
                (
                    "no motion",
                    RenderParams {
                        motion_blur_px: 0.0,
                        ..base.clone()
                    },
                ),
                (
                    "no noise",
                    RenderParams {
                        noise_sigma: 0.0,
                        ..base.clone()
                    },
                ),
                (
                    "no clutter",
                    RenderParams {
                        background_clutter: false,
                        ..base.clone()
                    },
                ),
                (
                    "none of them",
                    RenderParams {
                        jpeg_quality: None,
                        motion_blur_px: 0.0,
                        noise_sigma: 0.0,
                        background_clutter: false,
                        ..base.clone()
                    },
                ),
            ];
            for (name, p) in variants {
                let r = render_view(
                    &camera,
                    &board,
                    &sv.pose,
                    1280,
                    720,
                    &p,
                    seed * 1000 + k as u64,
                );
                let (n, rms, w) = errors(&r, &cfg);
                println!("   {name:13} n {n:2} rms {rms:.3} worst {w:.3}");
            }
        }
    }
    println!(
        "found {found}/15 full boards: rms {:.4} over their {alln} corners; worst corner reported {worst:.3}",
        (all2 / alln.max(1) as f64).sqrt()
    );
}

//! Times the detector on board-free frames of each `render_boardless` kind
//! (1280x720, clean and hard appearance): `cargo run --release -p
//! rigcal-detect --example clutter_probe [-- OUT_DIR]` prints the median
//! time per kind and what the detector found; with OUT_DIR it saves the
//! frames as PGM.

use std::time::Instant;

use rigcal_detect::render::{render_boardless, RenderParams};
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig};

fn main() -> anyhow::Result<()> {
    let out = std::env::args().nth(1);
    let cfg = DetectorConfig::new(BoardSize::new(9, 6)?);
    for kind in [0u32, 1, 2] {
        for (look, params) in [
            ("clean", RenderParams::clean()),
            ("hard", RenderParams::hard()),
        ] {
            let mut ms = Vec::new();
            let mut found = 0;
            for seed in 0..8u64 {
                let img = render_boardless(1280, 720, kind, &params, 500 + seed);
                if let Some(dir) = &out {
                    std::fs::create_dir_all(dir)?;
                    std::fs::write(format!("{dir}/k{kind}-{look}-{seed}.pgm"), img.to_pgm())?;
                }
                let mut t = Vec::new();
                let mut d = None;
                for _ in 0..5 {
                    let t0 = Instant::now();
                    d = Some(detect_chessboard(&img.view(), &cfg));
                    t.push(t0.elapsed().as_secs_f64() * 1e3);
                }
                t.sort_by(f64::total_cmp);
                ms.push(t[2]);
                found += (!d.unwrap().corners.is_empty()) as usize;
            }
            ms.sort_by(f64::total_cmp);
            println!(
                "kind {kind} {look:5}: median {:.2} ms, max {:.2} ms, {found}/8 with corners",
                ms[ms.len() / 2],
                ms[ms.len() - 1]
            );
        }
    }
    Ok(())
}

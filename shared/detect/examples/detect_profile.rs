//! Loop the detector over bench images for a profiler:
//! `detect_profile DIR PREFIX [SECONDS]` (PGM files from `detect_bench`,
//! e.g. those `tools/bench/detect_vs_opencv.py` leaves in its output folder).
use std::time::Instant;

use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayBuffer};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(&args[1]);
    let prefix = args.get(2).cloned().unwrap_or_default();
    let secs: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let mut imgs = Vec::new();
    let mut names: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "pgm")
                && p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with(&prefix)
        })
        .collect();
    names.sort();
    for p in &names {
        let g = image::open(p)?.to_luma8();
        let (w, h) = (g.width() as usize, g.height() as usize);
        imgs.push(GrayBuffer {
            data: g.into_raw(),
            width: w,
            height: h,
        });
    }
    let cfg = DetectorConfig::new(BoardSize::new(9, 6)?);
    // Like the benchmark: each image seven times in a row (median), then
    // the median over images; rounds repeat until the time is up, and the
    // fastest round is reported (robust to a loaded machine).
    let t = Instant::now();
    let mut rounds = Vec::new();
    let mut found = 0usize;
    while t.elapsed().as_secs_f64() < secs || rounds.is_empty() {
        let mut per_image = Vec::new();
        for img in &imgs {
            let mut ts = Vec::new();
            for _ in 0..7 {
                let s = Instant::now();
                found += detect_chessboard(&img.view(), &cfg).found as usize;
                ts.push(s.elapsed().as_secs_f64() * 1e3);
            }
            ts.sort_by(f64::total_cmp);
            per_image.push(ts[3]);
        }
        per_image.sort_by(f64::total_cmp);
        rounds.push(per_image[per_image.len() / 2]);
    }
    rounds.sort_by(f64::total_cmp);
    println!(
        "{prefix:8} {} images, {} rounds, best round {:.3} ms, median round {:.3} ms, found {found}",
        imgs.len(),
        rounds.len(),
        rounds[0],
        rounds[rounds.len() / 2]
    );
    Ok(())
}

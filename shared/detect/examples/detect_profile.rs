//! Loop the detector over bench images for a profiler:
//! `detect_profile DIR PREFIX [SECONDS]` (PGM files from `detect_bench`).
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
    // Per image: the fastest of many runs (robust to a loaded machine),
    // then the median over images; plus the plain mean for profiling.
    let t = Instant::now();
    let mut best = vec![f64::INFINITY; imgs.len()];
    let mut n = 0usize;
    let mut found = 0usize;
    while t.elapsed().as_secs_f64() < secs {
        for (k, img) in imgs.iter().enumerate() {
            let s = Instant::now();
            found += detect_chessboard(&img.view(), &cfg).found as usize;
            best[k] = best[k].min(s.elapsed().as_secs_f64() * 1e3);
            n += 1;
        }
    }
    best.sort_by(f64::total_cmp);
    println!(
        "{prefix:8} {} images, {n} runs, mean {:.3} ms, median of per-image best {:.3} ms, found {found}",
        imgs.len(),
        t.elapsed().as_secs_f64() * 1e3 / n as f64,
        best[best.len() / 2]
    );
    Ok(())
}

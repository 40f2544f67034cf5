//! Profiling aid: detects the PGM/PNG frames of a directory over and over
//! (`clutter_loop DIR [LOOPS]`; e.g. the frames `clutter_probe DIR` saves),
//! for `perf record` or `valgrind --tool=callgrind`.
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayBuffer};
fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().unwrap_or_else(|| "/tmp/clutter".into());
    let loops: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(40);
    let cfg = DetectorConfig::new(BoardSize::new(9, 6)?);
    let mut names: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    names.sort();
    let imgs: Vec<GrayBuffer> = names
        .iter()
        .filter_map(|p| image::open(p).ok())
        .map(|i| {
            let g = i.to_luma8();
            GrayBuffer {
                width: g.width() as usize,
                height: g.height() as usize,
                data: g.into_raw(),
            }
        })
        .collect();
    for _ in 0..loops {
        for img in &imgs {
            std::hint::black_box(detect_chessboard(&img.view(), &cfg));
        }
    }
    Ok(())
}

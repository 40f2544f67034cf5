//! Solve time of the intrinsics solver versus the number of views.
//!
//! `calib_speed [--dump sets.json]` times `calibrate` (initialization, LM,
//! outlier rounds, covariance: the whole call) on seeded 9x6 / 1280x720 /
//! 0.3 px sets of 15, 50, 100 and 200 views, median of repeated runs, one
//! thread. With `--dump` it writes the sets so `calib_compare.py --speed`
//! times OpenCV on the same corners in the same run.

use clap::Parser;
use rigcal_bench::{corners_json, median_ms, trial};
use rigcal_math::calibrate::{calibrate, CalibrationOptions, OutlierRejection};
use rigcal_math::synth::PoseSpec;

#[derive(Parser)]
struct Args {
    #[arg(long)]
    dump: Option<std::path::PathBuf>,
    #[arg(long, default_value_t = 21)]
    repeats: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut dump = Vec::new();
    let mut base = None;
    println!("views  rigcal median ms  (no outlier rounds)  ms per view");
    for n in [15usize, 50, 100, 200] {
        let t = trial(7, n, &PoseSpec::default(), 0.3);
        let opts = CalibrationOptions::default();
        let ms = median_ms(args.repeats, || {
            calibrate(&t.board, t.image_size, &t.views, &opts).expect("solvable");
        });
        let plain = CalibrationOptions {
            outliers: OutlierRejection {
                enabled: false,
                ..Default::default()
            },
            ..Default::default()
        };
        let ms_plain = median_ms(args.repeats, || {
            calibrate(&t.board, t.image_size, &t.views, &plain).expect("solvable");
        });
        let per_view = ms / n as f64;
        base.get_or_insert(per_view);
        println!("{n:5}  {ms:16.3}  {ms_plain:19.3}  {per_view:11.4}");
        let mut doc = corners_json(&t);
        doc["rigcal_ms"] = ms.into();
        doc["rigcal_plain_ms"] = ms_plain.into();
        dump.push(doc);
    }
    if let Some(path) = args.dump {
        std::fs::write(&path, serde_json::to_string(&dump)?)?;
    }
    Ok(())
}

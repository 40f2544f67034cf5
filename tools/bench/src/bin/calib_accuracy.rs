//! Monte Carlo of the intrinsics solver against ground truth.
//!
//! `calib_accuracy --trials 200 --dump trials.json` runs the two
//! experiments (well-posed: 15 views up to 50 deg tilt, 0.3 px; degenerate:
//! 15 views within 5 deg of fronto-parallel, 0.5 px), prints rigcal's
//! figures and writes every trial's corners, truth and rigcal's estimate so
//! `tools/bench/calib_compare.py` can run OpenCV on exactly the same data.

use clap::Parser;
use rigcal_bench::{corners_json, trial};
use rigcal_math::calibrate::{calibrate, CalibrationOptions, CalibrationWarning};
use rigcal_math::synth::PoseSpec;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 200)]
    trials: u64,
    #[arg(long)]
    dump: Option<std::path::PathBuf>,
}

struct Stats {
    err: Vec<[f64; 4]>,
    sigma: Vec<[f64; 4]>,
    warned: usize,
    ratio_fx: Vec<f64>,
}

fn run(
    name: &str,
    trials: u64,
    spec: &PoseSpec,
    sigma_px: f64,
    dump: &mut Vec<serde_json::Value>,
) -> Stats {
    let mut s = Stats {
        err: vec![],
        sigma: vec![],
        warned: 0,
        ratio_fx: vec![],
    };
    for k in 0..trials {
        let seed = 1000 + k;
        let t = trial(seed, 15, spec, sigma_px);
        let truth = t.truth.params();
        let cal = match calibrate(
            &t.board,
            t.image_size,
            &t.views,
            &CalibrationOptions::default(),
        ) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("{name} seed {seed}: {e}");
                continue;
            }
        };
        let p = cal.camera.params();
        let sd = cal.std_devs();
        let e = [
            p[0] - truth[0],
            p[1] - truth[1],
            p[2] - truth[2],
            p[3] - truth[3],
        ];
        s.err.push(e);
        s.sigma.push([sd[0], sd[1], sd[2], sd[3]]);
        s.ratio_fx.push(e[0].abs() / sd[0]);
        if cal.warnings.iter().any(|w| {
            matches!(
                w,
                CalibrationWarning::NearlyParallelViews { .. }
                    | CalibrationWarning::IllConditionedFocalLength { .. }
            )
        }) {
            s.warned += 1;
        }
        let mut doc = corners_json(&t);
        doc["experiment"] = name.into();
        doc["seed"] = seed.into();
        doc["truth"] = serde_json::json!(truth);
        doc["rigcal"] = serde_json::json!({"params": p, "std_dev": sd, "rms_px": cal.rms_px});
        dump.push(doc);
    }
    s
}

fn report(name: &str, s: &Stats) {
    let n = s.err.len() as f64;
    println!("{name}: {} trials solved", s.err.len());
    for (i, p) in ["fx", "fy", "cx", "cy"].iter().enumerate() {
        let rmse = (s.err.iter().map(|e| e[i] * e[i]).sum::<f64>() / n).sqrt();
        let rms_sigma = (s.sigma.iter().map(|e| e[i] * e[i]).sum::<f64>() / n).sqrt();
        println!(
            "  {p}: RMSE {rmse:9.3} px   reported sigma (RMS) {rms_sigma:9.3} px   sigma/RMSE {:.3}",
            rms_sigma / rmse
        );
    }
    let mut r = s.ratio_fx.clone();
    r.sort_by(|a, b| a.total_cmp(b));
    println!(
        "  |fx error| / reported sigma: median {:.3}, max {:.3}; degeneracy warning in {}/{} trials",
        r[r.len() / 2],
        r[r.len() - 1],
        s.warned,
        s.err.len()
    );
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut dump = Vec::new();
    let good = run(
        "well_posed",
        args.trials,
        &PoseSpec::default(),
        0.3,
        &mut dump,
    );
    let degenerate = run(
        "fronto_parallel",
        args.trials,
        &PoseSpec::fronto_parallel(5.0),
        0.5,
        &mut dump,
    );
    report("well-posed (15 views, tilt <= 50 deg, 0.3 px)", &good);
    report(
        "near-fronto-parallel (15 views, tilt <= 5 deg, 0.5 px)",
        &degenerate,
    );
    if let Some(path) = args.dump {
        std::fs::write(&path, serde_json::to_string(&dump)?)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

//! Does the camera-to-base mount's reported uncertainty cover its error?
//! (issue 14, sections 0 and 4), measured through the CLI a user runs.
//!
//! ```text
//! mount_uncertainty [--seeds 20] [--first 1] [--dir /tmp/mount_uncertainty]
//!     [--rigcal target/release/rigcal] [--tag now] [--modes corners,detector] [--reuse]
//! ```
//!
//! Per seed it writes a session with `rigcal synth session --seed N --turns
//! -15,15 --corner-noise 0.25` (once: an existing `DIR/sN/truth.json` is
//! kept), solves it with `rigcal solve-session` at corner level
//! (`--recorded-corners`) and through the detector, into
//! `DIR/sN/out_<mode>_<tag>` (`--reuse` keeps an existing result), and
//! compares every `base -> camera_rgb` entry with `truth.json`. It prints,
//! per mode and method, the RMS of error / reported sd on x, y, z, roll,
//! pitch, yaw and fx (the fx the method solved with: the entry's own
//! intrinsics where it has them, else the calibration's), the RMS error and
//! RMS sd beside it, the median |error| of se3's pitch, and for `paper` the
//! median of |error| / sd per axis and over all three.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use clap::Parser;
use rigcal_bench::{
    matrix_isometry, per_seed_session, read_json, rigcal_binary, run_command as run,
};
use rigcal_math::extrinsics::axis_error;
use serde_json::Value;

#[derive(Parser)]
struct Args {
    /// Number of seeds.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// The first seed.
    #[arg(long, default_value_t = 1)]
    first: u64,
    /// Where sessions and results go.
    #[arg(long, default_value = "/tmp/mount_uncertainty")]
    dir: PathBuf,
    /// The rigcal binary to run (default: `rigcal` beside this binary).
    #[arg(long)]
    rigcal: Option<PathBuf>,
    /// Names the result folders (compare builds on the same sessions).
    #[arg(long, default_value = "now")]
    tag: String,
    /// Which solves: `corners` (`--recorded-corners`), `detector`.
    #[arg(long, value_delimiter = ',', default_value = "corners,detector")]
    modes: Vec<String>,
    /// Keep results that already exist instead of solving again.
    #[arg(long)]
    reuse: bool,
}

const AXES: [&str; 7] = ["x", "y", "z", "roll", "pitch", "yaw", "fx"];

/// One method's figures on one session: error and sd per axis (mm, deg, px).
#[derive(Default, Clone)]
struct Sample {
    err: [f64; 7],
    sd: [f64; 7],
}

/// Every `base -> camera_rgb` entry of a result: (method, sample).
fn samples(out: &Path, truth: &Value) -> anyhow::Result<Vec<(String, Sample)>> {
    let cal = read_json(&out.join("rgb").join("calibration.json"))?;
    let true_mount = truth["extrinsics"]
        .as_array()
        .and_then(|a| {
            a.iter()
                .find(|e| e["parent"] == "base" && e["child"] == "camera_rgb")
        })
        .context("truth.json has no base -> camera_rgb")?;
    let true_mount = matrix_isometry(&true_mount["matrix"])?;
    let true_fx = truth["cameras"]["rgb"]["camera_matrix"][0][0]
        .as_f64()
        .context("truth fx")?;
    let cal_fx = cal["camera_matrix"][0][0].as_f64().context("fx")?;
    let cal_fx_sd = cal["std_dev"]["fx"].as_f64().unwrap_or(f64::NAN);
    let mut out_samples = Vec::new();
    for e in cal["extrinsics"].as_array().into_iter().flatten() {
        if e["parent"] != "base" {
            continue;
        }
        let method = e["method"].as_str().unwrap_or("?").to_string();
        let est = matrix_isometry(&e["matrix"])?;
        let [x, y, z, roll, pitch, yaw] = axis_error(&est, &true_mount);
        let s = &e["std_dev"];
        let sd = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
        let (fx, fx_sd) = match e.get("intrinsics") {
            Some(i) if !i.is_null() => (
                i["camera_matrix"][0][0].as_f64().unwrap_or(f64::NAN),
                i["std_dev"]["fx"].as_f64().unwrap_or(f64::NAN),
            ),
            _ => (cal_fx, cal_fx_sd),
        };
        out_samples.push((
            method,
            Sample {
                err: [x, y, z, roll, pitch, yaw, fx - true_fx],
                sd: [
                    sd("x_mm"),
                    sd("y_mm"),
                    sd("z_mm"),
                    sd("roll_deg"),
                    sd("pitch_deg"),
                    sd("yaw_deg"),
                    fx_sd,
                ],
            },
        ));
    }
    Ok(out_samples)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

fn report(mode: &str, all: &[(String, Sample)], sessions: usize) {
    println!("== {mode}: {sessions} sessions");
    let mut methods: Vec<&str> = all.iter().map(|(m, _)| m.as_str()).collect();
    methods.sort_unstable();
    methods.dedup();
    println!(
        "  {:<8} {:>3} | error/sd RMS: {}",
        "method",
        "n",
        AXES.map(|a| format!("{a:>6}")).join(" ")
    );
    for m in &methods {
        let s: Vec<&Sample> = all.iter().filter(|(k, _)| k == m).map(|(_, s)| s).collect();
        let ratio: Vec<String> = (0..7)
            .map(|k| format!("{:6.2}", rms(s.iter().map(|x| x.err[k] / x.sd[k]))))
            .collect();
        println!("  {m:<8} {:>3} | {}", s.len(), ratio.join(" "));
        let figs: Vec<String> = (0..7)
            .map(|k| {
                format!(
                    "{} {:.4}/{:.4}",
                    AXES[k],
                    rms(s.iter().map(|x| x.err[k])),
                    rms(s.iter().map(|x| x.sd[k]))
                )
            })
            .collect();
        println!(
            "  {:<12}   RMS err/sd (mm, deg, px): {}",
            "",
            figs.join(", ")
        );
        if *m == "se3" {
            println!(
                "  {:<12}   se3 pitch median |error| {:.4} deg",
                "",
                median(s.iter().map(|x| x.err[4].abs()).collect())
            );
        }
        if *m == "paper" {
            let per: Vec<String> = (0..3)
                .map(|k| {
                    format!(
                        "{} {:.2}",
                        AXES[k],
                        median(s.iter().map(|x| (x.err[k] / x.sd[k]).abs()).collect())
                    )
                })
                .collect();
            let pooled = median(
                s.iter()
                    .flat_map(|x| (0..3).map(|k| (x.err[k] / x.sd[k]).abs()))
                    .collect(),
            );
            let norm = median(
                s.iter()
                    .map(|x| {
                        let e = (x.err[0].powi(2) + x.err[1].powi(2) + x.err[2].powi(2)).sqrt();
                        let sd = (x.sd[0].powi(2) + x.sd[1].powi(2) + x.sd[2].powi(2)).sqrt();
                        e / sd
                    })
                    .collect(),
            );
            println!(
                "  {:<12}   paper median |error|/sd: {}, all axes {pooled:.2}, |t error|/|sd| {norm:.2}",
                "",
                per.join(", ")
            );
        }
    }
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let rigcal = rigcal_binary(a.rigcal.as_deref())?;
    for mode in &a.modes {
        if mode != "corners" && mode != "detector" {
            bail!("unknown mode '{mode}': corners, detector");
        }
    }
    let mut per_mode: Vec<Vec<(String, Sample)>> = vec![Vec::new(); a.modes.len()];
    let mut sessions = vec![0usize; a.modes.len()];
    let synth = ["--turns=-15,15", "--corner-noise", "0.25"];
    let seeds = a.first..a.first + a.seeds;
    per_seed_session(&rigcal, &a.dir, seeds, &synth, false, |seed, dir| {
        let truth = read_json(&dir.join("truth.json"))?;
        for (mi, mode) in a.modes.iter().enumerate() {
            let out = dir.join(format!("out_{mode}_{}", a.tag));
            if !(a.reuse && out.join("rgb").join("calibration.json").exists()) {
                let mut cmd = Command::new(&rigcal);
                cmd.args(["solve-session", "--recording"])
                    .arg(&dir)
                    .arg("--out")
                    .arg(&out);
                if mode == "corners" {
                    cmd.arg("--recorded-corners");
                }
                if let Err(e) = run(&mut cmd) {
                    eprintln!("seed {seed} {mode}: {e}");
                    continue;
                }
            }
            match samples(&out, &truth) {
                Ok(s) => {
                    per_mode[mi].extend(s);
                    sessions[mi] += 1;
                }
                Err(e) => eprintln!("seed {seed} {mode}: {e}"),
            }
        }
        Ok(())
    })?;
    println!(
        "mount_uncertainty: seeds {}..{} ({}), sessions: --turns=-15,15 --corner-noise 0.25, default localization; rigcal {}",
        a.first,
        a.first + a.seeds - 1,
        a.seeds,
        rigcal.display()
    );
    for (mi, mode) in a.modes.iter().enumerate() {
        report(mode, &per_mode[mi], sessions[mi]);
    }
    Ok(())
}

//! Partial boards labelled from the pose prior (issue 14 section 2), through
//! the product: per seed, `rigcal synth session --turns=-35,35 --odom-noise
//! 1mm,0.05deg` renders a session, `rigcal run --recording` runs the
//! pipeline on its images (replay, the detector, the solver), and the
//! results are compared with `truth.json`:
//!
//! * views used of those recorded (calibration.json's `views`), and how many
//!   of the partial views the detector could not label alone were labelled
//!   (the solver's note);
//! * `se3` and `fused` camera-to-base error in x and y (mm), and the ratio of
//!   their RMS over the seeds;
//! * mislabelled corners: every corner of every used view in
//!   calibration.json's `residuals` (observed position and board index)
//!   against the true projection of that board corner (true lens, mount,
//!   base pose and lift height); a corner further than 5 px from its true
//!   position (a square is 25 px or more) counts as mislabelled. Corners the
//!   solve removed as outliers are listed in `removed` without positions:
//!   they are counted as unchecked.
//!
//! ```text
//! cargo build --release -p rigcal -p rigcal-detector -p rigcal-solver -p rigcal-replay -p rigcal-publisher -p rigcal-bench
//! target/release/hinted_partial_boards --seeds 5
//! ```
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use clap::Parser;
use nalgebra::{Isometry3, Vector3};
use rigcal_bench::{
    matrix_isometry, per_seed_session, read_json, rigcal_binary, run_command as run,
};
use rigcal_math::extrinsics::{transform_error, Planar, Rig};
use rigcal_math::{Board, Camera};
use serde_json::Value;

#[derive(Parser)]
struct Args {
    /// Sessions (seeds) to run.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    first: u64,
    /// In-place turns, degrees (as `rigcal synth session --turns`).
    #[arg(long, default_value = "-35,35", allow_hyphen_values = true)]
    turns: String,
    /// Where the sessions and results go.
    #[arg(long, default_value = "/tmp/hinted_partial_boards")]
    dir: PathBuf,
    /// The rigcal binary (default: beside this one).
    #[arg(long)]
    rigcal: Option<PathBuf>,
}

/// A corner this far from its true position is mislabelled (pixels).
const MISLABEL_PX: f64 = 5.0;

fn num(v: &Value, what: &str) -> anyhow::Result<f64> {
    v.as_f64()
        .with_context(|| format!("truth.json: {what} is not a number"))
}

/// The truth a session's corners are checked against.
struct Truth {
    camera: Camera,
    base_from_camera: Isometry3<f64>,
    rig: Rig,
    /// Per view, by the sequence number of its frames: true base pose and
    /// lift height.
    views: std::collections::BTreeMap<u64, (Planar, f64)>,
}

impl Truth {
    fn read(path: &Path) -> anyhow::Result<Self> {
        let t = read_json(path)?;
        let c = &t["cameras"]["rgb"];
        let k = &c["camera_matrix"];
        let d: Vec<f64> = c["distortion"]
            .as_array()
            .context("truth.json: rgb distortion")?
            .iter()
            .map(|v| v.as_f64().unwrap_or(f64::NAN))
            .collect();
        if c["model"] != "brown5" || d.len() < 5 {
            bail!("truth.json: the rgb camera is not brown5");
        }
        let camera = Camera::brown5(
            num(&k[0][0], "fx")?,
            num(&k[1][1], "fy")?,
            num(&k[0][2], "cx")?,
            num(&k[1][2], "cy")?,
            [d[0], d[1], d[2], d[3], d[4]],
        );
        let mount = t["extrinsics"]
            .as_array()
            .and_then(|a| {
                a.iter()
                    .find(|e| e["parent"] == "base" && e["child"] == "camera_rgb")
            })
            .context("truth.json has no base -> camera_rgb")?;
        let r = &t["rig"];
        let axis = Vector3::new(
            num(&r["lift_axis"][0], "lift axis")?,
            num(&r["lift_axis"][1], "lift axis")?,
            num(&r["lift_axis"][2], "lift axis")?,
        );
        let rig = Rig {
            map_from_rig: matrix_isometry(&r["map_from_rig"])?,
            lift_axis: nalgebra::Unit::new_normalize(axis),
            rig_from_board_at_zero: matrix_isometry(&r["rig_from_board_at_zero"])?,
            height_range_m: (
                num(&r["height_range_m"][0], "height range")?,
                num(&r["height_range_m"][1], "height range")?,
            ),
        };
        let mut views = std::collections::BTreeMap::new();
        for v in t["views"].as_array().context("truth.json: views")? {
            let p = &v["true_map_from_base"];
            let seq = v["frame_seq"]
                .as_u64()
                .context("truth.json: a view without frame_seq")?;
            views.insert(
                seq,
                (
                    Planar::new(num(&p[0], "x")?, num(&p[1], "y")?, num(&p[2], "yaw")?),
                    num(&v["true_lift_height_m"], "lift height")?,
                ),
            );
        }
        Ok(Self {
            camera,
            base_from_camera: matrix_isometry(&mount["matrix"])?,
            rig,
            views,
        })
    }

    /// True pixel of board corner `index` in the view of frame `seq`.
    fn corner(&self, board: &Board, seq: usize, index: usize) -> Option<[f64; 2]> {
        let (base, h) = self.views.get(&(seq as u64))?;
        let camera_from_board =
            (base.isometry() * self.base_from_camera).inverse() * self.rig.map_from_board(*h);
        let p = board.object_point(index / board.cols(), index % board.cols());
        let u = self.camera.project(&(camera_from_board * p).coords)?;
        Some([u.x, u.y])
    }
}

#[derive(Default)]
struct SeedResult {
    recorded: usize,
    used: usize,
    labelled_note: String,
    refused: usize,
    se3_xy_mm: [f64; 2],
    fused_xy_mm: [f64; 2],
    checked: usize,
    mislabelled: usize,
    unchecked: usize,
    worst_correct_px: f64,
}

fn seed_result(dir: &Path, board: &Board) -> anyhow::Result<SeedResult> {
    let truth = Truth::read(&dir.join("truth.json"))?;
    let out = dir.join("out");
    let cal = read_json(&out.join("rgb").join("calibration.json"))?;
    let summary = read_json(&out.join("summary.json"))?;
    let mut r = SeedResult {
        recorded: truth.views.len(),
        ..SeedResult::default()
    };
    r.used = cal["views"]
        .as_array()
        .context("calibration.json: views")?
        .iter()
        .filter(|v| v["used"] == true)
        .count();
    for n in summary["notes"].as_array().into_iter().flatten() {
        let n = n.as_str().unwrap_or("");
        if n.contains("were labelled from the pose prior") {
            r.labelled_note = n
                .split_once(": ")
                .map_or(n, |(_, rest)| rest)
                .split(" partial")
                .next()
                .unwrap_or("")
                .to_string();
        }
        if n.contains("partial view") && n.ends_with("not used") {
            r.refused += 1;
        }
    }
    let seq_of = |name: &str| -> anyhow::Result<usize> {
        name.rsplit('-')
            .next()
            .and_then(|s| s.parse().ok())
            .with_context(|| format!("view name {name} has no frame number"))
    };
    for v in cal["residuals"]
        .as_array()
        .context("calibration.json: residuals")?
    {
        let seq = seq_of(v["view"].as_str().unwrap_or(""))?;
        for c in v["corners"].as_array().into_iter().flatten() {
            let index = c[0].as_u64().context("corner index")? as usize;
            let (x, y) = (num(&c[1][0], "x")?, num(&c[1][1], "y")?);
            let t = truth
                .corner(board, seq, index)
                .with_context(|| format!("no true corner {index} of view {seq}"))?;
            let d = (x - t[0]).hypot(y - t[1]);
            r.checked += 1;
            if d > MISLABEL_PX {
                r.mislabelled += 1;
            } else {
                r.worst_correct_px = r.worst_correct_px.max(d);
            }
        }
    }
    r.unchecked = cal["removed"].as_array().map_or(0, |a| a.len());
    for e in summary["extrinsics"].as_array().into_iter().flatten() {
        if e["parent"] != "base" {
            continue;
        }
        let (dt, _) = transform_error(&matrix_isometry(&e["matrix"])?, &truth.base_from_camera);
        let xy = [dt.x.abs() * 1e3, dt.y.abs() * 1e3];
        match e["method"].as_str() {
            Some("se3") => r.se3_xy_mm = xy,
            Some("fused") => r.fused_xy_mm = xy,
            _ => {}
        }
    }
    Ok(r)
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (s / n.max(1) as f64).sqrt()
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let rigcal = rigcal_binary(a.rigcal.as_deref())?;
    let board = Board::new(9, 6, 0.03)?;
    println!(
        "turns {}, odometry 1mm,0.05deg, rendered images through `rigcal run --recording`",
        a.turns
    );
    println!(
        "{:>5} {:>10} {:>10} {:>8} {:>17} {:>17} {:>8} {:>11} {:>9} {:>10}",
        "seed",
        "used",
        "labelled",
        "refused",
        "se3 |x|,|y| mm",
        "fused |x|,|y| mm",
        "checked",
        "mislabelled",
        "unchecked",
        "worst px"
    );
    let turns = format!("--turns={}", a.turns);
    let synth = [turns.as_str(), "--odom-noise", "1mm,0.05deg"];
    let seeds = a.first..a.first + a.seeds;
    let all = per_seed_session(&rigcal, &a.dir, seeds, &synth, true, |seed, dir| {
        run(Command::new(&rigcal)
            .args(["run", "--recording"])
            .arg(dir)
            .arg("--out")
            .arg(dir.join("out")))?;
        let r = seed_result(dir, &board)?;
        println!(
            "{seed:>5} {:>10} {:>10} {:>8} {:>8.2},{:>8.2} {:>8.2},{:>8.2} {:>8} {:>11} {:>9} {:>10.2}",
            format!("{}/{}", r.used, r.recorded),
            r.labelled_note,
            r.refused,
            r.se3_xy_mm[0],
            r.se3_xy_mm[1],
            r.fused_xy_mm[0],
            r.fused_xy_mm[1],
            r.checked,
            r.mislabelled,
            r.unchecked,
            r.worst_correct_px
        );
        Ok(r)
    })?;
    let se3 = [0, 1].map(|k| rms(all.iter().map(|r| r.se3_xy_mm[k])));
    let fused = [0, 1].map(|k| rms(all.iter().map(|r| r.fused_xy_mm[k])));
    println!(
        "views used: min {} of {}, mean {:.1}; RMS over seeds: se3 x {:.2} y {:.2} mm, fused x {:.2} y {:.2} mm (se3 / fused: x {:.1}, y {:.1}); mislabelled {} of {} corners checked ({} removed as outliers, unchecked)",
        all.iter().map(|r| r.used).min().unwrap_or(0),
        all.first().map_or(0, |r| r.recorded),
        all.iter().map(|r| r.used as f64).sum::<f64>() / all.len().max(1) as f64,
        se3[0],
        se3[1],
        fused[0],
        fused[1],
        se3[0] / fused[0],
        se3[1] / fused[1],
        all.iter().map(|r| r.mislabelled).sum::<usize>(),
        all.iter().map(|r| r.checked).sum::<usize>(),
        all.iter().map(|r| r.unchecked).sum::<usize>(),
    );
    Ok(())
}

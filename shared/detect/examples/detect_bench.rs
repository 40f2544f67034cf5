//! The detector's side of the benchmark against OpenCV
//! (`tools/bench/detect_vs_opencv.py` runs it and OpenCV on the same files).
//!
//! `detect_bench OUT_DIR [REAL_DIR]` renders the issue's sets into OUT_DIR
//! (PGM images + `truth.json` with the true corners), copies nothing from
//! REAL_DIR but times the detector on its images too, and writes
//! `ours.json`: per image the median detection time over several runs (one
//! thread), found/partial, and the corners. It prints a short summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rigcal_detect::render::{
    issue_camera, render_boardless, render_view, steep_set, RenderParams, SteepRecipe,
};
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayBuffer};
use rigcal_math::{synth, Board};
use serde_json::{json, Value};

const REPEATS: usize = 7;

/// Every set, in report order.
const SETS: [&str; 10] = [
    "clean",
    "hard",
    "steep-clean",
    "steep-hard",
    "flat",
    "clutter",
    "lines",
    "lines-sharp",
    "dense",
    "real",
];
/// The sets without a board.
const BOARDLESS: [&str; 5] = ["flat", "clutter", "lines", "lines-sharp", "dense"];

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

fn time_detect(img: &GrayBuffer, cfg: &DetectorConfig) -> (f64, rigcal_detect::Detection) {
    let mut times = Vec::new();
    let mut det = None;
    for _ in 0..REPEATS {
        let t = Instant::now();
        let d = detect_chessboard(&img.view(), cfg);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        det = Some(d);
    }
    (median(&mut times), det.expect("REPEATS > 0"))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(
        args.get(1)
            .map(String::as_str)
            .unwrap_or("target/detect-bench"),
    );
    let real = args.get(2).map(PathBuf::from);
    std::fs::create_dir_all(&out)?;
    let board_size = BoardSize::new(9, 6)?;
    let cfg = DetectorConfig::new(board_size);
    let board = Board::new(9, 6, 0.03)?;
    let camera = issue_camera();
    let (w, h) = (1280usize, 720usize);
    let spec = synth::PoseSpec {
        max_tilt_deg: 45.0,
        margin_px: 30.0,
        ..synth::PoseSpec::default()
    };
    let mut truth = Vec::new();
    let mut images: Vec<(String, String, GrayBuffer)> = Vec::new();
    let reuse = std::env::var_os("DETECT_BENCH_REUSE").is_some() && out.join("truth.json").exists();
    if reuse {
        let t: Value = serde_json::from_slice(&std::fs::read(out.join("truth.json"))?)?;
        for v in t["views"].as_array().into_iter().flatten() {
            let name = v["name"].as_str().unwrap_or_default().to_string();
            let g = image::open(out.join(&name))?.to_luma8();
            let (iw, ih) = (g.width() as usize, g.height() as usize);
            images.push((
                v["set"].as_str().unwrap_or_default().to_string(),
                name,
                GrayBuffer {
                    data: g.into_raw(),
                    width: iw,
                    height: ih,
                },
            ));
            truth.push(v.clone());
        }
    }
    for (set, params, seed) in [
        ("clean", RenderParams::clean(), 101u64),
        ("hard", RenderParams::hard(), 202u64),
    ] {
        if reuse {
            break;
        }
        let poses = synth::board_poses(
            &mut synth::rng(seed),
            &camera,
            [w as u32, h as u32],
            &board,
            &spec,
            15,
        )
        .unwrap();
        for (k, pose) in poses.iter().enumerate() {
            let v = render_view(&camera, &board, pose, w, h, &params, seed * 1000 + k as u64);
            let name = format!("{set}{k:02}.pgm");
            truth.push(json!({"name": name, "set": set, "corners": v.corners}));
            images.push((set.to_string(), name, v.image));
        }
    }
    // The broadened sets (after the old ones, which stay as they were):
    // steep, small boards with cluttered backgrounds, JPEG and motion blur.
    for (set, recipe, seed) in [
        ("steep-clean", SteepRecipe::Clean, 404u64),
        ("steep-hard", SteepRecipe::Hard, 505u64),
    ] {
        if reuse {
            break;
        }
        for (k, v) in steep_set(recipe, seed, 15).into_iter().enumerate() {
            let name = format!("{set}{k:02}.pgm");
            truth.push(json!({
                "name": name, "set": set, "corners": v.view.corners,
                "min_square_px": v.min_square_px, "jpeg": v.params.jpeg_quality,
                "motion_blur_px": v.params.motion_blur_px,
                "background_clutter": v.params.background_clutter,
            }));
            images.push((set.to_string(), name, v.view.image));
        }
    }
    for k in 0..(if reuse { 0 } else { 5u64 }) {
        for (kind, set, params) in [
            (0u32, "flat", RenderParams::hard()),
            (1u32, "clutter", RenderParams::hard()),
            (2u32, "lines", RenderParams::hard()),
            (2u32, "lines-sharp", RenderParams::clean().with_jpeg(85)),
            (3u32, "dense", RenderParams::hard().with_jpeg(75)),
        ] {
            let img = render_boardless(w, h, kind, &params, 300 + k);
            let name = format!("{set}{k:02}.pgm");
            truth.push(json!({"name": name, "set": set, "corners": Value::Null}));
            images.push((set.to_string(), name, img));
        }
    }
    for (_, name, img) in &images {
        std::fs::write(out.join(name), img.to_pgm())?;
    }
    std::fs::write(
        out.join("truth.json"),
        serde_json::to_vec_pretty(&json!({"board": [9, 6], "views": truth}))?,
    )?;
    if let Some(real) = &real {
        let mut names: Vec<PathBuf> = std::fs::read_dir(real)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
            .collect();
        names.sort();
        for p in names {
            let g = image::open(&p)?.to_luma8();
            let (iw, ih) = (g.width() as usize, g.height() as usize);
            images.push((
                "real".into(),
                p.to_string_lossy().into_owned(),
                GrayBuffer {
                    data: g.into_raw(),
                    width: iw,
                    height: ih,
                },
            ));
        }
    }
    let only: Option<Vec<String>> = std::env::var("DETECT_BENCH_SETS")
        .ok()
        .map(|s| s.split(',').map(str::to_string).collect());
    images.retain(|(set, _, _)| only.as_ref().is_none_or(|o| o.contains(set)));
    let mut results = Vec::new();
    for (set, name, img) in &images {
        let (ms, det) = time_detect(img, &cfg);
        results.push(json!({
            "name": name, "set": set, "ms": ms, "found": det.found, "partial": det.partial,
            "count": det.corners.len(), "corners": det.grid(), "sharpness": det.sharpness,
            "reason": det.reason.map(|r| format!("{r:?}")),
        }));
    }
    std::fs::write(
        out.join("ours.json"),
        serde_json::to_vec_pretty(&json!({"repeats": REPEATS, "views": results}))?,
    )?;
    summarize(&out, &results, &truth);
    Ok(())
}

fn summarize(_out: &Path, results: &[Value], truth: &[Value]) {
    for set in SETS {
        let rs: Vec<&Value> = results.iter().filter(|r| r["set"] == set).collect();
        if rs.is_empty() {
            continue;
        }
        let found = rs.iter().filter(|r| r["found"] == true).count();
        let mut ms: Vec<f64> = rs
            .iter()
            .map(|r| r["ms"].as_f64().unwrap_or(f64::NAN))
            .collect();
        let mut errs = Vec::new();
        let mut worst: f64 = 0.0;
        for r in &rs {
            let Some(t) = truth.iter().find(|t| t["name"] == r["name"]) else {
                continue;
            };
            let (Some(tc), Some(dc)) = (t["corners"].as_array(), r["corners"].as_array()) else {
                continue;
            };
            for (a, b) in tc.iter().zip(dc) {
                if let (Some(a), Some(b)) = (a.as_array(), b.as_array()) {
                    let dx = a[0].as_f64().unwrap() - b[0].as_f64().unwrap();
                    let dy = a[1].as_f64().unwrap() - b[1].as_f64().unwrap();
                    let e = dx.hypot(dy);
                    worst = worst.max(e);
                    errs.push(e * e);
                }
            }
        }
        let rms = if errs.is_empty() {
            f64::NAN
        } else {
            (errs.iter().sum::<f64>() / errs.len() as f64).sqrt()
        };
        let mut squares: Vec<f64> = truth
            .iter()
            .filter(|t| t["set"] == set)
            .filter_map(|t| t["min_square_px"].as_f64())
            .collect();
        let squares = if squares.is_empty() {
            String::new()
        } else {
            squares.sort_by(f64::total_cmp);
            format!(
                "  far squares {:.1}..{:.1} px",
                squares[0],
                squares[squares.len() - 1]
            )
        };
        println!(
            "{set:11} found {found}/{} median {:.3} ms  rms {rms:.4} px  worst {worst:.4} px{squares}",
            rs.len(),
            median(&mut ms)
        );
        for r in &rs {
            if r["found"] != true && !BOARDLESS.contains(&set) {
                println!(
                    "   miss {} count {} reason {}",
                    r["name"], r["count"], r["reason"]
                );
            }
        }
    }
}

//! The detector's regression ratchet.
//!
//! Committed images with a baselines file (`tests/ratchet/baselines.json`):
//! the 26 bundled OpenCV stereo images (all 54 corners, median distance to
//! OpenCV's `cornerSubPix` corners from `data/fixtures/`) and a few rendered
//! hard cases with exact ground truth (`tests/ratchet/*.png` +
//! `truth.json`: count, RMS and worst error): the issue's clean and hard
//! views, steep views of a small board (`render::steep_set`: far-side
//! squares of 15 to 28 px, cluttered backgrounds, JPEG and motion blur;
//! two of them once came back partial), and frames without a board (flat,
//! clutter, sharp line clutter through JPEG, dense line clutter). The test fails when an image
//! is missing, when a figure is worse than its baseline, and when a
//! baseline is looser than the issue's target (so baselines can only be
//! tightened, never relaxed past the contract). `RATCHET_UPDATE=1 cargo test
//! --release -p rigcal-detect --test ratchet` rewrites the baselines with
//! the better of old and new figures: it can only tighten them.
//!
//! The rendered cases are made by the ignored test `regenerate_rendered`
//! (seeded; run it only to add cases).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rigcal_detect::render::{issue_camera, render_view, steep_set, RenderParams, SteepRecipe};
use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayBuffer};
use serde_json::{json, Value};

/// Issue targets: a baseline may never be looser than these.
const TARGET_OPENCV_MEDIAN_PX: f64 = 0.1;
const TARGET_HARD_RMS_PX: f64 = 0.15;
const TARGET_CLEAN_RMS_PX: f64 = 0.03;
const TARGET_CLEAN_WORST_PX: f64 = 0.1;
/// No corner of the hard views over this (issue 14).
const TARGET_HARD_WORST_PX: f64 = 0.5;
/// Slack for floating-point noise between machines.
const EPS: f64 = 1e-6;
/// Single-image error figures may move within this (relative, at least
/// 1e-3 px) when the refinement changes: one image's error is a noisy
/// figure (and for the OpenCV images it is a distance to another
/// detector's estimate, not to the truth). Whole-set figures and counts
/// have no such slack.
const IMAGE_SLACK: f64 = 0.03;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn here() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ratchet")
}

fn load(path: &Path) -> GrayBuffer {
    assert!(path.exists(), "ratchet image missing: {}", path.display());
    let g = image::open(path)
        .unwrap_or_else(|e| panic!("cannot decode {}: {e}", path.display()))
        .to_luma8();
    let (w, h) = (g.width() as usize, g.height() as usize);
    GrayBuffer {
        data: g.into_raw(),
        width: w,
        height: h,
    }
}

fn distances(a: &[Option<[f64; 2]>], b: &[Option<[f64; 2]>]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .filter_map(|(a, b)| match (a, b) {
            (Some(a), Some(b)) => Some((a[0] - b[0]).hypot(a[1] - b[1])),
            _ => None,
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::INFINITY
    } else {
        v[v.len() / 2]
    }
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::INFINITY;
    }
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

/// Measured figures per image: `count` plus `median_px` (OpenCV images) or
/// `rms_px` / `worst_px` (rendered images).
fn measure() -> BTreeMap<String, BTreeMap<String, f64>> {
    let board = BoardSize::new(9, 6).unwrap();
    let cfg = DetectorConfig::new(board);
    let mut out = BTreeMap::new();
    // OpenCV's corners; our labelling may be OpenCV's turned by 180 degrees
    // (OpenCV does not settle that ambiguity), so compare both ways.
    let mut reference: BTreeMap<String, Vec<Option<[f64; 2]>>> = BTreeMap::new();
    for side in ["left", "right"] {
        let p = root().join(format!("data/fixtures/opencv-{side}-corners.json"));
        let doc: Value =
            serde_json::from_str(&std::fs::read_to_string(&p).expect("OpenCV corner fixtures"))
                .unwrap();
        for v in doc["views"].as_array().unwrap() {
            let corners = serde_json::from_value(v["corners"].clone()).unwrap();
            reference.insert(v["name"].as_str().unwrap().to_string(), corners);
        }
    }
    let mut all_opencv = Vec::new();
    for (name, refc) in &reference {
        let img = load(&root().join("data/opencv-stereo-640x480").join(name));
        let d = detect_chessboard(&img.view(), &cfg);
        let grid = d.grid();
        let forward = median(distances(&grid, refc));
        let reversed: Vec<_> = grid.iter().rev().copied().collect();
        let backward = median(distances(&reversed, refc));
        all_opencv.extend(if forward <= backward {
            distances(&grid, refc)
        } else {
            distances(&reversed, refc)
        });
        let mut m = BTreeMap::new();
        m.insert("count".into(), d.corners.len() as f64);
        m.insert("median_px".into(), forward.min(backward));
        out.insert(format!("opencv/{name}"), m);
    }
    out.insert(
        "set/opencv".into(),
        BTreeMap::from([("median_px".to_string(), median(all_opencv))]),
    );
    let mut set_errors: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let truth: Value = serde_json::from_str(
        &std::fs::read_to_string(here().join("truth.json")).expect("rendered truth"),
    )
    .unwrap();
    for v in truth["views"].as_array().unwrap() {
        let name = v["name"].as_str().unwrap();
        let img = load(&here().join(name));
        let d = detect_chessboard(&img.view(), &cfg);
        let t: Vec<Option<[f64; 2]>> = serde_json::from_value(v["corners"].clone()).unwrap();
        let e = distances(&d.grid(), &t);
        for set in ["clean", "hard", "steep-clean", "steep-hard"] {
            if name.starts_with(set) {
                set_errors.entry(set).or_default().extend(&e);
            }
        }
        let mut m = BTreeMap::new();
        m.insert("count".into(), d.corners.len() as f64);
        if !t.iter().all(Option::is_none) {
            m.insert("rms_px".into(), rms(&e));
            m.insert("worst_px".into(), e.iter().copied().fold(0.0, f64::max));
        }
        // A corner labelled where the truth has none is a wrong corner.
        let wrong = d
            .grid()
            .iter()
            .zip(&t)
            .filter(|(a, b)| a.is_some() && b.is_none())
            .count();
        m.insert("wrong".into(), wrong as f64);
        out.insert(format!("rendered/{name}"), m);
    }
    for (set, e) in set_errors {
        let m = BTreeMap::from([
            ("rms_px".to_string(), rms(&e)),
            (
                "worst_px".to_string(),
                e.iter().copied().fold(0.0, f64::max),
            ),
        ]);
        out.insert(format!("set/rendered-{set}"), m);
    }
    out
}

/// The issue's bound for one figure of one case, if any.
/// Whole-set figures carry the issue's targets; single images only ratchet.
fn target(case: &str, key: &str) -> Option<f64> {
    match (case, key) {
        (_, "wrong") => Some(0.0),
        ("set/opencv", "median_px") => Some(TARGET_OPENCV_MEDIAN_PX),
        ("set/rendered-clean" | "set/rendered-steep-clean", "rms_px") => Some(TARGET_CLEAN_RMS_PX),
        ("set/rendered-clean" | "set/rendered-steep-clean", "worst_px") => {
            Some(TARGET_CLEAN_WORST_PX)
        }
        ("set/rendered-hard", "rms_px") => Some(TARGET_HARD_RMS_PX),
        ("set/rendered-hard", "worst_px") => Some(TARGET_HARD_WORST_PX),
        _ => None,
    }
}

#[test]
fn ratchet() {
    let path = here().join("baselines.json");
    let baselines: BTreeMap<String, BTreeMap<String, f64>> =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("baselines.json"))
            .expect("baselines.json parses");
    let measured = measure();
    let mut failures = Vec::new();
    for (case, figures) in &baselines {
        let Some(got) = measured.get(case) else {
            failures.push(format!(
                "{case}: in the baselines but not measured (image or reference missing)"
            ));
            continue;
        };
        for (key, &base) in figures {
            let Some(&now) = got.get(key) else {
                failures.push(format!("{case}: figure {key} not measured"));
                continue;
            };
            if let Some(t) = target(case, key) {
                if base > t + EPS {
                    failures.push(format!(
                        "{case}: baseline {key} = {base} is looser than the target {t}"
                    ));
                }
            }
            // Counts may only grow, errors only shrink.
            let slack = if case.starts_with("set/") || key == "wrong" {
                EPS
            } else {
                (IMAGE_SLACK * base).max(1e-3)
            };
            let worse = if key == "count" {
                now < base - EPS
            } else {
                now > base + slack
            };
            if worse {
                failures.push(format!("{case}: {key} regressed from {base} to {now}"));
            }
        }
    }
    for case in measured.keys() {
        if !baselines.contains_key(case) {
            failures.push(format!(
                "{case}: measured but has no baseline (run with RATCHET_UPDATE=1)"
            ));
        }
    }
    if std::env::var_os("RATCHET_UPDATE").is_some() {
        let mut next = baselines.clone();
        for (case, got) in &measured {
            let entry = next.entry(case.clone()).or_default();
            for (key, &now) in got {
                // Round outward a little so bit-level noise does not fail
                // the next run; never past the old baseline.
                let rounded = if key == "count" || key == "wrong" {
                    now
                } else {
                    (now * 1e4).ceil() / 1e4
                };
                let v = match entry.get(key) {
                    Some(&old) if key == "count" => old.max(rounded),
                    Some(&old) => old.min(rounded),
                    None => rounded,
                };
                entry.insert(key.clone(), v);
            }
        }
        std::fs::write(&path, serde_json::to_string_pretty(&next).unwrap() + "\n").unwrap();
        eprintln!("baselines written to {}", path.display());
        failures.retain(|f| !f.contains("has no baseline"));
    }
    assert!(
        failures.is_empty(),
        "ratchet failed:\n{}",
        failures.join("\n")
    );
    for (case, m) in measured.iter().filter(|(k, _)| k.starts_with("set/")) {
        eprintln!("{case}: {m:?}");
    }
}

/// Writes the rendered cases and their truth (seeded). Ignored: the images
/// are committed; run only to add cases, then update the baselines.
#[test]
#[ignore]
fn regenerate_rendered() {
    let camera = issue_camera();
    let board = rigcal_math::Board::new(9, 6, 0.03).unwrap();
    let spec = rigcal_math::synth::PoseSpec {
        max_tilt_deg: 45.0,
        margin_px: 30.0,
        ..Default::default()
    };
    let mut views = Vec::new();
    let mut write = |name: &str, v: &rigcal_detect::render::RenderedView| {
        let img = image::GrayImage::from_raw(
            v.image.width as u32,
            v.image.height as u32,
            v.image.data.clone(),
        )
        .unwrap();
        img.save(here().join(name)).unwrap();
        views.push(json!({"name": name, "corners": v.corners}));
    };
    let poses = rigcal_math::synth::board_poses(
        &mut rigcal_math::synth::rng(202),
        &camera,
        [1280, 720],
        &board,
        &spec,
        3,
    )
    .unwrap();
    for (k, pose) in poses.iter().enumerate() {
        write(
            &format!("hard-{k}.png"),
            &render_view(
                &camera,
                &board,
                pose,
                1280,
                720,
                &RenderParams::hard(),
                9000 + k as u64,
            ),
        );
    }
    let poses = rigcal_math::synth::board_poses(
        &mut rigcal_math::synth::rng(101),
        &camera,
        [1280, 720],
        &board,
        &spec,
        2,
    )
    .unwrap();
    for (k, pose) in poses.iter().enumerate() {
        write(
            &format!("clean-{k}.png"),
            &render_view(
                &camera,
                &board,
                pose,
                1280,
                720,
                &RenderParams::clean(),
                9100 + k as u64,
            ),
        );
    }
    // A board partly out of the image: the visible part, labelled, or nothing.
    let mut pose = poses[1];
    // Slide it down until two rows are out of view.
    for _ in 0..200 {
        let out = (0..6)
            .filter(|&r| {
                (0..9).all(|c| {
                    rigcal_detect::render::visible_pixel(
                        &camera,
                        &(pose * board.object_point(r, c)).coords,
                        1280,
                        720,
                    )
                    .is_none()
                })
            })
            .count();
        if out >= 2 {
            break;
        }
        pose.translation.vector.y += 0.005;
    }
    write(
        "partial-0.png",
        &render_view(
            &camera,
            &board,
            &pose,
            1280,
            720,
            &RenderParams::clean(),
            9200,
        ),
    );
    // Steep views of a small board (the bench's steep sets, same seeds):
    // the first of each came back partial (50 and 49 of 54) before the
    // detector completed labelled boards at full resolution.
    for (set, recipe, seed, picks) in [
        ("steep-clean", SteepRecipe::Clean, 404, [12usize, 2, 11, 13]),
        ("steep-hard", SteepRecipe::Hard, 505, [11, 4, 9, 13]),
    ] {
        let views = steep_set(recipe, seed, 15);
        for (k, &i) in picks.iter().enumerate() {
            write(&format!("{set}-{k}.png"), &views[i].view);
        }
    }
    // Frames without a board: flat and clutter (hard recipe), sharp line
    // clutter through JPEG, dense line clutter.
    for (k, (kind, params)) in [
        (0u32, RenderParams::hard()),
        (1, RenderParams::hard()),
        (2, RenderParams::clean().with_jpeg(85)),
        (3, RenderParams::hard().with_jpeg(75)),
    ]
    .into_iter()
    .enumerate()
    {
        let img =
            rigcal_detect::render::render_boardless(1280, 720, kind, &params, 9300 + k as u64);
        let v = rigcal_detect::render::RenderedView {
            image: img,
            corners: vec![None; 54],
        };
        write(&format!("boardless-{k}.png"), &v);
    }
    std::fs::write(
        here().join("truth.json"),
        serde_json::to_string(&json!({"board": [9, 6], "views": views})).unwrap(),
    )
    .unwrap();
}

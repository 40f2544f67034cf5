//! `rigcal guide` on recordings of rendered hand-held sessions: one where
//! the board stays in the middle of the image (it must say the corners
//! were never reached and where to move the board) and one that covers the
//! image (it must say "good enough"). The images are rendered with the
//! detector crate's renderer, turned into MCAP recordings by `rigcal
//! convert`, and detected by the pipeline's own detector step.

use std::path::Path;
use std::time::Duration;

use rigcal_detect::render::{render_view, RenderParams};
use rigcal_math::synth::{board_poses, rng, PoseSpec};
use rigcal_math::{Board, Camera};
use rigcal_tests::{stderr, Sandbox};

const W: usize = 1280;
const H: usize = 720;

/// Renders `n` views drawn by `spec` into `dir` and converts them into `dir/rec.mcap`.
fn recording(sb: &Sandbox, dir: &Path, spec: &PoseSpec, n: usize, seed: u64) -> std::path::PathBuf {
    let camera = Camera::brown5(900.0, 900.0, 639.5, 359.5, [-0.28, 0.08, 0.0, 0.0, 0.0]);
    let board = Board::new(9, 6, 0.03).unwrap();
    let mut r = rng(seed);
    let poses = board_poses(&mut r, &camera, [W as u32, H as u32], &board, spec, n);
    std::fs::create_dir_all(dir).unwrap();
    for (i, pose) in poses.iter().enumerate() {
        let v = render_view(
            &camera,
            &board,
            pose,
            W,
            H,
            &RenderParams::clean(),
            seed * 1000 + i as u64,
        );
        image::GrayImage::from_raw(W as u32, H as u32, v.image.data)
            .unwrap()
            .save(dir.join(format!("cam{i:03}.png")))
            .unwrap();
    }
    let rec = dir.join("rec.mcap");
    let o = sb.run(
        &[
            "convert",
            dir.to_str().unwrap(),
            "--camera",
            "cam=cam*.png",
            "--out",
            rec.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "convert: {}", stderr(&o));
    rec
}

fn guide(sb: &Sandbox, rec: &Path) -> String {
    let o = sb.run(
        &[
            "guide",
            "--recording",
            rec.to_str().unwrap(),
            "--board",
            "9x6",
            "--square",
            "30mm",
        ],
        Duration::from_secs(300),
    );
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "guide: {out}{}", stderr(&o));
    eprintln!("{out}");
    out
}

#[test]
fn a_board_that_never_reached_the_corners_is_sent_there() {
    let sb = Sandbox::new("guide_mid");
    let spec = PoseSpec {
        distance_m: (1.2, 1.6),
        margin_px: 245.0,
        max_tilt_deg: 35.0,
        ..PoseSpec::default()
    };
    let rec = recording(&sb, &sb.path("mid"), &spec, 20, 11);
    let out = guide(&sb, &rec);
    assert!(out.contains("sensor coverage (20 views"), "{out}");
    assert!(
        out.contains("the board has never reached the image's top-left corner, top-right corner, bottom-left corner and bottom-right corner"),
        "{out}"
    );
    assert!(
        out.contains("next: move the board into the top-left corner of the image"),
        "{out}"
    );
    assert!(!out.contains("good enough\n"), "{out}");
}

#[test]
fn a_well_covered_recording_is_good_enough() {
    let sb = Sandbox::new("guide_full");
    let spec = PoseSpec {
        distance_m: (0.4, 1.0),
        margin_px: 4.0,
        max_tilt_deg: 45.0,
        ..PoseSpec::default()
    };
    let rec = recording(&sb, &sb.path("full"), &spec, 36, 12);
    let out = guide(&sb, &rec);
    assert!(out.trim_end().ends_with("good enough"), "{out}");
    assert!(out.contains("camera `cam`: 1 views; next: "), "{out}");
}

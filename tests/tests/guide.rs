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
    let poses = board_poses(&mut r, &camera, [W as u32, H as u32], &board, spec, n).unwrap();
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

/// `rigcal guide --device` on the capture node's synthetic device (a
/// hand-held sweep of 24 posed views, cycled at 30 fps): the live pipeline
/// takes each pose once (the frames repeat, the views do not), says "good
/// enough", solves, writes the results and ends by itself.
#[test]
fn the_live_guide_takes_each_pose_once_and_ends_with_a_result_once_good_enough() {
    let sb = Sandbox::new("guidelive");
    let out = sb.path("out");
    let o = sb.run(
        &[
            "guide",
            "--device",
            "/dev/video-fake0",
            "--fake",
            "--board",
            "9x6",
            "--square",
            "30mm",
            "--width",
            "640",
            "--height",
            "480",
            "--fps",
            "30",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("; good enough"), "{err}");
    assert!(out.join("guide.pipeline.toml").is_file());
    let cal: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("cam0/calibration.json")).unwrap()).unwrap();
    // The fake lens: fx = fy = 0.9 x 640, centre at the image's centre.
    let k = &cal["camera_matrix"];
    let fx = k[0][0].as_f64().unwrap();
    assert!((fx / 576.0 - 1.0).abs() < 0.005, "fx {fx}");
    assert!((k[0][2].as_f64().unwrap() - 319.5).abs() < 1.0, "{k}");
    // At most one view per pose of the sweep, though many more frames came.
    let used = cal["views"].as_array().unwrap().len();
    assert!((10..=24).contains(&used), "{used} views");
    // The repeats of the sweep reached the solver and view selection
    // dropped them (its last status counts them): without it the first
    // frames alone would fill the range above.
    let skipped = skipped_as_too_similar(&err);
    assert!(skipped >= 1, "no view skipped as too similar:\n{err}");
}

/// `N` of the solver's last status "... (N views too like earlier ones
/// skipped)" in the launcher's report; 0 without one.
fn skipped_as_too_similar(err: &str) -> u64 {
    err.lines()
        .filter(|l| l.contains("solver: ") && l.contains("last status:"))
        .filter_map(|l| l.split_once(" views too like earlier ones skipped"))
        .filter_map(|(head, _)| head.rsplit('(').next()?.trim().parse().ok())
        .max()
        .unwrap_or(0)
}

#[test]
fn the_live_guide_names_what_is_missing_or_wrong() {
    let sb = Sandbox::new("guidebad");
    for (args, says) in [
        (vec!["--device", "/dev/video0"], "needs --board"),
        (
            vec![
                "--device",
                "/dev/video0",
                "--board",
                "9x6",
                "--fourcc",
                "Z16",
            ],
            "--fourcc Z16",
        ),
        (
            vec!["--device", "/dev/video0", "--board", "9x6", "--fps", "0"],
            "--fps 0",
        ),
    ] {
        let mut all = vec!["guide"];
        all.extend(&args);
        let o = sb.run(&all, Duration::from_secs(30));
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    }
}

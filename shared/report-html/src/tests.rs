//! Reports of seeded synthetic calibrations: every plot holds data, the
//! page embeds them, old and broken files are reported as far as they go,
//! and calibration.json is never touched.

use std::path::Path;

use rigcal_math::calibrate::{calibrate, CalibrationOptions, ViewObservation};
use rigcal_math::{synth, Board};
use rigcal_report::calibration::CalibrationFile;

use crate::{write_report, ReportHtmlError, PLOT_DIR, REPORT_FILE};

/// A calibration of 20 synthetic 1280x720 views with 0.3 px noise, one of
/// them shifted by 25 px so the outlier rejection removes it.
fn calibration_json() -> String {
    let mut rng = synth::rng(7);
    let camera = synth::default_camera();
    let board = Board::new(9, 6, 0.03).unwrap();
    let poses = synth::board_poses(
        &mut rng,
        &camera,
        [1280, 720],
        &board,
        &Default::default(),
        20,
    )
    .unwrap();
    let obs = synth::observe(&mut rng, &camera, [1280, 720], &board, &poses, 0.3);
    let mut views: Vec<ViewObservation> = obs
        .into_iter()
        .enumerate()
        .map(|(i, corners)| ViewObservation {
            name: format!("view{i:02}"),
            corners,
        })
        .collect();
    for (k, c) in views[3].corners.iter_mut().flatten().enumerate() {
        c.x += if k % 2 == 0 { 25.0 } else { -25.0 };
    }
    let options = CalibrationOptions::default();
    let cal = calibrate(&board, [1280, 720], &views, &options).unwrap();
    let mut f = CalibrationFile::new(&cal, &views, &options);
    f.camera = Some("left".into());
    f.to_json()
}

/// Pixels of a PNG that are neither white nor grey (axes, grid and text
/// are grey or black): the plot's data.
fn coloured_pixels(png: &[u8]) -> usize {
    let img = image::load_from_memory(png).unwrap().to_rgb8();
    img.pixels()
        .filter(|p| {
            let [r, g, b] = p.0;
            let (lo, hi) = (r.min(g).min(b), r.max(g).max(b));
            hi - lo > 40
        })
        .count()
}

fn plot_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join(PLOT_DIR))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_calibration_gets_every_plot_with_data_and_its_file_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let json = calibration_json();
    std::fs::write(dir.path().join("calibration.json"), &json).unwrap();
    let t = std::time::Instant::now();
    let written = write_report(dir.path()).unwrap();
    let took = t.elapsed();
    assert_eq!(written.html, vec![dir.path().join(REPORT_FILE)]);
    assert_eq!(
        plot_files(dir.path()),
        [
            "coverage.png",
            "distortion.png",
            "histogram.png",
            "residuals.png",
            "uncertainty.png",
            "view_rms.png"
        ]
    );
    for p in &written.png {
        let n = coloured_pixels(&std::fs::read(p).unwrap());
        assert!(n > 500, "{}: only {n} coloured pixels", p.display());
    }
    assert_eq!(
        std::fs::read_to_string(dir.path().join("calibration.json")).unwrap(),
        json
    );
    let html = std::fs::read_to_string(&written.html[0]).unwrap();
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 6);
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "nothing from the network"
    );
    assert!(html.contains("Camera left"), "{html:.400}");
    assert!(html.contains("removed as an outlier") || html.contains("Removed:"));
    // Seconds, not minutes (debug-free release builds take well under one).
    assert!(took.as_secs() < 20, "{took:?}");
}

#[test]
fn a_file_without_residuals_or_covariance_still_reports_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&calibration_json()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("residuals");
    o.remove("covariance");
    o.insert("views".into(), serde_json::json!("not a list"));
    std::fs::write(dir.path().join("calibration.json"), v.to_string()).unwrap();
    let written = write_report(dir.path()).unwrap();
    assert_eq!(plot_files(dir.path()), ["distortion.png"]);
    let notes = written.notes.join("\n");
    assert!(notes.contains("no `residuals`"), "{notes}");
    assert!(notes.contains("covariance"), "{notes}");
    assert!(notes.contains("`views` does not read"), "{notes}");
    let html = std::fs::read_to_string(&written.html[0]).unwrap();
    assert!(html.contains("no `residuals`"));
}

#[test]
fn bad_input_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let e = write_report(dir.path()).unwrap_err();
    assert!(matches!(e, ReportHtmlError::NotAResultDir { .. }), "{e}");
    assert!(
        e.to_string().contains(&dir.path().display().to_string()),
        "{e}"
    );

    let path = dir.path().join("calibration.json");
    std::fs::write(&path, "{\"image_size\": [640, 48").unwrap();
    let e = write_report(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains(&path.display().to_string()) && e.contains("not valid JSON"),
        "{e}"
    );
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        "{\"image_size\": [640, 48"
    );

    std::fs::write(&path, "{\"model\": \"brown5\"}").unwrap();
    let e = write_report(dir.path()).unwrap_err().to_string();
    assert!(e.contains("image_size"), "{e}");

    let e = write_report(&dir.path().join("missing"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing"), "{e}");
}

#[test]
fn a_pipeline_dir_reports_every_camera_and_names_the_broken_one() {
    let dir = tempfile::tempdir().unwrap();
    let json = calibration_json();
    for cam in ["left", "right"] {
        std::fs::create_dir(dir.path().join(cam)).unwrap();
        std::fs::write(
            dir.path().join(cam).join("calibration.json"),
            json.replace("\"left\"", &format!("\"{cam}\"")),
        )
        .unwrap();
    }
    std::fs::create_dir(dir.path().join("broken")).unwrap();
    std::fs::write(dir.path().join("broken/calibration.json"), "[1, 2").unwrap();
    std::fs::write(
        dir.path().join("summary.json"),
        "{\"extrinsics\": [], \"extrinsics_skipped\": [], \"notes\": [\"a note\"]}",
    )
    .unwrap();
    let written = write_report(dir.path()).unwrap();
    assert_eq!(
        written.html,
        [
            dir.path().join("report.html"),
            dir.path().join("left/report.html"),
            dir.path().join("right/report.html")
        ]
    );
    assert_eq!(plot_files(&dir.path().join("left")).len(), 6);
    let top = std::fs::read_to_string(dir.path().join("report.html")).unwrap();
    assert_eq!(top.matches("data:image/png;base64,").count(), 12);
    assert!(
        top.contains("broken/calibration.json"),
        "the unreadable camera is named"
    );
    assert!(top.contains("a note") && top.contains("no `scene`"));
    let left = std::fs::read_to_string(dir.path().join("left/report.html")).unwrap();
    assert!(!left.contains("Camera right"));
}

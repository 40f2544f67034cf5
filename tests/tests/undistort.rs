//! `rigcal undistort` against OpenCV: the bundled left images, calibrated
//! by `rigcal calibrate`, undistorted by rigcal and by `cv2.undistort` with
//! the same camera matrix and distortion, agree within 0.5 grey levels RMS
//! (tests/python/undistort_check.py, in the test-only venv).

use std::time::Duration;

use rigcal_tests::{repo, stderr, test_python, wait_bounded, Sandbox};

#[test]
fn undistorted_images_match_opencv_within_half_a_grey_level() {
    let Some(python) = test_python("undistort") else {
        return;
    };
    let sb = Sandbox::new("undist");
    let cal = sb.path("cal");
    let data = repo().join("data/opencv-stereo-640x480");
    let mut images: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("left"))
        })
        .map(|p| p.display().to_string())
        .collect();
    images.sort();
    let mut args = vec!["calibrate", "--board", "9x6", "--square", "30mm", "--out"];
    let cal_s = cal.display().to_string();
    args.push(&cal_s);
    args.extend(images.iter().map(String::as_str));
    let o = sb.run(&args, Duration::from_secs(120));
    assert!(o.status.success(), "calibrate: {}", stderr(&o));
    let work = sb.path("work");
    let o = std::process::Command::new(python)
        .arg(repo().join("tests/python/undistort_check.py"))
        .arg(rigcal_tests::bin("rigcal"))
        .arg(cal.join("calibration.json"))
        .arg(&work)
        .args(&images)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let o = wait_bounded(o, Duration::from_secs(120));
    let out = String::from_utf8_lossy(&o.stdout);
    eprintln!("{out}{}", stderr(&o));
    assert!(
        o.status.success(),
        "undistort_check failed:\n{out}{}",
        stderr(&o)
    );
    assert!(out.contains("worst rms"), "{out}");
}

#[test]
fn a_stereo_result_rectifies_pairs_as_opencv_does() {
    let Some(python) = test_python("rectify") else {
        return;
    };
    let sb = Sandbox::new("rectify");
    let out = sb.path("out");
    let o = sb.run_pipeline(
        &repo().join("pipeline.toml"),
        &out,
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "rigcal run: {}", stderr(&o));
    let data = repo().join("data/opencv-stereo-640x480");
    let mut images: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .map(|p| p.display().to_string())
        .collect();
    images.sort();
    let child = std::process::Command::new(python)
        .arg(repo().join("tests/python/rectify_check.py"))
        .arg(rigcal_tests::bin("rigcal"))
        .arg(&out)
        .arg(sb.path("work"))
        .args(["9", "6"])
        .args(&images)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let o = wait_bounded(child, Duration::from_secs(180));
    let text = String::from_utf8_lossy(&o.stdout);
    eprintln!("{text}{}", stderr(&o));
    assert!(
        o.status.success(),
        "rectify_check failed:\n{text}{}",
        stderr(&o)
    );
    assert!(
        text.contains("13 pairs (13 with the board found)"),
        "{text}"
    );
}

#[test]
fn bad_images_are_named_and_the_good_ones_still_written() {
    let sb = Sandbox::new("undist_bad");
    let data = repo().join("data/opencv-stereo-640x480");
    let cal = sb.path("cal");
    let (l1, l2) = (data.join("left01.jpg"), data.join("left02.jpg"));
    let (l3, l4) = (data.join("left03.jpg"), data.join("left04.jpg"));
    let o = sb.run(
        &[
            "calibrate",
            "--board",
            "9x6",
            "--square",
            "30mm",
            "--out",
            cal.to_str().unwrap(),
            l1.to_str().unwrap(),
            l2.to_str().unwrap(),
            l3.to_str().unwrap(),
            l4.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "calibrate: {}", stderr(&o));
    let corrupt = sb.path("corrupt.jpg");
    let bytes = std::fs::read(&l2).unwrap();
    std::fs::write(&corrupt, &bytes[..bytes.len() / 2]).unwrap();
    let small = sb.path("small.pgm");
    std::fs::write(&small, b"P5 4 4 255\n0123456789abcdef").unwrap();
    let out = sb.path("und");
    let o = sb.run(
        &[
            "undistort",
            cal.to_str().unwrap(),
            l1.to_str().unwrap(),
            corrupt.to_str().unwrap(),
            small.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("corrupt.jpg") && err.contains("small.pgm"),
        "{err}"
    );
    assert!(
        err.contains("4x4 pixels, but the calibration is for 640x480"),
        "{err}"
    );
    assert!(out.join("left01.png").is_file());
    let o = sb.run(
        &[
            "undistort",
            sb.path("nowhere").to_str().unwrap(),
            l1.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(
        !o.status.success() && stderr(&o).contains("nowhere"),
        "{}",
        stderr(&o)
    );
}

/// The report's before/after pair is the first used view as it was read
/// and as `rigcal undistort` writes it; an input changed since the
/// calibration gets no pair, and the report says which file changed.
#[test]
fn the_report_pairs_the_first_view_with_its_undistorted_image() {
    let sb = Sandbox::new("undist_report");
    let data = repo().join("data/opencv-stereo-640x480");
    let imgs = sb.path("imgs");
    std::fs::create_dir_all(&imgs).unwrap();
    let mut args = vec![
        "calibrate".to_string(),
        "--board".into(),
        "9x6".into(),
        "--square".into(),
        "30mm".into(),
        "--out".into(),
        sb.path("cal").display().to_string(),
    ];
    for n in [
        "left01.jpg",
        "left02.jpg",
        "left03.jpg",
        "left04.jpg",
        "left05.jpg",
    ] {
        std::fs::copy(data.join(n), imgs.join(n)).unwrap();
        args.push(imgs.join(n).display().to_string());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = sb.run(&args, Duration::from_secs(120));
    assert!(o.status.success(), "calibrate: {}", stderr(&o));
    let cal = sb.path("cal");
    let pair = image::open(cal.join("report/undistortion.png"))
        .expect("calibrate's report has the before/after pair")
        .to_rgb8();
    let o = sb.run(
        &[
            "undistort",
            cal.to_str().unwrap(),
            imgs.join("left01.jpg").to_str().unwrap(),
            "--out",
            sb.path("und").to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "undistort: {}", stderr(&o));
    let after = image::open(sb.path("und/left01.png")).unwrap().to_rgb8();
    let before = image::open(imgs.join("left01.jpg")).unwrap().to_rgb8();
    assert_eq!(pair.dimensions(), (2 * 640 + 8, 480));
    let half = |x0: u32| image::imageops::crop_imm(&pair, x0, 0, 640, 480).to_image();
    assert!(half(0) == before, "the left half is not the view as read");
    assert!(
        half(648) == after,
        "the right half is not what rigcal undistort writes"
    );
    let page = std::fs::read_to_string(cal.join("report.html")).unwrap();
    assert!(page.contains("before and after undistortion"));

    // The image changes after the calibration: no pair, and a note naming it.
    std::fs::write(
        imgs.join("left01.jpg"),
        b"not the image that was calibrated",
    )
    .unwrap();
    std::fs::write(cal.join("report/notes.txt"), b"the user's own file").unwrap();
    let o = sb.run(&["report", cal.to_str().unwrap()], Duration::from_secs(60));
    assert!(o.status.success(), "report: {}", stderr(&o));
    // The old pair is not left behind to be taken for this report's; what
    // is not a plot stays.
    assert!(!cal.join("report/undistortion.png").exists());
    assert!(
        cal.join("report/residuals.png").exists()
            || cal.join("report").read_dir().unwrap().count() > 2
    );
    assert!(cal.join("report/notes.txt").exists());
    let err = stderr(&o);
    assert!(
        err.contains("left01.jpg has changed since the calibration"),
        "{err}"
    );
    let page = std::fs::read_to_string(cal.join("report.html")).unwrap();
    assert!(!page.contains("before and after undistortion"));
}

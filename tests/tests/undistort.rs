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

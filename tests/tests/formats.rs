//! The exported formats against the real readers: OpenCV's FileStorage
//! loads our YAML (mono and stereo) to the values written, our
//! `stereo_rectify` matches `cv2.stereoRectify` (and
//! `cv2.fisheye.stereoRectify`) on the bundled stereo result, PyYAML
//! parses the ROS and Kalibr files to the documented keys; and `rigcal
//! export` converts between the formats and refuses bad files by name.
//!
//! The Python checks run in the test-only environment `.ci/python-venv`
//! makes (`<workspace>/.venv-test`); without it they fail under CI (`CI`
//! set) and are skipped, saying so, elsewhere.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(300);

/// The venv's Python, or `None` (skip) outside CI.
fn python() -> Option<PathBuf> {
    let p = repo().join(".venv-test/bin/python");
    if p.exists() {
        return Some(p);
    }
    if std::env::var_os("CI").is_some() {
        panic!(
            "{} is missing: .ci/run must run .ci/python-venv before the tests",
            p.display()
        );
    }
    eprintln!("skipped: run .ci/python-venv (no {})", p.display());
    None
}

fn run_python(py: &Path, script: &str, args: &[&Path]) -> String {
    let o = Command::new(py)
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "python failed:\n{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    print!("{out}");
    out
}

/// The bundled stereo pair solved once (what `rigcal run` writes to
/// `out/`: `solve-session` on the same recording is byte-identical, see
/// `intake.rs`), shared by the tests.
fn stereo_result() -> &'static Path {
    static DIR: OnceLock<(Sandbox, PathBuf)> = OnceLock::new();
    let (_, out) = DIR.get_or_init(|| {
        let sb = Sandbox::new("formats");
        let out = sb.path("out");
        let o = sb.run(
            &[
                "solve-session",
                "--recording",
                "data/opencv-stereo-640x480/stereo.mcap",
                "--out",
                out.to_str().unwrap(),
            ],
            T,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        (sb, out)
    });
    out
}

#[test]
fn a_run_writes_every_format_from_calibration_json() {
    let out = stereo_result();
    for f in [
        "summary.json",
        "opencv.yaml",
        "kalibr.yaml",
        "left/calibration.json",
        "left/opencv.yaml",
        "left/camera_info.yaml",
        "left/kalibr.yaml",
        "right/calibration.json",
        "right/opencv.yaml",
        "right/camera_info.yaml",
        "right/kalibr.yaml",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let cal: serde_json::Value =
        serde_json::from_slice(&read(&out.join("left/calibration.json"))).unwrap();
    let inputs = &cal["provenance"]["inputs"];
    assert_eq!(inputs[0]["path"], "data/opencv-stereo-640x480/stereo.mcap");
    assert_eq!(inputs[0]["sha256"].as_str().unwrap().len(), 64);
    assert!(cal["provenance"]["pipeline_text"]
        .as_str()
        .unwrap()
        .contains("[pipeline]"));
}

const OPENCV_CHECK: &str = r#"
import json, sys, numpy as np, cv2
out = sys.argv[1]
def node(fs, k):
    n = fs.getNode(k)
    assert not n.empty(), k
    return n
worst = {}
for cam in ["left", "right"]:
    cal = json.load(open(f"{out}/{cam}/calibration.json"))
    fs = cv2.FileStorage(f"{out}/{cam}/opencv.yaml", cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    K = node(fs, "camera_matrix").mat(); D = node(fs, "distortion_coefficients").mat()
    assert K.shape == (3, 3) and K.dtype == np.float64, K
    assert (K == np.array(cal["camera_matrix"])).all(), (K, cal["camera_matrix"])
    assert (D.ravel() == np.array(cal["distortion"])).all(), (D, cal["distortion"])
    assert int(node(fs, "image_width").real()) == cal["image_size"][0]
    assert int(node(fs, "image_height").real()) == cal["image_size"][1]
    assert node(fs, "avg_reprojection_error").real() == cal["rms_px"]
fs = cv2.FileStorage(f"{out}/opencv.yaml", cv2.FILE_STORAGE_READ)
m = {k: node(fs, k).mat() for k in ["M1", "D1", "M2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"]}
summary = json.load(open(f"{out}/summary.json"))
e = [e for e in summary["extrinsics"] if e["method"] == "stereo"][0]
right_from_left = np.linalg.inv(np.array(e["matrix"]))
assert np.abs(m["R"] - right_from_left[:3, :3]).max() < 1e-15
assert np.abs(m["T"].ravel() - right_from_left[:3, 3]).max() < 1e-15
size = (int(node(fs, "image_width").real()), int(node(fs, "image_height").real()))
for alpha_name, kw in [("default", {})]:
    cv = cv2.stereoRectify(m["M1"], m["D1"], m["M2"], m["D2"], size, m["R"], m["T"], **kw)
    for name, ref in zip(["R1", "R2", "P1", "P2", "Q"], cv[:5]):
        d = float(np.abs(m[name] - ref).max())
        rel = d / float(np.abs(ref).max())
        worst[name] = rel
        assert rel < 1e-12, (name, d, m[name], ref)
print("stereoRectify max relative difference to cv2:", {k: f"{v:.1e}" for k, v in worst.items()})
"#;

#[test]
fn opencv_reads_our_files_and_stereo_rectify_matches_cv2() {
    let Some(py) = python() else { return };
    run_python(&py, OPENCV_CHECK, &[stereo_result()]);
}

const ROS_KALIBR_CHECK: &str = r#"
import json, sys, yaml
out = sys.argv[1]
keys = ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
        "distortion_coefficients", "rectification_matrix", "projection_matrix"]
for cam, which in [("left", "R1"), ("right", "R2")]:
    cal = json.load(open(f"{out}/{cam}/calibration.json"))
    doc = yaml.safe_load(open(f"{out}/{cam}/camera_info.yaml"))
    assert list(doc) == keys, list(doc)
    assert doc["camera_name"] == cam and doc["distortion_model"] == "plumb_bob"
    for k, shape in [("camera_matrix", (3, 3)), ("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4)),
                     ("distortion_coefficients", (1, 5))]:
        assert (doc[k]["rows"], doc[k]["cols"]) == shape, k
        assert len(doc[k]["data"]) == shape[0] * shape[1], k
        assert all(type(v) is float for v in doc[k]["data"]), (k, doc[k]["data"])
    assert doc["camera_matrix"]["data"] == sum(cal["camera_matrix"], [])
    assert doc["distortion_coefficients"]["data"] == cal["distortion"]
chain = yaml.safe_load(open(f"{out}/kalibr.yaml"))
assert list(chain) == ["cam0", "cam1"], list(chain)
for c in chain.values():
    assert c["camera_model"] == "pinhole" and c["distortion_model"] == "radtan"
    assert len(c["intrinsics"]) == 4 and len(c["distortion_coeffs"]) == 4 and c["resolution"] == [640, 480]
t = chain["cam1"]["T_cn_cnm1"]
assert len(t) == 4 and all(len(r) == 4 and all(type(v) is float for v in r) for r in t)
assert t[3] == [0.0, 0.0, 0.0, 1.0]
print("ROS camera_info and Kalibr camchain parse with PyYAML to the documented keys")
"#;

#[test]
fn pyyaml_reads_the_ros_and_kalibr_files() {
    let Some(py) = python() else { return };
    run_python(&py, ROS_KALIBR_CHECK, &[stereo_result()]);
}

const FISHEYE_CHECK: &str = r#"
import sys, numpy as np, cv2
fs = cv2.FileStorage(sys.argv[1], cv2.FILE_STORAGE_READ)
m = {k: fs.getNode(k).mat() for k in ["M1", "D1", "M2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"]}
size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
if fs.getNode("model").string() == "kb4":
    cv = cv2.fisheye.stereoRectify(m["M1"], m["D1"], m["M2"], m["D2"], size, m["R"], m["T"], flags=cv2.CALIB_ZERO_DISPARITY)
else:
    cv = cv2.stereoRectify(m["M1"], m["D1"], m["M2"], m["D2"], size, m["R"], m["T"])
worst = {}
for name, ref in zip(["R1", "R2", "P1", "P2", "Q"], cv[:5]):
    rel = float(np.abs(m[name] - ref).max()) / float(np.abs(ref).max())
    worst[name] = rel
    assert rel < 1e-12, (name, m[name], ref)
print(fs.getNode("model").string(), "stereoRectify max relative difference to cv2:", {k: f"{v:.1e}" for k, v in worst.items()})
"#;

/// brown8 and kb4 pairs (the bundled result's geometry, their own lenses)
/// through `rigcal export --format opencv` of a converted result.
#[test]
fn brown8_and_kb4_pairs_rectify_as_cv2_does() {
    let Some(py) = python() else { return };
    let sb = Sandbox::new("fmt_models");
    let src = stereo_result();
    for (model, left, right) in [
        (
            "brown8",
            "[-0.12, 0.3, 0.001, -0.0002, 0.05, 0.15, 0.2, 0.04]",
            "[-0.1, 0.25, 0.0005, 0.0001, -0.02, 0.12, 0.1, 0.02]",
        ),
        (
            "kb4",
            "[0.021, -0.0102, 0.0031, -0.00047]",
            "[0.018, -0.009, 0.002, -0.0003]",
        ),
    ] {
        let dir = sb.path(model);
        for (cam, dist) in [("left", left), ("right", right)] {
            let text = String::from_utf8(read(&src.join(cam).join("calibration.json"))).unwrap();
            let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
            v["model"] = model.into();
            v["distortion"] = serde_json::from_str(dist).unwrap();
            std::fs::create_dir_all(dir.join(cam)).unwrap();
            std::fs::write(dir.join(cam).join("calibration.json"), v.to_string()).unwrap();
        }
        std::fs::copy(src.join("summary.json"), dir.join("summary.json")).unwrap();
        let out = sb.path(&format!("{model}-opencv"));
        let o = sb.run(
            &[
                "export",
                "--format",
                "opencv",
                dir.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            T,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        run_python(&py, FISHEYE_CHECK, &[&out.join("opencv.yaml")]);
    }
}

#[test]
fn export_converts_between_the_formats() {
    let sb = Sandbox::new("fmt_export");
    let src = stereo_result();
    let run = |args: &[&str]| {
        let o = sb.run(args, T);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // Default --out: export-<format> inside the result directory.
    let copy = sb.path("copy");
    for f in ["left", "right"] {
        std::fs::create_dir_all(copy.join(f)).unwrap();
        std::fs::copy(
            src.join(f).join("calibration.json"),
            copy.join(f).join("calibration.json"),
        )
        .unwrap();
    }
    std::fs::copy(src.join("summary.json"), copy.join("summary.json")).unwrap();
    run(&["export", "--format", "ros", copy.to_str().unwrap()]);
    assert!(
        read(&copy.join("export-ros/right/camera_info.yaml"))
            == read(&src.join("right/camera_info.yaml")),
        "export gives what the run wrote"
    );
    // Kalibr camchain -> JSON -> OpenCV: the stereo file is the run's own.
    let json = sb.path("json");
    run(&[
        "export",
        "--format",
        "json",
        src.join("kalibr.yaml").to_str().unwrap(),
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(json.join("left/calibration.json").is_file() && json.join("summary.json").is_file());
    let opencv = sb.path("opencv");
    run(&[
        "export",
        "--format",
        "opencv",
        src.join("opencv.yaml").to_str().unwrap(),
        "--out",
        opencv.to_str().unwrap(),
    ]);
    // R, T went through the stereo entry (left_from_right) and back: equal
    // to 1e-12 (the round-trip tests), not to the last bit.
    assert!(opencv.join("opencv.yaml").is_file());
    // One camera's calibration.json -> its mono opencv.yaml.
    let mono = sb.path("mono");
    run(&[
        "export",
        "--format",
        "opencv",
        src.join("left/calibration.json").to_str().unwrap(),
        "--out",
        mono.to_str().unwrap(),
    ]);
    assert_eq!(
        read(&mono.join("opencv.yaml")),
        read(&src.join("left/opencv.yaml"))
    );
}

#[test]
fn export_names_a_bad_file_and_never_panics() {
    let sb = Sandbox::new("fmt_bad");
    for (name, text) in [
        (
            "broken.yaml",
            "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: [\n",
        ),
        ("wrong.yaml", "name: not a calibration\n"),
        ("notes.txt", "hello\n"),
        ("calibration.json", "{\"model\": 3}"),
    ] {
        let p = sb.path(name);
        std::fs::write(&p, text).unwrap();
        let o = sb.run(&["export", "--format", "ros", p.to_str().unwrap()], T);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {err}");
        assert!(
            err.contains(name),
            "{name}: the error names the file: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    let o = sb.run(
        &[
            "export",
            "--format",
            "ros",
            sb.path("missing.yaml").to_str().unwrap(),
        ],
        T,
    );
    assert!(stderr(&o).contains("missing.yaml"), "{}", stderr(&o));
}

//! Every format written and read back gives the same parameters (to 1e-12
//! relative; in fact bit for bit where no transform is inverted), and bad
//! files are errors that name them.

use std::path::Path;

use nalgebra::{Isometry3, Vector3};
use rigcal_export::{
    files, json, read_result, rectify, render_kalibr, render_opencv_mono, render_opencv_stereo,
    render_ros, write_derived_files, CameraResult, ExportError, Format, Layout, ResultSet,
    StereoPair,
};
use rigcal_math::Camera;
use rigcal_report::extrinsics::matrix_of;

fn cam(id: &str, c: Camera) -> CameraResult {
    CameraResult {
        id: id.into(),
        camera: c,
        image_size: [640, 480],
        rms_px: Some(0.2081234567),
    }
}

fn brown5(id: &str, k3: f64) -> CameraResult {
    cam(
        id,
        Camera::brown5(
            532.80123456789,
            532.9187,
            342.4872,
            233.9035,
            [-0.28106, 0.0930, 0.00122, -0.000287, k3],
        ),
    )
}

fn brown8(id: &str) -> CameraResult {
    cam(
        id,
        Camera::brown8(
            531.1,
            530.7,
            341.2,
            234.4,
            [-0.1, 0.2, 0.001, -0.0002, 0.03, 0.2, 0.1, 0.05],
        ),
    )
}

fn kb4(id: &str) -> CameraResult {
    cam(
        id,
        Camera::kb4(
            402.5,
            401.25,
            318.0,
            243.5,
            [0.021, -0.0102, 0.0031, -0.00047],
        ),
    )
}

fn pair(left: &str, right: &str, x: f64) -> StereoPair {
    // left_from_right: the right camera `x` metres along the left's x axis.
    let t = Isometry3::new(
        Vector3::new(x, -0.00078, 0.00065),
        Vector3::new(-0.0065, -0.004, 0.0035),
    );
    StereoPair {
        left: left.into(),
        right: right.into(),
        left_from_right: matrix_of(&t),
    }
}

fn close(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-12 * scale.max(a.abs()).max(b.abs())
}

fn same_camera(a: &CameraResult, b: &CameraResult) {
    assert_eq!(a.id, b.id);
    assert_eq!(a.image_size, b.image_size);
    assert_eq!(a.camera.model, b.camera.model);
    let (pa, pb) = (a.camera.params(), b.camera.params());
    assert_eq!(pa.len(), pb.len());
    for (x, y) in pa.iter().zip(&pb) {
        assert!(close(*x, *y, 0.0), "{}: {x} vs {y}", a.id);
    }
}

fn same_pair(a: &StereoPair, b: &StereoPair) {
    assert_eq!((&a.left, &a.right), (&b.left, &b.right));
    for r in 0..4 {
        for c in 0..4 {
            let (x, y) = (a.left_from_right[r][c], b.left_from_right[r][c]);
            // Relative to the column's scale: a rotation entry to 1, a
            // translation to the baseline.
            let scale = if c == 3 {
                a.left_from_right[0][3].abs()
            } else {
                1.0
            };
            assert!(close(x, y, scale), "[{r}][{c}]: {x} vs {y}");
        }
    }
}

fn read_text(dir: &Path, name: &str, text: &str) -> (ResultSet, Format) {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    read_result(&p).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

#[test]
fn opencv_mono_round_trips_every_model() {
    let dir = tempfile::tempdir().unwrap();
    for c in [brown5("left", 0.0123), brown8("left"), kb4("left")] {
        let (set, format) = read_text(dir.path(), "opencv.yaml", &render_opencv_mono(&c));
        assert_eq!(format, Format::Opencv);
        same_camera(&set.cameras[0], &c);
        assert_eq!(set.cameras[0].rms_px, c.rms_px);
    }
}

#[test]
fn opencv_stereo_round_trips_cameras_and_transform() {
    let dir = tempfile::tempdir().unwrap();
    for (l, r) in [
        (brown5("left", 0.01), brown5("right", -0.02)),
        (brown8("left"), brown8("right")),
        (kb4("left"), kb4("right")),
    ] {
        let p = pair("left", "right", 0.0998);
        let rect = rectify(&l, &r, &p).unwrap();
        let (set, _) = read_text(
            dir.path(),
            "stereo.yaml",
            &render_opencv_stereo(&l, &r, &p, &rect),
        );
        same_camera(&set.cameras[0], &l);
        same_camera(&set.cameras[1], &r);
        same_pair(&set.pairs[0], &p);
    }
}

#[test]
fn ros_round_trips_every_model() {
    let dir = tempfile::tempdir().unwrap();
    for c in [brown5("left", 0.0123), brown8("left"), kb4("left")] {
        let (set, format) = read_text(dir.path(), "camera_info.yaml", &render_ros(&c, None));
        assert_eq!(format, Format::Ros);
        same_camera(&set.cameras[0], &c);
    }
}

#[test]
fn ros_carries_the_pairs_rectification() {
    let (l, r) = (brown5("left", 0.0), brown5("right", 0.0));
    let p = pair("left", "right", 0.0998);
    let rect = rectify(&l, &r, &p).unwrap();
    let text = render_ros(&r, Some(&(rect.r2, rect.p2)));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera_info.yaml");
    std::fs::write(&path, &text).unwrap();
    let doc = yaml_rust2::YamlLoader::load_from_str(&text)
        .unwrap()
        .remove(0);
    let (_, extras) = rigcal_export::ros::read_with_extras(&path, &doc).unwrap();
    assert_eq!(extras.rectification, rect.r2);
    assert_eq!(extras.projection, rect.p2);
}

#[test]
fn kalibr_round_trips_what_it_can_hold() {
    let dir = tempfile::tempdir().unwrap();
    for c in [brown5("left", 0.0), kb4("left")] {
        let (text, warnings) = render_kalibr(std::slice::from_ref(&c), &[]);
        assert!(warnings.is_empty(), "{warnings:?}");
        let (set, format) = read_text(dir.path(), "kalibr.yaml", &text);
        assert_eq!(format, Format::Kalibr);
        same_camera(&set.cameras[0], &c);
    }
    // A three-camera chain: a reference with two stereo partners.
    let cams = [
        brown5("rgb", 0.0),
        brown5("ir_left", 0.0),
        brown5("ir_right", 0.0),
    ];
    let pairs = [
        pair("rgb", "ir_left", 0.025),
        pair("rgb", "ir_right", 0.075),
    ];
    let (text, _) = render_kalibr(&cams, &pairs);
    let (set, _) = read_text(dir.path(), "kalibr.yaml", &text);
    for (a, b) in set.cameras.iter().zip(&cams) {
        same_camera(a, b);
    }
    same_pair(&set.pairs[0], &pairs[0]);
    // cam1 -> cam2 read back, composed with cam0 -> cam1, is rgb -> ir_right.
    let m = |p: &StereoPair| nalgebra::Matrix4::from_fn(|r, c| p.left_from_right[r][c]);
    let composed = m(&set.pairs[0]) * m(&set.pairs[1]);
    let expected = m(&pairs[1]);
    assert!(
        (composed - expected).abs().max() < 1e-15,
        "{composed} vs {expected}"
    );
}

#[test]
fn kalibr_says_what_it_leaves_out() {
    let (text, warnings) = render_kalibr(&[brown5("left", 0.05)], &[]);
    assert!(warnings[0].contains("k3"), "{warnings:?}");
    assert!(text.contains("# k3 = 0.05 left out"), "{text}");
    let (text, warnings) = render_kalibr(&[brown8("left")], &[]);
    assert!(warnings[0].contains("brown8"), "{warnings:?}");
    assert!(text.contains("# brown8"), "{text}");
}

#[test]
fn json_round_trips_through_a_minimal_file() {
    let dir = tempfile::tempdir().unwrap();
    for c in [brown5("left", 0.0123), brown8("left"), kb4("left")] {
        let f = json::minimal_file(&c, None);
        let (set, format) = read_text(dir.path(), "calibration.json", &f.to_json());
        assert_eq!(format, Format::Json);
        same_camera(&set.cameras[0], &c);
    }
}

#[test]
fn a_result_directory_has_every_file_and_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let set = ResultSet {
        cameras: vec![brown5("left", 0.01), brown5("right", 0.02)],
        pairs: vec![pair("left", "right", 0.0998)],
    };
    // The JSON a run writes first, then the derived files.
    for c in &set.cameras {
        let mut f = json::minimal_file(c, None);
        f.extrinsics = if c.id == "right" {
            vec![set.pairs[0].entry("test")]
        } else {
            vec![]
        };
        rigcal_report::write_atomic(
            &dir.path().join(&c.id).join(files::CALIBRATION),
            f.to_json().as_bytes(),
        )
        .unwrap();
    }
    let report = write_derived_files(dir.path(), &set, Layout::PerCamera);
    assert!(report.failed.is_empty(), "{:?}", report.failures());
    let mut names: Vec<String> = report
        .written
        .iter()
        .map(|p| p.strip_prefix(dir.path()).unwrap().display().to_string())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "kalibr.yaml",
            "left/camera_info.yaml",
            "left/kalibr.yaml",
            "left/opencv.yaml",
            "left/report.html",
            "opencv.yaml",
            "report.html",
            "right/camera_info.yaml",
            "right/kalibr.yaml",
            "right/opencv.yaml",
            "right/report.html"
        ]
    );
    let (back, _) = read_result(dir.path()).unwrap();
    same_pair(&back.pairs[0], &set.pairs[0]);
    let (stereo, _) = read_result(&dir.path().join("opencv.yaml")).unwrap();
    same_pair(&stereo.pairs[0], &set.pairs[0]);
    let (chain, _) = read_result(&dir.path().join("kalibr.yaml")).unwrap();
    same_pair(&chain.pairs[0], &set.pairs[0]);
}

#[test]
fn a_derived_file_that_cannot_be_written_is_named_and_the_rest_still_written() {
    let dir = tempfile::tempdir().unwrap();
    let set = ResultSet {
        cameras: vec![brown5("left", 0.0)],
        pairs: vec![],
    };
    // A directory where the file should go.
    std::fs::create_dir_all(dir.path().join(files::ROS).join("x")).unwrap();
    let report = write_derived_files(dir.path(), &set, Layout::Single);
    assert_eq!(report.failed.len(), 1);
    assert!(
        report.failures()[0].contains("camera_info.yaml"),
        "{:?}",
        report.failures()
    );
    assert_eq!(report.written.len(), 2);
}

fn error_of(name: &str, text: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    let e: ExportError = read_result(&p).unwrap_err();
    let s = e.to_string();
    assert!(s.contains(name), "the error names the file: {s}");
    s
}

#[test]
fn bad_files_are_errors_that_name_them() {
    let s = error_of("broken.yaml", b"camera_matrix: [1, 2\nimage_width: :\n");
    assert!(s.contains("not valid YAML"), "{s}");
    let s = error_of("other.yaml", b"foo: 1\nbar: [1, 2]\n");
    assert!(s.contains("not a result rigcal reads"), "{s}");
    let s = error_of("short.yaml", b"%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.0, 0.0 ]\n");
    assert!(s.contains("camera_matrix"), "{s}");
    let s = error_of("ros.yaml", b"image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 0, 1, 0, 1, 1, 0, 0, 1]}\ndistortion_model: fisheye9\ndistortion_coefficients: {rows: 1, cols: 1, data: [0]}\nrectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\nprojection_matrix: {rows: 3, cols: 4, data: [1, 0, 1, 0, 0, 1, 1, 0, 0, 0, 1, 0]}\n");
    assert!(s.contains("fisheye9"), "{s}");
    let s = error_of("image.png", &[0x89, b'P', b'N', b'G', 0xff, 0xfe, 0]);
    assert!(s.contains("not a text file"), "{s}");
    let s = error_of("calibration.json", b"{\"model\": \"brown5\"");
    assert!(s.contains("not valid JSON"), "{s}");
    let s = error_of("summary.json", b"{\"extrinsics\": []}");
    assert!(s.contains("summary"), "{s}");
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing.yaml");
    assert!(read_result(&missing)
        .unwrap_err()
        .to_string()
        .contains("nothing.yaml"));
    let e = read_result(dir.path()).unwrap_err().to_string();
    assert!(e.contains("holds no calibration.json"), "{e}");
}

//! OpenCV FileStorage YAML, as `cv::FileStorage` writes it (`%YAML:1.0`,
//! matrices as `!!opencv-matrix` with `rows`, `cols`, `dt: d`, `data`).
//!
//! Mono (a camera's `opencv.yaml`), the keys of OpenCV's calibration
//! sample plus rigcal's own:
//!
//! ```text
//! camera_name, model (brown5 | brown8 | kb4), distortion_model (ROS name),
//! image_width, image_height, camera_matrix (3x3), distortion_coefficients
//! (1xN, OpenCV order; kb4: the 4 cv2.fisheye coefficients),
//! avg_reprojection_error (pixels; absent when unknown)
//! ```
//!
//! Stereo (the pair's `opencv.yaml` at the top of a result): the keys of
//! OpenCV's `stereo_calib` sample, `M1 D1 M2 D2` (left, right intrinsics),
//! `R T` (`right_from_left`: left-camera points into the right camera;
//! `T` in metres) and `R1 R2 P1 P2 Q` exactly as `cv2.stereoRectify` gives
//! them with its defaults (`cv2.fisheye.stereoRectify` with
//! `balance = 0` for kb4), plus `camera_name_1`, `camera_name_2`, `model`,
//! `distortion_model`, `image_width`, `image_height`,
//! `avg_reprojection_error_1` / `_2`.
//!
//! ```python
//! fs = cv2.FileStorage("opencv.yaml", cv2.FILE_STORAGE_READ)
//! K = fs.getNode("camera_matrix").mat()
//! ```

use std::fmt::Write;
use std::path::Path;

use nalgebra::{DMatrix, Matrix3, Vector3};
use rigcal_math::stereo::StereoRectification;
use rigcal_math::CameraModel;
use yaml_rust2::Yaml;

use crate::yaml::{float, quoted, Doc};
use crate::{camera_result, CameraResult, ExportError, ResultSet, StereoPair};

/// The first line of every OpenCV FileStorage YAML.
pub const HEADER: &str = "%YAML:1.0";

/// Whether `text` is an OpenCV FileStorage YAML (its first line).
pub fn is_opencv(text: &str) -> bool {
    text.trim_start_matches('\u{feff}')
        .lines()
        .next()
        .is_some_and(|l| l.trim_end() == HEADER)
}

fn matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    let items: Vec<String> = data.iter().map(|v| float(*v)).collect();
    let _ = write!(
        out,
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        items.join(", ")
    );
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|r| (0..m.ncols()).map(move |c| (r, c)))
        .map(|(r, c)| m[(r, c)])
        .collect()
}

fn dyn_of<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_fn(R, C, |r, c| m[(r, c)])
}

fn camera_matrix(cam: &CameraResult) -> Vec<f64> {
    cam.camera_matrix().iter().flatten().copied().collect()
}

/// A camera's `opencv.yaml`.
pub fn render_opencv_mono(cam: &CameraResult) -> String {
    let model = cam.camera.model;
    let mut out = format!("{HEADER}\n---\n");
    let _ = writeln!(out, "camera_name: {}", quoted(&cam.id));
    let _ = writeln!(out, "model: {}", quoted(model.name()));
    let _ = writeln!(
        out,
        "distortion_model: {}",
        quoted(model.ros_distortion_model())
    );
    let _ = writeln!(out, "image_width: {}", cam.image_size[0]);
    let _ = writeln!(out, "image_height: {}", cam.image_size[1]);
    matrix(&mut out, "camera_matrix", 3, 3, &camera_matrix(cam));
    let d = cam.camera.distortion_coefficients();
    matrix(&mut out, "distortion_coefficients", 1, d.len(), d);
    if let Some(rms) = cam.rms_px {
        let _ = writeln!(out, "avg_reprojection_error: {}", float(rms));
    }
    out
}

/// The pair's stereo `opencv.yaml`; `rect` is [`crate::rectify`]'s.
pub fn render_opencv_stereo(
    left: &CameraResult,
    right: &CameraResult,
    pair: &StereoPair,
    rect: &StereoRectification,
) -> String {
    let model = left.camera.model;
    let mut out = format!("{HEADER}\n---\n");
    let _ = writeln!(out, "camera_name_1: {}", quoted(&left.id));
    let _ = writeln!(out, "camera_name_2: {}", quoted(&right.id));
    let _ = writeln!(out, "model: {}", quoted(model.name()));
    let _ = writeln!(
        out,
        "distortion_model: {}",
        quoted(model.ros_distortion_model())
    );
    let _ = writeln!(out, "image_width: {}", left.image_size[0]);
    let _ = writeln!(out, "image_height: {}", left.image_size[1]);
    for (n, cam) in [(1, left), (2, right)] {
        matrix(&mut out, &format!("M{n}"), 3, 3, &camera_matrix(cam));
        let d = cam.camera.distortion_coefficients();
        matrix(&mut out, &format!("D{n}"), 1, d.len(), d);
    }
    let (r, t) = pair.opencv_r_t();
    matrix(&mut out, "R", 3, 3, &row_major(&dyn_of(&r)));
    matrix(&mut out, "T", 3, 1, t.as_slice());
    matrix(&mut out, "R1", 3, 3, &row_major(&dyn_of(&rect.r1)));
    matrix(&mut out, "R2", 3, 3, &row_major(&dyn_of(&rect.r2)));
    matrix(&mut out, "P1", 3, 4, &row_major(&dyn_of(&rect.p1)));
    matrix(&mut out, "P2", 3, 4, &row_major(&dyn_of(&rect.p2)));
    matrix(&mut out, "Q", 4, 4, &row_major(&dyn_of(&rect.q)));
    for (n, cam) in [(1, left), (2, right)] {
        if let Some(rms) = cam.rms_px {
            let _ = writeln!(out, "avg_reprojection_error_{n}: {}", float(rms));
        }
    }
    out
}

/// The model of a file: its `model` key, else from the distortion count
/// (4: kb4, 5: brown5, 8: brown8).
fn model_of(doc: &Doc, map: &Yaml, dist_len: usize) -> Result<CameraModel, ExportError> {
    if let Some(name) = map["model"].as_str() {
        return CameraModel::from_name(name).ok_or_else(|| {
            ExportError::format(doc.path, format!("unknown camera model `{name}`"))
        });
    }
    match dist_len {
        4 => Ok(CameraModel::KannalaBrandt4),
        5 => Ok(CameraModel::Brown5),
        8 => Ok(CameraModel::Brown8),
        n => Err(ExportError::format(
            doc.path,
            format!("{n} distortion coefficients match no model rigcal has (4, 5 or 8)"),
        )),
    }
}

fn k_of(data: &[f64]) -> [[f64; 3]; 3] {
    [
        [data[0], data[1], data[2]],
        [data[3], data[4], data[5]],
        [data[6], data[7], data[8]],
    ]
}

fn camera(
    doc: &Doc,
    map: &Yaml,
    id: String,
    k_key: &str,
    d_key: &str,
    rms_key: &str,
) -> Result<CameraResult, ExportError> {
    let (_, _, k) = doc.matrix(map, k_key, Some((3, 3)))?;
    let (rows, cols, d) = doc.matrix(map, d_key, None)?;
    if rows != 1 && cols != 1 {
        return Err(ExportError::format(
            doc.path,
            format!("`{d_key}` is {rows}x{cols}, not a vector"),
        ));
    }
    let model = model_of(doc, map, d.len())?;
    let size = [
        doc.uint(map, "image_width")?,
        doc.uint(map, "image_height")?,
    ];
    let rms = crate::yaml::number(&map[rms_key]);
    camera_result(doc.path, id, model, &k_of(&k), &d, size, rms)
}

/// Reads a mono or stereo `opencv.yaml` (as written here; a file OpenCV's
/// calibration sample wrote reads too, with `camera` as the camera id).
pub fn read(path: &Path, text: &str) -> Result<ResultSet, ExportError> {
    // yaml-rust2 speaks YAML 1.2: OpenCV's `%YAML:1.0` directive is not
    // one. The line is dropped (kept empty, so line numbers in errors
    // still match); its `!!opencv-matrix` tags are ignored on read.
    let body: String = text
        .trim_start_matches('\u{feff}')
        .lines()
        .enumerate()
        .map(|(i, l)| if i == 0 { "" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    let map = crate::yaml::parse(path, &body)?;
    if map.as_hash().is_none() {
        return Err(ExportError::format(path, "the document is not a mapping"));
    }
    let doc = Doc { path };
    let name = |key: &str, default: &str| {
        map[key]
            .as_str()
            .map_or_else(|| default.to_string(), str::to_string)
    };
    if !matches!(map["M1"], Yaml::BadValue) {
        let left = camera(
            &doc,
            &map,
            name("camera_name_1", "left"),
            "M1",
            "D1",
            "avg_reprojection_error_1",
        )?;
        let right = camera(
            &doc,
            &map,
            name("camera_name_2", "right"),
            "M2",
            "D2",
            "avg_reprojection_error_2",
        )?;
        if left.camera.model != right.camera.model {
            return Err(ExportError::format(
                path,
                "`D1` and `D2` are of different models",
            ));
        }
        let (_, _, r) = doc.matrix(&map, "R", Some((3, 3)))?;
        let (rows, cols, t) = doc.matrix(&map, "T", None)?;
        if rows * cols != 3 {
            return Err(ExportError::format(path, "`T` is not a 3-vector"));
        }
        let r = Matrix3::from_row_slice(&r);
        let t = Vector3::new(t[0], t[1], t[2]);
        let pair = StereoPair::from_opencv(left.id.clone(), right.id.clone(), &r, &t);
        return Ok(ResultSet {
            cameras: vec![left, right],
            pairs: vec![pair],
        });
    }
    let cam = camera(
        &doc,
        &map,
        name("camera_name", "camera"),
        "camera_matrix",
        "distortion_coefficients",
        "avg_reprojection_error",
    )?;
    Ok(ResultSet {
        cameras: vec![cam],
        pairs: Vec::new(),
    })
}

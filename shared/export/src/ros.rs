//! ROS `camera_info` YAML, as `camera_calibration_parsers` writes it
//! (what `camera_info_manager` loads and publishes as
//! `sensor_msgs/CameraInfo`):
//!
//! ```yaml
//! image_width: 640
//! image_height: 480
//! camera_name: left
//! camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
//! distortion_model: plumb_bob        # rational_polynomial (brown8), equidistant (kb4)
//! distortion_coefficients: {rows: 1, cols: N, data: [...]}
//! rectification_matrix: {rows: 3, cols: 3, data: [...]}
//! projection_matrix: {rows: 3, cols: 4, data: [...]}
//! ```
//!
//! (written in block style, each matrix as `rows`, `cols`, `data`). A
//! camera of a stereo pair carries the pair's rectification, `R1`/`P1`
//! for the left camera and `R2`/`P2` for the right, as `cv2.stereoRectify`
//! gives them (what ROS' stereo calibrator writes); a camera alone has the
//! identity rectification and `P = [K | 0]` (the rectified image keeps the
//! camera matrix).

use std::fmt::Write;
use std::path::Path;

use nalgebra::{Matrix3, Matrix3x4};
use rigcal_math::CameraModel;
use yaml_rust2::Yaml;

use crate::yaml::{float_list, Doc};
use crate::{camera_result, CameraResult, ExportError, ResultSet};

/// The top-level keys of a camera_info YAML, in the order written.
pub const KEYS: [&str; 8] = [
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
];

/// Whether a parsed document looks like a camera_info YAML.
pub fn is_ros(doc: &Yaml) -> bool {
    ["camera_matrix", "distortion_model", "projection_matrix"]
        .iter()
        .all(|k| !matches!(doc[*k], Yaml::BadValue))
}

fn matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    let _ = write!(
        out,
        "{key}:\n  rows: {rows}\n  cols: {cols}\n  data: {}\n",
        float_list(data)
    );
}

/// ROS camera names are plain words; anything else is quoted.
fn name(id: &str) -> String {
    if !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && id.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
    {
        id.to_string()
    } else {
        crate::yaml::quoted(id)
    }
}

/// A camera's `camera_info.yaml`; `stereo` is its `(R, P)` from the
/// pair's rectification (`R1, P1` for the left camera, `R2, P2` for the
/// right), `None` for a camera alone.
pub fn render_ros(cam: &CameraResult, stereo: Option<&(Matrix3<f64>, Matrix3x4<f64>)>) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "image_width: {}", cam.image_size[0]);
    let _ = writeln!(out, "image_height: {}", cam.image_size[1]);
    let _ = writeln!(out, "camera_name: {}", name(&cam.id));
    let k: Vec<f64> = cam.camera_matrix().iter().flatten().copied().collect();
    matrix(&mut out, "camera_matrix", 3, 3, &k);
    let _ = writeln!(
        out,
        "distortion_model: {}",
        cam.camera.model.ros_distortion_model()
    );
    let d = cam.camera.distortion_coefficients();
    matrix(&mut out, "distortion_coefficients", 1, d.len(), d);
    let (r, p) = match stereo {
        Some((r, p)) => (*r, *p),
        None => {
            let mut p = Matrix3x4::zeros();
            p.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::from_fn(|i, j| k[i * 3 + j]));
            (Matrix3::identity(), p)
        }
    };
    let r: Vec<f64> = (0..3)
        .flat_map(|i| (0..3).map(move |j| r[(i, j)]))
        .collect();
    let p: Vec<f64> = (0..3)
        .flat_map(|i| (0..4).map(move |j| p[(i, j)]))
        .collect();
    matrix(&mut out, "rectification_matrix", 3, 3, &r);
    matrix(&mut out, "projection_matrix", 3, 4, &p);
    out
}

/// What [`read`] gives besides the camera: the file's rectification and
/// projection matrices.
#[derive(Debug, Clone, PartialEq)]
pub struct RosExtras {
    /// `rectification_matrix`.
    pub rectification: Matrix3<f64>,
    /// `projection_matrix`.
    pub projection: Matrix3x4<f64>,
}

/// Reads a camera_info YAML: the camera, and its R and P.
pub fn read_with_extras(path: &Path, map: &Yaml) -> Result<(CameraResult, RosExtras), ExportError> {
    let doc = Doc { path };
    let model_name = doc.string(map, "distortion_model")?;
    let model = [
        CameraModel::Brown5,
        CameraModel::Brown8,
        CameraModel::KannalaBrandt4,
    ]
    .into_iter()
    .find(|m| m.ros_distortion_model() == model_name)
    .ok_or_else(|| {
        ExportError::format(
            path,
            format!("distortion_model `{model_name}` is none of plumb_bob, rational_polynomial, equidistant"),
        )
    })?;
    let (_, _, k) = doc.matrix(map, "camera_matrix", Some((3, 3)))?;
    let (_, _, d) = doc.matrix(map, "distortion_coefficients", None)?;
    let (_, _, r) = doc.matrix(map, "rectification_matrix", Some((3, 3)))?;
    let (_, _, p) = doc.matrix(map, "projection_matrix", Some((3, 4)))?;
    let id = match &map["camera_name"] {
        Yaml::String(s) => s.clone(),
        Yaml::BadValue | Yaml::Null => "camera".into(),
        other => {
            return Err(ExportError::format(
                path,
                format!("`camera_name` is not a string: {other:?}"),
            ))
        }
    };
    let size = [
        doc.uint(map, "image_width")?,
        doc.uint(map, "image_height")?,
    ];
    let kk = [[k[0], k[1], k[2]], [k[3], k[4], k[5]], [k[6], k[7], k[8]]];
    let cam = camera_result(path, id, model, &kk, &d, size, None)?;
    Ok((
        cam,
        RosExtras {
            rectification: Matrix3::from_row_slice(&r),
            projection: Matrix3x4::from_row_slice(&p),
        },
    ))
}

/// Reads a camera_info YAML into the model (one camera; the file's R and
/// P are derived data and not kept, see [`read_with_extras`]).
pub fn read(path: &Path, map: &Yaml) -> Result<ResultSet, ExportError> {
    let (cam, _) = read_with_extras(path, map)?;
    Ok(ResultSet {
        cameras: vec![cam],
        pairs: Vec::new(),
    })
}

//! rigcal's result in other tools' formats, and the one function that
//! writes a result directory.
//!
//! Contract: every file here is computed from one result model, a
//! [`ResultSet`]: each camera's intrinsics (from its `calibration.json`)
//! and the `stereo` extrinsic entries between them. The formats:
//!
//! * [`opencv`]: OpenCV FileStorage YAML (`%YAML:1.0`, `!!opencv-matrix`),
//!   mono (`camera_matrix`, `distortion_coefficients`, ...) or a stereo
//!   pair (`M1 D1 M2 D2 R T R1 R2 P1 P2 Q`, rectified as
//!   `cv2.stereoRectify` does with its defaults).
//! * [`ros`]: ROS `camera_info` YAML, as `camera_calibration_parsers`
//!   writes it, with the pair's rectification when the camera has one.
//! * [`kalibr`]: a Kalibr camchain (`cam0`, `cam1`, ... with `T_cn_cnm1`).
//! * [`json`]: calibration.json itself, as read, or a minimal one made from
//!   another format.
//!
//! Each has a writer (`render_*`, text plus warnings for what the format
//! cannot hold) and a reader; [`read_result`] reads any of them (or a
//! result directory), [`write_result_files`] writes a whole result
//! directory and [`write_derived_files`] every format beside
//! calibration.json. The key design decision: YAML is written by hand
//! (OpenCV's dialect is not what a YAML emitter writes, and numbers must
//! read back bit-exact in OpenCV, PyYAML and here) and read with
//! yaml-rust2.
//!
//! ```
//! use rigcal_export::{render_ros, CameraResult};
//! use rigcal_math::Camera;
//! let cam = CameraResult {
//!     id: "left".into(),
//!     camera: Camera::brown5(532.8, 532.9, 342.5, 233.9, [-0.28, 0.1, 0.001, -0.0003, 0.0]),
//!     image_size: [640, 480],
//!     rms_px: Some(0.2),
//! };
//! let text = render_ros(&cam, None);
//! assert!(text.contains("distortion_model: plumb_bob"));
//! ```

pub mod json;
pub mod kalibr;
pub mod opencv;
pub mod ros;
pub mod yaml;

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rigcal_math::stereo::{stereo_rectify, StereoRectification};
use rigcal_math::{Camera, CameraModel};
use rigcal_report::calibration::CalibrationFile;
use rigcal_report::extrinsics::ExtrinsicEntry;

pub use kalibr::render_kalibr;
pub use opencv::{render_opencv_mono, render_opencv_stereo};
pub use ros::render_ros;

/// File names of a result directory (the README's layout).
pub mod files {
    /// rigcal's own result, per camera.
    pub const CALIBRATION: &str = "calibration.json";
    /// Every extrinsic of a multi-camera run (top level).
    pub const SUMMARY: &str = "summary.json";
    /// OpenCV FileStorage YAML: a camera's (in its directory) or the stereo
    /// pair's (top level).
    pub const OPENCV: &str = "opencv.yaml";
    /// ROS camera_info YAML, per camera.
    pub const ROS: &str = "camera_info.yaml";
    /// Kalibr camchain: a camera's alone (in its directory) or every
    /// connected camera (top level).
    pub const KALIBR: &str = "kalibr.yaml";
}

/// Why reading or writing a format failed; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Reading or writing `path` failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// `path` is not a valid file of the format it claims (or of any
    /// format rigcal reads).
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the key where there is one.
        message: String,
    },
    /// Writing `path` atomically failed.
    #[error(transparent)]
    Write(#[from] rigcal_report::ReportError),
}

impl ExportError {
    pub(crate) fn format(path: &Path, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// One camera's intrinsics, as every format holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraResult {
    /// The camera's id (`left`, `rgb`; frame `camera_<id>`); `camera` when
    /// the source names none.
    pub id: String,
    /// Model, focal lengths, principal point, distortion.
    pub camera: Camera,
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// RMS reprojection error, pixels, where the source has one.
    pub rms_px: Option<f64>,
}

impl CameraResult {
    /// From a calibration.json; `fallback_id` when it names no camera.
    pub fn from_file(
        file: &CalibrationFile,
        fallback_id: &str,
        path: &Path,
    ) -> Result<Self, ExportError> {
        let model = CameraModel::from_name(&file.model).ok_or_else(|| {
            ExportError::format(path, format!("unknown camera model `{}`", file.model))
        })?;
        camera_result(
            path,
            file.camera
                .clone()
                .unwrap_or_else(|| fallback_id.to_string()),
            model,
            &file.camera_matrix,
            &file.distortion,
            file.image_size,
            Some(file.rms_px).filter(|v| v.is_finite()),
        )
    }

    /// The frame name, `camera_<id>`.
    pub fn frame(&self) -> String {
        format!("camera_{}", self.id)
    }

    /// `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn camera_matrix(&self) -> [[f64; 3]; 3] {
        let c = &self.camera;
        [[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]]
    }
}

/// A checked [`CameraResult`] from its parts (as files hold them).
pub(crate) fn camera_result(
    path: &Path,
    id: String,
    model: CameraModel,
    k: &[[f64; 3]; 3],
    distortion: &[f64],
    image_size: [u32; 2],
    rms_px: Option<f64>,
) -> Result<CameraResult, ExportError> {
    if distortion.len() != model.distortion_len() {
        return Err(ExportError::format(
            path,
            format!(
                "{model} has {} distortion coefficients, the file has {}",
                model.distortion_len(),
                distortion.len()
            ),
        ));
    }
    if k[0][1] != 0.0 {
        return Err(ExportError::format(
            path,
            "the camera matrix has skew; rigcal's models have none",
        ));
    }
    let mut params = vec![k[0][0], k[1][1], k[0][2], k[1][2]];
    params.extend_from_slice(distortion);
    let camera = Camera::from_params(model, &params)
        .map_err(|e| ExportError::format(path, e.to_string()))?;
    if camera.fx <= 0.0 || camera.fy <= 0.0 {
        return Err(ExportError::format(path, "focal lengths must be positive"));
    }
    if image_size[0] == 0 || image_size[1] == 0 {
        return Err(ExportError::format(path, "the image size is zero"));
    }
    Ok(CameraResult {
        id,
        camera,
        image_size,
        rms_px,
    })
}

/// A stereo pair: two cameras calibrated together (a `stereo` entry).
#[derive(Debug, Clone, PartialEq)]
pub struct StereoPair {
    /// The left (first, reference) camera's id: the entry's parent.
    pub left: String,
    /// The right (second) camera's id: the entry's child.
    pub right: String,
    /// `left_from_right`, 4x4 row-major, metres: the entry's `matrix`
    /// (maps right-camera points into the left camera).
    pub left_from_right: [[f64; 4]; 4],
}

impl StereoPair {
    /// OpenCV's `R`, `T` (right_from_left: left-camera points into the
    /// right camera), computed from the matrix without a detour through
    /// quaternions: `R = M_r^T`, `T = -M_r^T t`.
    pub fn opencv_r_t(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let m = &self.left_from_right;
        let rot = Matrix3::from_fn(|r, c| m[r][c]);
        let t = Vector3::new(m[0][3], m[1][3], m[2][3]);
        let r = rot.transpose();
        (r, -(r * t))
    }

    /// `right_from_left` as a transform (for [`stereo_rectify`]).
    pub fn right_from_left(&self) -> Isometry3<f64> {
        let (r, t) = self.opencv_r_t();
        let rot = nalgebra::Rotation3::from_matrix(&r);
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    /// The pair from OpenCV's `R`, `T` (right_from_left).
    pub fn from_opencv(left: String, right: String, r: &Matrix3<f64>, t: &Vector3<f64>) -> Self {
        let rt = r.transpose();
        let lt = -(rt * t);
        let mut m = [[0.0; 4]; 4];
        for (i, row) in m.iter_mut().take(3).enumerate() {
            for (j, v) in row.iter_mut().take(3).enumerate() {
                *v = rt[(i, j)];
            }
            row[3] = lt[i];
        }
        m[3] = [0.0, 0.0, 0.0, 1.0];
        Self {
            left,
            right,
            left_from_right: m,
        }
    }

    /// The entry a calibration.json / summary.json holds for the pair
    /// (method `stereo`, no uncertainty: the source had none).
    pub fn entry(&self, note: &str) -> ExtrinsicEntry {
        ExtrinsicEntry {
            parent: format!("camera_{}", self.left),
            child: format!("camera_{}", self.right),
            method: "stereo".into(),
            matrix: self.left_from_right,
            std_dev: rigcal_report::extrinsics::StdDevEntry {
                x_mm: None,
                y_mm: None,
                z_mm: None,
                roll_deg: None,
                pitch_deg: None,
                yaw_deg: None,
            },
            covariance: None,
            notes: vec![note.to_string()],
            intrinsics: None,
        }
    }
}

/// The result model every format is written from and read into.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ResultSet {
    /// Every camera, in the order of its source (camera ids sorted for a
    /// result directory).
    pub cameras: Vec<CameraResult>,
    /// Every stereo pair, in the order of the source's entries.
    pub pairs: Vec<StereoPair>,
}

impl ResultSet {
    /// From calibration files and extrinsic entries (only `stereo` entries
    /// between two of the cameras are used). `files` are `(id, file)`
    /// where `id` names a camera whose file names none.
    pub fn from_files<'a>(
        files: impl IntoIterator<Item = (&'a str, &'a CalibrationFile)>,
        extrinsics: &[ExtrinsicEntry],
        path: &Path,
    ) -> Result<Self, ExportError> {
        let cameras = files
            .into_iter()
            .map(|(id, f)| CameraResult::from_file(f, id, path))
            .collect::<Result<Vec<_>, _>>()?;
        let mut set = Self {
            cameras,
            pairs: Vec::new(),
        };
        set.add_stereo_entries(extrinsics);
        Ok(set)
    }

    /// Adds each `stereo` entry between two known cameras as a pair
    /// (a repeated pair is kept once, the first).
    pub fn add_stereo_entries(&mut self, extrinsics: &[ExtrinsicEntry]) {
        for e in extrinsics.iter().filter(|e| e.method == "stereo") {
            let id = |frame: &str| {
                frame
                    .strip_prefix("camera_")
                    .filter(|id| self.camera(id).is_some())
                    .map(str::to_string)
            };
            if let (Some(left), Some(right)) = (id(&e.parent), id(&e.child)) {
                if !self
                    .pairs
                    .iter()
                    .any(|p| p.left == left && p.right == right)
                {
                    self.pairs.push(StereoPair {
                        left,
                        right,
                        left_from_right: e.matrix,
                    });
                }
            }
        }
    }

    /// The camera `id`.
    pub fn camera(&self, id: &str) -> Option<&CameraResult> {
        self.cameras.iter().find(|c| c.id == id)
    }

    /// The pair's cameras, when both are in the set.
    pub fn pair_cameras(&self, pair: &StereoPair) -> Option<(&CameraResult, &CameraResult)> {
        Some((self.camera(&pair.left)?, self.camera(&pair.right)?))
    }
}

/// The rectification of `pair` as `cv2.stereoRectify` gives it with its
/// defaults (`alpha = -1`, `CALIB_ZERO_DISPARITY`, new size = image size);
/// for `kb4`, `cv2.fisheye.stereoRectify` with `balance = 0`.
pub fn rectify(
    left: &CameraResult,
    right: &CameraResult,
    pair: &StereoPair,
) -> Result<StereoRectification, String> {
    if left.image_size != right.image_size {
        return Err(format!(
            "cameras {} and {} have different image sizes ({}x{} and {}x{}); OpenCV's rectification needs one",
            left.id, right.id, left.image_size[0], left.image_size[1], right.image_size[0], right.image_size[1]
        ));
    }
    stereo_rectify(
        &left.camera,
        &right.camera,
        left.image_size,
        &pair.right_from_left(),
        -1.0,
    )
    .map_err(|e| format!("cameras {} and {}: {e}", left.id, right.id))
}

/// A format `rigcal export` reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// calibration.json (and summary.json).
    Json,
    /// OpenCV FileStorage YAML.
    Opencv,
    /// ROS camera_info YAML.
    Ros,
    /// Kalibr camchain YAML.
    Kalibr,
}

impl Format {
    /// The name on the command line: `json`, `opencv`, `ros`, `kalibr`.
    pub fn name(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Opencv => "opencv",
            Format::Ros => "ros",
            Format::Kalibr => "kalibr",
        }
    }

    /// The format of a command-line name.
    pub fn from_name(name: &str) -> Option<Self> {
        [Format::Json, Format::Opencv, Format::Ros, Format::Kalibr]
            .into_iter()
            .find(|f| f.name() == name)
    }
}

/// How a result directory is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One camera, its files directly in the directory (`rigcal calibrate`).
    Single,
    /// One subdirectory per camera (`<dir>/<id>/...`), the joint files at
    /// the top (the pipeline, `rigcal solve-session`).
    PerCamera,
}

/// What [`write_derived_files`] did: the files written, the warnings
/// (what a format could not hold), and each file that could not be written
/// with why. Files after a failed one are still attempted.
#[derive(Debug, Default)]
pub struct WriteReport {
    /// Every file written, in order.
    pub written: Vec<PathBuf>,
    /// What the formats could not hold, as sentences naming the file.
    pub warnings: Vec<String>,
    /// The files that failed.
    pub failed: Vec<ExportError>,
}

impl WriteReport {
    pub(crate) fn write(&mut self, path: PathBuf, text: &str) {
        match rigcal_report::write_atomic(&path, text.as_bytes()) {
            Ok(()) => self.written.push(path),
            Err(e) => self.failed.push(e.into()),
        }
    }

    /// Every failure as one sentence per file (empty when none failed).
    pub fn failures(&self) -> Vec<String> {
        self.failed.iter().map(|e| e.to_string()).collect()
    }
}

/// Writes a whole result: each camera's `calibration.json` first (so no
/// other format's failure can cost it), then `summary.json` (when
/// `summary` is given; per-camera layout), then every derived format
/// ([`write_derived_files`]), computed from the JSON text just written
/// (exactly what the publisher node computes them from). `files` are
/// `(camera id, file)`.
///
/// Errors: a calibration.json or summary.json that cannot be written ends
/// it at once; the derived files' outcome is in the [`WriteReport`].
pub fn write_result_files(
    dir: &Path,
    files: &[(String, CalibrationFile)],
    summary: Option<&str>,
    layout: Layout,
) -> Result<WriteReport, ExportError> {
    let mut report = WriteReport::default();
    let mut documents = Vec::new();
    for (id, f) in files {
        let path = match layout {
            Layout::Single => dir.join(files::CALIBRATION),
            Layout::PerCamera => dir.join(id).join(files::CALIBRATION),
        };
        let text = f.to_json();
        rigcal_report::write_atomic(&path, text.as_bytes())?;
        report.written.push(path);
        documents.push((id.clone(), text));
    }
    if let Some(s) = summary {
        let path = dir.join(files::SUMMARY);
        rigcal_report::write_atomic(&path, s.as_bytes())?;
        report.written.push(path);
    }
    match json::from_documents(dir, &documents, summary) {
        Ok(set) => {
            let derived = write_derived_files(dir, &set, layout);
            report.written.extend(derived.written);
            report.warnings.extend(derived.warnings);
            report.failed.extend(derived.failed);
        }
        Err(e) => report.failed.push(e),
    }
    Ok(report)
}

/// Writes every format beside calibration.json, from `set`: per camera
/// `opencv.yaml`, `camera_info.yaml` (with its pair's rectification, if
/// it is in one) and `kalibr.yaml`; at the top (per-camera layout, when
/// there are pairs) the first pair's stereo `opencv.yaml` (further pairs:
/// `opencv_<left>_<right>.yaml`) and the camchain `kalibr.yaml`.
///
/// This is the one place that decides which files a result has: every
/// writer of results (`rigcal calibrate`, `rigcal solve-session`, the
/// publisher node) comes through here, so a new format is added here and
/// nowhere else. Last comes `report.html` with its PNGs
/// (`rigcal_report_html::write_report`), made from the files on disk; a
/// report that cannot be made is a warning, never a lost result.
pub fn write_derived_files(dir: &Path, set: &ResultSet, layout: Layout) -> WriteReport {
    let mut report = write_formats(
        dir,
        set,
        layout,
        &[Format::Opencv, Format::Ros, Format::Kalibr],
    );
    // The report reads the files just written (calibration.json, and
    // summary.json for a per-camera result); failing to make it costs no
    // result file, so it is a warning, not a failure.
    match rigcal_report_html::write_report(dir) {
        Ok(w) => {
            report.written.extend(w.html);
            report
                .warnings
                .extend(w.notes.into_iter().map(|n| format!("report.html: {n}")));
        }
        Err(e) => report.warnings.push(format!("no report.html written: {e}")),
    }
    report
}

/// The files of `formats` only (what [`write_derived_files`] writes for
/// them; [`Format::Json`] is [`json::write_minimal`]'s and ignored here).
pub fn write_formats(
    dir: &Path,
    set: &ResultSet,
    layout: Layout,
    formats: &[Format],
) -> WriteReport {
    let mut report = WriteReport::default();
    let want = |f: Format| formats.contains(&f);
    let cam_dir = |id: &str| match layout {
        Layout::Single => dir.to_path_buf(),
        Layout::PerCamera => dir.join(id),
    };
    let mut rectified = Vec::new();
    for pair in &set.pairs {
        let Some((l, r)) = set.pair_cameras(pair) else {
            continue;
        };
        match rectify(l, r, pair) {
            Ok(rect) => rectified.push((pair, l, r, rect)),
            Err(e) => report
                .warnings
                .push(format!("no stereo rectification written: {e}")),
        }
    }
    for cam in &set.cameras {
        let d = cam_dir(&cam.id);
        if want(Format::Opencv) {
            report.write(d.join(files::OPENCV), &render_opencv_mono(cam));
        }
        // A camera in several pairs carries the first one's rectification.
        let stereo = rectified.iter().find_map(|(p, _, _, rect)| {
            if p.left == cam.id {
                Some((rect.r1, rect.p1))
            } else if p.right == cam.id {
                Some((rect.r2, rect.p2))
            } else {
                None
            }
        });
        report.write(d.join(files::ROS), &render_ros(cam, stereo.as_ref()));
        let path = d.join(files::KALIBR);
        let (text, warnings) = render_kalibr(std::slice::from_ref(cam), &[]);
        report.warnings.extend(
            warnings
                .into_iter()
                .map(|w| format!("{}: {w}", path.display())),
        );
        report.write(path, &text);
    }
    if layout == Layout::PerCamera && !rectified.is_empty() {
        for (i, (pair, l, r, rect)) in rectified.iter().enumerate() {
            let name = if i == 0 {
                files::OPENCV.to_string()
            } else {
                format!("opencv_{}_{}.yaml", pair.left, pair.right)
            };
            report.write(dir.join(name), &render_opencv_stereo(l, r, pair, rect));
        }
        let path = dir.join(files::KALIBR);
        let (text, warnings) = render_kalibr(&set.cameras, &set.pairs);
        report.warnings.extend(
            warnings
                .into_iter()
                .map(|w| format!("{}: {w}", path.display())),
        );
        report.write(path, &text);
    }
    report
}

/// Reads a result in any format rigcal knows: a result directory (a
/// calibration.json in it, or `<id>/calibration.json` per camera with
/// `summary.json`), a calibration.json, an OpenCV, ROS or Kalibr YAML.
/// Returns the model and the format it was in.
///
/// Errors name the file: missing, unreadable, not valid JSON or YAML, or
/// valid but none of these formats.
pub fn read_result(path: &Path) -> Result<(ResultSet, Format), ExportError> {
    if path.is_dir() {
        return json::read_dir(path).map(|s| (s, Format::Json));
    }
    let bytes = std::fs::read(path).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let text = String::from_utf8(bytes)
        .map_err(|_| ExportError::format(path, "not a text file (not UTF-8)"))?;
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') {
        return json::read_file(path, &text).map(|s| (s, Format::Json));
    }
    if opencv::is_opencv(&text) {
        return opencv::read(path, &text).map(|s| (s, Format::Opencv));
    }
    let doc = yaml::parse(path, &text)?;
    if kalibr::is_kalibr(&doc) {
        return kalibr::read(path, &doc).map(|s| (s, Format::Kalibr));
    }
    if ros::is_ros(&doc) {
        return ros::read(path, &doc).map(|s| (s, Format::Ros));
    }
    Err(ExportError::format(
        path,
        "not a result rigcal reads: expected a calibration.json, an OpenCV FileStorage YAML (%YAML:1.0), a ROS camera_info YAML or a Kalibr camchain",
    ))
}

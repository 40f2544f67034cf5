//! `rigcal undistort`: images as the calibrated camera would see them
//! without its lens distortion, or a stereo pair rectified side by side.
//!
//! ```text
//! rigcal undistort RESULT IMAGES_OR_DIRS... --out DIR [--camera ID]
//! ```
//!
//! `RESULT` is a calibration.json, a directory holding one, or a pipeline's
//! out directory (one subdirectory per camera). Each image is resampled
//! bilinearly through the map OpenCV's `initUndistortRectifyMap` builds
//! (the camera matrix is kept, as `cv2.undistort` keeps it; outside the
//! image is black) and written losslessly as `DIR/<stem>.png`, in the
//! image's own colour type.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use rigcal_math::undistort::undistort_map;
use rigcal_math::{Camera, CameraModel};
use rigcal_report::calibration::CalibrationFile;

use crate::detect::expand_inputs;

#[derive(clap::Args, Debug)]
pub struct UndistortArgs {
    /// A calibration.json, a directory with one, or a pipeline out directory.
    pub result: PathBuf,
    /// Images, or directories of images.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Where the undistorted images go (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// In a pipeline out directory: the camera whose calibration to use.
    #[arg(long)]
    pub camera: Option<String>,
}

/// The calibration a result path names: the file itself, `DIR/calibration.json`,
/// or `DIR/<camera>/calibration.json`.
fn result_file(result: &Path, camera: Option<&str>) -> anyhow::Result<PathBuf> {
    if result.is_file() {
        return Ok(result.to_path_buf());
    }
    if !result.is_dir() {
        bail!(
            "{}: no such calibration file or result directory",
            result.display()
        );
    }
    if let Some(id) = camera {
        let p = result.join(id).join("calibration.json");
        if p.is_file() {
            return Ok(p);
        }
        bail!("{}: camera {id} has no calibration.json", result.display());
    }
    let p = result.join("calibration.json");
    if p.is_file() {
        return Ok(p);
    }
    let cameras = camera_dirs(result)?;
    match cameras.as_slice() {
        [one] => Ok(result.join(one).join("calibration.json")),
        [] => bail!(
            "{}: no calibration.json in it or in a camera subdirectory",
            result.display()
        ),
        many => bail!(
            "{}: holds the cameras {}; say which with --camera",
            result.display(),
            many.join(", ")
        ),
    }
}

/// Subdirectories of a pipeline out directory that hold a calibration.json.
fn camera_dirs(dir: &Path) -> anyhow::Result<Vec<String>> {
    let mut ids = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let e = e.with_context(|| format!("reading {}", dir.display()))?;
        if e.path().join("calibration.json").is_file() {
            ids.push(e.file_name().to_string_lossy().into_owned());
        }
    }
    ids.sort();
    Ok(ids)
}

/// A calibration.json and its camera.
pub fn load_camera(path: &Path) -> anyhow::Result<(CalibrationFile, Camera)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file: CalibrationFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a calibration.json", path.display()))?;
    let model = CameraModel::from_name(&file.model)
        .with_context(|| format!("{}: unknown camera model {:?}", path.display(), file.model))?;
    let k = file.camera_matrix;
    let mut params = vec![k[0][0], k[1][1], k[0][2], k[1][2]];
    params.extend_from_slice(&file.distortion);
    let camera = Camera::from_params(model, &params)
        .with_context(|| format!("{}: camera_matrix and distortion", path.display()))?;
    Ok((file, camera))
}

pub fn run(args: UndistortArgs) -> anyhow::Result<ExitCode> {
    let path = result_file(&args.result, args.camera.as_deref())?;
    let (file, camera) = load_camera(&path)?;
    let images = expand_inputs(&args.images)?;
    let [w, h] = file.image_size;
    let map = undistort_map(&camera, w as usize, h as usize)
        .with_context(|| format!("{}: undistortion map", path.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut failed = 0;
    for img_path in &images {
        match undistort_one(img_path, &map, [w, h], &args.out) {
            Ok(out) => println!("{} -> {}", img_path.display(), out.display()),
            Err(e) => {
                eprintln!("error: {e:#}");
                failed += 1;
            }
        }
    }
    println!(
        "undistorted {} of {} image(s) with {} ({} {}x{})",
        images.len() - failed,
        images.len(),
        path.display(),
        file.model,
        w,
        h
    );
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn undistort_one(
    img_path: &Path,
    map: &rigcal_math::undistort::RemapTable,
    size: [u32; 2],
    out_dir: &Path,
) -> anyhow::Result<PathBuf> {
    let bytes =
        std::fs::read(img_path).with_context(|| format!("reading {}", img_path.display()))?;
    let img =
        rigcal_imageio::decode_image(&bytes).with_context(|| img_path.display().to_string())?;
    if [img.width(), img.height()] != size {
        bail!(
            "{}: {}x{} pixels, but the calibration is for {}x{}",
            img_path.display(),
            img.width(),
            img.height(),
            size[0],
            size[1]
        );
    }
    let out = rigcal_imageio::remap::remap(&img, map);
    let stem = img_path
        .file_stem()
        .map_or_else(|| "image".into(), |s| s.to_string_lossy().into_owned());
    let out_path = out_dir.join(format!("{stem}.png"));
    let mut png = Vec::new();
    out.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .with_context(|| format!("encoding {}", out_path.display()))?;
    rigcal_report::write_atomic(&out_path, &png)?;
    Ok(out_path)
}

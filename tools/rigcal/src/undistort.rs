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
//! (outside the image is black) and written losslessly.
//!
//! * **One camera** (a calibration.json, or `--camera ID`): the camera
//!   matrix is kept, as `cv2.undistort` keeps it; `DIR/<stem>.png`, in the
//!   image's own colour type.
//! * **A stereo pair** (a pipeline out directory whose cameras were
//!   calibrated together: a `stereo` entry from one camera to the other):
//!   each image goes to the camera whose id its file name contains
//!   (`left03.jpg` to `left`), images whose names are equal once the id is
//!   taken out are a pair (`left03.jpg`, `right03.jpg`), and each pair is
//!   rectified with OpenCV's `stereoRectify` defaults (zero disparity,
//!   `alpha = -1`) and written side by side as `DIR/<pair>_rectified.png`
//!   (`03_rectified.png`), left camera on the left, with a horizontal line
//!   every 32 rows: a point lies on the same line in both halves.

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
    if args.camera.is_none()
        && args.result.is_dir()
        && !args.result.join("calibration.json").is_file()
    {
        if let Some(pair) = stereo_pair(&args.result)? {
            return run_stereo(&args, &pair);
        }
    }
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

/// Two cameras calibrated together, from a pipeline out directory.
struct StereoPair {
    /// Camera ids, left (the `stereo` entry's parent) first.
    ids: [String; 2],
    files: [PathBuf; 2],
    /// Maps left-camera points into the right camera (OpenCV's R, T).
    right_from_left: nalgebra::Isometry3<f64>,
}

/// The pair a directory holds: the first `stereo` entry (in camera order)
/// whose parent and child both have a calibration in it.
fn stereo_pair(dir: &Path) -> anyhow::Result<Option<StereoPair>> {
    let ids = camera_dirs(dir)?;
    for child in &ids {
        let path = dir.join(child).join("calibration.json");
        let (file, _) = load_camera(&path)?;
        for e in file.extrinsics.iter().filter(|e| e.method == "stereo") {
            let Some(parent) = e.parent.strip_prefix("camera_") else {
                continue;
            };
            if e.child == format!("camera_{child}") && ids.iter().any(|i| i == parent) {
                return Ok(Some(StereoPair {
                    ids: [parent.to_string(), child.clone()],
                    files: [dir.join(parent).join("calibration.json"), path],
                    right_from_left: e.isometry().inverse(),
                }));
            }
        }
    }
    Ok(None)
}

/// The pair key of an image of camera `id`: its file stem without the id.
fn pair_key(path: &Path, id: &str) -> Option<String> {
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let at = stem.find(id)?;
    Some(format!("{}{}", &stem[..at], &stem[at + id.len()..]))
}

fn run_stereo(args: &UndistortArgs, pair: &StereoPair) -> anyhow::Result<ExitCode> {
    let (lf, left) = load_camera(&pair.files[0])?;
    let (rf, right) = load_camera(&pair.files[1])?;
    if lf.image_size != rf.image_size {
        bail!(
            "{} and {}: the pair's image sizes differ ({:?} and {:?})",
            pair.files[0].display(),
            pair.files[1].display(),
            lf.image_size,
            rf.image_size
        );
    }
    let [w, h] = lf.image_size;
    let rect = rigcal_math::stereo::stereo_rectify(
        &left,
        &right,
        lf.image_size,
        &pair.right_from_left,
        -1.0,
    )
    .with_context(|| format!("rectifying {} and {}", pair.ids[0], pair.ids[1]))?;
    let k1 = rect.p1.fixed_view::<3, 3>(0, 0).into_owned();
    let k2 = rect.p2.fixed_view::<3, 3>(0, 0).into_owned();
    let maps = [
        rigcal_math::undistort::rectify_map(&left, &rect.r1, &k1, w as usize, h as usize)?,
        rigcal_math::undistort::rectify_map(&right, &rect.r2, &k2, w as usize, h as usize)?,
    ];
    // Images by pair key; the longer id first, so `left` in `left_ir` does
    // not take an image of camera `left_ir`.
    let mut by_key: std::collections::BTreeMap<String, [Option<PathBuf>; 2]> = Default::default();
    let mut unmatched = Vec::new();
    let mut order = [0usize, 1];
    order.sort_by_key(|&i| std::cmp::Reverse(pair.ids[i].len()));
    for img in expand_inputs(&args.images)? {
        match order
            .iter()
            .find_map(|&i| pair_key(&img, &pair.ids[i]).map(|k| (i, k)))
        {
            Some((i, key)) => by_key.entry(key).or_default()[i] = Some(img),
            None => unmatched.push(img),
        }
    }
    for img in &unmatched {
        eprintln!(
            "warning: {}: its name contains neither {} nor {}; skipped",
            img.display(),
            pair.ids[0],
            pair.ids[1]
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (mut written, mut failed) = (0, 0);
    for (key, [l, r]) in &by_key {
        let (Some(l), Some(r)) = (l, r) else {
            let have = l.as_ref().or(r.as_ref()).expect("an entry has one image");
            eprintln!(
                "warning: {}: no image of the other camera to pair it with; skipped",
                have.display()
            );
            failed += 1;
            continue;
        };
        match rectify_pair([l, r], &maps, [w, h], &args.out, key) {
            Ok(out) => {
                println!("{} + {} -> {}", l.display(), r.display(), out.display());
                written += 1;
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                failed += 1;
            }
        }
    }
    println!(
        "rectified {written} pair(s) of {} and {} (f = {:.2} px, baseline {:.4} m){}",
        pair.ids[0],
        pair.ids[1],
        rect.p1[(0, 0)],
        pair.right_from_left.translation.vector.norm(),
        if failed > 0 {
            format!("; {failed} skipped or failed")
        } else {
            String::new()
        }
    );
    Ok(if failed == 0 && unmatched.is_empty() && written > 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// One rectified side-by-side image with its epipolar guide lines.
fn rectify_pair(
    images: [&PathBuf; 2],
    maps: &[rigcal_math::undistort::RemapTable; 2],
    size: [u32; 2],
    out_dir: &Path,
    key: &str,
) -> anyhow::Result<PathBuf> {
    let [w, h] = size;
    let mut canvas = image::RgbImage::new(2 * w, h);
    for (side, (path, map)) in images.iter().zip(maps).enumerate() {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let img =
            rigcal_imageio::decode_image(&bytes).with_context(|| path.display().to_string())?;
        if [img.width(), img.height()] != size {
            bail!(
                "{}: {}x{} pixels, but the calibration is for {w}x{h}",
                path.display(),
                img.width(),
                img.height()
            );
        }
        let rect = rigcal_imageio::remap::remap(&img, map).to_rgb8();
        image::imageops::replace(&mut canvas, &rect, (side as u32 * w) as i64, 0);
    }
    for y in (16..h).step_by(32) {
        for x in 0..2 * w {
            canvas.put_pixel(x, y, image::Rgb([0, 220, 0]));
        }
    }
    let name = if key.is_empty() {
        "pair".to_string()
    } else {
        key.to_string()
    };
    let out_path = out_dir.join(format!("{name}_rectified.png"));
    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(canvas)
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .with_context(|| format!("encoding {}", out_path.display()))?;
    rigcal_report::write_atomic(&out_path, &png)?;
    Ok(out_path)
}

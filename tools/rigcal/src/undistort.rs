//! `rigcal undistort`: images as the calibrated camera would see them
//! without its lens distortion, or a stereo pair rectified side by side.
//!
//! ```text
//! rigcal undistort RESULT IMAGES_OR_DIRS... --out DIR [--camera ID]
//! ```
//!
//! `RESULT` is anything `rigcal export` reads (`rigcal_export::read_result`):
//! a calibration.json, a directory holding one, a pipeline's out directory
//! (one subdirectory per camera), or an OpenCV, ROS or Kalibr YAML. Each image is resampled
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
use rigcal_export::{CameraResult, ResultSet, StereoPair};
use rigcal_math::undistort::undistort_map;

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

/// The one camera to undistort with: `--camera ID`, or the only camera of
/// the result.
fn single_camera<'a>(
    set: &'a ResultSet,
    result: &Path,
    camera: Option<&str>,
) -> anyhow::Result<&'a CameraResult> {
    let ids = || {
        set.cameras
            .iter()
            .map(|c| c.id.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    match (camera, set.cameras.as_slice()) {
        (Some(id), _) => set.camera(id).with_context(|| {
            format!(
                "{}: has no camera {id} (it holds {})",
                result.display(),
                ids()
            )
        }),
        (None, [one]) => Ok(one),
        (None, []) => bail!("{}: holds no camera", result.display()),
        (None, _) => bail!(
            "{}: holds the cameras {}; say which with --camera",
            result.display(),
            ids()
        ),
    }
}

pub fn run(args: UndistortArgs) -> anyhow::Result<ExitCode> {
    let (set, _) = rigcal_export::read_result(&args.result)?;
    if args.camera.is_none() && set.cameras.len() > 1 {
        if let Some(pair) = set.pairs.first() {
            return run_stereo(&args, &set, pair);
        }
    }
    let cam = single_camera(&set, &args.result, args.camera.as_deref())?;
    let images = expand_inputs(&args.images)?;
    let [w, h] = cam.image_size;
    let map = undistort_map(&cam.camera, w as usize, h as usize)
        .with_context(|| format!("{}: undistortion map of {}", args.result.display(), cam.id))?;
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
        "undistorted {} of {} image(s) with {} ({} {} {}x{})",
        images.len() - failed,
        images.len(),
        args.result.display(),
        cam.id,
        cam.camera.model,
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

/// The pair key of an image of camera `id`: its file stem without the id.
fn pair_key(path: &Path, id: &str) -> Option<String> {
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let at = stem.find(id)?;
    Some(format!("{}{}", &stem[..at], &stem[at + id.len()..]))
}

fn run_stereo(
    args: &UndistortArgs,
    set: &ResultSet,
    pair: &StereoPair,
) -> anyhow::Result<ExitCode> {
    let (left, right) = set
        .pair_cameras(pair)
        .context("a stereo pair names a camera the result does not hold")?;
    let rect = rigcal_export::rectify(left, right, pair)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.result.display()))?;
    let [w, h] = left.image_size;
    let k1 = rect.p1.fixed_view::<3, 3>(0, 0).into_owned();
    let k2 = rect.p2.fixed_view::<3, 3>(0, 0).into_owned();
    let maps = [
        rigcal_math::undistort::rectify_map(&left.camera, &rect.r1, &k1, w as usize, h as usize)?,
        rigcal_math::undistort::rectify_map(&right.camera, &rect.r2, &k2, w as usize, h as usize)?,
    ];
    let ids = [left.id.clone(), right.id.clone()];
    // Images by pair key; the longer id first, so `left` in `left_ir` does
    // not take an image of camera `left_ir`.
    let mut by_key: std::collections::BTreeMap<String, [Option<PathBuf>; 2]> = Default::default();
    let mut unmatched = Vec::new();
    let mut order = [0usize, 1];
    order.sort_by_key(|&i| std::cmp::Reverse(ids[i].len()));
    for img in expand_inputs(&args.images)? {
        match order
            .iter()
            .find_map(|&i| pair_key(&img, &ids[i]).map(|k| (i, k)))
        {
            Some((i, key)) => by_key.entry(key).or_default()[i] = Some(img),
            None => unmatched.push(img),
        }
    }
    for img in &unmatched {
        eprintln!(
            "warning: {}: its name contains neither {} nor {}; skipped",
            img.display(),
            ids[0],
            ids[1]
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
        ids[0],
        ids[1],
        rect.p1[(0, 0)],
        pair.right_from_left().translation.vector.norm(),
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

//! The report's before/after pair: one view as the camera took it, beside
//! the same image undistorted through the calibration.
//!
//! Contract: [`before_after`] finds the image of the camera's first used
//! view among the inputs calibration.json's `provenance` names (an image
//! file whose name is the view's, or the camera's frame of that sequence
//! number in an MCAP recording), checks it is the file that was hashed (same
//! size, and the same SHA-256 up to [`HASH_LIMIT_BYTES`]), and gives one
//! side-by-side plot. When the inputs are gone, changed or hold no such
//! image, the plot is left out and a note says why; nothing is an error.
//!
//! Key design decision: the image comes only from the inputs the result
//! names, so the pair shows what was calibrated, never a look-alike; paths
//! are tried as recorded (relative to where the run was started), then
//! relative to the result directory and its parents, so `rigcal report`
//! run elsewhere still finds a recording beside the results.

use std::path::{Path, PathBuf};

use image::{DynamicImage, GenericImage, GrayImage, Rgb, RgbImage};
use rigcal_math::undistort::undistort_map;
use rigcal_messages::PixelFormat;
use rigcal_recording::ReplayItem;
use rigcal_report::calibration::InputFile;

use crate::draw::Plot;
use crate::input::CameraResult;

/// Inputs larger than this are checked by size only (hashing a bag of many
/// gigabytes would make the report slow); smaller ones by SHA-256 too.
pub(crate) const HASH_LIMIT_BYTES: u64 = 512 << 20;
/// Widest each half of the pair is drawn, pixels (larger images are scaled
/// down, keeping the aspect ratio).
const HALF_MAX_W: u32 = 640;
/// Gap between the halves, pixels.
const GAP: u32 = 8;

/// The pair as a plot, or `None` with a note in `notes` (none when the file
/// names no inputs at all: an older file, or corners given as JSON).
pub(crate) fn before_after(
    camera: &CameraResult,
    plot_file: &Path,
    notes: &mut Vec<String>,
) -> Option<Plot> {
    let cam = camera.camera.as_ref()?;
    let view = camera.views.iter().find(|v| v.used)?;
    if camera.inputs.is_empty() {
        return None;
    }
    let file = camera.dir.join(crate::CALIBRATION_FILE);
    let mut why = Vec::new();
    let mut found = None;
    for input in &camera.inputs {
        match image_of(input, &camera.dir, &camera.id, &view.name) {
            Ok(Some(img)) => {
                found = Some((img, input.path.clone()));
                break;
            }
            Ok(None) => {}
            Err(e) => why.push(e),
        }
    }
    let Some((before, source)) = found else {
        why.insert(
            0,
            format!(
                "{}: no image of view {} among its provenance inputs, so the report has no before/after pair",
                file.display(),
                view.name
            ),
        );
        notes.push(why.join("; "));
        return None;
    };
    let [w, h] = camera.image_size;
    if [before.width(), before.height()] != [w, h] {
        notes.push(format!(
            "{}: the image of view {} in {source} is {}x{} pixels, the calibration {w}x{h}: no before/after pair",
            file.display(),
            view.name,
            before.width(),
            before.height()
        ));
        return None;
    }
    let map = match undistort_map(cam, w as usize, h as usize) {
        Ok(m) => m,
        Err(e) => {
            notes.push(format!(
                "{}: no undistortion map ({e}): no before/after pair",
                file.display()
            ));
            return None;
        }
    };
    let after = rigcal_imageio::remap::remap(&before, &map);
    let (hw, hh) = if w > HALF_MAX_W {
        (
            HALF_MAX_W,
            ((h as u64 * HALF_MAX_W as u64) / w as u64).max(1) as u32,
        )
    } else {
        (w, h)
    };
    let half = |img: &DynamicImage| {
        let rgb = img.to_rgb8();
        if (hw, hh) == (w, h) {
            rgb
        } else {
            image::imageops::resize(&rgb, hw, hh, image::imageops::FilterType::Triangle)
        }
    };
    let mut canvas = RgbImage::from_pixel(2 * hw + GAP, hh, Rgb([255, 255, 255]));
    // Both halves fit by construction; a failure would only drop the pair.
    canvas.copy_from(&half(&before), 0, 0).ok()?;
    canvas.copy_from(&half(&after), hw + GAP, 0).ok()?;
    let mut png = Vec::new();
    if let Err(e) = canvas.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png) {
        notes.push(format!("{}: {e}", plot_file.display()));
        return None;
    }
    Some(Plot {
        file_name: plot_file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        title: format!("{}: before and after undistortion", camera.id),
        caption: format!(
            "View {} from {source}: on the left as the camera took it, on the right resampled through this calibration with the camera matrix kept (what rigcal undistort writes; black where no pixel of the image maps). Lines that are straight in the world, the board's edges among them, should be straight on the right{}.",
            view.name,
            if (hw, hh) == (w, h) {
                String::new()
            } else {
                format!("; both halves scaled from {w}x{h} to {hw}x{hh}")
            }
        ),
        size: canvas.dimensions(),
        png,
    })
}

/// Where a recorded input path is: as recorded, else relative to the
/// result directory and its parents.
fn locate(recorded: &str, result_dir: &Path) -> Option<PathBuf> {
    let p = Path::new(recorded);
    if p.is_file() {
        return Some(p.to_path_buf());
    }
    if p.is_absolute() {
        return None;
    }
    result_dir
        .ancestors()
        .take(4)
        .map(|d| d.join(p))
        .find(|c| c.is_file())
}

/// The image of view `view` of camera `id` in `input`: `Ok(None)` when the
/// input is not one that holds it (another camera's image, corner files),
/// `Err` with the reason when it should and cannot be read.
fn image_of(
    input: &InputFile,
    result_dir: &Path,
    id: &str,
    view: &str,
) -> Result<Option<DynamicImage>, String> {
    let recorded = Path::new(&input.path);
    let is_recording = recorded.extension().is_some_and(|e| e == "mcap");
    let name_matches = recorded
        .file_name()
        .is_some_and(|n| n.to_string_lossy() == view);
    if !is_recording && !name_matches {
        return Ok(None);
    }
    let Some(path) = locate(&input.path, result_dir) else {
        return Err(format!("{} is not there any more", input.path));
    };
    let unchanged = match std::fs::metadata(&path) {
        Ok(m) if m.len() != input.bytes => false,
        Ok(m) if m.len() <= HASH_LIMIT_BYTES => {
            InputFile::of(&path).is_ok_and(|now| now.sha256 == input.sha256)
        }
        Ok(_) => true,
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    if !unchanged {
        return Err(format!(
            "{} has changed since the calibration (its size or SHA-256 differs)",
            path.display()
        ));
    }
    if is_recording {
        return frame_of(&path, id, view);
    }
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    rigcal_imageio::decode_image(&bytes)
        .map(Some)
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// Camera `id`'s frame of the view `view` (`<camera>-<sequence>`, as the
/// pipeline names views) in the recording at `path`.
fn frame_of(path: &Path, id: &str, view: &str) -> Result<Option<DynamicImage>, String> {
    let Some(seq) = view
        .strip_prefix(id)
        .and_then(|rest| rest.strip_prefix('-'))
        .and_then(|n| n.parse::<u64>().ok())
    else {
        return Ok(None);
    };
    let (_, stream) =
        rigcal_recording::open_recording(path).map_err(|e| format!("{}: {e}", path.display()))?;
    for item in stream {
        let item = item.map_err(|e| format!("{}: {e}", path.display()))?;
        match item {
            ReplayItem::CompressedFrame {
                camera,
                seq: s,
                data,
                ..
            } if camera.as_str() == id && s == seq => {
                return rigcal_imageio::decode_image(&data)
                    .map(Some)
                    .map_err(|e| format!("{}: frame {seq} of {id}: {e}", path.display()));
            }
            ReplayItem::Frame { header, pixels }
                if header.camera_id.as_str() == id && header.seq == seq =>
            {
                return raw_frame(&header, &pixels).map(Some).ok_or_else(|| {
                    format!(
                        "{}: frame {seq} of {id} does not read as an image",
                        path.display()
                    )
                });
            }
            _ => {}
        }
    }
    Ok(None)
}

/// A raw frame as an image: gray, RGB, BGR, or the luma of YUYV.
fn raw_frame(h: &rigcal_messages::FrameHeader, pixels: &[u8]) -> Option<DynamicImage> {
    let format = h.pixel_format().ok()?;
    let (w, ht, stride) = (h.width as usize, h.height as usize, h.stride as usize);
    let bpp = format.bytes_per_pixel() as usize;
    if stride < w * bpp || pixels.len() < stride * ht.saturating_sub(1) + w * bpp {
        return None;
    }
    let row = |y: usize| &pixels[y * stride..y * stride + w * bpp];
    match format {
        PixelFormat::Gray8 => {
            let data = (0..ht).flat_map(|y| row(y).iter().copied()).collect();
            GrayImage::from_raw(w as u32, ht as u32, data).map(DynamicImage::ImageLuma8)
        }
        PixelFormat::Yuyv => {
            let data = (0..ht)
                .flat_map(|y| row(y).iter().step_by(2).copied())
                .collect();
            GrayImage::from_raw(w as u32, ht as u32, data).map(DynamicImage::ImageLuma8)
        }
        PixelFormat::Rgb8 | PixelFormat::Bgr8 => {
            let bgr = format == PixelFormat::Bgr8;
            let data = (0..ht)
                .flat_map(|y| {
                    row(y).chunks_exact(3).flat_map(move |p| {
                        if bgr {
                            [p[2], p[1], p[0]]
                        } else {
                            [p[0], p[1], p[2]]
                        }
                    })
                })
                .collect();
            RgbImage::from_raw(w as u32, ht as u32, data).map(DynamicImage::ImageRgb8)
        }
        PixelFormat::Depth16 => None,
    }
}

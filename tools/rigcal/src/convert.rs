//! `rigcal convert`: a folder of images (and an optional poses file) into an
//! MCAP recording that `rigcal run` replays.
//!
//! ```text
//! rigcal convert FOLDER --camera left='left*.jpg' [--camera right='right*.jpg' ...]
//!                [--poses FILE] [--frame-interval-ms 100] [--pipeline FILE]
//!                --out FILE.mcap
//! ```
//!
//! The recording holds exactly what the replay node would publish from the
//! folder with the same parameters: the same frame sequence numbers and
//! stamps (cameras interleaved by index, `--frame-interval-ms` apart), the
//! poses among them in stamp order. JPEG and PNG files go in byte for byte
//! as `sensor_msgs/msg/CompressedImage` on `/rigcal/<camera>/image_raw/compressed`
//! (no re-encoding, so the recording decodes to the very pixels the files
//! do); other formats are decoded and stored as 8-bit gray
//! `sensor_msgs/msg/Image`. `--pipeline` is stored as the recording's
//! `pipeline.toml` metadata.
//!
//! Every image is decoded once before it is written: an unreadable or
//! truncated file is an error that names it, and no recording is left
//! behind (the file is written under a temporary name and renamed at the
//! end). The output is a pure function of the inputs: converting the same
//! folder twice gives the same bytes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use rigcal_messages::{CameraId, FrameHeader, PixelFormat};
use rigcal_pipeline::ReplayParams;
use rigcal_recording::RecordingWriter;
use rigcal_replay::{plan_folder, Planned};

#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// The folder of images.
    pub folder: PathBuf,
    /// A camera and the file-name pattern of its images (`*` wildcard),
    /// e.g. `left='left*.jpg'`; files are taken in name order.
    #[arg(long = "camera", value_parser = parse_camera, required = true)]
    pub cameras: Vec<(String, String)>,
    /// A poses file (JSON lines of `Pose` fields), as the replay node reads.
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Stamp step between consecutive images of a camera.
    #[arg(long, default_value_t = ReplayParams::default().frame_interval_ms)]
    pub frame_interval_ms: u64,
    /// A pipeline.toml to store in the recording's metadata.
    #[arg(long)]
    pub pipeline: Option<PathBuf>,
    /// The recording to write.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_camera(s: &str) -> Result<(String, String), String> {
    let (camera, pattern) = s
        .split_once('=')
        .ok_or_else(|| format!("'{s}' is not CAMERA=PATTERN (e.g. left='left*.jpg')"))?;
    CameraId::new(camera).map_err(|e| format!("camera '{camera}': {e}"))?;
    if pattern.is_empty() {
        return Err(format!("camera '{camera}' has an empty pattern"));
    }
    Ok((camera.to_string(), pattern.to_string()))
}

pub fn run(args: ConvertArgs) -> anyhow::Result<ExitCode> {
    let params = ReplayParams {
        source: args.folder.clone(),
        cameras: args.cameras.iter().cloned().collect(),
        poses: args.poses.clone(),
        frame_interval_ms: args.frame_interval_ms,
        ..ReplayParams::default()
    };
    if params.cameras.len() != args.cameras.len() {
        bail!("a camera is given twice in --camera");
    }
    let plan = plan_folder(&args.folder, &params)?;
    let (pipeline_text, pipeline_name) = match &args.pipeline {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the pipeline {}", p.display()))?;
            let name = rigcal_pipeline::parse(&text, p)
                .with_context(|| format!("{} is not a valid pipeline", p.display()))?
                .name;
            (text, name)
        }
        None => (String::new(), "converted".to_string()),
    };
    let tmp = temporary_path(&args.out)?;
    let written = write(&tmp, &plan, &pipeline_text, &pipeline_name);
    let written = written.and_then(|n| {
        std::fs::rename(&tmp, &args.out)
            .with_context(|| format!("cannot rename {} to {}", tmp.display(), args.out.display()))
            .map(|()| n)
    });
    match written {
        Ok((frames, poses)) => {
            println!(
                "{}: {frames} frames of {} camera(s), {poses} poses",
                args.out.display(),
                args.cameras.len()
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// A temporary name beside `out`, so the final rename stays on one file
/// system.
fn temporary_path(out: &Path) -> anyhow::Result<PathBuf> {
    let name = out
        .file_name()
        .with_context(|| format!("--out {} has no file name", out.display()))?;
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty());
    if let Some(d) = dir {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let tmp = format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id());
    Ok(dir.map_or_else(|| PathBuf::from(&tmp), |d| d.join(&tmp)))
}

/// Writes the plan's frames and poses; returns how many of each.
fn write(
    path: &Path,
    plan: &[Planned],
    pipeline_text: &str,
    pipeline_name: &str,
) -> anyhow::Result<(usize, usize)> {
    let mut w = RecordingWriter::create(path, pipeline_text, pipeline_name)?;
    let (mut frames, mut poses) = (0, 0);
    for item in plan {
        match item {
            Planned::ImageFile {
                camera,
                seq,
                stamp_ns,
                path: file,
            } => {
                let bytes = std::fs::read(file)
                    .with_context(|| format!("cannot read {}", file.display()))?;
                // Decoded even when stored as is: a file the replay could
                // not decode must not go into a recording.
                let gray = rigcal_imageio::decode_gray(&bytes)
                    .with_context(|| format!("{}", file.display()))?;
                let camera = CameraId::new(camera)?;
                match rigcal_imageio::Encoding::of(&bytes).and_then(|e| e.ros_format()) {
                    Some(format) => {
                        w.write_compressed_frame(&camera, *seq, *stamp_ns, format, &bytes)?
                    }
                    None => {
                        let (width, height) = (gray.width as u32, gray.height as u32);
                        let h = FrameHeader::new(
                            *seq,
                            *stamp_ns,
                            camera,
                            width,
                            height,
                            PixelFormat::Gray8,
                        );
                        w.write_frame(&h, &gray.data)?
                    }
                }
                frames += 1;
            }
            Planned::Item(item) => {
                w.write_item(item)?;
                poses += 1;
            }
            // The end of the file is the end of every stream.
            Planned::EndOfStream { .. } => {}
        }
    }
    w.finish()?;
    Ok((frames, poses))
}

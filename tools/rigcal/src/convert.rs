//! `rigcal convert`: a folder of images (and an optional poses file), or an
//! MCAP bag recorded elsewhere, into an MCAP recording that `rigcal run`
//! replays.
//!
//! ```text
//! rigcal convert FOLDER --camera left='left*.jpg' [--camera right='right*.jpg' ...]
//!                [--poses FILE] [--frame-interval-ms 100] [--pipeline FILE]
//!                --out FILE.mcap
//! rigcal convert BAG.mcap --topic /camera/color/image_raw=rgb [--topic /odom=odom]
//!                [--topic /amcl_pose=map] [--base-frame base_link] [--pipeline FILE]
//!                --out FILE.mcap
//! ```
//!
//! A bag is read through the same topic map as the replay node's `topics`
//! (`--topic TOPIC=CAMERA` or `--topic TOPIC=odom|map`, repeated; `/tf`
//! gives a pose stream no `--topic` feeds, as the transform to
//! `--base-frame`), and every frame and pose it yields is written on
//! rigcal's topics: raw images as they are (`/rigcal/<camera>/image_raw`,
//! in the bag's encoding, UYVY as YUYV and mono16 as mono8),
//! compressed ones byte for byte, poses on `/rigcal/odom`, each stream
//! numbered in file order. A damaged bag is an error (nothing is written):
//! a converted recording holds the whole bag or nothing.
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
    /// The folder of images, or an MCAP bag (with --topic).
    pub folder: PathBuf,
    /// A camera and the file-name pattern of its images (`*` wildcard),
    /// e.g. `left='left*.jpg'`; files are taken in name order.
    #[arg(long = "camera", value_parser = parse_camera)]
    pub cameras: Vec<(String, String)>,
    /// A bag's topic and what it is: a camera id or a pose stream (`odom`,
    /// `map`), e.g. `/camera/color/image_raw=rgb`; repeat for each topic.
    #[arg(long = "topic", value_parser = parse_topic)]
    pub topics: Vec<(String, String)>,
    /// With --topic: the robot base's tf frame, for poses from `/tf`.
    #[arg(long, default_value = rigcal_pipeline::DEFAULT_BASE_FRAME)]
    pub base_frame: String,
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

fn parse_topic(s: &str) -> Result<(String, String), String> {
    let (topic, target) = s.split_once('=').ok_or_else(|| {
        format!("'{s}' is not TOPIC=CAMERA or TOPIC=odom|map (e.g. /camera/color/image_raw=rgb)")
    })?;
    if topic.is_empty() || target.is_empty() {
        return Err(format!("'{s}': the topic and what it is are both needed"));
    }
    Ok((topic.to_string(), target.to_string()))
}

pub fn run(args: ConvertArgs) -> anyhow::Result<ExitCode> {
    let is_bag = args.folder.is_file();
    match (is_bag, args.cameras.is_empty(), args.topics.is_empty()) {
        (true, true, false) if args.poses.is_none() => return convert_bag(&args),
        (true, _, _) => bail!(
            "{} is a file: a bag is converted with --topic TOPIC=CAMERA|odom|map (and no --camera or --poses)",
            args.folder.display()
        ),
        (false, false, true) => {}
        (false, _, false) => bail!(
            "--topic maps the topics of an MCAP bag, but {} is not a file",
            args.folder.display()
        ),
        (false, true, true) => bail!("a folder of images needs at least one --camera CAMERA=PATTERN"),
    }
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
    let (pipeline_text, pipeline_name) = pipeline_metadata(&args)?;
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

/// The `--pipeline` text and its name, for the recording's metadata.
fn pipeline_metadata(args: &ConvertArgs) -> anyhow::Result<(String, String)> {
    Ok(match &args.pipeline {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the pipeline {}", p.display()))?;
            let name = rigcal_pipeline::parse(&text, p)
                .with_context(|| format!("{} is not a valid pipeline", p.display()))?
                .name;
            (text, name)
        }
        None => (String::new(), "converted".to_string()),
    })
}

/// A bag recorded elsewhere, through the `--topic` map, into a recording.
fn convert_bag(args: &ConvertArgs) -> anyhow::Result<ExitCode> {
    let entries: std::collections::BTreeMap<String, String> = args.topics.iter().cloned().collect();
    if entries.len() != args.topics.len() {
        bail!("a topic is given twice in --topic");
    }
    let map = rigcal_recording::TopicMap::new(&entries, &args.base_frame)
        .with_context(|| format!("--topic for {}", args.folder.display()))?;
    let (pipeline_text, pipeline_name) = pipeline_metadata(args)?;
    let tmp = temporary_path(&args.out)?;
    let written = (|| -> anyhow::Result<(usize, usize)> {
        // A finished bag's summary names a wrong or missing topic before
        // anything is read.
        rigcal_recording::read_summary_mapped(&args.folder, &map)?;
        let (_, mut stream) = rigcal_recording::open_recording_mapped(&args.folder, &map)?;
        let mut w = RecordingWriter::create(&tmp, &pipeline_text, &pipeline_name)?;
        let (mut frames, mut poses) = (0, 0);
        for item in stream.by_ref() {
            let item = item?;
            match item {
                rigcal_recording::ReplayItem::Pose(_) => poses += 1,
                _ => frames += 1,
            }
            w.write_item(&item)?;
        }
        if let Some(d) = stream.damage() {
            bail!("{} is damaged: {d}", args.folder.display());
        }
        if let Some(e) = stream.missing_mapped_topic() {
            return Err(e.into());
        }
        w.finish()?;
        std::fs::rename(&tmp, &args.out).with_context(|| {
            format!("cannot rename {} to {}", tmp.display(), args.out.display())
        })?;
        Ok((frames, poses))
    })();
    match written {
        Ok((frames, poses)) => {
            println!(
                "{}: {frames} frames and {poses} poses from {} mapped topic(s) of {}",
                args.out.display(),
                entries.len(),
                args.folder.display()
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

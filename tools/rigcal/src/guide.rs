//! `rigcal guide`: coverage guidance for a hand-held calibration, from
//! images, a corners.json or a recording.
//!
//! ```text
//! rigcal guide --board 9x6 --square 30mm IMAGES_OR_DIRS...
//! rigcal guide --corners corners.json
//! rigcal guide --recording REC.mcap [--camera ID] [--recorded-corners]
//! rigcal guide --device /dev/video0 --board 9x6 --square 30mm [--out DIR]
//!     [--width 1280 --height 720 --fourcc YUYV --fps 30] [--fake]
//! ```
//!
//! The views are taken in order, as a live camera would show them. Each
//! time the advice changes, a line says so (`after N views: next: ...`);
//! at the end each camera's whole status is printed: the X, Y, size and
//! skew bars, the sensor heat-map, the standard deviations, and either
//! "good enough" or the gaps and what to show next (see `rigcal-guide`).
//!
//! With `--device` (a live camera; repeat it for several) the guide is a
//! pipeline: it writes `DIR/guide.pipeline.toml` (capture -> detector ->
//! solver -> publisher, live mode) and runs it as `rigcal run` would, so
//! `rigcal` itself never links V4L2 (the capture node is its own binary,
//! `rigcal-capture`, found next to `rigcal` or on PATH). The solver takes a
//! view only when it differs from every one taken by more than
//! `--min-view-distance` (ROS camera_calibration's rule), shows the bars and
//! says each new piece of advice, and once every camera is good enough it
//! solves and the publisher writes the results into DIR; the run then ends
//! by itself. Ctrl-C before that ends it without a result.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use nalgebra::Vector2;
use rigcal_detector::DetectorStep;
use rigcal_guide::{Announcer, Guide, GuideOptions};
use rigcal_math::{Board, CameraModel};
use rigcal_messages::PixelFormat;
use rigcal_recording::{open_recording, ReplayItem};
use rigcal_report::corners::CornersFile;
use serde_json::json;

use crate::calibrate::{parse_board_size, parse_length_m, parse_model};

#[derive(clap::Args, Debug)]
pub struct GuideArgs {
    /// Images or directories of images, in the order they were taken.
    pub inputs: Vec<PathBuf>,
    /// Detected corners (what `rigcal detect --json` writes) instead of images.
    #[arg(long)]
    pub corners: Option<PathBuf>,
    /// An MCAP recording (its frames are detected as the pipeline does).
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// With --recording: only this camera (default: every camera).
    #[arg(long)]
    pub camera: Option<String>,
    /// With --recording: use the recorded corner topics instead of detecting.
    #[arg(long)]
    pub recorded_corners: bool,
    /// Inner corners of the chessboard, COLSxROWS (images; a recording's
    /// own pipeline says it otherwise).
    #[arg(long, value_parser = parse_board_size)]
    pub board: Option<(usize, usize)>,
    /// Square size with unit: 30mm, 3cm or 0.03m.
    #[arg(long, value_parser = parse_length_m)]
    pub square: Option<f64>,
    /// The model the running calibration fits.
    #[arg(long, default_value = "brown5", value_parser = parse_model)]
    pub model: CameraModel,
    /// Good enough once the projection uncertainty (1 sigma) is at most
    /// this over 90% of the image, pixels.
    #[arg(long, default_value_t = 0.3)]
    pub good_enough_px: f64,
    /// ... and at least this many views are in.
    #[arg(long, default_value_t = 10)]
    pub min_views: usize,
    /// Print the status as JSON (one object per camera) instead of text.
    #[arg(long)]
    pub json: bool,
    /// A live V4L2 camera (repeat for several): run the live guide.
    #[arg(long = "device", value_name = "PATH")]
    pub devices: Vec<String>,
    /// With --device: frame width asked of the driver.
    #[arg(long, default_value_t = 1280)]
    pub width: u32,
    /// With --device: frame height asked of the driver.
    #[arg(long, default_value_t = 720)]
    pub height: u32,
    /// With --device: pixel format asked of the driver: YUYV, MJPG or GREY/Y8.
    #[arg(long, default_value = "YUYV")]
    pub fourcc: String,
    /// With --device: frames per second asked of the driver.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// With --device: synthetic devices showing the board (a hand-held
    /// sweep) instead of V4L2, to try the guide without a camera.
    #[arg(long)]
    pub fake: bool,
    /// With --device: take a view only when it differs from every view
    /// taken by more than this (sum of X, Y, size and skew differences, as
    /// ROS camera_calibration; 0 takes every frame).
    #[arg(long, default_value_t = 0.2)]
    pub min_view_distance: f64,
    /// With --device: where the pipeline file and the results go.
    #[arg(long, default_value = "guide-out")]
    pub out: PathBuf,
}

struct Guides {
    /// Progress lines go to stderr, so stdout is only the JSON.
    json: bool,
    board: Board,
    options: GuideOptions,
    cameras: BTreeMap<String, Guide>,
    announcer: Announcer,
}

impl Guides {
    fn add(
        &mut self,
        camera: &str,
        name: &str,
        size: [u32; 2],
        corners: Vec<Option<Vector2<f64>>>,
    ) {
        let guide = self
            .cameras
            .entry(camera.to_string())
            .or_insert_with(|| Guide::new(self.board.clone(), size, self.options.clone()));
        if guide.image_size() != size {
            eprintln!(
                "warning: {name}: {}x{} pixels, but camera {camera} started at {}x{}; not used",
                size[0],
                size[1],
                guide.image_size()[0],
                guide.image_size()[1]
            );
            return;
        }
        // The running calibration only as often as it is worth (not after
        // every view: that would be quadratic in the views).
        if !guide.add(name, corners) || !guide.worth_solving() {
            return;
        }
        if let Some(line) = self.announcer.announce(camera, &guide.status()) {
            if self.json {
                eprintln!("{line}");
            } else {
                println!("{line}");
            }
        }
    }
}

pub fn run(args: GuideArgs) -> anyhow::Result<ExitCode> {
    if !args.devices.is_empty() {
        return live(&args);
    }
    let options = GuideOptions {
        model: args.model,
        good_enough_px: args.good_enough_px,
        min_views: args.min_views,
        ..GuideOptions::default()
    };
    let mut guides = match (&args.corners, &args.recording) {
        (Some(_), Some(_)) => bail!("give --corners or --recording, not both"),
        (Some(path), None) => {
            let set = CornersFile::load(path)?;
            let mut g = Guides {
                json: args.json,
                board: set.board.clone(),
                options,
                cameras: BTreeMap::new(),
                announcer: Announcer::default(),
            };
            for v in set.views {
                g.add("camera", &v.name, set.image_size, v.corners);
            }
            g
        }
        (None, Some(path)) => from_recording(&args, path, options)?,
        (None, None) => from_images(&args, options)?,
    };
    if guides.cameras.is_empty() {
        bail!("no view with enough of the board in the input");
    }
    if args.json {
        let all: BTreeMap<&String, rigcal_guide::GuideStatus> = guides
            .cameras
            .iter_mut()
            .map(|(id, g)| (id, g.status()))
            .collect();
        println!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        for (id, g) in guides.cameras.iter_mut() {
            println!("\n== camera {id}");
            print!("{}", g.status().render());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn board_of(args: &GuideArgs) -> anyhow::Result<Option<Board>> {
    match (args.board, args.square) {
        (Some((c, r)), Some(sq)) => Ok(Some(Board::new(c, r, sq)?)),
        (Some((c, r)), None) => Ok(Some(Board::new(c, r, 0.03)?)),
        (None, Some(_)) => bail!("--square needs --board"),
        (None, None) => Ok(None),
    }
}

fn from_images(args: &GuideArgs, options: GuideOptions) -> anyhow::Result<Guides> {
    if args.inputs.is_empty() {
        bail!("give image files or directories, --corners corners.json or --recording REC.mcap");
    }
    let Some(board) = board_of(args)? else {
        bail!("guiding from images needs --board COLSxROWS (e.g. --board 9x6 --square 30mm)");
    };
    let files = crate::detect::expand_inputs(&args.inputs)?;
    let detector = DetectorStep::new(board.cols() as u32, board.rows() as u32)?;
    let mut g = Guides {
        json: args.json,
        board,
        options,
        cameras: BTreeMap::new(),
        announcer: Announcer::default(),
    };
    for f in files {
        let gray = match rigcal_imageio::read_gray(&f) {
            Ok(g) => g,
            Err(e) => {
                eprintln!("warning: {}: {e}; skipped", f.display());
                continue;
            }
        };
        let header = rigcal_messages::FrameHeader::new(
            0,
            0,
            rigcal_messages::CameraId::new("camera").unwrap_or_default(),
            gray.width as u32,
            gray.height as u32,
            PixelFormat::Gray8,
        );
        let c = detector.process(&header, &gray.data);
        let name = f.display().to_string();
        g.add(
            "camera",
            &name,
            [gray.width as u32, gray.height as u32],
            points(&c),
        );
    }
    Ok(g)
}

fn points(c: &rigcal_messages::Corners) -> Vec<Option<Vector2<f64>>> {
    c.points()
        .into_iter()
        .map(|p| p.map(|(x, y)| Vector2::new(x, y)))
        .collect()
}

fn from_recording(
    args: &GuideArgs,
    path: &std::path::Path,
    options: GuideOptions,
) -> anyhow::Result<Guides> {
    let recording = rigcal_recording::session_recording(path).unwrap_or_else(|| path.to_path_buf());
    let (info, mut stream) = open_recording(&recording)?;
    let board = match board_of(args)? {
        Some(b) => b,
        None => {
            let Some(text) = info.pipeline_toml.as_deref() else {
                bail!(
                    "{}: holds no pipeline to take the board from; give --board and --square",
                    recording.display()
                );
            };
            let p = rigcal_pipeline::parse(text, &recording)
                .with_context(|| format!("{}: the recorded pipeline", recording.display()))?;
            Board::new(
                p.board.cols as usize,
                p.board.rows as usize,
                p.board.square_m,
            )?
        }
    };
    let detector = DetectorStep::new(board.cols() as u32, board.rows() as u32)?;
    let mut g = Guides {
        json: args.json,
        board,
        options,
        cameras: BTreeMap::new(),
        announcer: Announcer::default(),
    };
    let wanted = |id: &str| {
        id != rigcal_pipeline::DEPTH_STREAM && args.camera.as_deref().is_none_or(|c| c == id)
    };
    for item in stream.by_ref() {
        let item = item?;
        let corners = match &item {
            ReplayItem::Corners(c) if args.recorded_corners => Some((**c).clone()),
            ReplayItem::Frame { header, .. }
                if !args.recorded_corners && header.pixel_format() != Ok(PixelFormat::Depth16) =>
            {
                crate::solve_session::detect_recorded(&detector, &item)
            }
            ReplayItem::CompressedFrame { .. } if !args.recorded_corners => {
                crate::solve_session::detect_recorded(&detector, &item)
            }
            _ => None,
        };
        let Some(c) = corners else { continue };
        let id = c.camera_id.as_str().to_string();
        if !wanted(&id) || c.is_end_of_stream() {
            continue;
        }
        if (c.board_cols as usize, c.board_rows as usize) != (g.board.cols(), g.board.rows()) {
            continue;
        }
        let name = format!("{id} frame {}", c.frame_seq);
        g.add(&id, &name, [c.image_width, c.image_height], points(&c));
    }
    if let Some(d) = stream.damage() {
        eprintln!(
            "warning: {}: {d}; guided with the messages before it",
            recording.display()
        );
    }
    Ok(g)
}

/// `rigcal guide --device ...`: the live pipeline, written and run.
fn live(args: &GuideArgs) -> anyhow::Result<ExitCode> {
    if args.corners.is_some() || args.recording.is_some() || !args.inputs.is_empty() {
        bail!("--device guides a live camera; give it without images, --corners or --recording");
    }
    if args.json {
        bail!("--json is for images, corners and recordings; a live guide prints as it goes");
    }
    let Some(board) = board_of(args)? else {
        bail!("a live guide needs --board COLSxROWS and --square (e.g. --board 9x6 --square 30mm)");
    };
    let text = live_pipeline(args, &board)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join("guide.pipeline.toml");
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "rigcal guide: {} (Ctrl-C to stop; the run ends by itself once good enough)",
        path.display()
    );
    crate::run::run(crate::run::RunArgs {
        pipeline: Some(path),
        recording: None,
        out: Some(args.out.clone()),
        node: None,
        config: None,
    })
}

/// The live guide's pipeline: one capture node over every device, the
/// detector, the solver (view selection, solve once good enough) and the
/// publisher. Gray frames: the detector works on grey.
fn live_pipeline(args: &GuideArgs, board: &Board) -> anyhow::Result<String> {
    let fourcc = args.fourcc.to_ascii_uppercase();
    if !matches!(fourcc.as_str(), "YUYV" | "MJPG" | "GREY" | "Y8") {
        bail!(
            "--fourcc {}: a live guide takes YUYV, MJPG or GREY/Y8",
            args.fourcc
        );
    }
    if args.width < 16 || args.height < 16 || args.width > 8192 || args.height > 8192 {
        bail!(
            "--width/--height {}x{}: 16..8192 pixels",
            args.width,
            args.height
        );
    }
    if args.fps == 0 || args.fps > 240 {
        bail!("--fps {}: 1..240", args.fps);
    }
    if !(0.0..=4.0).contains(&args.min_view_distance) {
        bail!("--min-view-distance {}: 0 to 4", args.min_view_distance);
    }
    let ids: Vec<String> = match (&args.camera, args.devices.len()) {
        (Some(id), 1) => vec![id.clone()],
        (Some(_), _) => bail!("--camera names the one camera of a single --device"),
        (None, n) => (0..n).map(|i| format!("cam{i}")).collect(),
    };
    let tag = std::process::id();
    let frame_bytes = args.width as u64 * args.height as u64;
    let devices: Vec<_> = args
        .devices
        .iter()
        .zip(&ids)
        .map(|(path, id)| {
            json!({ "path": path, "camera": id, "width": args.width, "height": args.height,
                    "fourcc": fourcc, "fps": args.fps, "format": "gray8" })
        })
        .collect();
    let frame_outputs: serde_json::Map<String, serde_json::Value> = ids
        .iter()
        .map(|id| {
            let port = json!({ "type": "Frame", "max_bytes": frame_bytes, "queue_depth": 2, "subscribers": 2 });
            (id.clone(), port)
        })
        .collect();
    let detector_inputs: serde_json::Map<String, serde_json::Value> = ids
        .iter()
        .map(|id| (id.clone(), json!(format!("capture/{id}"))))
        .collect();
    // Built as a document and serialized, so every path and name is quoted
    // by the TOML writer and the file parses whatever they contain.
    let doc = json!({
        "pipeline": { "name": "guide", "mode": "live" },
        "runtime": {
            "iceoryx2_prefix": format!("rigcal_guide_{tag}_"),
            "iceoryx2_root": format!("/tmp/rigcal-iceoryx2/guide-{tag}"),
        },
        "board": { "cols": board.cols(), "rows": board.rows(), "square_m": board.square_m() },
        "cameras": ids.iter().map(|id| json!({ "id": id })).collect::<Vec<_>>(),
        "nodes": {
            "capture": {
                "kind": "capture",
                "params": { "fake": args.fake, "devices": devices },
                "outputs": frame_outputs,
            },
            "detector": {
                "kind": "detector",
                "params": { "threads": 2 },
                "inputs": detector_inputs,
                "outputs": { "corners": { "type": "Corners", "queue_depth": 16, "subscribers": 2 } },
            },
            "solver": {
                "kind": "solver",
                "params": {
                    "model": args.model.to_string(),
                    "min_view_distance": args.min_view_distance,
                    "until_good_enough": true,
                    "good_enough_px": args.good_enough_px,
                    "min_views": args.min_views,
                },
                "inputs": { "corners": "detector/corners" },
                "outputs": { "result": { "type": "CalibrationResult", "max_bytes": 4194304,
                                         "queue_depth": 4, "subscribers": 2, "history": 2 } },
            },
            "publisher": { "kind": "publisher", "inputs": { "result": "solver/result" } },
        },
    });
    let body = toml::to_string(&doc).context("writing the guide's pipeline")?;
    Ok(format!(
        "# Written by `rigcal guide --device`: a live hand-held calibration.\n{body}"
    ))
}

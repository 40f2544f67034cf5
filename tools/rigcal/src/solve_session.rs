//! `rigcal solve-session`: the offline solve of a recorded calibration
//! session, the same computation as the pipeline's solver, without starting
//! the pipeline.
//!
//! ```text
//! rigcal solve-session --recording session.mcap [--scene scene.toml] [--recorded-corners] [--out DIR]
//! ```
//!
//! Contract: it solves every recording the pipeline solves, the way the
//! recording's own pipeline (its metadata record) says: the board, the
//! cameras, the `[scene]` (none: intrinsics and camera-to-camera only), and
//! the solver node's `model`, `fix_k3`, `min_corners` and `reference`.
//! Frames are read as replay sends them (compressed images decoded to
//! Gray8; frames by the camera the reader names), their corners found by
//! the detector node's own step ([`rigcal_detector::DetectorStep`], so the
//! same pixel formats and the same conversion), and every message goes
//! through the solver's intake ([`rigcal_session::Intake`]) and solve
//! ([`rigcal_session::solve`]). So its files are those of `rigcal run` on
//! the same recording. `--scene` (a TOML file with a `[scene]` table)
//! overrides the recorded scene; `--recorded-corners` uses the recording's
//! corner topics instead of detecting. Writes `DIR/<camera>/calibration.json`
//! per camera, `DIR/summary.json` with every extrinsic, and the other
//! formats (`rigcal_export::write_result_files`). The provenance lists the
//! `--pipeline` file (none when the recording's own pipeline is followed;
//! its text is there either way) and the recording read, with SHA-256.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use rigcal_detector::DetectorStep;
use rigcal_messages::{Corners, FrameHeader, PixelFormat};
use rigcal_pipeline::{NodeParams, PortType, SolverParams, DEPTH_STREAM};
use rigcal_recording::{open_recording, ReplayItem};
use rigcal_session::{solve, Intake, IntakeConfig, IntakeMessage, Scene, SessionAssembler};

/// The arguments of `rigcal solve-session`.
#[derive(clap::Args, Debug)]
pub struct SolveSessionArgs {
    /// The MCAP recording of the session.
    #[arg(long)]
    recording: PathBuf,
    /// A TOML file with the `[scene]` table (default: the recording's metadata).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Use the recording's corner topics instead of detecting corners.
    #[arg(long)]
    recorded_corners: bool,
    /// The camera whose base extrinsic is solved directly (default: the
    /// solver's `reference`, else the first camera of the pipeline).
    #[arg(long)]
    reference: Option<String>,
    /// Solve as this pipeline.toml says (its board, cameras, `[scene]` and
    /// solver params) instead of the pipeline the recording carries: what
    /// `rigcal run PIPELINE --recording RECORDING` computes.
    #[arg(long)]
    pipeline: Option<PathBuf>,
    /// Where the result files go.
    #[arg(long, default_value = "out")]
    out: PathBuf,
}

/// What the solve takes from the recording's pipeline (or, without one,
/// from `--scene` and the defaults).
struct Setup {
    board: rigcal_pipeline::BoardSpec,
    cameras: Option<Vec<String>>,
    params: SolverParams,
    scene: Option<Scene>,
    /// Whether the pipeline's solver reads registered depth.
    depth: bool,
}

fn setup(
    args: &SolveSessionArgs,
    pipeline_toml: Option<&str>,
    pipeline_path: &Path,
) -> anyhow::Result<Setup> {
    let scene_override = match &args.scene {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            Some(Scene::from_toml(&text).with_context(|| p.display().to_string())?)
        }
        None => None,
    };
    let Some(text) = pipeline_toml else {
        let Some(scene) = scene_override else {
            bail!(
                "{} holds no pipeline metadata; give --scene",
                args.recording.display()
            );
        };
        let b = &scene.board;
        return Ok(Setup {
            board: rigcal_pipeline::BoardSpec {
                cols: b.cols() as u32,
                rows: b.rows() as u32,
                square_m: b.square_m(),
            },
            cameras: None,
            params: SolverParams {
                reference: args.reference.clone(),
                ..SolverParams::default()
            },
            scene: Some(scene),
            depth: true,
        });
    };
    let pipeline = rigcal_pipeline::parse(text, pipeline_path)
        .with_context(|| format!("{}: the pipeline", pipeline_path.display()))?;
    let solver = pipeline
        .active_nodes()
        .find(|n| matches!(n.params, NodeParams::Solver(_)));
    let (mut params, depth) = match solver {
        Some(n) => {
            let NodeParams::Solver(p) = &n.params else {
                unreachable!("matched above")
            };
            (p.clone(), n.inputs.iter().any(|i| i.ty == PortType::Frame))
        }
        None => (SolverParams::default(), false),
    };
    if args.reference.is_some() {
        params.reference = args.reference.clone();
    }
    let scene = match scene_override {
        Some(s) => Some(s),
        None => pipeline
            .scene
            .as_ref()
            .map(Scene::from_config)
            .transpose()
            .with_context(|| format!("{}: the [scene]", pipeline_path.display()))?,
    };
    Ok(Setup {
        board: pipeline.board,
        cameras: Some(pipeline.cameras.iter().map(|c| c.id.clone()).collect()),
        params,
        scene,
        depth,
    })
}

/// The corners of a recorded frame, found as the pipeline finds them: a raw
/// frame as it is, a compressed image decoded to Gray8 as replay sends it
/// (an unreadable image as an empty frame, which has no board, with a
/// warning), both through the detector node's own step. `None` for items
/// that are not frames. Depth frames are the caller's to leave out.
pub fn detect_recorded(detector: &DetectorStep, item: &ReplayItem) -> Option<Corners> {
    match item {
        ReplayItem::Frame { header, pixels } => Some(detector.process(header, pixels)),
        ReplayItem::CompressedFrame {
            camera,
            seq,
            stamp_ns,
            data,
            ..
        } => {
            let gray = rigcal_imageio::decode_gray(data).unwrap_or_else(|e| {
                eprintln!("skipping unreadable image {camera} frame {seq}: {e}");
                rigcal_imageio::GrayBuffer {
                    data: Vec::new(),
                    width: 0,
                    height: 0,
                }
            });
            let header = FrameHeader::new(
                *seq,
                *stamp_ns,
                *camera,
                gray.width as u32,
                gray.height as u32,
                PixelFormat::Gray8,
            );
            Some(detector.process(&header, &gray.data))
        }
        _ => None,
    }
}

/// Solves the recording and writes the result files.
pub fn run(args: SolveSessionArgs) -> anyhow::Result<ExitCode> {
    let recording = rigcal_recording::session_recording(&args.recording)
        .unwrap_or_else(|| args.recording.clone());
    let (info, mut stream) = open_recording(&recording)?;
    // The pipeline text the solve follows, for the files' provenance.
    let pipeline_text = match &args.pipeline {
        Some(p) => Some(
            std::fs::read_to_string(p)
                .with_context(|| format!("cannot read pipeline file {}", p.display()))?,
        ),
        None => info.pipeline_toml.clone(),
    };
    let setup = match &args.pipeline {
        Some(p) => setup(&args, pipeline_text.as_deref(), p)?,
        None => setup(&args, pipeline_text.as_deref(), &args.recording)?,
    };
    let detector = DetectorStep::new(setup.board.cols, setup.board.rows)?;
    let mut intake = Intake::new(IntakeConfig {
        board: (setup.board.cols, setup.board.rows),
        cameras: setup.cameras.clone(),
        min_corners: setup.params.min_corners,
        reference: setup.params.reference.clone(),
        min_view_distance: setup.params.min_view_distance,
    });
    let is_camera = |id: &str| {
        id != DEPTH_STREAM
            && setup
                .cameras
                .as_ref()
                .is_none_or(|c| c.iter().any(|k| k == id))
    };
    let mut asm = SessionAssembler::new();
    let mut views = 0usize;
    let mut take = |asm: &mut SessionAssembler, m: IntakeMessage<'_>| {
        let taken = intake.accept(m);
        if let Some(why) = &taken.rejected {
            eprintln!("not used: {why}");
        }
        for e in taken.entries {
            if let Some(event) = e.event {
                if matches!(event, rigcal_session::Event::Corners { .. }) {
                    views += 1;
                }
                asm.push(e.stamp_ns, event);
            }
        }
    };
    // Streamed: a recording's images never have to fit in memory at once.
    let bar = indicatif::ProgressBar::new_spinner();
    for item in stream.by_ref() {
        let item = &item?;
        bar.inc(1);
        match item {
            ReplayItem::Pose(p) => take(&mut asm, IntakeMessage::Pose(p)),
            ReplayItem::Lift(l) => take(&mut asm, IntakeMessage::Lift(l)),
            ReplayItem::Command(c) => take(&mut asm, IntakeMessage::Command(c)),
            ReplayItem::Frame { header, pixels } => {
                let id = header.camera_id.as_str();
                let depth = if setup.cameras.is_some() {
                    id == DEPTH_STREAM
                } else {
                    header.pixel_format() == Ok(PixelFormat::Depth16)
                };
                if depth {
                    if setup.depth {
                        take(&mut asm, IntakeMessage::Depth(header, pixels));
                    }
                } else if is_camera(id) && !args.recorded_corners {
                    if let Some(corners) = detect_recorded(&detector, item) {
                        take(&mut asm, IntakeMessage::Corners(&corners));
                    }
                }
            }
            ReplayItem::CompressedFrame { camera, .. }
                if is_camera(camera.as_str()) && !args.recorded_corners =>
            {
                if let Some(corners) = detect_recorded(&detector, item) {
                    take(&mut asm, IntakeMessage::Corners(&corners));
                }
            }
            ReplayItem::Corners(c) if args.recorded_corners => {
                take(&mut asm, IntakeMessage::Corners(c))
            }
            _ => {}
        }
    }
    bar.finish_and_clear();
    if let Some(d) = stream.damage() {
        eprintln!(
            "warning: {}: {d}; solved with the messages before it",
            recording.display()
        );
    }
    if views == 0 {
        bail!("{}: no views with a board", args.recording.display());
    }
    let board = rigcal_math::Board::new(
        setup.board.cols as usize,
        setup.board.rows as usize,
        setup.board.square_m,
    )?;
    let result = solve(
        &board,
        setup.scene.as_ref(),
        &asm,
        &rigcal_solver::step::calibration_options(&setup.params),
        intake.reference(),
    );
    let provenance = rigcal_report::calibration::Provenance::of_session(
        args.pipeline.as_deref(),
        pipeline_text.as_deref(),
        std::slice::from_ref(&recording),
    )?;
    let files: Vec<(String, rigcal_report::calibration::CalibrationFile)> = result
        .files
        .iter()
        .map(|(id, f)| {
            let mut f = f.clone();
            f.provenance = Some(provenance.clone());
            (id.clone(), f)
        })
        .collect();
    let summary = result.summary_json();
    let report = rigcal_export::write_result_files(
        &args.out,
        &files,
        Some(&summary),
        rigcal_export::Layout::PerCamera,
    )?;
    for (id, f) in &files {
        println!(
            "{id}: {} views, RMS {:.3} px -> {}",
            f.views.iter().filter(|v| v.used).count(),
            f.rms_px,
            args.out
                .join(id)
                .join(rigcal_export::files::CALIBRATION)
                .display()
        );
    }
    for e in &result.extrinsics {
        let m = &e.matrix;
        let s = &e.std_dev;
        let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
        println!(
            "  {} -> {} [{}]: t = ({:.4}, {:.4}, {:.4}) m, sd x/y/z {}/{}/{} mm, roll/pitch/yaw {}/{}/{} deg",
            e.parent, e.child, e.method, m[0][3], m[1][3], m[2][3], f(s.x_mm), f(s.y_mm), f(s.z_mm), f(s.roll_deg), f(s.pitch_deg), f(s.yaw_deg)
        );
    }
    for s in &result.skipped {
        println!("  {} for {}: not run: {}", s.method, s.child, s.reason);
    }
    crate::export::finish(report)
}

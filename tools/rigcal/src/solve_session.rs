//! `rigcal solve-session`: the offline solve of a recorded calibration
//! session, the same computation as the pipeline's solver
//! ([`rigcal_session::solve`]), without starting the pipeline.
//!
//! ```text
//! rigcal solve-session --recording session.mcap [--scene scene.toml] [--recorded-corners] [--out DIR]
//! ```
//!
//! The scene comes from `--scene` (a TOML file with a `[scene]` table) or
//! else from the recording's own pipeline metadata. Corners are detected in
//! the recorded frames unless `--recorded-corners` uses the recording's
//! corner topics. Writes `DIR/<camera>/calibration.json` per camera and
//! `DIR/summary.json` with every extrinsic.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use nalgebra::Vector2;
use rigcal_detect::{
    detect_chessboard, rgb_to_gray, BoardSize, DetectorConfig, GrayBuffer, GrayImage,
};
use rigcal_messages::PixelFormat;
use rigcal_recording::{open_recording, ReplayItem};
use rigcal_session::{sample_depth16, solve, Event, Scene, SessionAssembler};
use rigcal_solver::{robot_event, robot_stamp, Message};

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
    /// The camera whose base extrinsic is solved directly (default: the first camera in the recording).
    #[arg(long)]
    reference: Option<String>,
    #[arg(long, default_value = "out")]
    out: PathBuf,
}

pub fn run(args: SolveSessionArgs) -> anyhow::Result<ExitCode> {
    let recording = rigcal_recording::session_recording(&args.recording)
        .unwrap_or_else(|| args.recording.clone());
    let (info, mut stream) = open_recording(&recording)?;
    let scene = match &args.scene {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            Scene::from_toml(&text).with_context(|| p.display().to_string())?
        }
        None => {
            let Some(text) = info.pipeline_toml.as_deref() else {
                bail!(
                    "{} holds no pipeline metadata; give --scene",
                    args.recording.display()
                );
            };
            Scene::from_toml(text)
                .with_context(|| format!("{}: the recorded [scene]", args.recording.display()))?
        }
    };
    let size = BoardSize::new(scene.board.cols(), scene.board.rows())?;
    let config = DetectorConfig::new(size);
    let mut asm = SessionAssembler::new();
    // Depth frames are registered to the reference camera (the first camera
    // with a board unless --reference says otherwise) and paired with its
    // frame of the same sequence number.
    let mut depth: BTreeMap<u64, (u32, u32, Vec<u8>)> = BTreeMap::new();
    let mut reference_corners: BTreeMap<u64, Vec<Option<[f64; 2]>>> = BTreeMap::new();
    let mut first_camera: Option<String> = args.reference.clone();
    // Streamed: a recording's images never have to fit in memory at once.
    let bar = indicatif::ProgressBar::new_spinner();
    for item in stream.by_ref() {
        let item = &item?;
        bar.inc(1);
        let stamp = item.stamp_ns();
        match item {
            ReplayItem::Pose(p) => push_robot(&mut asm, Message::Pose(p)),
            ReplayItem::Lift(l) => push_robot(&mut asm, Message::Lift(l)),
            ReplayItem::Command(c) => push_robot(&mut asm, Message::Command(c)),
            ReplayItem::Frame { header, pixels } => {
                let format = match header.pixel_format() {
                    Ok(f) => f,
                    Err(e) => {
                        asm.notes.push(format!("frame {}: {e}", header.seq));
                        continue;
                    }
                };
                if format == PixelFormat::Depth16 {
                    match reference_corners.get(&header.seq) {
                        Some(corners) => asm.push(
                            stamp,
                            Event::CornerDepth {
                                camera: first_camera.clone().unwrap_or_default(),
                                frame_seq: header.seq,
                                depth_m: sample_depth16(
                                    pixels,
                                    header.width,
                                    header.height,
                                    corners,
                                ),
                            },
                        ),
                        None => {
                            depth.insert(header.seq, (header.width, header.height, pixels.clone()));
                        }
                    }
                    continue;
                }
                if args.recorded_corners {
                    continue;
                }
                let (w, h) = (header.width as usize, header.height as usize);
                let gray = match format {
                    PixelFormat::Gray8 => {
                        GrayImage::new(pixels, w, h, header.stride as usize).map(|g| GrayBuffer {
                            data: (0..h).flat_map(|y| g.row(y).iter().copied()).collect(),
                            width: w,
                            height: h,
                        })
                    }
                    PixelFormat::Rgb8 => rgb_to_gray(pixels, w, h),
                    other => {
                        asm.notes.push(format!(
                            "frame {}: pixel format {other:?} is not decoded here",
                            header.seq
                        ));
                        continue;
                    }
                };
                let gray = match gray {
                    Ok(g) => g,
                    Err(e) => {
                        asm.notes
                            .push(format!("frame {} of {}: {e}", header.seq, header.camera_id));
                        continue;
                    }
                };
                let det = detect_chessboard(&gray.view(), &config);
                let corners: Vec<Option<Vector2<f64>>> = det
                    .grid()
                    .iter()
                    .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
                    .collect();
                if corners.iter().all(|c| c.is_none()) {
                    continue;
                }
                push_corners(
                    &mut asm,
                    &mut first_camera,
                    &mut depth,
                    &mut reference_corners,
                    stamp,
                    header.camera_id.as_str(),
                    header.seq,
                    [header.width, header.height],
                    &corners,
                );
            }
            ReplayItem::Corners(c) if args.recorded_corners => {
                let n = (c.board_cols * c.board_rows) as usize;
                if n != scene.board.corner_count() {
                    asm.notes.push(format!(
                        "corners {}: a {}x{} board, not the scene's",
                        c.frame_seq, c.board_cols, c.board_rows
                    ));
                    continue;
                }
                let corners: Vec<Option<Vector2<f64>>> = c.corners[..n]
                    .iter()
                    .map(|k| {
                        (k.valid != 0 && k.x.is_finite() && k.y.is_finite())
                            .then(|| Vector2::new(k.x, k.y))
                    })
                    .collect();
                push_corners(
                    &mut asm,
                    &mut first_camera,
                    &mut depth,
                    &mut reference_corners,
                    stamp,
                    c.camera_id.as_str(),
                    c.frame_seq,
                    [c.image_width, c.image_height],
                    &corners,
                );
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
    if asm.is_empty() {
        bail!("{}: no views with a board", args.recording.display());
    }
    let reference = first_camera;
    let result = solve(
        &scene.board,
        Some(&scene),
        &asm,
        &rigcal_math::calibrate::CalibrationOptions::default(),
        reference.as_deref(),
    );
    for (id, f) in &result.files {
        let p = args.out.join(id).join("calibration.json");
        rigcal_report::write_atomic(&p, f.to_json().as_bytes())?;
        println!(
            "{id}: {} views, RMS {:.3} px -> {}",
            f.views.iter().filter(|v| v.used).count(),
            f.rms_px,
            p.display()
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
    rigcal_report::write_atomic(
        &args.out.join("summary.json"),
        result.summary_json().as_bytes(),
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Push what a pose, lift state or command adds (the solver node's own
/// reading of it), or note why it cannot be used.
fn push_robot(asm: &mut SessionAssembler, m: Message<'_>) {
    match robot_event(m) {
        Ok(Some((stamp, event))) => asm.push(stamp, event),
        Ok(None) => {}
        Err(why) => asm.push(
            robot_stamp(m),
            Event::Note {
                text: format!("{why}; ignored"),
            },
        ),
    }
}

/// Push a camera's corners, and for the reference camera (the first one
/// unless given) the registered depth at each corner of the same frame
/// when that frame came first.
#[allow(clippy::too_many_arguments)]
fn push_corners(
    asm: &mut SessionAssembler,
    reference: &mut Option<String>,
    depth: &mut BTreeMap<u64, (u32, u32, Vec<u8>)>,
    reference_corners: &mut BTreeMap<u64, Vec<Option<[f64; 2]>>>,
    stamp_ns: u64,
    camera: &str,
    seq: u64,
    image_size: [u32; 2],
    corners: &[Option<Vector2<f64>>],
) {
    asm.push(stamp_ns, Event::corners(camera, seq, image_size, corners));
    let reference = reference.get_or_insert_with(|| camera.to_string());
    if reference != camera {
        return;
    }
    let corners: Vec<Option<[f64; 2]>> = corners.iter().map(|c| c.map(|v| [v.x, v.y])).collect();
    if let Some((w, h, d)) = depth.remove(&seq) {
        asm.push(
            stamp_ns,
            Event::CornerDepth {
                camera: camera.to_string(),
                frame_seq: seq,
                depth_m: sample_depth16(&d, w, h, &corners),
            },
        );
    }
    reference_corners.insert(seq, corners);
}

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

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use nalgebra::Vector2;
use rigcal_detect::{
    detect_chessboard, rgb_to_gray, BoardSize, DetectorConfig, GrayBuffer, GrayImage,
};
use rigcal_messages::{CameraId, PixelFormat};
use rigcal_recording::{open_recording, ReplayItem};
use rigcal_session::{solve, DepthPairing, Event, Scene, SessionAssembler};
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
    let mut depth: DepthPairing<u64> = DepthPairing::new(args.reference.clone());
    // Streamed: a recording's images never have to fit in memory at once.
    let bar = indicatif::ProgressBar::new_spinner();
    for item in stream.by_ref() {
        let item = &item?;
        bar.inc(1);
        let stamp = item.stamp_ns();
        // The corners this message gives: (camera, frame, image size, corners).
        let found = match item {
            ReplayItem::Pose(p) => {
                push_robot(&mut asm, Message::Pose(p));
                None
            }
            ReplayItem::Lift(l) => {
                push_robot(&mut asm, Message::Lift(l));
                None
            }
            ReplayItem::Command(c) => {
                push_robot(&mut asm, Message::Command(c));
                None
            }
            ReplayItem::Frame { header, pixels } => {
                let format = match header.pixel_format() {
                    Ok(f) => f,
                    Err(e) => {
                        asm.notes.push(format!("frame {}: {e}", header.seq));
                        continue;
                    }
                };
                if format == PixelFormat::Depth16 {
                    let pair = depth.depth(stamp, header.seq, header.width, header.height, pixels);
                    if let Some((stamp, event)) = pair {
                        asm.push(stamp, event);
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
                let gray = gray.map_err(|e| e.to_string());
                detect_view(&mut asm, &config, header.camera_id, header.seq, gray)
            }
            ReplayItem::CompressedFrame {
                camera, seq, data, ..
            } if !args.recorded_corners => {
                let gray = rigcal_imageio::decode_gray(data).map_err(|e| e.to_string());
                detect_view(&mut asm, &config, *camera, *seq, gray)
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
                Some((
                    c.camera_id,
                    c.frame_seq,
                    [c.image_width, c.image_height],
                    corners,
                ))
            }
            _ => None,
        };
        if let Some((camera, seq, size, corners)) = found {
            let event = Event::corners(camera.as_str(), seq, size, &corners);
            // The reference camera's corners may complete a depth pair.
            let pair = match &event {
                Event::Corners { corners, .. } => depth.corners(camera.as_str(), seq, corners),
                _ => None,
            };
            asm.push(stamp, event);
            if let Some((depth_stamp, pair)) = pair {
                asm.push(depth_stamp, pair);
            }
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
    let reference = depth.camera().map(str::to_string);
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
/// A view's corners: camera, frame, image size, corners (row-major).
type View = (CameraId, u64, [u32; 2], Vec<Option<Vector2<f64>>>);

/// The corners of one decoded frame, or a note on why there are none.
fn detect_view(
    asm: &mut SessionAssembler,
    config: &DetectorConfig,
    camera: CameraId,
    seq: u64,
    gray: Result<GrayBuffer, String>,
) -> Option<View> {
    let gray = match gray {
        Ok(g) => g,
        Err(e) => {
            asm.notes.push(format!("frame {seq} of {camera}: {e}"));
            return None;
        }
    };
    let det = detect_chessboard(&gray.view(), config);
    let corners: Vec<Option<Vector2<f64>>> = det
        .grid()
        .iter()
        .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
        .collect();
    if corners.iter().all(|c| c.is_none()) {
        return None;
    }
    let size = [gray.width as u32, gray.height as u32];
    Some((camera, seq, size, corners))
}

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

//! The simulated cameras (`sim-camera`): see
//! `rigcal_pipeline::SimCameraParams`.
//!
//! Contract:
//! * on a capture request it takes the sim robot's latest true pose and
//!   asks the simulated rig for the board's true height (`GET
//!   <rig_url>/sim/truth`), renders every camera through its true
//!   intrinsics and mount (`rigcal_sim::render_frame`), and publishes one
//!   frame per camera (and registered depth of the first on `depth`), all
//!   numbered by the capture and stamped on the run's clock at or after the
//!   request; with `corner_noise_px` and a `corners` output, also every
//!   camera's true corners plus that noise (`rigcal_sim::noisy_corners`),
//!   with the frames' numbers and stamps;
//! * a capture it cannot render (no true pose yet, the rig's truth not
//!   answering) publishes nothing and says why: the sequencer's capture
//!   timeout then applies, as with a real camera that drops a frame;
//! * on the procedure's finish it ends every stream and writes
//!   `<out_dir>/truth.json` (the views the sequencer did not reject);
//! * it runs until stopped.

use std::time::Duration;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rigcal_math::extrinsics::Planar;
use rigcal_math::{synth, Board, Camera};
use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, SimCameraParams};
use rigcal_runtime::{Runtime, RuntimeError, SliceOutput, Wake};
use rigcal_sim::{TruthView, Unit};

/// Why the node ended.
#[derive(Debug, thiserror::Error)]
pub enum SimCameraError {
    /// A port failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Started with another kind's params.
    #[error("the sim-camera was started with another kind's params")]
    WrongParams,
    /// The config describes no usable camera, board or scene.
    #[error("sim-camera: {0}")]
    Config(String),
    /// `truth.json` could not be written.
    #[error(transparent)]
    Write(#[from] rigcal_report::ReportError),
}

impl rigcal_runtime::NodeError for SimCameraError {
    fn is_final(&self) -> bool {
        matches!(self, Self::Config(_) | Self::WrongParams)
    }
}

/// The cameras the params describe (presets by id where none is given).
pub fn units(p: &SimCameraParams, cameras: &[String]) -> Result<Vec<Unit>, String> {
    if p.units.is_empty() {
        let first = cameras.first().ok_or("the pipeline lists no camera")?;
        let mut u = rigcal_sim::unit(first)
            .or_else(|| rigcal_sim::unit("rgb"))
            .ok_or("no preset")?;
        u.id = first.clone();
        let mut out = vec![u];
        for id in &cameras[1..] {
            out.push(rigcal_sim::unit(id).ok_or_else(|| {
                format!("camera `{id}` has no preset (rgb, ir_left, ir_right): describe it in params.units")
            })?);
        }
        return Ok(out);
    }
    p.units
        .iter()
        .map(|u| {
            let model: rigcal_math::CameraModel = u
                .model
                .parse()
                .map_err(|e| format!("camera `{}`: {e}", u.id))?;
            let mut params = u.intrinsics.to_vec();
            params.extend(&u.distortion);
            let camera = Camera::from_params(model, &params)
                .map_err(|e| format!("camera `{}`: {e}", u.id))?;
            Ok(Unit {
                id: u.id.clone(),
                camera,
                first_from_this: u
                    .first_from_this
                    .as_ref()
                    .map_or(Isometry3::identity(), rigcal_session::pose_isometry),
                format: if u.format == "gray8" {
                    PixelFormat::Gray8
                } else {
                    PixelFormat::Rgb8
                },
                image_size: u.image_size,
            })
        })
        .collect()
}

/// Takes every queued true pose of the sim robot, keeping the last.
fn drain_truth(
    truth: &rigcal_runtime::Input<'_, Pose>,
    latest: &mut Option<Planar>,
) -> Result<(), SimCameraError> {
    while let Some(t) = truth.receive()? {
        if t.frame() == Ok(PoseFrame::Truth) {
            *latest = Some(rigcal_session::intake::planar(&t));
        }
    }
    Ok(())
}

struct Capture {
    view: TruthView,
    rejected: bool,
}

/// Runs the cameras until stopped.
pub fn run(rt: Runtime) -> Result<(), SimCameraError> {
    let NodeParams::SimCamera(p) = rt.config().params.clone() else {
        return Err(SimCameraError::WrongParams);
    };
    let cfg = rt.config();
    let units = units(&p, &cfg.cameras).map_err(SimCameraError::Config)?;
    let b = cfg.board;
    let board = Board::new(b.cols as usize, b.rows as usize, b.square_m)
        .map_err(|e| SimCameraError::Config(format!("board: {e}")))?;
    let scene = cfg
        .scene
        .as_ref()
        .ok_or_else(|| {
            SimCameraError::Config("the pipeline has no [scene] (the rig to render)".into())
        })
        .and_then(|s| {
            rigcal_session::Scene::from_config(s).map_err(|e| SimCameraError::Config(e.to_string()))
        })?;
    let mount = p.mount.as_ref().map_or(
        synth::SessionSpec::paper_like().base_from_camera,
        rigcal_session::pose_isometry,
    );
    let commands = rt.input::<Command>("commands")?;
    let truth = rt.input::<Pose>("truth")?;
    let mut outputs: Vec<(usize, SliceOutput<'_, FrameHeader>)> = Vec::new();
    for (i, u) in units.iter().enumerate() {
        if cfg.output(&u.id).is_some() {
            outputs.push((i, rt.slice_output::<FrameHeader>(&u.id)?));
        }
    }
    let corners_out = match (cfg.output("corners"), p.corner_noise_px) {
        (Some(_), Some(sigma)) => Some((rt.output::<Corners>("corners")?, sigma)),
        _ => None,
    };
    let mut corner_rng = synth::rng(p.seed ^ 0x5eed);
    let depth = match cfg.output(rigcal_pipeline::DEPTH_STREAM) {
        Some(_) => Some(rt.slice_output::<FrameHeader>(rigcal_pipeline::DEPTH_STREAM)?),
        None => None,
    };
    let rig = rigcal_liftrig::client::RigClient::new(
        &p.rig_url,
        Default::default(),
        Duration::from_secs(2),
    )
    .map_err(|e| SimCameraError::Config(format!("rig_url: {e}")))?;
    rt.report_ready();

    let mut true_pose: Option<Planar> = None;
    let mut captures: Vec<Capture> = Vec::new();
    let mut n = 0u64;
    let mut station = 0usize;
    let mut waypoint = 0usize;
    let mut stations_seen = 0usize;
    let mut depth_rng = synth::rng(p.seed ^ 0xdeb7);
    let mut finished = false;
    loop {
        if rt.wait(
            &[commands.listener(), truth.listener()],
            Duration::from_millis(20),
        )? == Wake::Stop
        {
            return Ok(());
        }
        drain_truth(&truth, &mut true_pose)?;
        while let Some(c) = commands.receive()? {
            match c.kind() {
                Ok(CommandKind::GoToWaypoint) => {
                    station = stations_seen;
                    stations_seen += 1;
                    waypoint = c.waypoint as usize;
                }
                Ok(CommandKind::CaptureNow) if !finished => {
                    // The latest truth, not one queued before the request.
                    drain_truth(&truth, &mut true_pose)?;
                    let Some(base) = true_pose else {
                        eprintln!(
                            "capture {}: no true pose from the sim robot yet; no frames",
                            c.seq
                        );
                        continue;
                    };
                    let height_mm = match rig.truth() {
                        Ok(t) if t.height_mm.is_finite() => t.height_mm,
                        Ok(t) => {
                            eprintln!(
                                "capture {}: the rig's true height is {}; no frames",
                                c.seq, t.height_mm
                            );
                            continue;
                        }
                        Err(e) => {
                            eprintln!("capture {}: the rig's truth: {e}; no frames", c.seq);
                            continue;
                        }
                    };
                    n += 1;
                    let stamp = rt.now_ns().max(c.stamp_ns);
                    let blur = if p.blurred_captures.contains(&(n as u32)) {
                        4.0
                    } else {
                        p.blur_sigma
                    };
                    let params = rigcal_sim::render_params(blur, p.noise_sigma);
                    let h_m = height_mm * 1e-3;
                    let map_from_board = scene.rig.map_from_board(h_m);
                    let base_iso = Isometry3::from_parts(
                        Translation3::new(base.x, base.y, 0.0),
                        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), base.yaw),
                    );
                    for (i, out) in &outputs {
                        let u = &units[*i];
                        let camera_from_board =
                            (base_iso * mount * u.first_from_this).inverse() * map_from_board;
                        let (pixels, true_corners) = rigcal_sim::render_frame(
                            u,
                            &board,
                            &camera_from_board,
                            &params,
                            p.seed * 100_003 + n * 10 + *i as u64,
                        );
                        let id = CameraId::new(&u.id).map_err(|_| {
                            SimCameraError::Config(format!("bad camera id `{}`", u.id))
                        })?;
                        let [w, h] = u.image_size;
                        out.send_copy(FrameHeader::new(n, stamp, id, w, h, u.format), &pixels)?;
                        if let Some((c, sigma)) = &corners_out {
                            c.send(rigcal_sim::noisy_corners(
                                &true_corners,
                                (b.cols, b.rows),
                                *sigma,
                                &mut corner_rng,
                                n,
                                stamp,
                                id,
                                u.image_size,
                            ))?;
                        }
                        if *i == 0 {
                            if let Some(d) = &depth {
                                let px = rigcal_sim::render_depth(
                                    &u.camera,
                                    &board,
                                    &camera_from_board,
                                    w,
                                    h,
                                    p.depth_noise,
                                    &mut depth_rng,
                                );
                                let did = CameraId::new(rigcal_pipeline::DEPTH_STREAM)
                                    .map_err(|_| SimCameraError::Config("depth id".into()))?;
                                d.send_copy(
                                    FrameHeader::new(n, stamp, did, w, h, PixelFormat::Depth16),
                                    &px,
                                )?;
                            }
                        }
                    }
                    captures.push(Capture {
                        view: TruthView {
                            name: format!("capture{n:04}"),
                            frame_seq: n,
                            station,
                            waypoint,
                            true_map_from_base: base,
                            true_lift_height_m: h_m,
                        },
                        rejected: false,
                    });
                }
                Ok(CommandKind::RejectCapture) => {
                    if let Some(last) = captures.last_mut() {
                        last.rejected = true;
                    }
                }
                Ok(CommandKind::Finish) if !finished => {
                    finished = true;
                    let stamp = rt.now_ns();
                    for (i, out) in &outputs {
                        let id = CameraId::new(&units[*i].id)
                            .map_err(|_| SimCameraError::Config("camera id".into()))?;
                        let end = FrameHeader::end_of_stream(n + 1, stamp, id);
                        out.send_copy(end, &[])?;
                        if let Some((c, _)) = &corners_out {
                            c.send(Corners::empty(&end, b.cols, b.rows))?;
                        }
                    }
                    if let Some(d) = &depth {
                        let did = CameraId::new(rigcal_pipeline::DEPTH_STREAM)
                            .map_err(|_| SimCameraError::Config("depth id".into()))?;
                        d.send_copy(FrameHeader::end_of_stream(n + 1, stamp, did), &[])?;
                    }
                    let views: Vec<TruthView> = captures
                        .iter()
                        .filter(|c| !c.rejected)
                        .map(|c| c.view.clone())
                        .collect();
                    let doc = rigcal_sim::truth_json(&units, &mount, &scene.rig, &views, p.seed);
                    let out_dir = &rt.config().run.out_dir;
                    let _ = std::fs::create_dir_all(out_dir);
                    rigcal_report::write_atomic(
                        &out_dir.join("truth.json"),
                        (serde_json::to_string_pretty(&doc).unwrap_or_default() + "\n").as_bytes(),
                    )?;
                    eprintln!(
                        "{} captures ({} kept); truth.json written",
                        captures.len(),
                        views.len()
                    );
                }
                _ => {}
            }
        }
        rt.report_status(&format!("{n} captures"), false);
    }
}

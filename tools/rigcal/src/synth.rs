//! `rigcal synth session`: a simulated on-robot calibration session with
//! ground truth.
//!
//! ```text
//! rigcal synth session --out DIR --seed N [--camera-in-base "x y z roll pitch yaw"]
//!     [--cameras rgb,ir_left,ir_right] [--loc-noise 10mm,0.5deg] [--odom-noise 1mm,0.05deg]
//!     [--turns -35,35] [--corner-noise PX] [--depth-noise PERCENT] [--runs N]
//! ```
//!
//! Writes `DIR/session.mcap` (the pipeline's recording format: rendered
//! images per camera on `/rigcal/<camera>/image_raw`, registered depth of the
//! first camera on `/rigcal/depth/image_raw`, localization (`map`) and wheel
//! odometry (`odom`) poses on `/rigcal/odom`, lift states, and the
//! sequencer's commands: go to waypoint, lift to height, capture now) and
//! `DIR/truth.json` (true intrinsics in calibration.json's form, the true
//! mount and camera-to-camera transforms as `extrinsics` entries, the rig
//! and the true robot poses).
//!
//! The procedure is the paper's: 5 map waypoints x 2 lift heights per run;
//! `--turns` adds in-place turns (degrees) at each waypoint. With
//! `--corner-noise PX` the recording also carries the true corners plus
//! Gaussian noise of PX on `/rigcal/<camera>/corners` (a corner-level
//! session for solver-only pipelines); without it the pipeline's detector
//! finds the corners in the rendered images.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rigcal_math::extrinsics::{NoiseModel, Planar};
use rigcal_math::synth::{self, SessionSpec};
use rigcal_math::Board;
use rigcal_messages::{
    CameraId, Command, CommandKind, Corner, Corners, FrameHeader, LiftMotion, LiftState,
    PixelFormat, PoseFrame, WireType, MAX_CORNERS, TEXT_CAPACITY,
};
use rigcal_recording::RecordingWriter;

#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    #[command(subcommand)]
    what: SynthCommand,
}

#[derive(clap::Subcommand, Debug)]
enum SynthCommand {
    /// A simulated robot calibration session (MCAP recording + truth.json).
    Session(SessionArgs),
}

#[derive(clap::Args, Debug)]
pub struct SessionArgs {
    /// Output directory (session.mcap, truth.json).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The first camera's true mount: "x y z roll pitch yaw" (metres,
    /// degrees; R = Rz(yaw) Ry(pitch) Rx(roll) of base_from_camera, optical
    /// frame). Default: the paper's measured position, 1.5 deg off the
    /// nominal rotation.
    #[arg(long, allow_hyphen_values = true)]
    camera_in_base: Option<String>,
    /// Cameras of the RGB-D unit to simulate (rgb, ir_left, ir_right).
    #[arg(long, default_value = "rgb", value_delimiter = ',')]
    cameras: Vec<String>,
    /// Localization sigma per station: "XYmm,YAWdeg".
    #[arg(long, default_value = "10mm,0.5deg")]
    loc_noise: String,
    /// Relative wheel-odometry sigma per in-place turn: "XYmm,YAWdeg".
    #[arg(long, default_value = "1mm,0.05deg")]
    odom_noise: String,
    /// In-place yaw offsets at each waypoint, degrees (none by default, as in the paper).
    #[arg(long, allow_hyphen_values = true, value_delimiter = ',')]
    turns: Vec<f64>,
    /// Also record true corners + this much Gaussian noise (px) on /rigcal/<camera>/corners.
    #[arg(long)]
    corner_noise: Option<f64>,
    /// Relative depth noise, percent (1 sigma).
    #[arg(long, default_value_t = 1.0)]
    depth_noise: f64,
    /// Repetitions of the procedure.
    #[arg(long, default_value_t = 1)]
    runs: usize,
    /// Lift height noise, mm (1 sigma).
    #[arg(long, default_value_t = 0.1)]
    lift_noise: f64,
}

/// `"10mm,0.5deg"` -> (metres, radians).
fn parse_noise(s: &str, what: &str) -> anyhow::Result<(f64, f64)> {
    let (a, b) = s
        .split_once(',')
        .with_context(|| format!("{what} '{s}': expected \"XYmm,YAWdeg\", e.g. \"10mm,0.5deg\""))?;
    let xy = crate::calibrate::parse_length_m(a).map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
    let yaw: f64 = b
        .trim()
        .strip_suffix("deg")
        .with_context(|| format!("{what} '{s}': the angle needs 'deg'"))?
        .trim()
        .parse()
        .with_context(|| format!("{what} '{s}': not an angle"))?;
    if !(yaw.is_finite() && yaw >= 0.0) {
        bail!("{what} '{s}': the angle must be non-negative");
    }
    Ok((xy, yaw.to_radians()))
}

fn parse_mount(s: &str) -> anyhow::Result<Isometry3<f64>> {
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|x| x.parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--camera-in-base '{s}': six numbers expected"))?;
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        bail!("--camera-in-base '{s}': six finite numbers \"x y z roll pitch yaw\" expected");
    }
    let r =
        UnitQuaternion::from_euler_angles(v[3].to_radians(), v[4].to_radians(), v[5].to_radians());
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        r,
    ))
}

fn command(
    kind: CommandKind,
    seq: u64,
    stamp_ns: u64,
    waypoint: u32,
    height_mm: f64,
    p: &Planar,
) -> Command {
    Command {
        version: Command::VERSION,
        kind: kind.code(),
        seq,
        stamp_ns,
        lift_height_mm: height_mm,
        waypoint,
        _reserved: 0,
        x: p.x,
        y: p.y,
        yaw: p.yaw,
    }
}

fn lift_state(seq: u64, stamp_ns: u64, height_mm: f64) -> LiftState {
    LiftState {
        version: LiftState::VERSION,
        motion: LiftMotion::Idle.code(),
        seq,
        stamp_ns,
        height_mm,
        last_error_len: 0,
        last_error: [0; TEXT_CAPACITY],
    }
}

pub fn run(args: SynthArgs) -> anyhow::Result<ExitCode> {
    match args.what {
        SynthCommand::Session(a) => session(a),
    }
}

fn session(a: SessionArgs) -> anyhow::Result<ExitCode> {
    let (loc_xy, loc_yaw) = parse_noise(&a.loc_noise, "--loc-noise")?;
    let (odom_xy, odom_yaw) = parse_noise(&a.odom_noise, "--odom-noise")?;
    if a.runs == 0 || a.runs > 50 {
        bail!("--runs must be 1..=50, got {}", a.runs);
    }
    if !(a.depth_noise.is_finite() && a.depth_noise >= 0.0) {
        bail!("--depth-noise must be a non-negative percentage");
    }
    if a.cameras.is_empty() {
        bail!("--cameras needs at least one camera");
    }
    let units: Vec<rigcal_sim::Unit> = a
        .cameras
        .iter()
        .map(|id| {
            rigcal_sim::unit(id)
                .with_context(|| format!("unknown camera '{id}': use rgb, ir_left, ir_right"))
        })
        .collect::<anyhow::Result<_>>()?;
    let board = Board::new(9, 6, 0.03)?;
    let mut spec = SessionSpec::paper_like();
    spec.camera = units[0].camera;
    if let Some(m) = &a.camera_in_base {
        spec.base_from_camera = parse_mount(m)?;
    }
    spec.turns_rad = a.turns.iter().map(|t| t.to_radians()).collect();
    // A robot records every view of its procedure, whatever the board's
    // share of the image: the detector and the solve decide what is usable.
    spec.min_corners = 0;
    spec.runs = a.runs;
    spec.depth_noise = Some(a.depth_noise / 100.0);
    spec.noise = NoiseModel {
        corner_px: a.corner_noise.unwrap_or(0.0),
        loc_xy_m: loc_xy,
        loc_yaw_rad: loc_yaw,
        odom_xy_m: odom_xy,
        odom_yaw_rad: odom_yaw,
        lift_m: a.lift_noise * 1e-3,
    };
    let session = synth::session(&mut synth::rng(a.seed), &spec, &board);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let path = a.out.join("session.mcap");
    let pipeline = session_pipeline(&spec, &a, &units);
    // The pipeline that replays this session is its metadata (what `rigcal
    // run --recording DIR` runs) and sits beside it for editing.
    rigcal_pipeline::parse(&pipeline, &a.out.join(SESSION_PIPELINE))
        .context("the generated session pipeline")?;
    rigcal_report::write_atomic(&a.out.join(SESSION_PIPELINE), pipeline.as_bytes())?;
    let mut w = RecordingWriter::create(&path, &pipeline, "synth-session")?;
    let (width, height) = (spec.image_size[0], spec.image_size[1]);
    let bar = indicatif::ProgressBar::new(session.views.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("rendering {bar:30} {pos}/{len}")
            .expect("template"),
    );
    // Frames are numbered by view; every other stream counts its own
    // messages, so a gap in any sequence is a real loss.
    let mut seq = 0u64;
    let (mut n_command, mut n_map, mut n_odom, mut n_lift) = (0u64, 0u64, 0u64, 0u64);
    let next = |n: &mut u64| {
        *n += 1;
        *n
    };
    let mut t_ns = 1_000_000_000u64;
    let mut last_station = usize::MAX;
    let mut noise_rng = synth::rng(a.seed ^ 0x5eed);
    for (vi, view) in session.views.iter().enumerate() {
        seq += 1;
        if view.station != last_station {
            last_station = view.station;
            t_ns += 5_000_000_000;
            let truth = session.true_map_from_base[vi];
            w.write_command(&command(
                CommandKind::GoToWaypoint,
                next(&mut n_command),
                t_ns,
                view.waypoint as u32,
                0.0,
                &truth,
            ))?;
            t_ns += 2_000_000_000;
            w.write_pose(&rigcal_sim::pose_message(
                PoseFrame::Map,
                next(&mut n_map),
                t_ns,
                &view.map_from_base,
                loc_xy,
                loc_yaw,
            ))?;
            if let Some(o) = view.odom_from_base {
                w.write_pose(&rigcal_sim::pose_message(
                    PoseFrame::Odom,
                    next(&mut n_odom),
                    t_ns,
                    &o,
                    odom_xy,
                    odom_yaw,
                ))?;
            }
        }
        t_ns += 1_000_000_000;
        let h_mm = view.lift_height_m * 1e3;
        w.write_command(&command(
            CommandKind::LiftTo,
            next(&mut n_command),
            t_ns,
            view.waypoint as u32,
            h_mm,
            &view.map_from_base,
        ))?;
        t_ns += 1_000_000_000;
        w.write_lift(&lift_state(next(&mut n_lift), t_ns, h_mm))?;
        t_ns += 100_000_000;
        w.write_command(&command(
            CommandKind::CaptureNow,
            next(&mut n_command),
            t_ns,
            view.waypoint as u32,
            h_mm,
            &view.map_from_base,
        ))?;
        let true_base = session.true_map_from_base[vi].isometry();
        let map_from_board = spec.rig.map_from_board(session.true_heights_m[vi]);
        for (ci, u) in units.iter().enumerate() {
            let base_from_this = spec.base_from_camera * u.first_from_this;
            let camera_from_board = (true_base * base_from_this).inverse() * map_from_board;
            let (pixels, true_corners) = rigcal_sim::render_frame(
                u,
                &board,
                &camera_from_board,
                &rigcal_sim::render_params(0.8, 2.0),
                a.seed * 1000 + vi as u64 * 10 + ci as u64,
            );
            let cam_id = CameraId::new(&u.id).map_err(|e| anyhow::anyhow!("camera id: {e:?}"))?;
            let header = FrameHeader::new(seq, t_ns, cam_id, width, height, u.format);
            w.write_frame(&header, &pixels)?;
            if let Some(px) = a.corner_noise {
                w.write_corners(&noisy_corners(
                    &true_corners,
                    px,
                    &mut noise_rng,
                    seq,
                    t_ns,
                    cam_id,
                    width,
                    height,
                ))?;
            }
            if ci == 0 {
                let depth = rigcal_sim::render_depth(
                    &u.camera,
                    &board,
                    &camera_from_board,
                    width,
                    height,
                    a.depth_noise / 100.0,
                    &mut noise_rng,
                );
                let dh = FrameHeader::new(
                    seq,
                    t_ns,
                    CameraId::new("depth").expect("valid id"),
                    width,
                    height,
                    PixelFormat::Depth16,
                );
                w.write_frame(&dh, &depth)?;
            }
        }
        bar.inc(1);
    }
    w.finish()?;
    bar.finish_and_clear();
    let views: Vec<rigcal_sim::TruthView> = session
        .views
        .iter()
        .enumerate()
        .map(|(i, v)| rigcal_sim::TruthView {
            name: v.name.clone(),
            station: v.station,
            waypoint: v.waypoint,
            true_map_from_base: session.true_map_from_base[i],
            true_lift_height_m: session.true_heights_m[i],
        })
        .collect();
    let truth = rigcal_sim::truth_json(&units, &spec.base_from_camera, &spec.rig, &views, a.seed);
    rigcal_report::write_atomic(
        &a.out.join("truth.json"),
        (serde_json::to_string_pretty(&truth)? + "\n").as_bytes(),
    )?;
    println!(
        "{} views x {} cameras at {} stations -> {} and {}",
        session.views.len(),
        units.len(),
        session.views.last().map_or(0, |v| v.station + 1),
        path.display(),
        a.out.join("truth.json").display()
    );
    Ok(ExitCode::SUCCESS)
}

#[allow(clippy::too_many_arguments)]
fn noisy_corners(
    truth: &[Option<[f64; 2]>],
    sigma: f64,
    rng: &mut synth::SynthRng,
    seq: u64,
    stamp_ns: u64,
    camera_id: CameraId,
    width: u32,
    height: u32,
) -> Corners {
    let mut corners = [Corner {
        x: 0.0,
        y: 0.0,
        quality: 0.0,
        valid: 0,
    }; MAX_CORNERS];
    let mut count = 0u32;
    for (i, c) in truth.iter().enumerate().take(MAX_CORNERS) {
        if let Some([x, y]) = c {
            corners[i] = Corner {
                x: x + sigma * synth::standard_normal(rng),
                y: y + sigma * synth::standard_normal(rng),
                quality: 1.0,
                valid: 1,
            };
            count += 1;
        }
    }
    Corners {
        version: Corners::VERSION,
        flags: 0,
        frame_seq: seq,
        stamp_ns,
        camera_id,
        image_width: width,
        image_height: height,
        board_cols: 9,
        board_rows: 6,
        found: u32::from(count as usize == truth.len()),
        partial: u32::from(count > 0 && (count as usize) < truth.len()),
        count,
        sharpness: 0.0,
        corners,
    }
}

/// The pipeline file a session folder holds.
pub const SESSION_PIPELINE: &str = "pipeline.toml";

/// The replay pipeline of a simulated session: every camera through the
/// detector, depth, poses, lift states and commands straight to the solver,
/// lockstep; the `[scene]` is the simulated rig with the nominal mount the
/// paper assumes.
fn session_pipeline(spec: &SessionSpec, a: &SessionArgs, units: &[rigcal_sim::Unit]) -> String {
    let scene = rigcal_session::Scene {
        rig: spec.rig,
        nominal_rotation: Some(synth::nominal_mount_rotation()),
        // The corner noise is only a starting weight: the solver refits it.
        noise: NoiseModel {
            corner_px: a.corner_noise.unwrap_or(0.3),
            ..spec.noise
        },
        board: Board::new(9, 6, 0.03).expect("the paper's board"),
    };
    let (w, h) = (spec.image_size[0] as u64, spec.image_size[1] as u64);
    let ids: Vec<&str> = units.iter().map(|u| u.id.as_str()).collect();
    let mut t = format!(
        "# Replays the simulated session written by `rigcal synth session --seed {}`\n\
         # (session.mcap beside this file):  rigcal run --recording DIR --out OUT\n\n\
         [pipeline]\nname = \"synth-session\"\nmode = \"replay\"\n\n\
         [runtime]\niceoryx2_prefix = \"rigcal_session_\"\niceoryx2_root = \"/tmp/rigcal-iceoryx2/synth-session\"\nout_dir = \"out\"\n\n\
         [board]\ncols = 9\nrows = 6\nsquare_m = 0.03\n\n",
        a.seed
    );
    for id in &ids {
        t += &format!("[[cameras]]\nid = \"{id}\"\n\n");
    }
    t += &scene.to_toml();
    t += "\n[nodes.replay]\nkind = \"replay\"\n";
    t += &format!(
        "params = {{ source = \"{}\", pace = \"lockstep\", ack_timeout_ms = 3000 }}\n",
        rigcal_recording::SESSION_RECORDING
    );
    t += "inputs = { ack = \"solver/acks\" }\n";
    for u in units {
        let (id, format) = (&u.id, u.format);
        let bytes = w * h * if format == PixelFormat::Rgb8 { 3 } else { 1 };
        t += &format!(
            "outputs.{id} = {{ type = \"Frame\", max_bytes = {bytes}, queue_depth = 2, subscribers = 2 }}\n"
        );
    }
    t += &format!(
        "outputs.depth = {{ type = \"Frame\", max_bytes = {}, queue_depth = 2, subscribers = 2 }}\n",
        w * h * 2
    );
    t += "outputs.poses = { type = \"Pose\", queue_depth = 16, subscribers = 2 }\n";
    t += "outputs.lift = { type = \"LiftState\", queue_depth = 16, subscribers = 2 }\n";
    t += "outputs.commands = { type = \"Command\", queue_depth = 16, subscribers = 2 }\n";
    t += "\n[nodes.detector]\nkind = \"detector\"\nrestart = \"on-failure\"\ninputs = { ";
    t += &ids
        .iter()
        .map(|id| format!("{id} = \"replay/{id}\""))
        .collect::<Vec<_>>()
        .join(", ");
    t += " }\noutputs.corners = { type = \"Corners\", queue_depth = 8, subscribers = 2 }\n";
    t += &format!(
        "\n[nodes.solver]\nkind = \"solver\"\nrestart = \"on-failure\"\nparams = {{ model = \"{}\", reference = \"{}\" }}\n",
        units[0].camera.model.name(),
        units[0].id
    );
    t += "inputs = { corners = \"detector/corners\", depth = \"replay/depth\", poses = \"replay/poses\", lift = \"replay/lift\", commands = \"replay/commands\" }\n";
    t += "outputs.result = { type = \"CalibrationResult\", max_bytes = 1048576, queue_depth = 8, subscribers = 2, history = 8 }\n";
    t += "outputs.acks = { type = \"Ack\", queue_depth = 16, subscribers = 2 }\n";
    t += "\n[nodes.publisher]\nkind = \"publisher\"\ninputs = { result = \"solver/result\" }\n";
    t
}

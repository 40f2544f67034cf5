//! `rigcal synth session`: a simulated on-robot calibration session with
//! ground truth, made by the simulator of `pipeline.sim.toml` plus the
//! recorder: one simulator, not two.
//!
//! ```text
//! rigcal synth session --out DIR --seed N [--camera-in-base "x y z roll pitch yaw"]
//!     [--cameras rgb,ir_left,ir_right] [--loc-noise 10mm,0.5deg] [--odom-noise 1mm,0.05deg]
//!     [--turns -35,35] [--corner-noise PX] [--depth-noise PERCENT] [--runs N]
//! ```
//!
//! It writes `DIR/simulation.toml` and runs it (`rigcal run`, on a clock 50x
//! the wall): the sequencer drives the paper's procedure (5 map waypoints
//! facing the board x 2 lift heights per run, `--turns` adding in-place
//! turns at each waypoint, `--runs` repetitions) against the simulated rig
//! (real HTTP on a free loopback port), base and cameras, and the recorder
//! writes what a robot would record to `DIR/session.mcap`: rendered images
//! per camera on `/rigcal/<camera>/image_raw`, registered depth of the first
//! camera on `/rigcal/depth/image_raw`, localization (`map`) and wheel
//! odometry (`odom`) poses on `/rigcal/odom`, lift states and the
//! sequencer's commands (go to waypoint, lift to height, capture now,
//! reject capture, finish). The simulated cameras write `DIR/truth.json`
//! (true intrinsics in calibration.json's form, the true mount and
//! camera-to-camera transforms as `extrinsics` entries, the rig and the true
//! robot pose of every view kept, with its frame number), the sequencer
//! `DIR/procedure.json`.
//!
//! The recording carries `DIR/pipeline.toml`, the pipeline that replays it
//! (`rigcal run --recording DIR`). The sequencer judges each view as on a
//! robot, by the real detector's corners (or, with `--corner-noise PX`, by
//! the true corners plus Gaussian noise of PX that the cameras then also
//! publish, recorded on `/rigcal/<camera>/corners`: a corner-level session
//! for solver-only pipelines). A board partly out of view is kept when at
//! least 6 of its corners are seen (the solve labels it from the pose
//! prior); a capture without the board is rejected and retried, then the
//! view is skipped.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rigcal_math::extrinsics::NoiseModel;
use rigcal_math::synth::{self, SessionSpec};
use rigcal_math::Board;
use rigcal_messages::PixelFormat;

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

pub fn run(args: SynthArgs) -> anyhow::Result<ExitCode> {
    match args.what {
        SynthCommand::Session(a) => session(a),
    }
}

/// The simulation pipeline a session folder keeps beside its recording.
pub const SIMULATION_PIPELINE: &str = "simulation.toml";

/// How much faster than the wall the simulation's clock runs.
const CLOCK_RATE: f64 = 50.0;

fn session(a: SessionArgs) -> anyhow::Result<ExitCode> {
    let (loc_xy, loc_yaw) = parse_noise(&a.loc_noise, "--loc-noise")?;
    let (odom_xy, odom_yaw) = parse_noise(&a.odom_noise, "--odom-noise")?;
    if a.runs == 0 || a.runs > 50 {
        bail!("--runs must be 1..=50, got {}", a.runs);
    }
    if !(a.depth_noise.is_finite() && a.depth_noise >= 0.0) {
        bail!("--depth-noise must be a non-negative percentage");
    }
    if !(a.lift_noise.is_finite() && a.lift_noise >= 0.0) {
        bail!("--lift-noise must be a non-negative number of millimetres");
    }
    if let Some(px) = a.corner_noise {
        if !(px.is_finite() && px >= 0.0) {
            bail!("--corner-noise must be a non-negative number of pixels");
        }
    }
    if a.turns.iter().any(|t| !(t.is_finite() && t.abs() < 180.0)) {
        bail!("--turns: every turn must be finite, within ±180 degrees");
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
    let mut spec = SessionSpec::paper_like();
    spec.camera = units[0].camera;
    if let Some(m) = &a.camera_in_base {
        spec.base_from_camera = parse_mount(m)?;
    }
    spec.runs = a.runs;
    spec.noise = NoiseModel {
        corner_px: a.corner_noise.unwrap_or(0.0),
        loc_xy_m: loc_xy,
        loc_yaw_rad: loc_yaw,
        odom_xy_m: odom_xy,
        odom_yaw_rad: odom_yaw,
        lift_m: a.lift_noise * 1e-3,
    };
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let out = std::path::absolute(&a.out).unwrap_or_else(|_| a.out.clone());
    // The pipeline that replays this session is its metadata (what `rigcal
    // run --recording DIR` runs) and sits beside it for editing.
    let replay = session_pipeline(&spec, &a, &units);
    rigcal_pipeline::parse(&replay, &out.join(SESSION_PIPELINE))
        .context("the generated session pipeline")?;
    rigcal_report::write_atomic(&out.join(SESSION_PIPELINE), replay.as_bytes())?;
    // The session is the simulator's: the sequencer drives the simulated
    // rig, base and cameras, and the recorder records what a robot would.
    let simulation = simulation_pipeline(&spec, &a, &units, &out)?;
    let sim_path = out.join(SIMULATION_PIPELINE);
    rigcal_pipeline::parse(&simulation, &sim_path).context("the generated simulation pipeline")?;
    rigcal_report::write_atomic(&sim_path, simulation.as_bytes())?;
    let recording = out.join(rigcal_recording::SESSION_RECORDING);
    let _ = std::fs::remove_file(&recording);
    let status = crate::run::run(crate::run::RunArgs {
        pipeline: Some(sim_path.clone()),
        recording: None,
        out: Some(out.clone()),
        node: None,
        config: None,
    })?;
    if status != ExitCode::SUCCESS {
        bail!(
            "the simulation ({}) failed; see its log above",
            sim_path.display()
        );
    }
    let truth_path = out.join("truth.json");
    let truth: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&truth_path)
            .with_context(|| format!("the simulation wrote no {}", truth_path.display()))?,
    )
    .with_context(|| format!("{}", truth_path.display()))?;
    let views = truth["views"].as_array().map_or(0, Vec::len);
    println!(
        "{views} views x {} cameras -> {} and {} (the procedure: {})",
        units.len(),
        recording.display(),
        truth_path.display(),
        out.join("procedure.json").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// A free TCP port on 127.0.0.1 for the simulated rig.
fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(l.local_addr()?.port())
}

/// The closed loop that makes a session: the sequencer runs the paper's
/// procedure (`spec`'s waypoints facing the board, its lift heights,
/// `--turns`, `--runs`) against the simulated rig (real HTTP on a free
/// loopback port), base and cameras, and the recorder writes what a robot
/// would record to `DIR/session.mcap`, carrying the replay pipeline. With
/// `--corner-noise` the cameras also publish their true corners plus noise
/// and the sequencer judges views by them; otherwise the real detector
/// does. Views whose board is partly out of view are kept (the solve labels
/// them from the pose prior).
fn simulation_pipeline(
    spec: &SessionSpec,
    a: &SessionArgs,
    units: &[rigcal_sim::Unit],
    out: &std::path::Path,
) -> anyhow::Result<String> {
    use serde_json::json;
    let port = free_port()?;
    let rig_url = format!("http://127.0.0.1:{port}");
    let pid = std::process::id();
    let ids: Vec<&str> = units.iter().map(|u| u.id.as_str()).collect();
    let corner_level = a.corner_noise.is_some();
    let judged_by = if corner_level {
        "camera/corners"
    } else {
        "detector/corners"
    };
    let mut camera_outputs = serde_json::Map::new();
    for u in units {
        let bytes = u64::from(u.image_size[0])
            * u64::from(u.image_size[1])
            * if u.format == PixelFormat::Rgb8 { 3 } else { 1 };
        let consumers = if corner_level { 1 } else { 2 };
        camera_outputs.insert(
            u.id.clone(),
            json!({ "type": "Frame", "max_bytes": bytes, "queue_depth": 4, "subscribers": consumers }),
        );
    }
    let [w, h] = units[0].image_size;
    camera_outputs.insert(
        "depth".into(),
        json!({ "type": "Frame", "max_bytes": u64::from(w) * u64::from(h) * 2, "queue_depth": 4, "subscribers": 1 }),
    );
    if corner_level {
        camera_outputs.insert(
            "corners".into(),
            json!({ "type": "Corners", "queue_depth": 16, "subscribers": 2 }),
        );
    }
    let mount = rigcal_session::pose_config(&spec.base_from_camera);
    let mut recorded: serde_json::Map<String, serde_json::Value> = ids
        .iter()
        .map(|id| (id.to_string(), json!(format!("camera/{id}"))))
        .collect();
    recorded.insert("depth".into(), json!("camera/depth"));
    recorded.insert("poses".into(), json!("robot/poses"));
    recorded.insert("lift".into(), json!("lift/state"));
    recorded.insert("commands".into(), json!("sequencer/commands"));
    if corner_level {
        recorded.insert("corners".into(), json!("camera/corners"));
    }
    let (lo, hi) = spec.rig.height_range_m;
    let range_mm = [lo * 1e3, hi * 1e3];
    let mut nodes = json!({
        "rig": {
            "kind": "sim-rig",
            "params": { "listen": format!("127.0.0.1:{port}"), "speed_mm_s": 50.0,
                "height_range_mm": range_mm, "encoder_sigma_mm": a.lift_noise, "seed": a.seed },
        },
        "lift": {
            "kind": "lift",
            "params": { "base_url": rig_url, "height_range_mm": range_mm },
            "inputs": { "commands": "sequencer/commands" },
            "outputs": { "state": { "type": "LiftState", "queue_depth": 64, "subscribers": 2 } },
        },
        "robot": {
            "kind": "sim-robot",
            "params": { "start": [0.0, 0.0, 0.0], "odom_rate_hz": 5.0, "map_rate_hz": 1.0,
                "loc_xy_m": spec.noise.loc_xy_m, "loc_yaw_deg": spec.noise.loc_yaw_rad.to_degrees(),
                "odom_xy_m": spec.noise.odom_xy_m, "odom_yaw_deg": spec.noise.odom_yaw_rad.to_degrees(),
                "seed": a.seed },
            "inputs": { "commands": "sequencer/commands" },
            "outputs": {
                "poses": { "type": "Pose", "queue_depth": 1024, "subscribers": 2 },
                "truth": { "type": "Pose", "queue_depth": 64, "subscribers": 1 },
            },
        },
        "camera": {
            "kind": "sim-camera",
            "params": { "rig_url": rig_url, "seed": a.seed, "mount": mount,
                "depth_noise": a.depth_noise / 100.0 },
            "inputs": { "commands": "sequencer/commands", "truth": "robot/truth" },
            "outputs": camera_outputs,
        },
        "sequencer": {
            "kind": "sequencer",
            "params": {
                "waypoints": spec.waypoints.iter().map(|w| json!({ "x": w.x, "y": w.y })).collect::<Vec<_>>(),
                "heights_mm": spec.heights_m.iter().map(|h| h * 1e3).collect::<Vec<_>>(),
                "runs": a.runs,
                "turns_deg": a.turns,
                // Rendering and detecting take wall time the fast clock
                // stretches 50-fold, the more on a loaded machine: ten
                // minutes of run time (12 s of wall) before a capture, a
                // goal or a lift move counts as failed, so a busy machine
                // does not change the session. Nothing here is a fault.
                "capture_timeout_ms": 600_000,
                "goal_timeout_ms": 600_000,
                "lift_timeout_ms": 600_000,
                "partial_board_min_corners": 6,
            },
            "inputs": { "poses": "robot/poses", "lift": "lift/state", "corners": judged_by },
            "outputs": { "commands": { "type": "Command", "queue_depth": 64, "subscribers": 5 } },
        },
        "recorder": {
            "kind": "recorder",
            "params": {
                "path": out.join(rigcal_recording::SESSION_RECORDING),
                "replay_pipeline": out.join(SESSION_PIPELINE),
            },
            "inputs": recorded,
        },
    });
    if corner_level {
        nodes["camera"]["params"]["corner_noise_px"] = json!(a.corner_noise);
    } else {
        nodes["detector"] = json!({
            "kind": "detector",
            "restart": "on-failure",
            "inputs": ids.iter().map(|id| (id.to_string(), json!(format!("camera/{id}")))).collect::<serde_json::Map<_, _>>(),
            "outputs": { "corners": { "type": "Corners", "queue_depth": 8, "subscribers": 1 } },
        });
    }
    let doc = json!({
        "pipeline": { "name": "synth-simulation", "mode": "sim" },
        "runtime": {
            "iceoryx2_prefix": format!("rigcal_synth{pid}_"),
            "iceoryx2_root": format!("/tmp/rigcal-iceoryx2/synth-{pid}"),
            "out_dir": out,
            "clock_rate": CLOCK_RATE,
        },
        "board": { "cols": 9, "rows": 6, "square_m": 0.03 },
        "cameras": ids.iter().map(|id| json!({ "id": id })).collect::<Vec<_>>(),
        "nodes": nodes,
    });
    let body = toml::to_string(&doc).context("writing the simulation pipeline")?;
    Ok(format!(
        "# The simulation that made this session (`rigcal synth session --seed {}`):\n\
         # the sequencer against the simulated rig, base and cameras, recorded\n\
         # to session.mcap. Run again with `rigcal run {SIMULATION_PIPELINE}`.\n\n{body}\n{}",
        a.seed,
        scene(spec, a).to_toml()
    ))
}

/// The `[scene]` of the session: the simulated rig with the nominal mount
/// the paper assumes; the corner noise is only a starting weight (the
/// solver refits it).
fn scene(spec: &SessionSpec, a: &SessionArgs) -> rigcal_session::Scene {
    rigcal_session::Scene {
        rig: spec.rig,
        nominal_rotation: Some(synth::nominal_mount_rotation()),
        noise: NoiseModel {
            corner_px: a.corner_noise.unwrap_or(0.3),
            ..spec.noise
        },
        board: Board::new(9, 6, 0.03).expect("the paper's board"),
    }
}

/// The pipeline file a session folder holds.
pub const SESSION_PIPELINE: &str = "pipeline.toml";

/// The replay pipeline of a simulated session: every camera through the
/// detector, depth, poses, lift states and commands straight to the solver,
/// lockstep; the `[scene]` is the simulated rig with the nominal mount the
/// paper assumes.
fn session_pipeline(spec: &SessionSpec, a: &SessionArgs, units: &[rigcal_sim::Unit]) -> String {
    let scene = scene(spec, a);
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

//! The sequencer node: runs [`rigcal_procedure::Procedure`] on live
//! messages. Poses, lift states and the detector's corners go in; the
//! procedure's actions come out as `Command`s (goal, lift to, lift stop,
//! capture now, reject capture, finish) stamped on the run's clock.
//!
//! Contract:
//! * every report (view accepted, capture rejected with its reason, fault,
//!   skip, abort) is appended to `<run_dir>/sequencer.journal.jsonl` before
//!   the next command goes out, printed to the log, and summarized in
//!   `<out_dir>/procedure.json` (rewritten atomically), so the views
//!   accepted are never lost; a restarted sequencer resumes after the last
//!   accepted view;
//! * progress goes to the launcher: bars of runs and views done, and
//!   accepted / rejected counts, the solver's running focal-length
//!   uncertainty (with a `solver` input: the solver's `progress` output)
//!   and the current step as the status line;
//! * on a stop request (Ctrl-C) it sends a lift stop before it exits;
//! * an aborted procedure still sends `Finish` (the views accepted are
//!   solved and published) and the node exits normally: the abort is the
//!   procedure's outcome, in the log and in `procedure.json`.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, PortType};
use rigcal_procedure::{
    Action, Detection, FocalEstimate, Input, LiftMotion as PLift, Plan, PoseSource, Procedure,
    Report,
};
use rigcal_report::progress::RunningCalibration;
use rigcal_runtime::{Runtime, RuntimeError, Wake};
use serde::Serialize;

/// Why the sequencer ended.
#[derive(Debug, thiserror::Error)]
pub enum SequencerError {
    /// Opening or using a port failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The node was started with another kind's params.
    #[error("the sequencer was started with another kind's params")]
    WrongParams,
    /// The pipeline has no usable `[scene]`.
    #[error("the sequencer needs the pipeline's [scene]: {0}")]
    Scene(String),
    /// The params make no plan.
    #[error("sequencer params: {0}")]
    Plan(#[from] rigcal_procedure::PlanError),
    /// The journal or the report could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The report could not be written.
    #[error(transparent)]
    Report(#[from] rigcal_report::ReportError),
    /// A command's consumers did not connect.
    #[error(
        "the `{port}` output has {connected} of its {consumers} consumers after {waited_ms} ms"
    )]
    ConsumersMissing {
        /// The port.
        port: String,
        /// Consumers expected.
        consumers: usize,
        /// Connected.
        connected: usize,
        /// How long it waited.
        waited_ms: u64,
    },
}

impl rigcal_runtime::NodeError for SequencerError {
    fn is_final(&self) -> bool {
        matches!(self, Self::Plan(_) | Self::Scene(_) | Self::WrongParams)
    }
}

/// `procedure.json`: what the procedure did.
#[derive(Debug, Serialize)]
struct ProcedureReport<'a> {
    progress: rigcal_procedure::Progress,
    turns_deg: &'a [Vec<f64>],
    run_time_s: f64,
    wall_time_s: f64,
    tilt_span_deg: Option<f64>,
    target_tilt_span_deg: f64,
    coverage: &'a rigcal_procedure::Coverage,
    reports: &'a [Report],
}

/// The file of the procedure's summary in the output directory.
pub const PROCEDURE_FILE: &str = "procedure.json";

/// Runs the procedure until it is done, aborted or stopped.
pub fn run(rt: Runtime) -> Result<(), SequencerError> {
    let NodeParams::Sequencer(params) = rt.config().params.clone() else {
        return Err(SequencerError::WrongParams);
    };
    let scene_config = rt
        .config()
        .scene
        .clone()
        .ok_or_else(|| SequencerError::Scene("no [scene] section".into()))?;
    let scene = rigcal_session::Scene::from_config(&scene_config)
        .map_err(|e| SequencerError::Scene(e.to_string()))?;
    let plan = Plan::new(&params, &scene)?;
    let target_tilt = params.target_tilt_span_deg;
    let target_fx_sd = params.target_fx_sd_px;
    let turns = plan.turns_deg.clone();
    for (i, t) in turns.iter().enumerate() {
        eprintln!("waypoint {i}: headings {t:?} deg");
    }
    let mut procedure = Procedure::new(plan, params, rt.config().cameras.clone());

    let journal_path = rt.run_dir()?.join("sequencer.journal.jsonl");
    let mut reports: Vec<Report> = read_journal(&journal_path);
    let accepted: Vec<usize> = reports
        .iter()
        .filter_map(|r| match r {
            Report::Accepted { view, .. } => Some(*view),
            _ => None,
        })
        .collect();
    if !accepted.is_empty() {
        eprintln!(
            "resuming after {} accepted views ({})",
            accepted.len(),
            journal_path.display()
        );
        procedure.resume(&accepted);
    }
    let mut journal = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&journal_path)
        .map_err(|source| SequencerError::Io {
            path: journal_path.clone(),
            source,
        })?;

    let poses = rt.input::<Pose>("poses")?;
    let lift = rt.input::<LiftState>("lift")?;
    let corners = rt.input::<Corners>("corners")?;
    // The solver's running calibrations (optional): the focal length's
    // uncertainty during the procedure.
    let solver = match rt.config().inputs.iter().any(|i| i.port == "solver") {
        true => Some(rt.slice_input::<ResultHeader>("solver")?),
        false => None,
    };
    let command_port = rt
        .config()
        .outputs
        .iter()
        .find(|p| p.ty == PortType::Command)
        .map(|p| p.port.clone())
        .unwrap_or_default();
    let commands = rt.output::<Command>(&command_port)?;
    rt.report_ready();

    // A command sent to nobody is lost: wait for every consumer.
    let t0 = Instant::now();
    while commands.subscriber_count() < commands.port().consumers {
        if t0.elapsed() > Duration::from_secs(10) {
            return Err(SequencerError::ConsumersMissing {
                port: command_port,
                consumers: commands.port().consumers,
                connected: commands.subscriber_count(),
                waited_ms: 10_000,
            });
        }
        if !rt.sleep(Duration::from_millis(10)) {
            return Ok(());
        }
    }

    let out_dir = rt.config().run.out_dir.clone();
    let run_start = rt.now_ns();
    let wall_start = Instant::now();
    let mut seq = 0u64;
    let mut last_stamp = 0u64;
    let mut aborted: Option<String> = None;
    let mut last_bars = None;
    let mut listeners = vec![poses.listener(), lift.listener(), corners.listener()];
    listeners.extend(solver.as_ref().map(|s| s.listener()));
    let write_report = |reports: &[Report], procedure: &Procedure, now: u64| {
        let tilt = Plan::tilt_span_deg(
            procedure
                .accepted()
                .iter()
                .filter_map(|&i| procedure.plan().views.get(i)),
        );
        let r = ProcedureReport {
            progress: procedure.progress(),
            turns_deg: &turns,
            run_time_s: now.saturating_sub(run_start) as f64 * 1e-9,
            wall_time_s: wall_start.elapsed().as_secs_f64(),
            tilt_span_deg: tilt,
            target_tilt_span_deg: target_tilt,
            coverage: procedure.coverage(),
            reports,
        };
        let text = serde_json::to_string_pretty(&r).unwrap_or_default() + "\n";
        let _ = std::fs::create_dir_all(&out_dir);
        rigcal_report::write_atomic(&out_dir.join(PROCEDURE_FILE), text.as_bytes())
    };

    loop {
        let wake = rt.wait(&listeners, Duration::from_millis(20))?;
        let now = rt.now_ns();
        let mut actions = Vec::new();
        if wake == Wake::Stop {
            actions.extend(procedure.stop());
        } else {
            while let Some(p) = poses.receive()? {
                let source = match p.frame() {
                    Ok(PoseFrame::Map) => PoseSource::Map,
                    Ok(PoseFrame::Odom) => PoseSource::Odom,
                    _ => continue,
                };
                let pl = rigcal_session::intake::planar(&p);
                actions.extend(procedure.step(
                    now,
                    Input::Pose {
                        source,
                        stamp_ns: p.stamp_ns,
                        pose: [pl.x, pl.y, pl.yaw],
                    },
                ));
            }
            while let Some(l) = lift.receive()? {
                let motion = match l.motion() {
                    Ok(LiftMotion::Idle) => PLift::Idle,
                    Ok(LiftMotion::Moving) => PLift::Moving,
                    _ => PLift::Fault,
                };
                actions.extend(procedure.step(
                    now,
                    Input::Lift {
                        stamp_ns: l.stamp_ns,
                        motion,
                        height_mm: l.height_mm,
                        error: l.last_error(),
                    },
                ));
            }
            while let Some(c) = corners.receive()? {
                if c.is_end_of_stream() {
                    continue;
                }
                let points = c.points();
                let pts: Vec<Option<[f64; 2]>> =
                    points.iter().map(|p| p.map(|(x, y)| [x, y])).collect();
                // A board seen in part: its labelled corners, or the corners
                // of the unlabelled grid the detector could not label alone.
                let partial_corners = match c.unlabelled_grid() {
                    Some(g) => g.corners.iter().flatten().count() as u32,
                    None if c.found == 0 => c.count,
                    None => 0,
                };
                actions.extend(procedure.step(
                    now,
                    Input::Corners(Detection {
                        camera: c.camera_id.as_str(),
                        stamp_ns: c.stamp_ns,
                        found: c.found != 0,
                        count: c.count,
                        partial_corners,
                        edge_width_px: c.sharpness as f64,
                        corners: &pts,
                        image_size: [c.image_width, c.image_height],
                    }),
                ));
            }
            while let Some(sample) = match &solver {
                Some(s) => s.receive()?,
                None => None,
            } {
                let h = *sample.user_header();
                if !h.is_progress() || h.ok == 0 {
                    continue;
                }
                match serde_json::from_slice::<RunningCalibration>(sample.payload()) {
                    Ok(r) => {
                        if let Some((fx_px, fx_sd_px)) = r.focal() {
                            actions.extend(procedure.step(
                                now,
                                Input::Estimate(FocalEstimate {
                                    camera: &r.camera,
                                    views: r.views,
                                    fx_px,
                                    fx_sd_px,
                                }),
                            ));
                        }
                    }
                    Err(e) => eprintln!(
                        "warning: a running calibration from the solver does not parse: {e}"
                    ),
                }
            }
            actions.extend(procedure.step(now, Input::Tick));
        }
        let mut journaled = false;
        for a in actions {
            match a {
                Action::Report(r) => {
                    log(&r);
                    missed_targets(&r, target_tilt, target_fx_sd);
                    if let Report::Aborted { reason } = &r {
                        aborted = Some(reason.clone());
                    }
                    let line = serde_json::to_string(&r).unwrap_or_default();
                    writeln!(journal, "{line}")
                        .and_then(|_| journal.flush())
                        .map_err(|source| SequencerError::Io {
                            path: journal_path.clone(),
                            source,
                        })?;
                    reports.push(r);
                    journaled = true;
                }
                other => {
                    // Stamps strictly increase: a verdict is never stamped
                    // at the capture it judges.
                    let stamp = rt.now_ns().max(last_stamp + 1);
                    last_stamp = stamp;
                    seq += 1;
                    commands.send(command(&other, seq, stamp))?;
                }
            }
        }
        let p = procedure.progress();
        let bars = (p.run, p.runs, p.done, p.planned);
        if last_bars != Some(bars) {
            rt.report_bar(
                "runs",
                p.run.saturating_sub(u32::from(!procedure.is_done())) as u64,
                p.runs as u64,
            );
            rt.report_bar("views", p.done as u64, p.planned as u64);
            last_bars = Some(bars);
        }
        let focal = p.focal.map_or(String::new(), |f| {
            format!(
                " · fx sd {:.2} px (target {:.2})",
                f.fx_sd_px, p.target_fx_sd_px
            )
        });
        rt.report_status(
            &format!(
                "run {}/{} · {} accepted, {} rejected, {} skipped{focal} · {}",
                p.run, p.runs, p.accepted, p.rejected, p.skipped, p.step
            ),
            journaled,
        );
        if journaled || procedure.is_done() {
            write_report(&reports, &procedure, now)?;
        }
        if procedure.is_done() {
            break;
        }
    }
    // An abort by policy is the procedure's outcome, not the node's
    // failure: the views accepted are solved and published, and
    // procedure.json says why it stopped.
    if let Some(reason) = aborted.filter(|r| !r.starts_with("stopped")) {
        eprintln!("the procedure was aborted ({reason}); the views accepted so far are solved");
    }
    Ok(())
}

fn read_journal(path: &std::path::Path) -> Vec<Report> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    // A line cut short by a crash is the only thing that can be damaged.
    text.lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn log(r: &Report) {
    match r {
        Report::Accepted { name, attempts, .. } => {
            eprintln!("accepted {name}{}", if *attempts > 1 { format!(" (attempt {attempts})") } else { String::new() })
        }
        Report::Rejected { name, reason, .. } => eprintln!("rejected {name}: {reason}"),
        Report::Fault { what, then, .. } => eprintln!("FAULT: {what}; {then}"),
        Report::Skipped { count, reason, .. } => eprintln!("skipped {count} view(s): {reason}"),
        Report::Aborted { reason } => eprintln!("ABORTED: {reason}"),
        Report::FocalTargetMet { accepted, focal, target_fx_sd_px } => eprintln!(
            "focal length target met after {accepted} accepted views: fx {:.2} ± {:.3} px (target sd {target_fx_sd_px:.3} px, running calibration of {} views)",
            focal.fx_px, focal.fx_sd_px, focal.views
        ),
        Report::Finished { accepted, planned, rejected, skipped, tilt_span_deg, coverage, focal } => eprintln!(
            "procedure finished: {accepted} of {planned} views accepted, {rejected} captures rejected, {skipped} skipped; tilt span {}; fx {}; corners reached {:.0}% of the image",
            tilt_span_deg.map_or("unknown".into(), |t| format!("{t:.1} deg")),
            focal.map_or("unknown (no running calibration from the solver)".into(), |f| format!("{:.2} ± {:.3} px", f.fx_px, f.fx_sd_px)),
            coverage * 100.0
        ),
    }
}

/// At the end: a warning for each target the procedure did not reach.
fn missed_targets(r: &Report, target_tilt_deg: f64, target_fx_sd_px: f64) {
    let Report::Finished {
        tilt_span_deg,
        focal,
        ..
    } = r
    else {
        return;
    };
    if let Some(t) = tilt_span_deg.filter(|t| *t < target_tilt_deg) {
        eprintln!(
            "warning: the board's tilts span {t:.1} deg, short of the target {target_tilt_deg:.1} deg: turned views pin the focal length"
        );
    }
    match focal {
        Some(f) if f.fx_sd_px > target_fx_sd_px => eprintln!(
            "warning: the focal length's running sd is {:.3} px, above the target {target_fx_sd_px:.3} px: add turned views (turns_deg) or runs",
            f.fx_sd_px
        ),
        _ => {}
    }
}

/// The command message of an action (reports are not commands).
pub fn command(a: &Action, seq: u64, stamp_ns: u64) -> Command {
    let mut c = Command::new(CommandKind::CaptureNow, seq, stamp_ns);
    c.kind = match *a {
        Action::Goal {
            waypoint,
            x,
            y,
            yaw,
        } => {
            (c.waypoint, c.x, c.y, c.yaw) = (waypoint, x, y, yaw);
            CommandKind::GoToWaypoint
        }
        Action::LiftTo { height_mm } => {
            c.lift_height_mm = height_mm;
            CommandKind::LiftTo
        }
        Action::LiftStop => CommandKind::LiftStop,
        Action::Capture => CommandKind::CaptureNow,
        Action::RejectCapture => CommandKind::RejectCapture,
        Action::Finish | Action::Report(_) => CommandKind::Finish,
    }
    .code();
    c
}

//! [`run`]: the node around the step: opens the ports, restores the
//! journal, feeds every received message to [`SolverStep::accept`],
//! journals what it returns *before* acknowledging, and publishes the
//! results once the session is due, after the result's consumers are
//! connected. Meanwhile, with an output named `progress`, it publishes each
//! camera's running calibration there whenever the coverage guidance
//! re-solved it with new views (`FLAG_PROGRESS`,
//! [`rigcal_report::progress::RunningCalibration`]).

use std::time::{Duration, Instant};

use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, PortType};
use rigcal_runtime::{AnyInput, Runtime, Wake};

use crate::step::message_of;
use crate::{Journal, SolverNodeError, SolverStep};

/// Runs until the session is solved and published, then keeps
/// acknowledging resends until the launcher stops it.
pub fn run(rt: Runtime) -> Result<(), SolverNodeError> {
    let NodeParams::Solver(params) = rt.config().params.clone() else {
        return Err(SolverNodeError::WrongParams);
    };
    let mut step = SolverStep::new(
        params,
        &rt.config().board,
        &rt.config().cameras,
        rt.config().scene.as_ref(),
    )?;
    let journal_path = rt
        .run_dir()?
        .join(format!("{}.journal.jsonl", rt.node_id()));
    let (mut journal, entries) = Journal::open(&journal_path)?;
    if !entries.is_empty() {
        eprintln!(
            "resuming from {}: {} journaled entries",
            journal_path.display(),
            entries.len()
        );
    }
    for e in &entries {
        step.apply(e);
    }

    let ports: Vec<AnyInput<'_>> = rt.any_inputs()?.into_iter().map(|(_, i)| i).collect();
    let result_port = rt
        .config()
        .outputs
        .iter()
        .find(|p| p.ty == PortType::CalibrationResult && p.port != PROGRESS_PORT)
        .map(|p| p.port.clone())
        .unwrap_or_default();
    let results = rt.slice_output::<ResultHeader>(&result_port)?;
    let progress = match rt
        .config()
        .outputs
        .iter()
        .any(|p| p.ty == PortType::CalibrationResult && p.port == PROGRESS_PORT)
    {
        true => Some(rt.slice_output::<ResultHeader>(PROGRESS_PORT)?),
        false => None,
    };
    let acks = match rt.config().outputs.iter().find(|p| p.ty == PortType::Ack) {
        Some(p) => Some(rt.output::<Ack>(&p.port.clone())?),
        None => None,
    };
    rt.report_ready();

    let listeners: Vec<_> = ports.iter().map(AnyInput::listener).collect();
    let mut published = 0u64;
    let mut similar = 0u64;
    let mut guidance = Guidance {
        progress,
        ..Guidance::default()
    };
    loop {
        if step.due() {
            // Hashed now, when the recordings have been read: what the
            // result was computed from (as `rigcal solve-session` records).
            let inputs = &rt.config().run.inputs;
            match rigcal_report::calibration::Provenance::of_session(
                inputs.pipeline.as_deref(),
                Some(&rt.config().pipeline_text),
                &inputs.recordings,
            ) {
                Ok(p) => step.set_provenance(p),
                Err(e) => eprintln!("warning: the results carry no provenance: {e}"),
            }
            let r = step.solve();
            wait_for_consumers(&rt, &results)?;
            let last_stamp = r.cameras.iter().map(|c| c.stamp_ns).max().unwrap_or(0);
            let mut send = |camera: &str, flags: u32, body: Result<&str, &str>| {
                let header = ResultHeader {
                    version: ResultHeader::VERSION,
                    encoding: ResultEncoding::Json.code(),
                    seq: published,
                    stamp_ns: last_stamp,
                    camera_id: CameraId::new(camera).unwrap_or_default(),
                    flags,
                    ok: body.is_ok() as u32,
                };
                published += 1;
                let (Ok(b) | Err(b)) = body;
                results.send_copy(header, b.as_bytes())
            };
            send("summary", FLAG_SUMMARY, Ok(&r.summary))?;
            for c in &r.cameras {
                if let Err(e) = &c.document {
                    eprintln!("{e}");
                }
                send(&c.camera, 0, c.document.as_deref().map_err(String::as_str))?;
                eprintln!(
                    "camera `{}`: {} views, result published",
                    c.camera,
                    step.view_count(&c.camera)
                );
            }
        }
        match rt.wait(&listeners, Duration::from_millis(500))? {
            Wake::Stop => {
                let last = state(step.solved(), similar, "stopped before solving");
                rt.report_status(&last, true);
                break;
            }
            Wake::Timeout => {}
            Wake::Ready(fired) => {
                for i in fired {
                    ports[i].drain(|m| -> Result<(), SolverNodeError> {
                        let Some(m) = message_of(m) else {
                            return Ok(());
                        };
                        let outcome = step.accept(m);
                        for e in &outcome.journal {
                            journal.append(e)?;
                        }
                        if let Some(why) = &outcome.rejected {
                            eprintln!("not used: {why}");
                        }
                        similar += outcome.similar as u64;
                        if let Some(a) = &acks {
                            a.send(outcome.ack)?;
                        }
                        Ok(())
                    })?;
                }
            }
        }
        if !step.solved() {
            guidance.show(&rt, &mut step);
        }
        rt.report_status(&state(step.solved(), similar, "accumulating"), false);
    }
    Ok(())
}

/// The solver's status: solved, or `unsolved`; with the views view
/// selection skipped so far, which stays in the last status the launcher
/// reports once solved.
fn state(solved: bool, similar: u64, unsolved: &str) -> String {
    let s = if solved { "solved" } else { unsolved };
    match similar {
        0 => s.to_string(),
        n => format!("{s} ({n} views too like earlier ones skipped)"),
    }
}

/// The output that carries the running calibrations.
pub const PROGRESS_PORT: &str = "progress";

/// Live coverage guidance in the terminal of `rigcal run`: per camera, the
/// X, Y, size and skew bars (percent of ROS's required range) and, when it
/// changes, the verdict or the next step as a line of the solver's log;
/// and the running calibration on the `progress` output, if there is one.
#[derive(Default)]
struct Guidance<'a> {
    last: Option<Instant>,
    /// How long the last update took: the next one waits at least 4x as
    /// long, so the running calibrations never take more than a fifth of
    /// the solver's time.
    cost: Duration,
    announcer: rigcal_guide::Announcer,
    progress: Option<rigcal_runtime::SliceOutput<'a, ResultHeader>>,
    /// Views of the last running calibration published, per camera.
    published: std::collections::BTreeMap<String, usize>,
    sent: u64,
}

impl Guidance<'_> {
    fn show(&mut self, rt: &Runtime, step: &mut SolverStep) {
        let gap = (self.cost * 4).max(Duration::from_secs(2));
        if self.last.is_some_and(|t| t.elapsed() < gap) {
            return;
        }
        let t0 = Instant::now();
        for (camera, s) in step.guidance() {
            for b in &s.bars {
                rt.report_bar(
                    &format!("{camera}:{}", b.name),
                    (b.progress * 100.0).round() as u64,
                    100,
                );
            }
            if let Some(line) = self.announcer.announce(&camera, &s) {
                eprintln!("{line}");
            }
            self.publish(rt, &camera, &s);
        }
        self.cost = t0.elapsed();
        self.last = Some(Instant::now());
    }
}

impl Guidance<'_> {
    /// Sends the camera's running calibration when it has one with views
    /// not published yet. A progress port that cannot take it is reported
    /// once and not used again: the running estimate is never worth the
    /// session.
    fn publish(&mut self, rt: &Runtime, camera: &str, s: &rigcal_guide::GuideStatus) {
        let Some(out) = &self.progress else {
            return;
        };
        if s.std_dev.is_empty() || self.published.get(camera) == Some(&s.views) {
            return;
        }
        let running = rigcal_report::progress::RunningCalibration {
            camera: camera.to_string(),
            views: s.views,
            intrinsics: s.intrinsics.iter().cloned().collect(),
            std_dev: s.std_dev.iter().cloned().collect(),
            projection_uncertainty_p90_px: s.uncertainty.as_ref().map(|u| u.p90_px),
            good_enough: s.good_enough,
        };
        let Ok(body) = serde_json::to_string(&running) else {
            return;
        };
        let header = ResultHeader {
            version: ResultHeader::VERSION,
            encoding: ResultEncoding::Json.code(),
            seq: self.sent,
            stamp_ns: rt.now_ns(),
            camera_id: CameraId::new(camera).unwrap_or_default(),
            flags: FLAG_PROGRESS,
            ok: 1,
        };
        match out.send_copy(header, body.as_bytes()) {
            Ok(()) => {
                self.sent += 1;
                self.published.insert(camera.to_string(), s.views);
            }
            Err(e) => {
                eprintln!("warning: the running calibration is not published any more: {e}");
                self.progress = None;
            }
        }
    }
}

fn wait_for_consumers(
    rt: &Runtime,
    out: &rigcal_runtime::SliceOutput<'_, ResultHeader>,
) -> Result<(), SolverNodeError> {
    let t0 = Instant::now();
    let limit = Duration::from_secs(10);
    while out.subscriber_count() < out.port().consumers {
        if t0.elapsed() > limit || !rt.sleep(Duration::from_millis(10)) {
            return Err(SolverNodeError::ConsumersMissing {
                port: out.port().port.clone(),
                consumers: out.port().consumers,
                connected: out.subscriber_count(),
                waited_ms: limit.as_millis() as u64,
            });
        }
    }
    Ok(())
}

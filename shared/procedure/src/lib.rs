//! The on-robot calibration procedure as a pure state machine: the
//! sequencer node drives it from live messages, and the simulator's tests
//! drive it from a clock they control.
//!
//! Contract: [`Procedure::step`] takes the run time (ns) and one
//! [`Input`] (a pose, a lift state, a camera's detection, the solver's
//! running focal length, or a tick) and
//! returns the [`Action`]s to carry out, in order: commands to send (goal,
//! lift move, lift stop, capture, reject the last capture, finish) and
//! [`Report`]s to log and journal. For each planned view it
//!
//! 1. sends the station's goal (once per station) and waits until the
//!    robot is still (odometry within `stable_m` / `stable_deg` for
//!    `stable_ms`) with a localization taken since it stopped within the
//!    goal tolerance;
//! 2. moves the lift and waits until it is idle within `lift_tolerance_mm`
//!    of the target (a lift fault stops the rig and is handled by policy);
//! 3. waits until the robot is still again, requests a capture, and waits
//!    for every camera's detection stamped at or after the request;
//! 4. accepts the view when the reference camera found the whole board
//!    (or, with `partial_board_min_corners`, at least that many corners of
//!    a board seen in part, which the solve labels from the pose prior),
//!    the frame is sharp (edge width at most `max_edge_width_px`) and the
//!    robot moved less than `max_drift_m` / `max_drift_deg` meanwhile;
//!    otherwise it rejects the capture (the solver drops its frames) and
//!    tries again up to `retries` times, then goes on without the view.
//!
//! A goal not reached within `goal_timeout_ms` or a lift fault or timeout
//! follows `on_fault`: `retry` (wait `fault_retry_ms`, try again up to
//! `retries` times, then skip the waypoint), `skip-waypoint`, or `abort`
//! (stop the lift and finish: the views accepted so far are solved).
//! Nothing waits without a deadline, so the procedure always ends.
//!
//! The solver's running focal length of the reference camera is kept for
//! the progress display and the final report, and its standard deviation
//! reaching `target_fx_sd_px` is reported once ([`Report::FocalTargetMet`]);
//! it does not change the plan.
//!
//! Key design decision: no I/O and no clock of its own. Time is an
//! argument, so a test steps a simulated hour in milliseconds and a fault
//! case is an exact, repeatable sequence of inputs.

pub mod plan;

use std::collections::BTreeMap;

pub use plan::{Plan, PlanError, PlannedView};
pub use rigcal_guide::Coverage;
use rigcal_pipeline::{FaultPolicy, SequencerParams};
use serde::{Deserialize, Serialize};

const MS: u64 = 1_000_000;

/// Which pose stream a pose came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// Localization in the map.
    Map,
    /// Wheel odometry.
    Odom,
}

/// What the lift reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiftMotion {
    /// At rest.
    Idle,
    /// Travelling.
    Moving,
    /// Stopped on an error.
    Fault,
}

/// One camera's detection of a frame, as the procedure needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection<'a> {
    /// The camera.
    pub camera: &'a str,
    /// The frame's stamp (ns, run time).
    pub stamp_ns: u64,
    /// Every corner of the board was found.
    pub found: bool,
    /// Corners found.
    pub count: u32,
    /// Corners of a board seen only in part: labelled, or an unlabelled
    /// grid (which the solve labels from the pose prior); 0 when none.
    pub partial_corners: u32,
    /// Median edge width, pixels (lower is sharper; 0 = unknown).
    pub edge_width_px: f64,
    /// The corners' pixel positions (for coverage).
    pub corners: &'a [Option<[f64; 2]>],
    /// `[width, height]` of the image.
    pub image_size: [u32; 2],
}

/// One input to [`Procedure::step`].
#[derive(Debug, Clone, PartialEq)]
pub enum Input<'a> {
    /// Time passed; nothing arrived.
    Tick,
    /// A base pose: x, y (m), yaw (rad).
    Pose {
        /// Map or odom.
        source: PoseSource,
        /// Stamp (ns).
        stamp_ns: u64,
        /// x, y, yaw.
        pose: [f64; 3],
    },
    /// A lift state.
    Lift {
        /// Stamp (ns).
        stamp_ns: u64,
        /// What it is doing.
        motion: LiftMotion,
        /// Its height, mm.
        height_mm: f64,
        /// Its last error.
        error: Option<&'a str>,
    },
    /// A camera's detection.
    Corners(Detection<'a>),
    /// The solver's running estimate of a camera's focal length.
    Estimate(FocalEstimate<'a>),
}

/// The solver's running intrinsics of one camera, as the procedure needs
/// them: the focal length and its standard deviation after `views` views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocalEstimate<'a> {
    /// The camera.
    pub camera: &'a str,
    /// Views the running calibration used.
    pub views: usize,
    /// fx, pixels.
    pub fx_px: f64,
    /// Its standard deviation (1 sigma), pixels.
    pub fx_sd_px: f64,
}

/// The latest running focal length of the reference camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Focal {
    /// Views the running calibration used.
    pub views: usize,
    /// fx, pixels.
    pub fx_px: f64,
    /// Its standard deviation (1 sigma), pixels.
    pub fx_sd_px: f64,
}

/// What the procedure asks its node to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum Action {
    /// Send the base to a goal (a new station).
    Goal {
        /// The goal's waypoint number.
        waypoint: u32,
        /// x (m), map.
        x: f64,
        /// y (m), map.
        y: f64,
        /// Heading (rad), map.
        yaw: f64,
    },
    /// Move the lift.
    LiftTo {
        /// Target height, mm.
        height_mm: f64,
    },
    /// Stop the lift where it is.
    LiftStop,
    /// Take the next frame of every camera as a view.
    Capture,
    /// The last capture is not a view.
    RejectCapture,
    /// The procedure is over.
    Finish,
    /// Something to log and journal.
    Report(Report),
}

/// What happened, for the log, the journal and the progress display.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "report", rename_all = "snake_case")]
pub enum Report {
    /// A view was accepted.
    Accepted {
        /// Index in the plan.
        view: usize,
        /// Its name.
        name: String,
        /// Attempts it took.
        attempts: u32,
    },
    /// A capture was rejected.
    Rejected {
        /// Index in the plan.
        view: usize,
        /// Its name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A fault: the lift, or a goal not reached.
    Fault {
        /// Index in the plan.
        view: usize,
        /// What went wrong.
        what: String,
        /// What the policy does about it.
        then: String,
    },
    /// Views given up.
    Skipped {
        /// First view skipped.
        from: usize,
        /// Views skipped.
        count: usize,
        /// Why.
        reason: String,
    },
    /// The solver's focal-length uncertainty of the reference camera
    /// reached `target_fx_sd_px` (reported once).
    FocalTargetMet {
        /// Views accepted when it did.
        accepted: usize,
        /// The running estimate.
        focal: Focal,
        /// The target, pixels.
        target_fx_sd_px: f64,
    },
    /// The procedure stopped early.
    Aborted {
        /// Why.
        reason: String,
    },
    /// The procedure is over.
    Finished {
        /// Views accepted.
        accepted: usize,
        /// Views planned.
        planned: usize,
        /// Captures rejected.
        rejected: usize,
        /// Views skipped.
        skipped: usize,
        /// Predicted tilt span of the accepted views, degrees.
        tilt_span_deg: Option<f64>,
        /// Fraction of the reference image's cells the corners reached.
        coverage: f64,
        /// The solver's last running focal length of the reference camera
        /// (none when no solver reports one).
        #[serde(default)]
        focal: Option<Focal>,
    },
}

/// The step a view is at.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Start,
    Navigating {
        since: u64,
    },
    Lifting {
        since: u64,
        target: f64,
    },
    Settling {
        since: u64,
    },
    Capturing {
        since: u64,
        odom: Option<[f64; 3]>,
        got: BTreeMap<String, Verdict>,
    },
    FaultWait {
        until: u64,
        retry_goal: bool,
    },
    Done,
}

#[derive(Debug, Clone, PartialEq)]
struct Verdict {
    found: bool,
    count: u32,
    partial: u32,
    edge_width_px: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Failure {
    Goal,
    Lift,
    View,
}

/// A snapshot for the progress display.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Progress {
    /// Current run, from 1 (0 before the start).
    pub run: u32,
    /// Runs planned.
    pub runs: u32,
    /// Views done (accepted, or given up).
    pub done: usize,
    /// Views planned.
    pub planned: usize,
    /// Views accepted.
    pub accepted: usize,
    /// Captures rejected.
    pub rejected: usize,
    /// Views skipped.
    pub skipped: usize,
    /// The current step, in words.
    pub step: String,
    /// The solver's latest running focal length of the reference camera.
    pub focal: Option<Focal>,
    /// The target of its standard deviation, pixels.
    pub target_fx_sd_px: f64,
}

/// The procedure (see the crate docs).
#[derive(Debug, Clone)]
pub struct Procedure {
    plan: Plan,
    p: SequencerParams,
    cameras: Vec<String>,
    reference: String,
    current: usize,
    phase: Phase,
    attempts: u32,
    odom: Option<(u64, [f64; 3])>,
    map: Option<(u64, [f64; 3])>,
    still_anchor: Option<(u64, [f64; 3])>,
    lift: Option<(u64, LiftMotion, f64)>,
    at_station: Option<usize>,
    accepted: Vec<usize>,
    rejected: usize,
    skipped: usize,
    coverage: Coverage,
    focal: Option<Focal>,
    focal_met: bool,
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        std::f64::consts::TAU - d
    } else {
        d
    }
}

fn moved(a: &[f64; 3], b: &[f64; 3]) -> (f64, f64) {
    (
        (a[0] - b[0]).hypot(a[1] - b[1]),
        angle_diff(a[2], b[2]).to_degrees(),
    )
}

impl Procedure {
    /// A procedure over `plan` for `cameras` (the reference camera is
    /// `params.reference` or the first).
    pub fn new(plan: Plan, params: SequencerParams, cameras: Vec<String>) -> Self {
        let reference = params
            .reference
            .clone()
            .or_else(|| cameras.first().cloned())
            .unwrap_or_default();
        Self {
            plan,
            p: params,
            cameras,
            reference,
            current: 0,
            phase: Phase::Start,
            attempts: 0,
            odom: None,
            map: None,
            still_anchor: None,
            lift: None,
            at_station: None,
            accepted: Vec::new(),
            rejected: 0,
            skipped: 0,
            coverage: Coverage::new(8, 6),
            focal: None,
            focal_met: false,
        }
    }

    /// The plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Resumes after a restart: the views in `accepted` (plan indices) were
    /// taken before; the procedure continues after the last of them.
    pub fn resume(&mut self, accepted: &[usize]) {
        if let Some(&last) = accepted.iter().max() {
            self.accepted = accepted.to_vec();
            self.current = (last + 1).min(self.plan.views.len());
        }
    }

    /// The solver's latest running focal length of the reference camera.
    pub fn focal(&self) -> Option<Focal> {
        self.focal
    }

    /// True once the procedure has finished (or aborted).
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// The plan indices of the views accepted so far.
    pub fn accepted(&self) -> &[usize] {
        &self.accepted
    }

    /// The corner coverage of the reference camera so far.
    pub fn coverage(&self) -> &Coverage {
        &self.coverage
    }

    /// A snapshot for the progress display.
    pub fn progress(&self) -> Progress {
        let view = self.plan.views.get(self.current);
        Progress {
            run: view.map_or(self.plan.runs, |v| v.run + 1),
            runs: self.plan.runs,
            done: self.current.min(self.plan.views.len()),
            planned: self.plan.views.len(),
            accepted: self.accepted.len(),
            rejected: self.rejected,
            skipped: self.skipped,
            focal: self.focal,
            target_fx_sd_px: self.p.target_fx_sd_px,
            step: match (&self.phase, view) {
                (Phase::Done, _) | (_, None) => "done".into(),
                (Phase::Start, Some(v)) => format!("{}: starting", v.name()),
                (Phase::Navigating { .. }, Some(v)) => format!("{}: driving to the goal", v.name()),
                (Phase::Lifting { target, .. }, Some(v)) => {
                    format!("{}: lift to {target:.0} mm", v.name())
                }
                (Phase::Settling { .. }, Some(v)) => {
                    format!("{}: waiting for the robot to be still", v.name())
                }
                (Phase::Capturing { .. }, Some(v)) => format!("{}: capturing", v.name()),
                (Phase::FaultWait { .. }, Some(v)) => {
                    format!("{}: waiting after a fault", v.name())
                }
            },
        }
    }

    /// Ctrl-C: stop the lift first.
    pub fn stop(&mut self) -> Vec<Action> {
        self.phase = Phase::Done;
        vec![
            Action::LiftStop,
            Action::Report(Report::Aborted {
                reason: "stopped (Ctrl-C or the launcher)".into(),
            }),
        ]
    }

    /// One input at run time `now` (ns); see the crate docs.
    pub fn step(&mut self, now: u64, input: Input<'_>) -> Vec<Action> {
        let mut out = Vec::new();
        if let Input::Estimate(e) = input {
            self.estimate(e, &mut out);
        }
        self.observe(input);
        // Each pass either changes the phase or waits; a handful of
        // transitions per input at most.
        for _ in 0..16 {
            let before = self.phase.clone();
            self.advance(now, &mut out);
            if self.phase == before {
                break;
            }
        }
        out
    }

    /// Keeps the reference camera's running focal length, and reports once
    /// when its uncertainty reaches the target. Estimates that are not
    /// finite and positive are not estimates.
    fn estimate(&mut self, e: FocalEstimate<'_>, out: &mut Vec<Action>) {
        if e.camera != self.reference
            || !(e.fx_px.is_finite() && e.fx_px > 0.0)
            || !(e.fx_sd_px.is_finite() && e.fx_sd_px >= 0.0)
        {
            return;
        }
        let focal = Focal {
            views: e.views,
            fx_px: e.fx_px,
            fx_sd_px: e.fx_sd_px,
        };
        self.focal = Some(focal);
        if !self.focal_met && focal.fx_sd_px <= self.p.target_fx_sd_px {
            self.focal_met = true;
            out.push(Action::Report(Report::FocalTargetMet {
                accepted: self.accepted.len(),
                focal,
                target_fx_sd_px: self.p.target_fx_sd_px,
            }));
        }
    }

    fn observe(&mut self, input: Input<'_>) {
        match input {
            Input::Tick | Input::Estimate(_) => {}
            Input::Pose {
                source,
                stamp_ns,
                pose,
            } => {
                if !pose.iter().all(|v| v.is_finite()) {
                    return;
                }
                match source {
                    PoseSource::Map => self.map = Some((stamp_ns, pose)),
                    PoseSource::Odom => {
                        self.odom = Some((stamp_ns, pose));
                        let keep = self.still_anchor.is_some_and(|(_, a)| {
                            let (d, r) = moved(&a, &pose);
                            d <= self.p.stable_m && r <= self.p.stable_deg
                        });
                        if !keep {
                            self.still_anchor = Some((stamp_ns, pose));
                        }
                    }
                }
            }
            Input::Lift {
                stamp_ns,
                motion,
                height_mm,
                error: _,
            } => {
                if height_mm.is_finite() || motion == LiftMotion::Fault {
                    self.lift = Some((stamp_ns, motion, height_mm));
                }
            }
            Input::Corners(d) => {
                if let Phase::Capturing { since, got, .. } = &mut self.phase {
                    if d.stamp_ns >= *since && self.cameras.iter().any(|c| c == d.camera) {
                        got.insert(
                            d.camera.to_string(),
                            Verdict {
                                found: d.found,
                                count: d.count,
                                partial: d.partial_corners,
                                edge_width_px: d.edge_width_px,
                            },
                        );
                        if d.camera == self.reference && d.found {
                            self.coverage.pending(d.corners, d.image_size);
                        }
                    }
                }
            }
        }
    }

    /// Whether the robot has been still for `stable_ms` (by odometry, or by
    /// localization where there is none), as of `now`.
    fn still(&self, now: u64) -> Option<u64> {
        let (anchor_t, _) = self.still_anchor?;
        let (last_t, _) = self.odom?;
        let window = self.p.stable_ms * MS;
        // A stream that went quiet says nothing about stillness.
        let fresh = now.saturating_sub(last_t) <= window.max(500 * MS);
        (fresh && last_t.saturating_sub(anchor_t) >= window).then_some(anchor_t)
    }

    fn at_goal(&self, now: u64, goal: &[f64; 3]) -> bool {
        let Some(still_since) = self.still(now) else {
            return false;
        };
        let Some((map_t, map)) = self.map else {
            return false;
        };
        let (d, r) = moved(&map, goal);
        map_t >= still_since && d <= self.p.goal_tolerance_m && r <= self.p.goal_tolerance_deg
    }

    fn view(&self) -> Option<&PlannedView> {
        self.plan.views.get(self.current)
    }

    fn advance(&mut self, now: u64, out: &mut Vec<Action>) {
        let Some(view) = self.view().cloned() else {
            if self.phase != Phase::Done {
                self.finish(out);
            }
            return;
        };
        match self.phase.clone() {
            Phase::Done => {}
            Phase::Start => {
                if self.at_station == Some(view.station) {
                    self.start_lift(now, &view, out);
                } else {
                    self.send_goal(now, &view, out);
                }
            }
            Phase::Navigating { since } => {
                if self.at_goal(now, &view.goal) {
                    self.at_station = Some(view.station);
                    self.attempts = 0;
                    self.start_lift(now, &view, out);
                } else if now.saturating_sub(since) > self.p.goal_timeout_ms * MS {
                    let last = self
                        .map
                        .map(|(_, m)| {
                            format!(
                                "; last localization ({:.3}, {:.3}, {:.1}°)",
                                m[0],
                                m[1],
                                m[2].to_degrees()
                            )
                        })
                        .unwrap_or_else(|| "; no localization received".into());
                    let what = format!(
                        "goal ({:.3}, {:.3}, {:.1}°) of waypoint {} not reached within {} ms{last}",
                        view.goal[0],
                        view.goal[1],
                        view.goal[2].to_degrees(),
                        view.goal_number,
                        self.p.goal_timeout_ms
                    );
                    self.fail(now, Failure::Goal, what, out);
                }
            }
            Phase::Lifting { since, target } => match self.lift {
                Some((t, LiftMotion::Fault, h)) if t >= since => {
                    out.push(Action::LiftStop);
                    let what = format!("lift fault at {h:.1} mm while moving to {target:.0} mm");
                    self.fail(now, Failure::Lift, what, out);
                }
                Some((t, LiftMotion::Idle, h))
                    if t >= since && (h - target).abs() <= self.p.lift_tolerance_mm =>
                {
                    self.phase = Phase::Settling { since: now };
                }
                _ if now.saturating_sub(since) > self.p.lift_timeout_ms * MS => {
                    out.push(Action::LiftStop);
                    let at = self
                        .lift
                        .map(|(_, m, h)| format!("; last state {m:?} at {h:.1} mm"))
                        .unwrap_or_else(|| "; no lift state received".into());
                    let what = format!(
                        "lift did not reach {target:.0} mm within {} ms{at}",
                        self.p.lift_timeout_ms
                    );
                    self.fail(now, Failure::Lift, what, out);
                }
                _ => {}
            },
            Phase::Settling { since } => {
                if self.still(now).is_some() {
                    out.push(Action::Capture);
                    self.phase = Phase::Capturing {
                        since: now,
                        odom: self.odom.map(|(_, p)| p),
                        got: BTreeMap::new(),
                    };
                } else if now.saturating_sub(since) > self.p.goal_timeout_ms * MS {
                    let what = format!(
                        "the robot did not keep still for {} ms within {} ms",
                        self.p.stable_ms, self.p.goal_timeout_ms
                    );
                    self.reject(now, &view, what, false, out);
                }
            }
            Phase::Capturing { since, odom, got } => {
                let missing: Vec<&str> = self
                    .cameras
                    .iter()
                    .filter(|c| !got.contains_key(*c))
                    .map(String::as_str)
                    .collect();
                if missing.is_empty() {
                    let r = &got[&self.reference];
                    let drift = match (odom, self.odom) {
                        (Some(a), Some((_, b))) => Some(moved(&a, &b)),
                        _ => None,
                    };
                    let partial_ok = self
                        .p
                        .partial_board_min_corners
                        .is_some_and(|n| r.partial >= n);
                    let why = if !r.found && !partial_ok {
                        Some(format!(
                            "the board was not found whole in `{}` ({} corners{})",
                            self.reference,
                            r.count,
                            match (r.partial, self.p.partial_board_min_corners) {
                                (0, _) => String::new(),
                                (p, Some(n)) =>
                                    format!(", {p} of a partial board, at least {n} kept"),
                                (p, None) => format!(", {p} of a partial board"),
                            }
                        ))
                    } else if r.edge_width_px > self.p.max_edge_width_px {
                        Some(format!(
                            "the frame of `{}` is blurred (edge width {:.2} px, at most {:.2})",
                            self.reference, r.edge_width_px, self.p.max_edge_width_px
                        ))
                    } else if let Some((d, a)) =
                        drift.filter(|(d, a)| *d > self.p.max_drift_m || *a > self.p.max_drift_deg)
                    {
                        Some(format!(
                            "the robot moved {:.1} mm / {:.3}° during the capture (at most {:.1} mm / {:.3}°)",
                            d * 1e3,
                            a,
                            self.p.max_drift_m * 1e3,
                            self.p.max_drift_deg
                        ))
                    } else {
                        None
                    };
                    match why {
                        None => {
                            self.coverage.commit();
                            self.accepted.push(self.current);
                            out.push(Action::Report(Report::Accepted {
                                view: self.current,
                                name: view.name(),
                                attempts: self.attempts + 1,
                            }));
                            self.next_view();
                        }
                        Some(reason) => self.reject(now, &view, reason, true, out),
                    }
                } else if now.saturating_sub(since) > self.p.capture_timeout_ms * MS {
                    let reason = format!(
                        "no detection from {} within {} ms",
                        missing.join(", "),
                        self.p.capture_timeout_ms
                    );
                    self.reject(now, &view, reason, true, out);
                }
            }
            Phase::FaultWait { until, retry_goal } => {
                if now >= until {
                    if retry_goal {
                        self.send_goal(now, &view, out);
                    } else {
                        self.start_lift(now, &view, out);
                    }
                }
            }
        }
    }

    fn send_goal(&mut self, now: u64, view: &PlannedView, out: &mut Vec<Action>) {
        out.push(Action::Goal {
            waypoint: view.goal_number,
            x: view.goal[0],
            y: view.goal[1],
            yaw: view.goal[2],
        });
        self.at_station = None;
        // Stillness must be earned again after the goal.
        self.still_anchor = None;
        self.phase = Phase::Navigating { since: now };
    }

    fn start_lift(&mut self, now: u64, view: &PlannedView, out: &mut Vec<Action>) {
        let target = view.height_mm;
        let there = matches!(self.lift, Some((_, LiftMotion::Idle, h)) if (h - target).abs() <= self.p.lift_tolerance_mm);
        if there {
            self.phase = Phase::Settling { since: now };
        } else {
            out.push(Action::LiftTo { height_mm: target });
            self.phase = Phase::Lifting { since: now, target };
        }
    }

    fn reject(
        &mut self,
        now: u64,
        view: &PlannedView,
        reason: String,
        captured: bool,
        out: &mut Vec<Action>,
    ) {
        if captured {
            out.push(Action::RejectCapture);
            self.rejected += 1;
        }
        self.coverage.discard();
        out.push(Action::Report(Report::Rejected {
            view: self.current,
            name: view.name(),
            reason,
        }));
        self.fail(now, Failure::View, String::new(), out);
    }

    fn fail(&mut self, now: u64, kind: Failure, what: String, out: &mut Vec<Action>) {
        self.attempts += 1;
        let retries_left = self.attempts <= self.p.retries;
        if kind == Failure::View {
            if retries_left {
                self.phase = Phase::Settling { since: now };
            } else {
                let name = self.view().map(PlannedView::name).unwrap_or_default();
                out.push(Action::Report(Report::Skipped {
                    from: self.current,
                    count: 1,
                    reason: format!(
                        "{name}: no acceptable capture in {} attempts",
                        self.attempts
                    ),
                }));
                self.skipped += 1;
                self.next_view();
            }
            return;
        }
        let then = match self.p.on_fault {
            FaultPolicy::Abort => "abort".to_string(),
            FaultPolicy::SkipWaypoint => "skip the waypoint".to_string(),
            FaultPolicy::Retry if retries_left => format!(
                "retry {} of {} in {} ms",
                self.attempts, self.p.retries, self.p.fault_retry_ms
            ),
            FaultPolicy::Retry => "skip the waypoint (no retries left)".to_string(),
        };
        out.push(Action::Report(Report::Fault {
            view: self.current,
            what: what.clone(),
            then,
        }));
        match self.p.on_fault {
            FaultPolicy::Abort => {
                out.push(Action::LiftStop);
                out.push(Action::Report(Report::Aborted { reason: what }));
                self.finish(out);
            }
            FaultPolicy::Retry if retries_left => {
                self.phase = Phase::FaultWait {
                    until: now + self.p.fault_retry_ms * MS,
                    retry_goal: kind == Failure::Goal,
                };
            }
            _ => self.skip_waypoint(what, out),
        }
    }

    fn skip_waypoint(&mut self, reason: String, out: &mut Vec<Action>) {
        let Some(v) = self.view().cloned() else {
            return;
        };
        let from = self.current;
        let mut end = from;
        while self
            .plan
            .views
            .get(end)
            .is_some_and(|w| w.run == v.run && w.waypoint == v.waypoint)
        {
            end += 1;
        }
        out.push(Action::Report(Report::Skipped {
            from,
            count: end - from,
            reason: format!("run {} waypoint {}: {reason}", v.run + 1, v.waypoint),
        }));
        self.skipped += end - from;
        self.current = end;
        self.attempts = 0;
        self.at_station = None;
        self.phase = Phase::Start;
    }

    fn next_view(&mut self) {
        self.current += 1;
        self.attempts = 0;
        self.phase = Phase::Start;
    }

    fn finish(&mut self, out: &mut Vec<Action>) {
        out.push(Action::Finish);
        let accepted_views = self.accepted.iter().filter_map(|&i| self.plan.views.get(i));
        out.push(Action::Report(Report::Finished {
            accepted: self.accepted.len(),
            planned: self.plan.views.len(),
            rejected: self.rejected,
            skipped: self.skipped,
            tilt_span_deg: Plan::tilt_span_deg(accepted_views),
            coverage: self.coverage.fraction(),
            focal: self.focal,
        }));
        self.phase = Phase::Done;
    }
}

#[cfg(test)]
mod tests;

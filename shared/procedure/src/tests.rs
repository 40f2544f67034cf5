//! The procedure against a small simulated world: a base that drives to
//! goals at a speed, a lift that moves at a speed, cameras that answer a
//! capture 50 ms later. Faults are switches of that world.

use super::*;
use rigcal_math::synth::SessionSpec;
use rigcal_pipeline::{PlanCamera, TurnsConfig, WaypointConfig};
use rigcal_session::{pose_config, Scene};

const STEP: u64 = 20 * MS;

fn scene() -> Scene {
    let spec = SessionSpec::paper_like();
    Scene {
        rig: spec.rig,
        nominal_rotation: None,
        noise: Default::default(),
        board: rigcal_math::Board::new(9, 6, 0.03).unwrap(),
    }
}

fn params() -> SequencerParams {
    let spec = SessionSpec::paper_like();
    SequencerParams {
        waypoints: spec
            .waypoints
            .iter()
            .map(|w| WaypointConfig {
                x: w.x,
                y: w.y,
                yaw_deg: None,
            })
            .collect(),
        heights_mm: vec![0.0, 200.0],
        runs: 1,
        turns_deg: TurnsConfig::Named("auto".into()),
        plan_camera: Some(PlanCamera {
            image_size: [1280, 720],
            focal_px: 900.0,
            margin_px: 20.0,
        }),
        plan_mount: Some(pose_config(&spec.base_from_camera)),
        stable_ms: 500,
        goal_timeout_ms: 30_000,
        lift_timeout_ms: 20_000,
        fault_retry_ms: 2_000,
        ..SequencerParams::default()
    }
}

/// The world the procedure drives.
struct World {
    t: u64,
    pose: [f64; 3],
    goal: Option<[f64; 3]>,
    lift_mm: f64,
    lift_target: Option<f64>,
    lift_fault_until: Option<u64>,
    unreachable: bool,
    creep_captures: u32,
    creep_until: u64,
    blurred_captures: u32,
    /// Captures that see only 20 corners of the board, as an unlabelled
    /// grid (the board half out of view after a turn).
    partial_captures: u32,
    capture_at: Option<u64>,
    commands: Vec<Action>,
    reports: Vec<Report>,
}

impl World {
    fn new() -> Self {
        Self {
            t: 1_000 * MS,
            pose: [0.0, 0.0, 0.0],
            goal: None,
            lift_mm: 0.0,
            lift_target: None,
            lift_fault_until: None,
            unreachable: false,
            creep_captures: 0,
            creep_until: 0,
            blurred_captures: 0,
            partial_captures: 0,
            capture_at: None,
            commands: Vec::new(),
            reports: Vec::new(),
        }
    }

    fn apply(&mut self, actions: Vec<Action>) {
        for a in actions {
            match &a {
                Action::Goal { x, y, yaw, .. } => self.goal = Some([*x, *y, *yaw]),
                Action::LiftTo { height_mm } => self.lift_target = Some(*height_mm),
                Action::LiftStop => self.lift_target = None,
                Action::Capture => {
                    self.capture_at = Some(self.t + 50 * MS);
                    if self.creep_captures > 0 {
                        self.creep_captures -= 1;
                        self.creep_until = self.t + 300 * MS;
                    }
                }
                Action::Report(r) => self.reports.push(r.clone()),
                _ => {}
            }
            if !matches!(a, Action::Report(_)) {
                self.commands.push(a);
            }
        }
    }

    /// Runs until the procedure is done or `limit` of run time passed.
    fn run(&mut self, p: &mut Procedure, limit_s: u64) {
        let end = self.t + limit_s * 1_000 * MS;
        let mut tick = 0u64;
        while !p.is_done() && self.t < end {
            self.t += STEP;
            tick += 1;
            // The base: 0.5 m/s, 90°/s, or half a metre short of an
            // unreachable goal.
            if let Some(g) = self.goal.filter(|_| self.t >= self.creep_until) {
                let g = if self.unreachable {
                    [g[0] - 0.5, g[1], g[2]]
                } else {
                    g
                };
                let dt = STEP as f64 * 1e-9;
                let (dx, dy) = (g[0] - self.pose[0], g[1] - self.pose[1]);
                let d = dx.hypot(dy);
                let s = (0.5 * dt).min(d);
                if d > 0.0 {
                    self.pose[0] += dx / d * s;
                    self.pose[1] += dy / d * s;
                }
                let dyaw = (g[2] - self.pose[2]).clamp(-1.57 * dt, 1.57 * dt);
                self.pose[2] += dyaw;
            }
            if self.t < self.creep_until {
                self.pose[0] += 0.05 * STEP as f64 * 1e-9;
            }
            // The lift: 50 mm/s; faulted until a time.
            let faulted = self.lift_fault_until.is_some_and(|u| self.t < u);
            if !faulted {
                if let Some(target) = self.lift_target {
                    let step = 50.0 * STEP as f64 * 1e-9;
                    let d = target - self.lift_mm;
                    self.lift_mm += d.clamp(-step, step);
                    if (self.lift_mm - target).abs() < 1e-9 {
                        self.lift_target = None;
                    }
                }
            }
            let odom = p.step(
                self.t,
                Input::Pose {
                    source: PoseSource::Odom,
                    stamp_ns: self.t,
                    pose: self.pose,
                },
            );
            self.apply(odom);
            if tick % 5 == 0 {
                let map = p.step(
                    self.t,
                    Input::Pose {
                        source: PoseSource::Map,
                        stamp_ns: self.t,
                        pose: self.pose,
                    },
                );
                self.apply(map);
                let motion = if faulted {
                    LiftMotion::Fault
                } else if self.lift_target.is_some() {
                    LiftMotion::Moving
                } else {
                    LiftMotion::Idle
                };
                let lift = p.step(
                    self.t,
                    Input::Lift {
                        stamp_ns: self.t,
                        motion,
                        height_mm: self.lift_mm,
                        error: faulted.then_some("motor current limit"),
                    },
                );
                self.apply(lift);
            }
            if let Some(at) = self.capture_at.filter(|at| self.t >= *at) {
                self.capture_at = None;
                let corners = vec![Some([640.0, 360.0]); 54];
                let blurred = self.blurred_captures > 0;
                if blurred {
                    self.blurred_captures -= 1;
                }
                let partial = self.partial_captures > 0;
                if partial {
                    self.partial_captures -= 1;
                }
                let d = Detection {
                    camera: "rgb",
                    stamp_ns: at - 50 * MS,
                    found: !partial,
                    count: if partial { 0 } else { 54 },
                    partial_corners: if partial { 20 } else { 0 },
                    edge_width_px: if blurred { 7.5 } else { 1.4 },
                    corners: &corners,
                    image_size: [1280, 720],
                };
                let a = p.step(self.t, Input::Corners(d));
                self.apply(a);
            }
            let a = p.step(self.t, Input::Tick);
            self.apply(a);
        }
    }

    fn count(&self, f: impl Fn(&Report) -> bool) -> usize {
        self.reports.iter().filter(|r| f(r)).count()
    }
}

fn procedure(p: SequencerParams) -> Procedure {
    let plan = Plan::new(&p, &scene()).unwrap();
    Procedure::new(plan, p, vec!["rgb".into()])
}

#[test]
fn the_auto_turn_plan_keeps_the_board_in_view_and_turns_both_ways() {
    let plan = Plan::new(&params(), &scene()).unwrap();
    let mut both_ways = 0;
    for (i, turns) in plan.turns_deg.iter().enumerate() {
        assert_eq!(turns[0], 0.0);
        assert!(turns.len() >= 2, "waypoint {i}: {turns:?}");
        assert!(turns[1..].iter().all(|t| t.abs() >= 3.0 && t.abs() <= 35.0));
        both_ways += usize::from(turns.len() == 3);
    }
    // The nearest waypoint (0.8 m from the board) has room on one side only.
    assert!(both_ways >= 4, "{:?}", plan.turns_deg);
    let stations: usize = plan.turns_deg.iter().map(Vec::len).sum();
    assert_eq!(plan.views.len(), stations * 2);
    assert!(Plan::tilt_span_deg(plan.views.iter()).unwrap() > 20.0);
    // Every planned view keeps the board in view: checked again here from
    // the goal itself, independent of the search.
    let spec = SessionSpec::paper_like();
    let camera = spec.camera;
    for v in &plan.views {
        let base = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(v.goal[0], v.goal[1], 0.0),
            nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), v.goal[2]),
        );
        let t =
            (base * spec.base_from_camera).inverse() * spec.rig.map_from_board(v.height_mm * 1e-3);
        for p in rigcal_math::Board::new(9, 6, 0.03).unwrap().object_points() {
            let u = camera.project(&(t * p).coords).expect("in front");
            assert!(
                u.x > 0.0 && u.y > 0.0 && u.x < 1279.0 && u.y < 719.0,
                "{}: {u:?}",
                v.name()
            );
        }
    }
    // A narrower lens leaves less room to turn.
    let mut narrow = params();
    narrow.plan_camera.as_mut().unwrap().focal_px = 1400.0;
    let tight = Plan::new(&narrow, &scene()).unwrap();
    let span = |t: &Vec<f64>| t.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    for (a, b) in tight.turns_deg.iter().zip(&plan.turns_deg) {
        assert!(span(a) < span(b), "{a:?} vs {b:?}");
    }
}

/// `turn_min_corners`: the auto plan turns until only that many inner
/// corners stay in view, wider than the whole-board plan at every waypoint,
/// and every such view keeps about that many corners in the true camera.
/// The partial views must be acceptable: the param needs
/// `partial_board_min_corners` at most itself.
#[test]
fn the_auto_turn_plan_can_turn_until_part_of_the_board_is_in_view() {
    let whole = Plan::new(&params(), &scene()).unwrap();
    let mut p = params();
    p.turn_min_corners = Some(36);
    p.partial_board_min_corners = Some(24);
    let partial = Plan::new(&p, &scene()).unwrap();
    let span = |t: &Vec<f64>, sign: f64| t.iter().fold(0.0f64, |m, x| m.max(sign * x));
    let mut wider = 0;
    for (a, b) in partial.turns_deg.iter().zip(&whole.turns_deg) {
        for sign in [-1.0, 1.0] {
            assert!(span(a, sign) >= span(b, sign), "{a:?} vs {b:?}");
            wider += usize::from(span(a, sign) > span(b, sign) + 2.0);
        }
    }
    assert!(
        wider >= 6,
        "{:?} vs {:?}",
        partial.turns_deg,
        whole.turns_deg
    );
    let spec = SessionSpec::paper_like();
    let board = rigcal_math::Board::new(9, 6, 0.03).unwrap();
    for v in &partial.views {
        let base = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(v.goal[0], v.goal[1], 0.0),
            nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), v.goal[2]),
        );
        let t =
            (base * spec.base_from_camera).inverse() * spec.rig.map_from_board(v.height_mm * 1e-3);
        let seen = board
            .object_points()
            .iter()
            .filter_map(|p| spec.camera.project(&(t * p).coords))
            .filter(|u| u.x > 0.0 && u.y > 0.0 && u.x < 1279.0 && u.y < 719.0)
            .count();
        assert!(seen >= 30, "{}: {seen} corners in view", v.name());
    }
    for (partial_min, ok) in [(None, false), (Some(40), false), (Some(36), true)] {
        p.partial_board_min_corners = partial_min;
        let r = p.validate();
        assert_eq!(r.is_ok(), ok, "{partial_min:?}: {r:?}");
        if let Err(e) = r {
            assert!(e.iter().any(|(k, _)| *k == "turn_min_corners"), "{e:?}");
        }
    }
}

#[test]
fn explicit_turns_and_serpentine_heights() {
    let mut p = params();
    p.turns_deg = TurnsConfig::Degrees(vec![-10.0, 10.0]);
    p.runs = 2;
    let plan = Plan::new(&p, &scene()).unwrap();
    assert_eq!(plan.views.len(), 2 * 5 * 3 * 2);
    // The lift never travels back empty between stations.
    for w in plan.views.windows(2) {
        if w[0].station != w[1].station {
            assert_eq!(w[0].height_mm, w[1].height_mm);
        }
    }
    assert_eq!(plan.views.last().unwrap().goal_number, 9);
}

#[test]
fn a_clean_run_accepts_every_view_and_finishes() {
    let mut w = World::new();
    let mut p = procedure(params());
    w.run(&mut p, 3_600);
    assert!(p.is_done());
    assert_eq!(p.accepted().len(), p.plan().views.len());
    assert_eq!(w.count(|r| matches!(r, Report::Rejected { .. })), 0);
    let stations: usize = p.plan().turns_deg.iter().map(Vec::len).sum();
    assert_eq!(
        w.commands
            .iter()
            .filter(|c| matches!(c, Action::Goal { .. }))
            .count(),
        stations
    );
    assert_eq!(
        w.commands
            .iter()
            .filter(|c| matches!(c, Action::Capture))
            .count(),
        p.plan().views.len()
    );
    assert_eq!(w.commands.last(), Some(&Action::Finish));
    assert!(p.coverage().fraction() > 0.0);
}

#[test]
fn a_blurred_frame_is_rejected_and_taken_again() {
    let mut w = World::new();
    w.blurred_captures = 1;
    let mut p = procedure(params());
    w.run(&mut p, 3_600);
    assert_eq!(p.accepted().len(), p.plan().views.len());
    assert_eq!(
        w.count(|r| matches!(r, Report::Rejected { reason, .. } if reason.contains("blurred"))),
        1
    );
    let i = w
        .commands
        .iter()
        .position(|c| *c == Action::RejectCapture)
        .unwrap();
    assert_eq!(
        w.commands[i + 1],
        Action::Capture,
        "{:?}",
        &w.commands[i..i + 2]
    );
}

#[test]
fn a_robot_that_creeps_during_the_capture_is_rejected_then_settles() {
    let mut w = World::new();
    w.creep_captures = 2;
    let mut p = procedure(params());
    w.run(&mut p, 3_600);
    assert_eq!(p.accepted().len(), p.plan().views.len());
    assert_eq!(
        w.count(|r| matches!(r, Report::Rejected { reason, .. } if reason.contains("moved"))),
        2
    );
}

#[test]
fn a_lift_that_comes_back_after_a_fault_is_retried() {
    let mut w = World::new();
    let mut p = procedure(params());
    while p.accepted().is_empty() {
        w.run(&mut p, 1);
    }
    // The next view moves the lift up: it faults for 3 s, then recovers.
    w.lift_fault_until = Some(w.t + 3_000 * MS);
    w.run(&mut p, 3_600);
    assert_eq!(p.accepted().len(), p.plan().views.len());
    let faults = w.count(|r| matches!(r, Report::Fault { what, then, .. } if what.contains("lift fault") && then.starts_with("retry")));
    assert!(faults >= 1);
    assert!(w.commands.contains(&Action::LiftStop));
}

#[test]
fn a_lift_fault_under_abort_keeps_what_was_accepted_and_finishes() {
    let mut w = World::new();
    let mut p = procedure(SequencerParams {
        on_fault: FaultPolicy::Abort,
        ..params()
    });
    // Fault the lift once the first two views are in.
    while p.accepted().len() < 2 {
        w.run(&mut p, 1);
    }
    w.lift_fault_until = Some(u64::MAX);
    w.run(&mut p, 600);
    assert!(p.is_done());
    assert!(p.accepted().len() >= 2 && p.accepted().len() < p.plan().views.len());
    let fault = w
        .reports
        .iter()
        .position(|r| matches!(r, Report::Fault { .. }))
        .unwrap();
    assert!(!w.reports[fault..]
        .iter()
        .any(|r| matches!(r, Report::Accepted { .. })));
    assert_eq!(w.count(|r| matches!(r, Report::Aborted { .. })), 1);
    assert_eq!(w.commands.last(), Some(&Action::Finish));
}

#[test]
fn a_goal_never_reached_skips_the_waypoint_within_the_timeouts() {
    let mut w = World::new();
    w.unreachable = true;
    let p0 = SequencerParams {
        goal_timeout_ms: 5_000,
        retries: 1,
        fault_retry_ms: 1_000,
        ..params()
    };
    let mut p = procedure(p0);
    let start = w.t;
    w.run(&mut p, 3_600);
    assert!(p.is_done());
    assert_eq!(p.accepted().len(), 0);
    assert_eq!(w.count(|r| matches!(r, Report::Skipped { .. })), 5);
    // Per waypoint: two attempts of 5 s plus a 1 s wait (and the steps).
    let took_s = (w.t - start) as f64 * 1e-9;
    assert!(took_s < 5.0 * (2.0 * 5.0 + 1.0) + 5.0, "{took_s} s");
}

#[test]
fn the_focal_target_is_reported_once_when_the_reference_camera_first_meets_it() {
    let mut p = procedure(params());
    let est = |camera, views, sd| {
        Input::Estimate(FocalEstimate {
            camera,
            views,
            fx_px: 900.0,
            fx_sd_px: sd,
        })
    };
    let met = |a: &[Action]| {
        a.iter()
            .filter(|a| matches!(a, Action::Report(Report::FocalTargetMet { .. })))
            .count()
    };
    // Above the target, another camera, nonsense: nothing met.
    assert_eq!(met(&p.step(MS, est("rgb", 5, 3.0))), 0);
    assert_eq!(met(&p.step(2 * MS, est("other", 6, 0.1))), 0);
    assert_eq!(met(&p.step(3 * MS, est("rgb", 6, f64::NAN))), 0);
    assert_eq!(p.focal().map(|f| f.views), Some(5));
    assert_eq!(p.progress().focal.map(|f| f.fx_sd_px), Some(3.0));
    // Met once, and not again when it stays met or drifts back.
    let a = p.step(4 * MS, est("rgb", 8, 0.9));
    assert_eq!(met(&a), 1);
    match &a[0] {
        Action::Report(Report::FocalTargetMet {
            focal,
            target_fx_sd_px,
            ..
        }) => {
            assert_eq!((focal.views, focal.fx_sd_px), (8, 0.9));
            assert_eq!(*target_fx_sd_px, 1.0);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(met(&p.step(5 * MS, est("rgb", 9, 0.8))), 0);
    assert_eq!(met(&p.step(6 * MS, est("rgb", 10, 1.2))), 0);
    assert_eq!(p.focal().map(|f| f.fx_sd_px), Some(1.2));
}

#[test]
fn the_finished_report_carries_the_last_focal_estimate() {
    let mut w = World::new();
    let mut p = procedure(params());
    p.step(
        w.t,
        Input::Estimate(FocalEstimate {
            camera: "rgb",
            views: 3,
            fx_px: 901.0,
            fx_sd_px: 4.0,
        }),
    );
    w.run(&mut p, 3_600);
    assert!(p.is_done());
    let focal = w.reports.iter().find_map(|r| match r {
        Report::Finished { focal, .. } => Some(*focal),
        _ => None,
    });
    assert_eq!(
        focal,
        Some(Some(Focal {
            views: 3,
            fx_px: 901.0,
            fx_sd_px: 4.0
        }))
    );
}

#[test]
fn a_partial_board_is_rejected_unless_the_procedure_keeps_partial_boards() {
    // Whole boards only: the partial capture is rejected and taken again.
    let mut w = World::new();
    w.partial_captures = 1;
    let mut p = procedure(params());
    w.run(&mut p, 3_600);
    assert!(p.is_done());
    assert_eq!(p.accepted().len(), p.plan().views.len());
    let rejected: Vec<&Report> = w
        .reports
        .iter()
        .filter(|r| matches!(r, Report::Rejected { .. }))
        .collect();
    assert_eq!(rejected.len(), 1, "{rejected:?}");
    assert!(
        format!("{rejected:?}").contains("20 of a partial board"),
        "{rejected:?}"
    );
    // Partial boards of at least 20 corners kept: no rejection.
    let mut w = World::new();
    w.partial_captures = 3;
    let mut p = procedure(SequencerParams {
        partial_board_min_corners: Some(20),
        ..params()
    });
    w.run(&mut p, 3_600);
    assert_eq!(p.accepted().len(), p.plan().views.len());
    assert_eq!(w.count(|r| matches!(r, Report::Rejected { .. })), 0);
    // ... but not of 21.
    let mut w = World::new();
    w.partial_captures = 1;
    let mut p = procedure(SequencerParams {
        partial_board_min_corners: Some(21),
        ..params()
    });
    w.run(&mut p, 3_600);
    assert_eq!(w.count(|r| matches!(r, Report::Rejected { .. })), 1);
}

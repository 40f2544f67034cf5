//! The simulated mobile base (`sim-robot`): see
//! `rigcal_pipeline::SimRobotParams` for what it models. The motion model
//! is [`Base`], a pure function of time and goals; the node around it
//! publishes on the run's clock.
//!
//! Contract:
//! * a go-to-waypoint command sets the goal; the base drives towards it at
//!   `speed_m_s` while turning at `turn_rate_deg_s` (an unreachable goal
//!   stops half a metre short);
//! * odometry is the true motion seen through an odom frame that jumps
//!   arbitrarily (sigma 0.5 m, 0.3 rad) whenever the base drives to a new
//!   place, and moves by `odom_xy_m` / `odom_yaw_deg` (1 sigma) per
//!   in-place turn: relative odometry is only good within a waypoint, as on
//!   a robot;
//! * localization carries an error drawn anew `settle_ms` after each stop
//!   (AMCL converging), constant until the next stop;
//! * `truth` carries the true pose (frame `Truth`) at every tick.

use std::time::Duration;

use rigcal_math::extrinsics::Planar;
use rigcal_math::synth::{self, compose_planar, SynthRng};
use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, SimRobotParams};
use rigcal_runtime::{Runtime, RuntimeError, Wake};

/// Why the node ended.
#[derive(Debug, thiserror::Error)]
pub enum SimRobotError {
    /// A port failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Started with another kind's params.
    #[error("the sim-robot was started with another kind's params")]
    WrongParams,
}

impl rigcal_runtime::NodeError for SimRobotError {}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The simulated base.
pub struct Base {
    p: SimRobotParams,
    rng: SynthRng,
    /// True pose in the map.
    pub truth: Planar,
    goal: Option<(u32, Planar)>,
    /// odom = odom_from_map ∘ truth.
    odom_from_map: Planar,
    loc_error: Planar,
    stopped_at: Option<u64>,
    settled: bool,
    creep_until: u64,
    creeps_left: Vec<(u32, u32)>,
    last_goal_position: Option<(f64, f64)>,
}

impl Base {
    /// A base at `params.start`.
    pub fn new(p: SimRobotParams) -> Self {
        let mut rng = synth::rng(p.seed);
        let g = |rng: &mut SynthRng, s: f64| s * synth::standard_normal(rng);
        let odom_from_map = Planar::new(g(&mut rng, 0.5), g(&mut rng, 0.5), g(&mut rng, 0.3));
        let truth = Planar::new(p.start[0], p.start[1], p.start[2].to_radians());
        let creeps_left = p.creep.iter().map(|c| (c.waypoint, c.captures)).collect();
        Self {
            p,
            rng,
            truth,
            goal: None,
            odom_from_map,
            loc_error: Planar::new(0.0, 0.0, 0.0),
            stopped_at: Some(0),
            settled: false,
            creep_until: 0,
            creeps_left,
            last_goal_position: None,
        }
    }

    fn gauss(&mut self, s: f64) -> f64 {
        if s > 0.0 {
            s * synth::standard_normal(&mut self.rng)
        } else {
            0.0
        }
    }

    /// A go-to-waypoint goal.
    pub fn goal(&mut self, waypoint: u32, x: f64, y: f64, yaw: f64) {
        let mut target = Planar::new(x, y, yaw);
        if self.p.unreachable_waypoints.contains(&waypoint) {
            // Half a metre short, along the line from where it stands.
            let (dx, dy) = (x - self.truth.x, y - self.truth.y);
            let d = dx.hypot(dy).max(1e-9);
            target = Planar::new(x - 0.5 * dx / d, y - 0.5 * dy / d, yaw);
        }
        let new_place = self
            .last_goal_position
            .is_none_or(|(gx, gy)| (gx - x).hypot(gy - y) > 0.05);
        if new_place {
            // Driving somewhere else: the odom frame drifts arbitrarily.
            let d = Planar::new(self.gauss(0.5), self.gauss(0.5), self.gauss(0.3));
            self.odom_from_map = compose_planar(&d, &self.odom_from_map);
        } else {
            // An in-place turn: odometry errs a little.
            let (xy, yaw) = (self.p.odom_xy_m, self.p.odom_yaw_deg.to_radians());
            let e = Planar::new(self.gauss(xy), self.gauss(xy), self.gauss(yaw));
            // Applied in the base frame at the turn: odom = odom_from_map ∘ truth ∘ e,
            // folded into the frame so odometry stays continuous enough.
            let t = self.truth;
            let inv_t = Planar::new(
                -(t.yaw.cos() * t.x + t.yaw.sin() * t.y),
                t.yaw.sin() * t.x - t.yaw.cos() * t.y,
                -t.yaw,
            );
            self.odom_from_map = compose_planar(
                &compose_planar(&compose_planar(&self.odom_from_map, &t), &e),
                &inv_t,
            );
        }
        self.last_goal_position = Some((x, y));
        self.goal = Some((waypoint, target));
        self.stopped_at = None;
        self.settled = false;
    }

    /// A capture request at the goal `waypoint`: maybe creep.
    pub fn capture(&mut self, now: u64) {
        let Some((w, _)) = self.goal else { return };
        if let Some(c) = self
            .creeps_left
            .iter_mut()
            .find(|(cw, n)| *cw == w && *n > 0)
        {
            c.1 -= 1;
            let duration = self
                .p
                .creep
                .iter()
                .find(|c| c.waypoint == w)
                .map_or(0, |c| c.duration_ms);
            self.creep_until = now + duration * 1_000_000;
        }
    }

    /// Advances the motion by `dt` seconds to run time `now`.
    pub fn advance(&mut self, now: u64, dt: f64) {
        if now < self.creep_until {
            let v = self
                .p
                .creep
                .iter()
                .find(|c| Some(c.waypoint) == self.goal.map(|g| g.0))
                .map_or(0.0, |c| c.speed_mm_s)
                * 1e-3;
            self.truth.x += v * dt * self.truth.yaw.cos();
            self.truth.y += v * dt * self.truth.yaw.sin();
            return;
        }
        let Some((_, g)) = self.goal else { return };
        let (dx, dy) = (g.x - self.truth.x, g.y - self.truth.y);
        let d = dx.hypot(dy);
        let dyaw = wrap(g.yaw - self.truth.yaw);
        // A reached goal is done, as for a navigation stack: a base that
        // crept off it stays where it crept to.
        if self.stopped_at.is_some() || (d < 1e-6 && dyaw.abs() < 1e-9) {
            if self.stopped_at.is_none() {
                self.stopped_at = Some(now);
            }
            if !self.settled && now >= self.stopped_at.unwrap_or(0) + self.p.settle_ms * 1_000_000 {
                let (xy, yaw) = (self.p.loc_xy_m, self.p.loc_yaw_deg.to_radians());
                self.loc_error = Planar::new(self.gauss(xy), self.gauss(xy), self.gauss(yaw));
                self.settled = true;
            }
            return;
        }
        let step = (self.p.speed_m_s * dt).min(d);
        if d > 0.0 {
            self.truth.x += dx / d * step;
            self.truth.y += dy / d * step;
        }
        let turn = (self.p.turn_rate_deg_s.to_radians() * dt).min(dyaw.abs());
        self.truth.yaw = wrap(self.truth.yaw + turn.copysign(dyaw));
        if (g.x - self.truth.x).hypot(g.y - self.truth.y) < 1e-6 {
            self.truth.x = g.x;
            self.truth.y = g.y;
        }
        if wrap(g.yaw - self.truth.yaw).abs() < 1e-9 {
            self.truth.yaw = g.yaw;
        }
    }

    /// The odometry pose.
    pub fn odom(&self) -> Planar {
        compose_planar(&self.odom_from_map, &self.truth)
    }

    /// The localization estimate, once it has settled after the last stop.
    pub fn localization(&self) -> Planar {
        Planar::new(
            self.truth.x + self.loc_error.x,
            self.truth.y + self.loc_error.y,
            self.truth.yaw + self.loc_error.yaw,
        )
    }
}

/// Runs the base until stopped.
pub fn run(rt: Runtime) -> Result<(), SimRobotError> {
    let NodeParams::SimRobot(p) = rt.config().params.clone() else {
        return Err(SimRobotError::WrongParams);
    };
    let commands = rt.input::<Command>("commands")?;
    let poses = rt.output::<Pose>("poses")?;
    let truth = rt.output::<Pose>("truth")?;
    let mut base = Base::new(p.clone());
    rt.report_ready();
    // Its first poses reach every consumer alike (sequencer, solver, a
    // recorder).
    for o in [&poses, &truth] {
        if !o.await_consumers(Duration::from_secs(10)) {
            eprintln!(
                "sim-robot: not every consumer of `{}` connected within 10 s",
                o.port().port
            );
        }
    }
    let (mut n_map, mut n_odom, mut n_truth) = (0u64, 0u64, 0u64);
    let (mut next_map, mut next_odom) = (0u64, 0u64);
    let mut last = rt.now_ns();
    let (loc_xy, loc_yaw) = (p.loc_xy_m, p.loc_yaw_deg.to_radians());
    let (odom_xy, odom_yaw) = (p.odom_xy_m, p.odom_yaw_deg.to_radians());
    loop {
        if rt.wait(&[commands.listener()], Duration::from_millis(5))? == Wake::Stop {
            return Ok(());
        }
        let now = rt.now_ns();
        while let Some(c) = commands.receive()? {
            match c.kind() {
                Ok(CommandKind::GoToWaypoint)
                    if c.x.is_finite() && c.y.is_finite() && c.yaw.is_finite() =>
                {
                    base.goal(c.waypoint, c.x, c.y, c.yaw)
                }
                Ok(CommandKind::GoToWaypoint) => eprintln!("goal {} is not finite: ignored", c.seq),
                Ok(CommandKind::CaptureNow) => base.capture(now),
                _ => {}
            }
        }
        base.advance(now, now.saturating_sub(last) as f64 * 1e-9);
        last = now;
        n_truth += 1;
        truth.send(rigcal_sim::pose_message(
            PoseFrame::Truth,
            n_truth,
            now,
            &base.truth,
            0.0,
            0.0,
        ))?;
        if now >= next_odom {
            n_odom += 1;
            poses.send(rigcal_sim::pose_message(
                PoseFrame::Odom,
                n_odom,
                now,
                &base.odom(),
                odom_xy,
                odom_yaw,
            ))?;
            next_odom = now + (1e9 / p.odom_rate_hz) as u64;
        }
        if now >= next_map && (base.settled || base.goal.is_none()) {
            n_map += 1;
            poses.send(rigcal_sim::pose_message(
                PoseFrame::Map,
                n_map,
                now,
                &base.localization(),
                loc_xy,
                loc_yaw,
            ))?;
            next_map = now + (1e9 / p.map_rate_hz) as u64;
        }
    }
}

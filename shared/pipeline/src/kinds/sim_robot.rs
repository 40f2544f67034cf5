//! `sim-robot`: a simulated mobile base for `mode = "sim"`. It drives to
//! each go-to-waypoint goal with a travel time, publishes localization
//! (`map`, with a new error each time it comes to rest, as AMCL does) and
//! wheel odometry (`odom`, smooth, drifting) poses on the run's clock, and
//! its true pose (`truth`) for the simulated camera. Faults for tests: goals
//! it never reaches, and creeping during a capture.

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::{Mode, PortType};

/// A creep of the base while a capture is taken (a robot that was not
/// braked, a slope).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreepFault {
    /// Creep at the first `captures` capture requests at this waypoint
    /// number (the go-to-waypoint command's `waypoint`).
    pub waypoint: u32,
    /// How many captures at that waypoint creep.
    #[serde(default = "one")]
    pub captures: u32,
    /// Creep speed along the base's heading, mm/s.
    pub speed_mm_s: f64,
    /// How long each creep lasts, ms.
    pub duration_ms: u64,
}

fn one() -> u32 {
    1
}

/// The `params` of a sim-robot node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimRobotParams {
    /// Where the base starts in the map: x, y (m), yaw (deg).
    pub start: [f64; 3],
    /// Driving speed, m/s.
    pub speed_m_s: f64,
    /// Turning rate, deg/s.
    pub turn_rate_deg_s: f64,
    /// Localization error (1 sigma) drawn each time the base comes to rest:
    /// position, metres.
    pub loc_xy_m: f64,
    /// ... heading, degrees.
    pub loc_yaw_deg: f64,
    /// Odometry error per in-place move (1 sigma): position, metres.
    pub odom_xy_m: f64,
    /// ... heading, degrees.
    pub odom_yaw_deg: f64,
    /// Odometry poses per second of run time.
    pub odom_rate_hz: f64,
    /// Localization poses per second of run time.
    pub map_rate_hz: f64,
    /// Time after stopping before localization settles, ms.
    pub settle_ms: u64,
    /// Seed of the noise.
    pub seed: u64,
    /// Goal waypoints (the command's `waypoint`) it never reaches: it
    /// stops half a metre short.
    pub unreachable_waypoints: Vec<u32>,
    /// Creeping during captures.
    pub creep: Vec<CreepFault>,
}

impl Default for SimRobotParams {
    fn default() -> Self {
        Self {
            start: [0.0, 0.0, 0.0],
            speed_m_s: 0.4,
            turn_rate_deg_s: 45.0,
            loc_xy_m: 0.01,
            loc_yaw_deg: 0.5,
            odom_xy_m: 0.001,
            odom_yaw_deg: 0.05,
            odom_rate_hz: 10.0,
            map_rate_hz: 2.0,
            settle_ms: 500,
            seed: 1,
            unreachable_waypoints: Vec::new(),
            creep: Vec::new(),
        }
    }
}

impl Kind for SimRobotParams {
    const MODES: &'static [Mode] = &[Mode::Sim];
    const OUTPUTS: &'static [PortType] = &[PortType::Pose];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        match port {
            "commands" => Ok(&[PortType::Command]),
            _ => Err("accepts only a `commands` input (Command)"),
        }
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let p = |k: &str| format!("{}.params.{k}", node.id);
        for (k, v) in [
            ("speed_m_s", self.speed_m_s),
            ("turn_rate_deg_s", self.turn_rate_deg_s),
            ("odom_rate_hz", self.odom_rate_hz),
            ("map_rate_hz", self.map_rate_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                findings.bad_param(p(k), node.line, format!("must be positive, got {v}"));
            }
        }
        for (k, v) in [
            ("loc_xy_m", self.loc_xy_m),
            ("loc_yaw_deg", self.loc_yaw_deg),
            ("odom_xy_m", self.odom_xy_m),
            ("odom_yaw_deg", self.odom_yaw_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                findings.bad_param(p(k), node.line, format!("must be >= 0, got {v}"));
            }
        }
        if !self.start.iter().all(|v| v.is_finite()) {
            findings.bad_param(p("start"), node.line, "must be finite");
        }
        for c in &self.creep {
            if !(c.speed_mm_s.is_finite() && c.speed_mm_s >= 0.0) {
                findings.bad_param(p("creep"), node.line, "speed_mm_s must be >= 0");
            }
        }
        if !node.inputs.iter().any(|i| i.port == "commands") {
            findings.missing_port(node, "`commands` input", PortType::Command);
        }
        for port in ["poses", "truth"] {
            if !node.outputs.iter().any(|o| o.name == port) {
                findings.missing_port(
                    node,
                    if port == "poses" {
                        "`poses` output (map and odom)"
                    } else {
                        "`truth` output (for the sim camera)"
                    },
                    PortType::Pose,
                );
            }
        }
    }
}

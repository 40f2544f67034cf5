//! `sequencer`: drives the on-robot procedure (waypoints x in-place turns x
//! lift heights, repeated for some runs): sends navigation goals, lift
//! moves and capture requests as `Command`s, listens to the robot's poses,
//! the lift's state and the detector's corners, and accepts or rejects each
//! view. An optional `solver` input (the solver's `progress` output) brings
//! the running focal-length uncertainty, reported against
//! `target_fx_sd_px`. It finishes on its own when the procedure is done (or
//! aborted). The state machine is `rigcal-procedure`; this is its configuration.

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, Lifecycle, NodeView};
use crate::model::{Mode, PortType};
use crate::scene::PoseConfig;

/// A waypoint in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointConfig {
    /// x in the map, metres.
    pub x: f64,
    /// y in the map, metres.
    pub y: f64,
    /// Heading at the waypoint, degrees; default: facing the board.
    #[serde(default)]
    pub yaw_deg: Option<f64>,
}

/// The in-place turns at every waypoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TurnsConfig {
    /// `"auto"` (largest turns that keep the board and a one-square quiet
    /// zone in view, from `plan_camera` and `plan_mount`) or `"none"`.
    Named(String),
    /// Explicit yaw offsets, degrees (0 is always visited first).
    Degrees(Vec<f64>),
}

impl Default for TurnsConfig {
    fn default() -> Self {
        Self::Named("auto".into())
    }
}

/// What the turn plan assumes of the reference camera: a pinhole good to a
/// few percent (a datasheet's field of view is enough).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanCamera {
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// Focal length, pixels (fx = fy assumed).
    pub focal_px: f64,
    /// Keep the board this far from the image border, pixels.
    #[serde(default = "default_margin_px")]
    pub margin_px: f64,
}

fn default_margin_px() -> f64 {
    20.0
}

/// What the sequencer does when the lift faults or a goal is not reached
/// after its retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FaultPolicy {
    /// Wait `fault_retry_ms`, then try again (up to `retries` times), then
    /// skip the waypoint.
    #[default]
    Retry,
    /// Skip the rest of the waypoint at once.
    SkipWaypoint,
    /// Stop the procedure; the views accepted so far are solved.
    Abort,
}

/// The `params` of a sequencer node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SequencerParams {
    /// Waypoints in the map frame, visited in order every run.
    pub waypoints: Vec<WaypointConfig>,
    /// Lift heights visited at every heading, millimetres.
    pub heights_mm: Vec<f64>,
    /// Repetitions of the whole procedure.
    pub runs: u32,
    /// In-place yaw offsets at every waypoint.
    pub turns_deg: TurnsConfig,
    /// Largest turn the automatic plan considers, degrees.
    pub max_turn_deg: f64,
    /// Turns smaller than this are not worth a station, degrees.
    pub min_turn_deg: f64,
    /// The reference camera as the turn plan sees it (required for
    /// `turns_deg = "auto"`).
    pub plan_camera: Option<PlanCamera>,
    /// The nominal base-from-camera mount the plan assumes (required for
    /// `turns_deg = "auto"`): CAD or a tape measure is enough.
    pub plan_mount: Option<PoseConfig>,
    /// The camera whose detection decides a view (default: the first of
    /// `[[cameras]]`).
    pub reference: Option<String>,
    /// A goal counts as reached within this distance of it, metres.
    pub goal_tolerance_m: f64,
    /// ... and this heading error, degrees.
    pub goal_tolerance_deg: f64,
    /// The robot is still when odometry moved less than this over
    /// `stable_ms`, metres.
    pub stable_m: f64,
    /// ... and turned less than this, degrees.
    pub stable_deg: f64,
    /// How long the robot must be still before a capture, ms (run time).
    pub stable_ms: u64,
    /// How long a goal may take, ms.
    pub goal_timeout_ms: u64,
    /// How long a lift move may take, ms.
    pub lift_timeout_ms: u64,
    /// The lift is at the target within this, millimetres.
    pub lift_tolerance_mm: f64,
    /// How long a capture may take until every camera's corners are in, ms.
    pub capture_timeout_ms: u64,
    /// A view is rejected when the reference frame's edge width (the
    /// detector's sharpness, px; lower is sharper) is above this.
    pub max_edge_width_px: f64,
    /// A view is rejected when odometry moved more than this during the
    /// capture, metres.
    pub max_drift_m: f64,
    /// ... or turned more than this, degrees.
    pub max_drift_deg: f64,
    /// Attempts after the first, per goal, lift move or view.
    pub retries: u32,
    /// What a lift fault or an unreachable goal leads to.
    pub on_fault: FaultPolicy,
    /// How long to wait after a fault before retrying, ms.
    pub fault_retry_ms: u64,
    /// The spread of board tilts (max - min, degrees) the procedure should
    /// reach; reported, with a warning when missed.
    pub target_tilt_span_deg: f64,
    /// The standard deviation of the reference camera's focal length (fx,
    /// pixels) the procedure should reach, as the solver's running
    /// calibration reports it on the sequencer's `solver` input; reported
    /// (when it is first met, in progress and at the end), with a warning
    /// when missed.
    pub target_fx_sd_px: f64,
    /// Also accept a view whose reference camera saw only part of the
    /// board, with at least this many corners (labelled, or an unlabelled
    /// grid the session solve labels from the pose prior); none: whole
    /// boards only.
    pub partial_board_min_corners: Option<u32>,
    /// With `turns_deg = "auto"`: turn as far as keeps at least this many of
    /// the board's inner corners inside the image (less `margin_px`) at
    /// every lift height, instead of the whole board. Wider turns see the
    /// board more obliquely and swing the camera further, which pins the
    /// focal length and (with odometry) the camera's lever arm better; the
    /// partial views need `partial_board_min_corners` (at most this) to be
    /// accepted. None: the whole board stays in view.
    pub turn_min_corners: Option<u32>,
}

impl Default for SequencerParams {
    fn default() -> Self {
        Self {
            waypoints: Vec::new(),
            heights_mm: vec![0.0, 200.0],
            runs: 1,
            turns_deg: TurnsConfig::default(),
            max_turn_deg: 35.0,
            min_turn_deg: 3.0,
            plan_camera: None,
            plan_mount: None,
            reference: None,
            goal_tolerance_m: 0.10,
            goal_tolerance_deg: 5.0,
            stable_m: 0.002,
            stable_deg: 0.1,
            stable_ms: 1_000,
            goal_timeout_ms: 60_000,
            lift_timeout_ms: 30_000,
            lift_tolerance_mm: 2.0,
            capture_timeout_ms: 5_000,
            max_edge_width_px: 4.0,
            max_drift_m: 0.002,
            max_drift_deg: 0.1,
            retries: 2,
            on_fault: FaultPolicy::Retry,
            fault_retry_ms: 5_000,
            target_tilt_span_deg: 20.0,
            target_fx_sd_px: 1.0,
            partial_board_min_corners: None,
            turn_min_corners: None,
        }
    }
}

impl SequencerParams {
    /// Rejects params no procedure can run; each message names the key.
    pub fn validate(&self) -> Result<(), Vec<(&'static str, String)>> {
        let mut e = Vec::new();
        if self.waypoints.is_empty() {
            e.push(("waypoints", "list at least one waypoint".to_string()));
        }
        for (i, w) in self.waypoints.iter().enumerate() {
            if !(w.x.is_finite() && w.y.is_finite() && w.yaw_deg.is_none_or(f64::is_finite)) {
                e.push(("waypoints", format!("waypoint {i} is not finite")));
            }
        }
        if self.heights_mm.is_empty() || !self.heights_mm.iter().all(|h| h.is_finite()) {
            e.push(("heights_mm", "list at least one finite height".to_string()));
        }
        if self.runs == 0 {
            e.push(("runs", "at least 1".to_string()));
        }
        match &self.turns_deg {
            TurnsConfig::Named(n) if n == "auto" => {
                if self.plan_camera.is_none() || self.plan_mount.is_none() {
                    e.push((
                        "turns_deg",
                        "\"auto\" needs plan_camera and plan_mount (or give the turns in degrees, or \"none\")"
                            .to_string(),
                    ));
                }
            }
            TurnsConfig::Named(n) if n == "none" => {}
            TurnsConfig::Named(n) => e.push((
                "turns_deg",
                format!("\"{n}\": use \"auto\", \"none\" or a list of degrees"),
            )),
            TurnsConfig::Degrees(d) => {
                if !d.iter().all(|t| t.is_finite() && t.abs() < 180.0) {
                    e.push(("turns_deg", "turns must be finite, within ±180".to_string()));
                }
            }
        }
        if self.partial_board_min_corners.is_some_and(|n| n < 4) {
            e.push((
                "partial_board_min_corners",
                "at least 4 (a board pose needs 4 corners)".to_string(),
            ));
        }
        if let Some(n) = self.turn_min_corners {
            match self.partial_board_min_corners {
                _ if n < 4 => e.push((
                    "turn_min_corners",
                    "at least 4 (a board pose needs 4 corners)".to_string(),
                )),
                Some(p) if p <= n => {}
                Some(p) => e.push((
                    "turn_min_corners",
                    format!("{n} is below partial_board_min_corners ({p}): the widest turns' views would be rejected"),
                )),
                None => e.push((
                    "turn_min_corners",
                    "needs partial_board_min_corners (at most this), or the partial views of the widest turns are rejected".to_string(),
                )),
            }
        }
        if let Some(c) = &self.plan_camera {
            if c.image_size[0] == 0
                || c.image_size[1] == 0
                || !(c.focal_px.is_finite() && c.focal_px > 0.0)
                || !(c.margin_px.is_finite() && c.margin_px >= 0.0)
            {
                e.push((
                    "plan_camera",
                    "needs a non-zero image_size, a positive focal_px and margin_px >= 0"
                        .to_string(),
                ));
            }
        }
        let positive = [
            ("goal_tolerance_m", self.goal_tolerance_m),
            ("goal_tolerance_deg", self.goal_tolerance_deg),
            ("stable_m", self.stable_m),
            ("stable_deg", self.stable_deg),
            ("lift_tolerance_mm", self.lift_tolerance_mm),
            ("max_edge_width_px", self.max_edge_width_px),
            ("max_drift_m", self.max_drift_m),
            ("max_drift_deg", self.max_drift_deg),
            ("max_turn_deg", self.max_turn_deg),
            ("target_fx_sd_px", self.target_fx_sd_px),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                e.push((k, format!("must be positive and finite, got {v}")));
            }
        }
        for (k, v) in [
            ("goal_timeout_ms", self.goal_timeout_ms),
            ("lift_timeout_ms", self.lift_timeout_ms),
            ("capture_timeout_ms", self.capture_timeout_ms),
        ] {
            if v == 0 {
                e.push((k, "must be at least 1 ms".to_string()));
            }
        }
        if e.is_empty() {
            Ok(())
        } else {
            Err(e)
        }
    }
}

impl Kind for SequencerParams {
    const MODES: &'static [Mode] = &[Mode::Live, Mode::Sim];
    const LIFECYCLE: Lifecycle = Lifecycle::FinishesOnItsOwn;
    const OUTPUTS: &'static [PortType] = &[PortType::Command];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        match port {
            "poses" => Ok(&[PortType::Pose]),
            "lift" => Ok(&[PortType::LiftState]),
            "corners" => Ok(&[PortType::Corners]),
            "solver" => Ok(&[PortType::CalibrationResult]),
            _ => Err("accepts `poses` (Pose), `lift` (LiftState), `corners` (Corners) and `solver` (CalibrationResult: the solver's `progress` output) inputs"),
        }
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        if let Err(errors) = self.validate() {
            for (key, message) in errors {
                findings.bad_param(format!("{}.params.{key}", node.id), node.line, message);
            }
        }
        for (port, ty) in [
            ("`poses` input", PortType::Pose),
            ("`lift` input", PortType::LiftState),
            ("`corners` input", PortType::Corners),
        ] {
            let port_name = port.split('`').nth(1).unwrap_or(port);
            if !node.inputs.iter().any(|i| i.port == port_name) {
                findings.missing_port(node, port, ty);
            }
        }
        if !node.has_output(PortType::Command) {
            findings.missing_port(node, "output (commands)", PortType::Command);
        }
        if !node.has_scene {
            findings.bad_param(
                format!("{}.params", node.id),
                node.line,
                "the sequencer needs the pipeline's [scene] (the rig it drives to)",
            );
        }
        if let Some(r) = &self.reference {
            if !node.cameras.contains(r) {
                findings.unknown_camera(
                    node,
                    format!("{}.params.reference", node.id),
                    node.line,
                    r,
                );
            }
        }
    }
}

//! The `[scene]` section: where a robot calibration session happened (the
//! rig's pose in the map, its lift axis, the board on it), the nominal mount
//! the paper's method assumes, and the measurement noise.
//!
//! Contract: [`SceneConfig`] is parsed strictly (unknown keys are errors)
//! and [`SceneConfig::validate`] rejects what no solve could use (a zero lift
//! axis, an inverted height range, negative noise, an invalid board), so a
//! pipeline that `rigcal check` accepts has a scene `rigcal_session::Scene`
//! can be built from.
//!
//! Key design decision: these are plain config types without geometry
//! (no nalgebra): the pipeline crate is linked by every node and by `rigcal
//! check`, which must not link solver code. `rigcal-session` turns them into
//! its `Scene` of isometries.

use serde::{Deserialize, Serialize};

use crate::model::BoardSpec;

/// A pose in a config file: translation (m) and rotation
/// `R = Rz(yaw) Ry(pitch) Rx(roll)` (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Translation, metres.
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw in degrees (`R = Rz(yaw) Ry(pitch) Rx(roll)`).
    #[serde(default)]
    pub rpy_deg: [f64; 3],
}

impl PoseConfig {
    fn is_finite(&self) -> bool {
        self.xyz_m
            .iter()
            .chain(&self.rpy_deg)
            .all(|v| v.is_finite())
    }
}

/// The lift rig: where it stands and how the board moves on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// The rig's base in the map frame.
    pub map_from_rig: PoseConfig,
    /// Direction the lift moves the board, in the rig frame (normalized by
    /// the solve; must not be zero).
    pub lift_axis: [f64; 3],
    /// The board's pose in the rig frame at lift height 0.
    pub rig_from_board_at_zero: PoseConfig,
    /// Lowest and highest lift height, metres.
    pub height_range_m: [f64; 2],
}

/// Measurement noise (1 sigma) as configured; keys left out keep their
/// defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Corner detection noise, pixels.
    pub corner_px: f64,
    /// Localization (map pose) position noise, metres.
    pub loc_xy_m: f64,
    /// Localization heading noise, degrees.
    pub loc_yaw_deg: f64,
    /// Wheel-odometry position noise between nearby poses, metres.
    pub odom_xy_m: f64,
    /// Wheel-odometry heading noise, degrees.
    pub odom_yaw_deg: f64,
    /// Lift height noise, metres.
    pub lift_m: f64,
}

impl Default for NoiseConfig {
    /// The defaults of the solve's noise model (`rigcal_math::extrinsics::
    /// NoiseModel::default()`; a test in `rigcal-session` keeps them equal).
    fn default() -> Self {
        Self {
            corner_px: 0.3,
            loc_xy_m: 0.01,
            loc_yaw_deg: 0.5,
            odom_xy_m: 0.001,
            odom_yaw_deg: 0.05,
            lift_m: 0.0001,
        }
    }
}

/// The `[scene]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// The lift rig.
    pub rig: RigConfig,
    /// The mount rotation the paper's method assumes (its eq. 19), as a pose
    /// whose translation is ignored.
    #[serde(default)]
    pub nominal_mount: Option<PoseConfig>,
    /// Measurement noise.
    #[serde(default)]
    pub noise: NoiseConfig,
    /// The board on the rig (default: the paper's 9x6, 30 mm). In a
    /// pipeline it must agree with `[board]`.
    #[serde(default)]
    pub board: Option<BoardSpec>,
}

impl SceneConfig {
    /// The board on the rig: `board`, or the paper's 9x6 with 30 mm squares.
    pub fn board_or_default(&self) -> BoardSpec {
        self.board.unwrap_or(BoardSpec {
            cols: 9,
            rows: 6,
            square_m: 0.03,
        })
    }

    /// Rejects a scene no solve can use; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let r = &self.rig;
        let norm = r.lift_axis.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !norm.is_finite() {
            return Err(format!(
                "rig.lift_axis must be finite, got {:?}",
                r.lift_axis
            ));
        }
        if norm <= 1e-9 {
            return Err("rig.lift_axis must not be zero".into());
        }
        for (name, pose) in [
            ("rig.map_from_rig", &r.map_from_rig),
            ("rig.rig_from_board_at_zero", &r.rig_from_board_at_zero),
        ] {
            if !pose.is_finite() {
                return Err(format!("{name} must be finite, got {pose:?}"));
            }
        }
        if let Some(m) = &self.nominal_mount {
            if !m.is_finite() {
                return Err(format!("nominal_mount must be finite, got {m:?}"));
            }
        }
        let [lo, hi] = r.height_range_m;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(format!("rig.height_range_m [{lo}, {hi}] is not a range"));
        }
        let n = &self.noise;
        for (name, v) in [
            ("noise.corner_px", n.corner_px),
            ("noise.loc_xy_m", n.loc_xy_m),
            ("noise.loc_yaw_deg", n.loc_yaw_deg),
            ("noise.odom_xy_m", n.odom_xy_m),
            ("noise.odom_yaw_deg", n.odom_yaw_deg),
            ("noise.lift_m", n.lift_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be a non-negative number, got {v}"));
            }
        }
        if let Some(b) = &self.board {
            b.validate().map_err(|e| format!("board: {e}"))?;
        }
        Ok(())
    }
}

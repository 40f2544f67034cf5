//! The scene a session happened in: [`Scene`], built from the `[scene]`
//! table of a pipeline.toml ([`SceneConfig`], parsed strictly in
//! `rigcal-pipeline`) and checked once, into the rig geometry, nominal mount,
//! noise model and board the solve takes.
//!
//! Key design decision: the config types live in `rigcal-pipeline` (so
//! `rigcal check` and every non-solver node link no solver code); this
//! module only turns them into the math crate's types, and back
//! ([`Scene::to_toml`], [`pose_config`]) for the recordings the simulator
//! writes.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rigcal_math::extrinsics::{NoiseModel, Rig};
use rigcal_math::Board;
use serde::Deserialize;

pub use rigcal_pipeline::scene::{NoiseConfig, PoseConfig, RigConfig, SceneConfig};

/// The isometry of a configured pose (`R = Rz(yaw) Ry(pitch) Rx(roll)`).
pub fn pose_isometry(p: &PoseConfig) -> Isometry3<f64> {
    let [r, pitch, y] = p.rpy_deg;
    Isometry3::from_parts(
        Translation3::new(p.xyz_m[0], p.xyz_m[1], p.xyz_m[2]),
        UnitQuaternion::from_euler_angles(r.to_radians(), pitch.to_radians(), y.to_radians()),
    )
}

/// The configured form of an isometry (inverse of [`pose_isometry`]).
pub fn pose_config(t: &Isometry3<f64>) -> PoseConfig {
    let (r, p, y) = t.rotation.euler_angles();
    let v = t.translation.vector;
    PoseConfig {
        xyz_m: [v.x, v.y, v.z],
        rpy_deg: [r.to_degrees(), p.to_degrees(), y.to_degrees()],
    }
}

/// A validated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The rig's pose in the map, its lift axis and the board at height 0.
    pub rig: Rig,
    /// The mount rotation the paper's method assumes (`[scene]
    /// nominal_mount`); `None`: that method is skipped.
    pub nominal_rotation: Option<UnitQuaternion<f64>>,
    /// Measurement noise (corners, localization, odometry, lift).
    pub noise: NoiseModel,
    /// The board of the scene (`[scene] board`, else the default board).
    pub board: Board,
}

/// Why a scene is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// The TOML does not parse into a `[scene]` table.
    #[error("[scene]: {0}")]
    Parse(String),
    /// The table parses but its values cannot be (e.g. an empty height range).
    #[error("[scene]: {0}")]
    Invalid(String),
}

/// A document holding a `[scene]` table; other tables (the rest of a
/// pipeline.toml) are left to their own parser.
#[derive(Deserialize)]
struct SceneDocument {
    scene: SceneConfig,
}

impl Scene {
    /// Parse the `[scene]` table of a TOML document (a scene file or a whole
    /// pipeline.toml; the scene itself is parsed strictly).
    pub fn from_toml(text: &str) -> Result<Self, SceneError> {
        let doc: SceneDocument =
            toml::from_str(text).map_err(|e| SceneError::Parse(e.to_string()))?;
        Self::from_config(&doc.scene)
    }

    /// Builds the scene of a `[scene]` config, checked with
    /// [`SceneConfig::validate`].
    pub fn from_config(c: &SceneConfig) -> Result<Self, SceneError> {
        c.validate().map_err(SceneError::Invalid)?;
        let lift_axis = Unit::new_normalize(Vector3::from(c.rig.lift_axis));
        let [lo, hi] = c.rig.height_range_m;
        let n = &c.noise;
        let b = c.board_or_default();
        let board = Board::new(b.cols as usize, b.rows as usize, b.square_m)
            .map_err(|e| SceneError::Invalid(format!("board: {e}")))?;
        Ok(Self {
            rig: Rig {
                map_from_rig: pose_isometry(&c.rig.map_from_rig),
                lift_axis,
                rig_from_board_at_zero: pose_isometry(&c.rig.rig_from_board_at_zero),
                height_range_m: (lo, hi),
            },
            nominal_rotation: c.nominal_mount.map(|p| pose_isometry(&p).rotation),
            noise: NoiseModel {
                corner_px: n.corner_px,
                loc_xy_m: n.loc_xy_m,
                loc_yaw_rad: n.loc_yaw_deg.to_radians(),
                odom_xy_m: n.odom_xy_m,
                odom_yaw_rad: n.odom_yaw_deg.to_radians(),
                lift_m: n.lift_m,
            },
            board,
        })
    }

    /// The scene as the TOML `[scene]` section (what [`Scene::from_toml`] reads).
    pub fn to_toml(&self) -> String {
        let pose = |name: &str, t: &Isometry3<f64>| {
            let p = pose_config(t);
            format!(
                "{name} = {{ xyz_m = {:?}, rpy_deg = {:?} }}\n",
                p.xyz_m, p.rpy_deg
            )
        };
        let mut s = String::from("[scene]\n");
        if let Some(r) = self.nominal_rotation {
            s += &pose(
                "nominal_mount",
                &Isometry3::from_parts(Translation3::identity(), r),
            );
        }
        s += &format!(
            "board = {{ cols = {}, rows = {}, square_m = {} }}\n",
            self.board.cols(),
            self.board.rows(),
            self.board.square_m()
        );
        s += "\n[scene.rig]\n";
        s += &pose("map_from_rig", &self.rig.map_from_rig);
        let a = self.rig.lift_axis;
        s += &format!("lift_axis = [{:?}, {:?}, {:?}]\n", a.x, a.y, a.z);
        s += &pose("rig_from_board_at_zero", &self.rig.rig_from_board_at_zero);
        s += &format!(
            "height_range_m = [{:?}, {:?}]\n",
            self.rig.height_range_m.0, self.rig.height_range_m.1
        );
        let n = &self.noise;
        s += &format!(
            "\n[scene.noise]\ncorner_px = {:?}\nloc_xy_m = {:?}\nloc_yaw_deg = {:?}\nodom_xy_m = {:?}\nodom_yaw_deg = {:?}\nlift_m = {:?}\n",
            n.corner_px,
            n.loc_xy_m,
            n.loc_yaw_rad.to_degrees(),
            n.odom_xy_m,
            n.odom_yaw_rad.to_degrees(),
            n.lift_m
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_math::extrinsics::NoiseModel;

    const SCENE: &str = r#"
[scene]
nominal_mount = { xyz_m = [0, 0, 0], rpy_deg = [-90, 0, -90] }

[scene.rig]
map_from_rig = { xyz_m = [2.0, 0.0, 0.0] }
lift_axis = [0, 0, 1]
rig_from_board_at_zero = { xyz_m = [0.0, 0.12, 0.8], rpy_deg = [-90, 0, -90] }
height_range_m = [0.0, 0.3]
"#;

    #[test]
    fn configured_noise_defaults_are_the_solve_defaults() {
        let c = NoiseConfig::default();
        let n = NoiseModel::default();
        assert_eq!(
            NoiseModel {
                corner_px: c.corner_px,
                loc_xy_m: c.loc_xy_m,
                loc_yaw_rad: c.loc_yaw_deg.to_radians(),
                odom_xy_m: c.odom_xy_m,
                odom_yaw_rad: c.odom_yaw_deg.to_radians(),
                lift_m: c.lift_m,
            },
            n
        );
    }

    #[test]
    fn scenes_parse_strictly_and_round_trip() {
        let s = Scene::from_toml(SCENE).unwrap();
        let nominal = rigcal_math::synth::nominal_mount_rotation();
        assert!(s.nominal_rotation.unwrap().angle_to(&nominal) < 1e-12);
        let back = Scene::from_toml(&s.to_toml()).unwrap();
        assert!(back.rig.map_from_rig.translation.vector == s.rig.map_from_rig.translation.vector);
        assert!(
            back.rig
                .rig_from_board_at_zero
                .rotation
                .angle_to(&s.rig.rig_from_board_at_zero.rotation)
                < 1e-12
        );
        let err = Scene::from_toml(&SCENE.replace("lift_axis", "lift_axes")).unwrap_err();
        assert!(err.to_string().contains("lift_axes"), "{err}");
        let err = Scene::from_toml(&SCENE.replace("[0.0, 0.3]", "[0.3, 0.0]")).unwrap_err();
        assert!(err.to_string().contains("height_range_m"), "{err}");
    }
}

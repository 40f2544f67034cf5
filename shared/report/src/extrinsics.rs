//! The `extrinsics` entries of calibration.json (and of truth.json):
//!
//! ```json
//! {"parent": "base", "child": "camera_rgb", "method": "se3",
//!  "matrix": [[r00, r01, r02, x], [r10, r11, r12, y], [r20, r21, r22, z], [0, 0, 0, 1]],
//!  "std_dev": {"x_mm": 4.5, "y_mm": 4.6, "z_mm": 0.2, "roll_deg": 0.01, "pitch_deg": 0.01, "yaw_deg": 0.24},
//!  "notes": ["..."]}
//! ```
//!
//! `matrix` maps child-frame points into the parent frame, translation in
//! metres. Rotation standard deviations are about the parent's x, y, z axes.
//! A standard deviation the method cannot give is `null`.

use nalgebra::Isometry3;
use rigcal_math::extrinsics::{AxisStdDev, Extrinsic, Method};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StdDevEntry {
    pub x_mm: Option<f64>,
    pub y_mm: Option<f64>,
    pub z_mm: Option<f64>,
    pub roll_deg: Option<f64>,
    pub pitch_deg: Option<f64>,
    pub yaw_deg: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtrinsicEntry {
    pub parent: String,
    pub child: String,
    pub method: String,
    pub matrix: [[f64; 4]; 4],
    pub std_dev: StdDevEntry,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub notes: Vec<String>,
}

/// Row-major 4x4 of a transform.
pub fn matrix_of(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    let mut out = [[0.0; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    out
}

fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|x| x.is_finite())
}

impl ExtrinsicEntry {
    /// The entry of an estimate; `parent` and `child` name frames
    /// (`base`, `camera_<id>`).
    pub fn new(e: &Extrinsic, parent: &str, child: &str) -> Self {
        let s: AxisStdDev = e.std_dev;
        Self {
            parent: parent.to_string(),
            child: child.to_string(),
            method: e.method.name().to_string(),
            matrix: matrix_of(&e.parent_from_child),
            std_dev: StdDevEntry {
                x_mm: finite(s.x_mm),
                y_mm: finite(s.y_mm),
                z_mm: finite(s.z_mm),
                roll_deg: finite(s.roll_deg),
                pitch_deg: finite(s.pitch_deg),
                yaw_deg: finite(s.yaw_deg),
            },
            covariance: e.covariance.map(|c| {
                (0..6)
                    .map(|r| (0..6).map(|k| c[(r, k)]).collect())
                    .collect()
            }),
            notes: e.notes.clone(),
        }
    }

    /// A ground-truth entry (truth.json): exact, so no standard deviations.
    pub fn truth(parent: &str, child: &str, parent_from_child: &Isometry3<f64>) -> Self {
        Self {
            parent: parent.to_string(),
            child: child.to_string(),
            method: "truth".into(),
            matrix: matrix_of(parent_from_child),
            std_dev: StdDevEntry {
                x_mm: Some(0.0),
                y_mm: Some(0.0),
                z_mm: Some(0.0),
                roll_deg: Some(0.0),
                pitch_deg: Some(0.0),
                yaw_deg: Some(0.0),
            },
            covariance: None,
            notes: Vec::new(),
        }
    }

    /// The transform back from the matrix (for tests and tools).
    pub fn isometry(&self) -> Isometry3<f64> {
        let m = nalgebra::Matrix4::from_fn(|r, c| self.matrix[r][c]);
        let rot = nalgebra::Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
        Isometry3::from_parts(
            nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        )
    }
}

/// A method that could not run, as an entry's note-only counterpart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkippedMethod {
    pub method: String,
    pub child: String,
    pub reason: String,
}

impl SkippedMethod {
    pub fn new(method: Method, child: &str, reason: impl Into<String>) -> Self {
        Self {
            method: method.name().to_string(),
            child: child.to_string(),
            reason: reason.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn matrices_round_trip_and_map_child_into_parent() {
        let t = Isometry3::new(
            Vector3::new(0.156, 0.042, 0.798),
            Vector3::new(-1.2, 1.2, -1.2),
        );
        let e = ExtrinsicEntry::truth("base", "camera_rgb", &t);
        let back = e.isometry();
        assert!((back.translation.vector - t.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&t.rotation) < 1e-12);
        assert_eq!(e.matrix[3], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(e.matrix[0][3], 0.156);
        let json = serde_json::to_value(&e).unwrap();
        for k in ["parent", "child", "method", "matrix", "std_dev", "notes"] {
            assert!(json.get(k).is_some(), "{k}");
        }
        for k in ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"] {
            assert!(json["std_dev"].get(k).is_some(), "{k}");
        }
    }
}

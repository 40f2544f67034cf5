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
//! A standard deviation the method cannot give is `null`. Methods that
//! refine the intrinsics with the transform (`se3`, `fused`) add
//! `"intrinsics"`: the camera they were solved with, with its standard
//! deviations.

use nalgebra::Isometry3;
use rigcal_math::extrinsics::{AxisStdDev, Extrinsic, Method};
use serde::{Deserialize, Serialize};

/// `std_dev` of an entry: 1-sigma per axis of the parent frame, null where
/// the method gives none (or the figure is not finite).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StdDevEntry {
    /// Translation along the parent's x axis, millimetres.
    pub x_mm: Option<f64>,
    /// Translation along the parent's y axis, millimetres.
    pub y_mm: Option<f64>,
    /// Translation along the parent's z axis, millimetres.
    pub z_mm: Option<f64>,
    /// Small rotation about the parent's x axis, degrees.
    pub roll_deg: Option<f64>,
    /// Small rotation about the parent's y axis, degrees.
    pub pitch_deg: Option<f64>,
    /// Small rotation about the parent's z axis, degrees (for `base`: about
    /// the vertical, whatever the camera's optical axes are).
    pub yaw_deg: Option<f64>,
}

/// One transform estimate, `parent_from_child`, with its uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtrinsicEntry {
    /// The frame points are mapped into: `base` or `camera_<id>`.
    pub parent: String,
    /// The frame points are mapped from: `camera_<id>`.
    pub child: String,
    /// How it was estimated: `paper`, `se3`, `fused`, `hand_eye`, `stereo`
    /// (see the README's methods table), or `truth` in truth.json.
    pub method: String,
    /// 4x4 row-major homogeneous transform mapping child-frame points into
    /// the parent frame (`p_parent = matrix * p_child`), translation in
    /// metres, last row `[0, 0, 0, 1]`.
    pub matrix: [[f64; 4]; 4],
    /// Per-axis 1-sigma.
    pub std_dev: StdDevEntry,
    /// 6x6 row-major covariance in the left-perturbation tangent of
    /// `matrix`, order `[dw_x, dw_y, dw_z, dt_x, dt_y, dt_z]` about and
    /// along the parent's axes (rad, m; see `shared/math/CONVENTIONS.md`);
    /// absent when the method gives none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Vec<Vec<f64>>>,
    /// What a reader should know about this estimate (assumptions, retries,
    /// what limits it), as sentences; may be empty.
    #[serde(default)]
    pub notes: Vec<String>,
    /// The intrinsics this estimate was solved with, where the method
    /// refined them with the transform (`se3`, `fused`): use the transform
    /// with these, not the file's own intrinsics, for consistent
    /// projections. Absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<EntryIntrinsics>,
}

/// The intrinsics an extrinsic entry was solved with, in calibration.json's
/// form (`model`, `camera_matrix`, `distortion`, `std_dev` per parameter name).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EntryIntrinsics {
    /// The camera model's name (`brown5`, `brown8`, `kb4`).
    pub model: String,
    /// `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, pixels.
    pub camera_matrix: [[f64; 3]; 3],
    /// Distortion coefficients in OpenCV order.
    pub distortion: Vec<f64>,
    /// 1-sigma of every parameter by name (`fx`, `cy`, `k1`, ...; 0 when
    /// held fixed); empty when the information was singular.
    pub std_dev: std::collections::BTreeMap<String, f64>,
}

impl EntryIntrinsics {
    /// From a camera and the covariance of its parameter vector
    /// `[fx, fy, cx, cy, dist..]` (`None`: no standard deviations).
    pub fn new(camera: &rigcal_math::Camera, covariance: Option<&nalgebra::DMatrix<f64>>) -> Self {
        let k = camera.camera_matrix();
        let names = camera.model.param_names();
        let std_dev = covariance
            .filter(|c| c.nrows() == names.len() && c.ncols() == names.len())
            .map(|c| {
                names
                    .iter()
                    .enumerate()
                    .map(|(i, n)| (n.to_string(), c[(i, i)].max(0.0).sqrt()))
                    .filter(|(_, v)| v.is_finite())
                    .collect()
            })
            .unwrap_or_default();
        Self {
            model: camera.model.name().to_string(),
            camera_matrix: [
                [k[(0, 0)], 0.0, k[(0, 2)]],
                [0.0, k[(1, 1)], k[(1, 2)]],
                [0.0, 0.0, 1.0],
            ],
            distortion: camera.distortion_coefficients().to_vec(),
            std_dev,
        }
    }
}

/// Row-major 4x4 of a transform: `matrix[r][c]` is row `r`, column `c` of
/// its homogeneous matrix (translation in column 3).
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
            intrinsics: None,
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
            intrinsics: None,
        }
    }

    /// The transform back from the matrix (for tests and tools).
    ///
    /// The rotation block is taken as it is and converted to the nearest
    /// unit quaternion; the last row is ignored. A matrix that is far from a
    /// rotation (hand-edited, say) gives a meaningless rotation, not an
    /// error.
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
    /// The method's name, as in [`ExtrinsicEntry::method`].
    pub method: String,
    /// The frame it would have estimated (`camera_<id>`).
    pub child: String,
    /// Why it could not run, as a sentence (too few views, unobservable
    /// yaw, no `[scene]`, ...).
    pub reason: String,
}

impl SkippedMethod {
    /// The entry for `method` skipped on `child` (a frame name,
    /// `camera_<id>`) because of `reason`.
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

//! `std_msgs/msg/Header` and the pose messages of a robot, as CDR: the one
//! reader and writer of each, shared by rigcal's own topics, bags recorded
//! elsewhere and the ROS 2 network (`rigcal-ros2`).
//!
//! Contract: [`Header`] reads and writes a header (stamps before the epoch
//! read as 0). [`PoseMessage`] is what `nav_msgs/msg/Odometry`,
//! `geometry_msgs/msg/PoseWithCovarianceStamped` (AMCL) and
//! `geometry_msgs/msg/PoseStamped` carry of a pose: header, child frame
//! (Odometry only), position, orientation and the 6x6 covariance over x, y,
//! z, roll, pitch, yaw (zero where the type has none). Decoding reads the
//! whole message, so one cut short anywhere (an Odometry's twist included)
//! is an error; encoding writes a zero twist. [`isometry`], [`parts`] and
//! [`rotation_of_matrix`] turn the messages' translation and quaternion
//! into nalgebra's rigid transforms and back.
//!
//! ```
//! use rigcal_recording::codec::pose::{Header, PoseMessage, PoseSchema};
//! let goal = PoseMessage {
//!     header: Header { stamp_ns: 1_500_000_002, frame_id: "map".into() },
//!     position: [1.0, 2.0, 0.0],
//!     ..PoseMessage::default()
//! };
//! let cdr = goal.encode(PoseSchema::PoseStamped);
//! assert_eq!(PoseMessage::decode(PoseSchema::PoseStamped, &cdr).unwrap(), goal);
//! ```

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion};
use rigcal_messages::{Pose, PoseFrame, WireType};

use super::cdr::{CdrError, CdrReader, CdrWriter};
use super::schemas::ODOMETRY;
use super::topic::POSE_STAMPED_SCHEMA_NAME;

/// A `std_msgs/msg/Header`: stamp and frame.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Header {
    /// `stamp`, ns since the Unix epoch (negative stamps read as 0).
    pub stamp_ns: u64,
    /// `frame_id`.
    pub frame_id: String,
}

impl Header {
    /// Reads `int32 sec`, `uint32 nanosec`, `string frame_id`.
    pub fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let sec = r.i32()?;
        let nsec = r.u32()?;
        let frame_id = r.string()?;
        Ok(Self {
            stamp_ns: (sec.max(0) as u64) * 1_000_000_000 + nsec as u64,
            frame_id,
        })
    }

    /// Writes a header of `stamp_ns` and `frame_id`.
    pub fn write(w: &mut CdrWriter, stamp_ns: u64, frame_id: &str) {
        w.i32((stamp_ns / 1_000_000_000) as i32);
        w.u32((stamp_ns % 1_000_000_000) as u32);
        w.string(frame_id);
    }
}

/// AMCL's pose type.
pub const POSE_WITH_COVARIANCE_STAMPED_SCHEMA_NAME: &str =
    "geometry_msgs/msg/PoseWithCovarianceStamped";

/// Which of the pose messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSchema {
    /// `nav_msgs/msg/Odometry`: header, child frame, pose with covariance,
    /// twist with covariance.
    Odometry,
    /// `geometry_msgs/msg/PoseWithCovarianceStamped`: header, pose with
    /// covariance.
    PoseWithCovarianceStamped,
    /// `geometry_msgs/msg/PoseStamped`: header, pose.
    PoseStamped,
}

impl PoseSchema {
    /// The schema of a type name, `None` for a type that is no pose.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            n if n == ODOMETRY.name => Some(Self::Odometry),
            POSE_WITH_COVARIANCE_STAMPED_SCHEMA_NAME => Some(Self::PoseWithCovarianceStamped),
            POSE_STAMPED_SCHEMA_NAME => Some(Self::PoseStamped),
            _ => None,
        }
    }

    /// The type name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Odometry => ODOMETRY.name,
            Self::PoseWithCovarianceStamped => POSE_WITH_COVARIANCE_STAMPED_SCHEMA_NAME,
            Self::PoseStamped => POSE_STAMPED_SCHEMA_NAME,
        }
    }

    fn has_covariance(self) -> bool {
        self != Self::PoseStamped
    }
}

/// A pose as the messages carry it (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseMessage {
    /// The message's header.
    pub header: Header,
    /// `child_frame_id` (Odometry only; empty otherwise).
    pub child_frame_id: String,
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation quaternion (x, y, z, w).
    pub orientation_xyzw: [f64; 4],
    /// 6x6 row-major covariance over (x, y, z, roll, pitch, yaw).
    pub covariance: [f64; 36],
}

impl Default for PoseMessage {
    /// At the origin, unrotated, stamp 0, no frames, zero covariance.
    fn default() -> Self {
        Self {
            header: Header::default(),
            child_frame_id: String::new(),
            position: [0.0; 3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            covariance: [0.0; 36],
        }
    }
}

fn read_f64s<const N: usize>(r: &mut CdrReader<'_>) -> Result<[f64; N], CdrError> {
    let mut v = [0.0; N];
    for x in &mut v {
        *x = r.f64()?;
    }
    Ok(v)
}

impl PoseMessage {
    /// Decodes a whole message of `schema`.
    pub fn decode(schema: PoseSchema, cdr: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(cdr)?;
        let header = Header::read(&mut r)?;
        let child_frame_id = match schema {
            PoseSchema::Odometry => r.string()?,
            _ => String::new(),
        };
        let position = read_f64s::<3>(&mut r)?;
        let orientation_xyzw = read_f64s::<4>(&mut r)?;
        let covariance = if schema.has_covariance() {
            read_f64s::<36>(&mut r)?
        } else {
            [0.0; 36]
        };
        if schema == PoseSchema::Odometry {
            // The twist and its covariance: read so that a message cut
            // short there is refused, then discarded.
            read_f64s::<{ 6 + 36 }>(&mut r)?;
        }
        Ok(Self {
            header,
            child_frame_id,
            position,
            orientation_xyzw,
            covariance,
        })
    }

    /// The message of `schema` (Odometry: zero twist and twist covariance;
    /// PoseStamped: no covariance, no child frame).
    pub fn encode(&self, schema: PoseSchema) -> Vec<u8> {
        let mut w = CdrWriter::new();
        Header::write(&mut w, self.header.stamp_ns, &self.header.frame_id);
        if schema == PoseSchema::Odometry {
            w.string(&self.child_frame_id);
        }
        for v in self.position.iter().chain(&self.orientation_xyzw) {
            w.f64(*v);
        }
        if schema.has_covariance() {
            for v in &self.covariance {
                w.f64(*v);
            }
        }
        if schema == PoseSchema::Odometry {
            for _ in 0..(6 + 36) {
                w.f64(0.0);
            }
        }
        w.finish()
    }

    /// Whether every number is finite and the quaternion has a length.
    pub fn is_finite(&self) -> bool {
        let q2: f64 = self.orientation_xyzw.iter().map(|v| v * v).sum();
        self.position
            .iter()
            .chain(&self.orientation_xyzw)
            .chain(&self.covariance)
            .all(|v| v.is_finite())
            && q2 > 1e-12
    }

    /// The rigcal [`Pose`] of stream `frame`, sequence `seq` (the message's
    /// stamp, position, orientation and covariance).
    pub fn to_pose(&self, frame: PoseFrame, seq: u64) -> Pose {
        Pose {
            version: Pose::VERSION,
            frame: frame.code(),
            seq,
            stamp_ns: self.header.stamp_ns,
            position: self.position,
            orientation_xyzw: self.orientation_xyzw,
            covariance: self.covariance,
        }
    }
}

/// A rigid transform from a translation and a quaternion (x, y, z, w)
/// taken as given: a message's quaternion is meant to be unit, and is not
/// renormalized here.
pub fn isometry(translation: [f64; 3], rotation_xyzw: [f64; 4]) -> Isometry3<f64> {
    let [x, y, z, w] = rotation_xyzw;
    Isometry3::from_parts(
        Translation3::from(translation),
        UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)),
    )
}

/// The translation and quaternion (x, y, z, w) of a rigid transform.
pub fn parts(t: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let q = t.rotation.coords;
    (t.translation.vector.into(), [q.x, q.y, q.z, q.w])
}

/// The unit quaternion (x, y, z, w, with w >= 0) of the rotation block of a
/// 4x4 row-major rigid transform (orthonormal, as rigcal's results hold
/// it: the closed form, renormalized).
pub fn rotation_of_matrix(m: &[[f64; 4]; 4]) -> [f64; 4] {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let q = UnitQuaternion::new_normalize(q.into_inner());
    let c = q.coords;
    let sign = if c.w < 0.0 { -1.0 } else { 1.0 };
    [sign * c.x, sign * c.y, sign * c.z, sign * c.w]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed from the message definitions: header, then the pose's
    /// f64s aligned to 8 from the end of the 4-byte encapsulation.
    #[test]
    fn pose_with_covariance_bytes_match_the_definition() {
        let mut p = PoseMessage {
            header: Header {
                stamp_ns: 7_000_000_009,
                frame_id: "map".into(),
            },
            position: [1.0, 2.0, 3.0],
            ..PoseMessage::default()
        };
        p.covariance[35] = 35.0;
        let b = p.encode(PoseSchema::PoseWithCovarianceStamped);
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        want.extend_from_slice(&7i32.to_le_bytes());
        want.extend_from_slice(&9u32.to_le_bytes());
        want.extend_from_slice(&4u32.to_le_bytes());
        want.extend_from_slice(b"map\0"); // body offset 16: 8-aligned
        for v in [1.0f64, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            want.extend_from_slice(&v.to_le_bytes());
        }
        for i in 0..36 {
            let v = if i == 35 { 35.0f64 } else { 0.0 };
            want.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(b, want);
        assert_eq!(
            PoseMessage::decode(PoseSchema::PoseWithCovarianceStamped, &b).unwrap(),
            p
        );
        // PoseStamped is the same without the covariance.
        let s = p.encode(PoseSchema::PoseStamped);
        assert_eq!(s, want[..want.len() - 36 * 8]);
    }

    #[test]
    fn an_odometry_cut_short_in_its_twist_is_refused() {
        let p = PoseMessage {
            child_frame_id: "base_link".into(),
            ..PoseMessage::default()
        };
        let b = p.encode(PoseSchema::Odometry);
        assert_eq!(PoseMessage::decode(PoseSchema::Odometry, &b).unwrap(), p);
        let err = PoseMessage::decode(PoseSchema::Odometry, &b[..b.len() - 8]).unwrap_err();
        assert!(err.to_string().contains("malformed CDR"), "{err}");
    }

    #[test]
    fn headers_before_the_epoch_read_as_zero() {
        let mut w = CdrWriter::new();
        w.i32(-3);
        w.u32(5);
        w.string("odom");
        let b = w.finish();
        let h = Header::read(&mut CdrReader::new(&b).unwrap()).unwrap();
        assert_eq!((h.stamp_ns, h.frame_id.as_str()), (5, "odom"));
    }

    #[test]
    fn schemas_by_name() {
        for s in [
            PoseSchema::Odometry,
            PoseSchema::PoseWithCovarianceStamped,
            PoseSchema::PoseStamped,
        ] {
            assert_eq!(PoseSchema::from_name(s.name()), Some(s));
        }
        assert_eq!(PoseSchema::from_name("sensor_msgs/msg/Image"), None);
    }

    #[test]
    fn rotations_of_matrices_and_back() {
        // 90 degrees about z, then (1, 2, 3).
        let m = [
            [0.0, -1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 2.0],
            [0.0, 0.0, 1.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let q = rotation_of_matrix(&m);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!(q
            .iter()
            .zip([0.0, 0.0, s, s])
            .all(|(a, b)| (a - b).abs() < 1e-15));
        let t = isometry([1.0, 2.0, 3.0], q);
        let h = t.to_homogeneous();
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!((h[(i, j)] - v).abs() < 1e-15, "{i} {j}");
            }
        }
        assert_eq!(parts(&t).0, [1.0, 2.0, 3.0]);
        // 180 degrees about y: w = 0, the stable branch.
        let ry = [
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
            [0.0; 4],
        ];
        let q = rotation_of_matrix(&ry);
        assert!(
            (q[1].abs() - 1.0).abs() < 1e-15 && q[3].abs() < 1e-15,
            "{q:?}"
        );
    }
}

//! The ROS 2 messages rigcal exchanges with a robot, as CDR.
//!
//! Contract: [`decode_odometry`] and [`decode_pose_with_covariance`] read
//! `nav_msgs/msg/Odometry` and `geometry_msgs/msg/PoseWithCovarianceStamped`
//! into rigcal's [`Pose`] (position, quaternion, the 6x6 covariance over
//! x, y, z, roll, pitch, yaw, which both share with rigcal); [`encode_pose_stamped`]
//! writes a goal as `geometry_msgs/msg/PoseStamped`; [`encode_tf_message`]
//! writes `tf2_msgs/msg/TFMessage`; CameraInfo comes from the recording
//! crate's codec ([`camera_info_cdr`]). Every message starts with the
//! CDR_LE encapsulation header, as rmw writes it.
//!
//! Key design decision: the primitive reader and writer are the recording
//! codec's (`rigcal_recording::cdr`), so the network and the recordings
//! speak one CDR. `TFMessage` and `PoseWithCovarianceStamped` are written
//! here, in this small file, because the codec's own versions were not on
//! this branch yet when it was written.

use rigcal_messages::{Pose, PoseFrame, WireType};
use rigcal_recording::cdr::{CdrError, CdrReader, CdrWriter};
use rigcal_recording::codec::encode::encode_camera_info;
use rigcal_recording::{CameraInfo, TransformStamped};

/// A `std_msgs/msg/Header`: stamp and frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// `stamp`, ns since the Unix epoch (negative stamps read as 0).
    pub stamp_ns: u64,
    /// `frame_id`.
    pub frame_id: String,
}

/// A pose read from the robot, before it becomes a rigcal [`Pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPose {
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

impl RobotPose {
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

    /// The rigcal [`Pose`] of stream `frame`, sequence `seq`.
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

fn read_header(r: &mut CdrReader<'_>) -> Result<Header, CdrError> {
    let sec = r.i32()?;
    let nsec = r.u32()?;
    let frame_id = r.string()?;
    Ok(Header {
        stamp_ns: (sec.max(0) as u64) * 1_000_000_000 + nsec as u64,
        frame_id,
    })
}

fn write_header(w: &mut CdrWriter, stamp_ns: u64, frame_id: &str) {
    w.i32((stamp_ns / 1_000_000_000) as i32);
    w.u32((stamp_ns % 1_000_000_000) as u32);
    w.string(frame_id);
}

fn read_f64s<const N: usize>(r: &mut CdrReader<'_>) -> Result<[f64; N], CdrError> {
    let mut v = [0.0; N];
    for x in &mut v {
        *x = r.f64()?;
    }
    Ok(v)
}

/// `geometry_msgs/msg/PoseWithCovariance`: position, quaternion, covariance.
fn read_pose_with_covariance(
    r: &mut CdrReader<'_>,
) -> Result<([f64; 3], [f64; 4], [f64; 36]), CdrError> {
    Ok((read_f64s::<3>(r)?, read_f64s::<4>(r)?, read_f64s::<36>(r)?))
}

/// `nav_msgs/msg/Odometry` (the twist is read and discarded).
pub fn decode_odometry(cdr: &[u8]) -> Result<RobotPose, CdrError> {
    let mut r = CdrReader::new(cdr)?;
    let header = read_header(&mut r)?;
    let child_frame_id = r.string()?;
    let (position, orientation_xyzw, covariance) = read_pose_with_covariance(&mut r)?;
    let _twist = read_f64s::<{ 6 + 36 }>(&mut r)?;
    Ok(RobotPose {
        header,
        child_frame_id,
        position,
        orientation_xyzw,
        covariance,
    })
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped` (AMCL's `/amcl_pose`).
pub fn decode_pose_with_covariance(cdr: &[u8]) -> Result<RobotPose, CdrError> {
    let mut r = CdrReader::new(cdr)?;
    let header = read_header(&mut r)?;
    let (position, orientation_xyzw, covariance) = read_pose_with_covariance(&mut r)?;
    Ok(RobotPose {
        header,
        child_frame_id: String::new(),
        position,
        orientation_xyzw,
        covariance,
    })
}

/// `nav_msgs/msg/Odometry` from parts (zero twist and twist covariance):
/// what a robot publishes, for tests and simulators.
pub fn encode_odometry(p: &RobotPose) -> Vec<u8> {
    let mut w = CdrWriter::new();
    write_header(&mut w, p.header.stamp_ns, &p.header.frame_id);
    w.string(&p.child_frame_id);
    for v in p
        .position
        .iter()
        .chain(&p.orientation_xyzw)
        .chain(&p.covariance)
    {
        w.f64(*v);
    }
    for _ in 0..(6 + 36) {
        w.f64(0.0);
    }
    w.finish()
}

/// A goal as `geometry_msgs/msg/PoseStamped`: (`x`, `y`) in `frame_id`
/// (Nav2 wants `map`), heading `yaw` radians about z, z = 0.
pub fn encode_pose_stamped(stamp_ns: u64, frame_id: &str, x: f64, y: f64, yaw: f64) -> Vec<u8> {
    let mut w = CdrWriter::new();
    write_header(&mut w, stamp_ns, frame_id);
    let (s, c) = (yaw * 0.5).sin_cos();
    for v in [x, y, 0.0, 0.0, 0.0, s, c] {
        w.f64(v);
    }
    w.finish()
}

/// One `geometry_msgs/msg/TransformStamped`: `parent_from_child`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transform {
    /// `header.frame_id`: the parent frame.
    pub parent: String,
    /// `child_frame_id`.
    pub child: String,
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Rotation quaternion (x, y, z, w).
    pub rotation_xyzw: [f64; 4],
}

impl Transform {
    /// From a 4x4 row-major `parent_from_child` matrix (its rotation block
    /// orthonormal, as rigcal's results hold it).
    pub fn from_matrix(parent: &str, child: &str, m: &[[f64; 4]; 4]) -> Self {
        Self {
            parent: parent.into(),
            child: child.into(),
            translation: [m[0][3], m[1][3], m[2][3]],
            rotation_xyzw: quaternion_of(m),
        }
    }
}

/// The unit quaternion (x, y, z, w, w >= 0) of a rotation matrix
/// (Shepperd's method: the largest diagonal term picks the stable branch).
pub fn quaternion_of(m: &[[f64; 4]; 4]) -> [f64; 4] {
    let (r00, r11, r22) = (m[0][0], m[1][1], m[2][2]);
    let tr = r00 + r11 + r22;
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
            0.25 * s,
        ]
    } else if r00 > r11 && r00 > r22 {
        let s = (1.0 + r00 - r11 - r22).sqrt() * 2.0;
        [
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[2][1] - m[1][2]) / s,
        ]
    } else if r11 > r22 {
        let s = (1.0 + r11 - r00 - r22).sqrt() * 2.0;
        [
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
            (m[0][2] - m[2][0]) / s,
        ]
    } else {
        let s = (1.0 + r22 - r00 - r11).sqrt() * 2.0;
        [
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
            (m[1][0] - m[0][1]) / s,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// `tf2_msgs/msg/TFMessage` of `transforms`, all stamped `stamp_ns` (the
/// recording codec's encoding, which replay reads `/tf` with).
pub fn encode_tf_message(stamp_ns: u64, transforms: &[Transform]) -> Vec<u8> {
    let stamped: Vec<TransformStamped> = transforms
        .iter()
        .map(|t| TransformStamped {
            stamp_ns,
            parent: t.parent.clone(),
            child: t.child.clone(),
            translation: t.translation,
            rotation_xyzw: t.rotation_xyzw,
        })
        .collect();
    rigcal_recording::codec::encode::encode_tf_message(&stamped)
}

/// A camera's `sensor_msgs/msg/CameraInfo` CDR (the recording codec's
/// encoding; `info.camera` becomes `header.frame_id`).
pub fn camera_info_cdr(info: &CameraInfo) -> Vec<u8> {
    encode_camera_info(info).cdr
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed from the message definitions: header (int32 sec,
    /// uint32 nanosec, string frame_id = u32 length with NUL, bytes, NUL),
    /// then f64s aligned to 8 from the end of the 4-byte encapsulation.
    #[test]
    fn pose_stamped_bytes_match_the_definition() {
        let b = encode_pose_stamped(1_500_000_002, "map", 1.0, 2.0, 0.0);
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        want.extend_from_slice(&1i32.to_le_bytes()); // sec
        want.extend_from_slice(&500_000_002u32.to_le_bytes()); // nanosec
        want.extend_from_slice(&4u32.to_le_bytes()); // "map" + NUL
        want.extend_from_slice(b"map\0");
        // offset 16 from the body start: already 8-aligned.
        for v in [1.0f64, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
            want.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(b, want);
    }

    #[test]
    fn tf_message_bytes_match_the_definition() {
        let t = Transform {
            parent: "base".into(),
            child: "cam".into(),
            translation: [0.5, 0.0, 1.0],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let b = encode_tf_message(3_000_000_000, &[t]);
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        want.extend_from_slice(&1u32.to_le_bytes()); // sequence length
        want.extend_from_slice(&3i32.to_le_bytes());
        want.extend_from_slice(&0u32.to_le_bytes());
        want.extend_from_slice(&5u32.to_le_bytes());
        want.extend_from_slice(b"base\0"); // body offset 21
        want.extend_from_slice(&[0, 0, 0]); // pad to 24
        want.extend_from_slice(&4u32.to_le_bytes());
        want.extend_from_slice(b"cam\0"); // body offset 32: 8-aligned
        for v in [0.5f64, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] {
            want.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(b, want);
    }

    #[test]
    fn odometry_and_amcl_pose_decode_from_hand_made_bytes() {
        let mut b = vec![0x00, 0x01, 0x00, 0x00];
        b.extend_from_slice(&7i32.to_le_bytes());
        b.extend_from_slice(&9u32.to_le_bytes());
        b.extend_from_slice(&5u32.to_le_bytes());
        b.extend_from_slice(b"odom\0"); // body offset 17
        b.extend_from_slice(&[0, 0, 0]); // 20
        b.extend_from_slice(&10u32.to_le_bytes());
        b.extend_from_slice(b"base_link\0"); // 34
        b.extend_from_slice(&[0; 6]); // 40
        let mut vals: Vec<f64> = vec![1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0];
        vals.extend((0..36).map(|i| i as f64));
        vals.extend(std::iter::repeat(0.0).take(42));
        for v in &vals {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let p = decode_odometry(&b).unwrap();
        assert_eq!(
            p.header,
            Header {
                stamp_ns: 7_000_000_009,
                frame_id: "odom".into()
            }
        );
        assert_eq!(p.child_frame_id, "base_link");
        assert_eq!(p.position, [1.0, 2.0, 3.0]);
        assert_eq!(p.covariance[35], 35.0);
        assert!(p.is_finite());
        assert_eq!(encode_odometry(&p), b);
        assert!(decode_odometry(&b[..b.len() - 1]).is_err());

        let mut a = vec![0x00, 0x01, 0x00, 0x00];
        a.extend_from_slice(&7i32.to_le_bytes());
        a.extend_from_slice(&9u32.to_le_bytes());
        a.extend_from_slice(&4u32.to_le_bytes());
        a.extend_from_slice(b"map\0"); // 16
        for v in &vals[..43] {
            a.extend_from_slice(&v.to_le_bytes());
        }
        let q = decode_pose_with_covariance(&a).unwrap();
        assert_eq!(q.header.frame_id, "map");
        assert_eq!(q.position, p.position);
        assert_eq!(q.covariance, p.covariance);
    }

    #[test]
    fn camera_info_starts_with_its_header() {
        let info = CameraInfo {
            camera: "camera_left".into(),
            seq: 1,
            stamp_ns: 2_000_000_000,
            image_size: [640, 480],
            model: "brown5".into(),
            camera_matrix: [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
            distortion: vec![0.1, 0.0, 0.0, 0.0, 0.0],
        };
        let b = camera_info_cdr(&info);
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        want.extend_from_slice(&2i32.to_le_bytes());
        want.extend_from_slice(&0u32.to_le_bytes());
        want.extend_from_slice(&12u32.to_le_bytes());
        want.extend_from_slice(b"camera_left\0"); // 24
        want.extend_from_slice(&480u32.to_le_bytes()); // height
        want.extend_from_slice(&640u32.to_le_bytes()); // width
        want.extend_from_slice(&10u32.to_le_bytes());
        want.extend_from_slice(b"plumb_bob\0"); // 46
        want.extend_from_slice(&[0, 0]); // 48
        want.extend_from_slice(&5u32.to_le_bytes()); // d length, 52
        want.extend_from_slice(&[0; 4]); // 56
        want.extend_from_slice(&0.1f64.to_le_bytes());
        assert_eq!(&b[..want.len()], &want[..]);
        // d (5), k (9), r (9), p (12) f64s, binning 2 u32, roi 4 u32 + bool.
        assert_eq!(b.len(), want.len() + 8 * (4 + 9 + 9 + 12) + 4 * 6 + 1);
    }

    #[test]
    fn quaternions_of_known_rotations() {
        let id = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0; 4],
        ];
        assert_eq!(quaternion_of(&id), [0.0, 0.0, 0.0, 1.0]);
        // 180 degrees about x.
        let rx = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, -1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
            [0.0; 4],
        ];
        let q = quaternion_of(&rx);
        assert!((q[0].abs() - 1.0).abs() < 1e-12 && q[3].abs() < 1e-12);
    }
}

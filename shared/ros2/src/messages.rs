//! The ROS 2 messages rigcal exchanges with a robot, as CDR.
//!
//! Contract: [`decode_odometry`] and [`decode_pose_with_covariance`] read
//! `nav_msgs/msg/Odometry` and `geometry_msgs/msg/PoseWithCovarianceStamped`
//! into a [`RobotPose`] (position, quaternion, the 6x6 covariance over
//! x, y, z, roll, pitch, yaw, which both share with rigcal's `Pose`);
//! [`encode_pose_stamped`] writes a goal as `geometry_msgs/msg/PoseStamped`;
//! [`encode_tf_message`] writes `tf2_msgs/msg/TFMessage`; CameraInfo comes
//! from the recording crate's codec ([`camera_info_cdr`]). Every message
//! starts with the CDR_LE encapsulation header, as rmw writes it.
//!
//! Key design decision: every encoding here is the recording codec's
//! (`rigcal_recording::codec`: its Header and pose codec, its TFMessage and
//! CameraInfo), so the network, rigcal's recordings and bags recorded
//! elsewhere speak one CDR; this module only names the messages the ROS 2
//! nodes use.

use rigcal_recording::cdr::CdrError;
use rigcal_recording::codec::encode::encode_camera_info;
use rigcal_recording::codec::pose::{rotation_of_matrix, PoseMessage, PoseSchema};
use rigcal_recording::{CameraInfo, TransformStamped};

pub use rigcal_recording::codec::pose::Header;

/// A pose read from the robot, before it becomes a rigcal `Pose`
/// ([`RobotPose::to_pose`]); `child_frame_id` is empty but for Odometry.
pub type RobotPose = PoseMessage;

/// `nav_msgs/msg/Odometry` (the twist is read and discarded).
pub fn decode_odometry(cdr: &[u8]) -> Result<RobotPose, CdrError> {
    PoseMessage::decode(PoseSchema::Odometry, cdr)
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped` (AMCL's `/amcl_pose`).
pub fn decode_pose_with_covariance(cdr: &[u8]) -> Result<RobotPose, CdrError> {
    PoseMessage::decode(PoseSchema::PoseWithCovarianceStamped, cdr)
}

/// `nav_msgs/msg/Odometry` from parts (zero twist and twist covariance):
/// what a robot publishes, for tests and simulators.
pub fn encode_odometry(p: &RobotPose) -> Vec<u8> {
    p.encode(PoseSchema::Odometry)
}

/// A goal as `geometry_msgs/msg/PoseStamped`: (`x`, `y`) in `frame_id`
/// (Nav2 wants `map`), heading `yaw` radians about z, z = 0.
pub fn encode_pose_stamped(stamp_ns: u64, frame_id: &str, x: f64, y: f64, yaw: f64) -> Vec<u8> {
    let (s, c) = (yaw * 0.5).sin_cos();
    PoseMessage {
        header: Header {
            stamp_ns,
            frame_id: frame_id.into(),
        },
        position: [x, y, 0.0],
        orientation_xyzw: [0.0, 0.0, s, c],
        ..PoseMessage::default()
    }
    .encode(PoseSchema::PoseStamped)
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

/// The unit quaternion (x, y, z, w, w >= 0) of the rotation block of a
/// 4x4 row-major rigid transform (the recording codec's, nalgebra's
/// closed form).
pub fn quaternion_of(m: &[[f64; 4]; 4]) -> [f64; 4] {
    rotation_of_matrix(m)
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

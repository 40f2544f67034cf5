//! The wire values a recording holds, as the pipeline uses them.

use rigcal_messages::*;

/// One message of a recording, as the wire value the pipeline uses.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayItem {
    /// A raw frame (a camera's, or the registered depth's: camera `depth`,
    /// [`PixelFormat::Depth16`]).
    Frame {
        /// Camera (from the topic), frame sequence number, stamp, size,
        /// pixel format and row stride.
        header: FrameHeader,
        /// `stride * height` bytes (or more; the rest is ignored).
        pixels: Vec<u8>,
    },
    /// An encoded image (JPEG or PNG bytes as the camera or a file gave
    /// them); replay decodes it to a frame.
    CompressedFrame {
        /// The camera the topic names.
        camera: CameraId,
        /// The frame's sequence number (the MCAP message `sequence`).
        seq: u64,
        /// Capture time, ns.
        stamp_ns: u64,
        /// The message's `format` ("jpeg", "png", or image_transport's
        /// "mono8; jpeg compressed mono8" form).
        format: String,
        /// The encoded image, byte for byte.
        data: Vec<u8>,
    },
    /// The corners found in one frame.
    Corners(Box<Corners>),
    /// A localization (`map`) or wheel-odometry (`odom`) pose of the base.
    Pose(Pose),
    /// The lift's state.
    Lift(LiftState),
    /// A sequencer command.
    Command(Command),
    /// A consumer's acknowledgement (a recorded run's; never replayed).
    Ack(Ack),
    /// A camera's calibration result or the session summary (a recorded
    /// run's; never replayed).
    Result {
        /// Camera, sequence, stamp, encoding, flags and success.
        header: ResultHeader,
        /// The calibration.json (or summary.json) document, or the error
        /// text when `header.ok == 0`.
        document: Vec<u8>,
    },
}

impl ReplayItem {
    /// The message's stamp, ns (0 for an acknowledgement, which has none).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::Frame { header, .. } => header.stamp_ns,
            Self::CompressedFrame { stamp_ns, .. } => *stamp_ns,
            Self::Corners(c) => c.stamp_ns,
            Self::Pose(p) => p.stamp_ns,
            Self::Lift(l) => l.stamp_ns,
            Self::Command(c) => c.stamp_ns,
            Self::Ack(_) => 0,
            Self::Result { header, .. } => header.stamp_ns,
        }
    }

    /// The message's identity within its stream: the frame sequence number
    /// for frames and corners (`frame_seq`), the message's own sequence
    /// number otherwise.
    pub fn seq(&self) -> u64 {
        match self {
            Self::Frame { header, .. } => header.seq,
            Self::CompressedFrame { seq, .. } => *seq,
            Self::Corners(c) => c.frame_seq,
            Self::Pose(p) => p.seq,
            Self::Lift(l) => l.seq,
            Self::Command(c) => c.seq,
            Self::Ack(a) => a.seq,
            Self::Result { header, .. } => header.seq,
        }
    }

    /// The camera a message belongs to, for per-camera streams.
    pub fn camera(&self) -> Option<&str> {
        match self {
            Self::Frame { header, .. } => Some(header.camera_id.as_str()),
            Self::CompressedFrame { camera, .. } => Some(camera.as_str()),
            Self::Corners(c) => Some(c.camera_id.as_str()),
            _ => None,
        }
    }
}

/// One `geometry_msgs/msg/TransformStamped`, as `tf2_msgs/msg/TFMessage`
/// carries it on `/tf` and `/tf_static`: `parent_from_child`, the pose of
/// frame `child` in frame `parent` (it maps points from `child` to
/// `parent`, tf2's convention).
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStamped {
    /// `header.stamp`, ns since the Unix epoch (0 for a static transform
    /// that has none).
    pub stamp_ns: u64,
    /// `header.frame_id`: the parent frame (`map`, `odom`, `base_link`).
    pub parent: String,
    /// `child_frame_id`: the child frame.
    pub child: String,
    /// `transform.translation`, metres: the child's origin in the parent.
    pub translation: [f64; 3],
    /// `transform.rotation` as x, y, z, w (unit quaternion).
    pub rotation_xyzw: [f64; 4],
}

/// A camera's intrinsics as `sensor_msgs/msg/CameraInfo` carries them.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// The camera id (topic `/rigcal/<camera>/camera_info`, and `frame_id`).
    pub camera: String,
    /// The result's sequence number.
    pub seq: u64,
    /// The result's stamp, ns.
    pub stamp_ns: u64,
    /// Width, height.
    pub image_size: [u32; 2],
    /// rigcal's model name (brown5, brown8, kb4).
    pub model: String,
    /// K, row-major, pixels (OpenCV convention).
    pub camera_matrix: [[f64; 3]; 3],
    /// OpenCV order.
    pub distortion: Vec<f64>,
}

/// The ROS `distortion_model` of a rigcal camera model.
pub fn ros_distortion_model(model: &str) -> &'static str {
    match model {
        "brown8" => "rational_polynomial",
        "kb4" => "equidistant",
        _ => "plumb_bob",
    }
}

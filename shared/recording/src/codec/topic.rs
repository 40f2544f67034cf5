//! rigcal's topic scheme: which topics it reads, the schema each carries,
//! and the camera a topic names.
//!
//! Contract: the topic, never a message's `header.frame_id`, says which
//! camera (or the registered depth stream, `depth`) a frame or a corners
//! message belongs to. A ROS camera driver fills `frame_id` with its own
//! optical frame (`camera_color_optical_frame`), and one optical frame can
//! carry several streams; the topic is what a recording's author chose to
//! name the stream. Topics outside `/rigcal/` are not rigcal's and are
//! ignored; a `/rigcal/` topic that looks like a camera topic but names no
//! valid camera is an error, not a topic to skip.

use rigcal_messages::{CameraId, ID_CAPACITY};

use super::schemas::*;

/// A topic rigcal reads or writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `/rigcal/<camera>/image_raw`: raw frames (`sensor_msgs/msg/Image`);
    /// the camera `depth` is the registered depth (`16UC1`).
    Image {
        /// The camera the topic names.
        camera: CameraId,
    },
    /// `/rigcal/<camera>/image_raw/compressed`: JPEG or PNG frames
    /// (`sensor_msgs/msg/CompressedImage`).
    CompressedImage {
        /// The camera the topic names.
        camera: CameraId,
    },
    /// `/rigcal/<camera>/corners`: corners found in that camera's frames.
    Corners {
        /// The camera the topic names.
        camera: CameraId,
    },
    /// `/rigcal/<camera>/calibration`: a camera's result, or the session
    /// summary on `/rigcal/summary/calibration`.
    Calibration {
        /// The camera the topic names (`summary` for the summary).
        camera: CameraId,
    },
    /// `/rigcal/<camera>/camera_info`: a result as ROS tools read it
    /// (written for them; rigcal does not read it back).
    CameraInfo {
        /// The camera the topic names.
        camera: CameraId,
    },
    /// `/rigcal/<id>/ack`: acknowledgements. The message's own `camera_id`
    /// says what it acknowledges; for poses, lift states and commands it is
    /// empty, so their topic is `/rigcal//ack`.
    Ack,
    /// `/rigcal/odom`: localization (`map`) and wheel-odometry (`odom`)
    /// poses of the base, told apart by `header.frame_id`.
    Poses,
    /// `/rigcal/lift/state`: the lift's state.
    Lift,
    /// `/rigcal/commands`: the sequencer's commands.
    Commands,
}

/// A `/rigcal/` topic whose camera segment is not a camera id.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("topic {topic} names the camera {camera:?}, which is not a camera id (1 to {ID_CAPACITY} of a-z, 0-9, '_', '-', starting with a letter)")]
pub struct TopicError {
    /// The topic as found.
    pub topic: String,
    /// Its camera segment.
    pub camera: String,
}

/// The per-camera topic kinds, by the suffix after `/rigcal/<camera>`.
const CAMERA_SUFFIXES: &[&str] = &[
    "/image_raw/compressed",
    "/image_raw",
    "/corners",
    "/calibration",
    "/camera_info",
    "/ack",
];

impl Topic {
    /// The rigcal topic `topic` is, `None` for a topic rigcal does not use
    /// (anything outside `/rigcal/`, or an unknown `/rigcal/` topic), an
    /// error for a camera topic whose camera segment is not a camera id.
    pub fn parse(topic: &str) -> Option<Result<Self, TopicError>> {
        let rest = topic.strip_prefix("/rigcal/")?;
        match rest {
            "odom" => return Some(Ok(Self::Poses)),
            "lift/state" => return Some(Ok(Self::Lift)),
            "commands" => return Some(Ok(Self::Commands)),
            _ => {}
        }
        let suffix = CAMERA_SUFFIXES.iter().find(|s| rest.ends_with(**s))?;
        let segment = &rest[..rest.len() - suffix.len()];
        if *suffix == "/ack" {
            return Some(Ok(Self::Ack));
        }
        let camera = match camera_id(segment) {
            Some(c) => c,
            None => {
                return Some(Err(TopicError {
                    topic: topic.to_string(),
                    camera: segment.to_string(),
                }))
            }
        };
        Some(Ok(match *suffix {
            "/image_raw/compressed" => Self::CompressedImage { camera },
            "/image_raw" => Self::Image { camera },
            "/corners" => Self::Corners { camera },
            "/calibration" => Self::Calibration { camera },
            _ => Self::CameraInfo { camera },
        }))
    }

    /// The schema rigcal writes on this topic.
    pub fn schema(&self) -> &'static RosSchema {
        match self {
            Self::Image { .. } => &IMAGE,
            Self::CompressedImage { .. } => &COMPRESSED_IMAGE,
            Self::Corners { .. } => &CORNERS,
            Self::Calibration { .. } => &CALIBRATION_RESULT,
            Self::CameraInfo { .. } => &CAMERA_INFO,
            Self::Ack => &ACK,
            Self::Poses => &ODOMETRY,
            Self::Lift => &LIFT_STATE,
            Self::Commands => &COMMAND,
        }
    }

    /// True when a message of schema `name` may stand on this topic: the
    /// topic's own schema, and on `/rigcal/odom` also
    /// `geometry_msgs/msg/PoseStamped` (a pose without covariance).
    pub fn accepts(&self, name: &str) -> bool {
        name == self.schema().name || (*self == Self::Poses && name == POSE_STAMPED_SCHEMA_NAME)
    }

    /// True for the topics the pipeline takes in (frames, corners, poses,
    /// lift states, commands); false for its outputs (results,
    /// acknowledgements, camera info).
    pub fn is_intake(&self) -> bool {
        !matches!(
            self,
            Self::Calibration { .. } | Self::CameraInfo { .. } | Self::Ack
        )
    }
}

/// The camera id of the registered depth stream (`/rigcal/depth/image_raw`,
/// 16UC1 only, registered to the reference camera).
pub const DEPTH_CAMERA: &str = "depth";

/// The other pose schema `/rigcal/odom` accepts.
pub const POSE_STAMPED_SCHEMA_NAME: &str = "geometry_msgs/msg/PoseStamped";

/// A camera segment as a [`CameraId`]: the pipeline's id rule (a-z first,
/// then a-z, 0-9, `_`, `-`; at most [`ID_CAPACITY`] bytes).
fn camera_id(segment: &str) -> Option<CameraId> {
    let mut chars = segment.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_ascii_lowercase());
    let rest_ok = chars.all(|c| matches!(c, 'a'..='z' | '0'..='9' | '_' | '-'));
    if !(first_ok && rest_ok) {
        return None;
    }
    CameraId::new(segment).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_topic_names_the_camera_and_foreign_topics_are_not_ours() {
        let cam = |t: &str| match Topic::parse(t) {
            Some(Ok(Topic::Image { camera } | Topic::CompressedImage { camera })) => {
                camera.as_str().to_string()
            }
            other => panic!("{t}: {other:?}"),
        };
        assert_eq!(cam("/rigcal/rgb/image_raw"), "rgb");
        assert_eq!(cam("/rigcal/depth/image_raw"), "depth");
        assert_eq!(cam("/rigcal/ir_left/image_raw/compressed"), "ir_left");
        assert_eq!(Topic::parse("/rigcal/odom"), Some(Ok(Topic::Poses)));
        assert_eq!(Topic::parse("/rigcal/lift/state"), Some(Ok(Topic::Lift)));
        assert_eq!(Topic::parse("/rigcal//ack"), Some(Ok(Topic::Ack)));
        for foreign in [
            "/camera/color/image_raw",
            "/rigcal/rgb/points",
            "/rigcal",
            "/tf",
        ] {
            assert_eq!(Topic::parse(foreign), None, "{foreign}");
        }
        for bad in [
            "/rigcal/RGB/image_raw",
            "/rigcal/a/b/corners",
            "/rigcal//image_raw",
        ] {
            let e = Topic::parse(bad).unwrap().unwrap_err();
            assert_eq!(e.topic, bad);
            assert!(e.to_string().contains("not a camera id"), "{e}");
        }
        assert!(Topic::Poses.accepts("geometry_msgs/msg/PoseStamped"));
        assert!(!Topic::Lift.accepts("nav_msgs/msg/Odometry"));
    }
}

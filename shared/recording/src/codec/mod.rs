//! The wire types as ROS 2 messages: topics, `ros2msg` schemas and CDR,
//! without any container format.
//!
//! Contract: [`encode`] turns each pipeline wire value into the topic,
//! schema, sequence number, stamp and CDR bytes it has in a recording (and
//! would have on a ROS 2 network); [`decode`] turns such a message back
//! into the same value. `docs/recording.md` is the specification, field by
//! field.
//!
//! Key design decision: this module needs neither MCAP nor any I/O, so a
//! ROS 2 bridge (over zenoh, say) links `rigcal-recording` with
//! `default-features = false` and speaks exactly the recording's format.
//!
//! ```
//! use rigcal_messages::*;
//! use rigcal_recording::codec::{decode, encode, Topic};
//! let h = FrameHeader::new(4, 5, CameraId::new("rgb").unwrap(), 2, 1, PixelFormat::Gray8);
//! let m = encode::encode_frame(&h, &[1, 2]).unwrap();
//! assert_eq!(m.topic, "/rigcal/rgb/image_raw");
//! let topic = Topic::parse(&m.topic).unwrap().unwrap();
//! let back = decode::decode(&topic, m.schema.name, m.sequence, &m.cdr).unwrap();
//! assert!(matches!(back, Some(rigcal_recording::ReplayItem::Frame { header, .. }) if header == h));
//! ```

pub mod cdr;
pub mod decode;
pub mod encode;
pub mod foreign;
mod item;
pub mod pose;
pub mod schemas;
mod topic;

pub use item::{ros_distortion_model, CameraInfo, ReplayItem, TransformStamped};
pub use topic::{Topic, TopicError, DEPTH_CAMERA, POSE_STAMPED_SCHEMA_NAME};

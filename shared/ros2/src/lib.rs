//! ROS 2 over zenoh, compatible with rmw_zenoh (ROS 2 Jazzy and later):
//! what rigcal's robot-facing nodes need to be ROS 2 nodes without a ROS 2
//! installation.
//!
//! Contract: [`names`] builds rmw_zenoh's key expressions
//! (`<domain>/<topic>/<dds type>/<type hash>`) and liveliness tokens (so
//! `ros2 topic list` shows our topics); [`attachment`] is its 33-byte
//! per-message attachment; [`type_hashes`] the RIHS01 hashes, Jazzy's by
//! default and overridable from config; [`session`] the zenoh session of a
//! node's `params.zenoh` (endpoints, scouting off, TLS and access control
//! passed through); [`messages`] the CDR of Odometry,
//! PoseWithCovarianceStamped, PoseStamped, CameraInfo and TFMessage;
//! [`node`] a node with publishers (latched or not) and subscribers;
//! [`results`] a finished result as CameraInfo and `/tf_static`.
//!
//! Key design decision: this is the only library that links zenoh, and
//! only exec-only nodes (`rigcal-odometry`, `rigcal-ros2-publisher`,
//! `rigcal-zenoh-bridge`, `rigcal-ros2-publish`) link it, so building
//! `rigcal` compiles no zenoh. Payloads are the recording crate's CDR, so a
//! message on the network is byte for byte the one in a recording.

pub mod attachment;
pub mod messages;
pub mod names;
pub mod node;
pub mod node_error;
pub mod results;
pub mod session;
pub mod type_hashes;

pub use node::{
    GraphEvent, PublisherWatch, Received, Ros2Error, Ros2Node, Ros2Publisher, Ros2Subscriber,
};
pub use node_error::ZenohNodeError;
pub use type_hashes::TypeHashes;

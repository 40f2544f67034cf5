//! Recordings of the pipeline's messages: MCAP files of ROS 2 messages
//! (`ros2msg` schemas, CDR), so that Foxglove and `ros2 bag` open them,
//! and an independent tool can write them from `docs/recording.md` alone.
//!
//! Contract: frames are `sensor_msgs/msg/Image` (or, for encoded camera
//! images, `sensor_msgs/msg/CompressedImage`), poses `nav_msgs/msg/Odometry`,
//! corners, lift states, commands, acknowledgements and results
//! `rigcal_msgs/msg/*`, on the topics of [`codec::Topic`]; the topic names
//! the camera. The MCAP `sequence` of a message is its sequence number in
//! its stream, the log time its stamp. A metadata record named `rigcal`
//! holds the `pipeline.toml` that made the recording. [`read_recording`]
//! turns a file back into the same wire values; a truncated or corrupt
//! file yields every message before the damage and says where it stopped,
//! and a file that breaks the contract is an error that names what.
//!
//! Modules:
//! * [`codec`]: topics, schemas, CDR, and the encoding and decoding of
//!   every wire type. No MCAP, no I/O: what a ROS 2 bridge needs.
//! * `writer` ([`RecordingWriter`]) and `reader` ([`open_recording`],
//!   [`read_summary`], [`read_recording`]): the MCAP files, behind the
//!   default-on cargo feature `mcap`. `default-features = false` builds the
//!   codec alone.
//!
//! Key design decision: the writer writes unchunked, uncompressed MCAP (a
//! killed recorder leaves a file whose every complete record reads); the
//! reader also reads what other writers make by default (zstd or lz4
//! chunks, metadata anywhere), and refuses what it cannot read correctly
//! instead of guessing.
//!
//! The writer's module example shows a round trip; [`codec`]'s shows one
//! message without a file.

pub mod codec;
#[cfg(feature = "mcap")]
mod error;
#[cfg(feature = "mcap")]
mod reader;
#[cfg(feature = "mcap")]
mod writer;

pub use codec::cdr;
pub use codec::foreign::{MappedStream, TopicMap, TopicMapError};
pub use codec::schemas::*;
pub use codec::{ros_distortion_model, CameraInfo, ReplayItem, TransformStamped};
#[cfg(feature = "mcap")]
pub use error::RecordingError;
#[cfg(feature = "mcap")]
pub use reader::{
    open_recording, open_recording_mapped, read_recording, read_recording_mapped, read_summary,
    read_summary_mapped, session_recording, Recording, RecordingInfo, RecordingStream,
    RecordingSummary, MAX_RECORD_BYTES, SESSION_RECORDING,
};
#[cfg(feature = "mcap")]
pub use writer::{RecordingWriter, METADATA_NAME, METADATA_PIPELINE};

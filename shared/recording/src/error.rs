//! What can go wrong with a recording file. Every variant names the file.

use std::path::PathBuf;

use crate::codec::decode::DecodeError;
use crate::codec::TopicError;

/// A recording could not be written, or breaks the recording contract
/// (`docs/recording.md`). Damage (a truncated or corrupt file) is not an
/// error: reading stops there and says where.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file is not there.
    #[error("recording {path} does not exist")]
    Missing {
        /// The recording.
        path: PathBuf,
    },
    /// The file cannot be opened or read.
    #[error("cannot read recording {path}: {source}")]
    Read {
        /// The recording.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Writing failed.
    #[error("cannot write recording {path}: {what}")]
    Write {
        /// The recording.
        path: PathBuf,
        /// What failed.
        what: String,
    },
    /// The file does not start like an MCAP file.
    #[error("{path} is not an MCAP recording: {what}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Why not.
        what: String,
    },
    /// A rigcal topic carries another schema, or another message encoding
    /// than CDR.
    #[error("{path}: topic {topic} has schema {schema:?} ({encoding}), but rigcal expects {expected:?} (cdr) there")]
    WrongSchema {
        /// The recording.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The schema found.
        schema: String,
        /// The schema's encoding found.
        encoding: String,
        /// The schema rigcal expects.
        expected: &'static str,
    },
    /// A mapped topic of a bag carries a type its stream cannot take (an
    /// odometry topic mapped to a camera, say).
    #[error("{path}: topic {topic} is mapped to {target}, but carries {schema:?} ({encoding}); {target} takes {expected} (cdr)")]
    MappedSchema {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// What the map makes of it (`camera `rgb``, `the odom pose stream`).
        target: String,
        /// The schema found.
        schema: String,
        /// The schema's and the messages' encodings found.
        encoding: String,
        /// The schemas the stream takes.
        expected: &'static str,
    },
    /// Not one message on a topic the topic map names.
    #[error("{path} holds no message on the mapped topics ({mapped}); its topics: {found}")]
    NoMappedTopics {
        /// The bag.
        path: PathBuf,
        /// The topics the map reads.
        mapped: String,
        /// The topics found.
        found: String,
    },
    /// A topic the topic map names has no message in the bag (a typo in
    /// the map, or a topic the robot did not record).
    #[error("{path}: the topic map names {topic} (as {target}), but the bag has no message on it; its topics: {found}")]
    MappedTopicMissing {
        /// The bag.
        path: PathBuf,
        /// The mapped topic.
        topic: String,
        /// What the map makes of it.
        target: String,
        /// The topics with messages.
        found: String,
    },
    /// Not one message on a topic rigcal reads.
    #[error("{path} holds no rigcal topics (found: {found})")]
    NoRigcalTopics {
        /// The recording.
        path: PathBuf,
        /// The topics found, with their schemas.
        found: String,
    },
    /// A `/rigcal/` camera topic that names no valid camera.
    #[error("{path}: {source}")]
    BadTopic {
        /// The recording.
        path: PathBuf,
        /// The topic and its camera segment.
        source: TopicError,
    },
    /// Chunks compressed in a way this build cannot decompress.
    #[error("{path}: its chunks are compressed with {compression:?}, which rigcal cannot read (it reads zstd, lz4 and uncompressed chunks)")]
    UnsupportedCompression {
        /// The recording.
        path: PathBuf,
        /// The chunk compression named in the file.
        compression: String,
    },
    /// A well-formed message that breaks the contract (see
    /// [`DecodeError`]).
    #[error("{path}: message {message} on {topic} (log time {log_time_ns} ns): {source}")]
    Contract {
        /// The recording.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's position among all messages of the file, from 1.
        message: u64,
        /// Its MCAP log time.
        log_time_ns: u64,
        /// What is wrong with it.
        source: DecodeError,
    },
    /// A stream's sequence numbers repeat or go back.
    #[error("{path}: message {message} on {stream} (log time {log_time_ns} ns) has sequence number {sequence}, but the one before it on that stream had {previous}; each stream numbers its messages in increasing order (docs/recording.md, \"Sequence numbers\")")]
    Sequence {
        /// The recording.
        path: PathBuf,
        /// The stream: the topic, and for poses the frame.
        stream: String,
        /// The message's position among all messages of the file, from 1.
        message: u64,
        /// Its MCAP log time.
        log_time_ns: u64,
        /// Its sequence number (its identity in the stream).
        sequence: u64,
        /// The previous sequence number of the stream.
        previous: u64,
    },
}

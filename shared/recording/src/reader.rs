//! Reading recordings: MCAP files of rigcal's topics, streamed, checked
//! against the recording contract (`docs/recording.md`).
//!
//! Contract: [`open_recording`] gives what the recording says about itself
//! (its `rigcal` metadata record, wherever it stands in the file) and a
//! [`RecordingStream`] of its messages in file order, as wire values. The
//! stream
//! * names the camera of a frame or corners message by its topic;
//! * reads uncompressed, zstd and lz4 chunks, and refuses any other
//!   compression, naming it;
//! * keeps every intake stream's sequence numbers increasing: a message
//!   identical to the one before it on its stream (a lockstep resend that a
//!   recorder caught) is dropped, any other repeat or step back is an
//!   error naming the stream and the message;
//! * ends at damage (a truncated or corrupt file) and says where, after
//!   yielding every message before it.
//!
//! With a [`TopicMap`] ([`open_recording_mapped`], [`read_summary_mapped`])
//! a bag recorded elsewhere is read instead: only the mapped topics (and
//! `/tf` for a pose stream the map does not name), as
//! [`codec::foreign`](crate::codec::foreign) describes; each stream is
//! numbered in file order, since bags carry no sequence numbers.
//!
//! Key design decision: the reader fails loudly rather than guess. A file
//! that breaks the contract gives an error item that names the file, the
//! topic and the message; only damage, which a killed recorder leaves, is
//! survived.

use std::collections::{BTreeMap, VecDeque};
use std::hash::{DefaultHasher, Hash, Hasher};
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, Metadata, MetadataIndex, Record};

use crate::codec::decode::{decode, decode_tf_message, DecodeError};
use crate::codec::foreign::{self, MappedStream, TfPoses, TopicMap, TF_TOPIC};
use crate::codec::schemas::TF_MESSAGE;
use crate::codec::{ReplayItem, Topic};
use crate::writer::{METADATA_NAME, METADATA_PIPELINE};
use crate::RecordingError;

/// A recording read back.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Every message, in file order.
    pub items: Vec<ReplayItem>,
    /// The `pipeline.toml` that made it, if the recording says.
    pub pipeline_toml: Option<String>,
    /// Every key of its `rigcal` metadata records.
    pub metadata: BTreeMap<String, String>,
    /// Where reading stopped early, for a truncated or corrupt file.
    pub damage: Option<String>,
    /// Topics that were skipped because rigcal does not use them.
    pub ignored_topics: Vec<String>,
}

/// What a finished recording's summary section says about its messages,
/// read from the end of the file without reading the messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    /// Messages on the topics rigcal reads (what [`open_recording`]'s
    /// stream yields for an undamaged file, resends included).
    pub messages: u64,
    /// Topics with messages, and each one's message count.
    pub topics: BTreeMap<String, u64>,
}

/// What a recording says about itself (its `rigcal` metadata records).
#[derive(Debug, Clone, Default)]
pub struct RecordingInfo {
    /// The `pipeline.toml` that made it, if the recording says.
    pub pipeline_toml: Option<String>,
    /// Every key of its `rigcal` metadata records (a later record's value
    /// wins).
    pub metadata: BTreeMap<String, String>,
}

/// The longest record a recording may hold (an 8K RGB frame is 100 MB).
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// The file name of a session folder's recording.
pub const SESSION_RECORDING: &str = "session.mcap";

/// The recording of a session folder (`rigcal synth session --out DIR`
/// writes `DIR/session.mcap`); `None` for anything else.
pub fn session_recording(path: &Path) -> Option<PathBuf> {
    let p = path.join(SESSION_RECORDING);
    (path.is_dir() && p.is_file()).then_some(p)
}

/// Opens `path`, checked to exist and to start with the MCAP magic bytes:
/// the file, positioned at its start, and its length.
fn open_mcap(path: &Path) -> Result<(std::fs::File, u64), RecordingError> {
    if !path.exists() {
        return Err(RecordingError::Missing {
            path: path.to_path_buf(),
        });
    }
    let read_err = |source| RecordingError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(read_err)?;
    let size = file.metadata().map_err(read_err)?.len();
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || magic != *mcap::MAGIC {
        return Err(RecordingError::NotMcap {
            path: path.to_path_buf(),
            what: "it does not start with the MCAP magic bytes".into(),
        });
    }
    file.rewind().map_err(read_err)?;
    Ok((file, size))
}

/// The summary section, `None` when the file has none that reads (not
/// finished, or its end is damaged).
fn load_summary(file: &mut std::fs::File, size: u64) -> Option<mcap::Summary> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(size.min(MAX_RECORD_BYTES) as usize),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let k = file.read(reader.insert(n)).ok()?;
                reader.notify_read(k);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let p = file.seek(to).ok()?;
                reader.notify_seeked(p);
            }
        }
    }
    reader.finish()
}

/// The rigcal topic `topic` is, checked: `Ok(None)` for a topic rigcal
/// does not read; an error for a `/rigcal/` camera topic naming no camera,
/// or a rigcal topic of another schema or message encoding than CDR.
fn check_topic(
    path: &Path,
    topic: &str,
    schema: &str,
    schema_encoding: &str,
    message_encoding: &str,
) -> Result<Option<Topic>, RecordingError> {
    let parsed = match Topic::parse(topic) {
        None => return Ok(None),
        Some(Err(source)) => {
            return Err(RecordingError::BadTopic {
                path: path.to_path_buf(),
                source,
            })
        }
        Some(Ok(t)) => t,
    };
    if parsed.accepts(schema) && message_encoding == "cdr" {
        return Ok(Some(parsed));
    }
    Err(RecordingError::WrongSchema {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        schema: schema.to_string(),
        encoding: schema_encoding.to_string(),
        expected: parsed.schema().name,
    })
}

/// What a bag's topic is under `map`: `Ok(None)` for a topic it does not
/// read; an error for a mapped topic of a schema its stream cannot take, or
/// of another message encoding than CDR.
fn check_mapped_topic(
    path: &Path,
    map: &TopicMap,
    topic: &str,
    schema: &str,
    schema_encoding: &str,
    message_encoding: &str,
) -> Result<Option<Mapped>, RecordingError> {
    let mapped = match map.get(topic) {
        Some(stream) => Mapped::Stream(stream),
        None if topic == TF_TOPIC && map.reads_tf() => Mapped::Tf,
        None => return Ok(None),
    };
    let ok = match mapped {
        Mapped::Stream(stream) => foreign::accepts(stream, schema),
        Mapped::Tf => schema == TF_MESSAGE.name,
    };
    if ok && message_encoding == "cdr" {
        return Ok(Some(mapped));
    }
    let target = target_name(mapped);
    let expected = match mapped {
        Mapped::Stream(stream) => foreign::expected_schemas(stream),
        Mapped::Tf => TF_MESSAGE.name,
    };
    Err(RecordingError::MappedSchema {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        target,
        schema: schema.to_string(),
        encoding: format!("{schema_encoding}, messages {message_encoding}"),
        expected,
    })
}

/// What the map makes of a topic, for error messages (`camera `rgb``,
/// `the odom pose stream`).
fn target_name(mapped: Mapped) -> String {
    match mapped {
        Mapped::Stream(MappedStream::Camera(c)) => format!("camera `{c}`"),
        Mapped::Stream(MappedStream::Poses(f)) => format!("the {f:?} pose stream").to_lowercase(),
        Mapped::Tf => "the base pose (read from /tf)".to_string(),
    }
}

/// The first topic `map` names that has no message in the bag (`seen`: the
/// topics with messages), as the error naming it.
fn missing_mapped_topic<'a>(
    path: &Path,
    map: &TopicMap,
    seen: impl Iterator<Item = &'a String> + Clone,
) -> Option<RecordingError> {
    let (topic, stream) = map.entries().find(|(t, _)| !seen.clone().any(|s| s == t))?;
    Some(RecordingError::MappedTopicMissing {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        target: target_name(Mapped::Stream(stream)),
        found: seen.cloned().collect::<Vec<_>>().join(", "),
    })
}

/// What a bag's topic is read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mapped {
    /// A mapped camera or pose stream.
    Stream(MappedStream),
    /// `/tf`, for the pose streams the map does not name.
    Tf,
}

fn no_mapped_topics<'a>(
    path: &Path,
    map: &TopicMap,
    found: impl Iterator<Item = &'a String>,
) -> RecordingError {
    let mut mapped: Vec<&str> = map.entries().map(|(t, _)| t).collect();
    if map.reads_tf() {
        mapped.push(TF_TOPIC);
    }
    RecordingError::NoMappedTopics {
        path: path.to_path_buf(),
        mapped: mapped.join(", "),
        found: found.cloned().collect::<Vec<_>>().join(", "),
    }
}

/// True for the topics whose messages the stream yields.
fn is_read(topic: &Topic) -> bool {
    !matches!(topic, Topic::CameraInfo { .. })
}

/// The summary of a recording, checked as [`open_recording`]'s stream
/// checks each topic (a rigcal topic of another schema, a camera topic
/// naming no camera, or no rigcal topic at all, is an error). `Ok(None)`
/// for a file without a readable summary: a recording that was not
/// finished (a recorder killed mid-write) or whose end is damaged; only
/// reading it says what it holds.
pub fn read_summary(path: &Path) -> Result<Option<RecordingSummary>, RecordingError> {
    read_summary_mapped(path, &TopicMap::default())
}

/// [`read_summary`] of a bag read through `map` (an empty map: exactly
/// [`read_summary`]): `messages` counts the mapped topics' messages and,
/// when `/tf` is read, its messages too (each gives zero or more poses, so
/// then the count is only an estimate).
pub fn read_summary_mapped(
    path: &Path,
    map: &TopicMap,
) -> Result<Option<RecordingSummary>, RecordingError> {
    let (mut file, size) = open_mcap(path)?;
    let Some(summary) = load_summary(&mut file, size) else {
        return Ok(None);
    };
    let Some(stats) = &summary.stats else {
        return Ok(None);
    };
    let mut out = RecordingSummary {
        messages: 0,
        topics: BTreeMap::new(),
    };
    let mut rigcal_topic = false;
    for (id, channel) in &summary.channels {
        let count = stats.channel_message_counts.get(id).copied().unwrap_or(0);
        if count == 0 {
            continue;
        }
        let (schema, encoding) = channel
            .schema
            .as_ref()
            .map(|s| (s.name.as_str(), s.encoding.as_str()))
            .unwrap_or_default();
        let read = if map.is_empty() {
            let topic = check_topic(
                path,
                &channel.topic,
                schema,
                encoding,
                &channel.message_encoding,
            )?;
            topic.as_ref().is_some_and(is_read)
        } else {
            check_mapped_topic(
                path,
                map,
                &channel.topic,
                schema,
                encoding,
                &channel.message_encoding,
            )?
            .is_some()
        };
        if read {
            // Saturating: the counts are the file's word, and may be corrupt.
            out.messages = out.messages.saturating_add(count);
            rigcal_topic = true;
        }
        let n = out.topics.entry(channel.topic.clone()).or_default();
        *n = n.saturating_add(count);
    }
    if !rigcal_topic && !out.topics.is_empty() {
        if !map.is_empty() {
            return Err(no_mapped_topics(path, map, out.topics.keys()));
        }
        let found = summary
            .channels
            .values()
            .map(|c| {
                let schema = c.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
                format!("{} ({schema})", c.topic)
            })
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect::<Vec<_>>()
            .join(", ");
        return Err(RecordingError::NoRigcalTopics {
            path: path.to_path_buf(),
            found,
        });
    }
    if let Some(e) = missing_mapped_topic(path, map, out.topics.keys()) {
        return Err(e);
    }
    Ok(Some(out))
}

/// Reads a whole recording into memory (tests and small files; replay and
/// the session solve stream with [`open_recording`]). Truncation or
/// corruption ends the read with [`Recording::damage`] set; a file that is
/// not MCAP at all, or breaks the contract, is an error.
pub fn read_recording(path: &Path) -> Result<Recording, RecordingError> {
    read_recording_mapped(path, &TopicMap::default())
}

/// [`read_recording`] of a bag read through `map` (see
/// [`open_recording_mapped`]).
pub fn read_recording_mapped(path: &Path, map: &TopicMap) -> Result<Recording, RecordingError> {
    let (info, mut stream) = open_recording_mapped(path, map)?;
    let mut rec = Recording {
        pipeline_toml: info.pipeline_toml,
        metadata: info.metadata,
        ..Recording::default()
    };
    for item in stream.by_ref() {
        rec.items.push(item?);
    }
    rec.damage = stream.damage().map(str::to_string);
    rec.ignored_topics = stream.ignored_topics().to_vec();
    Ok(rec)
}

/// Opens a recording for streaming: its metadata, and the messages one at
/// a time, read from the file as they are needed (a recording of hours of
/// images never has to fit in memory).
pub fn open_recording(path: &Path) -> Result<(RecordingInfo, RecordingStream), RecordingError> {
    open_recording_mapped(path, &TopicMap::default())
}

/// [`open_recording`] of a bag recorded elsewhere, read through `map` (see
/// [`codec::foreign`](crate::codec::foreign)); an empty map reads the
/// `/rigcal/` topics exactly as [`open_recording`] does.
pub fn open_recording_mapped(
    path: &Path,
    map: &TopicMap,
) -> Result<(RecordingInfo, RecordingStream), RecordingError> {
    let (mut head, size) = open_mcap(path)?;
    // No record is longer than the file, or than the largest chunk
    // decompresses to: a corrupt length field then ends the read as damage
    // instead of asking for terabytes.
    let walk = walk_records(&mut head, size, size.min(MAX_RECORD_BYTES) as usize);
    let limit = size.max(walk.largest_chunk).min(MAX_RECORD_BYTES) as usize;
    let info = read_info(&mut head, size, limit, walk.metadata);
    let file = std::fs::File::open(path).map_err(|source| RecordingError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let body = BufReader::with_capacity(1 << 20, file);
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_record_length_limit(limit);
    Ok((
        info,
        RecordingStream {
            path: path.to_path_buf(),
            reader: mcap::io::MessageReader::new_with_options(body, options),
            topics_seen: BTreeMap::new(),
            ignored_topics: Vec::new(),
            sequences: BTreeMap::new(),
            resends: 0,
            last: None,
            count: 0,
            items: 0,
            damage: None,
            done: false,
            tf: map.reads_tf().then(|| TfPoses::new(map)),
            map: map.clone(),
            next_seq: BTreeMap::new(),
            pending: VecDeque::new(),
        },
    ))
}

/// The `rigcal` metadata records, wherever they stand: through the summary
/// section's metadata index when the file has one, else those the walk of
/// the data section found (`walked`).
fn read_info(
    file: &mut std::fs::File,
    size: u64,
    limit: usize,
    walked: Vec<Metadata>,
) -> RecordingInfo {
    let by_index = load_summary(file, size)
        .filter(|s| !s.metadata_indexes.is_empty())
        .and_then(|s| metadata_by_index(file, &s.metadata_indexes, size, limit));
    let records = by_index.unwrap_or(walked);
    let mut info = RecordingInfo::default();
    for m in records.into_iter().filter(|m| m.name == METADATA_NAME) {
        info.metadata.extend(m.metadata);
    }
    info.pipeline_toml = info.metadata.get(METADATA_PIPELINE).cloned();
    info
}

/// The metadata records the index points at; `None` when an index entry
/// does not point at a metadata record (the index is not to be trusted:
/// walk instead).
fn metadata_by_index(
    file: &mut std::fs::File,
    indexes: &[MetadataIndex],
    size: u64,
    limit: usize,
) -> Option<Vec<Metadata>> {
    let mut out = Vec::new();
    for index in indexes.iter().filter(|i| i.name == METADATA_NAME) {
        let end = index.offset.checked_add(index.length)?;
        if index.length < 9 || end > size || index.length - 9 > limit as u64 {
            return None;
        }
        let mut record = vec![0u8; index.length as usize];
        file.seek(SeekFrom::Start(index.offset)).ok()?;
        file.read_exact(&mut record).ok()?;
        let length = u64::from_le_bytes(record[1..9].try_into().ok()?);
        if record[0] != op::METADATA || length != index.length - 9 {
            return None;
        }
        match mcap::parse_record(op::METADATA, &record[9..]) {
            Ok(Record::Metadata(m)) => out.push(m),
            _ => return None,
        }
    }
    Some(out)
}

/// What a walk over the data section's records found.
#[derive(Debug, Default)]
struct Walk {
    /// Every metadata record (MCAP keeps them outside chunks).
    metadata: Vec<Metadata>,
    /// The largest `uncompressed_size` of a chunk, bytes: a record inside
    /// a compressed chunk may be longer than the whole file.
    largest_chunk: u64,
}

/// Reads each record's opcode and length and seeks past all but metadata
/// records and the start of chunk headers. Stops at the data end, the
/// footer, or anything that does not fit the file (damage: what was found
/// before it is kept).
fn walk_records(file: &mut std::fs::File, size: u64, limit: usize) -> Walk {
    let mut out = Walk::default();
    let mut r = BufReader::with_capacity(1 << 16, file);
    if r.seek(SeekFrom::Start(mcap::MAGIC.len() as u64)).is_err() {
        return out;
    }
    let mut pos = mcap::MAGIC.len() as u64;
    loop {
        let mut head = [0u8; 9];
        if r.read_exact(&mut head).is_err() {
            break;
        }
        let opcode = head[0];
        let length = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        if opcode == op::DATA_END || opcode == op::FOOTER {
            break;
        }
        let Some(end) = (pos + 9).checked_add(length).filter(|&e| e <= size) else {
            break;
        };
        if opcode == op::METADATA {
            if length > limit as u64 {
                break;
            }
            let mut body = vec![0u8; length as usize];
            if r.read_exact(&mut body).is_err() {
                break;
            }
            if let Ok(Record::Metadata(m)) = mcap::parse_record(opcode, &body) {
                out.metadata.push(m);
            }
        } else if opcode == op::CHUNK && length >= 24 {
            // message_start_time, message_end_time, uncompressed_size.
            let mut head = [0u8; 24];
            if r.read_exact(&mut head).is_err() || r.seek_relative(length as i64 - 24).is_err() {
                break;
            }
            let uncompressed = u64::from_le_bytes(head[16..].try_into().expect("8 bytes"));
            out.largest_chunk = out.largest_chunk.max(uncompressed);
        } else if r.seek_relative(length as i64).is_err() {
            break;
        }
        pos = end;
    }
    out
}

/// The last message of an intake stream: its sequence number and a hash of
/// its bytes (to tell a resend from a repeat).
#[derive(Debug, Clone, Copy)]
struct LastOfStream {
    sequence: u64,
    hash: u64,
}

/// The stream a message belongs to, for its sequence numbers: its topic,
/// and for poses also the frame (localization and odometry are numbered
/// apart on the one topic).
fn stream_of(topic: &str, item: &ReplayItem) -> String {
    match item {
        ReplayItem::Pose(p) => match p.frame() {
            Ok(rigcal_messages::PoseFrame::Map) => format!("{topic} (map poses)"),
            _ => format!("{topic} (odom poses)"),
        },
        _ => topic.to_string(),
    }
}

fn hash_of(data: &[u8]) -> u64 {
    let mut h = DefaultHasher::new();
    data.hash(&mut h);
    h.finish()
}

/// The messages of a recording, decoded one at a time in file order. Ends
/// at the first damage ([`RecordingStream::damage`] says where), or with
/// an error item for a file that breaks the contract (see the module docs).
pub struct RecordingStream {
    path: PathBuf,
    reader: mcap::io::MessageReader<BufReader<std::fs::File>>,
    topics_seen: BTreeMap<String, String>,
    ignored_topics: Vec<String>,
    sequences: BTreeMap<String, LastOfStream>,
    resends: u64,
    last: Option<(String, u64)>,
    count: u64,
    items: u64,
    damage: Option<String>,
    done: bool,
    /// The topic map (empty: a rigcal recording).
    map: TopicMap,
    /// `/tf` poses, when the map reads `/tf`.
    tf: Option<TfPoses>,
    /// Mapped streams: the next sequence number of each topic.
    next_seq: BTreeMap<String, u64>,
    /// Poses of a `/tf` message not yet yielded.
    pending: VecDeque<ReplayItem>,
}

impl RecordingStream {
    /// Where reading stopped early, for a truncated or corrupt file (set
    /// once the stream has ended).
    pub fn damage(&self) -> Option<&str> {
        self.damage.as_deref()
    }

    /// Topics skipped because rigcal does not use them.
    pub fn ignored_topics(&self) -> &[String] {
        &self.ignored_topics
    }

    /// For a bag read through a topic map, once the stream has ended
    /// without damage: the error naming the first mapped topic the bag
    /// carried no message on. (A finished bag's summary already says so up
    /// front, in [`read_summary_mapped`]; this is for one without a
    /// summary.)
    pub fn missing_mapped_topic(&self) -> Option<RecordingError> {
        if !self.done || self.damage.is_some() {
            return None;
        }
        missing_mapped_topic(&self.path, &self.map, self.topics_seen.keys())
    }

    /// Messages dropped so far as resends: identical to the message before
    /// them on their stream.
    pub fn dropped_resends(&self) -> u64 {
        self.resends
    }

    fn fail(&mut self, e: RecordingError) -> Option<Result<ReplayItem, RecordingError>> {
        self.done = true;
        Some(Err(e))
    }

    /// `Ok(true)`: a new message of its stream; `Ok(false)`: a resend.
    fn check_sequence(
        &mut self,
        topic: &str,
        item: &ReplayItem,
        data: &[u8],
        log_time_ns: u64,
    ) -> Result<bool, RecordingError> {
        let stream = stream_of(topic, item);
        let now = LastOfStream {
            sequence: item.seq(),
            hash: hash_of(data),
        };
        match self.sequences.get(&stream) {
            Some(last) if now.sequence == last.sequence && now.hash == last.hash => Ok(false),
            Some(last) if now.sequence <= last.sequence => Err(RecordingError::Sequence {
                path: self.path.clone(),
                stream,
                message: self.count,
                log_time_ns,
                sequence: now.sequence,
                previous: last.sequence,
            }),
            _ => {
                self.sequences.insert(stream, now);
                Ok(true)
            }
        }
    }
}

impl RecordingStream {
    /// One message of a bag read through the map: `None` when it yields
    /// nothing (an unmapped topic, a `/tf` message without base poses) or
    /// the stream ended at damage.
    fn next_mapped(
        &mut self,
        topic: &str,
        schema: &str,
        encoding: &str,
        message: &mcap::Message<'_>,
    ) -> Option<Result<ReplayItem, RecordingError>> {
        let mapped = match check_mapped_topic(
            &self.path,
            &self.map,
            topic,
            schema,
            encoding,
            &message.channel.message_encoding,
        ) {
            Ok(Some(m)) => m,
            Ok(None) => {
                if !self.ignored_topics.iter().any(|t| t == topic) {
                    self.ignored_topics.push(topic.to_string());
                }
                return None;
            }
            Err(e) => return self.fail(e),
        };
        self.last = Some((topic.to_string(), message.log_time));
        let decoded = match mapped {
            Mapped::Stream(stream) => {
                let n = self.next_seq.entry(topic.to_string()).or_insert(0);
                let seq = *n;
                *n += 1;
                foreign::decode_mapped(stream, schema, seq, &message.data).map(|i| vec![i])
            }
            Mapped::Tf => decode_tf_message(&message.data).map(|transforms| {
                let tf = self.tf.as_mut().expect("the map reads /tf");
                tf.poses(&transforms)
                    .into_iter()
                    .map(ReplayItem::Pose)
                    .collect()
            }),
        };
        match decoded {
            Ok(items) => {
                self.items += items.len() as u64;
                self.pending.extend(items);
                self.pending.pop_front().map(Ok)
            }
            Err(DecodeError::Malformed(e)) => {
                self.done = true;
                self.damage = Some(format!(
                    "message {} on {topic} at log time {} ns is corrupt: {e}",
                    self.count, message.log_time
                ));
                None
            }
            Err(source) => {
                let path = self.path.clone();
                self.fail(RecordingError::Contract {
                    path,
                    topic: topic.to_string(),
                    message: self.count,
                    log_time_ns: message.log_time,
                    source,
                })
            }
        }
    }
}

impl Iterator for RecordingStream {
    type Item = Result<ReplayItem, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(item) = self.pending.pop_front() {
            return Some(Ok(item));
        }
        while !self.done {
            let message = match self.reader.next() {
                Some(Ok(m)) => m,
                Some(Err(mcap::McapError::UnsupportedCompression(compression))) => {
                    let path = self.path.clone();
                    return self.fail(RecordingError::UnsupportedCompression { path, compression });
                }
                Some(Err(e)) => {
                    self.done = true;
                    self.damage = Some(match &self.last {
                        Some((topic, t)) => format!(
                            "stopped after message {} ({topic} at log time {t} ns): {e}",
                            self.count
                        ),
                        None => format!("stopped before the first message: {e}"),
                    });
                    return None;
                }
                None => {
                    self.done = true;
                    if self.items == 0 && !self.map.is_empty() {
                        let path = self.path.clone();
                        let e = no_mapped_topics(&path, &self.map, self.topics_seen.keys());
                        return self.fail(e);
                    }
                    if self.items == 0 && !self.topics_seen.is_empty() {
                        let found = self
                            .topics_seen
                            .iter()
                            .map(|(t, s)| format!("{t} ({s})"))
                            .collect::<Vec<_>>()
                            .join(", ");
                        let path = self.path.clone();
                        return self.fail(RecordingError::NoRigcalTopics { path, found });
                    }
                    return None;
                }
            };
            let topic_name = message.channel.topic.clone();
            let (schema, encoding) = message
                .channel
                .schema
                .as_ref()
                .map(|s| (s.name.clone(), s.encoding.clone()))
                .unwrap_or_default();
            self.topics_seen
                .entry(topic_name.clone())
                .or_insert_with(|| schema.clone());
            self.count += 1;
            if !self.map.is_empty() {
                match self.next_mapped(&topic_name, &schema, &encoding, &message) {
                    Some(next) => return Some(next),
                    None => continue,
                }
            }
            let topic = match check_topic(
                &self.path,
                &topic_name,
                &schema,
                &encoding,
                &message.channel.message_encoding,
            ) {
                Ok(t) => t,
                Err(e) => return self.fail(e),
            };
            let decoded = match &topic {
                Some(t) => decode(t, &schema, message.sequence as u64, &message.data),
                None => Ok(None),
            };
            match decoded {
                Ok(Some(item)) => {
                    self.last = Some((topic_name.clone(), message.log_time));
                    if topic.as_ref().is_some_and(Topic::is_intake) {
                        match self.check_sequence(
                            &topic_name,
                            &item,
                            &message.data,
                            message.log_time,
                        ) {
                            Ok(true) => {}
                            Ok(false) => {
                                self.resends += 1;
                                continue;
                            }
                            Err(e) => return self.fail(e),
                        }
                    }
                    self.items += 1;
                    return Some(Ok(item));
                }
                Ok(None) => {
                    if !self.ignored_topics.contains(&topic_name) {
                        self.ignored_topics.push(topic_name.clone());
                    }
                    self.last = Some((topic_name, message.log_time));
                }
                Err(DecodeError::Malformed(e)) => {
                    self.done = true;
                    self.damage = Some(format!(
                        "message {} on {topic_name} at log time {} ns is corrupt: {e}",
                        self.count, message.log_time
                    ));
                    return None;
                }
                Err(source) => {
                    let path = self.path.clone();
                    return self.fail(RecordingError::Contract {
                        path,
                        topic: topic_name,
                        message: self.count,
                        log_time_ns: message.log_time,
                        source,
                    });
                }
            }
        }
        None
    }
}

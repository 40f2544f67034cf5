//! MCAP recordings of the pipeline's messages, with ROS 2 schemas, so that
//! Foxglove and `ros2 bag` open them.
//!
//! Contract: [`RecordingWriter`] writes every wire type as a CDR message
//! with a `ros2msg` schema: frames as `sensor_msgs/msg/Image`, poses as
//! `nav_msgs/msg/Odometry`, corners, lift states, commands, acknowledgements
//! and results as `rigcal_msgs/msg/*`. The MCAP `sequence` of a message is
//! its wire sequence number, the log time its stamp. A metadata record named
//! `rigcal` holds the `pipeline.toml` that made the recording. [`read_recording`]
//! turns a file back into the same wire values; a truncated or corrupt file
//! yields every message before the damage and says where it stopped.
//!
//! Key design decision: messages are written unchunked and uncompressed.
//! A recorder killed mid-write then leaves a file whose every complete
//! record is readable (chunks would lose the whole open chunk), and no C
//! compression library is built.
//!
//! Topics: `/rigcal/<camera>/image_raw`, `/rigcal/<camera>/corners`,
//! `/rigcal/<camera>/calibration`, `/rigcal/<camera>/ack`, `/rigcal/odom`,
//! `/rigcal/lift/state`, `/rigcal/commands`.
//!
//! ```
//! use rigcal_messages::*;
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("r.mcap");
//! let mut w = rigcal_recording::RecordingWriter::create(&path, "[pipeline]\n", "demo").unwrap();
//! let h = FrameHeader::new(0, 5, CameraId::new("left").unwrap(), 2, 2, PixelFormat::Gray8);
//! w.write_frame(&h, &[1, 2, 3, 4]).unwrap();
//! w.finish().unwrap();
//! let r = rigcal_recording::read_recording(&path).unwrap();
//! assert_eq!(r.pipeline_toml.as_deref(), Some("[pipeline]\n"));
//! assert!(r.damage.is_none());
//! assert!(matches!(&r.items[0], rigcal_recording::ReplayItem::Frame { header, pixels } if *header == h && pixels == &[1, 2, 3, 4]));
//! ```

pub mod cdr;
mod schemas;

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use cdr::{CdrError, CdrReader, CdrWriter};
use rigcal_messages::*;

pub use schemas::*;

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("recording {path} does not exist")]
    Missing { path: PathBuf },
    #[error("cannot read recording {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write recording {path}: {what}")]
    Write { path: PathBuf, what: String },
    #[error("{path} is not an MCAP recording: {what}")]
    NotMcap { path: PathBuf, what: String },
    #[error("{path}: topic {topic} has schema {schema:?} ({encoding}), but rigcal expects {expected:?} (cdr) there")]
    WrongSchema {
        path: PathBuf,
        topic: String,
        schema: String,
        encoding: String,
        expected: &'static str,
    },
    #[error("{path} holds no rigcal topics (found: {found})")]
    NoRigcalTopics { path: PathBuf, found: String },
}

/// One message of a recording, as the wire value the pipeline uses.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayItem {
    Frame {
        header: FrameHeader,
        pixels: Vec<u8>,
    },
    Corners(Box<Corners>),
    Pose(Pose),
    Lift(LiftState),
    Command(Command),
    Ack(Ack),
    Result {
        header: ResultHeader,
        document: Vec<u8>,
    },
}

impl ReplayItem {
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::Frame { header, .. } => header.stamp_ns,
            Self::Corners(c) => c.stamp_ns,
            Self::Pose(p) => p.stamp_ns,
            Self::Lift(l) => l.stamp_ns,
            Self::Command(c) => c.stamp_ns,
            Self::Ack(_) => 0,
            Self::Result { header, .. } => header.stamp_ns,
        }
    }
    pub fn seq(&self) -> u64 {
        match self {
            Self::Frame { header, .. } => header.seq,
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
            Self::Corners(c) => Some(c.camera_id.as_str()),
            _ => None,
        }
    }
}

/// A recording read back.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub items: Vec<ReplayItem>,
    /// The `pipeline.toml` that made it, if the recording says.
    pub pipeline_toml: Option<String>,
    pub metadata: BTreeMap<String, String>,
    /// Where reading stopped early, for a truncated or corrupt file.
    pub damage: Option<String>,
    /// Topics that were skipped because rigcal does not use them.
    pub ignored_topics: Vec<String>,
}

/// Writes a recording; channels are added as topics first appear.
pub struct RecordingWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, u16>,
}

fn stamp(w: &mut CdrWriter, ns: u64, frame_id: &str) {
    w.i32((ns / 1_000_000_000) as i32);
    w.u32((ns % 1_000_000_000) as u32);
    w.string(frame_id);
}

impl RecordingWriter {
    /// Creates `path` and writes the `rigcal` metadata record with the
    /// pipeline text.
    pub fn create(
        path: &Path,
        pipeline_toml: &str,
        pipeline_name: &str,
    ) -> Result<Self, RecordingError> {
        let werr = |what: String| RecordingError::Write {
            path: path.to_path_buf(),
            what,
        };
        let file = std::fs::File::create(path).map_err(|e| werr(e.to_string()))?;
        let writer = mcap::WriteOptions::new()
            .use_chunks(false)
            .compression(None)
            .profile("ros2")
            .library(concat!("rigcal-recording ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| werr(e.to_string()))?;
        let mut me = Self {
            path: path.to_path_buf(),
            writer,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
        };
        let metadata = mcap::records::Metadata {
            name: "rigcal".into(),
            metadata: BTreeMap::from([
                ("pipeline.toml".to_string(), pipeline_toml.to_string()),
                ("pipeline_name".to_string(), pipeline_name.to_string()),
                ("format_version".to_string(), "1".to_string()),
            ]),
        };
        me.writer
            .write_metadata(&metadata)
            .map_err(|e| werr(e.to_string()))?;
        Ok(me)
    }

    fn channel(&mut self, topic: &str, schema: &'static RosSchema) -> Result<u16, RecordingError> {
        if let Some(&c) = self.channels.get(topic) {
            return Ok(c);
        }
        let werr = |e: mcap::McapError| RecordingError::Write {
            path: self.path.clone(),
            what: e.to_string(),
        };
        let sid = match self.schemas.get(schema.name) {
            Some(&s) => s,
            None => {
                let s = self
                    .writer
                    .add_schema(schema.name, "ros2msg", schema.text.as_bytes())
                    .map_err(werr)?;
                self.schemas.insert(schema.name, s);
                s
            }
        };
        let werr = |e: mcap::McapError| RecordingError::Write {
            path: self.path.clone(),
            what: e.to_string(),
        };
        let c = self
            .writer
            .add_channel(sid, topic, "cdr", &BTreeMap::new())
            .map_err(werr)?;
        self.channels.insert(topic.to_string(), c);
        Ok(c)
    }

    fn put(
        &mut self,
        topic: &str,
        schema: &'static RosSchema,
        seq: u64,
        stamp_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        let channel_id = self.channel(topic, schema)?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: seq as u32,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| RecordingError::Write {
                path: self.path.clone(),
                what: e.to_string(),
            })
    }

    /// A frame as `sensor_msgs/msg/Image` (end-of-stream markers are not
    /// recorded: the end of the file is the end of the stream).
    pub fn write_frame(&mut self, h: &FrameHeader, pixels: &[u8]) -> Result<(), RecordingError> {
        if h.is_end_of_stream() {
            return Ok(());
        }
        let mut w = CdrWriter::with_capacity(pixels.len() + 64);
        stamp(&mut w, h.stamp_ns, h.camera_id.as_str());
        w.u32(h.height);
        w.u32(h.width);
        w.string(
            h.pixel_format()
                .map(|f| f.ros_encoding())
                .unwrap_or("unknown"),
        );
        w.u8(0);
        w.u32(h.stride);
        w.bytes(pixels);
        let topic = format!("/rigcal/{}/image_raw", h.camera_id);
        self.put(&topic, &IMAGE, h.seq, h.stamp_ns, &w.finish())
    }

    pub fn write_corners(&mut self, c: &Corners) -> Result<(), RecordingError> {
        if c.is_end_of_stream() {
            return Ok(());
        }
        let mut w = CdrWriter::new();
        stamp(&mut w, c.stamp_ns, c.camera_id.as_str());
        w.u64(c.frame_seq);
        w.u32(c.image_width);
        w.u32(c.image_height);
        w.u32(c.board_cols);
        w.u32(c.board_rows);
        w.bool(c.found != 0);
        w.bool(c.partial != 0);
        w.u32(c.count);
        w.f32(c.sharpness);
        let n = (c.board_cols as usize * c.board_rows as usize).min(MAX_CORNERS);
        w.seq_len(n);
        for k in &c.corners[..n] {
            w.f64(k.x);
            w.f64(k.y);
            w.f32(k.quality);
            w.bool(k.valid != 0);
        }
        let topic = format!("/rigcal/{}/corners", c.camera_id);
        self.put(&topic, &CORNERS, c.frame_seq, c.stamp_ns, &w.finish())
    }

    /// A pose as `nav_msgs/msg/Odometry` (zero twist).
    pub fn write_pose(&mut self, p: &Pose) -> Result<(), RecordingError> {
        let mut w = CdrWriter::new();
        let frame = match p.frame() {
            Ok(PoseFrame::Map) => "map",
            Ok(PoseFrame::Odom) => "odom",
            Err(_) => "unknown",
        };
        stamp(&mut w, p.stamp_ns, frame);
        w.string("base_link");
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
        self.put("/rigcal/odom", &ODOMETRY, p.seq, p.stamp_ns, &w.finish())
    }

    pub fn write_lift(&mut self, l: &LiftState) -> Result<(), RecordingError> {
        let mut w = CdrWriter::new();
        stamp(&mut w, l.stamp_ns, "lift");
        w.u64(l.seq);
        w.f64(l.height_mm);
        w.u8(l.motion as u8);
        w.string(l.last_error().unwrap_or(""));
        self.put(
            "/rigcal/lift/state",
            &LIFT_STATE,
            l.seq,
            l.stamp_ns,
            &w.finish(),
        )
    }

    pub fn write_command(&mut self, c: &Command) -> Result<(), RecordingError> {
        let mut w = CdrWriter::new();
        stamp(&mut w, c.stamp_ns, "");
        w.u64(c.seq);
        w.u8(c.kind as u8);
        w.f64(c.lift_height_mm);
        w.u32(c.waypoint);
        w.f64(c.x);
        w.f64(c.y);
        w.f64(c.yaw);
        self.put("/rigcal/commands", &COMMAND, c.seq, c.stamp_ns, &w.finish())
    }

    pub fn write_ack(&mut self, a: &Ack) -> Result<(), RecordingError> {
        let mut w = CdrWriter::new();
        w.string(a.camera_id.as_str());
        w.u64(a.seq);
        w.u32(a.flags);
        let topic = format!("/rigcal/{}/ack", a.camera_id);
        self.put(&topic, &ACK, a.seq, 0, &w.finish())
    }

    pub fn write_result(
        &mut self,
        h: &ResultHeader,
        document: &[u8],
    ) -> Result<(), RecordingError> {
        if h.is_end_of_stream() {
            return Ok(());
        }
        let mut w = CdrWriter::new();
        stamp(&mut w, h.stamp_ns, h.camera_id.as_str());
        w.u64(h.seq);
        w.bool(h.ok != 0);
        w.string(
            h.encoding()
                .map(|e| {
                    if e == ResultEncoding::Json {
                        "json"
                    } else {
                        "cdr"
                    }
                })
                .unwrap_or("?"),
        );
        w.bytes(document);
        let topic = format!("/rigcal/{}/calibration", h.camera_id);
        self.put(&topic, &CALIBRATION_RESULT, h.seq, h.stamp_ns, &w.finish())
    }

    /// Writes the summary and footer. A writer dropped without `finish`
    /// (a killed recorder) leaves a file [`read_recording`] still reads.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|e| RecordingError::Write {
            path: self.path.clone(),
            what: e.to_string(),
        })?;
        Ok(())
    }
}

fn read_stamp(r: &mut CdrReader<'_>) -> Result<(u64, String), CdrError> {
    let sec = r.i32()?;
    let nsec = r.u32()?;
    let frame = r.string()?;
    Ok(((sec.max(0) as u64) * 1_000_000_000 + nsec as u64, frame))
}

fn id(s: &str) -> CameraId {
    CameraId::new(s).unwrap_or_default()
}

fn decode(schema: &str, seq: u64, data: &[u8]) -> Result<Option<ReplayItem>, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(Some(match schema {
        "sensor_msgs/msg/Image" => {
            let (stamp_ns, frame) = read_stamp(&mut r)?;
            let height = r.u32()?;
            let width = r.u32()?;
            let encoding = r.string()?;
            let _big = r.u8()?;
            let step = r.u32()?;
            let pixels = r.bytes()?.to_vec();
            let format = PixelFormat::from_ros_encoding(&encoding).ok_or(CdrError {
                at: 0,
                what: "unsupported image encoding",
            })?;
            let mut header = FrameHeader::new(seq, stamp_ns, id(&frame), width, height, format);
            header.stride = step;
            if pixels.len() < header.payload_len() {
                return Err(CdrError {
                    at: 0,
                    what: "image data shorter than step x height",
                });
            }
            ReplayItem::Frame { header, pixels }
        }
        "rigcal_msgs/msg/Corners" => {
            let (stamp_ns, frame) = read_stamp(&mut r)?;
            let frame_seq = r.u64()?;
            let (iw, ih, cols, rows) = (r.u32()?, r.u32()?, r.u32()?, r.u32()?);
            let h = FrameHeader::new(frame_seq, stamp_ns, id(&frame), iw, ih, PixelFormat::Gray8);
            let mut c = Corners::empty(&h, cols, rows);
            c.found = r.bool()? as u32;
            c.partial = r.bool()? as u32;
            c.count = r.u32()?;
            c.sharpness = r.f32()?;
            let n = r.seq_len(MAX_CORNERS)?;
            for k in c.corners.iter_mut().take(n) {
                k.x = r.f64()?;
                k.y = r.f64()?;
                k.quality = r.f32()?;
                k.valid = r.bool()? as u32;
            }
            ReplayItem::Corners(Box::new(c))
        }
        "nav_msgs/msg/Odometry" | "geometry_msgs/msg/PoseStamped" => {
            let (stamp_ns, frame) = read_stamp(&mut r)?;
            let odom = schema == "nav_msgs/msg/Odometry";
            if odom {
                let _child = r.string()?;
            }
            let mut v = [0.0f64; 7];
            for x in &mut v {
                *x = r.f64()?;
            }
            let mut covariance = [0.0f64; 36];
            if odom {
                for x in &mut covariance {
                    *x = r.f64()?;
                }
            }
            let frame = if frame == "odom" {
                PoseFrame::Odom
            } else {
                PoseFrame::Map
            };
            ReplayItem::Pose(Pose {
                version: Pose::VERSION,
                frame: frame.code(),
                seq,
                stamp_ns,
                position: [v[0], v[1], v[2]],
                orientation_xyzw: [v[3], v[4], v[5], v[6]],
                covariance,
            })
        }
        "rigcal_msgs/msg/LiftState" => {
            let (stamp_ns, _) = read_stamp(&mut r)?;
            let seq = r.u64()?;
            let height_mm = r.f64()?;
            let motion = r.u8()? as u32;
            let err = r.string()?;
            let mut last_error = [0u8; TEXT_CAPACITY];
            let n = err.len().min(TEXT_CAPACITY);
            last_error[..n].copy_from_slice(&err.as_bytes()[..n]);
            ReplayItem::Lift(LiftState {
                version: LiftState::VERSION,
                motion,
                seq,
                stamp_ns,
                height_mm,
                last_error_len: n as u32,
                last_error,
            })
        }
        "rigcal_msgs/msg/Command" => {
            let (stamp_ns, _) = read_stamp(&mut r)?;
            let seq = r.u64()?;
            let kind = r.u8()? as u32;
            let lift_height_mm = r.f64()?;
            let waypoint = r.u32()?;
            let (x, y, yaw) = (r.f64()?, r.f64()?, r.f64()?);
            ReplayItem::Command(Command {
                version: Command::VERSION,
                kind,
                seq,
                stamp_ns,
                lift_height_mm,
                waypoint,
                _reserved: 0,
                x,
                y,
                yaw,
            })
        }
        "rigcal_msgs/msg/Ack" => {
            let cam = r.string()?;
            let seq = r.u64()?;
            let flags = r.u32()?;
            ReplayItem::Ack(Ack {
                version: Ack::VERSION,
                flags,
                seq,
                camera_id: id(&cam),
            })
        }
        "rigcal_msgs/msg/CalibrationResult" => {
            let (stamp_ns, cam) = read_stamp(&mut r)?;
            let seq = r.u64()?;
            let ok = r.bool()? as u32;
            let enc = r.string()?;
            let document = r.bytes()?.to_vec();
            let encoding = if enc == "json" {
                ResultEncoding::Json
            } else {
                ResultEncoding::Cdr
            };
            ReplayItem::Result {
                header: ResultHeader {
                    version: ResultHeader::VERSION,
                    encoding: encoding.code(),
                    seq,
                    stamp_ns,
                    camera_id: id(&cam),
                    flags: 0,
                    ok,
                },
                document,
            }
        }
        _ => return Ok(None),
    }))
}

/// The schema rigcal expects on a topic, if it is one of rigcal's topics.
fn expected_schema(topic: &str) -> Option<&'static str> {
    let t = topic.strip_prefix("/rigcal/")?;
    Some(match t {
        "odom" => "nav_msgs/msg/Odometry",
        "lift/state" => "rigcal_msgs/msg/LiftState",
        "commands" => "rigcal_msgs/msg/Command",
        _ if t.ends_with("/image_raw") => "sensor_msgs/msg/Image",
        _ if t.ends_with("/corners") => "rigcal_msgs/msg/Corners",
        _ if t.ends_with("/calibration") => "rigcal_msgs/msg/CalibrationResult",
        _ if t.ends_with("/ack") => "rigcal_msgs/msg/Ack",
        _ => return None,
    })
}

/// Reads a whole recording. Truncation or corruption ends the read with
/// [`Recording::damage`] set; a file that is not MCAP at all, or uses
/// another schema on a rigcal topic, is an error.
pub fn read_recording(path: &Path) -> Result<Recording, RecordingError> {
    if !path.exists() {
        return Err(RecordingError::Missing {
            path: path.to_path_buf(),
        });
    }
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(RecordingError::NotMcap {
            path: path.to_path_buf(),
            what: "it does not start with the MCAP magic bytes".into(),
        });
    }
    let mut rec = Recording::default();
    // Metadata records sit in the data section; read them linearly, up to
    // any damage.
    if let Ok(reader) = mcap::read::LinearReader::new_with_options(
        &bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    ) {
        for record in reader {
            match record {
                Ok(mcap::records::Record::Metadata(m)) if m.name == "rigcal" => {
                    rec.metadata.extend(m.metadata)
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
    }
    rec.pipeline_toml = rec.metadata.get("pipeline.toml").cloned();

    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| RecordingError::NotMcap {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
    let mut topics_seen = BTreeMap::new();
    let mut last: Option<(String, u64)> = None;
    let mut count = 0usize;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                rec.damage = Some(match &last {
                    Some((topic, t)) => {
                        format!("stopped after message {count} ({topic} at log time {t} ns): {e}")
                    }
                    None => format!("stopped before the first message: {e}"),
                });
                break;
            }
        };
        let topic = message.channel.topic.clone();
        let (schema, encoding) = message
            .channel
            .schema
            .as_ref()
            .map(|s| (s.name.clone(), s.encoding.clone()))
            .unwrap_or_default();
        topics_seen
            .entry(topic.clone())
            .or_insert_with(|| schema.clone());
        if let Some(expected) = expected_schema(&topic) {
            let ok = schema == expected
                || (expected == "nav_msgs/msg/Odometry"
                    && schema == "geometry_msgs/msg/PoseStamped");
            if !ok || message.channel.message_encoding != "cdr" {
                return Err(RecordingError::WrongSchema {
                    path: path.to_path_buf(),
                    topic,
                    schema,
                    encoding,
                    expected,
                });
            }
        }
        match decode(&schema, message.sequence as u64, &message.data) {
            Ok(Some(item)) => rec.items.push(item),
            Ok(None) => {
                if !rec.ignored_topics.contains(&topic) {
                    rec.ignored_topics.push(topic.clone());
                }
            }
            Err(e) => {
                rec.damage = Some(format!(
                    "message {} on {topic} at log time {} ns is corrupt: {e}",
                    count + 1,
                    message.log_time
                ));
                break;
            }
        }
        count += 1;
        last = Some((topic, message.log_time));
    }
    if rec.items.is_empty() && rec.damage.is_none() && !topics_seen.is_empty() {
        let found = topics_seen
            .iter()
            .map(|(t, s)| format!("{t} ({s})"))
            .collect::<Vec<_>>()
            .join(", ");
        return Err(RecordingError::NoRigcalTopics {
            path: path.to_path_buf(),
            found,
        });
    }
    Ok(rec)
}

/// The recording of a session folder (`rigcal synth session --out DIR`
/// writes `DIR/session.mcap`); `None` for anything else.
pub fn session_recording(path: &Path) -> Option<PathBuf> {
    let p = path.join(SESSION_RECORDING);
    (path.is_dir() && p.is_file()).then_some(p)
}

/// The file name of a session folder's recording.
pub const SESSION_RECORDING: &str = "session.mcap";

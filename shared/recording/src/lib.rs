//! MCAP recordings of the pipeline's messages, with ROS 2 schemas, so that
//! Foxglove and `ros2 bag` open them.
//!
//! Contract: [`RecordingWriter`] writes every wire type as a CDR message
//! with a `ros2msg` schema: frames as `sensor_msgs/msg/Image` (or, for
//! encoded camera images, `sensor_msgs/msg/CompressedImage`), poses as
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
//! Topics: `/rigcal/<camera>/image_raw`, `/rigcal/<camera>/image_raw/compressed`,
//! `/rigcal/<camera>/corners`,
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
    /// An encoded image (JPEG or PNG bytes as the camera or a file gave
    /// them); replay decodes it to a frame.
    CompressedFrame {
        camera: CameraId,
        seq: u64,
        stamp_ns: u64,
        /// The message's `format` ("jpeg", "png", or image_transport's
        /// "mono8; jpeg compressed mono8" form).
        format: String,
        data: Vec<u8>,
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
            Self::CompressedFrame { stamp_ns, .. } => *stamp_ns,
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

/// A camera's intrinsics as `sensor_msgs/msg/CameraInfo` carries them.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub camera: String,
    pub seq: u64,
    pub stamp_ns: u64,
    /// Width, height.
    pub image_size: [u32; 2],
    /// rigcal's model name (brown5, brown8, kb4).
    pub model: String,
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

    /// An encoded image as `sensor_msgs/msg/CompressedImage` on
    /// `/rigcal/<camera>/image_raw/compressed`, its bytes as given (no
    /// re-encoding: a JPEG file is recorded byte for byte).
    pub fn write_compressed_frame(
        &mut self,
        camera: &CameraId,
        seq: u64,
        stamp_ns: u64,
        format: &str,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        let mut w = CdrWriter::with_capacity(data.len() + 64);
        stamp(&mut w, stamp_ns, camera.as_str());
        w.string(format);
        w.bytes(data);
        let topic = format!("/rigcal/{camera}/image_raw/compressed");
        self.put(&topic, &COMPRESSED_IMAGE, seq, stamp_ns, &w.finish())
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
        w.u32(h.flags);
        let topic = format!("/rigcal/{}/calibration", h.camera_id);
        self.put(&topic, &CALIBRATION_RESULT, h.seq, h.stamp_ns, &w.finish())
    }

    /// Writes a camera's calibration as `sensor_msgs/msg/CameraInfo` on
    /// `/rigcal/<camera>/camera_info`, so ROS tools (image_proc, Foxglove)
    /// can rectify the recorded images: `d` in OpenCV order with the ROS
    /// distortion model of `model` (brown5: plumb_bob, brown8:
    /// rational_polynomial, kb4: equidistant), `r` the identity and `p` =
    /// [K | 0] (a monocular camera).
    pub fn write_camera_info(&mut self, info: &CameraInfo) -> Result<(), RecordingError> {
        let mut w = CdrWriter::new();
        stamp(&mut w, info.stamp_ns, &info.camera);
        w.u32(info.image_size[1]);
        w.u32(info.image_size[0]);
        w.string(ros_distortion_model(&info.model));
        w.seq_len(info.distortion.len());
        for &v in &info.distortion {
            w.f64(v);
        }
        let k = &info.camera_matrix;
        for row in k {
            for &v in row {
                w.f64(v);
            }
        }
        for i in 0..9 {
            w.f64(if i % 4 == 0 { 1.0 } else { 0.0 });
        }
        for row in k {
            for &v in row {
                w.f64(v);
            }
            w.f64(0.0);
        }
        w.u32(0); // binning_x
        w.u32(0); // binning_y
        for _ in 0..4 {
            w.u32(0); // roi: x_offset, y_offset, height, width
        }
        w.bool(false); // roi.do_rectify
        let topic = format!("/rigcal/{}/camera_info", info.camera);
        self.put(&topic, &CAMERA_INFO, info.seq, info.stamp_ns, &w.finish())
    }

    /// Any message read back from a recording, written again as it was
    /// recorded.
    pub fn write_item(&mut self, item: &ReplayItem) -> Result<(), RecordingError> {
        match item {
            ReplayItem::Frame { header, pixels } => self.write_frame(header, pixels),
            ReplayItem::CompressedFrame {
                camera,
                seq,
                stamp_ns,
                format,
                data,
            } => self.write_compressed_frame(camera, *seq, *stamp_ns, format, data),
            ReplayItem::Corners(c) => self.write_corners(c),
            ReplayItem::Pose(p) => self.write_pose(p),
            ReplayItem::Lift(l) => self.write_lift(l),
            ReplayItem::Command(c) => self.write_command(c),
            ReplayItem::Ack(a) => self.write_ack(a),
            ReplayItem::Result { header, document } => self.write_result(header, document),
        }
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
            if (width as u64) * (format.bytes_per_pixel() as u64) > step as u64 {
                return Err(CdrError {
                    at: 0,
                    what: "image step shorter than a row",
                });
            }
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
        "sensor_msgs/msg/CompressedImage" => {
            let (stamp_ns, frame) = read_stamp(&mut r)?;
            let format = r.string()?;
            let data = r.bytes()?.to_vec();
            ReplayItem::CompressedFrame {
                camera: id(&frame),
                seq,
                stamp_ns,
                format,
                data,
            }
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
            // Older rigcal recordings have no flags: a camera result.
            let flags = r.u32().unwrap_or(0);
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
                    flags,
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
        _ if t.ends_with("/image_raw/compressed") => "sensor_msgs/msg/CompressedImage",
        _ if t.ends_with("/corners") => "rigcal_msgs/msg/Corners",
        _ if t.ends_with("/calibration") => "rigcal_msgs/msg/CalibrationResult",
        _ if t.ends_with("/ack") => "rigcal_msgs/msg/Ack",
        _ => return None,
    })
}

/// A rigcal topic must carry the schema rigcal gives it, in CDR.
fn check_topic(
    path: &Path,
    topic: &str,
    schema: &str,
    schema_encoding: &str,
    message_encoding: &str,
) -> Result<(), RecordingError> {
    let Some(expected) = expected_schema(topic) else {
        return Ok(());
    };
    let ok = schema == expected
        || (expected == "nav_msgs/msg/Odometry" && schema == "geometry_msgs/msg/PoseStamped");
    if ok && message_encoding == "cdr" {
        return Ok(());
    }
    Err(RecordingError::WrongSchema {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        schema: schema.to_string(),
        encoding: schema_encoding.to_string(),
        expected,
    })
}

/// The schemas `decode` turns into [`ReplayItem`]s (messages of any other
/// schema are skipped as ignored topics).
const DECODED_SCHEMAS: &[&str] = &[
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage",
    "rigcal_msgs/msg/Corners",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "rigcal_msgs/msg/LiftState",
    "rigcal_msgs/msg/Command",
    "rigcal_msgs/msg/Ack",
    "rigcal_msgs/msg/CalibrationResult",
];

/// What a finished recording's summary section says about its messages,
/// read from the end of the file without reading the messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    /// Messages rigcal decodes (what [`open_recording`]'s stream yields
    /// for an undamaged file).
    pub messages: u64,
    /// Topics with messages, and each one's message count.
    pub topics: BTreeMap<String, u64>,
}

/// The summary of a recording, checked as [`open_recording`]'s stream
/// checks each message (a rigcal topic of another schema, or no rigcal
/// topic at all, is an error). `Ok(None)` for a file without a readable
/// summary: a recording that was not finished (a recorder killed
/// mid-write) or whose end is damaged; only reading it says what it
/// holds.
pub fn read_summary(path: &Path) -> Result<Option<RecordingSummary>, RecordingError> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read, Seek};
    let (mut file, size) = open_mcap(path)?;
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(size.min(MAX_RECORD_BYTES) as usize),
    );
    while let Some(event) = reader.next_event() {
        let done = match event {
            Ok(SummaryReadEvent::ReadRequest(n)) => {
                file.read(reader.insert(n)).map(|k| reader.notify_read(k))
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => file.seek(to).map(|p| reader.notify_seeked(p)),
            Err(_) => return Ok(None),
        };
        if done.is_err() {
            return Ok(None);
        }
    }
    let Some(summary) = reader.finish() else {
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
        check_topic(
            path,
            &channel.topic,
            schema,
            encoding,
            &channel.message_encoding,
        )?;
        if DECODED_SCHEMAS.contains(&schema) {
            // Saturating: the counts are the file's word, and may be corrupt.
            out.messages = out.messages.saturating_add(count);
            rigcal_topic = true;
        }
        let n = out.topics.entry(channel.topic.clone()).or_default();
        *n = n.saturating_add(count);
    }
    if !rigcal_topic && !out.topics.is_empty() {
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
    Ok(Some(out))
}

/// Reads a whole recording into memory (tests and small files; replay and
/// the session solve stream with [`open_recording`]). Truncation or
/// corruption ends the read with [`Recording::damage`] set; a file that is
/// not MCAP at all, or uses another schema on a rigcal topic, is an error.
pub fn read_recording(path: &Path) -> Result<Recording, RecordingError> {
    let (info, mut stream) = open_recording(path)?;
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

/// The longest record a recording may hold (an 8K RGB frame is 100 MB).
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// What a recording says about itself (its `rigcal` metadata record).
#[derive(Debug, Clone, Default)]
pub struct RecordingInfo {
    /// The `pipeline.toml` that made it, if the recording says.
    pub pipeline_toml: Option<String>,
    pub metadata: BTreeMap<String, String>,
}

/// Opens `path`, checked to exist and to start with the MCAP magic bytes:
/// the file, positioned at its start, and its length.
fn open_mcap(path: &Path) -> Result<(std::fs::File, u64), RecordingError> {
    use std::io::{Read, Seek};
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

/// Opens a recording for streaming: its metadata, and the messages one at
/// a time, read from the file as they are needed (a recording of hours of
/// images never has to fit in memory).
pub fn open_recording(path: &Path) -> Result<(RecordingInfo, RecordingStream), RecordingError> {
    let (head, size) = open_mcap(path)?;
    // No record is longer than the file: a corrupt length field then ends
    // the read as damage instead of asking for terabytes.
    let limit = size.min(MAX_RECORD_BYTES) as usize;
    let info = read_info(std::io::BufReader::new(head), limit);
    let file = std::fs::File::open(path).map_err(|source| RecordingError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let body = std::io::BufReader::with_capacity(1 << 20, file);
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
            last: None,
            count: 0,
            items: 0,
            damage: None,
            done: false,
        },
    ))
}

/// The `rigcal` metadata record. The writer puts it first, so this stops
/// at the first message; a damaged file gives what was read before.
fn read_info(mut source: impl std::io::Read, record_length_limit: usize) -> RecordingInfo {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut info = RecordingInfo::default();
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_emit_chunks(false)
            .with_record_length_limit(record_length_limit),
    );
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let read = loop {
                    match source.read(reader.insert(n)) {
                        Ok(k) => break k,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(_) => return info,
                    }
                };
                reader.notify_read(read);
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                if opcode == mcap::records::op::MESSAGE {
                    break;
                }
                if let Ok(mcap::records::Record::Metadata(m)) = mcap::parse_record(opcode, data) {
                    if m.name == "rigcal" {
                        info.metadata.extend(m.metadata);
                    }
                }
            }
            Err(_) => break,
        }
    }
    info.pipeline_toml = info.metadata.get("pipeline.toml").cloned();
    info
}

/// The messages of a recording, decoded one at a time in file order. Ends
/// at the first damage ([`RecordingStream::damage`] says where) or with an
/// error item for a rigcal topic of the wrong schema, or for a file with no
/// rigcal topic at all.
pub struct RecordingStream {
    path: PathBuf,
    reader: mcap::io::MessageReader<std::io::BufReader<std::fs::File>>,
    topics_seen: BTreeMap<String, String>,
    ignored_topics: Vec<String>,
    last: Option<(String, u64)>,
    count: usize,
    items: usize,
    damage: Option<String>,
    done: bool,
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

    fn fail(&mut self, e: RecordingError) -> Option<Result<ReplayItem, RecordingError>> {
        self.done = true;
        Some(Err(e))
    }
}

impl Iterator for RecordingStream {
    type Item = Result<ReplayItem, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let message = match self.reader.next() {
                Some(Ok(m)) => m,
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
            let topic = message.channel.topic.clone();
            let (schema, encoding) = message
                .channel
                .schema
                .as_ref()
                .map(|s| (s.name.clone(), s.encoding.clone()))
                .unwrap_or_default();
            self.topics_seen
                .entry(topic.clone())
                .or_insert_with(|| schema.clone());
            if let Err(e) = check_topic(
                &self.path,
                &topic,
                &schema,
                &encoding,
                &message.channel.message_encoding,
            ) {
                return self.fail(e);
            }
            let decoded = decode(&schema, message.sequence as u64, &message.data);
            self.count += 1;
            match decoded {
                Ok(Some(item)) => {
                    self.items += 1;
                    self.last = Some((topic, message.log_time));
                    return Some(Ok(item));
                }
                Ok(None) => {
                    if !self.ignored_topics.contains(&topic) {
                        self.ignored_topics.push(topic.clone());
                    }
                    self.last = Some((topic, message.log_time));
                }
                Err(e) => {
                    self.done = true;
                    self.damage = Some(format!(
                        "message {} on {topic} at log time {} ns is corrupt: {e}",
                        self.count, message.log_time
                    ));
                    return None;
                }
            }
        }
        None
    }
}

/// The recording of a session folder (`rigcal synth session --out DIR`
/// writes `DIR/session.mcap`); `None` for anything else.
pub fn session_recording(path: &Path) -> Option<PathBuf> {
    let p = path.join(SESSION_RECORDING);
    (path.is_dir() && p.is_file()).then_some(p)
}

/// The file name of a session folder's recording.
pub const SESSION_RECORDING: &str = "session.mcap";

#[cfg(test)]
mod tests {
    use super::*;

    /// `DECODED_SCHEMAS` (what a summary counts) is exactly what `decode`
    /// decodes.
    #[test]
    fn the_decoded_schema_list_matches_decode() {
        let header_only = [0u8, 1, 0, 0];
        for schema in DECODED_SCHEMAS {
            assert!(
                !matches!(decode(schema, 0, &header_only), Ok(None)),
                "{schema} is listed but not decoded"
            );
        }
        for schema in [
            "sensor_msgs/msg/CameraInfo",
            "std_msgs/msg/String",
            "tf2_msgs/msg/TFMessage",
        ] {
            assert!(matches!(decode(schema, 0, &header_only), Ok(None)));
        }
    }
}

//! Writing recordings: the wire values as CDR messages in an MCAP file.
//!
//! Contract: [`RecordingWriter::create`] writes the MCAP header (profile
//! `ros2`) and the `rigcal` metadata record holding the pipeline text;
//! every `write_*` appends one message with [`crate::codec::encode`]'s
//! topic, schema and bytes, MCAP `sequence` = the message's sequence number
//! and log time = publish time = its stamp; [`RecordingWriter::finish`]
//! writes the summary and footer.
//!
//! Key design decision: messages are written unchunked and uncompressed.
//! A recorder killed mid-write then leaves a file whose every complete
//! record is readable (chunks would lose the whole open chunk).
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

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use rigcal_messages::*;

use crate::codec::encode::{self, Encoded};
use crate::codec::{CameraInfo, ReplayItem};
use crate::RecordingError;

/// The name of the metadata record that holds the pipeline.
pub const METADATA_NAME: &str = "rigcal";
/// The metadata key of the `pipeline.toml` text.
pub const METADATA_PIPELINE: &str = "pipeline.toml";

/// Writes a recording; channels are added as topics first appear.
pub struct RecordingWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, u16>,
}

impl RecordingWriter {
    /// Creates `path` and writes the `rigcal` metadata record with the
    /// pipeline text (`pipeline.toml`), its name (`pipeline_name`) and
    /// `format_version` 1.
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
            name: METADATA_NAME.into(),
            metadata: BTreeMap::from([
                (METADATA_PIPELINE.to_string(), pipeline_toml.to_string()),
                ("pipeline_name".to_string(), pipeline_name.to_string()),
                ("format_version".to_string(), "1".to_string()),
            ]),
        };
        me.writer
            .write_metadata(&metadata)
            .map_err(|e| werr(e.to_string()))?;
        Ok(me)
    }

    fn write_error(&self, e: mcap::McapError) -> RecordingError {
        RecordingError::Write {
            path: self.path.clone(),
            what: e.to_string(),
        }
    }

    fn channel(&mut self, m: &Encoded) -> Result<u16, RecordingError> {
        if let Some(&c) = self.channels.get(&m.topic) {
            return Ok(c);
        }
        let sid = match self.schemas.get(m.schema.name) {
            Some(&s) => s,
            None => {
                let s = self
                    .writer
                    .add_schema(m.schema.name, "ros2msg", m.schema.text.as_bytes())
                    .map_err(|e| self.write_error(e))?;
                self.schemas.insert(m.schema.name, s);
                s
            }
        };
        let c = self
            .writer
            .add_channel(sid, &m.topic, "cdr", &BTreeMap::new())
            .map_err(|e| self.write_error(e))?;
        self.channels.insert(m.topic.clone(), c);
        Ok(c)
    }

    /// Appends one encoded message (from [`crate::codec::encode`]).
    pub fn write_encoded(&mut self, m: &Encoded) -> Result<(), RecordingError> {
        let channel_id = self.channel(m)?;
        let header = mcap::records::MessageHeader {
            channel_id,
            // MCAP's sequence is 32 bits: a stream longer than that wraps,
            // which the reader then refuses as a sequence going back.
            sequence: m.sequence as u32,
            log_time: m.stamp_ns,
            publish_time: m.stamp_ns,
        };
        self.writer
            .write_to_known_channel(&header, &m.cdr)
            .map_err(|e| self.write_error(e))
    }

    /// [`RecordingWriter::write_encoded`], nothing for an end of stream.
    fn write_some(&mut self, m: Option<Encoded>) -> Result<(), RecordingError> {
        m.map_or(Ok(()), |m| self.write_encoded(&m))
    }

    /// A frame as `sensor_msgs/msg/Image` (end-of-stream markers are not
    /// recorded: the end of the file is the end of the stream).
    pub fn write_frame(&mut self, h: &FrameHeader, pixels: &[u8]) -> Result<(), RecordingError> {
        self.write_some(encode::encode_frame(h, pixels))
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
        self.write_encoded(&encode::encode_compressed_frame(
            camera, seq, stamp_ns, format, data,
        ))
    }

    /// Corners as `rigcal_msgs/msg/Corners` (end of stream: nothing).
    pub fn write_corners(&mut self, c: &Corners) -> Result<(), RecordingError> {
        self.write_some(encode::encode_corners(c))
    }

    /// A pose as `nav_msgs/msg/Odometry` (zero twist).
    pub fn write_pose(&mut self, p: &Pose) -> Result<(), RecordingError> {
        self.write_encoded(&encode::encode_pose(p))
    }

    /// A lift state as `rigcal_msgs/msg/LiftState`.
    pub fn write_lift(&mut self, l: &LiftState) -> Result<(), RecordingError> {
        self.write_encoded(&encode::encode_lift(l))
    }

    /// A command as `rigcal_msgs/msg/Command`.
    pub fn write_command(&mut self, c: &Command) -> Result<(), RecordingError> {
        self.write_encoded(&encode::encode_command(c))
    }

    /// An acknowledgement as `rigcal_msgs/msg/Ack`.
    pub fn write_ack(&mut self, a: &Ack) -> Result<(), RecordingError> {
        self.write_encoded(&encode::encode_ack(a))
    }

    /// A result as `rigcal_msgs/msg/CalibrationResult` (end of stream:
    /// nothing).
    pub fn write_result(
        &mut self,
        h: &ResultHeader,
        document: &[u8],
    ) -> Result<(), RecordingError> {
        self.write_some(encode::encode_result(h, document))
    }

    /// Writes a camera's calibration as `sensor_msgs/msg/CameraInfo` on
    /// `/rigcal/<camera>/camera_info`, so ROS tools (image_proc, Foxglove)
    /// can rectify the recorded images (see
    /// [`encode::encode_camera_info`]).
    pub fn write_camera_info(&mut self, info: &CameraInfo) -> Result<(), RecordingError> {
        self.write_encoded(&encode::encode_camera_info(info))
    }

    /// Any message read back from a recording, written again as it was
    /// recorded.
    pub fn write_item(&mut self, item: &ReplayItem) -> Result<(), RecordingError> {
        self.write_some(encode::encode_item(item))
    }

    /// Writes the summary and footer. A writer dropped without `finish`
    /// (a killed recorder) leaves a file [`crate::read_recording`] still
    /// reads.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|e| self.write_error(e))?;
        Ok(())
    }
}

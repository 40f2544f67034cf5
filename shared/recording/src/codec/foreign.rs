//! Bags recorded elsewhere: a robot's own topics (`/camera/color/image_raw`,
//! `/odom`, `/amcl_pose`, `/tf`) read as rigcal's streams through a topic
//! map.
//!
//! Contract: a [`TopicMap`] says which topic is which camera or pose stream
//! (`"odom"`: wheel odometry, `"map"`: localization); everything else in
//! the bag is ignored, `/rigcal/` topics included. A camera topic carries
//! `sensor_msgs/msg/Image` or `CompressedImage`, a pose topic
//! `nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseWithCovarianceStamped`
//! (AMCL) or `geometry_msgs/msg/PoseStamped`; the map, never the message's
//! `frame_id`, names the camera or the pose frame. Stamps are the messages'
//! `header.stamp`. Sequence numbers: ROS 2 messages carry none and bag
//! writers leave the MCAP `sequence` at 0, so each stream (a camera, a pose
//! frame) is numbered 0, 1, 2, ... in file order.
//!
//! A pose stream the map does not name comes from `/tf` when the bag has
//! it ([`TfPoses`]): the transform `odom -> base` (base: `base_frame`,
//! `base_link` by default) is an odometry pose; `map -> base` is a map
//! pose; and `map -> odom` composed with the latest `odom -> base` is a
//! map pose too, stamped with that `odom -> base` transform (what a tf
//! lookup of `map -> base` at the latest time gives).
//!
//! Image encodings: `mono8`/`8UC1`, `rgb8`, `bgr8` and `yuv422_yuy2`/`yuyv`
//! go on as they are (the detector converts colour to gray itself);
//! `yuv422`/`uyvy` (ROS's UYVY) is reordered to YUYV; `mono16`/`16UC1` on a
//! camera becomes 8-bit gray (the high byte); on the camera `depth` a
//! 16-bit image is the registered depth. Any other encoding is an error
//! naming it.
//!
//! Key design decision: the map is explicit and complete. Nothing is
//! guessed from type names or frame ids, so a bag with two cameras of one
//! type, or an odometry topic in an odd frame, still reads as its author
//! says.
//!
//! ```
//! use std::collections::BTreeMap;
//! use rigcal_recording::codec::foreign::{MappedStream, TopicMap};
//! let entries: BTreeMap<String, String> = [
//!     ("/camera/color/image_raw".to_string(), "rgb".to_string()),
//!     ("/odom".to_string(), "odom".to_string()),
//! ]
//! .into();
//! let map = TopicMap::new(&entries, "base_link").unwrap();
//! assert!(matches!(map.get("/odom"), Some(MappedStream::Poses(_))));
//! assert!(map.reads_tf_for_map_poses());
//! ```

use std::collections::BTreeMap;

use rigcal_messages::*;

use super::cdr::{CdrError, CdrReader};
use super::decode::DecodeError;
use super::item::{ReplayItem, TransformStamped};
use super::pose::{isometry, parts, Header, PoseMessage, PoseSchema};
use super::schemas::{COMPRESSED_IMAGE, IMAGE};
use super::topic::DEPTH_CAMERA;

pub use super::pose::POSE_WITH_COVARIANCE_STAMPED_SCHEMA_NAME;

/// The topic `/tf` (`tf2_msgs/msg/TFMessage`).
pub const TF_TOPIC: &str = "/tf";

/// The default base frame of `/tf` poses.
pub const DEFAULT_BASE_FRAME: &str = "base_link";

/// What a mapped topic is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MappedStream {
    /// A camera's images.
    Camera(CameraId),
    /// Base poses of one frame ([`PoseFrame::Odom`] or [`PoseFrame::Map`]).
    Poses(PoseFrame),
}

/// A map entry that cannot be one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopicMapError {
    /// The target is neither a pose stream nor a valid camera id.
    #[error("topics.\"{topic}\" = {target:?}: neither a pose stream (\"odom\", \"map\") nor a camera id (1 to {ID_CAPACITY} of a-z, 0-9, '_', '-', starting with a letter)")]
    BadTarget {
        /// The topic (the map's key).
        topic: String,
        /// What it maps to.
        target: String,
    },
    /// Two topics feed one stream: their messages would interleave.
    #[error("topics.\"{topic}\" and topics.\"{other}\" both map to {target:?}; each camera or pose stream takes one topic")]
    TwoTopicsOneStream {
        /// One topic.
        topic: String,
        /// The other.
        other: String,
        /// The stream both name.
        target: String,
    },
    /// The base frame for `/tf` is empty.
    #[error("the base frame for /tf poses is empty")]
    EmptyBaseFrame,
}

/// Which topic of a bag is which rigcal stream (see the module docs).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicMap {
    topics: BTreeMap<String, MappedStream>,
    base_frame: String,
}

fn pose_stream(name: &str) -> Option<PoseFrame> {
    match name {
        "odom" => Some(PoseFrame::Odom),
        "map" => Some(PoseFrame::Map),
        _ => None,
    }
}

impl TopicMap {
    /// A map from `topic -> target` entries (target: `"odom"`, `"map"` or a
    /// camera id) and the base frame of `/tf` poses.
    pub fn new(
        entries: &BTreeMap<String, String>,
        base_frame: &str,
    ) -> Result<Self, TopicMapError> {
        if base_frame.is_empty() {
            return Err(TopicMapError::EmptyBaseFrame);
        }
        let mut topics = BTreeMap::new();
        let mut by_target: BTreeMap<&str, &str> = BTreeMap::new();
        for (topic, target) in entries {
            let stream = match pose_stream(target) {
                Some(frame) => MappedStream::Poses(frame),
                None => match CameraId::new(target) {
                    Ok(id) if is_camera_id(target) => MappedStream::Camera(id),
                    _ => {
                        return Err(TopicMapError::BadTarget {
                            topic: topic.clone(),
                            target: target.clone(),
                        })
                    }
                },
            };
            if let Some(other) = by_target.insert(target, topic) {
                return Err(TopicMapError::TwoTopicsOneStream {
                    topic: topic.clone(),
                    other: other.to_string(),
                    target: target.clone(),
                });
            }
            topics.insert(topic.clone(), stream);
        }
        Ok(Self {
            topics,
            base_frame: base_frame.to_string(),
        })
    }

    /// True when the map names no topic (a rigcal recording is read as
    /// its `/rigcal/` topics say).
    pub fn is_empty(&self) -> bool {
        self.topics.is_empty()
    }

    /// What `topic` is, `None` for a topic the map does not name.
    pub fn get(&self, topic: &str) -> Option<MappedStream> {
        self.topics.get(topic).copied()
    }

    /// The mapped topics and what each is.
    pub fn entries(&self) -> impl Iterator<Item = (&str, MappedStream)> {
        self.topics.iter().map(|(t, s)| (t.as_str(), *s))
    }

    /// The base frame whose pose `/tf` gives.
    pub fn base_frame(&self) -> &str {
        &self.base_frame
    }

    fn maps_poses(&self, frame: PoseFrame) -> bool {
        self.topics
            .values()
            .any(|s| *s == MappedStream::Poses(frame))
    }

    /// True when odometry poses come from `/tf` (no topic maps to "odom").
    pub fn reads_tf_for_odom_poses(&self) -> bool {
        !self.is_empty() && !self.maps_poses(PoseFrame::Odom)
    }

    /// True when map poses come from `/tf` (no topic maps to "map").
    pub fn reads_tf_for_map_poses(&self) -> bool {
        !self.is_empty() && !self.maps_poses(PoseFrame::Map)
    }

    /// True when `/tf` is read at all.
    pub fn reads_tf(&self) -> bool {
        self.reads_tf_for_odom_poses() || self.reads_tf_for_map_poses()
    }
}

/// The pipeline's camera id rule, stricter than [`CameraId::new`].
fn is_camera_id(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && chars.all(|c| matches!(c, 'a'..='z' | '0'..='9' | '_' | '-'))
}

/// True when a message of schema `schema` may stand on a topic mapped to
/// `stream`.
pub fn accepts(stream: MappedStream, schema: &str) -> bool {
    match stream {
        MappedStream::Camera(_) => schema == IMAGE.name || schema == COMPRESSED_IMAGE.name,
        MappedStream::Poses(_) => PoseSchema::from_name(schema).is_some(),
    }
}

/// What a stream accepts, for error messages.
pub fn expected_schemas(stream: MappedStream) -> &'static str {
    match stream {
        MappedStream::Camera(_) => "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage",
        MappedStream::Poses(_) => "nav_msgs/msg/Odometry, geometry_msgs/msg/PoseWithCovarianceStamped or geometry_msgs/msg/PoseStamped",
    }
}

/// Decodes one message of a mapped topic (its schema checked with
/// [`accepts`]) as frame or pose number `sequence` of its stream.
pub fn decode_mapped(
    stream: MappedStream,
    schema: &str,
    sequence: u64,
    data: &[u8],
) -> Result<ReplayItem, DecodeError> {
    let camera = match stream {
        MappedStream::Poses(frame) => {
            // The map, not the message's frame_id, names the stream.
            let schema = PoseSchema::from_name(schema).unwrap_or(PoseSchema::PoseStamped);
            let p = PoseMessage::decode(schema, data)?;
            return Ok(ReplayItem::Pose(p.to_pose(frame, sequence)));
        }
        MappedStream::Camera(camera) => camera,
    };
    let mut r = CdrReader::new(data)?;
    let stamp_ns = Header::read(&mut r)?.stamp_ns;
    if schema == COMPRESSED_IMAGE.name {
        let format = r.string()?;
        let data = r.bytes()?.to_vec();
        return Ok(ReplayItem::CompressedFrame {
            camera,
            seq: sequence,
            stamp_ns,
            format,
            data,
        });
    }
    let height = r.u32()?;
    let width = r.u32()?;
    let encoding = r.string()?;
    let big_endian = r.u8()? != 0;
    let step = r.u32()?;
    let data = r.bytes()?;
    let (header, pixels) = image_frame(
        camera, sequence, stamp_ns, width, height, &encoding, big_endian, step, data,
    )?;
    Ok(ReplayItem::Frame { header, pixels })
}

/// A `sensor_msgs/msg/Image` as a frame the detector reads (see the module
/// docs for the encodings).
#[allow(clippy::too_many_arguments)]
fn image_frame(
    camera: CameraId,
    seq: u64,
    stamp_ns: u64,
    width: u32,
    height: u32,
    encoding: &str,
    big_endian: bool,
    step: u32,
    data: &[u8],
) -> Result<(FrameHeader, Vec<u8>), DecodeError> {
    let is_depth = camera.as_str() == DEPTH_CAMERA;
    let sixteen = matches!(encoding, "mono16" | "16UC1");
    let short = |what| DecodeError::Malformed(CdrError { at: 0, what });
    let row_bytes = |bpp: u64| -> Result<(), DecodeError> {
        if width as u64 * bpp > step as u64 {
            return Err(short("image step shorter than a row"));
        }
        if (data.len() as u64) < step as u64 * height as u64 {
            return Err(short("image data shorter than step x height"));
        }
        Ok(())
    };
    if is_depth {
        if !sixteen {
            return Err(DecodeError::DepthNot16Bit {
                encoding: encoding.to_string(),
            });
        }
        row_bytes(2)?;
        let mut h = FrameHeader::new(seq, stamp_ns, camera, width, height, PixelFormat::Depth16);
        h.stride = step;
        return Ok((h, data[..h.payload_len()].to_vec()));
    }
    let (w, hgt, st) = (width as usize, height as usize, step as usize);
    let rows = |bpp: usize| data.chunks(st).take(hgt).map(move |r| &r[..w * bpp]);
    let (format, pixels) = match encoding {
        "mono8" | "8UC1" | "rgb8" | "bgr8" | "yuv422_yuy2" | "yuyv" => {
            let format = PixelFormat::from_ros_encoding(encoding).expect("a known encoding");
            row_bytes(format.bytes_per_pixel() as u64)?;
            let mut h = FrameHeader::new(seq, stamp_ns, camera, width, height, format);
            h.stride = step;
            return Ok((h, data[..h.payload_len()].to_vec()));
        }
        "yuv422" | "uyvy" => {
            // UYVY -> YUYV: swap each byte pair (U Y V Y -> Y U Y V).
            row_bytes(2)?;
            let px = rows(2)
                .flat_map(|r| r.chunks_exact(2).flat_map(|p| [p[1], p[0]]))
                .collect();
            (PixelFormat::Yuyv, px)
        }
        "mono16" | "16UC1" => {
            row_bytes(2)?;
            let hi = if big_endian { 0 } else { 1 };
            let px = rows(2)
                .flat_map(|r| r.chunks_exact(2).map(move |p| p[hi]))
                .collect();
            (PixelFormat::Gray8, px)
        }
        _ => {
            return Err(DecodeError::UnsupportedEncoding {
                encoding: encoding.to_string(),
            })
        }
    };
    Ok((
        FrameHeader::new(seq, stamp_ns, camera, width, height, format),
        pixels,
    ))
}

/// `a_from_c = a_from_b * b_from_c` of rigid transforms (translation,
/// rotation x, y, z, w).
fn compose(a_from_b: ([f64; 3], [f64; 4]), b_from_c: ([f64; 3], [f64; 4])) -> ([f64; 3], [f64; 4]) {
    parts(&(isometry(a_from_b.0, a_from_b.1) * isometry(b_from_c.0, b_from_c.1)))
}

/// Base poses from `/tf` messages, for the pose streams a [`TopicMap`]
/// does not name (the rule is in the module docs). Each stream is numbered
/// from 0 in the order its poses are made.
#[derive(Debug, Clone)]
pub struct TfPoses {
    base_frame: String,
    odom: bool,
    map: bool,
    map_from_odom: Option<([f64; 3], [f64; 4])>,
    next_seq: [u64; 2],
}

impl TfPoses {
    /// Poses of `map`'s base frame for the streams it does not map.
    pub fn new(map: &TopicMap) -> Self {
        Self {
            base_frame: map.base_frame.clone(),
            odom: map.reads_tf_for_odom_poses(),
            map: map.reads_tf_for_map_poses(),
            map_from_odom: None,
            next_seq: [0, 0],
        }
    }

    fn make(&mut self, frame: PoseFrame, stamp_ns: u64, t: ([f64; 3], [f64; 4])) -> Pose {
        let n = &mut self.next_seq[(frame == PoseFrame::Map) as usize];
        let seq = *n;
        *n += 1;
        PoseMessage {
            header: Header {
                stamp_ns,
                frame_id: String::new(),
            },
            position: t.0,
            orientation_xyzw: t.1,
            ..PoseMessage::default()
        }
        .to_pose(frame, seq)
    }

    /// The poses one `TFMessage`'s transforms give, in message order.
    pub fn poses(&mut self, transforms: &[TransformStamped]) -> Vec<Pose> {
        let mut out = Vec::new();
        for t in transforms {
            let tr = (t.translation, t.rotation_xyzw);
            let to_base = t.child == self.base_frame;
            match t.parent.as_str() {
                "odom" if to_base => {
                    if self.odom {
                        out.push(self.make(PoseFrame::Odom, t.stamp_ns, tr));
                    }
                    if let (true, Some(m)) = (self.map, self.map_from_odom) {
                        out.push(self.make(PoseFrame::Map, t.stamp_ns, compose(m, tr)));
                    }
                }
                "map" if to_base && self.map => {
                    out.push(self.make(PoseFrame::Map, t.stamp_ns, tr));
                }
                "map" if t.child == "odom" => self.map_from_odom = Some(tr),
                _ => {}
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::cdr::CdrWriter;

    fn map(entries: &[(&str, &str)]) -> TopicMap {
        let e = entries
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        TopicMap::new(&e, DEFAULT_BASE_FRAME).unwrap()
    }

    fn image(encoding: &str, w: u32, h: u32, step: u32, data: &[u8]) -> Vec<u8> {
        let mut c = CdrWriter::new();
        c.i32(1);
        c.u32(5);
        c.string("camera_color_optical_frame");
        c.u32(h);
        c.u32(w);
        c.string(encoding);
        c.u8(0);
        c.u32(step);
        c.bytes(data);
        c.finish()
    }

    #[test]
    fn map_entries_are_checked() {
        let m = map(&[("/a", "rgb"), ("/odom", "odom"), ("/amcl_pose", "map")]);
        assert_eq!(
            m.get("/a"),
            Some(MappedStream::Camera(CameraId::new("rgb").unwrap()))
        );
        assert!(!m.reads_tf());
        let e = |entries: &[(&str, &str)]| {
            let e = entries
                .iter()
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect();
            TopicMap::new(&e, "base_link").unwrap_err().to_string()
        };
        let err = e(&[("/cam", "RGB")]);
        assert!(
            err.contains("topics.\"/cam\"") && err.contains("\"RGB\""),
            "{err}"
        );
        let err = e(&[("/a", "rgb"), ("/b", "rgb")]);
        assert!(err.contains("/a") && err.contains("/b"), "{err}");
        assert!(TopicMap::default().is_empty() && !TopicMap::default().reads_tf());
    }

    #[test]
    fn images_in_robot_encodings_become_detector_frames() {
        let cam = MappedStream::Camera(CameraId::new("rgb").unwrap());
        let name = IMAGE.name;
        // A padded mono8 row (step 3 for width 2) keeps its stride.
        let item =
            decode_mapped(cam, name, 7, &image("mono8", 2, 2, 3, &[1, 2, 0, 3, 4, 0])).unwrap();
        let ReplayItem::Frame { header, pixels } = item else {
            panic!()
        };
        assert_eq!(
            (header.seq, header.stamp_ns, header.stride),
            (7, 1_000_000_005, 3)
        );
        assert_eq!(header.camera_id.as_str(), "rgb");
        assert_eq!(pixels, [1, 2, 0, 3, 4, 0]);
        // UYVY -> YUYV.
        let item =
            decode_mapped(cam, name, 0, &image("yuv422", 2, 1, 4, &[10, 20, 30, 40])).unwrap();
        let ReplayItem::Frame { header, pixels } = item else {
            panic!()
        };
        assert_eq!(header.pixel_format(), Ok(PixelFormat::Yuyv));
        assert_eq!(pixels, [20, 10, 40, 30]);
        // mono16 -> the high byte.
        let item = decode_mapped(
            cam,
            name,
            0,
            &image("mono16", 2, 1, 4, &[0x34, 0x12, 0xff, 0xab]),
        )
        .unwrap();
        let ReplayItem::Frame { header, pixels } = item else {
            panic!()
        };
        assert_eq!(header.pixel_format(), Ok(PixelFormat::Gray8));
        assert_eq!(pixels, [0x12, 0xab]);
        let item = decode_mapped(cam, name, 0, &image("bgr8", 1, 1, 3, &[1, 2, 3])).unwrap();
        assert!(
            matches!(item, ReplayItem::Frame { header, .. } if header.pixel_format() == Ok(PixelFormat::Bgr8))
        );
        let err = decode_mapped(cam, name, 0, &image("bayer_rggb8", 1, 1, 1, &[1])).unwrap_err();
        assert!(err.to_string().contains("bayer_rggb8"), "{err}");
        let err = decode_mapped(cam, name, 0, &image("rgb8", 2, 2, 6, &[1; 7])).unwrap_err();
        assert!(matches!(err, DecodeError::Malformed(_)), "{err}");
    }

    #[test]
    fn amcl_poses_take_the_frame_of_the_map_not_the_message() {
        let mut c = CdrWriter::new();
        c.i32(2);
        c.u32(0);
        c.string("whatever");
        for v in [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
            c.f64(v);
        }
        for i in 0..36 {
            c.f64(i as f64);
        }
        let data = c.finish();
        let item = decode_mapped(
            MappedStream::Poses(PoseFrame::Map),
            POSE_WITH_COVARIANCE_STAMPED_SCHEMA_NAME,
            3,
            &data,
        )
        .unwrap();
        let ReplayItem::Pose(p) = item else { panic!() };
        assert_eq!(p.frame(), Ok(PoseFrame::Map));
        assert_eq!(
            (p.seq, p.stamp_ns, p.position),
            (3, 2_000_000_000, [1.0, 2.0, 0.0])
        );
        assert_eq!(p.covariance[35], 35.0);
    }

    #[test]
    fn tf_gives_odom_and_composed_map_poses() {
        let m = map(&[("/cam", "rgb")]);
        let mut tf = TfPoses::new(&m);
        let t =
            |parent: &str, child: &str, stamp_ns, xyz: [f64; 3], q: [f64; 4]| TransformStamped {
                stamp_ns,
                parent: parent.into(),
                child: child.into(),
                translation: xyz,
                rotation_xyzw: q,
            };
        let s = std::f64::consts::FRAC_1_SQRT_2;
        // Before map -> odom is known: an odometry pose only.
        let p = tf.poses(&[t(
            "odom",
            "base_link",
            5,
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        )]);
        assert_eq!(p.len(), 1);
        assert_eq!((p[0].frame(), p[0].seq), (Ok(PoseFrame::Odom), 0));
        // map -> odom: 90 degrees about z, shifted by (10, 0, 0).
        let p = tf.poses(&[
            t("map", "odom", 6, [10.0, 0.0, 0.0], [0.0, 0.0, s, s]),
            t("odom", "base_link", 7, [1.0, 0.0, 0.0], [0.0, 0.0, s, s]),
            t(
                "base_link",
                "camera",
                7,
                [0.1, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ),
        ]);
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].frame(), p[0].seq), (Ok(PoseFrame::Odom), 1));
        assert_eq!(
            (p[1].frame(), p[1].seq, p[1].stamp_ns),
            (Ok(PoseFrame::Map), 0, 7)
        );
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(
            close(&p[1].position, &[10.0, 1.0, 0.0]),
            "{:?}",
            p[1].position
        );
        assert!(
            close(&p[1].orientation_xyzw, &[0.0, 0.0, 1.0, 0.0]),
            "{:?}",
            p[1].orientation_xyzw
        );
        // A mapped odometry topic: /tf no longer gives odometry poses.
        let mut tf = TfPoses::new(&map(&[("/cam", "rgb"), ("/odom", "odom")]));
        let p = tf.poses(&[
            t("map", "base_link", 1, [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
            t("odom", "base_link", 1, [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
        ]);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].frame(), Ok(PoseFrame::Map));
    }
}

//! Wire values to CDR messages on their rigcal topics.
//!
//! Each function gives the whole message as it goes on the wire or into a
//! recording: topic, schema, the sequence number that identifies it in its
//! stream, its stamp and the CDR bytes. End-of-stream markers give `None`:
//! they are the pipeline's, and in a recording the end of the file is the
//! end of every stream.

use rigcal_messages::*;

use super::cdr::CdrWriter;
use super::item::{ros_distortion_model, CameraInfo, ReplayItem, TransformStamped};
use super::pose::{Header, PoseMessage, PoseSchema};
use super::schemas::*;

/// One encoded message.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// The topic it goes on.
    pub topic: String,
    /// Its schema.
    pub schema: &'static RosSchema,
    /// Its identity in its stream (the MCAP message `sequence`).
    pub sequence: u64,
    /// Its stamp, ns (the MCAP log and publish time).
    pub stamp_ns: u64,
    /// The CDR_LE message.
    pub cdr: Vec<u8>,
}

fn encoded(
    topic: String,
    schema: &'static RosSchema,
    sequence: u64,
    stamp_ns: u64,
    w: CdrWriter,
) -> Encoded {
    Encoded {
        topic,
        schema,
        sequence,
        stamp_ns,
        cdr: w.finish(),
    }
}

/// A frame as `sensor_msgs/msg/Image` on `/rigcal/<camera>/image_raw`
/// (`frame_id` = the camera id).
pub fn encode_frame(h: &FrameHeader, pixels: &[u8]) -> Option<Encoded> {
    if h.is_end_of_stream() {
        return None;
    }
    let mut w = CdrWriter::with_capacity(pixels.len() + 64);
    Header::write(&mut w, h.stamp_ns, h.camera_id.as_str());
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
    Some(encoded(topic, &IMAGE, h.seq, h.stamp_ns, w))
}

/// An encoded image as `sensor_msgs/msg/CompressedImage` on
/// `/rigcal/<camera>/image_raw/compressed`, its bytes as given.
pub fn encode_compressed_frame(
    camera: &CameraId,
    seq: u64,
    stamp_ns: u64,
    format: &str,
    data: &[u8],
) -> Encoded {
    let mut w = CdrWriter::with_capacity(data.len() + 64);
    Header::write(&mut w, stamp_ns, camera.as_str());
    w.string(format);
    w.bytes(data);
    let topic = format!("/rigcal/{camera}/image_raw/compressed");
    encoded(topic, &COMPRESSED_IMAGE, seq, stamp_ns, w)
}

/// Corners as `rigcal_msgs/msg/Corners` on `/rigcal/<camera>/corners`
/// (`cols * rows` entries; sequence = `frame_seq`).
pub fn encode_corners(c: &Corners) -> Option<Encoded> {
    if c.is_end_of_stream() {
        return None;
    }
    let mut w = CdrWriter::new();
    Header::write(&mut w, c.stamp_ns, c.camera_id.as_str());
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
    Some(encoded(topic, &CORNERS, c.frame_seq, c.stamp_ns, w))
}

/// A pose as `nav_msgs/msg/Odometry` on `/rigcal/odom` (`frame_id` `map`
/// or `odom`, child `base_link`, zero twist).
pub fn encode_pose(p: &Pose) -> Encoded {
    let frame = match p.frame() {
        Ok(PoseFrame::Map) => "map",
        Ok(PoseFrame::Odom) => "odom",
        Ok(PoseFrame::Truth) => "truth",
        Err(_) => "unknown",
    };
    let m = PoseMessage {
        header: Header {
            stamp_ns: p.stamp_ns,
            frame_id: frame.into(),
        },
        child_frame_id: "base_link".into(),
        position: p.position,
        orientation_xyzw: p.orientation_xyzw,
        covariance: p.covariance,
    };
    Encoded {
        topic: "/rigcal/odom".into(),
        schema: &ODOMETRY,
        sequence: p.seq,
        stamp_ns: p.stamp_ns,
        cdr: m.encode(PoseSchema::Odometry),
    }
}

/// A lift state as `rigcal_msgs/msg/LiftState` on `/rigcal/lift/state`.
pub fn encode_lift(l: &LiftState) -> Encoded {
    let mut w = CdrWriter::new();
    Header::write(&mut w, l.stamp_ns, "lift");
    w.u64(l.seq);
    w.f64(l.height_mm);
    w.u8(l.motion as u8);
    w.string(l.last_error().unwrap_or(""));
    encoded(
        "/rigcal/lift/state".into(),
        &LIFT_STATE,
        l.seq,
        l.stamp_ns,
        w,
    )
}

/// A command as `rigcal_msgs/msg/Command` on `/rigcal/commands`.
pub fn encode_command(c: &Command) -> Encoded {
    let mut w = CdrWriter::new();
    Header::write(&mut w, c.stamp_ns, "");
    w.u64(c.seq);
    w.u8(c.kind as u8);
    w.f64(c.lift_height_mm);
    w.u32(c.waypoint);
    w.f64(c.x);
    w.f64(c.y);
    w.f64(c.yaw);
    encoded("/rigcal/commands".into(), &COMMAND, c.seq, c.stamp_ns, w)
}

/// An acknowledgement as `rigcal_msgs/msg/Ack` on `/rigcal/<camera_id>/ack`
/// (stamp 0: an acknowledgement has none).
pub fn encode_ack(a: &Ack) -> Encoded {
    let mut w = CdrWriter::new();
    w.string(a.camera_id.as_str());
    w.u64(a.seq);
    w.u32(a.flags);
    let topic = format!("/rigcal/{}/ack", a.camera_id);
    encoded(topic, &ACK, a.seq, 0, w)
}

/// A result as `rigcal_msgs/msg/CalibrationResult` on
/// `/rigcal/<camera>/calibration`.
pub fn encode_result(h: &ResultHeader, document: &[u8]) -> Option<Encoded> {
    if h.is_end_of_stream() {
        return None;
    }
    let mut w = CdrWriter::new();
    Header::write(&mut w, h.stamp_ns, h.camera_id.as_str());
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
    Some(encoded(topic, &CALIBRATION_RESULT, h.seq, h.stamp_ns, w))
}

/// A camera's calibration as `sensor_msgs/msg/CameraInfo` on
/// `/rigcal/<camera>/camera_info`: `d` in OpenCV order with the ROS
/// distortion model of `model` (brown5: plumb_bob, brown8:
/// rational_polynomial, kb4: equidistant), `r` the identity and `p` =
/// [K | 0] (a monocular camera).
pub fn encode_camera_info(info: &CameraInfo) -> Encoded {
    let mut w = CdrWriter::new();
    Header::write(&mut w, info.stamp_ns, &info.camera);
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
    encoded(topic, &CAMERA_INFO, info.seq, info.stamp_ns, w)
}

/// Transforms as one `tf2_msgs/msg/TFMessage` (schema [`TF_MESSAGE`]): the
/// CDR bytes alone, for `/tf` or `/tf_static` (the topic and a message's
/// stamps are the publisher's to choose; each transform carries its own).
pub fn encode_tf_message(transforms: &[TransformStamped]) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(16 + transforms.len() * 128);
    w.seq_len(transforms.len());
    for t in transforms {
        Header::write(&mut w, t.stamp_ns, &t.parent);
        w.string(&t.child);
        for v in t.translation.iter().chain(&t.rotation_xyzw) {
            w.f64(*v);
        }
    }
    w.finish()
}

/// Any message read back from a recording, encoded as it was recorded
/// (`None` for an end-of-stream marker).
pub fn encode_item(item: &ReplayItem) -> Option<Encoded> {
    match item {
        ReplayItem::Frame { header, pixels } => encode_frame(header, pixels),
        ReplayItem::CompressedFrame {
            camera,
            seq,
            stamp_ns,
            format,
            data,
        } => Some(encode_compressed_frame(
            camera, *seq, *stamp_ns, format, data,
        )),
        ReplayItem::Corners(c) => encode_corners(c),
        ReplayItem::Pose(p) => Some(encode_pose(p)),
        ReplayItem::Lift(l) => Some(encode_lift(l)),
        ReplayItem::Command(c) => Some(encode_command(c)),
        ReplayItem::Ack(a) => Some(encode_ack(a)),
        ReplayItem::Result { header, document } => encode_result(header, document),
    }
}

//! CDR messages on rigcal topics back to wire values.
//!
//! Contract: the topic names the camera (see [`super::Topic`]); a message's
//! `header.frame_id` is read only where it carries meaning of its own, the
//! frame of a pose (`map` or `odom`). Bytes that do not parse are
//! [`DecodeError::Malformed`] (a damaged file); a well-formed message that
//! breaks the recording contract (an image encoding rigcal does not read,
//! a pose in another frame) is an error of its own kind, so that a reader
//! can stop loudly instead of guessing.

use rigcal_messages::*;

use super::cdr::{CdrError, CdrReader};
use super::item::{ReplayItem, TransformStamped};
use super::pose::{Header, PoseMessage, PoseSchema};
use super::topic::{Topic, DEPTH_CAMERA};

/// Why a message could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The bytes are not the schema's CDR (a damaged message).
    #[error(transparent)]
    Malformed(#[from] CdrError),
    /// An `Image` whose `encoding` rigcal has no pixel format for.
    #[error("image encoding {encoding:?} is not one rigcal reads (mono8, 8UC1, rgb8, bgr8, yuv422_yuy2, yuyv, 16UC1, mono16)")]
    UnsupportedEncoding {
        /// The message's `encoding`.
        encoding: String,
    },
    /// The registered depth stream in another encoding than 16-bit depth.
    #[error("the registered depth (/rigcal/depth/image_raw) must be 16UC1 (millimetres), not {encoding:?}")]
    DepthNot16Bit {
        /// The message's `encoding`.
        encoding: String,
    },
    /// A 16-bit image on a camera's topic: rigcal would take it for depth.
    #[error("a {encoding:?} image on camera `{camera}`: 16-bit images are read only as the registered depth, on /rigcal/depth/image_raw")]
    SixteenBitCamera {
        /// The camera the topic names.
        camera: String,
        /// The message's `encoding`.
        encoding: String,
    },
    /// A pose whose `header.frame_id` is neither `map` nor `odom`.
    #[error("pose frame_id {frame_id:?} is neither \"map\" (localization) nor \"odom\" (wheel odometry)")]
    UnknownPoseFrame {
        /// The message's `header.frame_id`.
        frame_id: String,
    },
}

fn id(s: &str) -> CameraId {
    CameraId::new(s).unwrap_or_default()
}

/// The most transforms one `TFMessage` may hold: a corrupt count must not
/// allocate (a robot's whole tree is some dozens).
pub const MAX_TF_TRANSFORMS: usize = 4096;

/// Decodes a `tf2_msgs/msg/TFMessage` (schema
/// [`TF_MESSAGE`](super::schemas::TF_MESSAGE)) into its transforms, in
/// message order. Stamps before the epoch read as 0.
pub fn decode_tf_message(data: &[u8]) -> Result<Vec<TransformStamped>, DecodeError> {
    let mut r = CdrReader::new(data)?;
    let n = r.seq_len(MAX_TF_TRANSFORMS)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let Header {
            stamp_ns,
            frame_id: parent,
        } = Header::read(&mut r)?;
        let child = r.string()?;
        let mut v = [0.0f64; 7];
        for x in &mut v {
            *x = r.f64()?;
        }
        out.push(TransformStamped {
            stamp_ns,
            parent,
            child,
            translation: [v[0], v[1], v[2]],
            rotation_xyzw: [v[3], v[4], v[5], v[6]],
        });
    }
    Ok(out)
}

/// Decodes one message of schema `schema` on `topic` (whose schema the
/// caller has checked with [`Topic::accepts`]). `sequence` is the MCAP
/// message `sequence`: the identity of frames and poses, whose ROS types
/// carry none. `Ok(None)`: a topic rigcal writes but does not read back
/// (`camera_info`).
pub fn decode(
    topic: &Topic,
    schema: &str,
    sequence: u64,
    data: &[u8],
) -> Result<Option<ReplayItem>, DecodeError> {
    let mut r = CdrReader::new(data)?;
    Ok(Some(match *topic {
        Topic::Image { camera } => {
            let stamp_ns = Header::read(&mut r)?.stamp_ns;
            let height = r.u32()?;
            let width = r.u32()?;
            let encoding = r.string()?;
            let _big = r.u8()?;
            let step = r.u32()?;
            let pixels = r.bytes()?.to_vec();
            let format = match PixelFormat::from_ros_encoding(&encoding) {
                None => return Err(DecodeError::UnsupportedEncoding { encoding }),
                Some(f) if (f == PixelFormat::Depth16) != (camera.as_str() == DEPTH_CAMERA) => {
                    return Err(if camera.as_str() == DEPTH_CAMERA {
                        DecodeError::DepthNot16Bit { encoding }
                    } else {
                        DecodeError::SixteenBitCamera {
                            camera: camera.as_str().to_string(),
                            encoding,
                        }
                    })
                }
                Some(f) => f,
            };
            if (width as u64) * (format.bytes_per_pixel() as u64) > step as u64 {
                return Err(CdrError {
                    at: 0,
                    what: "image step shorter than a row",
                }
                .into());
            }
            let mut header = FrameHeader::new(sequence, stamp_ns, camera, width, height, format);
            header.stride = step;
            if pixels.len() < header.payload_len() {
                return Err(CdrError {
                    at: 0,
                    what: "image data shorter than step x height",
                }
                .into());
            }
            ReplayItem::Frame { header, pixels }
        }
        Topic::CompressedImage { camera } => {
            let stamp_ns = Header::read(&mut r)?.stamp_ns;
            let format = r.string()?;
            let data = r.bytes()?.to_vec();
            ReplayItem::CompressedFrame {
                camera,
                seq: sequence,
                stamp_ns,
                format,
                data,
            }
        }
        Topic::Corners { camera } => {
            let stamp_ns = Header::read(&mut r)?.stamp_ns;
            let frame_seq = r.u64()?;
            let (iw, ih, cols, rows) = (r.u32()?, r.u32()?, r.u32()?, r.u32()?);
            let h = FrameHeader::new(frame_seq, stamp_ns, camera, iw, ih, PixelFormat::Gray8);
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
        Topic::Poses => {
            // `/rigcal/odom` carries Odometry or PoseStamped (Topic::accepts).
            let schema = PoseSchema::from_name(schema).unwrap_or(PoseSchema::PoseStamped);
            let p = PoseMessage::decode(schema, data)?;
            let frame = match p.header.frame_id.as_str() {
                "map" => PoseFrame::Map,
                "odom" => PoseFrame::Odom,
                "truth" => PoseFrame::Truth,
                _ => {
                    return Err(DecodeError::UnknownPoseFrame {
                        frame_id: p.header.frame_id,
                    })
                }
            };
            ReplayItem::Pose(p.to_pose(frame, sequence))
        }
        Topic::Lift => {
            let stamp_ns = Header::read(&mut r)?.stamp_ns;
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
        Topic::Commands => {
            let stamp_ns = Header::read(&mut r)?.stamp_ns;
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
        Topic::Ack => {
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
        Topic::Calibration { camera } => {
            let stamp_ns = Header::read(&mut r)?.stamp_ns;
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
                    camera_id: camera,
                    flags,
                    ok,
                },
                document,
            }
        }
        Topic::CameraInfo { .. } => return Ok(None),
    }))
}

#[cfg(test)]
mod tests {
    use super::super::encode::*;
    use super::*;

    fn topic(t: &str) -> Topic {
        Topic::parse(t).unwrap().unwrap()
    }

    #[test]
    fn tf_messages_round_trip_and_match_hand_computed_bytes() {
        let t = TransformStamped {
            stamp_ns: 1_500_000_002,
            parent: "odom".into(),
            child: "base_link".into(),
            translation: [1.0, -2.0, 0.5],
            rotation_xyzw: [0.0, 0.0, 0.6, 0.8],
        };
        let cdr = encode_tf_message(std::slice::from_ref(&t));
        // header | count 1 | sec 1 | nsec 500000002 | "odom\0" (len 5) pad 3
        // | "base_link\0" (len 10) | pad to 8 | 7 x f64.
        assert_eq!(&cdr[..8], &[0, 1, 0, 0, 1, 0, 0, 0]);
        assert_eq!(&cdr[8..16], &[1, 0, 0, 0, 0x02, 0x65, 0xcd, 0x1d]);
        assert_eq!(&cdr[16..25], b"\x05\0\0\0odom\0");
        assert_eq!(&cdr[28..42], b"\x0a\0\0\0base_link\0");
        assert_eq!(cdr.len(), 4 + 40 + 56);
        assert_eq!(&cdr[44..52], &1.0f64.to_le_bytes());
        assert_eq!(decode_tf_message(&cdr).unwrap(), vec![t.clone()]);
        assert_eq!(decode_tf_message(&encode_tf_message(&[])).unwrap(), vec![]);
        let two = encode_tf_message(&[t.clone(), t.clone()]);
        assert_eq!(decode_tf_message(&two).unwrap().len(), 2);
        let err = decode_tf_message(&two[..two.len() - 3]).unwrap_err();
        assert!(matches!(err, DecodeError::Malformed(_)), "{err}");
    }

    #[test]
    fn the_camera_comes_from_the_topic_not_the_frame_id() {
        // A driver's frame_id, as a ROS camera publishes it.
        let h = FrameHeader::new(
            3,
            7,
            CameraId::new("camera_color_optical_frame").unwrap(),
            2,
            1,
            PixelFormat::Gray8,
        );
        let e = encode_frame(&h, &[1, 2]).unwrap();
        let item = decode(&topic("/rigcal/rgb/image_raw"), e.schema.name, 3, &e.cdr).unwrap();
        let Some(ReplayItem::Frame { header, .. }) = item else {
            panic!("{item:?}")
        };
        assert_eq!(header.camera_id.as_str(), "rgb");
        assert_eq!(header.seq, 3);
    }

    #[test]
    fn a_pose_in_another_frame_or_an_unknown_encoding_is_named() {
        let mut p = Pose {
            version: Pose::VERSION,
            frame: 99,
            seq: 1,
            stamp_ns: 2,
            position: [0.0; 3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            covariance: [0.0; 36],
        };
        let e = encode_pose(&p);
        let err = decode(&Topic::Poses, e.schema.name, 1, &e.cdr).unwrap_err();
        assert!(err.to_string().contains("\"unknown\""), "{err}");
        p.frame = PoseFrame::Odom.code();
        let e = encode_pose(&p);
        assert_eq!(
            decode(&Topic::Poses, e.schema.name, 1, &e.cdr).unwrap(),
            Some(ReplayItem::Pose(p))
        );
        let mut h = FrameHeader::new(0, 0, CameraId::new("c").unwrap(), 1, 1, PixelFormat::Gray8);
        h.pixel_format = 77;
        let e = encode_frame(&h, &[0]).unwrap();
        let err = decode(&topic("/rigcal/c/image_raw"), e.schema.name, 0, &e.cdr).unwrap_err();
        assert!(
            matches!(&err, DecodeError::UnsupportedEncoding { encoding } if encoding == "unknown"),
            "{err}"
        );
        // Bytes cut short are damage, not a contract error.
        let err = decode(&topic("/rigcal/c/image_raw"), e.schema.name, 0, &e.cdr[..9]).unwrap_err();
        assert!(matches!(err, DecodeError::Malformed(_)), "{err}");
    }
}

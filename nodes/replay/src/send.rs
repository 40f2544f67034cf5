//! Turning a planned message into loaned iceoryx2 samples on the node's
//! outputs.
//!
//! Contract: each [`Planned`] goes to the output that carries its type
//! and camera, or nowhere ([`Sent::Skipped`]); what is sent says which
//! acknowledgement answers it, so lockstep knows what to wait for. Key
//! design decision: bad input never ends the node here. An image that
//! cannot be decoded is reported and sent as an empty frame, so the
//! sequence has no gap and lockstep still gets its acknowledgement; only a
//! failing port is an error.

use rigcal_messages::*;
use rigcal_pipeline::PortType;
use rigcal_runtime::{Output, Runtime, SliceOutput};

use crate::{AckKey, Planned, ReplayError, ReplayItem};

/// The node's output ports, by what they carry.
pub(crate) struct Outputs<'rt> {
    /// Frame outputs, by camera id (the port name is the camera).
    frames: Vec<(String, SliceOutput<'rt, FrameHeader>)>,
    corners: Option<Output<'rt, Corners>>,
    poses: Option<Output<'rt, Pose>>,
    lift: Option<Output<'rt, LiftState>>,
    commands: Option<Output<'rt, Command>>,
}

/// What [`Outputs::send`] did with a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Sent {
    /// Sent; this acknowledgement answers it.
    Acked(AckKey),
    /// Not sent: no output carries it.
    Skipped,
}

impl Sent {
    /// The acknowledgement that answers what was sent, if anything was.
    pub(crate) fn ack(self) -> Option<AckKey> {
        match self {
            Self::Acked(key) => Some(key),
            Self::Skipped => None,
        }
    }
}

fn acked(stream: AckStream, camera: CameraId, seq: u64) -> Sent {
    Sent::Acked(AckKey {
        stream,
        camera,
        seq,
    })
}

impl<'rt> Outputs<'rt> {
    /// Opens every output the node's config lists (outputs of other types
    /// are the validator's business and ignored here).
    pub(crate) fn open(rt: &'rt Runtime) -> Result<Self, ReplayError> {
        let mut out = Self {
            frames: Vec::new(),
            corners: None,
            poses: None,
            lift: None,
            commands: None,
        };
        for p in &rt.config().outputs {
            match p.ty {
                PortType::Frame => out
                    .frames
                    .push((p.port.clone(), rt.slice_output::<FrameHeader>(&p.port)?)),
                PortType::Corners => out.corners = Some(rt.output::<Corners>(&p.port)?),
                PortType::Pose => out.poses = Some(rt.output::<Pose>(&p.port)?),
                PortType::LiftState => out.lift = Some(rt.output::<LiftState>(&p.port)?),
                PortType::Command => out.commands = Some(rt.output::<Command>(&p.port)?),
                _ => {}
            }
        }
        Ok(out)
    }

    /// A frame output with fewer subscribers than its configured consumers:
    /// `(port, consumers, connected)` of the last such one. Frames have no
    /// history, so a frame sent before its consumers connect is lost.
    pub(crate) fn missing_consumer(&self) -> Option<(String, usize, usize)> {
        let mut missing = None;
        for (name, port) in &self.frames {
            if port.subscriber_count() < port.port().consumers {
                missing = Some((name.clone(), port.port().consumers, port.subscriber_count()));
            }
        }
        missing
    }

    fn frame_port(&self, camera: &str) -> Option<&SliceOutput<'rt, FrameHeader>> {
        self.frames
            .iter()
            .find(|(c, _)| c == camera)
            .map(|(_, port)| port)
    }

    /// Sends `item` on the output that carries it.
    pub(crate) fn send(&self, item: &Planned) -> Result<Sent, ReplayError> {
        let id = |c: &str| CameraId::new(c).unwrap_or_default();
        match item {
            Planned::ImageFile {
                camera,
                seq,
                stamp_ns,
                path,
            } => {
                let Some(port) = self.frame_port(camera) else {
                    return Ok(Sent::Skipped);
                };
                let decoded = rigcal_imageio::read_gray(path);
                send_decoded(port, id(camera), *seq, *stamp_ns, &path.display(), decoded)
            }
            Planned::EndOfStream {
                camera,
                seq,
                stamp_ns,
            } => {
                let mut sent = Sent::Skipped;
                if let Some(port) = self.frame_port(camera) {
                    port.send_copy(FrameHeader::end_of_stream(*seq, *stamp_ns, id(camera)), &[])?;
                    sent = acked(AckStream::Frame, id(camera), *seq);
                }
                if let (Some(port), None) = (&self.corners, self.frame_port(camera)) {
                    let h = FrameHeader::end_of_stream(*seq, *stamp_ns, id(camera));
                    let mut c = Corners::empty(&h, 0, 0);
                    c.flags = FLAG_END_OF_STREAM;
                    port.send(c)?;
                    sent = acked(AckStream::Frame, id(camera), *seq);
                }
                Ok(sent)
            }
            Planned::Item(ReplayItem::Frame { header, pixels }) => {
                let Some(port) = self.frame_port(header.camera_id.as_str()) else {
                    return Ok(Sent::Skipped);
                };
                port.send_copy(*header, pixels)?;
                Ok(acked(AckStream::Frame, header.camera_id, header.seq))
            }
            Planned::Item(ReplayItem::CompressedFrame {
                camera,
                seq,
                stamp_ns,
                data,
                ..
            }) => {
                let Some(port) = self.frame_port(camera.as_str()) else {
                    return Ok(Sent::Skipped);
                };
                // The bytes say what they are; `format` is only a label.
                let source = format!("{camera} frame {seq}");
                let decoded = rigcal_imageio::decode_gray(data);
                send_decoded(port, *camera, *seq, *stamp_ns, &source, decoded)
            }
            Planned::Item(ReplayItem::Corners(c)) => match &self.corners {
                // Corners go straight to the solver only when no frame
                // output carries this camera (otherwise the detector
                // recomputes them).
                Some(port) if self.frame_port(c.camera_id.as_str()).is_none() => {
                    port.send(**c)?;
                    Ok(acked(AckStream::Frame, c.camera_id, c.frame_seq))
                }
                _ => Ok(Sent::Skipped),
            },
            // Poses, lift states and commands go to the solver, which
            // acknowledges each once journaled (the validator makes sure
            // the acknowledging node reads them in lockstep).
            Planned::Item(ReplayItem::Pose(p)) => match &self.poses {
                Some(port) => {
                    port.send(*p)?;
                    let stream = match p.frame() {
                        Ok(PoseFrame::Odom) => AckStream::PoseOdom,
                        _ => AckStream::PoseMap,
                    };
                    Ok(acked(stream, CameraId::default(), p.seq))
                }
                None => Ok(Sent::Skipped),
            },
            Planned::Item(ReplayItem::Lift(l)) => match &self.lift {
                Some(port) => {
                    port.send(*l)?;
                    Ok(acked(AckStream::Lift, CameraId::default(), l.seq))
                }
                None => Ok(Sent::Skipped),
            },
            // A recorded session's sequencer commands stand in for the
            // sequencer when replayed.
            Planned::Item(ReplayItem::Command(c)) => match &self.commands {
                Some(port) => {
                    port.send(*c)?;
                    Ok(acked(AckStream::Command, CameraId::default(), c.seq))
                }
                None => Ok(Sent::Skipped),
            },
            // Outputs of the pipeline itself (results, acknowledgements)
            // are recomputed by the replayed run, not replayed.
            Planned::Item(ReplayItem::Ack(_) | ReplayItem::Result { .. }) => Ok(Sent::Skipped),
        }
    }
}

/// Sends an image decoded to Gray8 (the detector's input) as frame `seq`.
/// An image that cannot be decoded is reported and skipped, as `rigcal
/// calibrate` does, but still sent as an empty frame: the sequence has no
/// gap and lockstep gets its acknowledgement.
fn send_decoded(
    port: &SliceOutput<'_, FrameHeader>,
    camera: CameraId,
    seq: u64,
    stamp_ns: u64,
    source: &dyn std::fmt::Display,
    decoded: Result<rigcal_imageio::GrayBuffer, rigcal_imageio::DecodeError>,
) -> Result<Sent, ReplayError> {
    let gray = decoded.unwrap_or_else(|e| {
        eprintln!("skipping unreadable image {source}: {e}");
        rigcal_imageio::GrayBuffer {
            data: Vec::new(),
            width: 0,
            height: 0,
        }
    });
    let (w, h) = (gray.width as u32, gray.height as u32);
    let header = FrameHeader::new(seq, stamp_ns, camera, w, h, PixelFormat::Gray8);
    port.send_copy(header, &gray.data)?;
    Ok(acked(AckStream::Frame, camera, seq))
}

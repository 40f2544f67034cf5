//! The one intake: pipeline messages (corners, localization and odometry
//! poses, lift states, sequencer commands, registered depth frames) in,
//! session [`Event`]s out, as journal-ready [`Entry`]s.
//!
//! Contract: the solver node, `rigcal solve-session` and the live nodes feed
//! every message through [`Intake::accept`] and push what comes back into a
//! [`SessionAssembler`](crate::SessionAssembler) (the solver journals it
//! first). So the rules below hold the same way in every command:
//!
//! * corners of a camera not in the pipeline's `[[cameras]]`, of another
//!   board, or with fewer than `min_corners` (at least 4) finite corners are
//!   refused with the reason;
//! * a message whose (stream, camera, sequence number) was taken before is a
//!   **resend** when its stamp is the same (lockstep replay resends what was
//!   not acknowledged): ignored silently; with another stamp the sequence
//!   number **repeats** (a writer that left it at 0, say): refused, and the
//!   first such message of a stream adds a [`Event::Note`] that names the
//!   stream, so the result says why views are missing;
//! * localization (map) and odometry (odom) poses, the height of an idle
//!   lift and waypoint commands become events; a pose or lift state that
//!   cannot be used (not finite, a lift fault, unknown codes) becomes a note;
//! * registered Depth16 frames pair with the reference camera's corners of
//!   the same frame ([`DepthPairing`]), whichever comes first.
//!
//! Key design decision: the intake keys every message by what the
//! acknowledgement names (stream, id, sequence number), so the identity that
//! makes a resend a duplicate is the one lockstep replay uses, and the
//! solver's journal (a list of [`Entry`]) restores the intake exactly
//! ([`Intake::restore`]).

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::UnitQuaternion;
use rigcal_math::extrinsics::Planar;
use rigcal_messages::{
    AckStream, CameraId, Command, CommandKind, Corners, FrameHeader, LiftMotion, LiftState,
    PixelFormat, Pose, PoseFrame,
};
use serde::{Deserialize, Serialize};

use crate::{DepthPairing, Event};

/// A message the intake takes (borrowed from shared memory or a recording).
#[derive(Debug, Clone, Copy)]
pub enum IntakeMessage<'a> {
    /// A camera's corners of one frame, or its end of stream.
    Corners(&'a Corners),
    /// A localization (`map`) or odometry (`odom`) pose of the base.
    Pose(&'a Pose),
    /// A lift state.
    Lift(&'a LiftState),
    /// A sequencer command.
    Command(&'a Command),
    /// A registered depth frame (Depth16, little-endian mm) of the
    /// reference camera, with its pixels.
    Depth(&'a FrameHeader, &'a [u8]),
}

/// The identity of a message: (acknowledgement stream code, camera or depth
/// id, sequence number).
pub type MessageKey = (u32, String, u64);

impl IntakeMessage<'_> {
    /// What the acknowledgement of this message names: stream, id (empty
    /// for robot messages), sequence number and the flags to echo.
    pub fn ack_fields(&self) -> (AckStream, CameraId, u64, u32) {
        match self {
            // Only the end-of-stream bit is echoed: the unlabelled-grid
            // bits of a Corners message describe its payload.
            Self::Corners(c) => (
                AckStream::Frame,
                c.camera_id,
                c.frame_seq,
                c.flags & rigcal_messages::FLAG_END_OF_STREAM,
            ),
            Self::Depth(h, _) => (AckStream::Frame, h.camera_id, h.seq, h.flags),
            Self::Pose(p) => (
                match p.frame() {
                    Ok(PoseFrame::Odom) => AckStream::PoseOdom,
                    _ => AckStream::PoseMap,
                },
                CameraId::default(),
                p.seq,
                0,
            ),
            Self::Lift(l) => (AckStream::Lift, CameraId::default(), l.seq, 0),
            Self::Command(c) => (AckStream::Command, CameraId::default(), c.seq, 0),
        }
    }

    /// The message's stamp (ns).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::Corners(c) => c.stamp_ns,
            Self::Depth(h, _) => h.stamp_ns,
            Self::Pose(p) => p.stamp_ns,
            Self::Lift(l) => l.stamp_ns,
            Self::Command(c) => c.stamp_ns,
        }
    }

    fn key(&self) -> MessageKey {
        let (stream, id, seq, _) = self.ack_fields();
        (stream.code(), id.as_str().to_string(), seq)
    }
}

/// One stamped event of the session with the identity of the message it
/// came from: what the solver journals (one JSON line each) and what goes
/// into the assembler.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    /// `AckStream` code of the message.
    pub stream: u32,
    /// Camera (or depth source) id for frames and corners; empty otherwise.
    pub id: String,
    /// The message's sequence number on its stream.
    pub seq: u64,
    /// Stamp the event is ordered by (ns).
    pub stamp_ns: u64,
    /// The session event; absent for a camera's end of stream.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event: Option<Event>,
}

impl Entry {
    /// The identity of the message the entry came from.
    pub fn key(&self) -> MessageKey {
        (self.stream, self.id.clone(), self.seq)
    }
}

/// What [`Intake::accept`] made of a message.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Taken {
    /// Entries to record, in order (none for a resend or a refused message;
    /// a note for a repeated sequence number or an unusable robot message).
    pub entries: Vec<Entry>,
    /// Why the message was not used, when it was not.
    pub rejected: Option<String>,
    /// True for a resend of a message already taken.
    pub duplicate: bool,
    /// True for corners too like a view already taken
    /// ([`IntakeConfig::min_view_distance`]): not used, and not an error.
    pub similar: bool,
}

/// The intake's settings: the pipeline's board, cameras and solver params.
#[derive(Debug, Clone, PartialEq)]
pub struct IntakeConfig {
    /// Inner corners of the board, columns x rows.
    pub board: (u32, u32),
    /// The pipeline's cameras; `None` takes every camera.
    pub cameras: Option<Vec<String>>,
    /// Views need at least this many finite corners (and at least 4).
    pub min_corners: usize,
    /// The camera depth is registered to; `None`: the first of `cameras`,
    /// else the first camera whose corners arrive.
    pub reference: Option<String>,
    /// Corners are taken only when they differ from every view of their
    /// camera taken so far by more than this (ROS camera_calibration's
    /// sample distance, [`rigcal_guide::ViewSelector`]); 0 takes every view.
    /// For hand-held calibration from a live camera.
    pub min_view_distance: f64,
}

/// The intake as a step function. See the module docs.
#[derive(Debug, Clone)]
pub struct Intake {
    config: IntakeConfig,
    /// Stamp of the first message taken with each key.
    seen: BTreeMap<MessageKey, u64>,
    /// Streams (code, id) whose repeated sequence numbers were noted.
    repeated: BTreeSet<(u32, String)>,
    /// Depth frames and the reference camera's corners, paired by frame; a
    /// pair comes back with the depth frame's id and stamp.
    depth: DepthPairing<(String, u64)>,
    /// Per camera, the views taken (for `min_view_distance`).
    selectors: BTreeMap<String, rigcal_guide::ViewSelector>,
}

/// The base pose of a `Pose` in the plane: x, y (m) and the yaw (rad) of
/// its quaternion.
pub fn planar(p: &Pose) -> Planar {
    let q = &p.orientation_xyzw;
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    Planar::new(p.position[0], p.position[1], rot.euler_angles().2)
}

impl Intake {
    /// An intake with nothing taken yet.
    pub fn new(config: IntakeConfig) -> Self {
        let reference = config
            .reference
            .clone()
            .or_else(|| config.cameras.as_ref().and_then(|c| c.first().cloned()));
        Self {
            config,
            seen: BTreeMap::new(),
            repeated: BTreeSet::new(),
            depth: DepthPairing::new(reference),
            selectors: BTreeMap::new(),
        }
    }

    /// The reference camera (depth is registered to it; it is the parent of
    /// camera-to-camera extrinsics), once known.
    pub fn reference(&self) -> Option<&str> {
        self.depth.camera()
    }

    /// Takes one message: what it adds to the session, or why nothing.
    pub fn accept(&mut self, m: IntakeMessage<'_>) -> Taken {
        let key = m.key();
        let stamp = m.stamp_ns();
        let mut out = Taken::default();
        if let Some(&first) = self.seen.get(&key) {
            if first == stamp {
                out.duplicate = true;
                return out;
            }
            let why = format!(
                "{} sequence number {} repeats (stamps {first} and {stamp} ns): sequence numbers must be unique per topic; the later messages with it are ignored",
                stream_name(&key),
                key.2
            );
            if self.repeated.insert((key.0, key.1.clone())) {
                out.entries.push(Entry {
                    stream: key.0,
                    id: key.1.clone(),
                    seq: key.2,
                    stamp_ns: stamp,
                    event: Some(Event::Note { text: why.clone() }),
                });
            }
            out.rejected = Some(why);
            return out;
        }
        let entry = |stamp_ns: u64, event: Option<Event>| Entry {
            stream: key.0,
            id: key.1.clone(),
            seq: key.2,
            stamp_ns,
            event,
        };
        let result: Result<Vec<Entry>, String> = match m {
            // A frame without a board (a live camera's usual case) is no
            // fault of the message: nothing to take, nothing to say.
            IntakeMessage::Corners(c)
                if !c.is_end_of_stream()
                    && c.unlabelled_grid().is_none()
                    && c.points().iter().all(Option::is_none) =>
            {
                Ok(Vec::new())
            }
            IntakeMessage::Corners(c) => match self.corners(c) {
                Ok(Some(event)) if !self.distinct(&event) => {
                    out.similar = true;
                    Ok(Vec::new())
                }
                taken => taken.map(|event| vec![entry(c.stamp_ns, event)]),
            },
            IntakeMessage::Depth(h, pixels) => self.depth(h, pixels),
            // A robot message that cannot be used becomes a note, so the
            // result says so.
            IntakeMessage::Pose(_) | IntakeMessage::Lift(_) | IntakeMessage::Command(_) => {
                Ok(match robot_event(m) {
                    Ok(e) => e
                        .map(|event| entry(stamp, Some(event)))
                        .into_iter()
                        .collect(),
                    Err(why) => {
                        out.rejected = Some(why.clone());
                        vec![entry(
                            stamp,
                            Some(Event::Note {
                                text: format!("{why}; ignored"),
                            }),
                        )]
                    }
                })
            }
        };
        // Marked seen even when refused: a resend is a duplicate.
        self.seen.insert(key, stamp);
        match result {
            Ok(entries) => {
                // Reference corners may complete a depth pair: its entry
                // comes right after them.
                for e in entries {
                    let paired = self.pair(&e);
                    out.entries.push(e);
                    if let Some(d) = paired {
                        self.seen.entry(d.key()).or_insert(d.stamp_ns);
                        out.entries.push(d);
                    }
                }
            }
            Err(why) => out.rejected = Some(why),
        }
        out
    }

    /// Restores an entry taken before (the solver's journal after a
    /// restart): its message counts as seen, and reference corners wait for
    /// their depth again. Returns the depth entry those corners complete
    /// (none right after a restart: held depth frames are not journaled).
    pub fn restore(&mut self, e: &Entry) -> Option<Entry> {
        self.seen.entry(e.key()).or_insert(e.stamp_ns);
        if let Some(event) = &e.event {
            self.distinct(event);
        }
        if let Some(Event::Note { .. }) = &e.event {
            if self.seen.get(&e.key()) != Some(&e.stamp_ns) {
                self.repeated.insert((e.stream, e.id.clone()));
            }
        }
        self.pair(e)
    }

    /// Whether a corners event is new enough for its camera (always, with
    /// `min_view_distance` 0); other events always are. Takes it if so.
    fn distinct(&mut self, event: &Event) -> bool {
        let Event::Corners {
            camera,
            image_size,
            corners,
            ..
        } = event
        else {
            return true;
        };
        let (cols, rows) = self.config.board;
        let points: Vec<_> = corners
            .iter()
            .map(|c| c.map(|[x, y]| nalgebra::Vector2::new(x, y)))
            .collect();
        self.selectors
            .entry(camera.clone())
            .or_insert_with(|| rigcal_guide::ViewSelector::new(self.config.min_view_distance))
            .offer(&points, cols as usize, rows as usize, *image_size)
    }

    /// Feeds reference corners to the depth pairing.
    fn pair(&mut self, e: &Entry) -> Option<Entry> {
        let Some(Event::Corners {
            camera, corners, ..
        }) = &e.event
        else {
            return None;
        };
        self.depth
            .corners(camera, e.seq, corners)
            .map(|((id, stamp_ns), event)| Entry {
                stream: AckStream::Frame.code(),
                id,
                seq: e.seq,
                stamp_ns,
                event: Some(event),
            })
    }

    /// A corners message as a session event (`None`: end of stream).
    fn corners(&self, c: &Corners) -> Result<Option<Event>, String> {
        let camera = c.camera_id.as_str();
        if let Some(cameras) = &self.config.cameras {
            if !cameras.iter().any(|k| k == camera) {
                return Err(format!("corners of unknown camera `{camera}`"));
            }
        }
        if c.is_end_of_stream() {
            return Ok(None);
        }
        let (cols, rows) = self.config.board;
        if (c.board_cols, c.board_rows) != (cols, rows) {
            return Err(format!(
                "{camera} frame {} has a {}x{} board, not {cols}x{rows}",
                c.frame_seq, c.board_cols, c.board_rows,
            ));
        }
        if let Some(g) = c.unlabelled_grid() {
            let corners: Vec<Option<[f64; 2]>> =
                g.corners.iter().map(|p| p.map(|(x, y)| [x, y])).collect();
            let count = corners.iter().flatten().count();
            if count < self.config.min_corners.max(4) {
                return Err(format!(
                    "{camera} frame {}: an unlabelled grid of {count} corners (need {})",
                    c.frame_seq, self.config.min_corners
                ));
            }
            return Ok(Some(Event::UnlabelledGrid {
                camera: camera.to_string(),
                frame_seq: c.frame_seq,
                image_size: [c.image_width, c.image_height],
                grid: crate::GridRecord {
                    rows: g.rows as usize,
                    cols: g.cols as usize,
                    dark_even: g.dark_even,
                    sides: g.sides,
                    corners,
                },
            }));
        }
        let points: Vec<Option<[f64; 2]>> = c
            .points()
            .into_iter()
            .map(|p| {
                p.filter(|(x, y)| x.is_finite() && y.is_finite())
                    .map(|(x, y)| [x, y])
            })
            .collect();
        let count = points.iter().filter(|p| p.is_some()).count();
        if count < self.config.min_corners.max(4) {
            return Err(format!(
                "{camera} frame {}: {count} corners (need {})",
                c.frame_seq, self.config.min_corners
            ));
        }
        Ok(Some(Event::Corners {
            camera: camera.to_string(),
            frame_seq: c.frame_seq,
            image_size: [c.image_width, c.image_height],
            corners: points,
        }))
    }

    /// A depth frame: sampled at its corners when they are here, else held.
    fn depth(&mut self, h: &FrameHeader, pixels: &[u8]) -> Result<Vec<Entry>, String> {
        if h.is_end_of_stream() {
            return Ok(Vec::new());
        }
        match h.pixel_format() {
            Ok(PixelFormat::Depth16) => {}
            Ok(other) => {
                return Err(format!(
                    "depth input: frame {} of `{}` is {other:?}, not Depth16",
                    h.seq, h.camera_id
                ))
            }
            Err(e) => return Err(format!("depth input: frame {}: {e}", h.seq)),
        }
        let tag = (h.camera_id.as_str().to_string(), h.stamp_ns);
        Ok(self
            .depth
            .depth(tag, h.seq, h.width, h.height, pixels)
            .map(|((id, stamp_ns), event)| Entry {
                stream: AckStream::Frame.code(),
                id,
                seq: h.seq,
                stamp_ns,
                event: Some(event),
            })
            .into_iter()
            .collect())
    }
}

/// A stream's name for messages: `frames of rgb`, `map poses`, ...
fn stream_name((code, id, _): &MessageKey) -> String {
    match AckStream::try_from(*code) {
        Ok(AckStream::Frame) => format!("camera `{id}`:"),
        Ok(AckStream::PoseMap) => "map poses:".into(),
        Ok(AckStream::PoseOdom) => "odom poses:".into(),
        Ok(AckStream::Lift) => "lift states:".into(),
        Ok(AckStream::Command) => "commands:".into(),
        Err(_) => format!("stream {code}:"),
    }
}

/// What a pose, lift state or command adds to a session: localization /
/// odometry poses, the height of an idle lift, waypoint commands.
/// `Ok(None)`: nothing to add (a moving lift, a capture or lift command);
/// `Err`: why the message cannot be used (non-finite values, a lift fault,
/// unknown codes).
fn robot_event(m: IntakeMessage<'_>) -> Result<Option<Event>, String> {
    match m {
        IntakeMessage::Pose(p) => {
            if !(p.position.iter().chain(&p.orientation_xyzw)).all(|v| v.is_finite()) {
                return Err(format!("pose {} is not finite", p.seq));
            }
            let pose = planar(p);
            match p.frame() {
                Ok(PoseFrame::Map) => Ok(Some(Event::localization(pose))),
                Ok(PoseFrame::Odom) => Ok(Some(Event::odometry(pose))),
                // A simulator's truth is never a measurement.
                Ok(PoseFrame::Truth) => Ok(None),
                Err(e) => Err(format!("pose {}: {e}", p.seq)),
            }
        }
        IntakeMessage::Lift(l) => match l.motion() {
            Ok(LiftMotion::Idle) if l.height_mm.is_finite() => Ok(Some(Event::Lift {
                height_m: l.height_mm * 1e-3,
            })),
            Ok(LiftMotion::Idle) => Err(format!("lift state {}: height is not finite", l.seq)),
            // A moving lift's height is not where the board will be.
            Ok(LiftMotion::Moving) => Ok(None),
            Ok(LiftMotion::Fault) => Err(format!(
                "lift state {}: fault: {}",
                l.seq,
                l.last_error().unwrap_or("no text")
            )),
            Err(e) => Err(format!("lift state {}: {e}", l.seq)),
        },
        IntakeMessage::Command(c) => match c.kind() {
            Ok(CommandKind::GoToWaypoint) => Ok(Some(Event::GoToWaypoint {
                waypoint: c.waypoint,
            })),
            Ok(CommandKind::CaptureNow) => Ok(Some(Event::Capture)),
            Ok(CommandKind::RejectCapture) => Ok(Some(Event::CaptureRejected)),
            Ok(_) => Ok(None),
            Err(e) => Err(format!("command {}: {e}", c.seq)),
        },
        IntakeMessage::Corners(_) | IntakeMessage::Depth(..) => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_messages::{Corner, FLAG_END_OF_STREAM};

    fn intake() -> Intake {
        Intake::new(IntakeConfig {
            min_view_distance: 0.0,
            board: (9, 6),
            cameras: Some(vec!["rgb".into()]),
            min_corners: 6,
            reference: None,
        })
    }

    fn corners(cam: &str, seq: u64, stamp: u64, n: usize) -> Corners {
        let h = FrameHeader::new(
            seq,
            stamp,
            CameraId::new(cam).unwrap(),
            640,
            480,
            PixelFormat::Gray8,
        );
        let mut c = Corners::empty(&h, 9, 6);
        for (i, k) in c.corners.iter_mut().take(n).enumerate() {
            *k = Corner {
                x: (i % 9) as f64 * 10.0,
                y: (i / 9) as f64 * 10.0,
                quality: 1.0,
                valid: 1,
            };
        }
        c.count = n as u32;
        c
    }

    #[test]
    fn resends_are_silent_and_repeated_sequence_numbers_are_noted_once() {
        let mut i = intake();
        let a = i.accept(IntakeMessage::Corners(&corners("rgb", 0, 100, 54)));
        assert_eq!(a.entries.len(), 1);
        let again = i.accept(IntakeMessage::Corners(&corners("rgb", 0, 100, 54)));
        assert!(again.duplicate && again.entries.is_empty() && again.rejected.is_none());
        // Another frame with the same sequence number: refused, noted once.
        let b = i.accept(IntakeMessage::Corners(&corners("rgb", 0, 200, 54)));
        let Some(Event::Note { text }) = &b.entries[0].event else {
            panic!("{b:?}")
        };
        assert!(
            text.contains("camera `rgb`") && text.contains("repeats"),
            "{text}"
        );
        let c = i.accept(IntakeMessage::Corners(&corners("rgb", 0, 300, 54)));
        assert!(c.entries.is_empty() && c.rejected.unwrap().contains("repeats"));
    }

    #[test]
    fn min_corners_board_and_camera_are_checked_and_end_of_stream_passes() {
        let mut i = intake();
        let few = i.accept(IntakeMessage::Corners(&corners("rgb", 1, 1, 5)));
        assert!(few.rejected.unwrap().contains("5 corners (need 6)"));
        let stranger = i.accept(IntakeMessage::Corners(&corners("nope", 2, 2, 54)));
        assert!(stranger.rejected.unwrap().contains("unknown camera `nope`"));
        let mut eos = corners("rgb", 3, 3, 0);
        eos.flags = FLAG_END_OF_STREAM;
        let e = i.accept(IntakeMessage::Corners(&eos));
        assert_eq!(e.entries.len(), 1);
        assert!(e.entries[0].event.is_none());
    }

    #[test]
    fn restored_entries_make_resends_duplicates() {
        let mut i = intake();
        let a = i.accept(IntakeMessage::Corners(&corners("rgb", 4, 40, 54)));
        let mut j = intake();
        for e in &a.entries {
            j.restore(e);
        }
        assert!(
            j.accept(IntakeMessage::Corners(&corners("rgb", 4, 40, 54)))
                .duplicate
        );
    }
}

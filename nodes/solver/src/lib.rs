//! The solver node: accumulates every message of a calibration session —
//! corners per camera, and on a robot the sequencer's waypoint commands,
//! localization and odometry poses, lift states and registered depth —
//! journals each before acknowledging it, and when every camera's stream
//! ended (or reached `target_views`) solves the whole session at once:
//! intrinsics per camera, camera-to-camera, and with a `[scene]` the
//! camera-to-base extrinsic by every method (`rigcal_session::solve`).
//!
//! Contract: the solve is `rigcal_session::solve`, the very function of
//! `rigcal solve-session`, and intrinsics use the options `rigcal calibrate`
//! builds from the same settings, so a pipeline run, the offline session
//! solve and `rigcal calibrate` on the same views give the same numbers.
//! Views are associated with poses and lift heights by stamp, not by
//! arrival (the detector delays corners; poses are not delayed), and enter
//! the solve in stamp order whatever order, or how many times, they
//! arrived in.
//!
//! Results: one `CalibrationResult` per camera (its calibration.json with
//! the extrinsics whose child it is), preceded by the run's summary (flag
//! [`FLAG_SUMMARY`]: every extrinsic, every method that could not run and
//! why, and the notes).
//!
//! Key design decision: the journal (`<run_dir>/<node>.journal.jsonl`, one
//! JSON line per accepted message or end of stream) is written and flushed
//! *before* the acknowledgement goes out. Replay in lockstep resends what
//! was not acknowledged, so a solver killed at any instant and restarted
//! by the launcher reloads the journal, ignores the duplicates, and loses
//! nothing. (A flushed write survives the death of the process; surviving
//! a power cut would also need an fsync, which a calibration run does not
//! warrant per message.) One exception: a depth frame that arrives before
//! its camera's corners is held in memory until they come (bounded), and is
//! lost if the solver dies in between; the journal keeps depth only as the
//! sampled value at each corner.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::UnitQuaternion;
use rigcal_math::calibrate::{CalibrationOptions, FixedParameters};
use rigcal_math::extrinsics::Planar;
use rigcal_math::Board;
use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, PortType, SolverParams};
use rigcal_runtime::{AnyInput, Received, Runtime, RuntimeError, Wake};
use rigcal_session::{DepthPairing, Event, Scene, SessionAssembler};
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum SolverNodeError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("this node's params are not solver params")]
    WrongParams,
    #[error("board: {0}")]
    Board(String),
    #[error("{0}")]
    Scene(String),
    #[error("journal {path}: {source}")]
    Journal {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("result output `{port}`: {consumers} consumer(s) expected, {connected} connected after {waited_ms} ms")]
    ConsumersMissing {
        port: String,
        consumers: usize,
        connected: usize,
        waited_ms: u64,
    },
}

impl rigcal_runtime::NodeError for SolverNodeError {}

/// One journal line: the message's identity (for duplicates) and what the
/// session solve takes from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JournalEntry {
    /// [`AckStream`] code of the message.
    pub stream: u32,
    /// Camera (or depth source) id for frames and corners; empty otherwise.
    pub id: String,
    pub seq: u64,
    pub stamp_ns: u64,
    /// The session event; absent for a camera's end of stream.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event: Option<Event>,
}

impl JournalEntry {
    fn key(&self) -> (u32, String, u64) {
        (self.stream, self.id.clone(), self.seq)
    }
}

/// A message the solver takes.
#[derive(Debug, Clone, Copy)]
pub enum Message<'a> {
    Corners(&'a Corners),
    Pose(&'a Pose),
    Lift(&'a LiftState),
    Command(&'a Command),
    /// A registered depth frame (Depth16) of the reference camera.
    Depth(&'a FrameHeader, &'a [u8]),
}

/// What [`SolverStep::accept`] made of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Entries to journal before acknowledging (none for a duplicate or an
    /// unusable message).
    pub journal: Vec<JournalEntry>,
    /// The acknowledgement to send once journaled.
    pub ack: Ack,
    /// Why the message was not used, when it was not.
    pub rejected: Option<String>,
}

#[derive(Debug, Default, Clone)]
struct CameraState {
    views: usize,
    ended: bool,
    last_stamp: u64,
}

/// A camera's result: the calibration.json document, or why not.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraResult {
    pub camera: String,
    pub stamp_ns: u64,
    pub document: Result<String, String>,
}

/// Everything one session solve publishes.
#[derive(Debug, Clone, PartialEq)]
pub struct Results {
    /// The summary document (summary.json).
    pub summary: String,
    pub cameras: Vec<CameraResult>,
}

/// The solver as a step function over messages.
pub struct SolverStep {
    params: SolverParams,
    board: Board,
    options: CalibrationOptions,
    scene: Option<Scene>,
    cameras: BTreeMap<String, CameraState>,
    seen: BTreeSet<(u32, String, u64)>,
    session: SessionAssembler,
    /// Depth frames and the reference camera's corners, paired by frame;
    /// a pair comes back with the depth frame's id and stamp.
    depth: DepthPairing<(String, u64)>,
    solved: bool,
}

/// The base pose of a `Pose` in the plane: x, y and the yaw of its
/// quaternion.
pub fn planar(p: &Pose) -> Planar {
    let q = &p.orientation_xyzw;
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    Planar::new(p.position[0], p.position[1], rot.euler_angles().2)
}

/// The journal entry of a depth pair: keyed by the depth frame (id, seq)
/// so a resent depth frame is a duplicate.
fn depth_entry((id, stamp_ns): (String, u64), seq: u64, event: Event) -> JournalEntry {
    JournalEntry {
        stream: AckStream::Frame.code(),
        id,
        seq,
        stamp_ns,
        event: Some(event),
    }
}

/// The stamp of a pose, lift state or command (0 for other messages).
pub fn robot_stamp(m: Message<'_>) -> u64 {
    match m {
        Message::Pose(p) => p.stamp_ns,
        Message::Lift(l) => l.stamp_ns,
        Message::Command(c) => c.stamp_ns,
        Message::Corners(_) | Message::Depth(..) => 0,
    }
}

/// What a pose, lift state or command adds to a session, with its stamp:
/// localization / odometry poses, the height of an idle lift, waypoint
/// commands. `Ok(None)`: nothing to add (a moving lift, a capture or lift
/// command, or a corners or depth message, which need the solver's state);
/// `Err`: why the message cannot be used (non-finite values, a lift
/// fault, unknown codes). `rigcal solve-session` reads recordings with it.
pub fn robot_event(m: Message<'_>) -> Result<Option<(u64, Event)>, String> {
    match m {
        Message::Pose(p) => {
            if !(p.position.iter().chain(&p.orientation_xyzw)).all(|v| v.is_finite()) {
                return Err(format!("pose {} is not finite", p.seq));
            }
            let pose = planar(p);
            match p.frame() {
                Ok(PoseFrame::Map) => Ok(Some((p.stamp_ns, Event::localization(pose)))),
                Ok(PoseFrame::Odom) => Ok(Some((p.stamp_ns, Event::odometry(pose)))),
                Err(e) => Err(format!("pose {}: {e}", p.seq)),
            }
        }
        Message::Lift(l) => match l.motion() {
            Ok(LiftMotion::Idle) if l.height_mm.is_finite() => Ok(Some((
                l.stamp_ns,
                Event::Lift {
                    height_m: l.height_mm * 1e-3,
                },
            ))),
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
        Message::Command(c) => match c.kind() {
            Ok(CommandKind::GoToWaypoint) => Ok(Some((
                c.stamp_ns,
                Event::GoToWaypoint {
                    waypoint: c.waypoint,
                },
            ))),
            Ok(_) => Ok(None),
            Err(e) => Err(format!("command {}: {e}", c.seq)),
        },
        Message::Corners(_) | Message::Depth(..) => Ok(None),
    }
}

impl SolverStep {
    pub fn new(
        params: SolverParams,
        board: &rigcal_pipeline::BoardSpec,
        cameras: &[String],
        scene: Option<&rigcal_session::SceneConfig>,
    ) -> Result<Self, SolverNodeError> {
        let board = Board::new(board.cols as usize, board.rows as usize, board.square_m)
            .map_err(|e| SolverNodeError::Board(e.to_string()))?;
        let model = params.model;
        // Exactly what `rigcal calibrate` builds for `--model M [--fix-k3]`.
        let options = CalibrationOptions {
            model,
            fix: FixedParameters {
                k3: params.fix_k3,
                ..FixedParameters::default()
            },
            ..CalibrationOptions::default()
        };
        let scene = scene
            .map(Scene::from_config)
            .transpose()
            .map_err(|e| SolverNodeError::Scene(e.to_string()))?;
        let reference = params
            .reference
            .clone()
            .or_else(|| cameras.first().cloned())
            .unwrap_or_default();
        Ok(Self {
            params,
            board,
            options,
            scene,
            cameras: cameras
                .iter()
                .map(|c| (c.clone(), CameraState::default()))
                .collect(),
            seen: BTreeSet::new(),
            session: SessionAssembler::new(),
            depth: DepthPairing::new(Some(reference)),
            solved: false,
        })
    }

    /// Classifies one message, records what it adds, and says what to
    /// journal and acknowledge.
    pub fn accept(&mut self, m: Message<'_>) -> Outcome {
        let (stream, id, seq, flags) = match m {
            Message::Corners(c) => (AckStream::Frame, c.camera_id, c.frame_seq, c.flags),
            Message::Depth(h, _) => (AckStream::Frame, h.camera_id, h.seq, h.flags),
            Message::Pose(p) => (
                match p.frame() {
                    Ok(PoseFrame::Odom) => AckStream::PoseOdom,
                    _ => AckStream::PoseMap,
                },
                CameraId::default(),
                p.seq,
                0,
            ),
            Message::Lift(l) => (AckStream::Lift, CameraId::default(), l.seq, 0),
            Message::Command(c) => (AckStream::Command, CameraId::default(), c.seq, 0),
        };
        let mut out = Outcome {
            journal: Vec::new(),
            ack: Ack::new(stream, id, seq, flags),
            rejected: None,
        };
        let key = (stream.code(), id.as_str().to_string(), seq);
        if self.seen.contains(&key) {
            return out;
        }
        let entry = |stamp_ns: u64, event: Option<Event>| JournalEntry {
            stream: key.0,
            id: key.1.clone(),
            seq,
            stamp_ns,
            event,
        };
        let result: Result<Vec<JournalEntry>, String> = match m {
            Message::Corners(c) => self.corners(c).map(|event| vec![entry(c.stamp_ns, event)]),
            Message::Depth(h, pixels) => self.depth(h, pixels),
            // A robot message that cannot be used is journaled as a note,
            // so the result says so as the offline solve does.
            Message::Pose(_) | Message::Lift(_) | Message::Command(_) => Ok(match robot_event(m) {
                Ok(e) => e
                    .map(|(stamp, event)| entry(stamp, Some(event)))
                    .into_iter()
                    .collect(),
                Err(why) => {
                    out.rejected = Some(why.clone());
                    vec![entry(
                        robot_stamp(m),
                        Some(Event::Note {
                            text: format!("{why}; ignored"),
                        }),
                    )]
                }
            }),
        };
        match result {
            Ok(entries) => {
                // Reference corners may complete a depth pair: its entry is
                // journaled right after them.
                let mut journal = Vec::with_capacity(entries.len() + 1);
                for e in entries {
                    let paired = self.apply(&e);
                    journal.push(e);
                    if let Some(d) = paired {
                        self.apply(&d);
                        journal.push(d);
                    }
                }
                let entries = journal;
                // Marked seen even when nothing is journaled: a resend is
                // a duplicate.
                self.seen.insert(key);
                out.journal = entries;
            }
            Err(why) => {
                self.seen.insert(key);
                out.rejected = Some(why);
            }
        }
        out
    }

    /// A corners message as a session event (`None`: end of stream).
    fn corners(&self, c: &Corners) -> Result<Option<Event>, String> {
        let camera = c.camera_id.as_str();
        if !self.cameras.contains_key(camera) {
            return Err(format!("corners of unknown camera `{camera}`"));
        }
        if c.is_end_of_stream() {
            return Ok(None);
        }
        if (c.board_cols, c.board_rows) != (self.board.cols() as u32, self.board.rows() as u32) {
            return Err(format!(
                "{camera} frame {} has a {}x{} board, not {}x{}",
                c.frame_seq,
                c.board_cols,
                c.board_rows,
                self.board.cols(),
                self.board.rows()
            ));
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
        if count < self.params.min_corners.max(4) {
            return Err(format!(
                "{camera} frame {}: {count} corners (need {})",
                c.frame_seq, self.params.min_corners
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
    fn depth(&mut self, h: &FrameHeader, pixels: &[u8]) -> Result<Vec<JournalEntry>, String> {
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
            .map(|(tag, event)| depth_entry(tag, h.seq, event))
            .into_iter()
            .collect())
    }

    /// Records a (journaled) entry; returns the depth entry that reference
    /// corners complete, when their depth frame came first.
    pub fn apply(&mut self, e: &JournalEntry) -> Option<JournalEntry> {
        let mut paired = None;
        self.seen.insert(e.key());
        match &e.event {
            None => {
                if let Some(cam) = self.cameras.get_mut(&e.id) {
                    cam.ended = true;
                    cam.last_stamp = cam.last_stamp.max(e.stamp_ns);
                }
            }
            Some(event) => {
                if let Event::Corners {
                    camera, corners, ..
                } = event
                {
                    if let Some(cam) = self.cameras.get_mut(camera) {
                        cam.views += 1;
                        cam.last_stamp = cam.last_stamp.max(e.stamp_ns);
                    }
                    paired = self
                        .depth
                        .corners(camera, e.seq, corners)
                        .map(|(tag, event)| depth_entry(tag, e.seq, event));
                }
                self.session.push(e.stamp_ns, event.clone());
            }
        }
        paired
    }

    /// True once every camera ended (or reached the target) and the session
    /// has not been solved yet.
    pub fn due(&self) -> bool {
        !self.solved
            && self
                .cameras
                .values()
                .all(|c| c.ended || self.params.target_views.is_some_and(|t| c.views >= t))
    }

    pub fn solved(&self) -> bool {
        self.solved
    }

    pub fn view_count(&self, camera: &str) -> usize {
        self.cameras.get(camera).map_or(0, |c| c.views)
    }

    /// Solves the session: every camera's document (or why not) and the
    /// summary.
    pub fn solve(&mut self) -> Results {
        self.solved = true;
        let r = rigcal_session::solve(
            &self.board,
            self.scene.as_ref(),
            &self.session,
            &self.options,
            self.depth.camera(),
        );
        let cameras = self
            .cameras
            .iter()
            .map(|(id, state)| {
                let document = match r.files.get(id) {
                    Some(f) => Ok(f.to_json()),
                    None if state.views == 0 => {
                        Err(format!("camera `{id}`: no view with a board was received"))
                    }
                    None => Err(r
                        .failed
                        .get(id)
                        .cloned()
                        .unwrap_or_else(|| format!("camera `{id}`: no result"))),
                };
                CameraResult {
                    camera: id.clone(),
                    stamp_ns: state.last_stamp,
                    document,
                }
            })
            .collect();
        Results {
            summary: r.summary_json(),
            cameras,
        }
    }
}

/// The append-only journal of accepted messages.
pub struct Journal {
    path: PathBuf,
    file: std::fs::File,
}

impl Journal {
    /// Opens (creating) the journal and returns the entries already in it.
    /// A torn last line (the process died mid-write) is ignored.
    pub fn open(path: &Path) -> Result<(Self, Vec<JournalEntry>), SolverNodeError> {
        let err = |source| SolverNodeError::Journal {
            path: path.to_path_buf(),
            source,
        };
        let mut entries = Vec::new();
        if let Ok(text) = std::fs::read_to_string(path) {
            for line in text.lines() {
                if let Ok(e) = serde_json::from_str::<JournalEntry>(line) {
                    entries.push(e);
                }
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        Ok((
            Self {
                path: path.to_path_buf(),
                file,
            },
            entries,
        ))
    }

    pub fn append(&mut self, e: &JournalEntry) -> Result<(), SolverNodeError> {
        let mut line = serde_json::to_string(e).expect("journal entries serialize");
        line.push('\n');
        // One write call per line: a kill leaves at most one torn line.
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|source| SolverNodeError::Journal {
                path: self.path.clone(),
                source,
            })
    }
}

impl<'a> Message<'a> {
    /// A message the solver reads (the validator wires nothing else to it:
    /// results and acknowledgements give `None`).
    fn of(m: Received<'a>) -> Option<Self> {
        Some(match m {
            Received::Corners(c) => Message::Corners(c),
            Received::Pose(p) => Message::Pose(p),
            Received::Lift(l) => Message::Lift(l),
            Received::Command(c) => Message::Command(c),
            Received::Frame(h, pixels) => Message::Depth(h, pixels),
            Received::Result(..) | Received::Ack(_) => return None,
        })
    }
}

/// Runs until the session is solved and published, then keeps
/// acknowledging resends until the launcher stops it.
pub fn run(rt: Runtime) -> Result<(), SolverNodeError> {
    let NodeParams::Solver(params) = rt.config().params.clone() else {
        return Err(SolverNodeError::WrongParams);
    };
    let mut step = SolverStep::new(
        params,
        &rt.config().board,
        &rt.config().cameras,
        rt.config().scene.as_ref(),
    )?;
    let journal_path = rt
        .run_dir()?
        .join(format!("{}.journal.jsonl", rt.node_id()));
    let (mut journal, entries) = Journal::open(&journal_path)?;
    if !entries.is_empty() {
        eprintln!(
            "resuming from {}: {} journaled entries",
            journal_path.display(),
            entries.len()
        );
    }
    for e in &entries {
        step.apply(e);
    }

    let ports: Vec<AnyInput<'_>> = rt.any_inputs()?.into_iter().map(|(_, i)| i).collect();
    let result_port = rt
        .config()
        .outputs
        .iter()
        .find(|p| p.ty == PortType::CalibrationResult)
        .map(|p| p.port.clone())
        .unwrap_or_default();
    let results = rt.slice_output::<ResultHeader>(&result_port)?;
    let acks = match rt.config().outputs.iter().find(|p| p.ty == PortType::Ack) {
        Some(p) => Some(rt.output::<Ack>(&p.port.clone())?),
        None => None,
    };
    rt.report_ready();

    let listeners: Vec<_> = ports.iter().map(AnyInput::listener).collect();
    let mut published = 0u64;
    loop {
        if step.due() {
            let r = step.solve();
            wait_for_consumers(&rt, &results)?;
            let last_stamp = r.cameras.iter().map(|c| c.stamp_ns).max().unwrap_or(0);
            let mut send = |camera: &str, flags: u32, body: Result<&str, &str>| {
                let header = ResultHeader {
                    version: ResultHeader::VERSION,
                    encoding: ResultEncoding::Json.code(),
                    seq: published,
                    stamp_ns: last_stamp,
                    camera_id: CameraId::new(camera).unwrap_or_default(),
                    flags,
                    ok: body.is_ok() as u32,
                };
                published += 1;
                let (Ok(b) | Err(b)) = body;
                results.send_copy(header, b.as_bytes())
            };
            send("summary", FLAG_SUMMARY, Ok(&r.summary))?;
            for c in &r.cameras {
                if let Err(e) = &c.document {
                    eprintln!("{e}");
                }
                send(&c.camera, 0, c.document.as_deref().map_err(String::as_str))?;
                eprintln!(
                    "camera `{}`: {} views, result published",
                    c.camera,
                    step.view_count(&c.camera)
                );
            }
        }
        match rt.wait(&listeners, Duration::from_millis(500))? {
            Wake::Stop => {
                rt.report_status(
                    if step.solved() {
                        "solved"
                    } else {
                        "stopped before solving"
                    },
                    true,
                );
                break;
            }
            Wake::Timeout => {}
            Wake::Ready(fired) => {
                for i in fired {
                    ports[i].drain(|m| -> Result<(), SolverNodeError> {
                        let Some(m) = Message::of(m) else {
                            return Ok(());
                        };
                        let outcome = step.accept(m);
                        for e in &outcome.journal {
                            journal.append(e)?;
                        }
                        if let Some(why) = &outcome.rejected {
                            eprintln!("not used: {why}");
                        }
                        if let Some(a) = &acks {
                            a.send(outcome.ack)?;
                        }
                        Ok(())
                    })?;
                }
            }
        }
        rt.report_status(
            if step.solved() {
                "solved"
            } else {
                "accumulating"
            },
            false,
        );
    }
    Ok(())
}

fn wait_for_consumers(
    rt: &Runtime,
    out: &rigcal_runtime::SliceOutput<'_, ResultHeader>,
) -> Result<(), SolverNodeError> {
    let t0 = Instant::now();
    let limit = Duration::from_secs(10);
    while out.subscriber_count() < out.port().consumers {
        if t0.elapsed() > limit || !rt.sleep(Duration::from_millis(10)) {
            return Err(SolverNodeError::ConsumersMissing {
                port: out.port().port.clone(),
                consumers: out.port().consumers,
                connected: out.subscriber_count(),
                waited_ms: limit.as_millis() as u64,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn board() -> rigcal_pipeline::BoardSpec {
        rigcal_pipeline::BoardSpec {
            cols: 9,
            rows: 6,
            square_m: 0.025,
        }
    }

    fn corners(cam: &str, seq: u64, pts: &[(f64, f64)]) -> Corners {
        let h = FrameHeader::new(
            seq,
            seq * 100,
            CameraId::new(cam).unwrap(),
            640,
            480,
            PixelFormat::Gray8,
        );
        let mut c = Corners::empty(&h, 9, 6);
        for (k, p) in c.corners.iter_mut().zip(pts) {
            *k = Corner {
                x: p.0,
                y: p.1,
                quality: 1.0,
                valid: 1,
            };
        }
        c.count = pts.len() as u32;
        c
    }

    fn grid() -> Vec<(f64, f64)> {
        (0..54)
            .map(|i| ((i % 9) as f64 * 10.0, (i / 9) as f64 * 10.0))
            .collect()
    }

    fn eos(cam: &str, seq: u64) -> Corners {
        let mut e = corners(cam, seq, &[]);
        e.flags = FLAG_END_OF_STREAM;
        e
    }

    #[test]
    fn duplicates_are_ignored_and_the_journal_restores_state() {
        let mut step =
            SolverStep::new(SolverParams::default(), &board(), &["left".into()], None).unwrap();
        let pts = grid();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        let (mut journal, old) = Journal::open(&path).unwrap();
        assert!(old.is_empty());
        for seq in [0, 1, 1, 0, 2] {
            let c = corners("left", seq, &pts);
            let o = step.accept(Message::Corners(&c));
            assert_eq!((o.ack.seq, o.ack.stream()), (seq, Ok(AckStream::Frame)));
            for e in &o.journal {
                journal.append(e).unwrap();
            }
        }
        assert_eq!(step.view_count("left"), 3);
        let few = corners("left", 3, &pts[..3]);
        assert!(step.accept(Message::Corners(&few)).rejected.is_some());
        let stranger = corners("nope", 3, &pts);
        assert!(step.accept(Message::Corners(&stranger)).rejected.is_some());
        assert!(!step.due());
        let end = eos("left", 4);
        let o = step.accept(Message::Corners(&end));
        assert_eq!(o.journal.len(), 1);
        journal.append(&o.journal[0]).unwrap();
        assert!(step.due());
        // A torn last line (killed mid-write) is skipped.
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(b"{\"stream\":0,\"id\":\"le")
            .unwrap();
        let (_, entries) = Journal::open(&path).unwrap();
        assert_eq!(entries.len(), 4);
        let mut restored =
            SolverStep::new(SolverParams::default(), &board(), &["left".into()], None).unwrap();
        for e in &entries {
            restored.apply(e);
        }
        assert_eq!(restored.view_count("left"), 3);
        assert!(restored.due());
        let again = corners("left", 1, &pts);
        assert!(restored.accept(Message::Corners(&again)).journal.is_empty());
    }

    #[test]
    fn journaled_corners_parse_back_bit_for_bit() {
        let awkward = [
            0.1 + 0.2,
            244.4052734375,
            1.0 / 3.0,
            533.6825301678887,
            f64::MIN_POSITIVE,
            123456.78901234567,
        ];
        let e = JournalEntry {
            stream: 0,
            id: "c".into(),
            seq: 0,
            stamp_ns: 0,
            event: Some(Event::Corners {
                camera: "c".into(),
                frame_seq: 0,
                image_size: [1, 1],
                corners: awkward.iter().map(|&v| Some([v, -v])).collect(),
            }),
        };
        let back: JournalEntry = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        let (Some(Event::Corners { corners: a, .. }), Some(Event::Corners { corners: b, .. })) =
            (&e.event, &back.event)
        else {
            panic!("{back:?}")
        };
        for (a, b) in a.iter().zip(b) {
            let (a, b) = (a.unwrap(), b.unwrap());
            assert_eq!(a[0].to_bits(), b[0].to_bits());
            assert_eq!(a[1].to_bits(), b[1].to_bits());
        }
    }

    #[test]
    fn a_camera_without_views_gives_an_error_result_not_a_panic() {
        let mut step =
            SolverStep::new(SolverParams::default(), &board(), &["left".into()], None).unwrap();
        step.accept(Message::Corners(&eos("left", 0)));
        assert!(step.due());
        let r = step.solve();
        assert!(r.cameras[0]
            .document
            .as_ref()
            .unwrap_err()
            .contains("no view"));
        assert!(step.solved() && !step.due());
    }

    fn pose(frame: PoseFrame, seq: u64, x: f64) -> Pose {
        Pose {
            version: Pose::VERSION,
            frame: frame.code(),
            seq,
            stamp_ns: seq * 100,
            position: [x, 0.0, 0.0],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            covariance: [0.0; 36],
        }
    }

    #[test]
    fn poses_lift_and_depth_are_journaled_acknowledged_and_bad_ones_named() {
        let mut step =
            SolverStep::new(SolverParams::default(), &board(), &["rgb".into()], None).unwrap();
        let map = pose(PoseFrame::Map, 1, 2.0);
        let odom = pose(PoseFrame::Odom, 1, 0.5);
        let a = step.accept(Message::Pose(&map));
        let b = step.accept(Message::Pose(&odom));
        // Same sequence number, two streams: neither is a duplicate.
        assert_eq!((a.journal.len(), b.journal.len()), (1, 1));
        assert_eq!(b.ack.stream(), Ok(AckStream::PoseOdom));
        let mut nan = pose(PoseFrame::Map, 2, f64::NAN);
        nan.position[1] = f64::NAN;
        let o = step.accept(Message::Pose(&nan));
        assert!(o.rejected.unwrap().contains("not finite"));
        assert_eq!(o.ack.seq, 2, "a bad message is still acknowledged");
        // Depth before its corners is held, then sampled when they come.
        let h = FrameHeader::new(
            5,
            500,
            CameraId::new("depth").unwrap(),
            640,
            480,
            PixelFormat::Depth16,
        );
        let pixels: Vec<u8> = (0..640 * 480).flat_map(|_| 1234u16.to_le_bytes()).collect();
        assert!(step.accept(Message::Depth(&h, &pixels)).journal.is_empty());
        let c = corners("rgb", 5, &grid());
        let o = step.accept(Message::Corners(&c));
        assert_eq!(o.journal.len(), 2);
        let Some(Event::CornerDepth { depth_m, .. }) = &o.journal[1].event else {
            panic!("{:?}", o.journal)
        };
        assert!(depth_m.iter().all(|d| *d == Some(1.234)));
        // The depth frame is now a duplicate.
        assert!(step.accept(Message::Depth(&h, &pixels)).journal.is_empty());
        let gray = FrameHeader::new(
            6,
            600,
            CameraId::new("depth").unwrap(),
            640,
            480,
            PixelFormat::Gray8,
        );
        let o = step.accept(Message::Depth(&gray, &pixels[..640 * 480]));
        assert!(o.rejected.unwrap().contains("not Depth16"));
    }
}

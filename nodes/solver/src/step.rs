//! [`SolverStep`]: the solver as a step function over messages. Each
//! message goes through the one intake ([`rigcal_session::Intake`]); the
//! step adds what the node needs around it: per-camera counts and ends of
//! stream (when to solve), the acknowledgement, and the solve itself.

use std::collections::BTreeMap;

use rigcal_guide::{Guide, GuideOptions, GuideStatus};
use rigcal_math::calibrate::{CalibrationOptions, FixedParameters};
use rigcal_math::Board;
use rigcal_messages::Ack;
use rigcal_pipeline::SolverParams;
use rigcal_runtime::Received;
use rigcal_session::{
    CaptureWindow, Event, Intake, IntakeConfig, IntakeMessage, Scene, SessionAssembler,
};

use crate::{JournalEntry, SolverNodeError};

/// A message the solver takes.
pub type Message<'a> = IntakeMessage<'a>;

/// What [`SolverStep::accept`] made of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Entries to journal before acknowledging (none for a duplicate or a
    /// refused message).
    pub journal: Vec<JournalEntry>,
    /// The acknowledgement to send once journaled.
    pub ack: Ack,
    /// Why the message was not used, when it was not.
    pub rejected: Option<String>,
    /// Corners too like a view already taken (`min_view_distance`).
    pub similar: bool,
}

#[derive(Debug, Default, Clone)]
struct CameraState {
    views: usize,
    /// The last guidance said "good enough" (`until_good_enough`).
    good_enough: bool,
    ended: bool,
    last_stamp: u64,
    /// Live coverage guidance, made at the camera's first view (it needs
    /// the image size).
    guide: Option<Guide>,
}

/// A camera's result: the calibration.json document, or why not.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraResult {
    /// The camera's id.
    pub camera: String,
    /// Stamp of the camera's last view or end of stream (ns).
    pub stamp_ns: u64,
    /// The calibration.json text, or why the camera has none.
    pub document: Result<String, String>,
}

/// Everything one session solve publishes.
#[derive(Debug, Clone, PartialEq)]
pub struct Results {
    /// The summary document (summary.json).
    pub summary: String,
    /// One result per camera of the pipeline, in id order.
    pub cameras: Vec<CameraResult>,
}

/// The solver as a step function over messages.
pub struct SolverStep {
    params: SolverParams,
    board: Board,
    options: CalibrationOptions,
    scene: Option<Scene>,
    cameras: BTreeMap<String, CameraState>,
    intake: Intake,
    session: SessionAssembler,
    solved: bool,
    provenance: Option<rigcal_report::calibration::Provenance>,
    /// Views waiting for their capture's verdict before the guidance
    /// counts them (the assembler's rule).
    guide_window: CaptureWindow<GuideView>,
}

/// A view on its way to a camera's guidance.
#[derive(Debug, Clone)]
struct GuideView {
    camera: String,
    name: String,
    image_size: [u32; 2],
    corners: Vec<Option<nalgebra::Vector2<f64>>>,
}

/// Exactly what `rigcal calibrate` builds for `--model M [--fix-k3]`.
pub fn calibration_options(params: &SolverParams) -> CalibrationOptions {
    CalibrationOptions {
        model: params.model,
        fix: FixedParameters {
            k3: params.fix_k3,
            ..FixedParameters::default()
        },
        ..CalibrationOptions::default()
    }
}

impl SolverStep {
    /// A step for the pipeline's board and cameras, with the solver params
    /// and the `[scene]` (none: intrinsics and camera-to-camera only).
    pub fn new(
        params: SolverParams,
        board: &rigcal_pipeline::BoardSpec,
        cameras: &[String],
        scene: Option<&rigcal_session::SceneConfig>,
    ) -> Result<Self, SolverNodeError> {
        let solve_board = Board::new(board.cols as usize, board.rows as usize, board.square_m)
            .map_err(|e| SolverNodeError::Board(e.to_string()))?;
        let scene = scene
            .map(Scene::from_config)
            .transpose()
            .map_err(|e| SolverNodeError::Scene(e.to_string()))?;
        let intake = Intake::new(IntakeConfig {
            board: (board.cols, board.rows),
            cameras: Some(cameras.to_vec()),
            min_corners: params.min_corners,
            reference: params.reference.clone(),
            min_view_distance: params.min_view_distance,
        });
        Ok(Self {
            options: calibration_options(&params),
            params,
            board: solve_board,
            scene,
            cameras: cameras
                .iter()
                .map(|c| (c.clone(), CameraState::default()))
                .collect(),
            intake,
            session: SessionAssembler::new(),
            solved: false,
            provenance: None,
            guide_window: CaptureWindow::default(),
        })
    }

    /// Takes one message through the intake, records what it adds, and
    /// says what to journal and acknowledge.
    pub fn accept(&mut self, m: Message<'_>) -> Outcome {
        let (stream, id, seq, flags) = m.ack_fields();
        let taken = self.intake.accept(m);
        for e in &taken.entries {
            self.record(e);
        }
        Outcome {
            journal: taken.entries,
            ack: Ack::new(stream, id, seq, flags),
            rejected: taken.rejected,
            similar: taken.similar,
        }
    }

    /// Records a journaled entry after a restart; returns the depth entry
    /// that reference corners complete, if any (recorded too).
    pub fn apply(&mut self, e: &JournalEntry) -> Option<JournalEntry> {
        let paired = self.intake.restore(e);
        self.record(e);
        if let Some(d) = &paired {
            self.record(d);
        }
        paired
    }

    /// Feeds a view to its camera's guidance (made at the camera's first
    /// view: it needs the image size).
    fn guide(&mut self, v: GuideView) {
        let Some(cam) = self.cameras.get_mut(&v.camera) else {
            return;
        };
        let guide = cam.guide.get_or_insert_with(|| {
            Guide::new(
                self.board.clone(),
                v.image_size,
                GuideOptions {
                    model: self.params.model,
                    min_corners: self.params.min_corners,
                    good_enough_px: self.params.good_enough_px,
                    min_views: self.params.min_views,
                    ..GuideOptions::default()
                },
            )
        });
        if guide.image_size() == v.image_size {
            guide.add(&v.name, v.corners);
        }
    }

    /// Counts an entry for its camera and pushes its event to the session.
    fn record(&mut self, e: &JournalEntry) {
        match &e.event {
            None => {
                if let Some(cam) = self.cameras.get_mut(&e.id) {
                    cam.ended = true;
                    cam.last_stamp = cam.last_stamp.max(e.stamp_ns);
                }
            }
            Some(event) => {
                match event {
                    Event::Corners {
                        camera,
                        frame_seq,
                        image_size,
                        corners,
                    } => {
                        if let Some(cam) = self.cameras.get_mut(camera) {
                            cam.views += 1;
                            cam.last_stamp = cam.last_stamp.max(e.stamp_ns);
                        }
                        let view = GuideView {
                            camera: camera.clone(),
                            name: format!("{camera} frame {frame_seq}"),
                            image_size: *image_size,
                            corners: corners
                                .iter()
                                .map(|c| c.map(|[x, y]| nalgebra::Vector2::new(x, y)))
                                .collect(),
                        };
                        if let Some(v) = self.guide_window.offer(view) {
                            self.guide(v);
                        }
                    }
                    // The guidance counts the views the session will use: a
                    // rejected capture's corners never reach it.
                    Event::Capture => {
                        for v in self.guide_window.capture() {
                            self.guide(v);
                        }
                    }
                    Event::CaptureRejected => self.guide_window.reject(),
                    Event::GoToWaypoint { .. } => {
                        for v in self.guide_window.keep() {
                            self.guide(v);
                        }
                    }
                    _ => {}
                }
                self.session.push(e.stamp_ns, event.clone());
            }
        }
    }

    /// True once every camera ended (or reached the target, or with
    /// `until_good_enough` its last guidance said good enough) and the
    /// session has not been solved yet.
    pub fn due(&self) -> bool {
        !self.solved
            && self.cameras.values().all(|c| {
                c.ended
                    || self.params.target_views.is_some_and(|t| c.views >= t)
                    || (self.params.until_good_enough && c.good_enough)
            })
    }

    /// What every calibration.json of the solve records as its
    /// provenance (none until set).
    pub fn set_provenance(&mut self, provenance: rigcal_report::calibration::Provenance) {
        self.provenance = Some(provenance);
    }

    /// True once [`SolverStep::solve`] ran.
    pub fn solved(&self) -> bool {
        self.solved
    }

    /// The live coverage guidance of every camera that has views, in id
    /// order (each re-calibrates its views when new ones came in).
    pub fn guidance(&mut self) -> Vec<(String, GuideStatus)> {
        self.cameras
            .iter_mut()
            .filter_map(|(id, c)| {
                let status = c.guide.as_mut()?.status();
                c.good_enough = status.good_enough;
                Some((id.clone(), status))
            })
            .collect()
    }

    /// Views taken so far for `camera`.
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
            self.intake.reference(),
        );
        let cameras = self
            .cameras
            .iter()
            .map(|(id, state)| {
                let document = match r.files.get(id) {
                    Some(f) => {
                        let mut f = f.clone();
                        f.provenance = self.provenance.clone();
                        Ok(f.to_json())
                    }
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

/// A message the solver reads (the validator wires nothing else to it:
/// results and acknowledgements give `None`).
pub fn message_of(m: Received<'_>) -> Option<Message<'_>> {
    Some(match m {
        Received::Corners(c) => Message::Corners(c),
        Received::Pose(p) => Message::Pose(p),
        Received::Lift(l) => Message::Lift(l),
        Received::Command(c) => Message::Command(c),
        Received::Frame(h, pixels) => Message::Depth(h, pixels),
        Received::Result(..) | Received::Ack(_) => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Journal;
    use rigcal_messages::*;
    use std::io::Write;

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
    fn the_guidance_does_not_count_a_rejected_captures_views() {
        let mut step =
            SolverStep::new(SolverParams::default(), &board(), &["left".into()], None).unwrap();
        let pts = grid();
        let views = |step: &mut SolverStep| step.guidance()[0].1.views;
        step.accept(Message::Corners(&corners("left", 0, &pts)));
        assert_eq!(views(&mut step), 1);
        // Frames during a capture wait for the verdict ...
        step.accept(Message::Command(&Command::new(
            CommandKind::CaptureNow,
            0,
            150,
        )));
        step.accept(Message::Corners(&corners("left", 2, &pts)));
        assert_eq!(views(&mut step), 1);
        // ... a rejection drops them, as the session's assembly does ...
        step.accept(Message::Command(&Command::new(
            CommandKind::RejectCapture,
            1,
            250,
        )));
        step.accept(Message::Corners(&corners("left", 3, &pts)));
        assert_eq!(views(&mut step), 2);
        // ... and the next capture request keeps the last one's.
        step.accept(Message::Command(&Command::new(
            CommandKind::CaptureNow,
            2,
            350,
        )));
        step.accept(Message::Corners(&corners("left", 4, &pts)));
        step.accept(Message::Command(&Command::new(
            CommandKind::CaptureNow,
            3,
            450,
        )));
        assert_eq!(views(&mut step), 3);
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

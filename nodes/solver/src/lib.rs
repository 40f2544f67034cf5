//! The solver node: accumulates the views of every camera, journals each
//! accepted view before acknowledging it, and calibrates each camera when
//! its recording ended (or once `target_views` views are in).
//!
//! Contract: the calibration is `rigcal_math::calibrate::calibrate` with the
//! options `rigcal calibrate` builds from the same settings, and the result
//! document is `rigcal_report::CalibrationFile` — the very code path of the
//! command line, so a pipeline run and `rigcal calibrate` on the same images
//! give the same numbers. Views enter the solve in sequence order, whatever
//! order (or how many times) they arrived in.
//!
//! With several cameras, results are held until every camera is solved;
//! then each other camera's pose relative to the first configured one
//! (`rigcal_math::stereo`, frames paired by sequence number, jointly with
//! both intrinsics) is added to that camera's `extrinsics` (or, when it
//! cannot be computed, to `extrinsics_skipped` with the reason).
//!
//! Key design decision: the journal (`<run_dir>/<node>.journal.jsonl`, one
//! JSON line per accepted view or end of stream) is written and flushed
//! *before* the acknowledgement goes out. Replay in lockstep resends what
//! was not acknowledged, so a solver killed at any instant and restarted
//! by the launcher reloads the journal, ignores the duplicates, and loses
//! nothing. (A flushed write survives the death of the process; surviving
//! a power cut would also need an fsync, which a calibration run does not
//! warrant per view.)

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use rigcal_math::calibrate::{calibrate, CalibrationOptions, FixedParameters};
use rigcal_math::extrinsics::Method;
use rigcal_math::stereo::stereo_calibrate;
use rigcal_math::{Board, CameraModel, ViewObservation};
use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, PortType, SolverParams};
use rigcal_report::extrinsics::{ExtrinsicEntry, SkippedMethod};
use rigcal_runtime::{Runtime, RuntimeError, Wake};
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum SolverNodeError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("this node's params are not solver params")]
    WrongParams,
    #[error("board: {0}")]
    Board(String),
    #[error("unknown camera model {0:?}")]
    Model(String),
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

/// One journal line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalEntry {
    pub camera: String,
    pub seq: u64,
    pub stamp_ns: u64,
    /// Set for a view; absent for an end of stream.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub view: Option<JournalView>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalView {
    pub image_size: [u32; 2],
    pub corners: Vec<Option<[f64; 2]>>,
}

/// What [`SolverStep::accept`] did with a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Accepted {
    /// Seen before (a resend after a restart): acknowledge again, nothing else.
    Duplicate,
    /// New view, to journal.
    View(JournalEntry),
    /// End of a camera's stream, to journal.
    End(JournalEntry),
    /// Not a usable view (no board, too few corners, wrong camera or board).
    Rejected(String),
}

#[derive(Debug, Default, Clone)]
struct CameraViews {
    image_size: Option<[u32; 2]>,
    /// Sequence number -> corners, the frame pairing key across cameras.
    views: BTreeMap<u64, Vec<Option<[f64; 2]>>>,
    seen: std::collections::BTreeSet<u64>,
    ended: bool,
    solved: bool,
    last_stamp: u64,
}

/// A camera's result: the calibration.json document, or why not.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraResult {
    pub camera: String,
    pub stamp_ns: u64,
    pub document: Result<String, String>,
}

/// The solver as a step function over corner messages.
pub struct SolverStep {
    params: SolverParams,
    board: Board,
    options: CalibrationOptions,
    cameras: BTreeMap<String, CameraViews>,
    /// Camera ids in configuration order (the first is the stereo reference).
    order: Vec<String>,
}

impl SolverStep {
    pub fn new(
        params: SolverParams,
        board: &rigcal_pipeline::BoardSpec,
        cameras: &[String],
    ) -> Result<Self, SolverNodeError> {
        let board = Board::new(board.cols as usize, board.rows as usize, board.square_m)
            .map_err(|e| SolverNodeError::Board(e.to_string()))?;
        let model = CameraModel::from_name(&params.model)
            .ok_or_else(|| SolverNodeError::Model(params.model.clone()))?;
        // Exactly what `rigcal calibrate` builds for `--model M [--fix-k3]`.
        let options = CalibrationOptions {
            model,
            fix: FixedParameters {
                k3: params.fix_k3,
                ..FixedParameters::default()
            },
            ..CalibrationOptions::default()
        };
        let order = cameras.to_vec();
        let cameras = cameras
            .iter()
            .map(|c| (c.clone(), CameraViews::default()))
            .collect();
        Ok(Self {
            params,
            board,
            options,
            cameras,
            order,
        })
    }

    /// Classifies one corner message (and records it unless duplicate or
    /// rejected).
    pub fn accept(&mut self, c: &Corners) -> Accepted {
        let camera = c.camera_id.as_str().to_string();
        let Some(cam) = self.cameras.get_mut(&camera) else {
            return Accepted::Rejected(format!("corners of unknown camera `{camera}`"));
        };
        if cam.seen.contains(&c.frame_seq) {
            return Accepted::Duplicate;
        }
        if c.is_end_of_stream() {
            let entry = JournalEntry {
                camera,
                seq: c.frame_seq,
                stamp_ns: c.stamp_ns,
                view: None,
            };
            self.apply(&entry);
            return Accepted::End(entry);
        }
        if (c.board_cols, c.board_rows) != (self.board.cols() as u32, self.board.rows() as u32) {
            cam.seen.insert(c.frame_seq);
            return Accepted::Rejected(format!(
                "frame {} has a {}x{} board, not {}x{}",
                c.frame_seq,
                c.board_cols,
                c.board_rows,
                self.board.cols(),
                self.board.rows()
            ));
        }
        let points = c.points();
        let count = points.iter().filter(|p| p.is_some()).count();
        if count < self.params.min_corners.max(4) {
            cam.seen.insert(c.frame_seq);
            return Accepted::Rejected(format!(
                "frame {}: {count} corners (need {})",
                c.frame_seq, self.params.min_corners
            ));
        }
        let entry = JournalEntry {
            camera,
            seq: c.frame_seq,
            stamp_ns: c.stamp_ns,
            view: Some(JournalView {
                image_size: [c.image_width, c.image_height],
                corners: points.into_iter().map(|p| p.map(|(x, y)| [x, y])).collect(),
            }),
        };
        self.apply(&entry);
        Accepted::View(entry)
    }

    /// Records a (journaled) entry.
    pub fn apply(&mut self, e: &JournalEntry) {
        let Some(cam) = self.cameras.get_mut(&e.camera) else {
            return;
        };
        cam.seen.insert(e.seq);
        cam.last_stamp = cam.last_stamp.max(e.stamp_ns);
        match &e.view {
            Some(v) => {
                cam.image_size.get_or_insert(v.image_size);
                cam.views.insert(e.seq, v.corners.clone());
            }
            None => cam.ended = true,
        }
    }

    /// Cameras ready to solve now (ended, or at the target), not yet solved.
    pub fn due(&self) -> Vec<String> {
        self.cameras
            .iter()
            .filter(|(_, c)| {
                !c.solved
                    && (c.ended || self.params.target_views.is_some_and(|t| c.views.len() >= t))
            })
            .map(|(k, _)| k.clone())
            .collect()
    }

    pub fn all_solved(&self) -> bool {
        self.cameras.values().all(|c| c.solved)
    }

    pub fn view_count(&self, camera: &str) -> usize {
        self.cameras.get(camera).map_or(0, |c| c.views.len())
    }

    /// Calibrates `camera` with its views in sequence order.
    pub fn solve(&mut self, camera: &str) -> CameraResult {
        let Some(cam) = self.cameras.get_mut(camera) else {
            return CameraResult {
                camera: camera.into(),
                stamp_ns: 0,
                document: Err(format!("unknown camera `{camera}`")),
            };
        };
        cam.solved = true;
        let stamp_ns = cam.last_stamp;
        let Some(image_size) = cam.image_size else {
            return CameraResult {
                camera: camera.into(),
                stamp_ns,
                document: Err(format!(
                    "camera `{camera}`: no view with a board was received"
                )),
            };
        };
        let names: Vec<String> = cam
            .views
            .keys()
            .map(|seq| format!("{camera}-{seq:04}"))
            .collect();
        let views: Vec<ViewObservation> = cam
            .views
            .iter()
            .zip(&names)
            .map(|((_, corners), name)| ViewObservation {
                name: name.clone(),
                corners: corners
                    .iter()
                    .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
                    .collect(),
            })
            .collect();
        let document = match calibrate(&self.board, image_size, &views, &self.options) {
            Ok(cal) => {
                let mut file =
                    rigcal_report::calibration::CalibrationFile::new(&cal, &names, &self.options);
                file.camera = Some(camera.to_string());
                Ok(file.to_json())
            }
            Err(e) => Err(format!("camera `{camera}`: calibration failed: {e}")),
        };
        CameraResult {
            camera: camera.into(),
            stamp_ns,
            document,
        }
    }
}

impl SolverStep {
    /// Every other camera's pose relative to the first configured camera,
    /// keyed by the child camera: an `extrinsics` entry, or why not.
    pub fn camera_to_camera(&self) -> Vec<(String, Result<ExtrinsicEntry, SkippedMethod>)> {
        let Some(reference) = self.order.first() else {
            return Vec::new();
        };
        let observations = |cam: &CameraViews, seqs: &[u64]| -> Vec<ViewObservation> {
            seqs.iter()
                .map(|seq| ViewObservation {
                    name: format!("{seq:04}"),
                    corners: cam.views[seq]
                        .iter()
                        .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
                        .collect(),
                })
                .collect()
        };
        let reference_views = &self.cameras[reference];
        let mut out = Vec::new();
        for id in self.order.iter().skip(1) {
            let child = format!("camera_{id}");
            let cam = &self.cameras[id];
            let (Some(size0), Some(size1)) = (reference_views.image_size, cam.image_size) else {
                out.push((
                    id.clone(),
                    Err(SkippedMethod::new(
                        Method::Stereo,
                        &child,
                        "a camera has no views",
                    )),
                ));
                continue;
            };
            let common: Vec<u64> = reference_views
                .views
                .keys()
                .filter(|s| cam.views.contains_key(s))
                .copied()
                .collect();
            let a = observations(reference_views, &common);
            let b = observations(cam, &common);
            let entry = stereo_calibrate(&self.board, [size0, size1], [&a, &b], &self.options)
                .map(|s| ExtrinsicEntry::new(&s.extrinsic, &format!("camera_{reference}"), &child))
                .map_err(|e| SkippedMethod::new(Method::Stereo, &child, e.to_string()));
            out.push((id.clone(), entry));
        }
        out
    }
}

/// Add camera-to-camera results to the held per-camera documents.
fn add_camera_to_camera(step: &SolverStep, held: &mut [CameraResult]) {
    for (camera, entry) in step.camera_to_camera() {
        let Some(r) = held.iter_mut().find(|r| r.camera == camera) else {
            continue;
        };
        let Ok(doc) = &r.document else { continue };
        let Ok(mut file) = serde_json::from_str::<rigcal_report::calibration::CalibrationFile>(doc)
        else {
            continue;
        };
        match entry {
            Ok(e) => {
                eprintln!(
                    "camera `{camera}`: {} -> {} baseline {:.2} mm",
                    e.parent,
                    e.child,
                    (e.matrix[0][3].powi(2) + e.matrix[1][3].powi(2) + e.matrix[2][3].powi(2))
                        .sqrt()
                        * 1e3
                );
                file.extrinsics.push(e);
            }
            Err(skip) => {
                eprintln!("camera `{camera}`: stereo not computed: {}", skip.reason);
                file.extrinsics_skipped.push(skip);
            }
        }
        r.document = Ok(file.to_json());
    }
}

/// The append-only journal of accepted views.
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

/// Runs until every camera is solved and published, then keeps
/// acknowledging resends until the launcher stops it.
pub fn run(rt: Runtime) -> Result<(), SolverNodeError> {
    let NodeParams::Solver(params) = rt.config().params.clone() else {
        return Err(SolverNodeError::WrongParams);
    };
    let mut step = SolverStep::new(params, &rt.config().board, &rt.config().cameras)?;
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

    let mut inputs = Vec::new();
    for p in rt.config().inputs.clone() {
        if p.ty == PortType::Corners {
            inputs.push(rt.input::<Corners>(&p.port)?);
        }
    }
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

    let listeners: Vec<_> = inputs.iter().map(|i| i.listener()).collect();
    let mut published = 0u64;
    let mut held: Vec<CameraResult> = Vec::new();
    loop {
        for camera in step.due() {
            held.push(step.solve(&camera));
        }
        // Publish once every camera is solved, with camera-to-camera added.
        let ready = if step.all_solved() && !held.is_empty() {
            add_camera_to_camera(&step, &mut held);
            std::mem::take(&mut held)
        } else {
            Vec::new()
        };
        for r in ready {
            let camera = r.camera.clone();
            wait_for_consumers(&rt, &results)?;
            let header = ResultHeader {
                version: ResultHeader::VERSION,
                encoding: ResultEncoding::Json.code(),
                seq: published,
                stamp_ns: r.stamp_ns,
                camera_id: CameraId::new(&camera).unwrap_or_default(),
                flags: 0,
                ok: r.document.is_ok() as u32,
            };
            let body = match &r.document {
                Ok(doc) => doc.clone(),
                Err(e) => {
                    eprintln!("{e}");
                    e.clone()
                }
            };
            results.send_copy(header, body.as_bytes())?;
            published += 1;
            eprintln!(
                "camera `{camera}`: {} views, result published",
                step.view_count(&camera)
            );
        }
        match rt.wait(&listeners, Duration::from_millis(500))? {
            Wake::Stop => {
                rt.report_status(
                    if step.all_solved() {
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
                    while let Some(c) = inputs[i].receive()? {
                        match step.accept(&c) {
                            Accepted::View(e) | Accepted::End(e) => journal.append(&e)?,
                            Accepted::Duplicate => {}
                            Accepted::Rejected(why) => eprintln!("view not used: {why}"),
                        }
                        if let Some(a) = &acks {
                            a.send(Ack {
                                version: Ack::VERSION,
                                flags: c.flags,
                                seq: c.frame_seq,
                                camera_id: c.camera_id,
                            })?;
                        }
                    }
                }
            }
        }
        rt.report_status(
            if step.all_solved() {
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

    #[test]
    fn duplicates_are_ignored_and_the_journal_restores_state() {
        let board = rigcal_pipeline::BoardSpec {
            cols: 9,
            rows: 6,
            square_m: 0.025,
        };
        let mut step = SolverStep::new(SolverParams::default(), &board, &["left".into()]).unwrap();
        let pts: Vec<(f64, f64)> = (0..54)
            .map(|i| ((i % 9) as f64 * 10.0, (i / 9) as f64 * 10.0))
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        let (mut journal, old) = Journal::open(&path).unwrap();
        assert!(old.is_empty());
        for seq in [0, 1, 1, 0, 2] {
            if let Accepted::View(e) = step.accept(&corners("left", seq, &pts)) {
                journal.append(&e).unwrap();
            }
        }
        assert_eq!(step.view_count("left"), 3);
        assert!(matches!(
            step.accept(&corners("left", 3, &pts[..3])),
            Accepted::Rejected(_)
        ));
        assert!(matches!(
            step.accept(&corners("nope", 3, &pts)),
            Accepted::Rejected(_)
        ));
        let mut eos = corners("left", 4, &[]);
        eos.flags = FLAG_END_OF_STREAM;
        let Accepted::End(e) = step.accept(&eos) else {
            panic!()
        };
        journal.append(&e).unwrap();
        assert_eq!(step.due(), ["left"]);
        // A torn last line (killed mid-write) is skipped.
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(b"{\"camera\":\"le")
            .unwrap();
        let (_, entries) = Journal::open(&path).unwrap();
        assert_eq!(entries.len(), 4);
        let mut restored =
            SolverStep::new(SolverParams::default(), &board, &["left".into()]).unwrap();
        entries.iter().for_each(|e| restored.apply(e));
        assert_eq!(restored.view_count("left"), 3);
        assert_eq!(restored.due(), ["left"]);
        assert_eq!(
            restored.accept(&corners("left", 1, &pts)),
            Accepted::Duplicate
        );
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
            camera: "c".into(),
            seq: 0,
            stamp_ns: 0,
            view: Some(JournalView {
                image_size: [1, 1],
                corners: awkward.iter().map(|&v| Some([v, -v])).collect(),
            }),
        };
        let back: JournalEntry = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        for (a, b) in e
            .view
            .unwrap()
            .corners
            .iter()
            .zip(back.view.unwrap().corners)
        {
            let (a, b) = (a.unwrap(), b.unwrap());
            assert_eq!(a[0].to_bits(), b[0].to_bits());
            assert_eq!(a[1].to_bits(), b[1].to_bits());
        }
    }

    #[test]
    fn a_camera_without_views_gives_an_error_result_not_a_panic() {
        let board = rigcal_pipeline::BoardSpec {
            cols: 9,
            rows: 6,
            square_m: 0.025,
        };
        let mut step = SolverStep::new(SolverParams::default(), &board, &["left".into()]).unwrap();
        let mut eos = corners("left", 0, &[]);
        eos.flags = FLAG_END_OF_STREAM;
        step.accept(&eos);
        let r = step.solve("left");
        assert!(r.document.unwrap_err().contains("no view"));
        assert!(step.all_solved());
    }
}

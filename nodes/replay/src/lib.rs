//! The replay node: publishes a recording on the same topics and types a
//! live camera (and odometry) would use, so downstream nodes cannot tell
//! replay from live.
//!
//! Sources: an MCAP recording (see `rigcal-recording`), a session folder
//! holding `session.mcap` (what `rigcal synth session` writes), or a plain
//! folder of images with a file-name pattern per camera (`left =
//! "left*.jpg"`), taken in name order and stamped `frame_interval_ms` apart,
//! optionally with a poses file ([`read_poses_file`]) whose poses go out on
//! the `Pose` output in stamp order among the images.
//!
//! Pacing (`pace`): `recorded` sleeps to the recorded stamps divided by
//! `speed`; `lockstep` sends one message, then waits for the consumer's
//! [`Ack`] of that camera and sequence number, and resends it when none came
//! within `ack_timeout_ms`. Lockstep is what makes a run deterministic and
//! lets a crashed and restarted detector or solver lose nothing: the message
//! it was working on is simply sent again, and the solver ignores
//! duplicates.
//!
//! Key design decision: the sequence of messages is computed first
//! ([`plan`], a pure function of the source), the publishing loop only walks
//! it — so the order is the same on every run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rigcal_messages::*;
use rigcal_pipeline::{NodeParams, Pace, PortType, ReplayParams};
use rigcal_runtime::{Runtime, RuntimeError, SliceOutput, Wake};

pub use rigcal_recording::ReplayItem;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("recording {path} does not exist")]
    MissingSource { path: PathBuf },
    #[error("cannot list the image folder {path}: {source}")]
    Folder {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("camera `{camera}`: no file in {folder} matches {pattern:?}")]
    NoImages {
        camera: String,
        folder: PathBuf,
        pattern: String,
    },
    #[error("{path} is neither a folder of images nor an .mcap recording")]
    UnknownSource { path: PathBuf },
    #[error("poses file {path}: {message}")]
    Poses { path: PathBuf, message: String },
    #[error(transparent)]
    Recording(#[from] rigcal_recording::RecordingError),
    #[error("this node's params are not replay params")]
    WrongParams,
    #[error("output `{port}`: {consumers} consumer(s) expected, {connected} connected after {waited_ms} ms")]
    ConsumersMissing {
        port: String,
        consumers: usize,
        connected: usize,
        waited_ms: u64,
    },
}

impl rigcal_runtime::NodeError for ReplayError {}

/// `*` matches any run of characters; everything else literally.
pub fn wildcard_match(pattern: &str, name: &str) -> bool {
    fn m(p: &[u8], n: &[u8]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some(b'*'), _) => m(&p[1..], n) || (!n.is_empty() && m(p, &n[1..])),
            (Some(a), Some(b)) if a == b => m(&p[1..], &n[1..]),
            _ => false,
        }
    }
    m(pattern.as_bytes(), name.as_bytes())
}

/// One message to publish, in order. Frames of a folder are decoded lazily.
#[derive(Debug, Clone)]
pub enum Planned {
    /// An image file of `camera`, to decode and send as frame `seq`.
    ImageFile {
        camera: String,
        seq: u64,
        stamp_ns: u64,
        path: PathBuf,
    },
    /// A message read from a recording.
    Item(ReplayItem),
    /// The end of `camera`'s stream.
    EndOfStream {
        camera: String,
        seq: u64,
        stamp_ns: u64,
    },
}

impl Planned {
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::ImageFile { stamp_ns, .. } | Self::EndOfStream { stamp_ns, .. } => *stamp_ns,
            Self::Item(i) => i.stamp_ns(),
        }
    }
}

/// The messages a folder source yields: cameras interleaved by index (left
/// 0, right 0, left 1, ...), then one end-of-stream per camera.
pub fn plan_folder(folder: &Path, params: &ReplayParams) -> Result<Vec<Planned>, ReplayError> {
    let mut names: Vec<String> = std::fs::read_dir(folder)
        .map_err(|source| ReplayError::Folder {
            path: folder.to_path_buf(),
            source,
        })?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    names.sort();
    let step = params.frame_interval_ms * 1_000_000;
    let mut per_camera = Vec::new();
    for (camera, pattern) in &params.cameras {
        let files: Vec<PathBuf> = names
            .iter()
            .filter(|n| wildcard_match(pattern, n))
            .map(|n| folder.join(n))
            .collect();
        if files.is_empty() {
            return Err(ReplayError::NoImages {
                camera: camera.clone(),
                folder: folder.to_path_buf(),
                pattern: pattern.clone(),
            });
        }
        per_camera.push((camera.clone(), files));
    }
    let longest = per_camera.iter().map(|(_, f)| f.len()).max().unwrap_or(0);
    let mut plan = Vec::new();
    for i in 0..longest {
        for (camera, files) in &per_camera {
            if let Some(path) = files.get(i) {
                plan.push(Planned::ImageFile {
                    camera: camera.clone(),
                    seq: i as u64,
                    stamp_ns: i as u64 * step,
                    path: path.clone(),
                });
            }
        }
    }
    if let Some(path) = &params.poses {
        // Poses go out in stamp order among the images; at one stamp the
        // pose first (a view belongs to the pose at or before it).
        let poses = read_poses_file(path)?;
        let mut merged = Vec::with_capacity(plan.len() + poses.len());
        let mut poses = poses.into_iter().peekable();
        for item in plan {
            while let Some(p) = poses.next_if(|p| p.stamp_ns <= item.stamp_ns()) {
                merged.push(Planned::Item(ReplayItem::Pose(p)));
            }
            merged.push(item);
        }
        merged.extend(poses.map(|p| Planned::Item(ReplayItem::Pose(p))));
        plan = merged;
    }
    for (camera, files) in &per_camera {
        plan.push(Planned::EndOfStream {
            camera: camera.clone(),
            seq: files.len() as u64,
            stamp_ns: files.len() as u64 * step,
        });
    }
    Ok(plan)
}

/// One line of a poses file: a robot base pose as the `Pose` message has
/// it.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseLine {
    /// `map` (localization) or `odom` (wheel odometry).
    frame: String,
    #[serde(default)]
    seq: Option<u64>,
    stamp_ns: u64,
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
    #[serde(default)]
    covariance: Option<Vec<f64>>,
}

/// Reads a poses file: JSON lines of `{"frame": "map" | "odom", "seq"?,
/// "stamp_ns", "position": [x, y, z], "orientation_xyzw": [x, y, z, w],
/// "covariance"?: 36 values}`, blank lines and `#` comments allowed, sorted
/// by stamp. `seq` defaults to the line's index among poses of its frame.
/// Errors name the file and line; non-finite values are refused here
/// rather than sent.
pub fn read_poses_file(path: &Path) -> Result<Vec<Pose>, ReplayError> {
    let err = |message: String| ReplayError::Poses {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let mut poses = Vec::new();
    let mut counts = [0u64; 2];
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |m: String| err(format!("line {}: {m}", i + 1));
        let l: PoseLine = serde_json::from_str(line).map_err(|e| at(e.to_string()))?;
        let frame = match l.frame.as_str() {
            "map" => PoseFrame::Map,
            "odom" => PoseFrame::Odom,
            other => {
                return Err(at(format!(
                    "frame {other:?} is neither \"map\" nor \"odom\""
                )))
            }
        };
        let mut covariance = [0.0; 36];
        if let Some(c) = &l.covariance {
            if c.len() != 36 {
                return Err(at(format!("covariance has {} values, not 36", c.len())));
            }
            covariance.copy_from_slice(c);
        }
        if !l
            .position
            .iter()
            .chain(&l.orientation_xyzw)
            .chain(&covariance)
            .all(|v| v.is_finite())
        {
            return Err(at("a value is not finite".into()));
        }
        let n = &mut counts[(frame == PoseFrame::Odom) as usize];
        let seq = l.seq.unwrap_or(*n);
        *n += 1;
        poses.push(Pose {
            version: Pose::VERSION,
            frame: frame.code(),
            seq,
            stamp_ns: l.stamp_ns,
            position: l.position,
            orientation_xyzw: l.orientation_xyzw,
            covariance,
        });
    }
    poses.sort_by_key(|p| p.stamp_ns);
    Ok(poses)
}

/// What a source will publish: a folder's messages (computed up front, a
/// pure function of the folder), or a recording streamed from its file (so
/// a recording never has to fit in memory, and is read once), followed by
/// one end-of-stream per configured camera.
#[derive(Debug, Clone)]
pub struct Plan {
    source: PlanSource,
    /// Messages the plan sends (the progress bar's length): known for a
    /// folder and for a finished recording (from its summary section);
    /// `None` for a recording without one (a recorder killed mid-write),
    /// whose length only reading it tells.
    pub total: Option<u64>,
}

#[derive(Debug, Clone)]
enum PlanSource {
    Items(Vec<Planned>),
    Recording { path: PathBuf, cameras: Vec<String> },
}

impl Plan {
    /// True when the source is known to hold nothing to replay.
    pub fn is_empty(&self) -> bool {
        self.total == Some(0)
    }

    /// The messages in order. A recording is opened again: an error here
    /// means it changed since it was planned.
    pub fn items(&self) -> Result<PlanItems<'_>, ReplayError> {
        Ok(PlanItems(match &self.source {
            PlanSource::Items(v) => Items::Folder(v.iter()),
            PlanSource::Recording { path, cameras } => {
                let (_, stream) = rigcal_recording::open_recording(path)?;
                Items::Recording {
                    stream: Box::new(stream),
                    cameras,
                    last: BTreeMap::new(),
                    last_stamp_ns: 0,
                    ends: None,
                }
            }
        }))
    }
}

/// The messages of a [`Plan`], in order.
pub struct PlanItems<'a>(Items<'a>);

enum Items<'a> {
    Folder(std::slice::Iter<'a, Planned>),
    Recording {
        // Boxed: it holds the file's read buffer state.
        stream: Box<rigcal_recording::RecordingStream>,
        cameras: &'a [String],
        /// Per camera seen: one past its last sequence number, its last
        /// stamp.
        last: BTreeMap<String, (u64, u64)>,
        last_stamp_ns: u64,
        /// The end-of-stream markers, once the recording is read.
        ends: Option<std::vec::IntoIter<Planned>>,
    },
}

impl PlanItems<'_> {
    /// Where a damaged recording stopped (once the items are exhausted).
    pub fn damage(&self) -> Option<&str> {
        match &self.0 {
            Items::Recording { stream, .. } => stream.damage(),
            Items::Folder(_) => None,
        }
    }
}

impl Iterator for PlanItems<'_> {
    type Item = Result<Planned, ReplayError>;

    fn next(&mut self) -> Option<Self::Item> {
        match &mut self.0 {
            Items::Folder(items) => items.next().cloned().map(Ok),
            Items::Recording {
                stream,
                cameras,
                last,
                last_stamp_ns,
                ends,
            } => {
                if let Some(ends) = ends {
                    return ends.next().map(Ok);
                }
                match stream.next() {
                    Some(Ok(item)) => {
                        if let Some(cam) = item.camera() {
                            let e = last.entry(cam.to_string()).or_insert((0, 0));
                            *e = (
                                e.0.max(item.seq().saturating_add(1)),
                                e.1.max(item.stamp_ns()),
                            );
                        }
                        *last_stamp_ns = (*last_stamp_ns).max(item.stamp_ns());
                        Some(Ok(Planned::Item(item)))
                    }
                    Some(Err(e)) => Some(Err(e.into())),
                    None => {
                        let mut list = end_markers(cameras, last, *last_stamp_ns).into_iter();
                        let first = list.next();
                        *ends = Some(list);
                        first.map(Ok)
                    }
                }
            }
        }
    }
}

/// Every configured camera's end of stream: after its last frame, or, for
/// a camera the recording never showed, at the end of the recording (its
/// consumers still learn that nothing more will come, and the solver says
/// it had no views instead of waiting for ever).
fn end_markers(
    cameras: &[String],
    last: &BTreeMap<String, (u64, u64)>,
    last_stamp_ns: u64,
) -> Vec<Planned> {
    cameras
        .iter()
        .map(|camera| {
            let (seq, stamp_ns) = last.get(camera).copied().unwrap_or((0, last_stamp_ns));
            Planned::EndOfStream {
                camera: camera.clone(),
                seq,
                stamp_ns,
            }
        })
        .collect()
}

/// The plan of any source. A recording is not read here: a finished one's
/// summary section gives its length and is checked for wrong schemas; an
/// unfinished one is only opened (damage and schemas are found as it is
/// replayed).
pub fn plan(params: &ReplayParams, cameras: &[String]) -> Result<Plan, ReplayError> {
    let src = &params.source;
    if !src.exists() {
        return Err(ReplayError::MissingSource { path: src.clone() });
    }
    let session = rigcal_recording::session_recording(src);
    if src.is_dir() && session.is_none() {
        let items = plan_folder(src, params)?;
        return Ok(Plan {
            total: Some(items.len() as u64),
            source: PlanSource::Items(items),
        });
    }
    let src = session.as_deref().unwrap_or(src);
    if src.extension().is_some_and(|e| e == "mcap") {
        // A recording of no messages plans nothing, not just end markers.
        let total = rigcal_recording::read_summary(src)?.map(|s| match s.messages {
            0 => 0,
            n => n.saturating_add(cameras.len() as u64),
        });
        return Ok(Plan {
            total,
            source: PlanSource::Recording {
                path: src.to_path_buf(),
                cameras: cameras.to_vec(),
            },
        });
    }
    Err(ReplayError::UnknownSource {
        path: src.to_path_buf(),
    })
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
    Ok(Sent::Acked(AckStream::Frame, camera, seq))
}

struct Outputs<'rt> {
    frames: Vec<(String, SliceOutput<'rt, FrameHeader>)>,
    corners: Option<rigcal_runtime::Output<'rt, Corners>>,
    poses: Option<rigcal_runtime::Output<'rt, Pose>>,
    lift: Option<rigcal_runtime::Output<'rt, LiftState>>,
    commands: Option<rigcal_runtime::Output<'rt, Command>>,
}

/// What was sent, so lockstep knows which acknowledgement to wait for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sent {
    /// Sent; in lockstep, wait for this acknowledgement.
    Acked(AckStream, CameraId, u64),
    /// Not sent: no output carries it.
    Skipped,
}

fn send(out: &Outputs<'_>, item: &Planned) -> Result<Sent, ReplayError> {
    let id = |c: &str| CameraId::new(c).unwrap_or_default();
    match item {
        Planned::ImageFile {
            camera,
            seq,
            stamp_ns,
            path,
        } => {
            let Some((_, port)) = out.frames.iter().find(|(c, _)| c == camera) else {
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
            if let Some((_, port)) = out.frames.iter().find(|(c, _)| c == camera) {
                port.send_copy(FrameHeader::end_of_stream(*seq, *stamp_ns, id(camera)), &[])?;
                sent = Sent::Acked(AckStream::Frame, id(camera), *seq);
            }
            if let (Some(port), true) = (&out.corners, out.frames.iter().all(|(c, _)| c != camera))
            {
                let h = FrameHeader::end_of_stream(*seq, *stamp_ns, id(camera));
                let mut c = Corners::empty(&h, 0, 0);
                c.flags = FLAG_END_OF_STREAM;
                port.send(c)?;
                sent = Sent::Acked(AckStream::Frame, id(camera), *seq);
            }
            Ok(sent)
        }
        Planned::Item(ReplayItem::Frame { header, pixels }) => {
            let Some((_, port)) = out
                .frames
                .iter()
                .find(|(c, _)| c == header.camera_id.as_str())
            else {
                return Ok(Sent::Skipped);
            };
            port.send_copy(*header, pixels)?;
            Ok(Sent::Acked(AckStream::Frame, header.camera_id, header.seq))
        }
        Planned::Item(ReplayItem::CompressedFrame {
            camera,
            seq,
            stamp_ns,
            data,
            ..
        }) => {
            let Some((_, port)) = out.frames.iter().find(|(c, _)| c == camera.as_str()) else {
                return Ok(Sent::Skipped);
            };
            // The bytes say what they are; `format` is only a label.
            let source = format!("{camera} frame {seq}");
            let decoded = rigcal_imageio::decode_gray(data);
            send_decoded(port, *camera, *seq, *stamp_ns, &source, decoded)
        }
        Planned::Item(ReplayItem::Corners(c)) => match &out.corners {
            // Corners go straight to the solver only when no frame output
            // carries this camera (otherwise the detector recomputes them).
            Some(port)
                if out
                    .frames
                    .iter()
                    .all(|(cam, _)| cam != c.camera_id.as_str()) =>
            {
                port.send(**c)?;
                Ok(Sent::Acked(AckStream::Frame, c.camera_id, c.frame_seq))
            }
            _ => Ok(Sent::Skipped),
        },
        // Poses, lift states and commands go to the solver, which
        // acknowledges each once journaled (the validator makes sure the
        // acknowledging node reads them in lockstep).
        Planned::Item(ReplayItem::Pose(p)) => match &out.poses {
            Some(port) => {
                port.send(*p)?;
                let stream = match p.frame() {
                    Ok(PoseFrame::Odom) => AckStream::PoseOdom,
                    _ => AckStream::PoseMap,
                };
                Ok(Sent::Acked(stream, CameraId::default(), p.seq))
            }
            None => Ok(Sent::Skipped),
        },
        Planned::Item(ReplayItem::Lift(l)) => match &out.lift {
            Some(port) => {
                port.send(*l)?;
                Ok(Sent::Acked(AckStream::Lift, CameraId::default(), l.seq))
            }
            None => Ok(Sent::Skipped),
        },
        // A recorded session's sequencer commands stand in for the
        // sequencer when replayed.
        Planned::Item(ReplayItem::Command(c)) => match &out.commands {
            Some(port) => {
                port.send(*c)?;
                Ok(Sent::Acked(AckStream::Command, CameraId::default(), c.seq))
            }
            None => Ok(Sent::Skipped),
        },
        // Outputs of the pipeline itself (results, acknowledgements) are
        // recomputed by the replayed run, not replayed.
        Planned::Item(ReplayItem::Ack(_) | ReplayItem::Result { .. }) => Ok(Sent::Skipped),
    }
}

/// Runs the replay node until the plan is published (and, in lockstep,
/// acknowledged) or a stop signal arrives.
pub fn run(rt: Runtime) -> Result<(), ReplayError> {
    let NodeParams::Replay(params) = rt.config().params.clone() else {
        return Err(ReplayError::WrongParams);
    };
    let cameras = rt.config().cameras.clone();
    let plan = plan(&params, &cameras)?;

    let mut out = Outputs {
        frames: Vec::new(),
        corners: None,
        poses: None,
        lift: None,
        commands: None,
    };
    for p in rt.config().outputs.clone() {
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
    let ack = match rt.config().input("ack") {
        Some(_) => Some(rt.input::<Ack>("ack")?),
        None => None,
    };
    rt.report_ready();

    // Nothing is sent before every consumer is connected: a sample sent to
    // nobody is lost (there is no history on frame topics).
    let start_wait = Instant::now();
    let connect_timeout = Duration::from_millis(params.connect_timeout_ms);
    loop {
        let mut missing = None;
        for (name, port) in &out.frames {
            if port.subscriber_count() < port.port().consumers {
                missing = Some((name.clone(), port.port().consumers, port.subscriber_count()));
            }
        }
        // In lockstep the acknowledging consumer (the far end of the
        // chain) must be up too, or the first frames would be processed by
        // a stage whose own consumer is not there yet.
        if let (None, Some(ack)) = (&missing, &ack) {
            if ack.publisher_count() == 0 {
                missing = Some(("ack (its producer)".into(), 1, 0));
            }
        }
        let Some((port, consumers, connected)) = missing else {
            break;
        };
        if start_wait.elapsed() > connect_timeout {
            return Err(ReplayError::ConsumersMissing {
                port,
                consumers,
                connected,
                waited_ms: params.connect_timeout_ms,
            });
        }
        if !rt.sleep(Duration::from_millis(10)) {
            return Ok(());
        }
    }

    // The launcher's progress protocol: 0 for a length not known.
    let total = plan.total.unwrap_or(0);
    let t0 = Instant::now();
    // Pacing starts at the first message's stamp.
    let mut first_stamp = None;
    let ack_timeout = Duration::from_millis(params.ack_timeout_ms);
    let mut last_send = Instant::now() - Duration::from_secs(1);
    let mut items = plan.items()?;
    for (i, item) in items.by_ref().enumerate() {
        let item = &item?;
        if params.pace == Pace::Recorded {
            let first = *first_stamp.get_or_insert(item.stamp_ns());
            let due = Duration::from_nanos(
                ((item.stamp_ns().saturating_sub(first)) as f64 / params.speed) as u64,
            );
            let now = t0.elapsed();
            if due > now && !rt.sleep(due - now) {
                return Ok(());
            }
        }
        if params.min_interval_ms > 0 {
            let due = last_send + Duration::from_millis(params.min_interval_ms);
            let now = Instant::now();
            if due > now && !rt.sleep(due - now) {
                return Ok(());
            }
        }
        last_send = Instant::now();
        let sent = send(&out, item)?;
        if let (Pace::Lockstep, Some(ack), Sent::Acked(stream, cam, seq)) =
            (params.pace, &ack, sent)
        {
            let mut since = Instant::now();
            'acked: loop {
                match rt.wait(&[ack.listener()], Duration::from_millis(50))? {
                    Wake::Stop => return Ok(()),
                    _ => {
                        while let Some(a) = ack.receive()? {
                            if a.stream() == Ok(stream) && a.camera_id == cam && a.seq == seq {
                                break 'acked;
                            }
                        }
                    }
                }
                if since.elapsed() > ack_timeout {
                    eprintln!(
                        "no acknowledgement of {stream:?} {cam} #{seq} within {} ms: sending it again",
                        params.ack_timeout_ms
                    );
                    send(&out, item)?;
                    since = Instant::now();
                }
            }
        }
        rt.report_progress(i as u64 + 1, total);
        rt.report_status("replaying", false);
    }
    rt.report_status("done", true);
    if let Some(d) = items.damage() {
        eprintln!(
            "{}: replayed up to the damage: {d}",
            params.source.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards() {
        assert!(wildcard_match("left*.jpg", "left01.jpg"));
        assert!(!wildcard_match("left*.jpg", "right01.jpg"));
        assert!(wildcard_match("*", ""));
        assert!(!wildcard_match("a*b", "ac"));
    }

    /// A recording is planned from its summary, streamed once, and ends
    /// every configured camera, also one it never showed.
    #[test]
    fn recording_plans_end_every_camera_and_survive_a_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut w = rigcal_recording::RecordingWriter::create(&path, "", "t").unwrap();
        let left = CameraId::new("left").unwrap();
        for seq in 0..4u64 {
            let h = FrameHeader::new(seq, 10 + seq, left, 2, 1, PixelFormat::Gray8);
            w.write_frame(&h, &[seq as u8, 0]).unwrap();
        }
        w.finish().unwrap();
        let params = ReplayParams {
            source: path.clone(),
            ..ReplayParams::default()
        };
        let cameras = ["left".to_string(), "right".to_string()];
        let describe = |plan: &Plan| -> Vec<String> {
            plan.items()
                .unwrap()
                .map(|i| match i.unwrap() {
                    Planned::Item(i) => format!("{}#{}", i.camera().unwrap(), i.seq()),
                    Planned::EndOfStream {
                        camera,
                        seq,
                        stamp_ns,
                    } => format!("end {camera}#{seq}@{stamp_ns}"),
                    Planned::ImageFile { .. } => unreachable!(),
                })
                .collect()
        };
        let p = plan(&params, &cameras).unwrap();
        assert_eq!(p.total, Some(6));
        assert_eq!(
            describe(&p),
            [
                "left#0",
                "left#1",
                "left#2",
                "left#3",
                "end left#4@13",
                "end right#0@13"
            ]
        );

        // Cut: no summary, so no length up front; what is there replays,
        // the cameras still end, and the damage is told.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let p = plan(
            &ReplayParams {
                source: cut,
                ..ReplayParams::default()
            },
            &cameras,
        )
        .unwrap();
        assert_eq!(p.total, None);
        let mut items = p.items().unwrap();
        let n = items.by_ref().count();
        assert!(n >= 2, "{n}");
        assert!(items.damage().unwrap().contains("stopped"));
    }

    #[test]
    fn folder_plans_interleave_cameras_and_end_each_stream() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["left02.jpg", "left01.jpg", "right01.jpg", "notes.txt"] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        let params = ReplayParams {
            source: dir.path().into(),
            cameras: [
                ("left".to_string(), "left*.jpg".to_string()),
                ("right".to_string(), "right*.jpg".to_string()),
            ]
            .into(),
            ..ReplayParams::default()
        };
        let plan = plan_folder(dir.path(), &params).unwrap();
        let desc: Vec<String> = plan
            .iter()
            .map(|p| match p {
                Planned::ImageFile {
                    camera, seq, path, ..
                } => format!(
                    "{camera}{seq}:{}",
                    path.file_name().unwrap().to_str().unwrap()
                ),
                Planned::EndOfStream { camera, seq, .. } => format!("{camera}-eos{seq}"),
                Planned::Item(_) => "item".into(),
            })
            .collect();
        assert_eq!(
            desc,
            [
                "left0:left01.jpg",
                "right0:right01.jpg",
                "left1:left02.jpg",
                "left-eos2",
                "right-eos1"
            ]
        );
        let bad = ReplayParams {
            cameras: [("c".to_string(), "none*".to_string())].into(),
            ..params
        };
        let e = plan_folder(dir.path(), &bad).unwrap_err().to_string();
        assert!(e.contains("camera `c`") && e.contains("none*"), "{e}");
    }

    #[test]
    fn a_poses_file_goes_out_among_the_images_by_stamp_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["left01.jpg", "left02.jpg"] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        let poses = dir.path().join("poses.jsonl");
        std::fs::write(
            &poses,
            "# map poses\n\
             {\"frame\": \"map\", \"stamp_ns\": 100000000, \"position\": [1, 2, 0], \"orientation_xyzw\": [0, 0, 0, 1]}\n\
             {\"frame\": \"odom\", \"stamp_ns\": 0, \"position\": [0, 0, 0], \"orientation_xyzw\": [0, 0, 0, 1]}\n",
        )
        .unwrap();
        let params = ReplayParams {
            source: dir.path().into(),
            cameras: [("left".to_string(), "left*.jpg".to_string())].into(),
            poses: Some(poses.clone()),
            ..ReplayParams::default()
        };
        let plan = plan_folder(dir.path(), &params).unwrap();
        let desc: Vec<String> = plan
            .iter()
            .map(|p| match p {
                Planned::ImageFile { seq, .. } => format!("img{seq}"),
                Planned::Item(ReplayItem::Pose(p)) => format!("pose{}@{}", p.frame, p.stamp_ns),
                Planned::EndOfStream { .. } => "eos".into(),
                Planned::Item(_) => "item".into(),
            })
            .collect();
        assert_eq!(desc, ["pose2@0", "img0", "pose1@100000000", "img1", "eos"]);
        std::fs::write(
            &poses,
            "{\"frame\": \"map\", \"stamp_ns\": 0, \"position\": [1, 2, 0], \"orientation_xyzw\": [0, 0, 0, 1]}\n\
             {\"frame\": \"base\", \"stamp_ns\": 0, \"position\": [0, 0, 0], \"orientation_xyzw\": [0, 0, 0, 1]}\n",
        )
        .unwrap();
        let e = plan_folder(dir.path(), &params).unwrap_err().to_string();
        assert!(
            e.contains("poses.jsonl") && e.contains("line 2") && e.contains("base"),
            "{e}"
        );
        std::fs::write(&poses, "{\"frame\": \"map\", \"stamp_ns\": 0}\n").unwrap();
        let e = plan_folder(dir.path(), &params).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("position"), "{e}");
    }
}

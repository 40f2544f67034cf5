//! The replay node: publishes a recording on the same topics and types a
//! live camera (and odometry) would use, so downstream nodes cannot tell
//! replay from live.
//!
//! Sources: an MCAP recording (see `rigcal-recording`), a session folder
//! holding `session.mcap` (what `rigcal synth session` writes), or a plain
//! folder of images with a file-name pattern per camera (`left =
//! "left*.jpg"`), taken in name order and stamped `frame_interval_ms`
//! apart, optionally with a poses file ([`read_poses_file`]) whose poses go
//! out on the `Pose` output in stamp order among the images.
//!
//! A bag recorded elsewhere (a robot's `/camera/color/image_raw`, `/odom`,
//! `/amcl_pose`, `/tf`) replays through the `topics` map: see
//! `rigcal_recording::codec::foreign` for what is read and how. Its colour
//! frames go out as the bag has them (rgb8, bgr8, YUYV: the detector turns
//! them to gray); compressed ones are decoded to gray here.
//!
//! Pacing (`pace`, see [`Pacer`]): `recorded` sleeps to the recorded stamps
//! divided by `speed`; `lockstep` sends one message, then waits for the
//! consumer's [`Ack`](rigcal_messages::Ack) of that camera and sequence
//! number, and resends it when none came within `ack_timeout_ms`. Lockstep
//! is what makes a run deterministic and lets a crashed and restarted
//! detector or solver lose nothing: the message it was working on is simply
//! sent again, and the solver ignores duplicates.
//!
//! Key design decision: the sequence of messages is computed first
//! ([`plan`], a pure function of the source) and the pacing is a pure
//! [`Pacer`] that is told the time; [`run`] only walks the plan, asks the
//! pacer how long to wait, and sends. So the order is the same on every
//! run, and every rule but the sending itself is tested without shared
//! memory.
//!
//! The modules: `sources` (what there is to send), `plan` (the ordered
//! plan and its end-of-stream markers), `pacing` (the [`Pacer`]), `send`
//! (a planned message as loaned iceoryx2 samples); this file holds the
//! error type and the loop that joins them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use rigcal_messages::Ack;
use rigcal_pipeline::NodeParams;
use rigcal_runtime::{Runtime, RuntimeError, Wake};

mod pacing;
mod plan;
mod send;
mod sources;

pub use pacing::{AckKey, Pacer};
pub use plan::{plan, plan_folder, topic_map, Plan, PlanItems, Planned};
pub use rigcal_recording::ReplayItem;
pub use sources::{read_poses_file, wildcard_match};

/// Why the replay node could not plan or publish its source.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A port or the runtime failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The configured source path does not exist.
    #[error("recording {path} does not exist")]
    MissingSource {
        /// The configured `source`.
        path: PathBuf,
    },
    /// A folder source could not be listed.
    #[error("cannot list the image folder {path}: {source}")]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why it could not be listed.
        source: std::io::Error,
    },
    /// A camera's file-name pattern matches no file of the folder.
    #[error("camera `{camera}`: no file in {folder} matches {pattern:?}")]
    NoImages {
        /// The camera id.
        camera: String,
        /// The folder source.
        folder: PathBuf,
        /// The camera's pattern (`*` wildcard).
        pattern: String,
    },
    /// The source is a file that is not an `.mcap` recording.
    #[error("{path} is neither a folder of images nor an .mcap recording")]
    UnknownSource {
        /// The file.
        path: PathBuf,
    },
    /// The poses file could not be read, or a line of it is wrong.
    #[error("poses file {path}: {message}")]
    Poses {
        /// The poses file.
        path: PathBuf,
        /// What is wrong, with the line number where a line is.
        message: String,
    },
    /// The `topics` map is wrong (a target that is no camera id, two
    /// topics for one stream).
    #[error("{}: {source}", source_path.display())]
    TopicMap {
        /// The configured `source`.
        source_path: PathBuf,
        /// What is wrong.
        source: rigcal_recording::TopicMapError,
    },
    /// `topics` is set, but the source is a folder of images.
    #[error(
        "`topics` maps the topics of an MCAP bag, but the source {folder} is a folder of images"
    )]
    TopicsOfAFolder {
        /// The folder source.
        folder: PathBuf,
    },
    /// The recording could not be opened, or is of the wrong schemas.
    #[error(transparent)]
    Recording(#[from] rigcal_recording::RecordingError),
    /// The node was configured as another kind.
    #[error("this node's params are not replay params")]
    WrongParams,
    /// An output's consumers did not all connect within
    /// `connect_timeout_ms`.
    #[error("output `{port}`: {consumers} consumer(s) expected, {connected} connected after {waited_ms} ms")]
    ConsumersMissing {
        /// The output (or the `ack` input, whose producer is missing).
        port: String,
        /// Consumers the graph connects to it.
        consumers: usize,
        /// Consumers connected when the wait gave up.
        connected: usize,
        /// How long the node waited, ms.
        waited_ms: u64,
    },
}

impl rigcal_runtime::NodeError for ReplayError {
    /// What is wrong with the recording, the folder or the node's params
    /// stays wrong: the launcher must not replay a bad bag five times over.
    /// Only the transport's faults (a port, a consumer that did not come)
    /// may pass with a restart.
    fn is_final(&self) -> bool {
        !matches!(
            self,
            ReplayError::Runtime(_) | ReplayError::ConsumersMissing { .. }
        )
    }
}

/// The longest single wait for an acknowledgement: a stop signal is
/// noticed at the latest this late, as in the other nodes' loops.
const STOP_POLL: Duration = Duration::from_millis(500);

/// Runs the replay node until the plan is published (and, in lockstep,
/// acknowledged) or a stop signal arrives.
pub fn run(rt: Runtime) -> Result<(), ReplayError> {
    let NodeParams::Replay(params) = rt.config().params.clone() else {
        return Err(ReplayError::WrongParams);
    };
    let cameras = rt.config().cameras.clone();
    let plan = plan(&params, &cameras)?;

    let out = send::Outputs::open(&rt)?;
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
        let mut missing = out.missing_consumer();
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
    let mut pacer = Pacer::new(&params);
    let mut items = plan.items()?;
    for (i, item) in items.by_ref().enumerate() {
        let item = &item?;
        let delay = pacer.delay(item.stamp_ns(), Instant::now());
        if !delay.is_zero() && !rt.sleep(delay) {
            return Ok(());
        }
        let sending = Instant::now();
        // Only an `ack` input can answer: without one nothing is awaited.
        let answer = out.send(item)?.ack().filter(|_| ack.is_some());
        pacer.sent(sending, answer);
        if let (Some(ack), Some(key)) = (&ack, pacer.awaiting()) {
            while pacer.awaiting().is_some() {
                let wait = pacer.ack_wait(Instant::now()).min(STOP_POLL);
                if rt.wait(&[ack.listener()], wait)? == Wake::Stop {
                    return Ok(());
                }
                while let Some(a) = ack.receive()? {
                    if pacer.acknowledged(&a) {
                        break;
                    }
                }
                if pacer.resend_due(Instant::now()) {
                    eprintln!(
                        "no acknowledgement of {:?} {} #{} within {} ms: sending it again",
                        key.stream, key.camera, key.seq, params.ack_timeout_ms
                    );
                    out.send(item)?;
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
    if let Some(e) = items.missing_mapped_topic() {
        eprintln!("warning: {e}");
    }
    Ok(())
}

//! The odometry node: the robot's ROS 2 poses in, its goals out.
//!
//! Contract: for each configured topic (default `/odom` Odometry to output
//! `odom`, `/amcl_pose` PoseWithCovarianceStamped to output `map`) the node
//! subscribes over zenoh in rmw_zenoh's format and sends each pose as a
//! rigcal `Pose` of that frame, with its covariance, numbered per stream.
//! Nothing on the wire is passed on silently when it is wrong: a sample
//! under another type hash, malformed CDR, a missing or malformed
//! attachment, a non-finite pose (dropped), a stale pose (older than
//! `max_age_ms`), a jump (farther than `max_jump_m` / `max_jump_rad` from
//! the previous pose), and a topic silent for `silence_ms` (the robot's
//! peer gone) each give a stderr line naming the topic, and the status line
//! counts them. The node keeps running through all of them. A `goal` input
//! (the sequencer's commands) turns each `GoToWaypoint` into a
//! `geometry_msgs/msg/PoseStamped` on `goal_topic`.
//!
//! Key design decision: the checks are a pure function ([`PoseCheck`]) of
//! the decoded pose and the stream's previous one, unit-tested without
//! zenoh; the loop only moves samples and reports.

use std::time::{Duration, Instant};

use rigcal_messages::{Command, CommandKind, Pose, PoseFrame};
use rigcal_pipeline::kinds::odometry::{OdometryParams, PoseTopic};
use rigcal_pipeline::NodeParams;
use rigcal_ros2::messages::{self, RobotPose};
use rigcal_ros2::names::Qos;
use rigcal_ros2::node::{GraphEvent, PublisherWatch};
use rigcal_ros2::{Received, Ros2Node, Ros2Subscriber, TypeHashes, ZenohNodeError};
use rigcal_runtime::{Runtime, RuntimeError, Wake};

/// Why the odometry node stopped (the error of every zenoh-speaking node).
pub type OdometryError = ZenohNodeError;

/// What is wrong with a pose, if anything.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseCheck {
    /// Fine.
    Good,
    /// A NaN or infinity, or a zero quaternion: dropped.
    NotFinite,
    /// Older than the limit by `age_ms`: passed on, reported.
    Stale {
        /// How old, ms.
        age_ms: f64,
    },
    /// Far from the previous pose: passed on, reported.
    Jump {
        /// Distance, m.
        metres: f64,
        /// Rotation, rad.
        radians: f64,
    },
}

/// Checks `pose` against the previous pose of its stream and the clock.
pub fn check_pose(
    pose: &RobotPose,
    previous: Option<&RobotPose>,
    now_ns: u64,
    p: &OdometryParams,
) -> PoseCheck {
    if !pose.is_finite() {
        return PoseCheck::NotFinite;
    }
    if let Some(prev) = previous {
        let d: f64 = (0..3)
            .map(|i| (pose.position[i] - prev.position[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let (a, b) = (unit(pose.orientation_xyzw), unit(prev.orientation_xyzw));
        let dot: f64 = (0..4).map(|i| a[i] * b[i]).sum::<f64>().abs().min(1.0);
        let angle = 2.0 * dot.acos();
        if d > p.max_jump_m || angle > p.max_jump_rad {
            return PoseCheck::Jump {
                metres: d,
                radians: angle,
            };
        }
    }
    let age_ns = now_ns.saturating_sub(pose.header.stamp_ns);
    if age_ns > p.max_age_ms * 1_000_000 {
        return PoseCheck::Stale {
            age_ms: age_ns as f64 / 1e6,
        };
    }
    PoseCheck::Good
}

fn unit(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

/// Counts of what one stream reported.
#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    sent: u64,
    flagged: u64,
    dropped: u64,
}

/// How many reports of one kind a stream prints before it only counts
/// them (a robot sending garbage at 50 Hz must not flood the log).
const REPORTS_PER_KIND: u32 = 5;

/// Prints a stream's reports, the first [`REPORTS_PER_KIND`] of each kind.
#[derive(Default)]
struct Reports(std::collections::BTreeMap<&'static str, u32>);

impl Reports {
    fn say(&mut self, kind: &'static str, topic: &str, line: impl FnOnce() -> String) {
        let n = self.0.entry(kind).or_default();
        *n += 1;
        if *n <= REPORTS_PER_KIND {
            eprintln!("odometry: {topic}: {}", line());
        }
        if *n == REPORTS_PER_KIND {
            eprintln!("odometry: {topic}: further `{kind}` reports are only counted (status line)");
        }
    }
}

struct Stream<'a> {
    topic: PoseTopic,
    frame: PoseFrame,
    sub: Ros2Subscriber,
    publishers: PublisherWatch,
    out: rigcal_runtime::Output<'a, Pose>,
    previous: Option<RobotPose>,
    /// When the last sample came; `None` before the first.
    last_rx: Option<Instant>,
    silent: bool,
    seq: u64,
    counts: Counts,
    reports: Reports,
}

/// Decodes one sample of `stream`, or says why not.
fn decode(stream: &Stream<'_>, r: &Received) -> Result<RobotPose, (&'static str, String)> {
    if let Some(hash) = &r.foreign_hash {
        return Err((
            "type hash",
            format!(
                "type hash {hash} is not {} of {} (another definition of the type): dropped",
                stream.sub.type_hash(),
                stream.topic.ty
            ),
        ));
    }
    let decoded = if stream.topic.ty == "nav_msgs/msg/Odometry" {
        messages::decode_odometry(&r.payload)
    } else {
        messages::decode_pose_with_covariance(&r.payload)
    };
    decoded.map_err(|e| {
        (
            "malformed",
            format!(
                "malformed {} ({} bytes): {e}: dropped",
                stream.topic.ty,
                r.payload.len()
            ),
        )
    })
}

impl Stream<'_> {
    /// Takes one received sample: decoded, checked, sent or dropped, and
    /// reported when something is wrong with it.
    fn take(&mut self, r: Received, now_ns: u64, p: &OdometryParams) -> Result<(), RuntimeError> {
        let topic = self.topic.topic.clone();
        self.last_rx = Some(Instant::now());
        if self.silent {
            self.silent = false;
            eprintln!("odometry: {topic}: poses again");
        }
        match &r.attachment {
            Ok(Some(_)) => {}
            Ok(None) => self.reports.say("attachment", &topic, || {
                "a sample without rmw_zenoh's attachment (not an rmw_zenoh publisher?); decoding it anyway".into()
            }),
            Err(e) => self
                .reports
                .say("attachment", &topic, || format!("{e}; decoding it anyway")),
        }
        let pose = match decode(self, &r) {
            Ok(pose) => pose,
            Err((kind, why)) => {
                self.counts.dropped += 1;
                self.reports.say(kind, &topic, || why);
                return Ok(());
            }
        };
        match check_pose(&pose, self.previous.as_ref(), now_ns, p) {
            PoseCheck::NotFinite => {
                self.counts.dropped += 1;
                self.reports.say("not finite", &topic, || {
                    format!(
                        "pose stamped {} ns is not finite (NaN or infinity, or a zero quaternion): dropped",
                        pose.header.stamp_ns
                    )
                });
                return Ok(());
            }
            PoseCheck::Stale { age_ms } => {
                self.counts.flagged += 1;
                self.reports.say("stale", &topic, || {
                    format!(
                        "stale pose, {age_ms:.0} ms old (limit {} ms): passed on, flagged",
                        p.max_age_ms
                    )
                });
            }
            PoseCheck::Jump { metres, radians } => {
                self.counts.flagged += 1;
                self.reports.say("jump", &topic, || {
                    format!(
                        "pose jumped {metres:.3} m / {radians:.3} rad from the previous one (limits {} m, {} rad): passed on, flagged",
                        p.max_jump_m, p.max_jump_rad
                    )
                });
            }
            PoseCheck::Good => {}
        }
        self.seq += 1;
        self.out.send(pose.to_pose(self.frame, self.seq))?;
        self.counts.sent += 1;
        self.previous = Some(pose);
        Ok(())
    }

    /// Reports publishers that came or went, and a topic gone silent.
    fn watch(&mut self, started: Instant, silence: Duration) {
        let topic = &self.topic.topic;
        while let Some(ev) = self.publishers.try_recv() {
            match ev {
                GraphEvent::Appeared { node, zid } => eprintln!(
                    "odometry: {topic}: ROS 2 publisher `{node}` (zenoh id {zid}) is there"
                ),
                GraphEvent::Gone { node, zid } => eprintln!(
                    "odometry: {topic}: ROS 2 publisher `{node}` (zenoh id {zid}) is gone (its liveliness token was withdrawn or its session lost)"
                ),
            }
        }
        if self.silent {
            return;
        }
        match self.last_rx {
            Some(t) if t.elapsed() > silence => {
                self.silent = true;
                eprintln!(
                    "odometry: {topic}: nothing for {} ms since the last pose (the robot's zenoh peer may be gone); waiting for it",
                    silence.as_millis()
                );
            }
            None if started.elapsed() > silence => {
                self.silent = true;
                eprintln!(
                    "odometry: {topic}: no pose yet after {} ms (is the robot's zenoh router or peer reachable, and the topic name right?); waiting for it",
                    silence.as_millis()
                );
            }
            _ => {}
        }
    }
}

/// Runs the node until it is asked to stop.
pub fn run(rt: Runtime) -> Result<(), OdometryError> {
    let NodeParams::Odometry(p) = &rt.config().params else {
        return Err(ZenohNodeError::config(
            rt.node_id(),
            "is not an odometry node",
        ));
    };
    let p = p.clone();
    let hashes = TypeHashes::with_overrides(&p.type_hashes)?;
    let node = Ros2Node::open(&p.zenoh, p.domain, &p.node_name, hashes)?;
    let mut streams = Vec::new();
    for t in &p.topics {
        let frame = if t.output == "map" {
            PoseFrame::Map
        } else {
            PoseFrame::Odom
        };
        streams.push(Stream {
            topic: t.clone(),
            frame,
            sub: node.subscriber(&t.topic, &t.ty, 10)?,
            publishers: node.watch_publishers(&t.topic, &t.ty)?,
            out: rt.output::<Pose>(&t.output)?,
            previous: None,
            last_rx: None,
            silent: false,
            seq: 0,
            counts: Counts::default(),
            reports: Reports::default(),
        });
    }
    let goal_in = match rt.config().input("goal") {
        Some(_) => Some(rt.input::<Command>("goal")?),
        None => None,
    };
    let goal_out = match goal_in {
        Some(_) => Some(node.publisher(
            &p.goal_topic,
            "geometry_msgs/msg/PoseStamped",
            Qos {
                depth: 1,
                transient_local: false,
            },
        )?),
        None => None,
    };
    rt.report_ready();
    eprintln!(
        "odometry: ROS 2 domain {} as `{}`, zenoh id {}: {}",
        p.domain,
        p.node_name,
        node.session().zid(),
        p.topics
            .iter()
            .map(|t| format!("{} -> {}", t.topic, t.output))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let started = Instant::now();
    let silence = Duration::from_millis(p.silence_ms);
    let listeners: Vec<_> = goal_in.iter().map(|g| g.listener()).collect();
    loop {
        if rt.wait(&listeners, Duration::from_millis(5))? == Wake::Stop {
            break;
        }
        if let (Some(gin), Some(gout)) = (&goal_in, &goal_out) {
            while let Some(c) = gin.receive()? {
                if !matches!(c.kind(), Ok(CommandKind::GoToWaypoint)) {
                    continue;
                }
                if !(c.x.is_finite() && c.y.is_finite() && c.yaw.is_finite()) {
                    eprintln!(
                        "odometry: goal {} (waypoint {}) is not finite (x {}, y {}, yaw {}): not sent to {}",
                        c.seq, c.waypoint, c.x, c.y, c.yaw, p.goal_topic
                    );
                    continue;
                }
                let cdr = messages::encode_pose_stamped(c.stamp_ns, &p.goal_frame, c.x, c.y, c.yaw);
                match gout.put(cdr) {
                    Ok(()) => eprintln!(
                        "odometry: goal {} (waypoint {}) -> {}: x {:.3} y {:.3} yaw {:.3} in {}",
                        c.seq, c.waypoint, p.goal_topic, c.x, c.y, c.yaw, p.goal_frame
                    ),
                    Err(e) => eprintln!("odometry: goal {}: {e}", c.seq),
                }
            }
        }
        for s in &mut streams {
            while let Some(r) = s.sub.try_recv() {
                s.take(r, rt.now_ns(), &p)?;
            }
            s.watch(started, silence);
        }
        let status: Vec<String> = streams
            .iter()
            .map(|s| {
                format!(
                    "{} {} sent {} flagged {} dropped{}",
                    s.topic.output,
                    s.counts.sent,
                    s.counts.flagged,
                    s.counts.dropped,
                    if s.silent { " (silent)" } else { "" }
                )
            })
            .collect();
        rt.report_status(&status.join(", "), false);
    }
    for s in &streams {
        eprintln!(
            "odometry: {}: {} poses sent, {} flagged, {} dropped",
            s.topic.topic, s.counts.sent, s.counts.flagged, s.counts.dropped
        );
    }
    rt.report_status("stopped", true);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_ros2::messages::Header;

    fn pose(x: f64, stamp_ns: u64) -> RobotPose {
        RobotPose {
            header: Header {
                stamp_ns,
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            position: [x, 0.0, 0.0],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            covariance: [0.0; 36],
        }
    }

    #[test]
    fn nan_stale_and_jumps_are_told_apart() {
        let p = OdometryParams::default();
        let now = 10_000_000_000;
        assert_eq!(check_pose(&pose(0.0, now), None, now, &p), PoseCheck::Good);
        let mut nan = pose(0.0, now);
        nan.position[1] = f64::NAN;
        assert_eq!(check_pose(&nan, None, now, &p), PoseCheck::NotFinite);
        let mut zero_q = pose(0.0, now);
        zero_q.orientation_xyzw = [0.0; 4];
        assert_eq!(check_pose(&zero_q, None, now, &p), PoseCheck::NotFinite);
        assert!(matches!(
            check_pose(&pose(0.0, now - 2_000_000_000), None, now, &p),
            PoseCheck::Stale { .. }
        ));
        let prev = pose(0.0, now);
        assert!(matches!(
            check_pose(&pose(2.0, now), Some(&prev), now, &p),
            PoseCheck::Jump { .. }
        ));
        assert_eq!(
            check_pose(&pose(0.1, now), Some(&prev), now, &p),
            PoseCheck::Good
        );
        let mut turned = pose(0.0, now);
        turned.orientation_xyzw = [0.0, 0.0, 1.0, 0.0];
        assert!(matches!(
            check_pose(&turned, Some(&prev), now, &p),
            PoseCheck::Jump { .. }
        ));
    }
}

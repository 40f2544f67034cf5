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
use rigcal_ros2::{Received, Ros2Error, Ros2Node, Ros2Subscriber, TypeHashes};
use rigcal_runtime::{Runtime, RuntimeError, Wake};

/// Why the odometry node stopped.
#[derive(Debug, thiserror::Error)]
pub enum OdometryError {
    /// The runtime.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// zenoh or a ROS 2 name.
    #[error(transparent)]
    Ros2(#[from] Ros2Error),
    /// A bad type hash override.
    #[error(transparent)]
    TypeHash(#[from] rigcal_ros2::type_hashes::TypeHashError),
    /// The config is not an odometry node's.
    #[error("node `{0}` is not an odometry node")]
    NotOdometry(String),
}

impl rigcal_runtime::NodeError for OdometryError {}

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
    bad: u64,
}

struct Stream<'a> {
    topic: PoseTopic,
    frame: PoseFrame,
    sub: Ros2Subscriber,
    out: rigcal_runtime::Output<'a, Pose>,
    previous: Option<RobotPose>,
    last_rx: Instant,
    silent: bool,
    seq: u64,
    counts: Counts,
}

/// Decodes one sample of `stream`, or says why not.
fn decode(stream: &Stream<'_>, r: &Received) -> Result<RobotPose, String> {
    if let Some(hash) = &r.foreign_hash {
        return Err(format!(
            "type hash {hash} is not {} of {} (another definition of the type): dropped",
            stream.sub.type_hash(),
            stream.topic.ty
        ));
    }
    let decoded = if stream.topic.ty == "nav_msgs/msg/Odometry" {
        messages::decode_odometry(&r.payload)
    } else {
        messages::decode_pose_with_covariance(&r.payload)
    };
    decoded.map_err(|e| format!("malformed {} ({} bytes): {e}: dropped", stream.topic.ty, r.payload.len()))
}

/// Runs the node until it is asked to stop.
pub fn run(rt: Runtime) -> Result<(), OdometryError> {
    let NodeParams::Odometry(p) = &rt.config().params else {
        return Err(OdometryError::NotOdometry(rt.node_id().to_string()));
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
            out: rt.output::<Pose>(&t.output)?,
            previous: None,
            last_rx: Instant::now(),
            silent: false,
            seq: 0,
            counts: Counts::default(),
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
                    eprintln!("odometry: goal {} is not finite: not sent to {}", c.seq, p.goal_topic);
                    continue;
                }
                let cdr = messages::encode_pose_stamped(rt.now_ns(), &p.goal_frame, c.x, c.y, c.yaw);
                match gout.put(cdr) {
                    Ok(()) => eprintln!(
                        "odometry: goal {} (waypoint {}) -> {}: x {:.3} y {:.3} yaw {:.3}",
                        c.seq, c.waypoint, p.goal_topic, c.x, c.y, c.yaw
                    ),
                    Err(e) => eprintln!("odometry: goal {}: {e}", c.seq),
                }
            }
        }
        for s in &mut streams {
            while let Some(r) = s.sub.try_recv() {
                s.last_rx = Instant::now();
                if s.silent {
                    s.silent = false;
                    eprintln!("odometry: {} is back", s.topic.topic);
                }
                match &r.attachment {
                    Ok(Some(_)) => {}
                    Ok(None) => eprintln!(
                        "odometry: {}: sample without rmw_zenoh's attachment (not an rmw_zenoh publisher?); decoding it anyway",
                        s.topic.topic
                    ),
                    Err(e) => eprintln!("odometry: {}: {e}; decoding it anyway", s.topic.topic),
                }
                let pose = match decode(s, &r) {
                    Ok(pose) => pose,
                    Err(why) => {
                        s.counts.bad += 1;
                        eprintln!("odometry: {}: {why}", s.topic.topic);
                        continue;
                    }
                };
                match check_pose(&pose, s.previous.as_ref(), rt.now_ns(), &p) {
                    PoseCheck::NotFinite => {
                        s.counts.bad += 1;
                        eprintln!(
                            "odometry: {}: pose stamped {} ns is not finite (NaN or infinity): dropped",
                            s.topic.topic, pose.header.stamp_ns
                        );
                        continue;
                    }
                    PoseCheck::Stale { age_ms } => {
                        s.counts.bad += 1;
                        eprintln!(
                            "odometry: {}: stale pose, {age_ms:.0} ms old (limit {} ms): passed on, flagged",
                            s.topic.topic, p.max_age_ms
                        );
                    }
                    PoseCheck::Jump { metres, radians } => {
                        s.counts.bad += 1;
                        eprintln!(
                            "odometry: {}: pose jumped {metres:.3} m / {radians:.3} rad from the previous one (limits {} m, {} rad): passed on, flagged",
                            s.topic.topic, p.max_jump_m, p.max_jump_rad
                        );
                    }
                    PoseCheck::Good => {}
                }
                s.seq += 1;
                s.out.send(pose.to_pose(s.frame, s.seq))?;
                s.counts.sent += 1;
                s.previous = Some(pose);
            }
            if !s.silent && s.last_rx.elapsed() > silence {
                s.silent = true;
                eprintln!(
                    "odometry: nothing on {} for {} ms (the robot's zenoh peer may be gone); waiting for it",
                    s.topic.topic, p.silence_ms
                );
            }
        }
        let status: Vec<String> = streams
            .iter()
            .map(|s| {
                format!(
                    "{} {} sent {} flagged{}",
                    s.topic.output,
                    s.counts.sent,
                    s.counts.bad,
                    if s.silent { " (silent)" } else { "" }
                )
            })
            .collect();
        rt.report_status(&status.join(", "), false);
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
        assert_eq!(check_pose(&pose(0.1, now), Some(&prev), now, &p), PoseCheck::Good);
        let mut turned = pose(0.0, now);
        turned.orientation_xyzw = [0.0, 0.0, 1.0, 0.0];
        assert!(matches!(
            check_pose(&turned, Some(&prev), now, &p),
            PoseCheck::Jump { .. }
        ));
    }
}

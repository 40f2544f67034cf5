//! The lift node's loop over real iceoryx2 (an isolated prefix and root)
//! against the simulated rig over real HTTP: a `LiftTo` command in, `Moving`
//! then `Idle` at the height out, and a stop of the node stops the rig.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rigcal_liftrig::sim::SimRig;
use rigcal_messages::{Command, CommandKind, LiftMotion, LiftState};
use rigcal_pipeline::kinds::lift::LiftParams;
use rigcal_pipeline::kinds::sim_rig::SimRigParams;
use rigcal_pipeline::*;
use rigcal_runtime::Runtime;

/// Removes the run's shared memory even when the test fails.
struct Sweep(Iceoryx2Isolation);
impl Drop for Sweep {
    fn drop(&mut self) {
        rigcal_runtime::remove_run_resources(&self.0);
    }
}

fn port(name: &str, producer: &str, ty: PortType) -> ResolvedPort {
    ResolvedPort {
        port: name.into(),
        producer: format!("{producer}/{name}"),
        service: format!("rigcal/{producer}/{name}"),
        ty,
        max_bytes: 0,
        queue_depth: 16,
        subscribers: 1,
        history: 0,
        consumers: 1,
    }
}

fn node(
    id: &str,
    iso: &Iceoryx2Isolation,
    clock: Clock,
    params: NodeParams,
    inputs: Vec<ResolvedPort>,
    outputs: Vec<ResolvedPort>,
) -> ResolvedNode {
    ResolvedNode {
        mode: Mode::Sim,
        inputs,
        outputs,
        ..rigcal_runtime::testing::resolved_node(
            id,
            params,
            rigcal_runtime::testing::run_context(&iso.root, iso.clone(), clock),
        )
    }
}

fn lift_to(seq: u64, stamp_ns: u64, h: f64) -> Command {
    Command {
        lift_height_mm: h,
        ..Command::new(CommandKind::LiftTo, seq, stamp_ns)
    }
}

#[test]
fn lift_to_over_iceoryx2_publishes_moving_then_idle_at_the_height() {
    let dir = tempfile::tempdir().unwrap();
    let iso = Iceoryx2Isolation {
        prefix: format!("rlift{}_", std::process::id()),
        root: dir.path().join("iox2"),
    };
    let _sweep = Sweep(iso.clone());
    // A 10x clock shared by the rig and the node, as the launcher hands one
    // clock to every node of a run.
    let clock = Clock::starting_now(10.0);
    let rig = SimRig::start(
        &SimRigParams {
            listen: "127.0.0.1:0".into(),
            speed_mm_s: 100.0,
            ..Default::default()
        },
        clock,
    )
    .unwrap();
    let params = LiftParams {
        base_url: rig.url(),
        poll_ms: 50,
        timeout_ms: 500,
        ..Default::default()
    };
    let lift_cfg = node(
        "lift",
        &iso,
        clock,
        NodeParams::Lift(params),
        vec![port("commands", "seq", PortType::Command)],
        vec![port("state", "lift", PortType::LiftState)],
    );
    let stop = Arc::new(AtomicBool::new(false));
    let node_stop = stop.clone();
    let lift = std::thread::spawn(move || {
        let rt = Runtime::open(lift_cfg).unwrap();
        rigcal_lift::run_until(rt, &node_stop).map_err(|e| e.to_string())
    });

    let seq_cfg = node(
        "seq",
        &iso,
        clock,
        NodeParams::Recorder(Default::default()),
        vec![port("state", "lift", PortType::LiftState)],
        vec![port("commands", "seq", PortType::Command)],
    );
    let rt = Runtime::open(seq_cfg).unwrap();
    let commands = rt.output::<Command>("commands").unwrap();
    let states = rt.input::<LiftState>("state").unwrap();
    let mut seen: Vec<LiftState> = Vec::new();
    // Waits for a state that satisfies `want`, at most `limit` of wall time.
    let mut wait_for = |want: &dyn Fn(&LiftState) -> bool, limit: Duration| -> LiftState {
        let end = Instant::now() + limit;
        loop {
            while let Some(s) = states.receive().unwrap() {
                seen.push(s);
                if want(&s) {
                    return s;
                }
            }
            assert!(
                Instant::now() < end,
                "no wanted state within {limit:?}: {:?}",
                seen.iter()
                    .map(|s| (s.motion(), s.height_mm, s.last_error().map(str::to_string)))
                    .collect::<Vec<_>>()
            );
            let _ = rt.wait(&[states.listener()], Duration::from_millis(50));
        }
    };
    // The node polled the rig and published where the lift is.
    let first = wait_for(
        &|s| s.motion() == Ok(LiftMotion::Idle),
        Duration::from_secs(10),
    );
    assert!(first.height_mm.abs() < 1.0, "{}", first.height_mm);
    let deadline = Instant::now() + Duration::from_secs(5);
    while commands.subscriber_count() == 0 {
        assert!(Instant::now() < deadline, "the lift node never subscribed");
        std::thread::sleep(Duration::from_millis(10));
    }

    let sent_ns = clock.now_ns();
    commands.send(lift_to(0, sent_ns, 200.0)).unwrap();
    let moving = wait_for(
        &|s| s.motion() == Ok(LiftMotion::Moving),
        Duration::from_secs(3),
    );
    assert!(moving.stamp_ns >= sent_ns);
    // 200 mm at 100 mm/s: 2 s of run time, 0.2 s of wall.
    let idle = wait_for(
        &|s| s.motion() == Ok(LiftMotion::Idle),
        Duration::from_secs(3),
    );
    assert!((idle.height_mm - 200.0).abs() <= 2.0, "{}", idle.height_mm);
    assert_eq!(idle.last_error(), None);
    let travel_s = (idle.stamp_ns - sent_ns) as f64 * 1e-9;
    assert!(
        (2.0..3.5).contains(&travel_s),
        "travel took {travel_s} s of run time"
    );
    assert_eq!(rig.truth().height_mm, 200.0);

    // Stopping the node mid-move stops the rig.
    commands.send(lift_to(1, clock.now_ns(), 0.0)).unwrap();
    wait_for(
        &|s| s.motion() == Ok(LiftMotion::Moving),
        Duration::from_secs(3),
    );
    stop.store(true, Ordering::Relaxed);
    lift.join().unwrap().unwrap();
    let t = rig.truth();
    assert!(
        !t.moving && t.height_mm > 0.0 && t.height_mm < 200.0,
        "{t:?}"
    );
}

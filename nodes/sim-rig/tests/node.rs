//! The sim-rig node serves the rig's contract on the run's clock until it
//! is stopped, then releases its port.

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rigcal_liftrig::client::{RigClient, RigError};
use rigcal_liftrig::contract::RigRequest;
use rigcal_pipeline::kinds::sim_rig::SimRigParams;
use rigcal_pipeline::*;
use rigcal_runtime::Runtime;

#[test]
fn the_node_serves_until_stopped_on_the_runs_clock() {
    let dir = tempfile::tempdir().unwrap();
    let iso = Iceoryx2Isolation {
        prefix: format!("rsimrig{}_", std::process::id()),
        root: dir.path().join("iox2"),
    };
    // A port that was free a moment ago (the node reports its address only
    // on stderr, so the test picks it).
    let listen = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().to_string()
    };
    let params = SimRigParams {
        listen: listen.clone(),
        speed_mm_s: 10.0,
        ..Default::default()
    };
    let clock = Clock::starting_now(20.0);
    let cfg = ResolvedNode {
        mode: Mode::Sim,
        ..rigcal_runtime::testing::resolved_node(
            "rig",
            NodeParams::SimRig(params),
            rigcal_runtime::testing::run_context(&iso.root, iso.clone(), clock),
        )
    };
    let stop = Arc::new(AtomicBool::new(false));
    let node_stop = stop.clone();
    let node = std::thread::spawn(move || {
        let rt = Runtime::open(cfg).unwrap();
        rigcal_sim_rig::run_until(rt, &node_stop).map_err(|e| e.to_string())
    });
    let client = RigClient::new(
        &format!("http://{listen}"),
        Default::default(),
        Duration::from_millis(300),
    )
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while client.truth().is_err() {
        assert!(Instant::now() < deadline, "the node never served");
        std::thread::sleep(Duration::from_millis(20));
    }
    // 10 mm/s on a 20x clock: 50 mm take 5 s of run time, 0.25 s of wall.
    let t0 = Instant::now();
    assert!(client.send(RigRequest::MoveTo(50.0)).unwrap().moving);
    while client.truth().unwrap().moving {
        assert!(t0.elapsed() < Duration::from_secs(3), "still moving");
        std::thread::sleep(Duration::from_millis(10));
    }
    let wall = t0.elapsed();
    assert!(
        wall >= Duration::from_millis(200) && wall < Duration::from_secs(2),
        "{wall:?}"
    );
    assert_eq!(client.truth().unwrap().height_mm, 50.0);
    stop.store(true, Ordering::Relaxed);
    node.join().unwrap().unwrap();
    assert!(matches!(
        client.send(RigRequest::State),
        Err(RigError::Refused { .. })
    ));
    rigcal_runtime::remove_run_resources(&iso);
}

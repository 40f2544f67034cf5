//! The simulated lift rig node: serves the rig's HTTP contract
//! ([`rigcal_liftrig::sim::SimRig`]) on `params.listen`, on the run's
//! clock, until SIGINT/SIGTERM. It has no ports: the `lift` node talks to
//! it over HTTP and the simulated camera reads the board's true height
//! from `GET /sim/truth`. The launcher stops it after those clients
//! (`rigcal_pipeline::Node::services`), so the bridge's last `POST /stop`
//! still finds it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rigcal_liftrig::sim::{SimError, SimRig};
use rigcal_pipeline::NodeParams;
use rigcal_runtime::{Runtime, RuntimeError, Wake};

/// Why the sim-rig node stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimRigError {
    /// The runtime failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The server could not start (bad params, address in use).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// It was started with another kind's params.
    #[error("node `{0}` is not a sim-rig node")]
    NotASimRig(String),
}

impl rigcal_runtime::NodeError for SimRigError {}

/// Serves until SIGINT/SIGTERM.
pub fn run(rt: Runtime) -> Result<(), SimRigError> {
    run_until(rt, &AtomicBool::new(false))
}

/// Serves until SIGINT/SIGTERM or until `stop` is set.
pub fn run_until(rt: Runtime, stop: &AtomicBool) -> Result<(), SimRigError> {
    let NodeParams::SimRig(params) = &rt.config().params else {
        return Err(SimRigError::NotASimRig(rt.node_id().to_string()));
    };
    let rig = SimRig::start(params, rt.clock())?;
    eprintln!("sim-rig: serving the lift rig at {}", rig.url());
    rt.report_ready();
    while !stop.load(Ordering::Relaxed) {
        if rt.wait(&[], Duration::from_millis(200))? == Wake::Stop {
            break;
        }
        let t = rig.truth();
        rt.report_status(
            &format!(
                "{:.1} mm{} requests={}",
                t.height_mm,
                if t.moving { " moving" } else { "" },
                rig.requests_served()
            ),
            false,
        );
    }
    // Its clients were stopped first (the launcher's order), so this is
    // where they left the lift.
    let (t, served) = (rig.truth(), rig.requests_served());
    drop(rig);
    eprintln!(
        "sim-rig: stopped serving at {:.1} mm, {}, after {served} rig requests",
        t.height_mm,
        if t.moving {
            "still moving"
        } else {
            "not moving"
        }
    );
    rt.report_status("stopped", true);
    Ok(())
}

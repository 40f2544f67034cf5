//! The lift bridge node: the sequencer's `LiftTo` / `LiftStop` commands in
//! (iceoryx2, port `commands`, optional), HTTP to the rig, the lift's
//! `LiftState` out (port `state`), stamped with the run's clock.
//!
//! Contract: the node is a loop around [`rigcal_liftrig::bridge::Bridge`],
//! which decides every request and every published state (see its docs for
//! what Idle, Moving and Fault mean). The loop sleeps in the runtime's
//! WaitSet until a command arrives or the bridge's next poll, retry or
//! heartbeat is due, so it never busy-polls; polls are at least
//! [`rigcal_liftrig::bridge::MIN_POLL_WALL`] of wall time apart. Each HTTP
//! request is bounded by `timeout_ms`, so one turn of the loop is too. On
//! SIGINT/SIGTERM it sends `POST stop` before it exits.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rigcal_liftrig::bridge::{Bridge, BridgeConfig};
use rigcal_liftrig::client::{RigClient, RigError};
use rigcal_liftrig::contract::RigRequest;
use rigcal_messages::{Command, LiftState};
use rigcal_pipeline::NodeParams;
use rigcal_runtime::{Runtime, RuntimeError, Wake};

/// The longest the loop sleeps without looking at the stop flag, wall.
const MAX_SLEEP: Duration = Duration::from_millis(200);

/// Why the lift node stopped.
#[derive(Debug, thiserror::Error)]
pub enum LiftError {
    /// Opening or using its ports failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Its params cannot make a client (the pipeline check rejects them first).
    #[error(transparent)]
    Client(#[from] RigError),
    /// It was started with another kind's params.
    #[error("node `{0}` is not a lift node")]
    NotALift(String),
}

impl rigcal_runtime::NodeError for LiftError {}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(rt: Runtime) -> Result<(), LiftError> {
    run_until(rt, &AtomicBool::new(false))
}

/// Runs the bridge until SIGINT/SIGTERM or until `stop` is set (tests run
/// the node in a thread), then stops the rig.
pub fn run_until(rt: Runtime, stop: &AtomicBool) -> Result<(), LiftError> {
    let NodeParams::Lift(params) = &rt.config().params else {
        return Err(LiftError::NotALift(rt.node_id().to_string()));
    };
    let params = params.clone();
    let clock = rt.clock();
    let client = RigClient::new(
        &params.base_url,
        params.paths.clone(),
        Duration::from_millis(params.timeout_ms),
    )?;
    let commands = match rt.config().input("commands") {
        Some(_) => Some(rt.input::<Command>("commands")?),
        None => None,
    };
    let out = rt.output::<LiftState>("state")?;
    let mut bridge = Bridge::new(BridgeConfig::from_params(&params, &clock), rt.now_ns());
    rt.report_ready();
    // Its first states reach every consumer alike (the solver and a
    // recorder), or a live run and its recording would differ.
    if !out.await_consumers(std::time::Duration::from_secs(10)) {
        eprintln!("lift: not every consumer of `state` connected within 10 s; publishing anyway");
    }
    eprintln!("lift: bridging {}", client.base());
    let listeners: Vec<_> = commands.iter().map(|c| c.listener()).collect();
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(c) = &commands {
            while let Some(cmd) = c.receive()? {
                bridge.command(rt.now_ns(), &cmd);
            }
        }
        for e in rigcal_liftrig::pump(&mut bridge, &client, &clock, |s| out.send(s))? {
            eprintln!("lift: {e}");
        }
        let (motion, why) = bridge.motion();
        rt.report_status(
            &format!(
                "{motion:?} {:.1} mm {}",
                bridge.height_mm(),
                why.unwrap_or("")
            ),
            false,
        );
        let run_wait = Duration::from_nanos(bridge.next_wake_ns().saturating_sub(rt.now_ns()));
        let wait = clock
            .wall_duration(run_wait)
            .clamp(Duration::from_millis(1), MAX_SLEEP);
        if rt.wait(&listeners, wait)? == Wake::Stop {
            break;
        }
    }
    // Stopping: the rig must not keep driving a board nobody watches.
    match client.send(RigRequest::Stop) {
        Ok(state) => eprintln!("lift: stopped the rig at {:.1} mm", state.height_mm),
        Err(e) => eprintln!("lift: could not stop the rig: {e}"),
    }
    rt.report_status("stopped", true);
    Ok(())
}

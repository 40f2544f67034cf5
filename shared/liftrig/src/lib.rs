//! The calibration rig's lift over HTTP.
//!
//! The paper's lift rig is an Arduino with an L298N motor driver and an
//! ESP-01 Wi-Fi module, driven by "ascend" and "descend" over HTTP. This
//! crate holds everything about talking to it that is not IPC:
//!
//! - [`contract`]: the HTTP contract the firmware implements (also written
//!   out for the firmware's authors in `docs/lift-rig.md`);
//! - [`client`]: a blocking client with a deadline on every request and a
//!   typed error, naming the URL, for every way a request can fail;
//! - [`bridge`]: the lift bridge's logic as a pure state machine (time,
//!   commands and answers in; requests and `LiftState`s out), so every
//!   fault is testable without a network;
//! - [`sim`]: the simulated rig, a real HTTP server with motion time, end
//!   stops, an encoder error and fault injection, on the run's clock.
//!
//! Key design decision: the bridge decides and the node only carries
//! (commands from iceoryx2 in, requests over HTTP, states out), so the node
//! crate is a loop and the behaviour lives here, tested against the
//! simulated rig over real HTTP.
//!
//! ```
//! use rigcal_liftrig::{bridge::{Bridge, BridgeConfig}, client::RigClient, sim::SimRig};
//! use rigcal_pipeline::kinds::{lift::LiftParams, sim_rig::SimRigParams};
//! use rigcal_pipeline::Clock;
//! let clock = Clock::starting_now(1.0);
//! let rig = SimRig::start(&SimRigParams { listen: "127.0.0.1:0".into(), ..Default::default() }, clock).unwrap();
//! let params = LiftParams { base_url: rig.url(), ..Default::default() };
//! let client = RigClient::new(&params.base_url, params.paths.clone(), std::time::Duration::from_millis(500)).unwrap();
//! let mut bridge = Bridge::new(BridgeConfig::from_params(&params, &clock), clock.now_ns());
//! let request = bridge.next_request(clock.now_ns()).unwrap();
//! bridge.answer(clock.now_ns(), client.send(request));
//! let state = bridge.publish(clock.now_ns()).unwrap();
//! assert_eq!(state.motion(), Ok(rigcal_messages::LiftMotion::Idle));
//! ```

pub mod bridge;
pub mod client;
pub mod contract;
pub mod sim;

use bridge::Bridge;
use client::{RigClient, RigError};
use rigcal_messages::LiftState;
use rigcal_pipeline::Clock;

/// One turn of a bridge's loop: sends every request `bridge` wants now
/// (one at a time, each bounded by the client's timeout), hands it each
/// answer, and passes every state it then publishes (plus one after the
/// last request) to `publish`. Returns the failed requests' errors, for
/// the log. The `lift` node and the tests run this between their waits.
pub fn pump<E>(
    bridge: &mut Bridge,
    client: &RigClient,
    clock: &Clock,
    mut publish: impl FnMut(LiftState) -> Result<(), E>,
) -> Result<Vec<RigError>, E> {
    let mut errors = Vec::new();
    while let Some(request) = bridge.next_request(clock.now_ns()) {
        let result = client.send(request);
        if let Err(e) = &result {
            errors.push(e.clone());
        }
        bridge.answer(clock.now_ns(), result);
        if let Some(s) = bridge.publish(clock.now_ns()) {
            publish(s)?;
        }
    }
    if let Some(s) = bridge.publish(clock.now_ns()) {
        publish(s)?;
    }
    Ok(errors)
}

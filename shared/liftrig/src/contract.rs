//! The rig's HTTP contract: what the ESP-01/Arduino firmware serves and the
//! simulated rig imitates (`docs/lift-rig.md` is the same contract in
//! prose, for the firmware's authors).
//!
//! - `GET /state` answers 200 with [`RigState`] as JSON:
//!   `{"height_mm": 120.5, "moving": true, "target_mm": 300.0, "fault": null}`.
//! - `POST /ascend`, `POST /descend`: drive to the upper / lower end stop.
//! - `POST /move?height_mm=H`: drive to height `H` (mm).
//! - `POST /stop`: stop where it is.
//!
//! Each `POST` answers 200 with the state *after* the command took effect
//! (`moving` already `true` for a move that has to travel), 400 for a
//! missing or malformed argument, 422 for a height outside the end stops,
//! 5xx when the motor cannot do it. Errors carry [`ErrorBody`] as JSON. The
//! rig may close the connection after every answer.
//!
//! Key design decision: the contract is deliberately small and plain (one
//! JSON object, query arguments, no request bodies), so an ESP-01 running a
//! few dozen lines of firmware can serve it.

use serde::{Deserialize, Serialize};

/// The query argument of the move endpoint: `?height_mm=H`.
pub const HEIGHT_ARG: &str = "height_mm";

/// What `GET /state` (and every successful `POST`) answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigState {
    /// The lift's height as its encoder reads it, mm.
    pub height_mm: f64,
    /// Whether the motor is driving.
    pub moving: bool,
    /// Where it is driving to, mm; `null` at rest.
    #[serde(default)]
    pub target_mm: Option<f64>,
    /// The motor's fault, `null` when there is none.
    #[serde(default)]
    pub fault: Option<String>,
}

/// The JSON body of a 4xx or 5xx answer: `{"error": "text"}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorBody {
    /// What went wrong, in words.
    pub error: String,
}

/// What `GET /sim/truth` of the simulated rig answers: where the board
/// really is (no encoder error, no injected wrong height).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The true height, mm.
    pub height_mm: f64,
    /// Whether the lift is really moving.
    pub moving: bool,
}

/// The simulated rig's control endpoints (never part of the firmware).
pub mod sim {
    /// `POST ?kind=KIND&key=value...`: inject a fault now (the keys of
    /// `rigcal_pipeline::kinds::sim_rig::SimFault`).
    pub const FAULT: &str = "/sim/fault";
    /// `POST`: clear every fault, injected or scheduled.
    pub const CLEAR: &str = "/sim/clear";
    /// `GET`: the true height ([`super::Truth`]).
    pub const TRUTH: &str = "/sim/truth";
}

/// The rig requests the bridge sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RigRequest {
    /// `GET state`.
    State,
    /// `POST ascend`.
    Ascend,
    /// `POST descend`.
    Descend,
    /// `POST move_to?height_mm=H`.
    MoveTo(f64),
    /// `POST stop`.
    Stop,
}

impl RigRequest {
    /// `GET` or `POST`.
    pub fn method(self) -> &'static str {
        match self {
            Self::State => "GET",
            _ => "POST",
        }
    }
}

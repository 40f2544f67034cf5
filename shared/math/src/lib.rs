//! rigcal's calibration math: camera models, homographies, Zhang's closed
//! form, planar PnP, bundle adjustment with uncertainty, aggregation over
//! runs, and seeded synthetic ground truth.
//!
//! This crate is pure: no files, no processes, no IPC, no async. Everything
//! takes plain values and returns plain values or a typed [`MathError`].
//! Conventions (pixel origin, frames, rotation parameterization) are in
//! `CONVENTIONS.md` beside this crate's `Cargo.toml`.

pub mod aggregate;
pub mod board;
pub mod calibrate;
pub mod camera;
pub mod extrinsics;
pub mod handeye;
pub mod homography;
pub mod lsq;
pub mod pnp;
pub mod so3;
pub mod stereo;
pub mod synth;
pub mod zhang;

pub use board::Board;
pub use calibrate::{
    calibrate, Calibration, CalibrationError, CalibrationOptions, ViewObservation,
};
pub use camera::{Camera, CameraModel};

/// Errors of the math crate. Each reads as a sentence.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MathError {
    #[error("invalid board: {0}")]
    InvalidBoard(String),
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
    #[error(
        "undistortion did not converge at pixel ({u:.3}, {v:.3}) after {iterations} iterations"
    )]
    UnprojectDiverged { u: f64, v: f64, iterations: usize },
}

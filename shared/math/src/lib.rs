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
pub mod loss;
pub mod lsq;
pub mod pnp;
pub mod repeats;
pub mod so3;
pub mod stereo;
pub mod synth;
pub mod undistort;
pub mod zhang;

pub use board::Board;
pub use calibrate::{
    calibrate, Calibration, CalibrationError, CalibrationOptions, ViewObservation,
};
pub use camera::{Camera, CameraModel};

/// Errors of the math crate. Each reads as a sentence.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MathError {
    /// A board rigcal cannot use (fewer than 2x2 or more than 10000 inner
    /// corners, a square size that is not positive); the message says which.
    #[error("invalid board: {0}")]
    InvalidBoard(String),
    /// Camera parameters of the wrong count for the model, or not finite;
    /// the message says which.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
    /// A stereo pair that cannot be rectified (zero baseline, empty image,
    /// a rectification without a finite camera matrix); the message says
    /// which.
    #[error("cannot rectify the stereo pair: {0}")]
    DegenerateStereo(String),
    /// The iterative inversion of the distortion did not converge.
    #[error(
        "undistortion did not converge at pixel ({u:.3}, {v:.3}) after {iterations} iterations"
    )]
    UnprojectDiverged {
        /// The pixel's column.
        u: f64,
        /// The pixel's row.
        v: f64,
        /// Iterations run.
        iterations: usize,
    },
}

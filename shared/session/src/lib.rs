//! A robot calibration session: the scene it happened in, the views it
//! produced, and the whole solve from views to result files.
//!
//! * [`Scene`]: the `[scene]` section of a pipeline.toml (and of a
//!   simulated recording's metadata): the rig's pose in the map, its lift
//!   axis and board, the nominal mount the paper assumes, and measurement
//!   noise. Parsed strictly.
//! * [`SessionAssembler`]: a step function over the pipeline's messages
//!   (sequencer commands, localization and odometry poses, lift states,
//!   corners per camera) that groups views into stations (a stop of the
//!   robot) and waypoints, as the extrinsics need them. Time comes only from
//!   the messages.
//! * partial views: a board partly out of view comes from the detector as an
//!   unlabelled grid ([`Event::UnlabelledGrid`]); [`solve`] first labels the
//!   reference camera's from the session's pose prior (a full view at the
//!   same waypoint, the se3 mount, the lift and the turn's odometry; the
//!   `hinted` module) and says in the notes what it labelled and refused.
//! * [`solve`]: intrinsics per camera (one joint solve over all views),
//!   camera-to-camera (stereo, jointly with the intrinsics) and
//!   camera-to-base by the paper's method, SE(3) and fused; every method
//!   that cannot run says why instead of failing the whole result.
//!
//! The solver node and `rigcal solve-session` both call [`solve`], so a
//! replayed pipeline and the offline command give the same numbers.

mod assembler;
mod config;
mod depth;
mod events;
mod hinted;
pub mod intake;
mod solve;

pub use assembler::{Assembled, CameraViews, CaptureWindow, SessionAssembler, UnlabelledView};
pub use config::{
    pose_config, pose_isometry, NoiseConfig, PoseConfig, RigConfig, Scene, SceneConfig, SceneError,
};
pub use depth::{sample_depth16, DepthPairing, MAX_PENDING_CORNERS, MAX_PENDING_DEPTH};
pub use events::{Event, GridRecord};
pub use intake::{Entry, Intake, IntakeConfig, IntakeMessage, Taken};
pub use solve::{
    solve, BoardPose, BoardSummary, PlanarSummary, SceneSummary, SessionResult, StationSummary,
};

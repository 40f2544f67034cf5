//! [`Event`]: one message of a session as the assembler takes it, owned
//! and serializable so the solver node journals exactly what it will solve.
//! Stamps travel beside the events, never inside them.

use nalgebra::Vector2;
use rigcal_math::extrinsics::Planar;
use serde::{Deserialize, Serialize};

/// A message of the session, as the assembler needs it. Owned and
/// serializable, so the solver node can journal exactly what it will solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case", deny_unknown_fields)]
pub enum Event {
    /// The robot was sent to a waypoint: a new station begins.
    GoToWaypoint {
        /// The waypoint's index in the sequencer's plan.
        waypoint: u32,
    },
    /// The sequencer asked for a capture: the corners stamped from here to
    /// the next command are its frames (kept unless it rejects them).
    Capture,
    /// The sequencer rejected its last capture (blur, motion, no board):
    /// the corners stamped since that [`Event::Capture`] are dropped.
    CaptureRejected,
    /// A localization (map) pose of the base: x, y (m), yaw (rad).
    Localization {
        /// x in the map (m).
        x: f64,
        /// y in the map (m).
        y: f64,
        /// Heading about the vertical (rad).
        yaw: f64,
    },
    /// A wheel-odometry pose of the base: x, y (m), yaw (rad) in the odom
    /// frame.
    Odometry {
        /// x in the odom frame (m).
        x: f64,
        /// y in the odom frame (m).
        y: f64,
        /// Heading about the vertical (rad).
        yaw: f64,
    },
    /// The lift reports its height.
    Lift {
        /// Height of an idle lift (m).
        height_m: f64,
    },
    /// Corners of one camera's frame (row-major, `None` = not seen).
    Corners {
        /// The camera (as the topic names it).
        camera: String,
        /// The frame's sequence number on its camera's stream.
        frame_seq: u64,
        /// `[width, height]` in pixels.
        image_size: [u32; 2],
        /// Pixel positions, `cols * rows` entries.
        corners: Vec<Option<[f64; 2]>>,
    },
    /// Why a message of the session could not be used (goes into the
    /// result's notes, in stamp order).
    Note {
        /// The sentence for the notes.
        text: String,
    },
    /// The registered depth (camera z, m) at each corner of frame
    /// `frame_seq` of `camera`; paired by frame, whatever its stamp.
    CornerDepth {
        /// The reference camera the depth is registered to.
        camera: String,
        /// The frame whose corners were sampled.
        frame_seq: u64,
        /// Depth per corner (m), `None` without a return.
        depth_m: Vec<Option<f64>>,
    },
}

impl Event {
    /// A localization event of a planar map pose.
    pub fn localization(p: Planar) -> Self {
        Self::Localization {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        }
    }

    /// An odometry event of a planar odom pose.
    pub fn odometry(p: Planar) -> Self {
        Self::Odometry {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        }
    }

    /// A corners event (`None` = corner not seen).
    pub fn corners(
        camera: &str,
        frame_seq: u64,
        image_size: [u32; 2],
        corners: &[Option<Vector2<f64>>],
    ) -> Self {
        Self::Corners {
            camera: camera.to_string(),
            frame_seq,
            image_size,
            corners: corners.iter().map(|c| c.map(|v| [v.x, v.y])).collect(),
        }
    }

    /// Order among events with the same stamp: what a view depends on
    /// (waypoint, poses, lift) comes before the view.
    pub(crate) fn rank(&self) -> u8 {
        match self {
            Self::GoToWaypoint { .. } => 0,
            Self::Localization { .. } | Self::Odometry { .. } => 1,
            Self::Lift { .. } => 2,
            Self::Capture => 3,
            Self::Corners { .. } => 4,
            Self::CornerDepth { .. } => 5,
            Self::Note { .. } | Self::CaptureRejected => 6,
        }
    }
}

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
    /// A partial board of one camera's frame that the detector grew but
    /// could not label alone; the solve labels it from the pose prior.
    UnlabelledGrid {
        /// The camera (as the topic names it).
        camera: String,
        /// The frame's sequence number on its camera's stream.
        frame_seq: u64,
        /// `[width, height]` in pixels.
        image_size: [u32; 2],
        /// The grid.
        grid: GridRecord,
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
            Self::Corners { .. } | Self::UnlabelledGrid { .. } => 4,
            Self::CornerDepth { .. } => 5,
            Self::Note { .. } | Self::CaptureRejected => 6,
        }
    }
}

/// An unlabelled grid as the session keeps it (see
/// `rigcal_detect::UnlabelledGrid`, whose canonical form it is).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridRecord {
    /// Grid rows (at most the board's rows).
    pub rows: usize,
    /// Grid columns (at most the board's columns).
    pub cols: usize,
    /// The square whose top-left corner is local `(0, 0)` is dark.
    pub dark_even: bool,
    /// Border evidence of the top, bottom, left and right sides: 0 unknown,
    /// 1 border, 2 out of image.
    pub sides: [u8; 4],
    /// `rows * cols` local corners, row-major, `None` where none.
    pub corners: Vec<Option<[f64; 2]>>,
}

impl GridRecord {
    /// The detector's form, for `rigcal_detect::label_with_hint`.
    pub fn to_detector(&self) -> rigcal_detect::UnlabelledGrid {
        let corners = self
            .corners
            .iter()
            .enumerate()
            .filter_map(|(k, p)| {
                let [x, y] = (*p)?;
                Some(rigcal_detect::Corner {
                    row: k / self.cols.max(1),
                    col: k % self.cols.max(1),
                    x,
                    y,
                    sigma_px: 0.0,
                    quality: 0.0,
                })
            })
            .collect();
        rigcal_detect::UnlabelledGrid {
            rows: self.rows,
            cols: self.cols,
            corners,
            dark_even: self.dark_even,
            sides: self.sides.map(rigcal_detect::GridSide::from_code),
            sharpness: None,
        }
    }
}

//! [`SessionAssembler`]: stores stamped [`Event`]s in any arrival order and
//! replays them sorted by stamp into views per camera ([`Assembled`]),
//! grouped into stations and waypoints with the localization, odometry and
//! lift height in force at each view.

use std::collections::BTreeMap;

use nalgebra::Vector2;
use rigcal_math::calibrate::ViewObservation;
use rigcal_math::extrinsics::{ExtrinsicView, Planar};

use crate::Event;

/// The views of one camera.
#[derive(Debug, Clone, Default)]
pub struct CameraViews {
    /// `[width, height]` of the camera's images (pixels).
    pub image_size: [u32; 2],
    /// Every view with a board, in stamp order (intrinsics and
    /// camera-to-camera use them all), with its frame sequence number.
    pub all: Vec<(u64, ViewObservation)>,
    /// The views taken with a waypoint, localization and lift height known
    /// (the camera-to-base methods use them).
    pub views: Vec<ExtrinsicView>,
    /// Frame sequence number of each of `views`.
    pub frame_seq: Vec<u64>,
}

/// Groups stamped messages into views. See the crate docs.
///
/// Messages may arrive in any order (a detector adds latency to corners
/// that poses do not have): [`SessionAssembler::push`] only stores them, and
/// [`SessionAssembler::assemble`] replays them sorted by stamp (ties: what a
/// view depends on first, then arrival order). A view belongs to the last
/// waypoint command, localization pose and lift height stamped at or before
/// it.
#[derive(Debug, Clone, Default)]
pub struct SessionAssembler {
    events: Vec<(u64, Event)>,
    /// Why messages could not be used (for the result's notes).
    pub notes: Vec<String>,
}

/// What [`SessionAssembler::assemble`] made of the messages.
#[derive(Debug, Clone, Default)]
pub struct Assembled {
    /// Views per camera id.
    pub cameras: BTreeMap<String, CameraViews>,
    /// The notes pushed directly and those of [`Event::Note`], in stamp order.
    pub notes: Vec<String>,
    /// Per camera: views without a waypoint, localization or lift height
    /// before them (fine at a desk; a gap in a robot session).
    pub without_context: BTreeMap<String, usize>,
}

impl SessionAssembler {
    /// An empty assembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores one event with its stamp (ns); ordering happens at assembly.
    pub fn push(&mut self, stamp_ns: u64, event: Event) {
        self.events.push((stamp_ns, event));
    }

    /// True when no event was pushed.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    /// Replays the events in stamp order into views per camera.
    pub fn assemble(&self) -> Assembled {
        let mut order: Vec<usize> = (0..self.events.len()).collect();
        order.sort_by_key(|&i| (self.events[i].0, self.events[i].1.rank(), i));
        let mut depth: BTreeMap<(&str, u64), &Vec<Option<f64>>> = BTreeMap::new();
        for (_, e) in &self.events {
            if let Event::CornerDepth {
                camera,
                frame_seq,
                depth_m,
            } = e
            {
                depth.insert((camera.as_str(), *frame_seq), depth_m);
            }
        }
        let mut out = Assembled {
            cameras: BTreeMap::new(),
            notes: self.notes.clone(),
            without_context: BTreeMap::new(),
        };
        let mut station: Option<usize> = None;
        let mut waypoint = 0usize;
        let mut localization: Option<Planar> = None;
        let mut odometry: Option<Planar> = None;
        let mut height_m: Option<f64> = None;

        for i in order {
            match &self.events[i].1 {
                Event::GoToWaypoint { waypoint: w } => {
                    station = Some(station.map_or(0, |s| s + 1));
                    waypoint = *w as usize;
                    localization = None;
                    odometry = None;
                }
                Event::Localization { x, y, yaw } => localization = Some(Planar::new(*x, *y, *yaw)),
                Event::Odometry { x, y, yaw } => odometry = Some(Planar::new(*x, *y, *yaw)),
                Event::Lift { height_m: h } => height_m = Some(*h),
                Event::Corners {
                    camera,
                    frame_seq,
                    image_size,
                    corners,
                } => {
                    let corners: Vec<Option<Vector2<f64>>> = corners
                        .iter()
                        .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
                        .collect();
                    let name = format!("{camera}-{frame_seq:04}");
                    let entry = out.cameras.entry(camera.clone()).or_default();
                    entry.image_size = *image_size;
                    entry.all.push((
                        *frame_seq,
                        ViewObservation {
                            name: name.clone(),
                            corners: corners.clone(),
                        },
                    ));
                    let (Some(station), Some(loc), Some(h)) = (station, localization, height_m)
                    else {
                        *out.without_context.entry(camera.clone()).or_default() += 1;
                        continue;
                    };
                    entry.views.push(ExtrinsicView {
                        name,
                        station,
                        waypoint,
                        map_from_base: loc,
                        odom_from_base: odometry,
                        lift_height_m: h,
                        corners,
                        corner_depth_m: depth
                            .get(&(camera.as_str(), *frame_seq))
                            .map(|d| d.to_vec()),
                    });
                    entry.frame_seq.push(*frame_seq);
                }
                Event::CornerDepth { .. } => {}
                Event::Note { text } => out.notes.push(text.clone()),
            }
        }
        out
    }
}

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
    /// Partial boards the detector could not label alone, in stamp order,
    /// for the solve to label from the pose prior.
    pub unlabelled: Vec<UnlabelledView>,
}

/// An unlabelled grid of one frame with the robot context in force at its
/// stamp.
#[derive(Debug, Clone)]
pub struct UnlabelledView {
    /// The frame's sequence number.
    pub frame_seq: u64,
    /// The view's name, as a labelled view of the frame would have it.
    pub name: String,
    /// The grid.
    pub grid: crate::GridRecord,
    /// Station, waypoint, poses and lift height (its `corners` are empty);
    /// `None` without them.
    pub context: Option<ExtrinsicView>,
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
        // Corners since the last capture request wait for its verdict: a
        // rejection drops them, the next command keeps them.
        let mut window = CaptureWindow::<Taken>::default();
        let mut station: Option<usize> = None;
        let mut waypoint = 0usize;
        let mut localization: Option<Planar> = None;
        let mut odometry: Option<Planar> = None;
        let mut height_m: Option<f64> = None;

        for i in order {
            match &self.events[i].1 {
                Event::Capture => {
                    for t in window.capture() {
                        t.commit(&mut out);
                    }
                }
                Event::CaptureRejected => window.reject(),
                Event::GoToWaypoint { waypoint: w } => {
                    for t in window.keep() {
                        t.commit(&mut out);
                    }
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
                    ..
                }
                | Event::UnlabelledGrid {
                    camera,
                    frame_seq,
                    image_size,
                    ..
                } => {
                    // Labelled corners, with their depth; an unlabelled
                    // grid (labelled before the solve, from a hint) has
                    // neither yet.
                    let (corners, corner_depth_m, grid) = match &self.events[i].1 {
                        Event::Corners { corners, .. } => (
                            corners
                                .iter()
                                .map(|c| c.map(|[x, y]| Vector2::new(x, y)))
                                .collect(),
                            depth
                                .get(&(camera.as_str(), *frame_seq))
                                .map(|d| d.to_vec()),
                            None,
                        ),
                        Event::UnlabelledGrid { grid, .. } => {
                            (Vec::new(), None, Some(grid.clone()))
                        }
                        _ => unreachable!("matched above"),
                    };
                    let name = format!("{camera}-{frame_seq:04}");
                    let view = match (station, localization, height_m) {
                        (Some(station), Some(loc), Some(h)) => Some(ExtrinsicView {
                            name: name.clone(),
                            station,
                            waypoint,
                            map_from_base: loc,
                            odom_from_base: odometry,
                            lift_height_m: h,
                            corners: corners.clone(),
                            corner_depth_m,
                        }),
                        _ => None,
                    };
                    let taken = Taken {
                        camera: camera.clone(),
                        frame_seq: *frame_seq,
                        image_size: *image_size,
                        observation: ViewObservation { name, corners },
                        view,
                        grid,
                    };
                    if let Some(t) = window.offer(taken) {
                        t.commit(&mut out);
                    }
                }
                Event::CornerDepth { .. } => {}
                Event::Note { text } => out.notes.push(text.clone()),
            }
        }
        for t in window.keep() {
            t.commit(&mut out);
        }
        if window.rejected() > 0 {
            out.notes.push(format!(
                "{} capture(s) rejected by the sequencer; their frames are not used",
                window.rejected()
            ));
        }
        out
    }
}

/// The sequencer's verdict on a capture, applied to what was seen during
/// it: corners after a `Capture` request wait until the next command; a
/// `CaptureRejected` drops them, anything else keeps them. One rule for the
/// session's assembly and the solver's live guidance, so both count the
/// same views.
#[derive(Debug, Clone)]
pub struct CaptureWindow<T> {
    pending: Option<Vec<T>>,
    rejected: usize,
}

impl<T> Default for CaptureWindow<T> {
    fn default() -> Self {
        Self {
            pending: None,
            rejected: 0,
        }
    }
}

impl<T> CaptureWindow<T> {
    /// A capture request: returns what the previous one kept; later items
    /// wait for this one's verdict.
    pub fn capture(&mut self) -> Vec<T> {
        self.pending.replace(Vec::new()).unwrap_or_default()
    }

    /// The last capture was rejected: what it saw is dropped.
    pub fn reject(&mut self) {
        if self.pending.take().is_some() {
            self.rejected += 1;
        }
    }

    /// Any other command (a new goal): what the capture saw is kept.
    pub fn keep(&mut self) -> Vec<T> {
        self.pending.take().unwrap_or_default()
    }

    /// An item: held while a capture waits for its verdict, else returned
    /// to be used now.
    pub fn offer(&mut self, item: T) -> Option<T> {
        match &mut self.pending {
            Some(p) => {
                p.push(item);
                None
            }
            None => Some(item),
        }
    }

    /// Captures rejected so far (with something in them).
    pub fn rejected(&self) -> usize {
        self.rejected
    }
}

/// One camera's corners of a frame, with the robot context in force at its
/// stamp, waiting for the verdict on its capture.
struct Taken {
    camera: String,
    frame_seq: u64,
    image_size: [u32; 2],
    observation: ViewObservation,
    view: Option<ExtrinsicView>,
    /// Set for an unlabelled grid (then `observation` has no corners).
    grid: Option<crate::GridRecord>,
}

impl Taken {
    fn commit(self, out: &mut Assembled) {
        let entry = out.cameras.entry(self.camera.clone()).or_default();
        entry.image_size = self.image_size;
        if let Some(grid) = self.grid {
            entry.unlabelled.push(UnlabelledView {
                frame_seq: self.frame_seq,
                name: self.observation.name,
                grid,
                context: self.view,
            });
            return;
        }
        entry.all.push((self.frame_seq, self.observation));
        match self.view {
            Some(v) => {
                entry.views.push(v);
                entry.frame_seq.push(self.frame_seq);
            }
            None => *out.without_context.entry(self.camera).or_default() += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corners(frame_seq: u64) -> Event {
        Event::Corners {
            camera: "rgb".into(),
            frame_seq,
            image_size: [640, 480],
            corners: vec![Some([1.0, 2.0]); 4],
        }
    }

    fn robot_context(a: &mut SessionAssembler) {
        a.push(1, Event::GoToWaypoint { waypoint: 0 });
        a.push(2, Event::localization(Planar::new(1.0, 0.0, 0.0)));
        a.push(3, Event::Lift { height_m: 0.1 });
    }

    #[test]
    fn a_rejected_capture_drops_its_frames_and_says_so() {
        let mut a = SessionAssembler::new();
        robot_context(&mut a);
        a.push(10, Event::Capture);
        a.push(11, corners(1));
        a.push(12, Event::CaptureRejected);
        a.push(20, Event::Capture);
        a.push(21, corners(2));
        // Arrival order does not matter: the verdict of capture 3 comes
        // before its (late) corners arrive, the stamps order them.
        a.push(32, Event::CaptureRejected);
        a.push(31, corners(3));
        a.push(30, Event::Capture);
        let out = a.assemble();
        let rgb = &out.cameras["rgb"];
        assert_eq!(rgb.frame_seq, vec![2]);
        assert_eq!(rgb.all.len(), 1);
        assert!(out
            .notes
            .iter()
            .any(|n| n.contains("2 capture(s) rejected")));
    }

    #[test]
    fn frames_without_a_verdict_are_kept() {
        let mut a = SessionAssembler::new();
        robot_context(&mut a);
        a.push(10, Event::Capture);
        a.push(11, corners(1));
        a.push(20, Event::GoToWaypoint { waypoint: 1 });
        a.push(30, Event::Capture);
        a.push(31, corners(2));
        let out = a.assemble();
        assert_eq!(out.cameras["rgb"].all.len(), 2);
        // The second view has no localization at its new station.
        assert_eq!(out.cameras["rgb"].views.len(), 1);
        assert_eq!(out.without_context["rgb"], 1);
        assert!(out.notes.is_empty());
    }
}

//! [`Plan`]: the procedure's views in order (runs x waypoints x headings x
//! lift heights), with the in-place turns chosen so the board stays in view.
//!
//! Contract: [`Plan::new`] expands the sequencer's params into the list of
//! [`PlannedView`]s it will visit. Every heading at a waypoint is its own
//! *station* (one go-to-waypoint goal); its lift heights alternate
//! low-to-high and high-to-low so the lift never travels back empty. The
//! goal's `waypoint` number is `run * waypoints + index`, so the solver
//! links the stations of one visit by relative odometry and no others.
//!
//! Key design decision: with `turns_deg = "auto"` the turns come from
//! geometry, not from a table: for each waypoint the largest yaw offset on
//! each side (up to `max_turn_deg`) at which the whole board plus a
//! one-square quiet zone projects inside the image, less `margin_px`, at
//! every lift height, through the plan's pinhole camera and nominal mount.
//! Turned views see the board obliquely, which is what pins the focal
//! length down; turns the board cannot survive are never planned. With
//! `turn_min_corners` the limit is that many inner corners in view instead
//! of the whole board (partial views, for a solve that labels them from the
//! pose prior).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rigcal_pipeline::{PlanCamera, SequencerParams, TurnsConfig};
use rigcal_session::{pose_isometry, Scene};
use serde::{Deserialize, Serialize};

/// One view the procedure will try to take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedView {
    /// Run, from 0.
    pub run: u32,
    /// Index of the waypoint in the params' list.
    pub waypoint: usize,
    /// The goal's `waypoint` number: `run * waypoints + waypoint`.
    pub goal_number: u32,
    /// Station (one goal) this view belongs to, from 0.
    pub station: usize,
    /// Yaw offset of this station, degrees.
    pub turn_deg: f64,
    /// The goal: x, y (m), yaw (rad) in the map.
    pub goal: [f64; 3],
    /// Lift height, millimetres.
    pub height_mm: f64,
    /// Predicted tilt of the board against the optical axis, degrees
    /// (when the plan knows the camera).
    pub tilt_deg: Option<f64>,
}

impl PlannedView {
    /// A short name for reports: `run3/wp2/yaw+15/h200`.
    pub fn name(&self) -> String {
        format!(
            "run{}/wp{}/yaw{:+.0}/h{:.0}",
            self.run, self.waypoint, self.turn_deg, self.height_mm
        )
    }
}

/// Why params make no plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The params or the scene do not validate.
    #[error("{0}")]
    Invalid(String),
}

/// The procedure's views, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Every view, in visiting order.
    pub views: Vec<PlannedView>,
    /// The turns chosen at each waypoint (degrees, 0 first).
    pub turns_deg: Vec<Vec<f64>>,
    /// Number of runs.
    pub runs: u32,
}

/// The geometry the turn plan predicts with.
struct Geometry<'a> {
    scene: &'a Scene,
    camera: PlanCamera,
    base_from_camera: Isometry3<f64>,
}

fn planar(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

impl Geometry<'_> {
    fn camera_from_board(&self, goal: [f64; 3], height_m: f64) -> Isometry3<f64> {
        (planar(goal[0], goal[1], goal[2]) * self.base_from_camera).inverse()
            * self.scene.rig.map_from_board(height_m)
    }

    /// Whether the printed board (one square beyond the outer corners)
    /// projects inside the image less the margin, and a further one-square
    /// quiet zone inside the image.
    fn board_in_view(&self, goal: [f64; 3], height_m: f64) -> bool {
        let t = self.camera_from_board(goal, height_m);
        let b = &self.scene.board;
        let s = b.square_m();
        // The outlines, sampled along their edges (a pinhole keeps lines
        // straight, but sampling costs nothing and stays right if the plan
        // camera ever gets distortion).
        let inside = |pad: f64, m: f64| {
            let (x0, y0) = (-s - pad, -s - pad);
            let (x1, y1) = (b.cols() as f64 * s + pad, b.rows() as f64 * s + pad);
            (0..=8).all(|i| {
                let a = i as f64 / 8.0;
                [
                    (x0 + a * (x1 - x0), y0),
                    (x0 + a * (x1 - x0), y1),
                    (x0, y0 + a * (y1 - y0)),
                    (x1, y0 + a * (y1 - y0)),
                ]
                .iter()
                .all(|&(px, py)| self.in_image(&(t * Point3::new(px, py, 0.0)), m))
            })
        };
        inside(0.0, self.camera.margin_px) && inside(s, 0.0)
    }

    /// How many of the board's inner corners project inside the image less
    /// the margin.
    fn corners_in_view(&self, goal: [f64; 3], height_m: f64) -> usize {
        let t = self.camera_from_board(goal, height_m);
        self.scene
            .board
            .object_points()
            .iter()
            .filter(|c| self.in_image(&(t * **c), self.camera.margin_px))
            .count()
    }

    /// Whether a point in the camera frame projects through the plan's
    /// pinhole at least `margin` px inside the image.
    fn in_image(&self, p: &Point3<f64>, margin: f64) -> bool {
        let (w, h) = (
            self.camera.image_size[0] as f64,
            self.camera.image_size[1] as f64,
        );
        let f = self.camera.focal_px;
        let (u, v) = (f * p.x / p.z + w / 2.0, f * p.y / p.z + h / 2.0);
        p.z > 0.05 && u >= margin && v >= margin && u <= w - 1.0 - margin && v <= h - 1.0 - margin
    }

    fn tilt_deg(&self, goal: [f64; 3], height_m: f64) -> f64 {
        let t = self.camera_from_board(goal, height_m);
        let n = t.rotation * Vector3::z();
        n.z.abs().clamp(0.0, 1.0).acos().to_degrees()
    }
}

impl Plan {
    /// Expands the params against the scene (see the module docs).
    pub fn new(p: &SequencerParams, scene: &Scene) -> Result<Self, PlanError> {
        p.validate().map_err(|e| {
            PlanError::Invalid(
                e.into_iter()
                    .map(|(k, m)| format!("{k}: {m}"))
                    .collect::<Vec<_>>()
                    .join("; "),
            )
        })?;
        let geometry = match (p.plan_camera, &p.plan_mount) {
            (Some(camera), Some(mount)) => Some(Geometry {
                scene,
                camera,
                base_from_camera: pose_isometry(mount),
            }),
            _ => None,
        };
        let board_centre = {
            let b = &scene.board;
            let c = Point3::new(
                (b.cols() as f64 - 1.0) * b.square_m() / 2.0,
                (b.rows() as f64 - 1.0) * b.square_m() / 2.0,
                0.0,
            );
            scene.rig.map_from_board(0.0) * c
        };
        let heights_m: Vec<f64> = p.heights_mm.iter().map(|h| h * 1e-3).collect();
        let mut turns_deg = Vec::new();
        let mut goals = Vec::new();
        for w in &p.waypoints {
            let yaw = match w.yaw_deg {
                Some(d) => d.to_radians(),
                None => (board_centre.y - w.y).atan2(board_centre.x - w.x),
            };
            let goal = [w.x, w.y, yaw];
            let turns: Vec<f64> = match &p.turns_deg {
                TurnsConfig::Degrees(d) => std::iter::once(0.0)
                    .chain(d.iter().copied().filter(|t| *t != 0.0))
                    .collect(),
                TurnsConfig::Named(n) if n == "none" => vec![0.0],
                TurnsConfig::Named(_) => {
                    let g = geometry.as_ref().expect("validated: auto has a geometry");
                    let widest = |sign: f64| {
                        let mut best = 0.0;
                        let mut t = 1.0;
                        while t <= p.max_turn_deg + 1e-9 {
                            let turned = [goal[0], goal[1], goal[2] + sign * t.to_radians()];
                            let seen = |h: f64| match p.turn_min_corners {
                                Some(n) => g.corners_in_view(turned, h) >= n as usize,
                                None => g.board_in_view(turned, h),
                            };
                            if !heights_m.iter().all(|&h| seen(h)) {
                                break;
                            }
                            best = t;
                            t += 1.0;
                        }
                        best
                    };
                    let mut v = vec![0.0];
                    for sign in [-1.0, 1.0] {
                        let t = widest(sign);
                        if t >= p.min_turn_deg {
                            v.push(sign * t);
                        }
                    }
                    v
                }
            };
            turns_deg.push(turns);
            goals.push(goal);
        }
        let mut views = Vec::new();
        let mut station = 0usize;
        let mut upward = true;
        for run in 0..p.runs {
            for (wi, goal) in goals.iter().enumerate() {
                for &turn in &turns_deg[wi] {
                    let g = [goal[0], goal[1], goal[2] + turn.to_radians()];
                    let mut heights: Vec<f64> = p.heights_mm.clone();
                    if !upward {
                        heights.reverse();
                    }
                    upward = !upward;
                    for h in heights {
                        views.push(PlannedView {
                            run,
                            waypoint: wi,
                            goal_number: run * p.waypoints.len() as u32 + wi as u32,
                            station,
                            turn_deg: turn,
                            goal: g,
                            height_mm: h,
                            tilt_deg: geometry.as_ref().map(|geo| geo.tilt_deg(g, h * 1e-3)),
                        });
                    }
                    station += 1;
                }
            }
        }
        Ok(Self {
            views,
            turns_deg,
            runs: p.runs,
        })
    }

    /// Predicted tilt span (max - min, degrees) of `views`, when known.
    pub fn tilt_span_deg<'a>(views: impl Iterator<Item = &'a PlannedView>) -> Option<f64> {
        let t: Vec<f64> = views.filter_map(|v| v.tilt_deg).collect();
        let lo = t.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (!t.is_empty()).then_some(hi - lo)
    }
}

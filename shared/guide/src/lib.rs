//! Coverage guidance while a camera is being calibrated: what has been
//! seen, how well the camera is known, and where to put the board next.
//!
//! A [`Guide`] takes one camera's detections as they come and, on
//! [`Guide::status`], says:
//! - **X, Y, size and skew bars**, as ROS `camera_calibration` shows them:
//!   per view the board's horizontal and vertical position, its apparent
//!   size and its skew (ROS's definitions, [`ViewMetrics`]); a bar is the
//!   spread seen so far over ROS's required range (0.7, 0.7, 0.4, 0.5);
//! - a coarse **heat-map** of the sensor ([`Coverage`]): which cells the
//!   corners have landed in;
//! - the current **standard deviations** of the intrinsics, from a
//!   calibration of the views so far (rigcal's own solver, so the figures
//!   are those the result will carry);
//! - **good enough**: once at least `min_views` views are in, the board
//!   has reached each of the image's four corner regions (3x3 split), and
//!   the projection uncertainty (1 sigma, worst direction, from the
//!   intrinsics covariance with the camera's orientation re-fit, as mrcal
//!   does) is at most `good_enough_px` over 90% of a 17x17 grid of the
//!   image, corners included (the very corners are extrapolated and always
//!   the worst; their figure is shown beside);
//! - **what to show next**: the biggest gap, in words: an image region the
//!   board has never reached (the image's corners first), a size or skew
//!   range not yet covered, or else the place where the uncertainty is
//!   largest.
//!
//! It is pure: no I/O, no clock. `rigcal guide` feeds it from images or a
//! recording; the pipeline's solver feeds it live.

mod coverage;

use nalgebra::Vector2;
use rigcal_math::calibrate::{calibrate, CalibrationOptions, CalibrationWarning, ViewObservation};
use rigcal_math::{Board, CameraModel};
use serde::Serialize;

pub use coverage::Coverage;

/// ROS camera_calibration's `param_ranges`: the spread of X, Y, size and
/// skew over the views at which a bar is full.
pub const REQUIRED_RANGES: [f64; 4] = [0.7, 0.7, 0.4, 0.5];

/// The bars' names, in [`ViewMetrics`] order.
pub const BAR_NAMES: [&str; 4] = ["X", "Y", "size", "skew"];

/// One view's place in ROS camera_calibration's four coverage measures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ViewMetrics {
    /// Horizontal position of the board, 0 (touching the left edge) to 1
    /// (touching the right): `(mean x - border / 2) / (width - border)`,
    /// `border` the square root of the board's outline area.
    pub x: f64,
    /// Vertical position, 0 (top) to 1 (bottom), likewise.
    pub y: f64,
    /// Apparent size: `sqrt(outline area / image area)`.
    pub size: f64,
    /// Skew: `min(1, 2 |pi/2 - angle|)`, the angle at the board's top-right
    /// outer corner between its top and right edges; 0 for a board seen
    /// square on.
    pub skew: f64,
}

impl ViewMetrics {
    /// The measures of a view of a `cols x rows` board (`corners` row-major,
    /// `None` where not seen) in an image of `image_size`. `None` when one
    /// of the board's four outer corners was not seen (ROS measures whole
    /// boards only) or a value is not finite.
    pub fn of(
        corners: &[Option<Vector2<f64>>],
        cols: usize,
        rows: usize,
        image_size: [u32; 2],
    ) -> Option<Self> {
        if cols < 2 || rows < 2 || corners.len() != cols * rows {
            return None;
        }
        let up_left = corners[0]?;
        let up_right = corners[cols - 1]?;
        let down_right = corners[cols * rows - 1]?;
        let down_left = corners[cols * (rows - 1)]?;
        // ROS's _calculate_area: the quadrilateral through its diagonals.
        let a = up_right - up_left;
        let b = down_right - up_right;
        let c = down_left - down_right;
        let p = b + c;
        let q = a + b;
        let area = (p.x * q.y - p.y * q.x).abs() / 2.0;
        // ROS's _calculate_skew: the angle at up_right between its edges.
        let (e1, e2) = (up_left - up_right, down_right - up_right);
        let angle = (e1.dot(&e2) / (e1.norm() * e2.norm()))
            .clamp(-1.0, 1.0)
            .acos();
        let skew = (2.0 * (std::f64::consts::FRAC_PI_2 - angle).abs()).min(1.0);
        let (w, h) = (image_size[0] as f64, image_size[1] as f64);
        let seen: Vec<&Vector2<f64>> = corners.iter().flatten().collect();
        let n = seen.len() as f64;
        let mean_x = seen.iter().map(|c| c.x).sum::<f64>() / n;
        let mean_y = seen.iter().map(|c| c.y).sum::<f64>() / n;
        let border = area.sqrt();
        let m = Self {
            x: ((mean_x - border / 2.0) / (w - border)).clamp(0.0, 1.0),
            y: ((mean_y - border / 2.0) / (h - border)).clamp(0.0, 1.0),
            size: (area / (w * h)).sqrt(),
            skew,
        };
        [m.x, m.y, m.size, m.skew]
            .iter()
            .all(|v| v.is_finite())
            .then_some(m)
    }

    fn values(&self) -> [f64; 4] {
        [self.x, self.y, self.size, self.skew]
    }
}

/// ROS camera_calibration's sample selection for a live camera: a view is
/// taken only when its [`ViewMetrics`] differ from every view taken so far
/// by more than `min_distance` (ROS's `param_distance`: the sum of the
/// absolute differences of X, Y, size and skew; ROS uses 0.2). At 30 fps a
/// board held still would otherwise give hundreds of copies of one view,
/// whose errors are not independent, and the covariance would count each.
/// A view without its whole outline is measured by its seen corners: their
/// mean position and bounding box, skew 0.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSelector {
    min_distance: f64,
    taken: Vec<[f64; 4]>,
}

impl ViewSelector {
    /// A selector taking views more than `min_distance` apart (0: every view).
    pub fn new(min_distance: f64) -> Self {
        Self {
            min_distance,
            taken: Vec::new(),
        }
    }

    /// Whether the view (`corners` row-major over a `cols x rows` board) is
    /// new enough; if it is, it is taken and later views are measured
    /// against it too.
    pub fn offer(
        &mut self,
        corners: &[Option<Vector2<f64>>],
        cols: usize,
        rows: usize,
        image_size: [u32; 2],
    ) -> bool {
        let Some(v) = ViewMetrics::of(corners, cols, rows, image_size)
            .map(|m| m.values())
            .or_else(|| seen_metrics(corners, image_size))
        else {
            return false;
        };
        let new = !(self.min_distance > 0.0)
            || self.taken.iter().all(|t| {
                t.iter().zip(&v).map(|(a, b)| (a - b).abs()).sum::<f64>() > self.min_distance
            });
        if new {
            self.taken.push(v);
        }
        new
    }
}

/// X, Y, size (skew 0) of a partial view from its seen corners.
fn seen_metrics(corners: &[Option<Vector2<f64>>], image_size: [u32; 2]) -> Option<[f64; 4]> {
    let seen: Vec<&Vector2<f64>> = corners.iter().flatten().collect();
    if seen.is_empty() {
        return None;
    }
    let (w, h) = (image_size[0].max(1) as f64, image_size[1].max(1) as f64);
    let n = seen.len() as f64;
    let (mx, my) = (
        seen.iter().map(|c| c.x).sum::<f64>() / n,
        seen.iter().map(|c| c.y).sum::<f64>() / n,
    );
    let (x0, x1) = seen
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| {
            (a.min(c.x), b.max(c.x))
        });
    let (y0, y1) = seen
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| {
            (a.min(c.y), b.max(c.y))
        });
    let v = [
        mx / w,
        my / h,
        ((x1 - x0) * (y1 - y0) / (w * h)).sqrt(),
        0.0,
    ];
    v.iter().all(|x| x.is_finite()).then_some(v)
}

/// One coverage bar: the range of a measure seen so far.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bar {
    /// `X`, `Y`, `size` or `skew`.
    pub name: &'static str,
    /// Smallest value over the measured views.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// `min(1, (max - min) / required range)`, as ROS computes it.
    pub progress: f64,
}

/// Options of a [`Guide`].
#[derive(Debug, Clone, PartialEq)]
pub struct GuideOptions {
    /// The model the running calibration fits.
    pub model: CameraModel,
    /// "Good enough" once the projection uncertainty is at most this over
    /// 90% of the image, pixels.
    pub good_enough_px: f64,
    /// ... and at least this many views are in.
    pub min_views: usize,
    /// A view needs at least this many corners to count.
    pub min_corners: usize,
    /// Heat-map grid, columns x rows.
    pub grid: (usize, usize),
}

impl Default for GuideOptions {
    fn default() -> Self {
        Self {
            model: CameraModel::Brown5,
            good_enough_px: 0.3,
            min_views: 10,
            min_corners: 6,
            grid: (8, 6),
        }
    }
}

/// Where the running calibration is least certain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Uncertainty {
    /// Largest projection uncertainty over the 17x17 grid, pixels.
    pub max_px: f64,
    /// Mean over the grid, pixels.
    pub mean_px: f64,
    /// 90th percentile over the grid: 90% of the image is at most this
    /// uncertain, pixels.
    pub p90_px: f64,
    /// The pixel where it is largest.
    pub worst_pixel: [f64; 2],
}

/// What [`Guide::status`] says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuideStatus {
    /// Views taken in (with at least `min_corners` corners).
    pub views: usize,
    /// Views with the whole board outline (those the bars measure).
    pub measured_views: usize,
    /// X, Y, size, skew.
    pub bars: Vec<Bar>,
    /// Corner counts over the sensor.
    pub coverage: Coverage,
    /// The image's nine regions (3x3, row-major from the top-left) and how
    /// many corners landed in each.
    pub regions: [u32; 9],
    /// The running calibration's intrinsics by parameter name (`fx`, `cy`,
    /// `k1`, ...); empty before it could be solved.
    pub intrinsics: Vec<(String, f64)>,
    /// Their standard deviations, by the same names; empty before it could
    /// be solved.
    pub std_dev: Vec<(String, f64)>,
    /// The running calibration's projection uncertainty; `None` before it
    /// could be solved.
    pub uncertainty: Option<Uncertainty>,
    /// Why the running calibration failed, when it did.
    pub calibration_error: Option<String>,
    /// At least `min_views` views, every corner region of the image
    /// reached, and the uncertainty at most `good_enough_px` over 90% of the
    /// image.
    pub good_enough: bool,
    /// Where the gaps are, biggest first, as sentences.
    pub gaps: Vec<String>,
    /// The one thing to do next, as a sentence.
    pub next: String,
}

impl GuideStatus {
    /// `good enough`, or `next: <what to do>`: the part of the guidance
    /// that is worth saying again only when it changes.
    pub fn headline(&self) -> String {
        if self.good_enough {
            "good enough".to_string()
        } else {
            format!("next: {}", self.next)
        }
    }

    /// The one line a terminal shows for camera `camera`: views, the
    /// projection uncertainty once there is one, and the headline.
    pub fn line(&self, camera: &str) -> String {
        let unc = self.uncertainty.as_ref().map_or(String::new(), |u| {
            format!(
                ", projection uncertainty {:.2} px over 90% of the image",
                u.p90_px
            )
        });
        format!(
            "camera `{camera}`: {} views{unc}; {}",
            self.views,
            self.headline()
        )
    }
}

/// Says each camera's guidance once per change of its headline, so a
/// terminal shows a new line only when the advice is new.
#[derive(Debug, Clone, Default)]
pub struct Announcer {
    said: std::collections::BTreeMap<String, String>,
}

impl Announcer {
    /// [`GuideStatus::line`] of `camera` when its headline differs from
    /// the one said last for it (and remembers it), else `None`.
    pub fn announce(&mut self, camera: &str, status: &GuideStatus) -> Option<String> {
        let headline = status.headline();
        if self.said.get(camera) == Some(&headline) {
            return None;
        }
        self.said.insert(camera.to_string(), headline);
        Some(status.line(camera))
    }
}

/// One camera's guidance state.
#[derive(Debug, Clone)]
pub struct Guide {
    board: Board,
    image_size: [u32; 2],
    options: GuideOptions,
    views: Vec<ViewObservation>,
    metrics: Vec<ViewMetrics>,
    coverage: Coverage,
    regions: [u32; 9],
    solved: Option<(usize, Solved)>,
}

#[derive(Debug, Clone)]
struct Solved {
    intrinsics: Vec<(String, f64)>,
    std_dev: Vec<(String, f64)>,
    uncertainty: Option<Uncertainty>,
    error: Option<String>,
    /// The running calibration's warnings that say its geometry cannot pin
    /// the intrinsics (nearly parallel views, an ill-conditioned focal
    /// length, a singular covariance), as sentences. Any of them vetoes
    /// "good enough", whatever the uncertainty figure says: the figure is
    /// only as good as the model of the data behind it.
    degenerate: Vec<String>,
}

/// Up to this many views, [`Guide::worth_solving`] says yes after every
/// new view.
pub const SOLVE_EVERY_VIEW_UP_TO: usize = 20;

/// Region names of the 3x3 split, row-major.
const REGION_NAMES: [&str; 9] = [
    "top-left corner",
    "top edge",
    "top-right corner",
    "left edge",
    "centre",
    "right edge",
    "bottom-left corner",
    "bottom edge",
    "bottom-right corner",
];
const CORNER_REGIONS: [usize; 4] = [0, 2, 6, 8];

fn region_of(p: &Vector2<f64>, image_size: [u32; 2]) -> usize {
    let c = ((p.x / image_size[0].max(1) as f64 * 3.0).floor() as isize).clamp(0, 2) as usize;
    let r = ((p.y / image_size[1].max(1) as f64 * 3.0).floor() as isize).clamp(0, 2) as usize;
    r * 3 + c
}

impl Guide {
    /// A guide for one camera of `image_size` looking at `board`.
    pub fn new(board: Board, image_size: [u32; 2], options: GuideOptions) -> Self {
        let (gc, gr) = options.grid;
        Self {
            board,
            image_size,
            coverage: Coverage::new(gc.max(1), gr.max(1)),
            options,
            views: Vec::new(),
            metrics: Vec::new(),
            regions: [0; 9],
            solved: None,
        }
    }

    /// The image size the guide was made for.
    pub fn image_size(&self) -> [u32; 2] {
        self.image_size
    }

    /// Takes in one detection (`corners` row-major over the board, `None`
    /// where not seen). Returns whether it counts: it needs
    /// `min_corners` corners, every one finite, and as many entries as the
    /// board has corners.
    pub fn add(&mut self, name: &str, corners: Vec<Option<Vector2<f64>>>) -> bool {
        if corners.len() != self.board.corner_count() {
            return false;
        }
        let seen: Vec<Vector2<f64>> = corners.iter().flatten().copied().collect();
        if seen.len() < self.options.min_corners.max(4)
            || !seen.iter().all(|c| c.x.is_finite() && c.y.is_finite())
        {
            return false;
        }
        let flat: Vec<Option<[f64; 2]>> = corners.iter().map(|c| c.map(|c| [c.x, c.y])).collect();
        self.coverage.pending(&flat, self.image_size);
        self.coverage.commit();
        for c in &seen {
            self.regions[region_of(c, self.image_size)] += 1;
        }
        if let Some(m) = ViewMetrics::of(
            &corners,
            self.board.cols(),
            self.board.rows(),
            self.image_size,
        ) {
            self.metrics.push(m);
        }
        self.views.push(ViewObservation {
            name: name.to_string(),
            corners,
        });
        true
    }

    /// Views taken in so far.
    pub fn views(&self) -> usize {
        self.views.len()
    }

    /// Whether enough views came in since the last running calibration
    /// for [`Guide::status`] to be worth its cost when views stream in:
    /// every view up to [`SOLVE_EVERY_VIEW_UP_TO`], then once the views
    /// grew by a tenth. Feeding n views and asking whenever this says so
    /// costs O(log n) calibrations past the first ones, not n.
    pub fn worth_solving(&self) -> bool {
        let n = self.views.len();
        match &self.solved {
            None => true,
            Some((at, _)) => n > *at && (n <= SOLVE_EVERY_VIEW_UP_TO || n * 10 >= *at * 11),
        }
    }

    /// The guidance now. Re-calibrates when views came in since the last
    /// call (a few milliseconds for tens of views), so call it at the rate
    /// a display needs, not per frame.
    pub fn status(&mut self) -> GuideStatus {
        if self.solved.as_ref().map(|(n, _)| *n) != Some(self.views.len()) {
            let s = self.solve();
            self.solved = Some((self.views.len(), s));
        }
        let solved = &self.solved.as_ref().expect("solved above").1;
        let bars: Vec<Bar> = (0..4)
            .map(|i| {
                let vals = self.metrics.iter().map(|m| m.values()[i]);
                let (min, max) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
                let progress = if self.metrics.is_empty() {
                    0.0
                } else {
                    ((max - min) / REQUIRED_RANGES[i]).min(1.0)
                };
                Bar {
                    name: BAR_NAMES[i],
                    min: if self.metrics.is_empty() { 0.0 } else { min },
                    max: if self.metrics.is_empty() { 0.0 } else { max },
                    progress,
                }
            })
            .collect();
        let good_enough = self.views.len() >= self.options.min_views
            && CORNER_REGIONS.iter().all(|&r| self.regions[r] > 0)
            && solved.degenerate.is_empty()
            && solved
                .uncertainty
                .as_ref()
                .is_some_and(|u| u.p90_px <= self.options.good_enough_px);
        let (gaps, next) = self.gaps(&bars, solved, good_enough);
        GuideStatus {
            views: self.views.len(),
            measured_views: self.metrics.len(),
            bars,
            coverage: self.coverage.clone(),
            regions: self.regions,
            intrinsics: solved.intrinsics.clone(),
            std_dev: solved.std_dev.clone(),
            uncertainty: solved.uncertainty.clone(),
            calibration_error: solved.error.clone(),
            good_enough,
            gaps,
            next,
        }
    }

    fn solve(&self) -> Solved {
        if self.views.len() < 3 {
            return Solved {
                intrinsics: Vec::new(),
                std_dev: Vec::new(),
                uncertainty: None,
                error: Some(format!(
                    "{} view(s) so far; the running calibration needs 3",
                    self.views.len()
                )),
                degenerate: Vec::new(),
            };
        }
        let options = CalibrationOptions {
            model: self.options.model,
            ..CalibrationOptions::default()
        };
        match calibrate(&self.board, self.image_size, &self.views, &options) {
            Ok(cal) => {
                let names = cal.camera.model.param_names();
                let std_dev = names
                    .iter()
                    .zip(cal.std_devs())
                    .map(|(n, s)| (n.to_string(), s))
                    .collect();
                let grid = cal.aligned_projection_uncertainty_grid(17);
                let mut sorted: Vec<f64> = grid
                    .iter()
                    .map(|(_, u)| *u)
                    .filter(|u| u.is_finite())
                    .collect();
                sorted.sort_by(f64::total_cmp);
                let uncertainty = grid
                    .iter()
                    .filter(|(_, u)| u.is_finite())
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(p, u)| Uncertainty {
                        max_px: *u,
                        mean_px: sorted.iter().sum::<f64>() / sorted.len() as f64,
                        p90_px: sorted[(sorted.len() * 9 / 10).min(sorted.len() - 1)],
                        worst_pixel: [p.x, p.y],
                    });
                let degenerate = cal
                    .warnings
                    .iter()
                    .filter_map(|w| match w {
                        CalibrationWarning::NearlyParallelViews { max_angle_deg } => Some(format!(
                            "the views are nearly parallel (all board normals within {max_angle_deg:.1} degrees of each other), so the focal length cannot be told from the board's distance"
                        )),
                        CalibrationWarning::IllConditionedFocalLength { fx, std_dev } => Some(format!(
                            "the focal length is poorly determined (fx {fx:.1} px, sd {std_dev:.1} px)"
                        )),
                        CalibrationWarning::SingularCovariance => Some(
                            "some combination of the intrinsics is not determined by the views at all"
                                .to_string(),
                        ),
                        _ => None,
                    })
                    .collect();
                let intrinsics = names
                    .iter()
                    .zip(cal.camera.params())
                    .map(|(n, v)| (n.to_string(), v))
                    .collect();
                Solved {
                    intrinsics,
                    std_dev,
                    uncertainty,
                    error: None,
                    degenerate,
                }
            }
            Err(e) => Solved {
                intrinsics: Vec::new(),
                std_dev: Vec::new(),
                uncertainty: None,
                error: Some(e.to_string()),
                degenerate: Vec::new(),
            },
        }
    }

    /// The gaps, biggest first, and the one next step.
    fn gaps(&self, bars: &[Bar], solved: &Solved, good_enough: bool) -> (Vec<String>, String) {
        let mut gaps = Vec::new();
        let mut next = None;
        // The image's very corners: the heat-map's corner cells (a region
        // of the 3x3 split can hold corners without the board ever getting
        // near the corner itself).
        let (gc, gr) = (self.coverage.cols, self.coverage.rows);
        let corner_cells = [0, gc - 1, (gr - 1) * gc, gr * gc - 1];
        let never: Vec<&str> = CORNER_REGIONS
            .iter()
            .zip(corner_cells)
            .filter(|&(&r, cell)| self.regions[r] == 0 || self.coverage.counts[cell] == 0)
            .map(|(&r, _)| REGION_NAMES[r])
            .collect();
        if !self.views.is_empty() && !never.is_empty() {
            gaps.push(format!(
                "the board has never reached the image's {}",
                join_and(&never)
            ));
            next.get_or_insert(format!(
                "move the board into the {} of the image, as close to the corner as it can go while staying whole",
                never[0]
            ));
        }
        // Geometry that cannot pin the intrinsics: the views must change,
        // not multiply.
        if let Some(first) = solved.degenerate.first() {
            gaps.extend(solved.degenerate.iter().cloned());
            next.get_or_insert(if first.starts_with("the views are nearly parallel") {
                "tilt the board by 30 to 45 degrees, left or right and up or down, keeping it whole"
                    .to_string()
            } else {
                "show the board tilted and at other distances".to_string()
            });
        }
        // Regions with far fewer corners than the best-covered one.
        let most = *self.regions.iter().max().unwrap_or(&0);
        let weak: Vec<usize> = (0..9)
            .filter(|&r| self.regions[r] > 0 && (self.regions[r] as f64) < 0.2 * most as f64)
            .collect();
        if !weak.is_empty() {
            let names: Vec<&str> = weak.iter().map(|&r| REGION_NAMES[r]).collect();
            gaps.push(format!("few corners so far near the {}", join_and(&names)));
            next.get_or_insert(format!("show the board near the {}", names[0]));
        }
        let size = &bars[2];
        if !self.metrics.is_empty() && size.progress < 1.0 {
            let (what, how) = if size.max < 0.45 {
                (
                    "larger",
                    "bring the board closer so it fills about half of the image",
                )
            } else {
                ("smaller", "move the board farther away")
            };
            gaps.push(format!(
                "the board's size in the image spans {:.2}..{:.2} of the image ({:.0}% of the range needed); it needs views where it is {what}",
                size.min,
                size.max,
                size.progress * 100.0
            ));
            next.get_or_insert(how.to_string());
        }
        let skew = &bars[3];
        if !self.metrics.is_empty() && skew.progress < 1.0 {
            gaps.push(format!(
                "the board is seen at skew up to {:.2} ({:.0}% of the range needed); tilted views are what pin the focal length",
                skew.max,
                skew.progress * 100.0
            ));
            next.get_or_insert(
                "tilt the board by 30 to 45 degrees, left or right and up or down, keeping it whole"
                    .to_string(),
            );
        }
        for i in 0..2 {
            let b = &bars[i];
            if !self.metrics.is_empty() && b.progress < 1.0 {
                let (lo, hi) = if i == 0 {
                    ("left", "right")
                } else {
                    ("top", "bottom")
                };
                let side = if b.min > 1.0 - b.max { lo } else { hi };
                gaps.push(format!(
                    "the board's {} position spans {:.2}..{:.2} ({:.0}% of the range needed)",
                    if i == 0 { "horizontal" } else { "vertical" },
                    b.min,
                    b.max,
                    b.progress * 100.0
                ));
                next.get_or_insert(format!("move the board to the {side} of the image"));
            }
        }
        if self.views.len() < self.options.min_views {
            gaps.push(format!(
                "{} of at least {} views",
                self.views.len(),
                self.options.min_views
            ));
        }
        if let Some(u) = &solved.uncertainty {
            if u.p90_px > self.options.good_enough_px {
                let r = region_of(
                    &Vector2::new(u.worst_pixel[0], u.worst_pixel[1]),
                    self.image_size,
                );
                gaps.push(format!(
                    "the projection uncertainty is {:.2} px (1 sigma) or less over 90% of the image and reaches {:.2} px at ({:.0}, {:.0}), the {}; good enough is {:.2} px over 90%",
                    u.p90_px, u.max_px, u.worst_pixel[0], u.worst_pixel[1], REGION_NAMES[r], self.options.good_enough_px
                ));
                next.get_or_insert(format!(
                    "show the board near the {}, where the calibration is least certain",
                    REGION_NAMES[r]
                ));
            }
        }
        let next = if good_enough {
            "good enough: the calibration is certain to the threshold over the image".to_string()
        } else {
            next.unwrap_or_else(|| {
                if self.views.is_empty() {
                    "show the board to the camera".to_string()
                } else {
                    "show the board in more places and poses".to_string()
                }
            })
        };
        (gaps, next)
    }
}

fn join_and(items: &[&str]) -> String {
    match items {
        [] => String::new(),
        [one] => one.to_string(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

impl GuideStatus {
    /// The status as a terminal block: bars, heat-map, standard
    /// deviations, the verdict and the next step.
    pub fn render(&self) -> String {
        let mut s = String::new();
        for b in &self.bars {
            let filled = (b.progress * 20.0).round() as usize;
            s.push_str(&format!(
                "{:<5}[{}{}] {:>3.0}%  ({:.2}..{:.2})\n",
                b.name,
                "#".repeat(filled),
                ".".repeat(20 - filled),
                b.progress * 100.0,
                b.min,
                b.max
            ));
        }
        s.push_str(&format!(
            "sensor coverage ({} views, {} whole):\n",
            self.views, self.measured_views
        ));
        let max = self
            .coverage
            .counts
            .iter()
            .copied()
            .max()
            .unwrap_or(0)
            .max(1);
        for row in self.coverage.counts.chunks(self.coverage.cols) {
            s.push_str("  |");
            for &c in row {
                // Four shades: empty, few, some, many (relative to the most).
                let shade = if c == 0 {
                    ' '
                } else {
                    match c * 3 / max {
                        0 => '.',
                        1 => 'o',
                        _ => '#',
                    }
                };
                s.push(shade);
                s.push(shade);
            }
            s.push_str("|\n");
        }
        if !self.std_dev.is_empty() {
            let parts: Vec<String> = self
                .std_dev
                .iter()
                .map(|(n, v)| {
                    if n.starts_with('f') || n.starts_with('c') {
                        format!("{n} {v:.2} px")
                    } else {
                        format!("{n} {v:.4}")
                    }
                })
                .collect();
            s.push_str(&format!("std dev: {}\n", parts.join(", ")));
        }
        if let Some(u) = &self.uncertainty {
            s.push_str(&format!(
                "projection uncertainty (1 sigma): {:.3} px over 90% of the image, mean {:.3} px, max {:.3} px\n",
                u.p90_px, u.mean_px, u.max_px
            ));
        } else if let Some(e) = &self.calibration_error {
            s.push_str(&format!("no running calibration yet: {e}\n"));
        }
        for g in &self.gaps {
            s.push_str(&format!("gap: {g}\n"));
        }
        if self.good_enough {
            s.push_str("good enough\n");
        } else {
            s.push_str(&format!("next: {}\n", self.next));
        }
        s
    }
}

#[cfg(test)]
mod tests;

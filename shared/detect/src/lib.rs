//! rigcal's chessboard corner detector: a plain grayscale buffer in,
//! labelled sub-pixel corners out. No files, no IPC, no OpenCV.
//!
//! # Contract
//!
//! [`detect_chessboard`] finds a board of `cols x rows` *inner* corners in a
//! [`GrayImage`] and returns a [`Detection`]: every corner it is sure of,
//! labelled `(row, col)` row-major from the board's top-left, refined to
//! sub-pixel (OpenCV pixel convention: the centre of the top-left pixel is
//! `(0, 0)`), with a per-corner quality; `found` (all corners), `partial`
//! (some, labelled without ambiguity) and a frame `sharpness`. A frame
//! without a board is an ordinary result (`found == false`, no corners, and
//! a [`NotFoundReason`]), never an error; only a malformed buffer is a
//! [`DetectError`]. Nothing panics on any input.
//!
//! **Precision first**: a missing corner is acceptable, a wrong one is not.
//! A corner is reported only when its cell in the grown grid was filled by a
//! unique, polarity- and direction-consistent X-corner, the square colours
//! around it alternate, no X-corner sits on the edges to its neighbours, its
//! refinement converged inside its window and it lies on smooth rows and
//! columns with its neighbours.
//!
//! # Labelling rule
//!
//! The column axis is the one with `cols` corners (on a square board, the
//! one closer to the image's x axis); the labelling is
//! right-handed in the image (x right, y down: `col` increases along `u`,
//! `row` along `v`, and `u x v > 0`, which is what a board seen from its
//! printed side gives with [`rigcal_math::Board::object_point`]). The
//! remaining 180-degree ambiguity is settled by the square colours when
//! `rows + cols` is odd (e.g. 9x6): the square diagonally outside corner
//! (0, 0) is dark, as in OpenCV's pattern and [`render`]; for boards with
//! `rows + cols` even it cannot be seen, and corner (0, 0) is the one towards
//! the image's top-left (the sum of the column and row axes points to +x+y),
//! which is stable for similar frames.
//!
//! # Partial boards from a pose prior
//!
//! A grid refused as [`NotFoundReason::Ambiguous`] is kept in
//! [`Detection::unlabelled`] (grid-local coordinates, the border evidence
//! of its sides and its square colours, after the same checks a labelled
//! grid passes). [`label_with_hint`] labels it from predicted corner
//! positions with an uncertainty ([`LabellingHint`]) when exactly one
//! labelling the image allows fits the prediction and every other is
//! clearly rejected, and refuses otherwise ([`HintRefusal`]);
//! [`detect_chessboard_with_hint`] is both in one call. Without a hint
//! nothing changes: the fields above are as they were.
//!
//! # Algorithm (the key design decision: scale-free X-corners, grown grid)
//!
//! 1. Work on a pyramid level: first one where the image is at most 512 px
//!    (four times cheaper, enough for most boards), then, if nothing was
//!    found, one at most 1024 px. Blur lightly and take the saddle response
//!    `Ixy^2 - Ixx Iyy`. An X-junction looks the same at every scale, so one
//!    scale serves squares of any size.
//! 2. Local maxima above an absolute and a relative threshold (at most
//!    1500, so time is bounded on clutter) are verified by a ring test that
//!    also measures both edge directions and the polarity (with a cheap
//!    eight-sample pre-test of contrast and point symmetry). Few survivors
//!    on a frame without a board: it is rejected here, in about a
//!    millisecond at 1280x720.
//! 3. A seed with four edge-aligned neighbours, all five with their centre
//!    level at the angular mean of their sectors (as at an X-junction; not
//!    on a thin line, whose two crossings of the ring pass the ring test),
//!    grows into
//!    a grid cell by cell from predicted positions; growth past the requested size means
//!    "board larger than requested". Partial grids are labelled from border
//!    evidence: a side whose next line would be inside the image (and was
//!    searched) is the board's border, and the opposite side must run off
//!    the image; anything else is ambiguous and reported as not found.
//! 4. Every grid cell is refined at full resolution with a window sized to
//!    the local square (on the thin rhombi of a steep view, to the height
//!    of the thinnest square around the corner) and the blur, and verified
//!    as an X-junction (all four half-edges present); only then is the
//!    grid labelled, so an L or T junction at the board's rim can never
//!    shift the labels.
//! 5. A labelled board with empty cells (corners whose squares were too
//!    small at the detection level for the ring test, typically the far
//!    side of a steep view) is completed at full resolution: each empty
//!    board cell with two independent predictions from its refined
//!    neighbours is refined and verified there like any other cell; the
//!    labels stay the grid's. Then rows and columns must be smooth.
//! 6. Corners whose window the squares cut shorter than the blur asks for
//!    (the thin rhombi of a steep view: few, noisy pixels) are relocated
//!    at the crossing of their row and column, each a low-order curve
//!    fitted robustly through all its corners, where both fits hold against
//!    the corners' noise (see `lines`); the labels are untouched.
//!
//! # Example
//!
//! ```
//! use rigcal_detect::{detect_chessboard, BoardSize, DetectorConfig, GrayImage};
//! use rigcal_detect::render::{RenderParams, render_fronto_parallel};
//!
//! let board = BoardSize::new(9, 6).unwrap();
//! let view = render_fronto_parallel(board, 640, 480, 40.0, &RenderParams::clean(), 7);
//! let detection = detect_chessboard(&view.image.view(), &DetectorConfig::new(board));
//! assert!(detection.found);
//! assert_eq!(detection.corners.len(), 54);
//! let c = &detection.corners[0];
//! assert_eq!((c.row, c.col), (0, 0));
//! let truth = view.corners[0].unwrap();
//! assert!((c.x - truth[0]).hypot(c.y - truth[1]) < 0.1);
//! ```

mod candidates;
mod filter;
mod grid;
mod hint;
pub mod image;
mod lines;
mod refine;
pub mod render;

use nalgebra::Vector2;

pub use hint::{
    label_with_hint, GridSide, HintRefusal, LabellingHint, UnlabelledGrid, CONSISTENT_MEDIAN_SIGMA,
    CONSISTENT_P90_SIGMA, REJECTED_MEDIAN_SIGMA,
};
pub use image::{rgb_to_gray, GrayBuffer, GrayImage};

/// Errors of the detector: only malformed buffers and invalid settings.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DetectError {
    /// The buffer is shorter than `height` rows of `stride` bytes need (the
    /// last row only needs `width`).
    #[error("the image buffer holds {got} bytes but its geometry needs {needed}")]
    BufferTooSmall {
        /// Bytes the geometry needs: `(height - 1) * stride + width` for a
        /// view, `width * height * 3` for RGB; `usize::MAX` when that
        /// overflows.
        needed: usize,
        /// Bytes the buffer holds.
        got: usize,
    },
    /// Rows would overlap: the stride is less than the width.
    #[error("the row stride ({stride}) is smaller than the width ({width})")]
    StrideTooSmall {
        /// Image width, pixels (= bytes per row).
        width: usize,
        /// Bytes from one row to the next, as given.
        stride: usize,
    },
    /// A [`BoardSize`] side outside 2..=64 inner corners.
    #[error("a board needs at least 2x2 and at most 64x64 inner corners, not {cols}x{rows}")]
    InvalidBoardSize {
        /// Inner corners per row, as requested.
        cols: usize,
        /// Inner corners per column, as requested.
        rows: usize,
    },
}

/// Board size in inner corners; cannot be wrong once constructed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BoardSize {
    cols: usize,
    rows: usize,
}

impl BoardSize {
    /// `cols x rows` inner corners, each between 2 and 64.
    pub fn new(cols: usize, rows: usize) -> Result<Self, DetectError> {
        if !(2..=64).contains(&cols) || !(2..=64).contains(&rows) {
            return Err(DetectError::InvalidBoardSize { cols, rows });
        }
        Ok(Self { cols, rows })
    }

    /// Parse `"9x6"` (cols x rows).
    pub fn parse(s: &str) -> Option<Self> {
        let (a, b) = s.trim().split_once(['x', 'X'])?;
        Self::new(a.trim().parse().ok()?, b.trim().parse().ok()?).ok()
    }

    /// Inner corners per row.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Inner corners per column.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// `cols * rows`.
    pub fn corner_count(&self) -> usize {
        self.cols * self.rows
    }
}

impl std::fmt::Display for BoardSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.cols, self.rows)
    }
}

/// Detector settings. Defaults suit 640x480 to 1920x1080 cameras.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    /// The board to look for.
    pub board: BoardSize,
    /// Report partial boards (some corners outside the image or occluded)
    /// when they can be labelled without ambiguity.
    pub allow_partial: bool,
    /// Fewest labelled corners for a partial detection.
    pub min_partial_corners: usize,
    /// The detection level is halved until its larger side is at most this.
    pub max_detection_size: usize,
    /// Blur (detection-level pixels) before the saddle response.
    pub presmooth_sigma: f64,
    /// Saddle-response threshold ((grey levels / px^2)^2).
    pub min_response: f32,
    /// Bright-minus-dark levels a corner needs on its ring.
    pub min_contrast: f32,
    /// Most response peaks ring-tested per frame (bounds the time on clutter).
    pub max_candidates: usize,
    /// Most seeds tried per frame.
    pub max_seeds: usize,
    /// Ring radius of the verification test (detection-level pixels).
    pub ring_radius: f64,
    /// Upper bound of the refinement window radius (full-resolution pixels).
    pub max_refine_radius: f64,
    /// Blur (full-resolution pixels) of the patch whose gradients the
    /// refinement uses.
    pub refine_smooth_sigma: f64,
    /// Refinement window radius per pixel of measured edge blur (blurred
    /// edges need a longer stretch to be located), before the limits of the
    /// square size and `max_refine_radius`.
    pub refine_blur_factor: f64,
}

impl DetectorConfig {
    /// Defaults for `board`.
    pub fn new(board: BoardSize) -> Self {
        Self {
            board,
            allow_partial: true,
            min_partial_corners: 6,
            max_detection_size: 1024,
            presmooth_sigma: 1.0,
            min_response: 6.0,
            min_contrast: 10.0,
            max_candidates: 1500,
            max_seeds: 40,
            ring_radius: 3.5,
            max_refine_radius: 25.0,
            refine_smooth_sigma: 1.0,
            refine_blur_factor: 7.0,
        }
    }
}

/// One labelled corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Board row, 0 at the top (see the labelling rule in the crate docs).
    pub row: usize,
    /// Board column.
    pub col: usize,
    /// Sub-pixel position, OpenCV pixel convention.
    pub x: f64,
    /// Sub-pixel position, OpenCV pixel convention.
    pub y: f64,
    /// Estimated standard deviation of the position (pixels), from the
    /// refinement residuals.
    pub sigma_px: f64,
    /// `exp(-sigma_px / 0.1)`: 1 for a perfect corner, about 0.37 at 0.1 px.
    pub quality: f64,
}

/// Why no board was reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NotFoundReason {
    /// The image is too small to hold a board.
    ImageTooSmall,
    /// Too few X-corners: no board (the fast rejection path).
    NoCorners,
    /// X-corners exist but no grid grew from them.
    NoGrid,
    /// A grid grew past the requested size: the board in view is larger.
    LargerThanRequested,
    /// A grid was found but cannot be labelled without ambiguity (smaller
    /// board than requested, or too little of it visible).
    Ambiguous,
    /// A grid failed the consistency checks (square colours, edges).
    Inconsistent,
}

impl NotFoundReason {
    /// A sentence for people.
    pub fn describe(self) -> &'static str {
        match self {
            NotFoundReason::ImageTooSmall => "the image is too small to hold a board",
            NotFoundReason::NoCorners => "no chessboard corners in view",
            NotFoundReason::NoGrid => "corners in view but no board grid",
            NotFoundReason::LargerThanRequested => "the board in view has more corners than requested (wrong --board?)",
            NotFoundReason::Ambiguous => "a grid is in view but cannot be labelled without ambiguity (smaller board than requested, or too little visible)",
            NotFoundReason::Inconsistent => "a grid-like pattern failed the consistency checks",
        }
    }
}

/// The detector's answer for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The board that was looked for.
    pub board: BoardSize,
    /// Labelled corners, row-major order, only those detected.
    pub corners: Vec<Corner>,
    /// Every corner of the board was found.
    pub found: bool,
    /// Some but not all corners were found and labelled without ambiguity.
    pub partial: bool,
    /// Median 10-90 % edge width across the board's edges, pixels (like
    /// OpenCV's `estimateChessboardSharpness`: lower is sharper; about 1.3
    /// for a well-focused image). `None` without corners.
    pub sharpness: Option<f64>,
    /// Why nothing (or only a partial board) was reported.
    pub reason: Option<NotFoundReason>,
    /// With [`NotFoundReason::Ambiguous`]: the largest grid that grew and
    /// passed the checks but could not be labelled alone, for
    /// [`label_with_hint`]. `None` otherwise.
    pub unlabelled: Option<UnlabelledGrid>,
}

impl Detection {
    fn none(board: BoardSize, reason: NotFoundReason) -> Self {
        Self {
            board,
            corners: Vec::new(),
            found: false,
            partial: false,
            sharpness: None,
            reason: Some(reason),
            unlabelled: None,
        }
    }

    /// All `rows * cols` positions row-major (index `row * cols + col`),
    /// `None` where a corner is missing: the layout of `corners.json`.
    pub fn grid(&self) -> Vec<Option<[f64; 2]>> {
        let mut out = vec![None; self.board.corner_count()];
        for c in &self.corners {
            out[c.row * self.board.cols + c.col] = Some([c.x, c.y]);
        }
        out
    }
}

/// Find a chessboard in `image`. See the crate docs for the contract.
pub fn detect_chessboard(image: &GrayImage<'_>, config: &DetectorConfig) -> Detection {
    let board = config.board;
    let (w, h) = (image.width(), image.height());
    if w < 16 || h < 16 {
        return Detection::none(board, NotFoundReason::ImageTooSmall);
    }
    let mut finest = 0u32;
    while (w.max(h) >> finest) > config.max_detection_size.max(64) && finest < 8 {
        finest += 1;
    }
    // Coarse to fine: most boards are found at the coarser level, four
    // times cheaper; small boards (and everything else) get the finer one.
    let coarse = finest + 1;
    let mut attempts = vec![finest];
    if (w.min(h) >> coarse) >= 120 {
        attempts.insert(0, coarse);
    }
    let mut reason = NotFoundReason::NoCorners;
    let mut found_grid = None;
    let mut unlabelled: Option<UnlabelledGrid> = None;
    // Each level is read from the image directly (block sums, bit-identical
    // to halving the finer level, see `filter`), and the finer one only
    // when the coarser found nothing: most boards are found at the coarser
    // level, and making the finer one first showed in their profiles.
    for &levels in &attempts {
        let plane = filter::Plane::from_gray_downsampled(image, levels);
        let plane = &plane;
        match find_grid(image, plane, levels, config, &mut unlabelled) {
            Ok(g) => {
                found_grid = Some((levels, g));
                break;
            }
            Err(r) => {
                if reason_rank(r) > reason_rank(reason) {
                    reason = r;
                }
            }
        }
    }
    let Some((levels, (mut labelled, sharpness))) = found_grid else {
        let mut none = Detection::none(board, reason);
        if reason == NotFoundReason::Ambiguous {
            none.unlabelled =
                unlabelled.filter(|g| g.corners.len() >= config.min_partial_corners.max(4));
        }
        return none;
    };
    complete_board(image, levels, &mut labelled, sharpness, config);
    refine_and_check(labelled, sharpness, config)
}

/// [`detect_chessboard`], then, when the board came back ambiguous (a
/// partial grid that cannot be labelled alone), [`label_with_hint`] on its
/// grid: a partial [`Detection`] when the hint singles out one labelling.
/// Without an ambiguous grid the detection is returned as it is (the hint
/// never changes a board the detector labelled itself); a refusal is
/// returned beside the unlabelled detection.
pub fn detect_chessboard_with_hint(
    image: &GrayImage<'_>,
    config: &DetectorConfig,
    hint: &LabellingHint,
) -> (Detection, Option<HintRefusal>) {
    let detection = detect_chessboard(image, config);
    let Some(grid) = &detection.unlabelled else {
        return (detection, None);
    };
    match label_with_hint(grid, config.board, hint) {
        Ok(corners) => {
            let found = corners.len() == config.board.corner_count();
            (
                Detection {
                    board: config.board,
                    found,
                    partial: !found,
                    sharpness: grid.sharpness,
                    corners,
                    reason: None,
                    unlabelled: None,
                },
                None,
            )
        }
        Err(why) => (detection, Some(why)),
    }
}

/// How telling a reason is, to report the best one over pyramid levels.
fn reason_rank(r: NotFoundReason) -> u8 {
    match r {
        NotFoundReason::ImageTooSmall => 0,
        NotFoundReason::NoCorners => 1,
        NotFoundReason::NoGrid => 2,
        NotFoundReason::Inconsistent => 3,
        NotFoundReason::Ambiguous => 4,
        NotFoundReason::LargerThanRequested => 5,
    }
}

/// Find, refine and label a grid at pyramid level `levels` (`plane` is the
/// image at that level).
fn find_grid(
    image: &GrayImage<'_>,
    plane: &filter::Plane,
    levels: u32,
    config: &DetectorConfig,
    unlabelled: &mut Option<UnlabelledGrid>,
) -> Result<(Vec<(usize, usize, refine::Refined)>, Option<f64>), NotFoundReason> {
    let board = config.board;
    let smooth = plane.gaussian(config.presmooth_sigma);
    let response = smooth.saddle_response();
    let cands = candidates::find_candidates(
        &smooth,
        &response,
        config.min_response,
        config.max_candidates,
        config.ring_radius,
        config.min_contrast,
    );
    drop(response);
    // A 3x3 seed needs five corners; anything less is no board.
    if cands.len() < 5 {
        return Err(NotFoundReason::NoCorners);
    }
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&a, &b| cands[b].strength.total_cmp(&cands[a].strength));
    let params = grid::GrowParams {
        max_dim: board.cols.max(board.rows),
        min_dim: board.cols.min(board.rows),
        ring_radius: config.ring_radius,
        min_contrast: config.min_contrast,
    };
    let mut grower = grid::Grower::new(cands, &smooth, params);
    let mut tried = vec![false; grower.cands.len()];
    let mut reason = NotFoundReason::NoGrid;
    let mut seeds = 0;
    for &s in &order {
        if tried[s] {
            continue;
        }
        tried[s] = true;
        // A seed must look like a clean X-junction at its centre (see
        // `grid::SEED_MAX_CENTRE_OFFSET`); checked before its neighbour
        // search, the cost of a seed. Other candidates still join grids.
        if !(grower.cands[s].centre_offset.abs() <= grid::SEED_MAX_CENTRE_OFFSET) {
            continue;
        }
        let Some(seed) = grower.seed(s) else { continue };
        seeds += 1;
        let outcome = grower.grow(seed);
        let mut refined = grid::HashMap::default();
        let mut sharpness = None;
        // Fewer cells than any report needs (a partial board, a grid kept
        // for a hint): the grid cannot pass, and refining it at full
        // resolution was a good part of a cluttered frame's time. (Refining
        // only removes cells, and the completion only follows a labelled
        // grid.)
        let reportable = config.min_partial_corners.max(4).min(board.corner_count());
        let outcome = match outcome {
            Ok(g) if g.cells.len() < reportable => Err((g, NotFoundReason::NoGrid)),
            o => o,
        };
        let (g, res) = match outcome {
            Ok(mut g) => {
                // Refine and verify every cell at full resolution before
                // labelling: a cell that is not a verified X-corner (an L or
                // T junction at the board's rim, say) must not count as a
                // row or column, or the labels would shift.
                let full = |p: Vector2<f64>| {
                    Vector2::new(
                        filter::level_to_full(p.x, levels),
                        filter::level_to_full(p.y, levels),
                    )
                };
                let init = g
                    .cells
                    .iter()
                    .map(|(&k, &i)| (k, full(grower.cands[i].pos)))
                    .collect();
                (refined, sharpness) = refine_cells(image, levels, &init, reportable, config);
                let removed: Vec<usize> = g
                    .cells
                    .iter()
                    .filter(|(k, _)| !refined.contains_key(*k))
                    .map(|(_, &i)| i)
                    .collect();
                g.dropped = g
                    .cells
                    .keys()
                    .filter(|k| !refined.contains_key(*k))
                    .copied()
                    .collect();
                g.cells.retain(|k, _| refined.contains_key(k));
                for i in removed {
                    grower.used[i] = false;
                }
                let res = if g.cells.len() < 5 {
                    Err(NotFoundReason::NoGrid)
                } else {
                    grid::label(&grower, &g, board)
                };
                (g, res)
            }
            Err((g, r)) => (g, Err(r)),
        };
        match res {
            Ok(l) => {
                let by_cand: grid::HashMap<usize, refine::Refined> = g
                    .cells
                    .iter()
                    .filter_map(|(k, &i)| refined.get(k).map(|f| (i, *f)))
                    .collect();
                let labelled = l
                    .iter()
                    .filter_map(|l| by_cand.get(&l.cand).map(|f| (l.row, l.col, *f)))
                    .collect();
                return Ok((labelled, sharpness));
            }
            Err(r) => {
                // An ambiguous grid is kept (the largest) for a labelling
                // hint; it changes nothing of the result without one.
                if r == NotFoundReason::Ambiguous && !refined.is_empty() {
                    if let Some(mut u) = grid::unlabelled(&grower, &g, board, &refined) {
                        u.sharpness = sharpness;
                        if unlabelled
                            .as_ref()
                            .is_none_or(|k| u.corners.len() > k.corners.len())
                        {
                            *unlabelled = Some(u);
                        }
                    }
                }
                // Keep the most telling reason; free the cells for other grids
                // but do not seed from them again.
                if reason_rank(r) > reason_rank(reason) {
                    reason = r;
                }
                for &i in g.cells.values() {
                    grower.used[i] = false;
                    if i < tried.len() {
                        tried[i] = true;
                    }
                }
            }
        }
        if seeds >= config.max_seeds {
            break;
        }
    }
    Err(reason)
}

/// Sub-pixel refinement of every cell of a grown grid (cell -> full-resolution
/// initial position), with windows sized to the local square and the
/// measured blur. Cells whose corner does not refine to a verified X (see
/// [`refine`]) are absent from the result, so labelling never counts them.
/// Refinement stops (with what it has) once fewer than `need` cells can
/// remain: such a grid cannot be reported.
fn refine_cells(
    image: &GrayImage<'_>,
    levels: u32,
    init: &grid::HashMap<(i32, i32), Vector2<f64>>,
    need: usize,
    config: &DetectorConfig,
) -> (grid::HashMap<(i32, i32), refine::Refined>, Option<f64>) {
    // The edge blur sizes the windows; the initial positions are good
    // enough to measure it (edge midpoints barely move).
    let mut pairs = Vec::new();
    for (&(r, c), &p) in init {
        for q in [init.get(&(r, c + 1)), init.get(&(r + 1, c))]
            .into_iter()
            .flatten()
        {
            pairs.push((p, *q));
        }
    }
    pairs.sort_by(|a, b| {
        (a.0.x, a.0.y)
            .partial_cmp(&(b.0.x, b.0.y))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let edge_width = edge_width_median(image, &pairs);
    let blur_total = blur_total(edge_width, config);
    let mut out = grid::HashMap::default();
    let mut scratch = refine::Scratch::default();
    for (k, &key) in init.keys().enumerate() {
        if out.len() + (init.len() - k) < need {
            break;
        }
        if let Some(f) = refine_cell(&mut scratch, image, levels, init, key, blur_total, config) {
            out.insert(key, f);
        }
    }
    (out, edge_width)
}

/// The total edge blur (pixels) the refinement windows are sized by: the
/// image's, from the median 10-90 % edge width, and the refinement's own
/// smoothing.
fn blur_total(edge_width: Option<f64>, config: &DetectorConfig) -> f64 {
    let blur_sigma = edge_width.map(|w| w / 2.563).unwrap_or(1.0);
    (blur_sigma * blur_sigma + config.refine_smooth_sigma * config.refine_smooth_sigma).sqrt()
}

/// Refine cell `key` of `init` (cell -> full-resolution initial position,
/// found at pyramid level `levels`) with a window sized to the squares
/// around it and the blur; `None` when its squares are too small for the
/// blur or it does not refine to a verified X.
fn refine_cell(
    scratch: &mut refine::Scratch,
    image: &GrayImage<'_>,
    levels: u32,
    init: &grid::HashMap<(i32, i32), Vector2<f64>>,
    (r, c): (i32, i32),
    blur_total: f64,
    config: &DetectorConfig,
) -> Option<refine::Refined> {
    let scale = (1u32 << levels) as f64;
    let p = *init.get(&(r, c))?;
    let nb = |dr: i32, dc: i32| init.get(&(r + dr, c + dc)).map(|q| q - p);
    let mut spacing = [(0, 1), (0, -1), (1, 0), (-1, 0)]
        .iter()
        .filter_map(|&(dr, dc)| nb(dr, dc))
        .map(|u| u.norm())
        .fold(f64::INFINITY, f64::min);
    // The thinnest of the four squares around the corner: the height of
    // the parallelogram between two neighbours along different axes
    // (|u x v| / max(|u|, |v|), the distance from the corner to a far
    // side). On square cells it is the spacing; on the thin rhombi of a
    // steep view it is much less, and once the far sides' blurred edges
    // reach the line fit's bands around the corner's own edges (3 blur
    // + 1 wide, see `refine`) they pull the intersection of two nearly
    // parallel lines off by pixels while the residuals, and so the
    // quality, look fine. Then the window is sized by that height, so
    // the far sides stay outside it (or, below the blur limit next, the
    // corner is left out).
    let mut height = f64::INFINITY;
    for u in [nb(0, 1), nb(0, -1)].into_iter().flatten() {
        for v in [nb(1, 0), nb(-1, 0)].into_iter().flatten() {
            height = height.min((u.x * v.y - u.y * v.x).abs() / u.norm().max(v.norm()));
        }
    }
    if height < 5.0 * blur_total + 1.0 {
        spacing = spacing.min(height);
    }
    // Squares hardly wider than the blur cannot place a corner to a
    // pixel: leave it out rather than report it badly.
    if !spacing.is_finite() || 0.6 * spacing < 1.5 * blur_total + 1.0 {
        return None;
    }
    // Long enough to locate blurred edges, short of the neighbours.
    let radius = (config.refine_blur_factor * blur_total)
        .max(6.0)
        .min(0.6 * spacing)
        .min(config.max_refine_radius)
        .max(2.5);
    // A window the squares cut shorter than the blur asks for places the
    // corner from fewer pixels than its edges need: a noisier position,
    // which the board-line fit may improve on (see `lines`).
    let short =
        0.6 * spacing < (config.refine_blur_factor * blur_total).min(config.max_refine_radius);
    let max_shift = (0.5 * scale + 1.5).min(radius);
    refine::refine_corner(
        scratch,
        image,
        p,
        radius,
        max_shift,
        config.refine_smooth_sigma,
        blur_total,
    )
    .map(|f| refine::Refined { thin: short, ..f })
}

/// Complete a labelled board at full resolution: every board cell the grid
/// left empty (a corner whose squares were too small at the detection
/// level for the ring test, typically the far side of a steep view) is
/// predicted from its refined neighbours and refined there like any other
/// cell (window sized to its squares, verified as an X). The labels are the
/// grid's, so nothing is relabelled; a cell is added only when at least two
/// independent predictions place it, and passes repeat while cells are
/// added (a missing row fills from its filled neighbours inwards out).
fn complete_board(
    image: &GrayImage<'_>,
    levels: u32,
    labelled: &mut Vec<(usize, usize, refine::Refined)>,
    sharpness: Option<f64>,
    config: &DetectorConfig,
) {
    let board = config.board;
    if labelled.len() >= board.corner_count() {
        return;
    }
    let blur_total = blur_total(sharpness, config);
    let mut known: grid::HashMap<(i32, i32), Vector2<f64>> = labelled
        .iter()
        .map(|&(r, c, f)| ((r as i32, c as i32), f.pos))
        .collect();
    let mut scratch = refine::Scratch::default();
    loop {
        let mut added = Vec::new();
        for r in 0..board.rows as i32 {
            for c in 0..board.cols as i32 {
                if known.contains_key(&(r, c)) {
                    continue;
                }
                let Some((p, _, n)) = grid::predict_cell(|r, c| known.get(&(r, c)).copied(), r, c)
                else {
                    continue;
                };
                if n < 2 {
                    continue;
                }
                known.insert((r, c), p);
                let f = refine_cell(
                    &mut scratch,
                    image,
                    levels,
                    &known,
                    (r, c),
                    blur_total,
                    config,
                );
                known.remove(&(r, c));
                if let Some(f) = f {
                    added.push((r as usize, c as usize, f));
                }
            }
        }
        if added.is_empty() {
            break;
        }
        for &(r, c, f) in &added {
            known.insert((r as i32, c as i32), f.pos);
        }
        labelled.extend(added);
    }
}

/// Consistency checks on labelled, refined corners and the result.
fn refine_and_check(
    labelled: Vec<(usize, usize, refine::Refined)>,
    sharpness: Option<f64>,
    config: &DetectorConfig,
) -> Detection {
    let board = config.board;
    let at = |v: &Vec<Option<Vector2<f64>>>, r: isize, c: isize| -> Option<Vector2<f64>> {
        if r < 0 || c < 0 || r >= board.rows as isize || c >= board.cols as isize {
            None
        } else {
            v[r as usize * board.cols + c as usize]
        }
    };
    let mut refined: Vec<Option<refine::Refined>> = vec![None; board.corner_count()];
    for &(r, c, f) in &labelled {
        refined[r * board.cols + c] = Some(f);
    }
    // Rows and columns must be smooth: a corner far off the line through its
    // two neighbours is dropped (with distortion and perspective the
    // deviation stays well under a fifth of the spacing).
    let pos: Vec<Option<Vector2<f64>>> = refined.iter().map(|r| r.map(|r| r.pos)).collect();
    let mut keep: Vec<bool> = pos.iter().map(|p| p.is_some()).collect();
    for r in 0..board.rows as isize {
        for c in 0..board.cols as isize {
            let Some(p) = at(&pos, r, c) else { continue };
            for (dr, dc) in [(0, 1), (1, 0)] {
                if let (Some(a), Some(b)) = (at(&pos, r - dr, c - dc), at(&pos, r + dr, c + dc)) {
                    let dev = (a + b - 2.0 * p).norm();
                    if dev > 0.2 * 0.5 * (b - a).norm() {
                        keep[r as usize * board.cols + c as usize] = false;
                    }
                }
            }
        }
    }
    // The kept corners; those whose window was cut short by a thin
    // rhombus relocated at the crossings of their fitted rows and columns
    // where those hold (see `lines`).
    let mut kept: Vec<Option<Vector2<f64>>> = pos
        .iter()
        .zip(&keep)
        .map(|(p, &k)| if k { *p } else { None })
        .collect();
    let sigma: Vec<f64> = refined
        .iter()
        .map(|f| f.map_or(f64::INFINITY, |f| f.sigma_px))
        .collect();
    let thin: Vec<bool> = refined.iter().map(|f| f.is_some_and(|f| f.thin)).collect();
    lines::relocate(&mut kept, &sigma, &thin, board.rows, board.cols);
    let mut corners = Vec::new();
    for r in 0..board.rows {
        for c in 0..board.cols {
            let k = r * board.cols + c;
            if let (Some(p), Some(f)) = (kept[k], refined[k]) {
                corners.push(Corner {
                    row: r,
                    col: c,
                    x: p.x,
                    y: p.y,
                    sigma_px: f.sigma_px,
                    quality: (-f.sigma_px / 0.1).exp(),
                });
            }
        }
    }
    let found = corners.len() == board.corner_count();
    let partial =
        !found && config.allow_partial && corners.len() >= config.min_partial_corners.max(4);
    if !found && !partial {
        return Detection::none(board, NotFoundReason::Ambiguous);
    }
    Detection {
        board,
        corners,
        found,
        partial,
        sharpness,
        reason: None,
        unlabelled: None,
    }
}

/// Median edge width (see [`Detection::sharpness`]) over the edges between
/// pairs of edge-adjacent corners (all of them below 96 pairs, else every
/// `n / 48`-th: 48 to 95). The window sizes follow this median closely:
/// measuring a smaller subset moved the ratchet figures by a few percent.
fn edge_width_median(image: &GrayImage<'_>, pairs: &[(Vector2<f64>, Vector2<f64>)]) -> Option<f64> {
    let stride = (pairs.len() / 48).max(1);
    let mut widths: Vec<f64> = pairs
        .iter()
        .step_by(stride)
        .filter_map(|&(p, q)| refine::edge_width(image, p, q))
        .collect();
    widths.sort_by(f64::total_cmp);
    (!widths.is_empty()).then(|| widths[widths.len() / 2])
}

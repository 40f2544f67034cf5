//! Partial boards labelled from a pose prior.
//!
//! # Contract
//!
//! A plain chessboard partly out of view is ambiguous on its own, and
//! [`crate::detect_chessboard`] refuses it ([`crate::NotFoundReason::Ambiguous`]),
//! keeping the grid it grew as an [`UnlabelledGrid`] in
//! [`crate::Detection::unlabelled`]. On a robot the board's pose is
//! predictable, and [`label_with_hint`] takes that prediction (a
//! [`LabellingHint`]: predicted pixel positions of the board's corners with
//! an uncertainty in px) and labels the grid when the hint singles out
//! exactly one labelling, and refuses ([`HintRefusal`]) when it does not. A
//! wrong label is still worse than none.
//!
//! # Key design decision: one labeller, image evidence as a veto
//!
//! Every placement of the grid on the board is enumerated: the four
//! quarter turns that keep the labelling right-handed in the image (a board
//! is seen from its printed side), times every offset that keeps the grid on
//! the board. A placement is possible only when it keeps the chessboard's
//! colour rule (the square diagonally outside corner (0, 0) is dark) and the
//! grid's border evidence: a side where the detector searched inside the
//! image and found no further corners is the board's edge. Each placement is
//! then scored against the hint: the median and the 90th percentile of the
//! distances between the grid's corners and the hint's prediction for the
//! labels the placement gives them. The grid is labelled only when
//!
//! * exactly one possible placement is consistent with the hint (median at
//!   most [`CONSISTENT_MEDIAN_SIGMA`] sigma, 90th percentile at most
//!   [`CONSISTENT_P90_SIGMA`] sigma),
//! * every other possible placement is clearly rejected (median beyond
//!   [`REJECTED_MEDIAN_SIGMA`] sigma), and
//! * no placement the image rules out is consistent with the hint either
//!   (a hint whose best fit is an impossible labelling is itself wrong:
//!   [`HintRefusal::ContradictsImage`]; one that fits an impossible
//!   labelling besides the right one is too loose).
//!
//! A hint whose uncertainty is too big for its neighbouring placements to be
//! rejected refuses; so does a hint that fits nothing. What cannot be
//! caught is a hint that is confidently wrong by exactly a placement the
//! image allows (e.g. two squares along an axis the image cuts on both
//! sides): it is a prior, and is trusted as far as the evidence goes.
//!
//! # Example
//!
//! ```
//! use rigcal_detect::{label_with_hint, GridSide, LabellingHint, UnlabelledGrid, BoardSize, Corner};
//! // The right four columns of a 4x3 board, cut by the image on the left
//! // (the grid holds columns 1..=3): 3 of 4 columns, 3 of 3 rows.
//! let board = BoardSize::new(4, 3).unwrap();
//! let px = |r: usize, c: usize| [100.0 + 40.0 * c as f64, 100.0 + 40.0 * r as f64];
//! let corners = (0..3)
//!     .flat_map(|r| (0..3).map(move |c| (r, c)))
//!     .map(|(r, c)| {
//!         let [x, y] = px(r, c + 1);
//!         Corner { row: r, col: c, x, y, sigma_px: 0.05, quality: 0.6 }
//!     })
//!     .collect();
//! let grid = UnlabelledGrid {
//!     rows: 3,
//!     cols: 3,
//!     corners,
//!     // The square right of local corner (0, 0) is board square (0, 1): light.
//!     dark_even: false,
//!     sides: [GridSide::Border, GridSide::Border, GridSide::OutOfImage, GridSide::Border],
//!     sharpness: None,
//! };
//! let predicted = (0..3).flat_map(|r| (0..4).map(move |c| Some(px(r, c)))).collect();
//! let hint = LabellingHint { predicted, sigma_px: 3.0 };
//! let labelled = label_with_hint(&grid, board, &hint).unwrap();
//! assert_eq!((labelled[0].row, labelled[0].col), (0, 1));
//! ```

use crate::{BoardSize, Corner};

/// A placement is consistent with a hint when the median corner distance is
/// at most this many hint sigmas...
pub const CONSISTENT_MEDIAN_SIGMA: f64 = 3.0;
/// ...and the 90th percentile at most this many.
pub const CONSISTENT_P90_SIGMA: f64 = 5.0;
/// A placement is clearly rejected when the median corner distance exceeds
/// this many hint sigmas.
pub const REJECTED_MEDIAN_SIGMA: f64 = 6.0;
/// The hint must predict at least this share of the grid's corners under a
/// placement for it to be scored.
pub const MIN_PREDICTED_SHARE: f64 = 0.8;

/// What the detector knows about one side of an [`UnlabelledGrid`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GridSide {
    /// Too close to the image edge to test: the board may or may not go on.
    Unknown,
    /// The next line would lie well inside the image and holds no corners:
    /// the board ends here.
    Border,
    /// The next line lies beyond the image edge: the board may go on.
    OutOfImage,
}

impl From<crate::grid::Side> for GridSide {
    fn from(s: crate::grid::Side) -> Self {
        match s {
            crate::grid::Side::Border => GridSide::Border,
            crate::grid::Side::OutOfImage => GridSide::OutOfImage,
            crate::grid::Side::Unknown => GridSide::Unknown,
        }
    }
}

impl GridSide {
    /// Wire code: 0 unknown, 1 border, 2 out of image.
    pub fn code(self) -> u8 {
        match self {
            GridSide::Unknown => 0,
            GridSide::Border => 1,
            GridSide::OutOfImage => 2,
        }
    }

    /// From [`GridSide::code`]; unknown codes read as `Unknown` (which
    /// constrains nothing, so a corrupt code can only make the labeller
    /// more cautious).
    pub fn from_code(code: u8) -> Self {
        match code {
            1 => GridSide::Border,
            2 => GridSide::OutOfImage,
            _ => GridSide::Unknown,
        }
    }
}

/// A grid the detector grew and verified but could not label: its corners
/// in grid-local coordinates.
///
/// Canonical form: `row` in `0..rows` and `col` in `0..cols`, right-handed
/// in the image (`col` increases along u, `row` along v, `u x v > 0`), and
/// `rows <= board.rows()`, `cols <= board.cols()` (the grid fits the board
/// untransposed; it may fit transposed too, which is one of the
/// ambiguities). [`Corner::row`] and [`Corner::col`] are grid-local here.
#[derive(Debug, Clone, PartialEq)]
pub struct UnlabelledGrid {
    /// Grid rows (the extent of the grown grid, including rows whose
    /// corners were all dropped by the checks).
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Verified, refined corners, row-major, grid-local `row`/`col`.
    pub corners: Vec<Corner>,
    /// The square whose top-left corner is local `(r, c)` is dark exactly
    /// when `(r + c)` is even and `dark_even`, or odd and not `dark_even`.
    pub dark_even: bool,
    /// Border evidence of the sides: top (local row 0), bottom, left (local
    /// column 0), right.
    pub sides: [GridSide; 4],
    /// Median edge width, as [`crate::Detection::sharpness`].
    pub sharpness: Option<f64>,
}

/// Predicted positions of the board's corners.
#[derive(Debug, Clone, PartialEq)]
pub struct LabellingHint {
    /// `rows * cols` pixel positions, row-major over the board's labels
    /// (index `row * cols + col`), `None` where nothing is predicted (behind
    /// the camera, say).
    pub predicted: Vec<Option<[f64; 2]>>,
    /// 1-sigma uncertainty of each predicted position, pixels.
    pub sigma_px: f64,
}

/// Why [`label_with_hint`] refused to label a grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HintRefusal {
    /// The hint is malformed.
    #[error("the hint is malformed: {0}")]
    InvalidHint(String),
    /// The grid is malformed (outside its declared extent, or larger than
    /// the board).
    #[error("the grid is malformed: {0}")]
    InvalidGrid(String),
    /// No placement keeps the colour rule and the border evidence.
    #[error(
        "no placement of the {rows}x{cols} grid on the board agrees with the image's evidence"
    )]
    NoPlacement {
        /// Grid rows.
        rows: usize,
        /// Grid columns.
        cols: usize,
    },
    /// No possible placement fits the hint.
    #[error("the hint fits no placement of the grid (best median distance {best_median_px:.1} px, sigma {sigma_px:.1} px)")]
    NoFit {
        /// Median corner distance of the best placement, pixels.
        best_median_px: f64,
        /// The hint's sigma, pixels.
        sigma_px: f64,
    },
    /// Several placements fit, or the runner-up is not clearly rejected.
    #[error("the hint does not single out one placement ({consistent} fit, runner-up median distance {runner_up_median_px:.1} px against sigma {sigma_px:.1} px)")]
    NotUnique {
        /// Placements consistent with the hint (those the image rules out
        /// included).
        consistent: usize,
        /// Median corner distance of the second best placement (of all,
        /// those the image rules out included), pixels.
        runner_up_median_px: f64,
        /// The hint's sigma, pixels.
        sigma_px: f64,
    },
    /// The hint agrees with a placement the image rules out: it is wrong.
    #[error("the hint agrees with a placement the image rules out (border or square colours): the hint is wrong")]
    ContradictsImage,
}

/// One placement: `turns` quarter turns of the grid (each `(r, c) -> (c,
/// rows - 1 - r)` in the current extent), then an offset.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Placement {
    turns: u8,
    off_r: usize,
    off_c: usize,
}

/// `(r, c)` (possibly half-integer, for square centres) turned `turns`
/// quarter turns in a grid of `rows x cols`; returns the new position and
/// extent.
fn turn(
    mut r: f64,
    mut c: f64,
    mut rows: usize,
    mut cols: usize,
    turns: u8,
) -> (f64, f64, usize, usize) {
    for _ in 0..turns {
        (r, c) = (c, rows as f64 - 1.0 - r);
        std::mem::swap(&mut rows, &mut cols);
    }
    (r, c, rows, cols)
}

/// Label `grid` from `hint`, or say why not. See the module docs.
pub fn label_with_hint(
    grid: &UnlabelledGrid,
    board: BoardSize,
    hint: &LabellingHint,
) -> Result<Vec<Corner>, HintRefusal> {
    if !(hint.sigma_px.is_finite() && hint.sigma_px > 0.0) {
        return Err(HintRefusal::InvalidHint(format!(
            "sigma {} px is not a positive number",
            hint.sigma_px
        )));
    }
    if hint.predicted.len() != board.corner_count() {
        return Err(HintRefusal::InvalidHint(format!(
            "{} predicted positions for a {board} board of {} corners",
            hint.predicted.len(),
            board.corner_count()
        )));
    }
    let (rows, cols) = (grid.rows, grid.cols);
    if rows == 0 || cols == 0 || rows.max(cols) > board.rows().max(board.cols()) {
        return Err(HintRefusal::InvalidGrid(format!(
            "a {rows}x{cols} grid for a {board} board"
        )));
    }
    if grid.corners.is_empty() {
        return Err(HintRefusal::InvalidGrid("no corners".into()));
    }
    for c in &grid.corners {
        if c.row >= rows || c.col >= cols || !(c.x.is_finite() && c.y.is_finite()) {
            return Err(HintRefusal::InvalidGrid(format!(
                "corner ({}, {}) at ({}, {}) outside the {rows}x{cols} grid or not finite",
                c.row, c.col, c.x, c.y
            )));
        }
    }
    let sigma = hint.sigma_px;
    // (placement, possible, median, p90)
    let mut scored: Vec<(Placement, bool, f64, f64)> = Vec::new();
    for turns in 0..4u8 {
        let (_, _, tr, tc) = turn(0.0, 0.0, rows, cols, turns);
        if tr > board.rows() || tc > board.cols() {
            continue;
        }
        // Square board: a half turn and a quarter turn are the same shapes;
        // all four are distinct labellings and all are enumerated.
        let [top, bottom, left, right] = turned_sides(grid.sides, turns);
        // The square whose top-left corner is local (0, 0), as a centre.
        let (sr, sc, _, _) = turn(0.5, 0.5, rows, cols, turns);
        for off_r in 0..=board.rows() - tr {
            for off_c in 0..=board.cols() - tc {
                let p = Placement {
                    turns,
                    off_r,
                    off_c,
                };
                let border_ok = (top != GridSide::Border || off_r == 0)
                    && (bottom != GridSide::Border || off_r + tr == board.rows())
                    && (left != GridSide::Border || off_c == 0)
                    && (right != GridSide::Border || off_c + tc == board.cols());
                let (br, bc) = (
                    (sr + off_r as f64).floor() as i64,
                    (sc + off_c as f64).floor() as i64,
                );
                let board_dark = (br + bc).rem_euclid(2) == 0;
                let colour_ok = board_dark == grid.dark_even;
                let Some((median, p90)) = score(grid, board, hint, p) else {
                    continue;
                };
                scored.push((p, border_ok && colour_ok, median, p90));
            }
        }
    }
    let consistent = |&(_, _, median, p90): &(Placement, bool, f64, f64)| {
        median <= CONSISTENT_MEDIAN_SIGMA * sigma && p90 <= CONSISTENT_P90_SIGMA * sigma
    };
    scored.sort_by(|a, b| a.2.total_cmp(&b.2));
    let impossible_fits = scored.iter().any(|s| !s.1 && consistent(s));
    let possible: Vec<&(Placement, bool, f64, f64)> = scored.iter().filter(|s| s.1).collect();
    let n_consistent = possible.iter().filter(|s| consistent(s)).count();
    // The hint's best fit is a labelling the image rules out (or only such
    // fit): the hint is wrong.
    if impossible_fits && (n_consistent == 0 || !scored[0].1) {
        return Err(HintRefusal::ContradictsImage);
    }
    if possible.is_empty() {
        return Err(HintRefusal::NoPlacement { rows, cols });
    }
    if n_consistent == 0 {
        return Err(HintRefusal::NoFit {
            best_median_px: possible[0].2,
            sigma_px: sigma,
        });
    }
    // Unique: one possible placement fits, the runner-up is clearly
    // rejected, and no impossible placement fits as well (else the hint is
    // too loose to tell the right one from an impossible one).
    let runner_up = possible.get(1).map_or(f64::INFINITY, |s| s.2);
    if n_consistent > 1 || runner_up <= REJECTED_MEDIAN_SIGMA * sigma || impossible_fits {
        return Err(HintRefusal::NotUnique {
            consistent: n_consistent + scored.iter().filter(|s| !s.1 && consistent(s)).count(),
            runner_up_median_px: scored.get(1).map_or(f64::INFINITY, |s| s.2),
            sigma_px: sigma,
        });
    }
    let p = possible[0].0;
    let mut out: Vec<Corner> = grid
        .corners
        .iter()
        .map(|c| {
            let (row, col) = place(c.row, c.col, rows, cols, p);
            Corner { row, col, ..*c }
        })
        .collect();
    out.sort_by_key(|c| (c.row, c.col));
    Ok(out)
}

/// Board label of local `(r, c)` under placement `p`.
fn place(r: usize, c: usize, rows: usize, cols: usize, p: Placement) -> (usize, usize) {
    let (tr, tc, _, _) = turn(r as f64, c as f64, rows, cols, p.turns);
    (tr as usize + p.off_r, tc as usize + p.off_c)
}

/// The sides `[top, bottom, left, right]` after `turns` quarter turns.
fn turned_sides(mut s: [GridSide; 4], turns: u8) -> [GridSide; 4] {
    for _ in 0..turns {
        let [top, bottom, left, right] = s;
        s = [left, right, bottom, top];
    }
    s
}

/// Median and 90th percentile of the distances between the grid's corners
/// and the hint's predictions for their labels under `p`; `None` when the
/// hint predicts too few of them.
fn score(
    grid: &UnlabelledGrid,
    board: BoardSize,
    hint: &LabellingHint,
    p: Placement,
) -> Option<(f64, f64)> {
    let mut d: Vec<f64> = grid
        .corners
        .iter()
        .filter_map(|c| {
            let (row, col) = place(c.row, c.col, grid.rows, grid.cols, p);
            let [x, y] = hint.predicted[row * board.cols() + col]?;
            (x.is_finite() && y.is_finite()).then(|| (c.x - x).hypot(c.y - y))
        })
        .collect();
    if (d.len() as f64) < MIN_PREDICTED_SHARE * grid.corners.len() as f64 || d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    let at = |q: f64| d[((q * (d.len() - 1) as f64).round() as usize).min(d.len() - 1)];
    Some((at(0.5), at(0.9)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 9x6 board seen fronto-parallel with 30 px squares at (50, 40),
    /// and the grid of its columns `c0..c1` and rows `r0..r1` as the
    /// detector would give it (local coordinates, sides from where it is
    /// cut), untransposed.
    fn grid_of(
        r0: usize,
        r1: usize,
        c0: usize,
        c1: usize,
        sides: [GridSide; 4],
    ) -> (UnlabelledGrid, BoardSize) {
        let board = BoardSize::new(9, 6).unwrap();
        let mut corners = Vec::new();
        for r in r0..r1 {
            for c in c0..c1 {
                let [x, y] = truth(r, c);
                corners.push(Corner {
                    row: r - r0,
                    col: c - c0,
                    x,
                    y,
                    sigma_px: 0.05,
                    quality: 0.6,
                });
            }
        }
        let grid = UnlabelledGrid {
            rows: r1 - r0,
            cols: c1 - c0,
            corners,
            dark_even: (r0 + c0) % 2 == 0,
            sides,
            sharpness: None,
        };
        (grid, board)
    }

    fn truth(r: usize, c: usize) -> [f64; 2] {
        [50.0 + 30.0 * c as f64, 40.0 + 30.0 * r as f64]
    }

    fn hint_from(f: impl Fn(usize, usize) -> [f64; 2], sigma_px: f64) -> LabellingHint {
        LabellingHint {
            predicted: (0..6)
                .flat_map(|r| (0..9).map(move |c| (r, c)))
                .map(|(r, c)| Some(f(r, c)))
                .collect(),
            sigma_px,
        }
    }

    use GridSide::{Border as B, OutOfImage as O, Unknown as U};

    #[test]
    fn a_right_hint_labels_a_board_cut_on_the_left() {
        // Columns 3..9 visible: 6 of 9 columns and all 6 rows, so the grid
        // fits both ways and the detector alone refuses it.
        let (grid, board) = grid_of(0, 6, 3, 9, [B, B, O, B]);
        let out = label_with_hint(&grid, board, &hint_from(truth, 2.0)).unwrap();
        assert_eq!(out.len(), 36);
        for c in &out {
            assert_eq!([c.x, c.y], truth(c.row, c.col));
        }
    }

    #[test]
    fn a_hint_off_by_one_square_or_mirrored_never_mislabels() {
        let (grid, board) = grid_of(0, 6, 3, 9, [B, B, O, B]);
        let shifted = |dr: f64, dc: f64| {
            hint_from(
                move |r, c| {
                    let [x, y] = truth(r, c);
                    [x + 30.0 * dc, y + 30.0 * dr]
                },
                2.0,
            )
        };
        for (dr, dc) in [
            (0.0, 1.0),
            (0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 1.0),
            (0.0, 2.0),
            (0.0, -3.0),
        ] {
            match label_with_hint(&grid, board, &shifted(dr, dc)) {
                Err(_) => {}
                Ok(out) => {
                    for c in &out {
                        assert_eq!([c.x, c.y], truth(c.row, c.col), "shift ({dr}, {dc})");
                    }
                }
            }
        }
        // Mirrored (the board seen from behind) and a half turn of the board.
        let mirrored = hint_from(|r, c| truth(r, 8 - c), 2.0);
        let half_turn = hint_from(|r, c| truth(5 - r, 8 - c), 2.0);
        for h in [mirrored, half_turn] {
            if let Ok(out) = label_with_hint(&grid, board, &h) {
                for c in &out {
                    assert_eq!([c.x, c.y], truth(c.row, c.col));
                }
            }
        }
    }

    #[test]
    fn a_hint_shifted_against_the_border_is_refused_as_contradicting_the_image() {
        // The right side is the board's border: a hint two columns to the
        // left agrees only with a placement that puts more board beyond it.
        let (grid, board) = grid_of(0, 6, 3, 9, [B, B, O, B]);
        let h = hint_from(
            |r, c| {
                let [x, y] = truth(r, c);
                [x + 60.0, y]
            },
            2.0,
        );
        assert_eq!(
            label_with_hint(&grid, board, &h),
            Err(HintRefusal::ContradictsImage)
        );
    }

    #[test]
    fn an_uncertain_hint_refuses() {
        // No border evidence (every side in the untestable strip): the
        // placements of the right colour nearest the truth are a diagonal
        // square away, 42 px; a 10 px sigma cannot reject them.
        let (grid, board) = grid_of(2, 6, 4, 9, [U, U, U, U]);
        assert!(matches!(
            label_with_hint(&grid, board, &hint_from(truth, 10.0)),
            Err(HintRefusal::NotUnique { .. })
        ));
        // With a tight hint it labels right.
        let out = label_with_hint(&grid, board, &hint_from(truth, 2.0)).unwrap();
        for c in &out {
            assert_eq!([c.x, c.y], truth(c.row, c.col));
        }
    }

    #[test]
    fn a_hint_that_fits_nothing_refuses_and_bad_hints_are_errors() {
        let (grid, board) = grid_of(0, 6, 3, 9, [B, B, O, B]);
        let far = hint_from(|r, c| [truth(r, c)[0] + 1000.0, truth(r, c)[1]], 2.0);
        assert!(matches!(
            label_with_hint(&grid, board, &far),
            Err(HintRefusal::NoFit { .. })
        ));
        for sigma in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                label_with_hint(&grid, board, &hint_from(truth, sigma)),
                Err(HintRefusal::InvalidHint(_))
            ));
        }
        let mut short = hint_from(truth, 2.0);
        short.predicted.pop();
        assert!(matches!(
            label_with_hint(&grid, board, &short),
            Err(HintRefusal::InvalidHint(_))
        ));
        let mut nan = hint_from(truth, 2.0);
        for p in nan.predicted.iter_mut() {
            *p = Some([f64::NAN, 1.0]);
        }
        assert!(label_with_hint(&grid, board, &nan).is_err());
        let mut bad = grid.clone();
        bad.corners[0].row = 17;
        assert!(matches!(
            label_with_hint(&bad, board, &hint_from(truth, 2.0)),
            Err(HintRefusal::InvalidGrid(_))
        ));
    }

    #[test]
    fn colour_rules_out_the_placement_one_square_over() {
        // Unknown sides everywhere: only colour and the hint constrain.
        // A hint one column over fits a placement of the wrong colour:
        // that contradicts the image.
        let (grid, board) = grid_of(1, 5, 2, 7, [U, U, U, U]);
        let h = hint_from(
            |r, c| {
                let [x, y] = truth(r, c);
                [x - 30.0, y]
            },
            2.0,
        );
        assert_eq!(
            label_with_hint(&grid, board, &h),
            Err(HintRefusal::ContradictsImage)
        );
    }
}

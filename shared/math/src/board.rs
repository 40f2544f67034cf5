//! The planar calibration target: a chessboard of `cols x rows` inner corners.
//!
//! Corner `(row, col)` sits at `(col * square_m, row * square_m, 0)` in the
//! `board` frame, and corners are indexed row-major: `index = row * cols + col`.
//! This is the order of every corner list in rigcal (corners.json, the
//! detector, the solver).

use nalgebra::Point3;

use crate::MathError;

/// A validated chessboard geometry: at least 2x2 inner corners and a positive,
/// finite square size. Construct with [`Board::new`]; it cannot be wrong after.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    cols: usize,
    rows: usize,
    square_m: f64,
}

impl Board {
    /// `cols` and `rows` count inner corners (OpenCV's "pattern size").
    pub fn new(cols: usize, rows: usize, square_m: f64) -> Result<Self, MathError> {
        if cols < 2 || rows < 2 {
            return Err(MathError::InvalidBoard(format!(
                "a board needs at least 2x2 inner corners, got {cols}x{rows}"
            )));
        }
        if cols * rows > 10_000 {
            return Err(MathError::InvalidBoard(format!(
                "{cols}x{rows} inner corners is more than rigcal supports (10000)"
            )));
        }
        if !(square_m.is_finite() && square_m > 0.0) {
            return Err(MathError::InvalidBoard(format!(
                "the square size must be positive and finite, got {square_m} m"
            )));
        }
        Ok(Self {
            cols,
            rows,
            square_m,
        })
    }

    /// Inner corners per row (OpenCV's pattern width).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Inner corners per column (OpenCV's pattern height).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Side of one square, metres.
    pub fn square_m(&self) -> f64 {
        self.square_m
    }

    /// Number of inner corners, `cols * rows`.
    pub fn corner_count(&self) -> usize {
        self.cols * self.rows
    }

    /// The corner's position in the board frame (metres, z = 0).
    pub fn object_point(&self, row: usize, col: usize) -> Point3<f64> {
        Point3::new(col as f64 * self.square_m, row as f64 * self.square_m, 0.0)
    }

    /// All corners in row-major order.
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .map(|(r, c)| self.object_point(r, c))
            .collect()
    }

    /// The board's centre in the board frame.
    pub fn centre(&self) -> Point3<f64> {
        Point3::new(
            (self.cols - 1) as f64 * self.square_m / 2.0,
            (self.rows - 1) as f64 * self.square_m / 2.0,
            0.0,
        )
    }
}

//! [`Coverage`]: where in the reference image the accepted views' corners
//! have landed, as a coarse grid of counts.

use serde::Serialize;

/// Corner counts per cell of a `cols x rows` grid over the image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Coverage {
    /// Grid columns.
    pub cols: usize,
    /// Grid rows.
    pub rows: usize,
    /// Row-major counts.
    pub counts: Vec<u32>,
    #[serde(skip)]
    pending: Vec<usize>,
}

impl Coverage {
    /// An empty grid.
    pub fn new(cols: usize, rows: usize) -> Self {
        Self {
            cols,
            rows,
            counts: vec![0; cols * rows],
            pending: Vec::new(),
        }
    }

    /// Holds the corners of a capture until its verdict.
    pub fn pending(&mut self, corners: &[Option<[f64; 2]>], image_size: [u32; 2]) {
        self.pending.clear();
        let (w, h) = (image_size[0].max(1) as f64, image_size[1].max(1) as f64);
        for [x, y] in corners.iter().flatten() {
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            let c = ((x / w * self.cols as f64).floor() as isize).clamp(0, self.cols as isize - 1);
            let r = ((y / h * self.rows as f64).floor() as isize).clamp(0, self.rows as isize - 1);
            self.pending.push(r as usize * self.cols + c as usize);
        }
    }

    /// The capture was accepted: its corners count.
    pub fn commit(&mut self) {
        for &i in &self.pending {
            self.counts[i] += 1;
        }
        self.pending.clear();
    }

    /// The capture was rejected.
    pub fn discard(&mut self) {
        self.pending.clear();
    }

    /// Fraction of cells with at least one corner.
    pub fn fraction(&self) -> f64 {
        let hit = self.counts.iter().filter(|&&c| c > 0).count();
        hit as f64 / self.counts.len().max(1) as f64
    }

    /// One line per grid row: `#` for covered cells, `.` for empty ones.
    pub fn ascii(&self) -> String {
        self.counts
            .chunks(self.cols)
            .map(|r| {
                r.iter()
                    .map(|&c| if c > 0 { '#' } else { '.' })
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

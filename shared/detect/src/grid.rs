//! Grid growth and labelling.
//!
//! A seed candidate with four edge-aligned neighbours of the right polarity
//! starts a grid; the grid then grows one cell at a time into every empty
//! cell next to it whose position can be predicted from filled neighbours
//! (extrapolation along rows and columns, interpolation, parallelograms). A
//! cell is filled only by a unique candidate of the expected polarity close
//! to the prediction, or by a verified X-corner at the prediction itself.
//! Growth stops at the requested board size plus one, which is how a board
//! larger than requested is told apart.

use std::collections::HashMap as StdHashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Grid cells are small integer pairs: a multiplicative hash is plenty and
/// several times cheaper than SipHash (which showed in profiles).
#[derive(Default)]
pub(crate) struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u32(&mut self, v: u32) {
        self.0 = (self.0.rotate_left(29) ^ v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
    fn write_i32(&mut self, v: i32) {
        self.write_u32(v as u32);
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(29) ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

pub(crate) type HashMap<K, V> = StdHashMap<K, V, BuildHasherDefault<CellHasher>>;

use nalgebra::Vector2;

use crate::candidates::{ring_test, Candidate, SpatialIndex};
use crate::filter::Plane;
use crate::{BoardSize, NotFoundReason};

/// A grown grid: cell (r, c) -> candidate index. Coordinates are relative to
/// the seed and may be negative.
#[derive(Debug, Clone, Default)]
pub(crate) struct Grid {
    pub cells: HashMap<(i32, i32), usize>,
    /// Cells that grew but were removed afterwards (their corner did not
    /// refine to a verified X at full resolution): growth found a corner
    /// there, so a side next to one is no evidence of the board's border.
    pub dropped: Vec<(i32, i32)>,
}

impl Grid {
    fn bounds(&self) -> (i32, i32, i32, i32) {
        let mut b = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
        for &(r, c) in self.cells.keys() {
            b.0 = b.0.min(r);
            b.1 = b.1.max(r);
            b.2 = b.2.min(c);
            b.3 = b.3.max(c);
        }
        b
    }
}

/// Tunables of the growth, in detection-level pixels and radians.
pub(crate) struct GrowParams {
    pub max_dim: usize,
    pub min_dim: usize,
    pub ring_radius: f64,
    pub min_contrast: f32,
}

pub(crate) struct Grower<'a> {
    pub cands: Vec<Candidate>,
    index: SpatialIndex,
    smooth: &'a Plane,
    params: GrowParams,
    pub used: Vec<bool>,
    /// Cells of the grid being grown whose ring test failed, with the
    /// point and radius it failed at (bits).
    ring_failed: HashMap<(i32, i32), [u64; 3]>,
    /// Farthest apart two edge-adjacent corners of a board that fits in
    /// the image can be (detection-level pixels): a seed's neighbours are
    /// searched within this.
    seed_dist: f64,
    /// The candidates in buckets sized for the neighbour searches of seeds,
    /// split by polarity.
    seed_index: SpatialIndex,
    /// Per candidate, once it was asked for: its nearest possible edge
    /// neighbour along `+e0`, `-e0`, `+e1`, `-e1` (distance, index).
    neighbours: std::cell::RefCell<Vec<Option<EdgeNeighbours>>>,
}

/// A candidate's nearest possible edge neighbour (distance, index) along
/// `+e0`, `-e0`, `+e1`, `-e1`.
type EdgeNeighbours = [Option<(f64, u32)>; 4];

const DIR_TOL: f64 = 0.35;
/// Largest |centre offset| (see `candidates::Ring::centre_offset`) of a
/// seed's five corners. Thin lines pass the ring test everywhere (their two
/// crossings of the ring look like two narrow sectors of the line's
/// level), and seeds among them were much of a line-cluttered frame's
/// time; but their centre lies on the line, an offset of about 0.8 (over
/// 0.5 for most), while the corners of the bench's boards found at the
/// finer level stay under 0.4, and most found at the coarser one (all but
/// squares hardly larger than the ring) under 0.1.
pub(crate) const SEED_MAX_CENTRE_OFFSET: f32 = 0.5;
/// Smallest ratio of a seed's distances to its two neighbours along one
/// axis.
const SEED_RATIO: f64 = 0.6;

impl<'a> Grower<'a> {
    pub fn new(cands: Vec<Candidate>, smooth: &'a Plane, params: GrowParams) -> Self {
        let index = SpatialIndex::new(&cands, smooth.w, smooth.h, 16.0);
        // Neighbours of a board that fits in the image are at most this far
        // apart (its shorter side spans the image at most); a tighter
        // search keeps seeding cheap on clutter.
        let seed_dist =
            (smooth.w.max(smooth.h) as f64) / (0.5 * (params.min_dim as f64 + 1.0)).max(3.0);
        let seed_index =
            SpatialIndex::by_polarity(&cands, smooth.w, smooth.h, (seed_dist / 4.0).max(16.0));
        let used = vec![false; cands.len()];
        Self {
            neighbours: std::cell::RefCell::new(vec![None; cands.len()]),
            cands,
            index,
            smooth,
            params,
            used,
            ring_failed: HashMap::default(),
            seed_dist,
            seed_index,
        }
    }

    fn pos(&self, i: usize) -> Vector2<f64> {
        self.cands[i].pos
    }

    /// Candidate `a`'s nearest possible edge neighbour along each of its
    /// four edge directions within `seed_dist`: a candidate `b` at `v` from
    /// `a`, at least 3 px away, within `DIR_TOL` of the direction, of the
    /// opposite polarity and with an edge of its own along `v`. Made when
    /// first asked for (only seeds ask), searching discs of growing radius:
    /// once every direction has a neighbour inside the disc searched, no
    /// candidate outside it can be nearer, so the answer is that of the
    /// whole `seed_dist` disc at a fraction of its cost on clutter and on
    /// boards of small squares. The search also stops when an axis has one
    /// neighbour and the disc already covers where its partner would have
    /// to be for a seed; the missing partner is then reported as none,
    /// which `seed` rejects as it would the far one.
    fn edge_neighbours(&self, a: usize) -> EdgeNeighbours {
        if let Some(n) = self.neighbours.borrow().get(a).copied().flatten() {
            return n;
        }
        let cos_tol = DIR_TOL.cos();
        let ca = &self.cands[a];
        let mut radius = self.seed_dist / 8.0;
        let best = loop {
            let r = radius.min(self.seed_dist);
            let mut best = [None::<(f64, u32)>; 4];
            self.seed_index
                .for_each_near_opposite(&ca.pos, r, &ca.polarity, |b| {
                    let cb = &self.cands[b];
                    if b == a || !ca.opposite_polarity(cb) {
                        return;
                    }
                    let v = cb.pos - ca.pos;
                    // Most candidates of the disc's buckets are outside it:
                    // no square root for them (the margin keeps the test
                    // below the exact one).
                    let d2 = v.norm_squared();
                    if d2 > r * r * (1.0 + 1e-9) {
                        return;
                    }
                    let d = d2.sqrt();
                    if !(3.0..=r).contains(&d)
                        || cb
                            .edges
                            .iter()
                            .map(|e| e.dot(&v).abs() / d)
                            .fold(0.0, f64::max)
                            < cos_tol
                    {
                        return;
                    }
                    // Along +e0, -e0, +e1, -e1 (the same values as dividing
                    // each direction's dot product: negation is exact).
                    let (t0, t1) = (v.dot(&ca.edges[0]) / d, v.dot(&ca.edges[1]) / d);
                    for (k, t) in [t0, -t0, t1, -t1].into_iter().enumerate() {
                        if t >= cos_tol && best[k].is_none_or(|(bd, bj)| (d, b as u32) < (bd, bj)) {
                            best[k] = Some((d, b as u32));
                        }
                    }
                });
            // Seeding needs both neighbours of each axis at distances within
            // a ratio of 0.6 (see `seed`): once one is found, a partner
            // farther than it / 0.6 fails the seed anyway.
            let hopeless = (0..2).any(|axis| {
                let (a, b) = (best[2 * axis], best[2 * axis + 1]);
                match (a, b) {
                    (Some((d, _)), None) | (None, Some((d, _))) => r >= d / SEED_RATIO,
                    _ => false,
                }
            });
            if r >= self.seed_dist || best.iter().all(Option::is_some) || hopeless {
                break best;
            }
            radius *= 2.0;
        };
        if let Some(slot) = self.neighbours.borrow_mut().get_mut(a) {
            *slot = Some(best);
        }
        best
    }

    /// Nearest candidate from `i` along its edge direction `k` (`+e0`,
    /// `-e0`, `+e1`, `-e1`) that could be its edge neighbour.
    fn neighbour_along(&self, i: usize, k: usize) -> Option<usize> {
        self.edge_neighbours(i)[k].map(|(_, j)| j as usize)
    }

    /// Try to start a grid at candidate `seed`.
    pub fn seed(&self, seed: usize) -> Option<Grid> {
        let c = &self.cands[seed];
        let right = self.neighbour_along(seed, 0)?;
        let left = self.neighbour_along(seed, 1)?;
        let down = self.neighbour_along(seed, 2)?;
        let up = self.neighbour_along(seed, 3)?;
        let p = c.pos;
        let ratio_ok = |a: usize, b: usize| {
            let da = (self.pos(a) - p).norm();
            let db = (self.pos(b) - p).norm();
            let r = da / db;
            (SEED_RATIO..=1.0 / SEED_RATIO).contains(&r)
        };
        if !ratio_ok(right, left) || !ratio_ok(down, up) {
            return None;
        }
        // Left and right neighbours on about one line, same for up and down.
        let straight = |a: usize, b: usize| {
            let va = (self.pos(a) - p).normalize();
            let vb = (self.pos(b) - p).normalize();
            va.dot(&vb) < -(0.3f64).cos()
        };
        if !straight(right, left) || !straight(down, up) {
            return None;
        }
        let ids = [seed, right, left, down, up];
        for (k, &a) in ids.iter().enumerate() {
            if ids[k + 1..].contains(&a) {
                return None;
            }
        }
        // All five look like clean X-junctions at their centres (see
        // `SEED_MAX_CENTRE_OFFSET`): a seed on line clutter whose
        // neighbours are points on lines grew grids that were refined at
        // full resolution before they failed. (Growth still takes any
        // candidate.)
        if ids
            .iter()
            .any(|&i| !(self.cands[i].centre_offset.abs() <= SEED_MAX_CENTRE_OFFSET))
        {
            return None;
        }
        let mut g = Grid::default();
        g.cells.insert((0, 0), seed);
        g.cells.insert((0, 1), right);
        g.cells.insert((0, -1), left);
        g.cells.insert((1, 0), down);
        g.cells.insert((-1, 0), up);
        Some(g)
    }

    /// Predict the position of cell (r, c) from its filled neighbours
    /// (see [`predict_cell`]).
    fn predict(&self, g: &Grid, r: i32, c: i32) -> Option<(Vector2<f64>, f64, usize)> {
        predict_cell(|r, c| g.cells.get(&(r, c)).map(|&i| self.pos(i)), r, c)
    }

    /// Fill cell (r, c) if a unique, consistent X-corner sits at its
    /// predicted position. Returns the candidate index.
    fn fill(&mut self, g: &Grid, r: i32, c: i32) -> Option<usize> {
        let (pred, spacing, _n) = self.predict(g, r, c)?;
        let (w, h) = (self.smooth.w as f64, self.smooth.h as f64);
        let m = self.params.ring_radius + 1.0;
        if pred.x < m || pred.y < m || pred.x > w - 1.0 - m || pred.y > h - 1.0 - m {
            return None;
        }
        let tol = 0.3 * spacing;
        // A 4-neighbour that is filled: the new corner has the opposite
        // polarity and an edge towards it.
        let neighbours: Vec<usize> = [(0, 1), (0, -1), (1, 0), (-1, 0)]
            .iter()
            .filter_map(|&(dr, dc)| g.cells.get(&(r + dr, c + dc)).copied())
            .collect();
        let mut best: Option<(f64, usize)> = None;
        let mut second = f64::INFINITY;
        self.index.for_each_near(&pred, 2.5 * tol, |j| {
            let d = (self.cands[j].pos - pred).norm();
            if d > 2.5 * tol {
                return;
            }
            let o = &self.cands[j];
            let consistent = neighbours.iter().all(|&k| {
                let nb = &self.cands[k];
                let v = nb.pos - o.pos;
                nb.opposite_polarity(o) && o.edge_angle_to(&v) < DIR_TOL
            });
            if !consistent {
                return;
            }
            match best {
                Some((bd, _)) if d < bd => {
                    second = bd;
                    best = Some((d, j));
                }
                Some(_) => second = second.min(d),
                None => best = Some((d, j)),
            }
        });
        if let Some((d, j)) = best {
            // Extrapolation at the rim of a distorted, foreshortened board can
            // be off by more than the tolerance; inside the grid's current
            // extent (a hole or a missing grid corner, never growth past an
            // edge, where clutter lives) a candidate alone in a wider radius
            // is still unambiguous.
            let (r0, r1, c0, c1) = g.bounds();
            let inside = (r0..=r1).contains(&r) && (c0..=c1).contains(&c);
            let alone = inside && second > (1.5 * d).max(0.6 * spacing);
            let close = d <= tol && second > 1.5 * d.max(0.15 * spacing);
            if (close || (alone && d <= 1.5 * tol)) && !self.used[j] {
                return Some(j);
            }
            return None;
        }
        // No candidate (a weak or blurred corner below the response
        // threshold): accept a verified X-corner at the prediction when it
        // is well supported.
        // Growth retries failed cells after every round that added one, and
        // the cells just outside the board fail every time: a ring test
        // that failed at the same point and radius fails again, so it is
        // not repeated (that was most of the growth's cost).
        let radius = self.params.ring_radius.min(0.35 * spacing).max(2.0);
        let key = [pred.x.to_bits(), pred.y.to_bits(), radius.to_bits()];
        if self.ring_failed.get(&(r, c)) == Some(&key) {
            return None;
        }
        let Some(ring) = ring_test(
            self.smooth,
            pred.x,
            pred.y,
            radius,
            self.params.min_contrast,
        ) else {
            self.ring_failed.insert((r, c), key);
            return None;
        };
        let probe = Candidate {
            pos: pred,
            edges: ring.edges,
            polarity: ring.polarity,
            strength: 0.0,
            contrast: ring.contrast,
            centre_offset: ring.centre_offset,
        };
        let consistent = neighbours.iter().all(|&k| {
            let nb = &self.cands[k];
            nb.opposite_polarity(&probe) && probe.edge_angle_to(&(nb.pos - pred)) < DIR_TOL
        });
        if !consistent || neighbours.len() < 2 {
            return None;
        }
        self.cands.push(probe);
        self.used.push(false);
        Some(self.cands.len() - 1)
    }

    /// Grow a seeded grid as far as it goes. Fails with
    /// [`NotFoundReason::LargerThanRequested`] when it outgrows the board.
    pub fn grow(&mut self, mut g: Grid) -> Result<Grid, (Grid, NotFoundReason)> {
        for &i in g.cells.values() {
            self.used[i] = true;
        }
        self.ring_failed.clear();
        let limit = self.params.max_dim as i32;
        let mut failed: std::collections::HashSet<(i32, i32), BuildHasherDefault<CellHasher>> =
            Default::default();
        loop {
            let mut added = false;
            let (r0, r1, c0, c1) = g.bounds();
            let mut frontier: Vec<(i32, i32)> = Vec::new();
            for r in r0 - 1..=r1 + 1 {
                for c in c0 - 1..=c1 + 1 {
                    if g.cells.contains_key(&(r, c)) || failed.contains(&(r, c)) {
                        continue;
                    }
                    let filled = [(0, 1), (0, -1), (1, 0), (-1, 0)]
                        .iter()
                        .filter(|&&(dr, dc)| g.cells.contains_key(&(r + dr, c + dc)))
                        .count();
                    if filled > 0 {
                        frontier.push((r, c));
                    }
                }
            }
            for (r, c) in frontier {
                match self.fill(&g, r, c) {
                    Some(j) => {
                        g.cells.insert((r, c), j);
                        self.used[j] = true;
                        added = true;
                        let (r0, r1, c0, c1) = g.bounds();
                        if (r1 - r0 + 1) > limit || (c1 - c0 + 1) > limit {
                            return Err((g, NotFoundReason::LargerThanRequested));
                        }
                    }
                    None => {
                        failed.insert((r, c));
                    }
                }
            }
            if !added {
                break;
            }
            // A cell that failed may succeed once more neighbours exist.
            failed.clear();
        }
        Ok(g)
    }
}

/// Predict the position of cell (r, c) from the filled cells around it
/// (`get`): extrapolation along rows and columns from two cells on one side
/// (quadratic with three), interpolation between two, parallelograms.
/// Returns the mean prediction, the local spacing and the number of
/// independent predictions.
pub(crate) fn predict_cell(
    get: impl Fn(i32, i32) -> Option<Vector2<f64>>,
    r: i32,
    c: i32,
) -> Option<(Vector2<f64>, f64, usize)> {
    let mut sum = Vector2::zeros();
    let mut n = 0usize;
    let mut spacing = 0.0;
    let mut add = |p: Vector2<f64>, step: f64| {
        sum += p;
        n += 1;
        spacing += step;
    };
    for (dr, dc) in [(0, 1), (0, -1), (1, 0), (-1, 0)] {
        if let (Some(a), Some(b)) = (get(r + dr, c + dc), get(r + 2 * dr, c + 2 * dc)) {
            let p = match get(r + 3 * dr, c + 3 * dc) {
                Some(z) => 3.0 * a - 3.0 * b + z,
                None => 2.0 * a - b,
            };
            add(p, (a - b).norm());
        }
    }
    for (dr, dc) in [(0, 1), (1, 0)] {
        if let (Some(a), Some(b)) = (get(r + dr, c + dc), get(r - dr, c - dc)) {
            add(0.5 * (a + b), 0.5 * (a - b).norm());
        }
    }
    for (dr, dc) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
        if let (Some(a), Some(b), Some(d)) = (get(r + dr, c), get(r, c + dc), get(r + dr, c + dc)) {
            add(a + b - d, 0.5 * ((a - d).norm() + (b - d).norm()));
        }
    }
    if n == 0 {
        return None;
    }
    Some((sum / n as f64, spacing / n as f64, n))
}

/// A labelled corner at the detection level.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Labelled {
    pub row: usize,
    pub col: usize,
    pub cand: usize,
}

/// Offset of the first grid line along one axis, from border evidence.
fn axis_offset(n: usize, full: usize, lo: Side, hi: Side) -> Option<usize> {
    if n > full {
        return None;
    }
    if n == full {
        return Some(0);
    }
    match (lo, hi) {
        (Side::Border, Side::OutOfImage) => Some(0),
        (Side::OutOfImage, Side::Border) => Some(full - n),
        _ => None,
    }
}

/// What lies beyond one side of a grown grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The next line would be inside the image, where growth found nothing:
    /// the board ends here.
    Border,
    /// The next line is beyond the image edge: the board may go on.
    OutOfImage,
    /// Too close to the image edge to test: nothing can be concluded.
    Unknown,
}

/// Border evidence of a grown grid's four sides: top (its first row),
/// bottom, left (its first column), right.
pub(crate) fn sides(grower: &Grower<'_>, g: &Grid) -> [Side; 4] {
    let (r0, r1, c0, c1) = g.bounds();
    let smooth = grower.smooth;
    let pos = |r: i32, c: i32| g.cells.get(&(r, c)).map(|&i| grower.cands[i].pos);
    let m = grower.params.ring_radius;
    let inside = |p: Vector2<f64>| {
        p.x >= m && p.y >= m && p.x <= smooth.w as f64 - 1.0 - m && p.y <= smooth.h as f64 - 1.0 - m
    };
    // Border evidence: a side is a board border when some prediction of the
    // next line falls inside the image, where growth could test it and found
    // nothing; it is cut by the image when every prediction is beyond the
    // image edge. Predictions in the untestable strip along the edge decide
    // nothing (a corner may sit there unseen).
    let side_border = |fixed_is_row: bool, at: i32, inward: i32| {
        let (mut testable, mut beyond, mut strip) = (0, 0, 0);
        let range = if fixed_is_row { c0..=c1 } else { r0..=r1 };
        // A corner grew on the next line and was dropped after refinement:
        // the board goes on past this side, whatever the image shows there.
        let next = |k: i32| {
            if fixed_is_row {
                (at - inward, k)
            } else {
                (k, at - inward)
            }
        };
        if range.clone().any(|k| g.dropped.contains(&next(k))) {
            return Side::Unknown;
        }
        for k in range {
            let (a, b) = if fixed_is_row {
                (pos(at, k), pos(at + inward, k))
            } else {
                (pos(k, at), pos(k, at + inward))
            };
            if let (Some(a), Some(b)) = (a, b) {
                let p = 2.0 * a - b;
                // Testable only where a corner would have been grown *and*
                // refined: a full-resolution window of about a square must
                // fit, so the strip within one spacing of the edge decides
                // nothing.
                let step = (a - b).norm();
                let deep = p.x >= step
                    && p.y >= step
                    && p.x <= smooth.w as f64 - 1.0 - step
                    && p.y <= smooth.h as f64 - 1.0 - step;
                if inside(p) && deep {
                    testable += 1;
                } else if p.x < 0.0
                    || p.y < 0.0
                    || p.x > smooth.w as f64 - 1.0
                    || p.y > smooth.h as f64 - 1.0
                {
                    beyond += 1;
                } else {
                    strip += 1;
                }
            }
        }
        if testable > 0 {
            Side::Border
        } else if beyond > 0 && strip == 0 {
            Side::OutOfImage
        } else {
            Side::Unknown
        }
    };
    [
        side_border(true, r0, 1),
        side_border(true, r1, -1),
        side_border(false, c0, 1),
        side_border(false, c1, -1),
    ]
}

/// Label a grown grid with board (row, col), or say why it cannot be.
///
/// Rules: the board's column axis is the one with `cols` corners; the
/// labelling is right-handed in the image (col axis x row axis points into
/// the board, as `Board::object_point` wants for a board seen from its
/// front); the 180-degree ambiguity is settled by the square colours when
/// `rows + cols` is odd (the square diagonally outside corner (0, 0) is dark,
/// as in OpenCV's pattern) and otherwise by putting corner (0, 0) towards
/// the image's top-left.
pub(crate) fn label(
    grower: &Grower<'_>,
    g: &Grid,
    board: BoardSize,
) -> Result<Vec<Labelled>, NotFoundReason> {
    let (r0, r1, c0, c1) = g.bounds();
    let nr = (r1 - r0 + 1) as usize;
    let nc = (c1 - c0 + 1) as usize;
    let smooth = grower.smooth;
    let m = grower.params.ring_radius;
    let [top, bottom, left, right] = sides(grower, g);

    let mut options = Vec::new();
    let mut fits_any = false;
    let mut fits = 0;
    for transposed in [false, true] {
        let (full_r, full_c) = if transposed {
            (board.cols, board.rows)
        } else {
            (board.rows, board.cols)
        };
        if nr > full_r || nc > full_c {
            continue;
        }
        fits_any = true;
        fits += 1;
        if let (Some(or), Some(oc)) = (
            axis_offset(nr, full_r, top, bottom),
            axis_offset(nc, full_c, left, right),
        ) {
            options.push((transposed, or, oc));
        }
        if board.rows == board.cols {
            break;
        }
    }
    if !fits_any {
        return Err(NotFoundReason::LargerThanRequested);
    }
    // Which grid axis is the board's column axis must follow from the
    // counts alone: when the visible part would fit either way, border
    // evidence is all that is left, and it is too fragile to stake labels on.
    if options.len() != 1 || fits > 1 {
        return Err(NotFoundReason::Ambiguous);
    }
    let (transposed, off_r, off_c) = options[0];
    let mut labels: Vec<Labelled> = g
        .cells
        .iter()
        .map(|(&(r, c), &cand)| {
            let a = off_r + (r - r0) as usize;
            let b = off_c + (c - c0) as usize;
            let (row, col) = if transposed { (b, a) } else { (a, b) };
            Labelled { row, col, cand }
        })
        .collect();

    let mut lookup: HashMap<(usize, usize), Vector2<f64>> = labels
        .iter()
        .map(|l| ((l.row, l.col), grower.cands[l.cand].pos))
        .collect();
    let flip = |labels: &mut Vec<Labelled>, rows: bool, cols: bool| {
        for l in labels.iter_mut() {
            if rows {
                l.row = board.rows - 1 - l.row;
            }
            if cols {
                l.col = board.cols - 1 - l.col;
            }
        }
    };
    let rebuild = |labels: &Vec<Labelled>| -> HashMap<(usize, usize), Vector2<f64>> {
        labels
            .iter()
            .map(|l| ((l.row, l.col), grower.cands[l.cand].pos))
            .collect()
    };
    // A square board cannot tell its axes apart by their lengths: the
    // column axis is the one closer to the image's x axis.
    if board.rows == board.cols {
        let (u, v) = grid_axes(&lookup);
        if v.x.abs() > u.x.abs() {
            for l in labels.iter_mut() {
                std::mem::swap(&mut l.row, &mut l.col);
            }
            lookup = rebuild(&labels);
        }
    }
    let (u, v) = grid_axes(&lookup);
    if u.x * v.y - u.y * v.x < 0.0 {
        flip(&mut labels, false, true);
        lookup = rebuild(&labels);
    }
    // Square centre levels, expected dark where row + col is even.
    let squares = |lookup: &HashMap<(usize, usize), Vector2<f64>>| {
        let mut out: HashMap<(usize, usize), f32> = HashMap::default();
        for (&(r, c), p) in lookup {
            if let (Some(a), Some(b), Some(d)) = (
                lookup.get(&(r, c + 1)),
                lookup.get(&(r + 1, c)),
                lookup.get(&(r + 1, c + 1)),
            ) {
                let centre = 0.25 * (p + a + b + d);
                out.insert((r, c), smooth.sample(centre.x, centre.y));
            }
        }
        out
    };
    let mut sq = squares(&lookup);
    if sq.is_empty() {
        return Err(NotFoundReason::Ambiguous);
    }
    let (mut dark_sum, mut dark_n, mut light_sum, mut light_n) = (0f64, 0f64, 0f64, 0f64);
    for (&(r, c), &val) in &sq {
        if (r + c) % 2 == 0 {
            dark_sum += val as f64;
            dark_n += 1.0;
        } else {
            light_sum += val as f64;
            light_n += 1.0;
        }
    }
    let colour_says_flip = dark_n > 0.0 && light_n > 0.0 && dark_sum / dark_n > light_sum / light_n;
    if (board.rows + board.cols) % 2 == 1 {
        if colour_says_flip || dark_n == 0.0 || light_n == 0.0 {
            if !(dark_n > 0.0 && light_n > 0.0) {
                return Err(NotFoundReason::Ambiguous);
            }
            flip(&mut labels, true, true);
            lookup = rebuild(&labels);
            sq = squares(&lookup);
        }
    } else {
        let (u, v) = grid_axes(&lookup);
        if (u + v).dot(&Vector2::new(1.0, 1.0)) < 0.0 {
            flip(&mut labels, true, true);
            lookup = rebuild(&labels);
            sq = squares(&lookup);
        }
    }
    // Every square must differ from its side neighbours the right way.
    let mean_contrast = labels
        .iter()
        .map(|l| grower.cands[l.cand].contrast)
        .sum::<f32>()
        / labels.len().max(1) as f32;
    let dark_is_even = (board.rows + board.cols) % 2 == 1 || {
        let (mut e, mut ne, mut o, mut no) = (0f64, 0f64, 0f64, 0f64);
        for (&(r, c), &val) in &sq {
            if (r + c) % 2 == 0 {
                e += val as f64;
                ne += 1.0;
            } else {
                o += val as f64;
                no += 1.0;
            }
        }
        ne == 0.0 || no == 0.0 || e / ne < o / no
    };
    for (&(r, c), &val) in &sq {
        let is_dark = ((r + c) % 2 == 0) == dark_is_even;
        for (nr_, nc_) in [(r, c + 1), (r + 1, c)] {
            if let Some(&nv) = sq.get(&(nr_, nc_)) {
                let (d, l) = if is_dark { (val, nv) } else { (nv, val) };
                let min_gap = (0.2 * mean_contrast).max(2.0);
                if l - d < min_gap {
                    return Err(NotFoundReason::Inconsistent);
                }
            }
        }
    }
    // Between two edge-adjacent corners lies an edge, never another corner.
    for (&(r, c), p) in &lookup {
        for q in [lookup.get(&(r, c + 1)), lookup.get(&(r + 1, c))]
            .into_iter()
            .flatten()
        {
            let mid = 0.5 * (p + q);
            let rr = (0.3 * (q - p).norm()).clamp(2.0, m);
            if ring_test(smooth, mid.x, mid.y, rr, grower.params.min_contrast).is_some() {
                return Err(NotFoundReason::Inconsistent);
            }
        }
    }
    Ok(labels)
}

/// A grown grid that [`label`] refused as ambiguous, in the canonical form
/// of [`crate::UnlabelledGrid`]: grid-local coordinates right-handed in the
/// image (`col` along u, `row` along v, `u x v > 0`) and fitting the board
/// untransposed (`rows <= board.rows`, `cols <= board.cols`), the border
/// evidence of its sides in that frame, and which squares are dark. It
/// passes the same square-colour and edge checks a labelled grid does.
/// `None` when the grid cannot be put in that form or fails the checks.
pub(crate) fn unlabelled(
    grower: &Grower<'_>,
    g: &Grid,
    board: BoardSize,
    refined: &HashMap<(i32, i32), crate::refine::Refined>,
) -> Option<crate::UnlabelledGrid> {
    let (r0, r1, c0, c1) = g.bounds();
    let (mut nr, mut nc) = ((r1 - r0 + 1) as usize, (c1 - c0 + 1) as usize);
    let mut sides = sides(grower, g);
    // Local cell -> (grid cell, candidate).
    let mut cells: Vec<((usize, usize), (i32, i32), usize)> = g
        .cells
        .iter()
        .map(|(&(r, c), &i)| (((r - r0) as usize, (c - c0) as usize), (r, c), i))
        .collect();
    let smooth = grower.smooth;
    let pos_of = |cells: &Vec<((usize, usize), (i32, i32), usize)>| -> HashMap<(usize, usize), Vector2<f64>> {
        cells
            .iter()
            .map(|&(k, _, i)| (k, grower.cands[i].pos))
            .collect()
    };
    let (u, v) = grid_axes(&pos_of(&cells));
    if u.x * v.y - u.y * v.x < 0.0 {
        // Mirror the columns: right-handed, as a board seen from its front.
        for (k, _, _) in cells.iter_mut() {
            k.1 = nc - 1 - k.1;
        }
        sides.swap(2, 3);
    }
    if nr > board.rows() || nc > board.cols() {
        // A quarter turn (keeps the handedness): (r, c) -> (c, nr - 1 - r);
        // the new top was the left side, the new left the bottom.
        for (k, _, _) in cells.iter_mut() {
            *k = (k.1, nr - 1 - k.0);
        }
        let [top, bottom, left, right] = sides;
        sides = [left, right, bottom, top];
        std::mem::swap(&mut nr, &mut nc);
    }
    if nr > board.rows() || nc > board.cols() {
        return None;
    }
    let lookup = pos_of(&cells);
    // Square centre levels, and which parity is dark.
    let mut sq: HashMap<(usize, usize), f32> = HashMap::default();
    for (&(r, c), p) in &lookup {
        if let (Some(a), Some(b), Some(d)) = (
            lookup.get(&(r, c + 1)),
            lookup.get(&(r + 1, c)),
            lookup.get(&(r + 1, c + 1)),
        ) {
            let centre = 0.25 * (p + a + b + d);
            sq.insert((r, c), smooth.sample(centre.x, centre.y));
        }
    }
    let (mut e, mut ne, mut o, mut no) = (0f64, 0f64, 0f64, 0f64);
    for (&(r, c), &val) in &sq {
        if (r + c) % 2 == 0 {
            e += val as f64;
            ne += 1.0;
        } else {
            o += val as f64;
            no += 1.0;
        }
    }
    if ne == 0.0 || no == 0.0 {
        return None;
    }
    let dark_even = e / ne < o / no;
    let mean_contrast = cells
        .iter()
        .map(|&(_, _, i)| grower.cands[i].contrast)
        .sum::<f32>()
        / cells.len().max(1) as f32;
    for (&(r, c), &val) in &sq {
        let is_dark = ((r + c) % 2 == 0) == dark_even;
        for k in [(r, c + 1), (r + 1, c)] {
            if let Some(&nv) = sq.get(&k) {
                let (d, l) = if is_dark { (val, nv) } else { (nv, val) };
                if l - d < (0.2 * mean_contrast).max(2.0) {
                    return None;
                }
            }
        }
    }
    let m = grower.params.ring_radius;
    for (&(r, c), p) in &lookup {
        for q in [lookup.get(&(r, c + 1)), lookup.get(&(r + 1, c))]
            .into_iter()
            .flatten()
        {
            let mid = 0.5 * (p + q);
            let rr = (0.3 * (q - p).norm()).clamp(2.0, m);
            if ring_test(smooth, mid.x, mid.y, rr, grower.params.min_contrast).is_some() {
                return None;
            }
        }
    }
    // Refined positions; rows and columns must be smooth (the rule of a
    // labelled board's corners).
    let full: HashMap<(usize, usize), crate::refine::Refined> = cells
        .iter()
        .filter_map(|&(k, cell, _)| refined.get(&cell).map(|f| (k, *f)))
        .collect();
    let mut corners = Vec::new();
    for r in 0..nr {
        for c in 0..nc {
            let Some(f) = full.get(&(r, c)) else { continue };
            let p = f.pos;
            let mut smooth_ok = true;
            for (dr, dc) in [(0usize, 1usize), (1, 0)] {
                if r < dr || c < dc {
                    continue;
                }
                if let (Some(a), Some(b)) =
                    (full.get(&(r - dr, c - dc)), full.get(&(r + dr, c + dc)))
                {
                    let dev = (a.pos + b.pos - 2.0 * p).norm();
                    if dev > 0.2 * 0.5 * (b.pos - a.pos).norm() {
                        smooth_ok = false;
                    }
                }
            }
            if smooth_ok {
                corners.push(crate::Corner {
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
    Some(crate::UnlabelledGrid {
        rows: nr,
        cols: nc,
        corners,
        dark_even,
        sides: sides.map(crate::GridSide::from),
        sharpness: None,
    })
}

/// The summed column step (`(r, c) -> (r, c + 1)`) and row step (`(r, c)
/// -> (r + 1, c)`) over a grid's cells: its axes in the image, whose cross
/// product's sign is the grid's handedness.
fn grid_axes(lookup: &HashMap<(usize, usize), Vector2<f64>>) -> (Vector2<f64>, Vector2<f64>) {
    let (mut u, mut v) = (Vector2::zeros(), Vector2::zeros());
    for (&(r, c), p) in lookup {
        if let Some(q) = lookup.get(&(r, c + 1)) {
            u += q - p;
        }
        if let Some(q) = lookup.get(&(r + 1, c)) {
            v += q - p;
        }
    }
    (u, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of `rows x cols` lattice points 20 px apart from (40, 40) in
    /// a 300x300 plane (room for further lines on every side).
    fn lattice(rows: i32, cols: i32) -> (Plane, Vec<Candidate>, Grid) {
        let plane = Plane::new(300, 300);
        let mut cands = Vec::new();
        let mut g = Grid::default();
        for r in 0..rows {
            for c in 0..cols {
                let even = (r + c) % 2 == 0;
                cands.push(Candidate {
                    pos: Vector2::new(40.0 + 20.0 * c as f64, 40.0 + 20.0 * r as f64),
                    edges: [Vector2::x(), Vector2::y()],
                    polarity: if even { Vector2::x() } else { -Vector2::x() },
                    strength: 1.0,
                    contrast: 100.0,
                    centre_offset: 0.0,
                });
                g.cells.insert((r, c), cands.len() - 1);
            }
        }
        (plane, cands, g)
    }

    fn params() -> GrowParams {
        GrowParams {
            max_dim: 9,
            min_dim: 6,
            ring_radius: 3.5,
            min_contrast: 10.0,
        }
    }

    /// A line removed after refinement is no border: with the bottom row
    /// of a 6x9 grid dropped, the 5x9 rest would otherwise look bordered
    /// below (its next line is inside the image, with nothing in the grid).
    #[test]
    fn a_dropped_line_is_no_border() {
        let (plane, cands, mut g) = lattice(6, 9);
        let grower = Grower::new(cands, &plane, params());
        g.dropped = (0..9).map(|c| (5, c)).collect();
        g.cells.retain(|&(r, _), _| r < 5);
        let [top, bottom, left, right] = sides(&grower, &g);
        assert_eq!(top, Side::Border);
        assert_eq!(bottom, Side::Unknown);
        assert_eq!((left, right), (Side::Border, Side::Border));
        // The same grid as grown, without the dropped row: bordered below.
        g.dropped.clear();
        assert_eq!(sides(&grower, &g)[1], Side::Border);
        // One dropped corner on the next line is enough.
        g.dropped = vec![(5, 4)];
        assert_eq!(sides(&grower, &g)[1], Side::Unknown);
    }
}

//! Board lines: a labelled corner whose own refinement was starved of
//! pixels is relocated at the crossing of its row and its column, each
//! fitted through all of that line's corners.
//!
//! A corner's own refinement sees only the four squares around it; on the
//! thin rhombi of a steep view its window is cut shorter than the blur
//! asks for (see `refine_cell`), a few hundred noisy pixels, and the two
//! edges it intersects are nearly parallel, so the noise across them is
//! amplified along the corner's bisector. A board line, though, is one
//! straight line on the board: in the image it is a straight line under
//! perspective, bent into a low-curvature curve by the lens. Fitted through
//! all corners of the row (a polynomial offset from the chord through its
//! ends: a cubic from 7 corners, else a parabola), it averages their
//! noise; where a row's curve and a column's curve cross is the corner,
//! located from every corner on both lines.
//!
//! Only corners whose window was cut short are relocated (the caller's
//! `thin` mask): on exact corners the curves are off by up to about 0.03
//! px where the lens bends lines strongly (unit test below), which is
//! nothing against a starved corner's noise but as much as a well-refined
//! corner's whole error (relocating every corner made the clean and real
//! images worse). Where the model does not hold the corner keeps its own
//! position: each line is fitted robustly (a corner whose studentized
//! residual is far above the line's robust scale takes no part in it, and
//! is relocated from the others), and it is used only when at least 5
//! corners remain and their residual RMS is within twice the corners'
//! median estimated noise (the line *holds*). A corner moves only when both
//! its row and its column hold, and never further than a fraction of the
//! spacing to its nearest neighbour. The labels are never touched: this
//! runs after labelling, on labelled corners.

use nalgebra::{DMatrix, DVector, Vector2};

/// Fewest corners a line is fitted through (the curve has up to four
/// parameters; a fit that cannot see its own misfit is never used).
const MIN_LINE_CORNERS: usize = 5;
/// Studentized residuals beyond this many robust scales drop a corner
/// from its line's fit (a corner this far off is what the fit is for: it
/// is relocated from the others).
const OUTLIER_SCALES: f64 = 3.5;
/// A line holds when the RMS residual of the corners it keeps is at most
/// this many times their typical estimated noise (`sigma_px`), i.e. the
/// misfit of the curve is well below the corners' own noise.
const HOLD_NOISE_RATIO: f64 = 2.0;
/// ... or at most this (px): a floor for near-perfect corners, whose
/// estimated noise can be far below the fit's rounding.
const HOLD_FLOOR_PX: f64 = 0.01;
/// Farthest a corner may move, as a fraction of the distance to its
/// nearest neighbour: beyond it, the line fit and the corner disagree by
/// more than any noise the fit is meant to remove, and the corner stays.
const MAX_MOVE_SPACING: f64 = 0.15;

/// A fitted board line: points `o + t d + s n` with `s = poly(t / scale)`.
#[derive(Debug, Clone)]
struct Curve {
    o: Vector2<f64>,
    d: Vector2<f64>,
    n: Vector2<f64>,
    scale: f64,
    coef: Vec<f64>,
}

impl Curve {
    fn offset(&self, t: f64) -> (f64, f64) {
        let u = t / self.scale;
        let (mut v, mut dv) = (0.0, 0.0);
        for &c in self.coef.iter().rev() {
            dv = dv * u + v;
            v = v * u + c;
        }
        (v, dv / self.scale)
    }

    /// Signed distance-like residual of `p` (offset minus the curve's) and
    /// its gradient in `p`.
    fn residual(&self, p: Vector2<f64>) -> (f64, Vector2<f64>) {
        let q = p - self.o;
        let (t, s) = (q.dot(&self.d), q.dot(&self.n));
        let (f, df) = self.offset(t);
        (s - f, self.n - df * self.d)
    }
}

/// Polynomial degree for a line of `n` corners: a cubic (the image of a
/// straight line under radial distortion bends both ways near the image's
/// corners) when there are enough corners to see its misfit, else a
/// parabola.
fn degree(n: usize) -> usize {
    if n >= 7 {
        3
    } else {
        2
    }
}

/// Fit one line through `pts` (position, estimated noise), robustly;
/// `None` when it does not hold.
fn fit_line(pts: &[(Vector2<f64>, f64)]) -> Option<Curve> {
    if pts.len() < MIN_LINE_CORNERS {
        return None;
    }
    let (a, b) = (pts[0].0, pts[pts.len() - 1].0);
    let chord = b - a;
    let len = chord.norm();
    if !(len > 0.0) {
        return None;
    }
    let d = chord / len;
    let n = Vector2::new(-d.y, d.x);
    let o = a;
    let scale = len;
    let ts: Vec<(f64, f64)> = pts
        .iter()
        .map(|(p, _)| ((p - o).dot(&d), (p - o).dot(&n)))
        .collect();
    let powers = |u: f64, p: usize| {
        let mut row = DVector::<f64>::zeros(p);
        let mut v = 1.0;
        for k in 0..p {
            row[k] = v;
            v *= u;
        }
        row
    };
    let mut keep = vec![true; pts.len()];
    for _round in 0..4 {
        let idx: Vec<usize> = (0..pts.len()).filter(|&i| keep[i]).collect();
        let m = idx.len();
        let deg = degree(m);
        let p = deg + 1;
        if m < MIN_LINE_CORNERS || m < p + 2 {
            return None;
        }
        let mut design = DMatrix::<f64>::zeros(m, p);
        let mut rhs = DVector::<f64>::zeros(m);
        for (row, &i) in idx.iter().enumerate() {
            design.set_row(row, &powers(ts[i].0 / scale, p).transpose());
            rhs[row] = ts[i].1;
        }
        let inv = (design.transpose() * &design).try_inverse()?;
        let c = &inv * (design.transpose() * &rhs);
        // Every corner's residual in units of its own spread under the fit
        // (kept: `1 - h` of the noise's variance, with `h` its leverage;
        // left out: `1 + h`, a prediction's): the ends of a line, where
        // the curve is least pinned, are judged as fairly as the middle.
        let mut resid = vec![0.0; pts.len()];
        let mut stud = vec![0.0; pts.len()];
        for i in 0..pts.len() {
            let row = powers(ts[i].0 / scale, p);
            let r = ts[i].1 - row.dot(&c);
            let h = (row.transpose() * &inv * &row)[(0, 0)];
            let f = if keep[i] {
                (1.0 - h).max(1e-3)
            } else {
                1.0 + h
            };
            resid[i] = r;
            stud[i] = r / f.sqrt();
        }
        // Robust scale of the kept corners' residuals, never below their
        // own typical noise (a near-exact fit must not make ordinary noise
        // look like an outlier).
        let mut abs: Vec<f64> = idx.iter().map(|&i| stud[i].abs()).collect();
        abs.sort_by(f64::total_cmp);
        let mut noise: Vec<f64> = idx.iter().map(|&i| pts[i].1).collect();
        noise.sort_by(f64::total_cmp);
        let typical = noise[noise.len() / 2];
        let robust = (1.4826 * abs[abs.len() / 2]).max(typical).max(1e-3);
        let next: Vec<bool> = (0..pts.len())
            .map(|i| stud[i].abs() <= OUTLIER_SCALES * robust)
            .collect();
        if next == keep {
            // Converged: does the line hold?
            let rss: f64 = idx.iter().map(|&i| resid[i] * resid[i]).sum();
            let rms = (rss / (m - p) as f64).sqrt();
            let holds = rms <= (HOLD_NOISE_RATIO * typical).max(HOLD_FLOOR_PX);
            return holds.then(|| Curve {
                o,
                d,
                n,
                scale,
                coef: c.iter().copied().collect(),
            });
        }
        keep = next;
    }
    None
}

/// Where curves `a` and `b` cross, by Newton's method from `start`; `None`
/// when they do not cross there (nearly parallel, or no convergence).
fn cross(a: &Curve, b: &Curve, start: Vector2<f64>) -> Option<Vector2<f64>> {
    let mut x = start;
    for _ in 0..8 {
        let (fa, ga) = a.residual(x);
        let (fb, gb) = b.residual(x);
        let det = ga.x * gb.y - ga.y * gb.x;
        if !(det.abs() > 1e-6) {
            return None;
        }
        let step = Vector2::new(fa * gb.y - fb * ga.y, ga.x * fb - gb.x * fa) / det;
        x -= step;
        if step.norm() < 1e-9 {
            return Some(x);
        }
    }
    let (fa, _) = a.residual(x);
    let (fb, _) = b.residual(x);
    (fa.abs() < 1e-6 && fb.abs() < 1e-6).then_some(x)
}

/// Relocate the corners of a labelled board (`pos[r * cols + c]`, with
/// their estimated noise `sigma`) at the crossings of their fitted row and
/// column (see the module docs); corners whose lines do not hold stay.
pub(crate) fn relocate(
    pos: &mut [Option<Vector2<f64>>],
    sigma: &[f64],
    thin: &[bool],
    rows: usize,
    cols: usize,
) {
    let at = |r: usize, c: usize| r * cols + c;
    let line = |cells: Vec<usize>, pos: &[Option<Vector2<f64>>]| -> Option<Curve> {
        let pts: Vec<(Vector2<f64>, f64)> = cells
            .iter()
            .filter_map(|&k| pos[k].map(|p| (p, sigma[k])))
            .collect();
        fit_line(&pts)
    };
    let row_curves: Vec<Option<Curve>> = (0..rows)
        .map(|r| line((0..cols).map(|c| at(r, c)).collect(), pos))
        .collect();
    let col_curves: Vec<Option<Curve>> = (0..cols)
        .map(|c| line((0..rows).map(|r| at(r, c)).collect(), pos))
        .collect();
    let orig = pos.to_vec();
    for r in 0..rows {
        for c in 0..cols {
            let Some(p) = orig[at(r, c)] else { continue };
            if !thin[at(r, c)] {
                continue;
            }
            let (Some(rc), Some(cc)) = (&row_curves[r], &col_curves[c]) else {
                continue;
            };
            // The nearest neighbour's distance bounds the move.
            let spacing = [(0i64, 1i64), (0, -1), (1, 0), (-1, 0)]
                .iter()
                .filter_map(|&(dr, dc)| {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                        return None;
                    }
                    orig[at(rr as usize, cc as usize)].map(|q| (q - p).norm())
                })
                .fold(f64::INFINITY, f64::min);
            if !spacing.is_finite() {
                continue;
            }
            if let Some(x) = cross(rc, cc, p) {
                if (x - p).norm() <= MAX_MOVE_SPACING * spacing {
                    pos[at(r, c)] = Some(x);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_math::synth;

    /// True corners of a posed board (`None` outside the image).
    fn truth(
        camera: &rigcal_math::Camera,
        board: &rigcal_math::Board,
        pose: &nalgebra::Isometry3<f64>,
        w: f64,
        h: f64,
    ) -> Vec<Option<Vector2<f64>>> {
        let mut out = Vec::new();
        for r in 0..board.rows() {
            for c in 0..board.cols() {
                let p = pose * board.object_point(r, c);
                out.push(
                    camera
                        .project(&p.coords)
                        .filter(|q| q.x >= 0.0 && q.y >= 0.0 && q.x < w && q.y < h),
                );
            }
        }
        out
    }

    /// On exact corners of strongly distorted boards (the fuzz tests'
    /// cameras: k1 down to -0.3 on 480x360), lines that hold against a
    /// noise of 0.01 px move no corner by more than three times that.
    #[test]
    fn model_error_on_true_corners() {
        let mut worst = 0.0f64;
        let mut moved = 0;
        for i in 0..300u64 {
            let cols = 3 + (i % 8) as usize;
            let rows = 3 + (i % 6) as usize;
            let board = rigcal_math::Board::new(cols, rows, 0.02).unwrap();
            let k1 = -0.3 + 0.35 * ((i * 37) % 100) as f64 / 100.0;
            let f = 300.0 + 3.0 * ((i * 53) % 100) as f64;
            let camera = rigcal_math::Camera::brown5(f, f, 239.5, 179.5, [k1, 0.0, 0.0, 0.0, 0.0]);
            let spec = synth::PoseSpec {
                max_tilt_deg: 55.0,
                distance_m: (0.2, 0.6),
                max_roll_deg: 180.0,
                margin_px: -60.0,
                ..Default::default()
            };
            let pose =
                synth::board_poses(&mut synth::rng(i), &camera, [480, 360], &board, &spec, 1)
                    .unwrap()[0];
            let t = truth(&camera, &board, &pose, 480.0, 360.0);
            let mut p = t.clone();
            relocate(
                &mut p,
                &vec![0.01; t.len()],
                &vec![true; t.len()],
                rows,
                cols,
            );
            for (a, b) in t.iter().zip(&p) {
                if let (Some(a), Some(b)) = (a, b) {
                    let e = (a - b).norm();
                    if e > 0.0 {
                        moved += 1;
                    }
                    worst = worst.max(e);
                }
            }
        }
        assert!(moved > 1000, "the lines held for only {moved} corners");
        assert!(worst < 3.0 * 0.01, "worst {worst}");
    }
}

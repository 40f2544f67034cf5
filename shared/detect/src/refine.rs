//! Sub-pixel refinement and the sharpness measure, at full resolution.
//!
//! Two stages, both on the gradients of a lightly smoothed patch:
//!
//! 1. Gradient orthogonality (the idea behind OpenCV's `cornerSubPix`): an
//!    edge pixel's gradient is perpendicular to the line from the corner to
//!    it, so the corner `q` solves `sum w g g^T (q - p) = 0`. The weight has
//!    a smooth hole at the centre the size of the measured blur: there the
//!    gradients of a blurred X-junction are not perpendicular to the lines
//!    through the corner, and that saddle region alone makes the fixed point
//!    unstable (it maps `q -> 2 q`), which would amplify noise. This stage
//!    seeds the next one and gives the uncertainty.
//! 2. Two-line fit: the pixels of each edge's blur band (gradient along the
//!    edge's normal, away from the other edge) give that edge as the
//!    `|g|^2`-weighted centroid line, and the corner is where the two lines
//!    cross. Unlike stage 1, whose per-pixel residual grows with the distance
//!    to the corner, a band centroid uses far pixels at full value: on a
//!    blurred, noisy image this is several times more precise.
//!
//! The window follows the local square size (at most 0.6 of the distance to
//! the nearest neighbour corner, so it never reaches another corner and
//! stays within the four squares around this one) and the blur (a blurred
//! edge needs a longer stretch to be located), and it is recentred on every
//! iteration so it stays symmetric about the estimate: by the point symmetry
//! of a blurred X-junction, that keeps both stages unbiased.

use nalgebra::{Matrix2, Vector2};

use crate::image::GrayImage;

/// A refined corner.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Refined {
    pub pos: Vector2<f64>,
    /// Standard deviation of the position estimated from the residuals
    /// (sandwich estimator), in pixels.
    pub sigma_px: f64,
}

/// One pixel of the refinement window.
#[derive(Debug, Clone, Copy)]
struct Px {
    p: Vector2<f64>,
    g: Vector2<f64>,
    m2: f64,
    /// `g / |g|`.
    gu: Vector2<f64>,
}

/// Refine a corner near `init`.
///
/// `radius` is the line-fit window radius, `max_shift` how far the result
/// may be from `init`, `smooth_sigma` the patch blur before gradients and
/// `blur` the total edge blur (image blur and smoothing) in pixels. `None`
/// when the window does not fit in the image, the structure is not a corner
/// or the estimate wanders off.
pub(crate) fn refine_corner(
    img: &GrayImage<'_>,
    init: Vector2<f64>,
    radius: f64,
    max_shift: f64,
    smooth_sigma: f64,
    blur: f64,
) -> Option<Refined> {
    if !(init.x.is_finite() && init.y.is_finite() && radius.is_finite() && radius > 1.0) {
        return None;
    }
    let (w, h) = (img.width() as i64, img.height() as i64);
    let ri = (radius + max_shift).ceil() as i64 + 1;
    let (cx, cy) = (init.x.round() as i64, init.y.round() as i64);
    let kr = (2.0 * smooth_sigma).ceil().max(1.0) as i64;
    let pad = kr + 1;
    if cx - ri - pad < 0 || cy - ri - pad < 0 || cx + ri + pad > w - 1 || cy + ri + pad > h - 1 {
        return None;
    }
    let pixels = window_gradients(img, cx, cy, ri, kr, smooth_sigma, init, radius + max_shift);
    if pixels.len() < 8 {
        return None;
    }
    let ro = radius.min((3.0 * blur).max(6.0));
    let hole = (2.0 * blur * blur).max(1e-9);
    let weight = |d2: f64, r2: f64| {
        let t = 1.0 - d2 / r2;
        t * t * (d2 / (d2 + hole))
    };
    // The line fit starts from the grid's estimate (good to a pixel or two,
    // well inside its capture range); stage 1 is the fallback when it fails.
    let q = match fit_lines(&pixels, init, radius, blur) {
        // An L or T junction is no chessboard corner, however well it fits.
        Some((_, false)) => return None,
        Some((lines, true)) if (lines - init).norm() <= max_shift => lines,
        _ => {
            let mut q = init;
            let mut converged = false;
            for _ in 0..10 {
                let r2 = ro * ro;
                let mut a = Matrix2::<f64>::zeros();
                let mut b = Vector2::<f64>::zeros();
                for px in &pixels {
                    let d2 = (px.p - q).norm_squared();
                    if d2 >= r2 {
                        continue;
                    }
                    let ggt = px.g * px.g.transpose() * weight(d2, r2);
                    a += ggt;
                    b += ggt * px.p;
                }
                let (det, tr) = (a.determinant(), a.trace());
                // Both edge directions must be present: a near-singular
                // system is an edge or a flat area, not a corner.
                if !(det > 1e-6 * tr * tr) {
                    return None;
                }
                let next = a.try_inverse()? * b;
                if !(next.x.is_finite() && next.y.is_finite()) || (next - init).norm() > max_shift {
                    return None;
                }
                let step = (next - q).norm();
                q = next;
                if step < 1e-3 {
                    converged = true;
                    break;
                }
            }
            if !converged {
                return None;
            }
            q
        }
    };
    // Uncertainty: sandwich estimator with the stage-1 residuals g . (q - p).
    let r2 = ro * ro;
    let mut a = Matrix2::<f64>::zeros();
    let mut m = Matrix2::<f64>::zeros();
    for px in &pixels {
        let dq = px.p - q;
        let d2 = dq.norm_squared();
        if d2 >= r2 {
            continue;
        }
        let wgt = weight(d2, r2);
        let ggt = px.g * px.g.transpose();
        a += wgt * ggt;
        let e = px.g.dot(&dq) * wgt;
        m += e * e * ggt;
    }
    let ai = a.try_inverse()?;
    let cov = ai * m * ai;
    let sigma_px = (0.5 * cov.trace()).max(0.0).sqrt();
    Some(Refined { pos: q, sigma_px })
}

crate::filter::multiversion! {
/// Gradients (central differences of the patch blurred with `sigma`) of
/// the pixels within `reach` of `centre`, from the box of half-size `ri`
/// around `(cx, cy)`. The caller has checked that the box plus `kr + 1`
/// fits in the image.
#[allow(clippy::too_many_arguments)]
fn window_gradients(
    img: &GrayImage<'_>,
    cx: i64,
    cy: i64,
    ri: i64,
    kr: i64,
    sigma: f64,
    centre: Vector2<f64>,
    reach: f64,
) -> Vec<Px> {
    let side = (2 * ri + 1) as usize;
    let pad = kr + 1;
    let pside = side + 2 * pad as usize;
    let kernel: Vec<f32> = {
        let k: Vec<f64> = (-kr..=kr).map(|d| (-((d * d) as f64) / (2.0 * sigma * sigma)).exp()).collect();
        let s: f64 = k.iter().sum();
        k.iter().map(|v| (v / s) as f32).collect()
    };
    let (x0, y0) = ((cx - ri - pad) as usize, (cy - ri - pad) as usize);
    // `inner` = side + 2: the box grown by one pixel for the differences.
    let inner = pside - 2 * kr as usize;
    let mut hpass = vec![0f32; pside * inner];
    let mut row = vec![0f32; pside];
    for (j, out) in hpass.chunks_exact_mut(inner).enumerate() {
        for (r, &v) in row.iter_mut().zip(&img.row(y0 + j)[x0..x0 + pside]) {
            *r = v as f32;
        }
        for (k, &kv) in kernel.iter().enumerate() {
            for (o, &v) in out.iter_mut().zip(&row[k..k + inner]) {
                *o += kv * v;
            }
        }
    }
    let mut sm = vec![0f32; inner * inner];
    for (j, out) in sm.chunks_exact_mut(inner).enumerate() {
        for (k, &kv) in kernel.iter().enumerate() {
            let src = &hpass[(j + k) * inner..(j + k + 1) * inner];
            for (o, &v) in out.iter_mut().zip(src) {
                *o += kv * v;
            }
        }
    }
    let reach2 = reach * reach;
    // Gradients first (vectorizable), then keep the strong ones.
    let mut gxs = vec![0f32; side * side];
    let mut gys = vec![0f32; side * side];
    let mut g_max = 0f32;
    for j in 0..side {
        let (up, mid, dn) = (&sm[j * inner..(j + 1) * inner], &sm[(j + 1) * inner..(j + 2) * inner], &sm[(j + 2) * inner..(j + 3) * inner]);
        let gxr = &mut gxs[j * side..(j + 1) * side];
        let gyr = &mut gys[j * side..(j + 1) * side];
        for i in 0..side {
            let gx = 0.5 * (mid[i + 2] - mid[i]);
            let gy = 0.5 * (dn[i + 1] - up[i + 1]);
            gxr[i] = gx;
            gyr[i] = gy;
            let m = gx * gx + gy * gy;
            // A select, not `f32::max` (whose NaN rule stops vectorization).
            g_max = if m > g_max { m } else { g_max };
        }
    }
    // Flat pixels carry nothing but noise (and cost time): only pixels with
    // a real gradient are kept (a symmetric threshold, so no bias).
    let floor = 0.02 * g_max;
    let mut out = Vec::with_capacity(side * side / 2);
    if g_max <= 0.0 {
        return out;
    }
    for j in 0..side {
        let y = (cy - ri + j as i64) as f64;
        let dy = y - centre.y;
        if dy * dy >= reach2 {
            continue;
        }
        for i in 0..side {
            let (gx, gy) = (gxs[j * side + i], gys[j * side + i]);
            let m2f = gx * gx + gy * gy;
            if m2f <= floor {
                continue;
            }
            let x = (cx - ri + i as i64) as f64;
            let dx = x - centre.x;
            if dx * dx + dy * dy >= reach2 {
                continue;
            }
            let (gx, gy, m2) = (gx as f64, gy as f64, m2f as f64);
            let inv = 1.0 / m2.sqrt();
            out.push(Px { p: Vector2::new(x, y), g: Vector2::new(gx, gy), m2, gu: Vector2::new(gx * inv, gy * inv) });
        }
    }
    out
}
}

/// Weaker half-edge over stronger one, per line, below which the corner is
/// not an X (the fourth square is missing).
const MIN_HALF_EDGE_BALANCE: f64 = 0.3;

/// Iterated two-line fit starting at `q` (see the module docs): the corner
/// and whether all four half-edges are there (an X-junction). `None` when
/// it fails.
fn fit_lines(
    pixels: &[Px],
    mut q: Vector2<f64>,
    radius: f64,
    blur: f64,
) -> Option<(Vector2<f64>, bool)> {
    let r2 = radius * radius;
    // Edge normals from the doubled-angle gradient field: two clusters
    // (2-means on the doubled angle, |g|^2-weighted).
    let doubled: Vec<Vector2<f64>> = pixels
        .iter()
        .filter(|p| (p.p - q).norm_squared() < r2)
        .map(|p| Vector2::new(p.g.x * p.g.x - p.g.y * p.g.y, 2.0 * p.g.x * p.g.y))
        .collect();
    let mut normals = {
        let sum: Vector2<f64> = doubled.iter().sum();
        let m = if sum.norm() > 0.0 {
            sum / sum.norm()
        } else {
            Vector2::new(1.0, 0.0)
        };
        let o = Vector2::new(-m.y, m.x);
        let mut c = [o, -o];
        for _ in 0..3 {
            let mut acc = [Vector2::zeros(), Vector2::zeros()];
            for d in &doubled {
                acc[usize::from(d.dot(&c[0]) < d.dot(&c[1]))] += d;
            }
            for k in 0..2 {
                if acc[k].norm() > 0.0 {
                    c[k] = acc[k] / acc[k].norm();
                }
            }
        }
        let half = |d: Vector2<f64>| {
            let a = 0.5 * d.y.atan2(d.x);
            Vector2::new(a.cos(), a.sin())
        };
        [half(c[0]), half(c[1])]
    };
    if normals[0].dot(&normals[1]).abs() > 0.95 {
        return None;
    }
    let band = 3.0 * blur + 1.0;
    let keep_out = blur + 1.0;
    let cos_tol = 30f64.to_radians().cos();
    // The estimate moves little: the disc around the start (grown by the
    // largest move allowed) bounds every iteration's pixels.
    let reach = radius + 1.5;
    // Edge strength on either side of the corner, per line: an X-corner has
    // all four half-edges, an L or T junction (the board's rim, clutter)
    // lacks one.
    let mut halves = [[0.0f64; 2]; 2];
    let near: Vec<Px> = pixels
        .iter()
        .copied()
        .filter(|p| (p.p - q).norm_squared() < reach * reach)
        .collect();
    for _ in 0..4 {
        // Per line: sum w, sum w d, sum w d d^T (upper triangle).
        let mut acc = [[0.0f64; 6]; 2];
        halves = [[0.0f64; 2]; 2];
        for px in &near {
            let dq = px.p - q;
            if dq.norm_squared() >= r2 {
                continue;
            }
            let s0 = normals[0].dot(&dq);
            let s1 = normals[1].dot(&dq);
            let c0 = px.gu.dot(&normals[0]).abs();
            let c1 = px.gu.dot(&normals[1]).abs();
            // Flat weight inside the disc (symmetric about q, so no bias); a
            // taper would waste the far, well-separated pixels.
            let w = px.m2;
            for (k, (own, other, c)) in [(s0.abs(), s1, c0), (s1.abs(), s0, c1)]
                .into_iter()
                .enumerate()
            {
                if own > band || other.abs() < keep_out || c < cos_tol {
                    continue;
                }
                halves[k][usize::from(other > 0.0)] += w;
                let a = &mut acc[k];
                a[0] += w;
                a[1] += w * dq.x;
                a[2] += w * dq.y;
                a[3] += w * dq.x * dq.x;
                a[4] += w * dq.x * dq.y;
                a[5] += w * dq.y * dq.y;
            }
        }
        let mut centre = [Vector2::zeros(); 2];
        for k in 0..2 {
            let a = &acc[k];
            if a[0] <= 0.0 {
                return None;
            }
            let c = Vector2::new(a[1], a[2]) / a[0];
            let cov = Matrix2::new(a[3], a[4], a[4], a[5]) / a[0] - c * c.transpose();
            // The normal is the direction of least spread.
            let e = cov.symmetric_eigen();
            let idx = usize::from(e.eigenvalues[1] < e.eigenvalues[0]);
            normals[k] = Vector2::new(e.eigenvectors[(0, idx)], e.eigenvectors[(1, idx)]);
            centre[k] = q + c;
        }
        let m = Matrix2::new(normals[0].x, normals[0].y, normals[1].x, normals[1].y);
        if m.determinant().abs() < 0.2 {
            return None;
        }
        let rhs = Vector2::new(normals[0].dot(&centre[0]), normals[1].dot(&centre[1]));
        let next = m.try_inverse()? * rhs;
        let step = (next - q).norm();
        if !(next.x.is_finite() && next.y.is_finite()) || step > radius {
            return None;
        }
        q = next;
        if step < 2e-3 {
            break;
        }
    }
    let balanced = |h: [f64; 2]| h[0].min(h[1]) >= MIN_HALF_EDGE_BALANCE * h[0].max(h[1]);
    Some((q, balanced(halves[0]) && balanced(halves[1])))
}

/// Edge width between two edge-adjacent corners `a` and `b`: the 10-90 %
/// rise distance (pixels) of the step across the edge at their midpoint,
/// from the step height and the steepest slope (exact for a Gaussian-blurred
/// step: width = 2.563 sigma). `None` when the profile is too flat.
pub(crate) fn edge_width(img: &GrayImage<'_>, a: Vector2<f64>, b: Vector2<f64>) -> Option<f64> {
    let t = b - a;
    let len = t.norm();
    if len < 6.0 {
        return None;
    }
    let t = t / len;
    let n = Vector2::new(-t.y, t.x);
    let mid = 0.5 * (a + b);
    let half = (0.3 * len).min(10.0);
    let step = 0.5;
    let count = (2.0 * half / step) as usize + 1;
    // Average three parallel profiles spread along the edge: noise would
    // otherwise steepen the measured slope.
    let mut prof = vec![0f64; count];
    let spread = 0.12 * len;
    for o in -1..=1 {
        let base = mid + t * (spread * o as f64);
        for (k, v) in prof.iter_mut().enumerate() {
            let s = -half + k as f64 * step;
            let p = base + n * s;
            *v += sample_u8(img, p.x, p.y)? / 3.0;
        }
    }
    let lo = 0.5 * (prof[0] + prof[1]);
    let hi = 0.5 * (prof[count - 1] + prof[count - 2]);
    let height = (hi - lo).abs();
    if height < 8.0 {
        return None;
    }
    let mut slope: f64 = 0.0;
    for k in 1..count - 1 {
        // Slope over 1 px, robust to pixel-scale noise.
        slope = slope.max(((prof[k + 1] - prof[k - 1]) / (2.0 * step)).abs());
    }
    if slope <= 0.0 {
        return None;
    }
    let sigma = height / (slope * (std::f64::consts::TAU).sqrt());
    Some(2.563 * sigma)
}

/// Bilinear sample of an 8-bit image; `None` outside.
pub(crate) fn sample_u8(img: &GrayImage<'_>, x: f64, y: f64) -> Option<f64> {
    if !(x >= 0.0 && y >= 0.0) {
        return None;
    }
    // Non-negative: truncation is floor (and much cheaper than `floor()` on
    // the baseline x86-64 target).
    let x0 = x as usize;
    let y0 = y as usize;
    if x0 + 1 >= img.width() || y0 + 1 >= img.height() {
        return None;
    }
    let fx = x - x0 as f64;
    let fy = y - y0 as f64;
    let r0 = img.row(y0);
    let r1 = img.row(y0 + 1);
    let top = r0[x0] as f64 * (1.0 - fx) + r0[x0 + 1] as f64 * fx;
    let bot = r1[x0] as f64 * (1.0 - fx) + r1[x0 + 1] as f64 * fx;
    Some(top * (1.0 - fy) + bot * fy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{render_fronto_parallel, RenderParams};
    use crate::BoardSize;

    /// From a start 0.9 px off, the refinement lands on the true corner of
    /// a blurred, noisy, low-contrast view (fronto-parallel, 50 px squares).
    #[test]
    fn refinement_recovers_hard_corner() {
        let board = BoardSize::new(9, 6).unwrap();
        let mut e2 = 0.0;
        for seed in 0..10 {
            let v = render_fronto_parallel(board, 640, 480, 50.0, &RenderParams::hard(), seed);
            let t = v.corners[22].unwrap();
            let init = Vector2::new(t[0] + 0.7, t[1] - 0.5);
            let blur = (2.5f64 * 2.5 + 1.0).sqrt();
            let r = refine_corner(&v.image.view(), init, 20.0, 3.0, 1.0, blur).expect("refined");
            e2 += (r.pos - Vector2::new(t[0], t[1])).norm_squared();
        }
        let rms = (e2 / 10.0).sqrt();
        assert!(rms < 0.15, "rms {rms}");
    }

    /// A window that does not fit in the image is refused, not clipped.
    #[test]
    fn refinement_refuses_windows_off_the_image() {
        let data = vec![0u8; 32 * 32];
        let img = GrayImage::new(&data, 32, 32, 32).unwrap();
        assert!(refine_corner(&img, Vector2::new(2.0, 2.0), 6.0, 2.0, 1.0, 1.5).is_none());
        assert!(refine_corner(&img, Vector2::new(f64::NAN, 2.0), 6.0, 2.0, 1.0, 1.5).is_none());
        assert!(refine_corner(&img, Vector2::new(16.0, 16.0), 6.0, 2.0, 1.0, 1.5).is_none());
    }

    #[test]
    fn edge_width_of_a_blurred_step_matches_its_sigma() {
        let board = BoardSize::new(9, 6).unwrap();
        let mut p = RenderParams::clean();
        p.blur_sigma = 2.0;
        p.noise_sigma = 0.0;
        let v = render_fronto_parallel(board, 640, 480, 50.0, &p, 1);
        let a = v.corners[21].unwrap();
        let b = v.corners[22].unwrap();
        let w = edge_width(
            &v.image.view(),
            Vector2::new(a[0], a[1]),
            Vector2::new(b[0], b[1]),
        )
        .unwrap();
        // 2.563 sigma, a little wider for the pixel footprint.
        assert!((w - 2.563 * 2.0).abs() < 0.4, "width {w}");
    }
}

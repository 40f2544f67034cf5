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
    let kr = (2.5 * smooth_sigma).ceil().max(1.0) as i64;
    let pad = kr + 1;
    if cx - ri - pad < 0 || cy - ri - pad < 0 || cx + ri + pad > w - 1 || cy + ri + pad > h - 1 {
        return None;
    }
    let pixels = window_gradients(img, cx, cy, ri, kr, smooth_sigma, init, radius + max_shift);
    let g_max = pixels.iter().map(|p| p.m2).fold(0.0, f64::max);
    if g_max <= 0.0 {
        return None;
    }
    // Stage 1 on a small window.
    let ro = radius.min((3.0 * blur).max(6.0));
    let hole = (2.0 * blur * blur).max(1e-9);
    let weight = |d2: f64, r2: f64| {
        let t = 1.0 - d2 / r2;
        t * t * (d2 / (d2 + hole))
    };
    let mut q = init;
    let mut converged = false;
    for _ in 0..8 {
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
        // Both edge directions must be present: a near-singular system is an
        // edge or a flat area, not a corner.
        if !(det > 1e-6 * tr * tr) {
            break;
        }
        let Some(ai) = a.try_inverse() else { break };
        let next = ai * b;
        if !(next.x.is_finite() && next.y.is_finite()) || (next - init).norm() > max_shift {
            break;
        }
        let step = (next - q).norm();
        q = next;
        // Only a seed for stage 2: a coarse tolerance is enough.
        if step < 0.02 {
            converged = true;
            break;
        }
    }
    let start = if converged { q } else { init };
    // Stage 2 only looks at pixels with a real gradient: flat pixels carry
    // nothing but noise (a symmetric threshold, so no bias).
    let strong: Vec<Px> = pixels
        .iter()
        .copied()
        .filter(|p| p.m2 > 0.02 * g_max)
        .collect();
    match fit_lines(&strong, start, radius, blur) {
        Some(lines) if (lines - init).norm() <= max_shift => q = lines,
        _ if converged => {}
        _ => return None,
    }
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
    for (j, out) in hpass.chunks_exact_mut(inner).enumerate() {
        let row: Vec<f32> = img.row(y0 + j)[x0..x0 + pside].iter().map(|&v| v as f32).collect();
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
    let mut out = Vec::with_capacity(side * side);
    for j in 0..side {
        let y = (cy - ri + j as i64) as f64;
        let dy = y - centre.y;
        if dy * dy >= reach2 {
            continue;
        }
        let (up, mid, dn) = (&sm[j * inner..], &sm[(j + 1) * inner..], &sm[(j + 2) * inner..]);
        for i in 0..side {
            let x = (cx - ri + i as i64) as f64;
            let dx = x - centre.x;
            if dx * dx + dy * dy >= reach2 {
                continue;
            }
            let gx = 0.5 * (mid[i + 2] - mid[i]) as f64;
            let gy = 0.5 * (dn[i + 1] - up[i + 1]) as f64;
            out.push(Px { p: Vector2::new(x, y), g: Vector2::new(gx, gy), m2: gx * gx + gy * gy });
        }
    }
    out
}
}

/// Iterated two-line fit starting at `q` (see the module docs).
fn fit_lines(pixels: &[Px], mut q: Vector2<f64>, radius: f64, blur: f64) -> Option<Vector2<f64>> {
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
        for _ in 0..4 {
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
    for _ in 0..5 {
        let mut sw = [0.0f64; 2];
        let mut sp = [Vector2::zeros(); 2];
        let mut spp = [Matrix2::zeros(); 2];
        for px in pixels {
            let dq = px.p - q;
            if dq.norm_squared() >= r2 {
                continue;
            }
            let gm = px.m2.sqrt();
            for k in 0..2 {
                let own = normals[k].dot(&dq).abs();
                let other = normals[1 - k].dot(&dq).abs();
                if own > band || other < keep_out || (px.g.dot(&normals[k]) / gm).abs() < cos_tol {
                    continue;
                }
                // Flat weight inside the disc (symmetric about q, so no
                // bias); a taper would waste the far, well-separated pixels.
                let w = px.m2;
                sw[k] += w;
                sp[k] += w * dq;
                spp[k] += w * dq * dq.transpose();
            }
        }
        let mut centre = [Vector2::zeros(); 2];
        for k in 0..2 {
            if sw[k] <= 0.0 {
                return None;
            }
            let c = sp[k] / sw[k];
            let cov = spp[k] / sw[k] - c * c.transpose();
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
        if step < 1e-3 {
            break;
        }
    }
    Some(q)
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
mod probe_tests {
    use super::*;
    use crate::render::{render_fronto_parallel, RenderParams};
    use crate::BoardSize;

    #[test]
    #[ignore]
    fn probe_noise_sensitivity() {
        let board = BoardSize::new(9, 6).unwrap();
        for (rr, ss) in [(12.0, 1.0), (20.0, 1.0), (20.0, 1.5), (25.0, 1.5)] {
            let mut e2 = 0.0;
            let mut n = 0.0;
            for seed in 0..20 {
                let mut p = RenderParams::hard();
                p.vignette = 0.0;
                p.gradient = 0.0;
                let v = render_fronto_parallel(board, 640, 480, 50.0, &p, seed);
                let t = v.corners[22].unwrap();
                let init = Vector2::new(t[0] + 0.7, t[1] - 0.5);
                let blur = (2.5f64 * 2.5 + ss * ss).sqrt();
                if let Some(r) = refine_corner(&v.image.view(), init, rr, 4.0, ss, blur) {
                    e2 += (r.pos - Vector2::new(t[0], t[1])).norm_squared();
                    n += 1.0;
                }
            }
            println!("radius {rr} smooth {ss}: n {n} rms {:.4}", (e2 / n).sqrt());
        }
    }
}

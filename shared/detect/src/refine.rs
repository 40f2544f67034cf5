//! Sub-pixel refinement and the sharpness measure, at full resolution.
//!
//! Refinement is the gradient-orthogonality fixed point (the idea behind
//! OpenCV's `cornerSubPix`): every edge pixel's gradient is perpendicular to
//! the line from the corner to that pixel, so the corner `q` solves
//! `sum w g g^T (q - p) = 0`. Two choices make it more precise than
//! `cornerSubPix` with its fixed 11x11 window: the window radius follows the
//! local square size (about half the distance to the nearest neighbour
//! corner, so the window stays inside the four squares around the corner and
//! never reaches another corner), and the weight is a smooth biweight
//! recentred on every iteration, so the window stays symmetric about the
//! estimate (by the point symmetry of a blurred X-junction that makes the
//! fixed point unbiased, even under blur).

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

/// Refine a corner near `init` with window radius `radius` (pixels).
/// `None` when the window does not fit in the image, the structure is not
/// a corner (singular system) or the estimate wanders off.
pub(crate) fn refine_corner(
    img: &GrayImage<'_>,
    init: Vector2<f64>,
    radius: f64,
    max_shift: f64,
) -> Option<Refined> {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let ri = (radius + max_shift).ceil() as i64 + 1;
    let cx = init.x.round() as i64;
    let cy = init.y.round() as i64;
    if !(init.x.is_finite() && init.y.is_finite())
        || cx - ri < 1
        || cy - ri < 1
        || cx + ri > w - 2
        || cy + ri > h - 2
    {
        return None;
    }
    // Sobel gradients (scaled to grey levels per pixel) over the whole
    // reachable box, computed once.
    let side = (2 * ri + 1) as usize;
    let mut gx = vec![0f32; side * side];
    let mut gy = vec![0f32; side * side];
    for (j, y) in (cy - ri..=cy + ri).enumerate() {
        let y = y as usize;
        let (up, mid, dn) = (img.row(y - 1), img.row(y), img.row(y + 1));
        for (i, x) in (cx - ri..=cx + ri).enumerate() {
            let x = x as usize;
            let p = |r: &[u8], k: usize| r[k] as f32;
            let dx = (p(up, x + 1) - p(up, x - 1))
                + 2.0 * (p(mid, x + 1) - p(mid, x - 1))
                + (p(dn, x + 1) - p(dn, x - 1));
            let dy = (p(dn, x - 1) - p(up, x - 1))
                + 2.0 * (p(dn, x) - p(up, x))
                + (p(dn, x + 1) - p(up, x + 1));
            gx[j * side + i] = dx * 0.125;
            gy[j * side + i] = dy * 0.125;
        }
    }
    let r2 = radius * radius;
    let mut q = init;
    let mut converged = false;
    for _ in 0..12 {
        let mut a = Matrix2::<f64>::zeros();
        let mut b = Vector2::<f64>::zeros();
        let x_lo = ((q.x - radius).ceil() as i64).max(cx - ri);
        let x_hi = ((q.x + radius).floor() as i64).min(cx + ri);
        let y_lo = ((q.y - radius).ceil() as i64).max(cy - ri);
        let y_hi = ((q.y + radius).floor() as i64).min(cy + ri);
        for y in y_lo..=y_hi {
            let dy = y as f64 - q.y;
            let row = ((y - (cy - ri)) as usize) * side;
            for x in x_lo..=x_hi {
                let dx = x as f64 - q.x;
                let d2 = dx * dx + dy * dy;
                if d2 >= r2 {
                    continue;
                }
                let t = 1.0 - d2 / r2;
                let wgt = t * t;
                let k = row + (x - (cx - ri)) as usize;
                let (u, v) = (gx[k] as f64, gy[k] as f64);
                let (axx, axy, ayy) = (wgt * u * u, wgt * u * v, wgt * v * v);
                a[(0, 0)] += axx;
                a[(0, 1)] += axy;
                a[(1, 1)] += ayy;
                b.x += axx * x as f64 + axy * y as f64;
                b.y += axy * x as f64 + ayy * y as f64;
            }
        }
        a[(1, 0)] = a[(0, 1)];
        let det = a.determinant();
        let tr = a.trace();
        // Both edge directions must be present: a near-singular system is an
        // edge or flat area, not a corner.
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
    // Uncertainty: sandwich estimator with the residuals g . (q - p).
    let mut a = Matrix2::<f64>::zeros();
    let mut m = Matrix2::<f64>::zeros();
    let x_lo = ((q.x - radius).ceil() as i64).max(cx - ri);
    let x_hi = ((q.x + radius).floor() as i64).min(cx + ri);
    let y_lo = ((q.y - radius).ceil() as i64).max(cy - ri);
    let y_hi = ((q.y + radius).floor() as i64).min(cy + ri);
    for y in y_lo..=y_hi {
        let row = ((y - (cy - ri)) as usize) * side;
        for x in x_lo..=x_hi {
            let (dx, dy) = (x as f64 - q.x, y as f64 - q.y);
            let d2 = dx * dx + dy * dy;
            if d2 >= r2 {
                continue;
            }
            let t = 1.0 - d2 / r2;
            let wgt = t * t;
            let k = row + (x - (cx - ri)) as usize;
            let g = Vector2::new(gx[k] as f64, gy[k] as f64);
            let ggt = g * g.transpose();
            a += wgt * ggt;
            let e = -g.dot(&Vector2::new(dx, dy));
            m += (wgt * e) * (wgt * e) * ggt;
        }
    }
    let ai = a.try_inverse()?;
    let cov = ai * m * ai;
    let sigma_px = (0.5 * cov.trace()).max(0.0).sqrt();
    Some(Refined { pos: q, sigma_px })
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
    let half = (0.3 * len).min(12.0);
    let step = 0.25;
    let count = (2.0 * half / step) as usize + 1;
    let mut prof = Vec::with_capacity(count);
    for k in 0..count {
        let s = -half + k as f64 * step;
        let p = mid + n * s;
        prof.push(sample_u8(img, p.x, p.y)?);
    }
    let lo = 0.5 * (prof[0] + prof[1]);
    let hi = 0.5 * (prof[count - 1] + prof[count - 2]);
    let height = (hi - lo).abs();
    if height < 8.0 {
        return None;
    }
    let mut slope: f64 = 0.0;
    for k in 2..count - 2 {
        // Slope over +-1 px, robust to pixel-scale noise.
        slope = slope.max(((prof[k + 2] - prof[k - 2]) / (4.0 * step)).abs());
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
    let x0 = x.floor() as usize;
    let y0 = y.floor() as usize;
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

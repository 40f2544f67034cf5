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
    /// The squares around the corner cut its window shorter than the blur
    /// asks for (set by the caller that sized it; on a steep view, a thin
    /// rhombus): a noisier position, which the board-line fit may relocate
    /// (see `lines`).
    pub thin: bool,
}

/// The pixels of one refinement window with a usable gradient, as
/// structure-of-arrays of `f32` (so the per-pixel loops vectorize eight
/// wide), positions relative to the window's centre pixel (small integers,
/// exact). Padded with zero-gradient pixels to a multiple of [`LANES`];
/// those weigh nothing in any sum.
#[derive(Debug, Default)]
struct Pixels {
    x: Vec<f32>,
    y: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// `|g|^2`.
    m2: Vec<f32>,
}

/// Lanes of the per-pixel loops (AVX2 holds eight f32).
const LANES: usize = 8;

/// Pixels summed in `f32` lanes before the partial sums go into `f64`:
/// short runs keep the rounding of the sums far below 1e-5 px.
const BLOCK: usize = 16 * LANES;

impl Pixels {
    fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.gx.clear();
        self.gy.clear();
        self.m2.clear();
    }

    #[inline(always)]
    fn push(&mut self, x: f32, y: f32, gx: f32, gy: f32, m2: f32) {
        self.x.push(x);
        self.y.push(y);
        self.gx.push(gx);
        self.gy.push(gy);
        self.m2.push(m2);
    }

    /// Set the length (new pixels are zero).
    fn resize(&mut self, n: usize) {
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.gx,
            &mut self.gy,
            &mut self.m2,
        ] {
            v.resize(n, 0.0);
        }
    }

    /// Pad to a multiple of [`LANES`] with pixels that weigh nothing.
    fn pad(&mut self) {
        while !self.x.len().is_multiple_of(LANES) {
            self.push(0.0, 0.0, 0.0, 0.0, 0.0);
        }
    }

    fn len(&self) -> usize {
        self.x.len()
    }

    /// Pixel `i`: position, gradient (as f64).
    #[inline(always)]
    fn get(&self, i: usize) -> (Vector2<f64>, Vector2<f64>) {
        (
            Vector2::new(self.x[i] as f64, self.y[i] as f64),
            Vector2::new(self.gx[i] as f64, self.gy[i] as f64),
        )
    }
}

/// Buffers reused from one corner to the next (a frame refines dozens of
/// corners; fresh allocations per corner showed in profiles).
#[derive(Debug, Default)]
pub(crate) struct Scratch {
    kernel: Vec<f32>,
    kernel_sigma: f64,
    /// The window's bytes as floats, rows `stride + taps` long.
    row: Vec<f32>,
    hpass: Vec<f32>,
    sm: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    m2: Vec<f32>,
    pixels: Pixels,
    /// Box-sized staging for `pixels`.
    staged: Pixels,
    near: Pixels,
    doubled: Doubled,
}

/// Doubled-angle gradients of the fit's pixels, and the 2-means' selection.
type Doubled = (Vec<f32>, Vec<f32>, (Vec<f32>, Vec<f32>));

/// Refine a corner near `init`.
///
/// `radius` is the line-fit window radius, `max_shift` how far the result
/// may be from `init`, `smooth_sigma` the patch blur before gradients and
/// `blur` the total edge blur (image blur and smoothing) in pixels. `None`
/// when the window does not fit in the image, the structure is not a corner
/// or the estimate wanders off.
pub(crate) fn refine_corner(
    scratch: &mut Scratch,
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
    // Everything below works relative to the centre pixel.
    let centre = Vector2::new(cx as f64, cy as f64);
    let init_rel = init - centre;
    let ro = radius.min((3.0 * blur).max(6.0));
    // The pixels any stage can use: the line fit's disc around the start
    // (see `fit_lines`), and stage 1's and the uncertainty's smaller disc
    // around an estimate at most `max_shift` away. (The window test above
    // keeps the larger box, so which corners are refined does not depend
    // on this.)
    let reach = (radius + 1.5).max(ro + max_shift);
    let ri = reach.ceil() as i64 + 1;
    window_gradients(scratch, img, cx, cy, ri, kr, smooth_sigma, init_rel, reach);
    let Scratch {
        pixels,
        near,
        doubled,
        ..
    } = scratch;
    if pixels.len() < 8 {
        return None;
    }
    pixels.pad();
    let hole = (2.0 * blur * blur).max(1e-9);
    let weight = |d2: f64, r2: f64| {
        let t = 1.0 - d2 / r2;
        t * t * (d2 / (d2 + hole))
    };
    // The line fit starts from the grid's estimate (good to a pixel or two,
    // well inside its capture range); stage 1 is the fallback when it fails.
    let q = match fit_lines(pixels, reach, near, doubled, init_rel, radius, blur) {
        // An L or T junction is no chessboard corner, however well it fits.
        Some((_, false)) => return None,
        Some((lines, true)) if (lines - init_rel).norm() <= max_shift => lines,
        _ => {
            let mut q = init_rel;
            let mut converged = false;
            for _ in 0..10 {
                let r2 = ro * ro;
                let mut a = Matrix2::<f64>::zeros();
                let mut b = Vector2::<f64>::zeros();
                for i in 0..pixels.len() {
                    let (p, g) = pixels.get(i);
                    let d2 = (p - q).norm_squared();
                    if d2 >= r2 || pixels.m2[i] == 0.0 {
                        continue;
                    }
                    let ggt = g * g.transpose() * weight(d2, r2);
                    a += ggt;
                    b += ggt * p;
                }
                let (det, tr) = (a.determinant(), a.trace());
                // Both edge directions must be present: a near-singular
                // system is an edge or a flat area, not a corner.
                if !(det > 1e-6 * tr * tr) {
                    return None;
                }
                let next = a.try_inverse()? * b;
                if !(next.x.is_finite() && next.y.is_finite())
                    || (next - init_rel).norm() > max_shift
                {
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
    let (mut a, mut m) = ([0.0f64; 3], [0.0f64; 3]);
    for i in 0..pixels.len() {
        let (p, g) = pixels.get(i);
        let (dx, dy) = (p.x - q.x, p.y - q.y);
        let d2 = dx * dx + dy * dy;
        if d2 >= r2 {
            continue;
        }
        let (gx, gy) = (g.x, g.y);
        let wgt = weight(d2, r2);
        let (xx, xy, yy) = (gx * gx, gx * gy, gy * gy);
        a[0] += wgt * xx;
        a[1] += wgt * xy;
        a[2] += wgt * yy;
        let e = (gx * dx + gy * dy) * wgt;
        let e2 = e * e;
        m[0] += e2 * xx;
        m[1] += e2 * xy;
        m[2] += e2 * yy;
    }
    let a = Matrix2::new(a[0], a[1], a[1], a[2]);
    let m = Matrix2::new(m[0], m[1], m[1], m[2]);
    let ai = a.try_inverse()?;
    let cov = ai * m * ai;
    let sigma_px = (0.5 * cov.trace()).max(0.0).sqrt();
    Some(Refined {
        pos: q + centre,
        sigma_px,
        thin: false,
    })
}

/// Separable-filter tap loop over one row: `out[i] = sum_k kernel[k] *
/// src[i + k]`, accumulated from zero tap by tap (no FMA) so every kernel
/// length gives the bits of the plain loop; five taps (sigma 1) unrolled.
#[inline(always)]
fn filter_row(kernel: &[f32], src: &[f32], out: &mut [f32]) {
    if let Ok(k) = <&[f32; 5]>::try_from(kernel) {
        // Whole vectors of output, each from a fixed-size source window: a
        // loop over `i` with five shifted slices went scalar for half of
        // every row.
        if out.len().is_multiple_of(LANES) && src.len() >= out.len() + 4 {
            for (b, o) in out.chunks_exact_mut(LANES).enumerate() {
                let at = b * LANES;
                // Tap by tap over the lanes, from zero: the bits of `taps5`.
                let mut acc = [0f32; LANES];
                // One bounds check per vector; the taps' windows into it
                // are checked at compile time.
                let window: &[f32; LANES + 4] = src[at..at + LANES + 4].try_into().unwrap();
                for (t, &kt) in k.iter().enumerate() {
                    let w: &[f32; LANES] = window[t..t + LANES].try_into().unwrap();
                    for l in 0..LANES {
                        acc[l] += kt * w[l];
                    }
                }
                o.copy_from_slice(&acc);
            }
            return;
        }
        let n = out.len();
        let t = [
            &src[..n],
            &src[1..n + 1],
            &src[2..n + 2],
            &src[3..n + 3],
            &src[4..n + 4],
        ];
        for (i, o) in out.iter_mut().enumerate() {
            *o = crate::filter::taps5(k, [t[0][i], t[1][i], t[2][i], t[3][i], t[4][i]]);
        }
        return;
    }
    let n = out.len();
    out.fill(0.0);
    for (k, &kv) in kernel.iter().enumerate() {
        for (o, &v) in out.iter_mut().zip(&src[k..k + n]) {
            *o += kv * v;
        }
    }
}

crate::filter::multiversion! {
/// Gradients (central differences of the patch blurred with `sigma`) of
/// the pixels within `reach` of `centre` (relative to `(cx, cy)`), from the
/// box of half-size `ri` around `(cx, cy)`, into `scratch.pixels`. The
/// caller has checked that the box plus `kr + 1` fits in the image.
#[allow(clippy::too_many_arguments)]
fn window_gradients(
    scratch: &mut Scratch,
    img: &GrayImage<'_>,
    cx: i64,
    cy: i64,
    ri: i64,
    kr: i64,
    sigma: f64,
    centre: Vector2<f64>,
    reach: f64,
) -> () {
    let side = (2 * ri + 1) as usize;
    let pad = kr + 1;
    let pside = side + 2 * pad as usize;
    if scratch.kernel.len() != (2 * kr + 1) as usize || scratch.kernel_sigma != sigma {
        let k: Vec<f64> = (-kr..=kr).map(|d| (-((d * d) as f64) / (2.0 * sigma * sigma)).exp()).collect();
        let s: f64 = k.iter().sum();
        scratch.kernel = k.iter().map(|v| (v / s) as f32).collect();
        scratch.kernel_sigma = sigma;
    }
    let Scratch { kernel, row, hpass, sm, gx: gxs, gy: gys, m2: m2s, pixels, staged, .. } = scratch;
    let (x0, y0) = ((cx - ri - pad) as usize, (cy - ri - pad) as usize);
    // `inner` = side + 2: the box grown by one pixel for the differences.
    let inner = pside - 2 * kr as usize;
    // Every working row is `stride` long, a whole number of vectors: the
    // filter loops then have no scalar remainders (on rows this short they
    // cost as much as the vector part). Columns past the box compute
    // garbage from the zero padding; nothing valid ever reads them (each
    // column of a pass depends on the same or the next two columns only).
    let stride = inner.next_multiple_of(LANES);
    let taps = kernel.len();
    // All rows converted first, then filtered: filtering a row right after
    // its (vector) conversion reads it back at unaligned offsets that span
    // the just-written vectors, which stalls on every load (store-to-load
    // forwarding fails); that was the most expensive line of this function.
    let row_len = stride + taps;
    if row.len() != pside * row_len {
        row.clear();
        row.resize(pside * row_len, 0.0);
    }
    for (j, r) in row.chunks_exact_mut(row_len).enumerate() {
        for (r, &v) in r.iter_mut().zip(&img.row(y0 + j)[x0..x0 + pside]) {
            *r = v as f32;
        }
    }
    hpass.resize(pside * stride, 0.0);
    for (out, r) in hpass.chunks_exact_mut(stride).zip(row.chunks_exact(row_len)) {
        filter_row(kernel, &r[..stride + taps - 1], out);
    }
    // Two spare columns at the end for the gradients of the last row.
    sm.resize(inner * stride + LANES, 0.0);
    for (j, out) in sm.chunks_exact_mut(stride).enumerate().take(inner) {
        // Vertical pass: the same tap loop, over rows.
        if let Ok(k) = <&[f32; 5]>::try_from(&kernel[..]) {
            // (Not `array::map`: it is not inlined into this function.)
            let rows = &hpass[j * stride..(j + 5) * stride];
            let (r0, rest) = rows.split_at(stride);
            let (r1, rest) = rest.split_at(stride);
            let (r2, rest) = rest.split_at(stride);
            let (r3, r4) = rest.split_at(stride);
            // Vector by vector (indexing five rows by `i` went scalar for
            // half of every row).
            for (b, o) in out.chunks_exact_mut(LANES).enumerate() {
                let at = b * LANES;
                // Tap by tap over the lanes, from zero: the bits of `taps5`.
                let mut acc = [0f32; LANES];
                for (&kt, r) in k.iter().zip([r0, r1, r2, r3, r4]) {
                    let w: &[f32; LANES] = r[at..at + LANES].try_into().unwrap();
                    for l in 0..LANES {
                        acc[l] += kt * w[l];
                    }
                }
                o.copy_from_slice(&acc);
            }
            continue;
        }
        out.fill(0.0);
        for k in 0..taps {
            let kv = kernel[k];
            let src = &hpass[(j + k) * stride..(j + k + 1) * stride];
            for (o, &v) in out.iter_mut().zip(src) {
                *o += kv * v;
            }
        }
    }
    let reach2 = reach * reach;
    // Gradients first (whole vectors, no bounds checks in the loop), then
    // keep the strong ones. Gradient rows have the working stride too.
    gxs.resize(side * stride, 0.0);
    gys.resize(side * stride, 0.0);
    m2s.resize(side * stride, 0.0);
    let rows = gxs.chunks_exact_mut(stride).zip(gys.chunks_exact_mut(stride)).zip(m2s.chunks_exact_mut(stride));
    for (j, ((gxr, gyr), m2r)) in rows.enumerate() {
        let up = &sm[j * stride + 1..][..stride];
        let left = &sm[(j + 1) * stride..][..stride];
        let right = &sm[(j + 1) * stride + 2..][..stride];
        let dn = &sm[(j + 2) * stride + 1..][..stride];
        // Vector by vector (a loop over `i` ran partly scalar).
        for b in 0..stride / LANES {
            let at = b * LANES;
            let v = |r: &[f32]| -> [f32; LANES] { r[at..at + LANES].try_into().unwrap() };
            let (u, l, r, d) = (v(up), v(left), v(right), v(dn));
            let (mut gx, mut gy, mut m2) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
            for i in 0..LANES {
                gx[i] = 0.5 * (r[i] - l[i]);
                gy[i] = 0.5 * (d[i] - u[i]);
                m2[i] = gx[i] * gx[i] + gy[i] * gy[i];
            }
            gxr[at..at + LANES].copy_from_slice(&gx);
            gyr[at..at + LANES].copy_from_slice(&gy);
            m2r[at..at + LANES].copy_from_slice(&m2);
        }
    }
    // Over the box only (the padding columns hold garbage).
    let g_max = m2s.chunks_exact(stride).map(|r| lane_max(&r[..side])).fold(0f32, |a, b| if b > a { b } else { a });
    // Flat pixels carry nothing but noise (and cost time): only pixels with
    // a real gradient are kept (a symmetric threshold, so no bias).
    let floor = 0.02 * g_max;
    pixels.clear();
    if g_max <= 0.0 {
        return;
    }
    // Which pixels pass is unpredictable (mispredicted branches cost more
    // than the work), so per row a bit mask of the strong ones first, then
    // a walk over its set bits: the cost follows the kept pixels.
    // Written in place into box-sized buffers (grown, never shrunk, so not
    // cleared per corner) and copied over at the end, not pushed: five
    // capacity checks per pixel showed.
    if staged.x.len() < side * side {
        staged.resize(side * side);
    }
    let mut n = 0;
    let ri = ri as isize;
    // Slices of known lengths, so one test per pixel covers every index
    // (ten bounds checks per kept pixel were this loop's cost).
    let cap = side * side;
    let (sx, sy) = (&mut staged.x[..cap], &mut staged.y[..cap]);
    let (sgx, sgy, sm2) = (&mut staged.gx[..cap], &mut staged.gy[..cap], &mut staged.m2[..cap]);
    for j in 0..side {
        let y = (j as isize - ri) as f64;
        let dy = y - centre.y;
        let left = reach2 - dy * dy;
        if left <= 0.0 {
            continue;
        }
        // The columns that can be inside the disc (the exact test follows).
        let span = left.sqrt();
        let lo = ((centre.x - span).floor() as isize + ri).max(0) as usize;
        let hi = ((centre.x + span).ceil() as isize + ri + 1).clamp(0, side as isize) as usize;
        let base = j * stride;
        let (gxr, gyr, row) = (&gxs[base..base + side], &gys[base..base + side], &m2s[base..base + side]);
        for word in (lo.min(hi) / 64)..hi.div_ceil(64) {
            let start = word * 64;
            let chunk = &row[start..(start + 64).min(side)];
            let mut bits = strong_mask(chunk, floor);
            // Only the columns lo..hi.
            if start < lo {
                bits &= !0u64 << (lo - start);
            }
            if hi < start + 64 {
                bits &= (1u64 << (hi - start)) - 1;
            }
            while bits != 0 {
                // Wrapping: in range (bits only below `hi <= side`), and
                // the release profile's overflow checks cost here.
                let i = start.wrapping_add(bits.trailing_zeros() as usize);
                bits &= bits.wrapping_sub(1);
                // Never taken: each pixel is kept at most once.
                if i >= side || n >= cap {
                    break;
                }
                let x = (i as isize).wrapping_sub(ri) as f64;
                let dx = x - centre.x;
                if dx * dx + dy * dy < reach2 {
                    sx[n] = x as f32;
                    sy[n] = y as f32;
                    sgx[n] = gxr[i];
                    sgy[n] = gyr[i];
                    sm2[n] = row[i];
                    n = n.wrapping_add(1);
                }
            }
        }
    }
    for (dst, src) in [
        (&mut pixels.x, &staged.x),
        (&mut pixels.y, &staged.y),
        (&mut pixels.gx, &staged.gx),
        (&mut pixels.gy, &staged.gy),
        (&mut pixels.m2, &staged.m2),
    ] {
        dst.extend_from_slice(&src[..n]);
    }
}
}

/// Bit `i` set where `v[i] > floor` (`v` at most 64 long).
#[inline(always)]
fn strong_mask(v: &[f32], floor: f32) -> u64 {
    let mut bits = 0u64;
    for (i, &m) in v.iter().enumerate() {
        bits |= ((m > floor) as u64) << i;
    }
    bits
}

/// Largest element (0 for none), lane-wise so it vectorizes.
#[inline(always)]
fn lane_max(v: &[f32]) -> f32 {
    let mut m = [0f32; LANES];
    let mut chunks = v.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            // A select, not `f32::max` (whose NaN rule stops vectorization).
            m[l] = if c[l] > m[l] { c[l] } else { m[l] };
        }
    }
    for &x in chunks.remainder() {
        m[0] = if x > m[0] { x } else { m[0] };
    }
    m.iter().fold(0f32, |a, &b| if b > a { b } else { a })
}

/// Weaker half-edge over stronger one, per line, below which the corner is
/// not an X (the fourth square is missing).
const MIN_HALF_EDGE_BALANCE: f64 = 0.3;

/// Iterated two-line fit starting at `q` (see the module docs): the corner
/// and whether all four half-edges are there (an X-junction). `None` when
/// it fails. `near` is scratch space.
fn fit_lines(
    pixels: &Pixels,
    pixels_reach: f64,
    near_buf: &mut Pixels,
    doubled: &mut Doubled,
    mut q: Vector2<f64>,
    radius: f64,
    blur: f64,
) -> Option<(Vector2<f64>, bool)> {
    let r2 = radius * radius;
    // The estimate moves little: the disc around the start (grown by the
    // largest move allowed) bounds every iteration's pixels. `pixels` are
    // those within `pixels_reach` of the start: when that is no more, they
    // are the disc already.
    let reach = radius + 1.5;
    let near = if pixels_reach <= reach {
        pixels
    } else {
        near_buf.clear();
        for i in 0..pixels.len() {
            let (dx, dy) = (pixels.x[i] as f64 - q.x, pixels.y[i] as f64 - q.y);
            if dx * dx + dy * dy < reach * reach && pixels.m2[i] > 0.0 {
                near_buf.push(
                    pixels.x[i],
                    pixels.y[i],
                    pixels.gx[i],
                    pixels.gy[i],
                    pixels.m2[i],
                );
            }
        }
        near_buf.pad();
        &*near_buf
    };
    // Edge normals from the doubled-angle gradient field: two clusters
    // (2-means on the doubled angle, |g|^2-weighted).
    let mut normals = {
        let (d0, d1, kept) = (&mut doubled.0, &mut doubled.1, &mut doubled.2);
        doubled_gradients(near, q, r2, d0, d1);
        let sum = doubled_sums(d0, d1, None, kept);
        let m = if sum.norm() > 0.0 {
            sum / sum.norm()
        } else {
            Vector2::new(1.0, 0.0)
        };
        let o = Vector2::new(-m.y, m.x);
        let mut c = [o, -o];
        for _ in 0..3 {
            // Those nearer c[1] (the rest is the total minus them).
            let a1 = doubled_sums(d0, d1, Some(c[0] - c[1]), kept);
            let acc = [sum - a1, a1];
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
    let cos2 = cos_tol * cos_tol;
    // Edge strength on either side of the corner, per line: an X-corner has
    // all four half-edges, an L or T junction (the board's rim, clutter)
    // lacks one.
    let mut halves = [[0.0f64; 2]; 2];
    for _ in 0..4 {
        let sums = line_sums(near, q, normals, r2, band, keep_out, cos2);
        halves = [[sums[0][6], sums[0][7]], [sums[1][6], sums[1][7]]];
        let mut centre = [Vector2::zeros(); 2];
        for k in 0..2 {
            let a = &sums[k];
            if a[0] <= 0.0 {
                return None;
            }
            let c = Vector2::new(a[1], a[2]) / a[0];
            let cov = Matrix2::new(a[3], a[4], a[4], a[5]) / a[0] - c * c.transpose();
            // The normal is the direction of least spread.
            normals[k] = least_spread_direction(cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]);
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

/// Unit eigenvector of the smaller eigenvalue of the symmetric matrix
/// `[[a, b], [b, c]]`, in closed form (nalgebra's iterative solver was a
/// tenth of the line fit's cost); its sign is arbitrary, as the fit's.
fn least_spread_direction(a: f64, b: f64, c: f64) -> Vector2<f64> {
    let half_diff = 0.5 * (a - c);
    let root = half_diff.hypot(b);
    let lambda = 0.5 * (a + c) - root;
    // Of the two forms of the eigenvector, the one with the larger entries
    // (the better conditioned one).
    let u = Vector2::new(b, lambda - a);
    let v = Vector2::new(lambda - c, b);
    let w = if u.norm_squared() >= v.norm_squared() {
        u
    } else {
        v
    };
    let n = w.norm();
    if n > 0.0 && n.is_finite() {
        w / n
    } else if a <= c {
        // Isotropic or diagonal: an axis.
        Vector2::new(1.0, 0.0)
    } else {
        Vector2::new(0.0, 1.0)
    }
}

crate::filter::multiversion! {
/// The doubled-angle gradients `(gx^2 - gy^2, 2 gx gy)` of the pixels
/// within `sqrt(r2)` of `q` (zero elsewhere) into `d0`, `d1`.
fn doubled_gradients(px: &Pixels, q: Vector2<f64>, r2: f64, d0: &mut Vec<f32>, d1: &mut Vec<f32>) -> () {
    let (qx, qy, r2) = (q.x as f32, q.y as f32, r2 as f32);
    d0.clear();
    d1.clear();
    d0.resize(px.len(), 0.0);
    d1.resize(px.len(), 0.0);
    let it = d0.iter_mut().zip(d1.iter_mut()).zip(px.x.iter().zip(&px.y)).zip(px.gx.iter().zip(&px.gy));
    for (((a, b), (&x, &y)), (&gx, &gy)) in it {
        let (dx, dy) = (x - qx, y - qy);
        let inside = dx * dx + dy * dy < r2;
        *a = if inside { gx * gx - gy * gy } else { 0.0 };
        *b = if inside { 2.0 * gx * gy } else { 0.0 };
    }
}
}

crate::filter::multiversion! {
/// Sum of the doubled gradients `d`; with `split`, only of those with
/// `d . split < 0` (2-means: those nearer the second centre). `kept` is
/// scratch space.
fn doubled_sums(d0: &[f32], d1: &[f32], split: Option<Vector2<f64>>, kept: &mut (Vec<f32>, Vec<f32>)) -> Vector2<f64> {
    let Some(split) = split else {
        return Vector2::new(padded_sum(d0), padded_sum(d1));
    };
    let (sx, sy) = (split.x as f32, split.y as f32);
    // Two passes, each in the shape the compiler vectorizes: element-wise
    // selects (no reduction), then plain lane sums.
    let (k0, k1) = (&mut kept.0, &mut kept.1);
    k0.resize(d0.len(), 0.0);
    k1.resize(d0.len(), 0.0);
    for (((o0, o1), &a), &b) in k0.iter_mut().zip(k1.iter_mut()).zip(d0).zip(d1) {
        let keep = a * sx + b * sy < 0.0;
        *o0 = if keep { a } else { 0.0 };
        *o1 = if keep { b } else { 0.0 };
    }
    Vector2::new(padded_sum(k0), padded_sum(k1))
}
}

/// Sum of a slice whose length is a multiple of [`LANES`], in lanes of
/// `f32` with partial sums in `f64` every [`BLOCK`] elements.
#[inline(always)]
fn padded_sum(v: &[f32]) -> f64 {
    let mut total = 0.0;
    for block in v.chunks(BLOCK) {
        let mut acc = [0f32; LANES];
        for c in block.chunks_exact(LANES) {
            for l in 0..LANES {
                acc[l] += c[l];
            }
        }
        total += lane_sum(&acc);
    }
    total
}

/// Sum of the lanes, in f64.
#[inline(always)]
fn lane_sum(v: &[f32; LANES]) -> f64 {
    v.iter().map(|&x| x as f64).sum()
}

crate::filter::multiversion! {
/// One pass of the two-line fit: per line `k`, the `|g|^2`-weighted sums
/// over its edge band (`[sum w, sum w dx, sum w dy, sum w dx^2, sum w dx dy,
/// sum w dy^2, half-edge on the negative side, on the positive side]`,
/// offsets from `q`). Branch-free over [`LANES`] lanes so it vectorizes.
#[allow(clippy::too_many_arguments)]
fn line_sums(
    px: &Pixels,
    q: Vector2<f64>,
    normals: [Vector2<f64>; 2],
    r2: f64,
    band: f64,
    keep_out: f64,
    cos2: f64,
) -> [[f64; 8]; 2] {
    let (qx, qy) = (q.x as f32, q.y as f32);
    let (n0x, n0y, n1x, n1y) = (normals[0].x as f32, normals[0].y as f32, normals[1].x as f32, normals[1].y as f32);
    let (r2, band, keep_out, cos2) = (r2 as f32, band as f32, keep_out as f32, cos2 as f32);
    let mut out = [[0.0f64; 8]; 2];
    for block in 0..px.len().div_ceil(BLOCK) {
        let range = block * BLOCK..(block * BLOCK + BLOCK).min(px.len());
        // Per line: sum w, w dx, w dy, w dx^2, w dx dy, w dy^2 and the
        // half-edge on the positive side, lane by lane.
        let mut acc = [[[0f32; LANES]; 7]; 2];
        let chunks = px.x[range.clone()]
            .chunks_exact(LANES)
            .zip(px.y[range.clone()].chunks_exact(LANES))
            .zip(px.gx[range.clone()].chunks_exact(LANES))
            .zip(px.gy[range.clone()].chunks_exact(LANES))
            .zip(px.m2[range].chunks_exact(LANES));
        for ((((x, y), gx), gy), m2) in chunks {
            // Every step lane-wise and branch-free (`&`, selects), so the
            // compiler keeps the lanes in one vector register.
            let mut dx = [0f32; LANES];
            let mut dy = [0f32; LANES];
            let mut w = [[0f32; LANES]; 2];
            let mut pos = [[0f32; LANES]; 2];
            for l in 0..LANES {
                dx[l] = x[l] - qx;
                dy[l] = y[l] - qy;
                let inside = dx[l] * dx[l] + dy[l] * dy[l] < r2;
                let s0 = n0x * dx[l] + n0y * dy[l];
                let s1 = n1x * dx[l] + n1y * dy[l];
                let g0 = gx[l] * n0x + gy[l] * n0y;
                let g1 = gx[l] * n1x + gy[l] * n1y;
                // |g . n| >= cos_tol |g|, squared.
                let c = cos2 * m2[l];
                let keep0 = inside & (s0.abs() <= band) & (s1.abs() >= keep_out) & (g0 * g0 >= c);
                let keep1 = inside & (s1.abs() <= band) & (s0.abs() >= keep_out) & (g1 * g1 >= c);
                w[0][l] = if keep0 { m2[l] } else { 0.0 };
                w[1][l] = if keep1 { m2[l] } else { 0.0 };
                pos[0][l] = if s1 > 0.0 { w[0][l] } else { 0.0 };
                pos[1][l] = if s0 > 0.0 { w[1][l] } else { 0.0 };
            }
            for k in 0..2 {
                let a = &mut acc[k];
                for l in 0..LANES {
                    let wk = w[k][l];
                    let (wx, wy) = (wk * dx[l], wk * dy[l]);
                    a[0][l] += wk;
                    a[1][l] += wx;
                    a[2][l] += wy;
                    a[3][l] += wx * dx[l];
                    a[4][l] += wx * dy[l];
                    a[5][l] += wy * dy[l];
                    a[6][l] += pos[k][l];
                }
            }
        }
        for k in 0..2 {
            for j in 0..7 {
                out[k][j] += lane_sum(&acc[k][j]);
            }
        }
    }
    for o in &mut out {
        // Negative side = all - positive side (it is only compared with
        // the positive one, so the rounding does not matter).
        o[7] = o[6];
        o[6] = o[0] - o[7];
    }
    out
}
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
    let mut prof = [0f64; MAX_PROFILE];
    let prof = &mut prof[..count];
    let spread = 0.12 * len;
    // Every sample lies in the box of the profiles' end points: one bounds
    // test for all of them (the sampling loop is this function's cost).
    let ends = [-1.0, 1.0].map(|o| {
        let base = mid + t * (spread * o);
        [
            base + n * -half,
            base + n * (-half + (count - 1) as f64 * step),
        ]
    });
    // (A margin for the rounding of the points in between.)
    let (wm, hm) = (
        img.width() as f64 - 1.0 - 1e-6,
        img.height() as f64 - 1.0 - 1e-6,
    );
    let inside = ends
        .iter()
        .flatten()
        .all(|p| p.x >= 0.0 && p.y >= 0.0 && p.x < wm && p.y < hm);
    if !inside {
        return None;
    }
    let bases = [-1.0, 0.0, 1.0].map(|o| mid + t * (spread * o));
    let (data, stride) = (img.data(), img.stride());
    // (The same operations in the same order as sampling each point on its
    // own, in one loop the compiler can keep in registers.)
    for (k, v) in prof.iter_mut().enumerate() {
        let s = -half + k as f64 * step;
        let (sx, sy) = (n.x * s, n.y * s);
        let mut sum = 0.0;
        for b in &bases {
            sum += bilinear_u8(data, stride, b.x + sx, b.y + sy);
        }
        *v = sum / 3.0;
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

/// Samples of an edge profile at most: `2 * 10 / 0.5 + 1`.
const MAX_PROFILE: usize = 41;

/// Bilinear sample of an 8-bit image at a point the caller has checked
/// (`0 <= x, x + 1 < width`, same for y).
#[inline(always)]
fn bilinear_u8(data: &[u8], stride: usize, x: f64, y: f64) -> f64 {
    // Non-negative: truncation is floor (and much cheaper than `floor()` on
    // the baseline x86-64 target). Through i32 (image sides are far below
    // 2^31): the conversions between f64 and usize take a dozen
    // instructions each on that target, those with i32 one or two.
    let (xi, yi) = (x as i32, y as i32);
    let fx = x - xi as f64;
    let fy = y - yi as f64;
    let (x0, y0) = (xi as usize, yi as usize);
    // Wrapping index arithmetic: in range by the caller's check (and the
    // slice indexing below still checks), while the release profile's
    // overflow checks made this the loop's cost.
    let i = y0.wrapping_mul(stride).wrapping_add(x0);
    let j = i.wrapping_add(stride);
    let (top, bot) = (&data[i..i.wrapping_add(2)], &data[j..j.wrapping_add(2)]);
    let (a, b) = (top[0] as f64, top[1] as f64);
    let (c, d) = (bot[0] as f64, bot[1] as f64);
    let top = a * (1.0 - fx) + b * fx;
    let bot = c * (1.0 - fx) + d * fx;
    top * (1.0 - fy) + bot * fy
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
            let r = refine_corner(
                &mut Scratch::default(),
                &v.image.view(),
                init,
                20.0,
                3.0,
                1.0,
                blur,
            )
            .expect("refined");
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
        let s = &mut Scratch::default();
        assert!(refine_corner(s, &img, Vector2::new(2.0, 2.0), 6.0, 2.0, 1.0, 1.5).is_none());
        assert!(refine_corner(s, &img, Vector2::new(f64::NAN, 2.0), 6.0, 2.0, 1.0, 1.5).is_none());
        assert!(refine_corner(s, &img, Vector2::new(16.0, 16.0), 6.0, 2.0, 1.0, 1.5).is_none());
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

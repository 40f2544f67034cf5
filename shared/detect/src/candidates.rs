//! X-corner candidates: local maxima of the saddle response, each verified by
//! a ring test that also measures the corner's two edge directions and its
//! polarity (which diagonal is bright).

use nalgebra::Vector2;

use crate::filter::{multiversion, Plane};

/// Rank of the peak whose response sets the relative threshold.
const RELATIVE_RANK: usize = 16;
/// Fraction of that response below which peaks are dropped.
const RELATIVE_FLOOR: f32 = 0.03;

/// Samples on the verification ring (one bit each of a `u32` mask).
const RING_SAMPLES: usize = 32;
const _: () = assert!(RING_SAMPLES == u32::BITS as usize);

/// A verified X-corner at the detection level.
#[derive(Debug, Clone)]
pub(crate) struct Candidate {
    /// Position at the detection level (sub-pixel from the response peak).
    pub pos: Vector2<f64>,
    /// Unit directions of the two edge lines through the corner (each defined
    /// up to sign).
    pub edges: [Vector2<f64>; 2],
    /// Doubled-angle unit vector of the bisector of the bright sectors.
    /// Adjacent corners of a chessboard have perpendicular bisectors, so this
    /// dot product is negative between neighbours and positive between
    /// diagonal neighbours.
    pub polarity: Vector2<f64>,
    /// Saddle response at the peak.
    pub strength: f32,
    /// Bright minus dark level on the ring (grey levels).
    pub contrast: f32,
    /// See [`Ring::centre_offset`].
    pub centre_offset: f32,
}

impl Candidate {
    /// Whether `other` has the polarity of an edge-adjacent corner.
    pub fn opposite_polarity(&self, other: &Candidate) -> bool {
        self.polarity.dot(&other.polarity) < -0.3
    }

    /// The smallest angle (radians, 0..pi/2) between direction `d` and either
    /// edge line of this corner.
    pub fn edge_angle_to(&self, d: &Vector2<f64>) -> f64 {
        let n = d.norm();
        if n == 0.0 {
            return std::f64::consts::FRAC_PI_2;
        }
        let c = self
            .edges
            .iter()
            .map(|e| (e.dot(d) / n).abs())
            .fold(0.0, f64::max);
        c.min(1.0).acos()
    }
}

/// Unit circle at the ring's sample angles, computed once.
fn ring_table() -> &'static [(f64, f64); RING_SAMPLES] {
    static TABLE: std::sync::OnceLock<[(f64, f64); RING_SAMPLES]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [(0.0, 0.0); RING_SAMPLES];
        for (k, e) in t.iter_mut().enumerate() {
            let a = k as f64 * std::f64::consts::TAU / RING_SAMPLES as f64;
            *e = (a.cos(), a.sin());
        }
        t
    })
}

/// The ring's sample directions as separate cosine and sine arrays (the
/// same values as [`ring_table`]), for the vector sampler.
#[cfg(target_arch = "x86_64")]
fn ring_table_soa() -> &'static ([f64; RING_SAMPLES], [f64; RING_SAMPLES]) {
    static TABLE: std::sync::OnceLock<([f64; RING_SAMPLES], [f64; RING_SAMPLES])> =
        std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let t = ring_table();
        (t.map(|e| e.0), t.map(|e| e.1))
    })
}

/// All samples of the ring of radius `r` around (x, y), four at a time
/// with AVX2: bit for bit [`Plane::sample_inside`] at each point
/// (the same operations in the same order, no FMA; truncation is floor as
/// the points are not negative). One sample at a time, the position,
/// rounding, indexing and bounds checks made a sample cost about 45
/// instructions, and the samples most of the ring test, which is the
/// largest cost of a cluttered frame. Returns false, with `out`
/// untouched, unless every pixel the ring reads is inside the plane
/// (checked here on the ring's bounding box, so the loads never read
/// outside the buffer whatever the caller passes).
///
/// # Safety
///
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn ring_samples_avx2(
    img: &Plane,
    x: f64,
    y: f64,
    r: f64,
    out: &mut [f32; RING_SAMPLES],
) -> bool {
    use std::arch::x86_64::*;
    let w = img.w;
    let len = img.data.len();
    // Every point x + r cos, y + r sin lies in [x - r, x + r] x [y - r,
    // y + r] (|cos|, |sin| <= 1 and rounding is monotone), so it reads
    // pixels (xi, yi) .. (xi + 1, yi + 1) with 0 <= xi, xi + 1 <= xm and
    // yi + 1 <= ym; indices fit an i32.
    if !(x - r >= 0.0 && y - r >= 0.0 && x + r < 1e9 && y + r < 1e9) || len > i32::MAX as usize {
        return false;
    }
    let (xm, ym) = ((x + r) as usize + 1, (y + r) as usize + 1);
    if !(xm < w && ym * w + xm < len) {
        return false;
    }
    let (cx, sy) = ring_table_soa();
    let base = img.data.as_ptr();
    // SAFETY (here and below): AVX2 is available (the caller's contract);
    // the vector loads read 4 of the 32 table entries per block; the pixel
    // loads read indices yi * w + xi (+ 1, + w, + w + 1) of `img.data`, all
    // below `len` by the check above.
    unsafe {
        let (vx, vy, vr) = (_mm256_set1_pd(x), _mm256_set1_pd(y), _mm256_set1_pd(r));
        let vw = _mm_set1_epi32(w as i32);
        for blk in 0..RING_SAMPLES / 4 {
            let c = _mm256_loadu_pd(cx.as_ptr().add(4 * blk));
            let sn = _mm256_loadu_pd(sy.as_ptr().add(4 * blk));
            let px = _mm256_add_pd(vx, _mm256_mul_pd(vr, c));
            let py = _mm256_add_pd(vy, _mm256_mul_pd(vr, sn));
            let xi = _mm256_cvttpd_epi32(px);
            let yi = _mm256_cvttpd_epi32(py);
            let fx = _mm256_cvtpd_ps(_mm256_sub_pd(px, _mm256_cvtepi32_pd(xi)));
            let fy = _mm256_cvtpd_ps(_mm256_sub_pd(py, _mm256_cvtepi32_pd(yi)));
            let mut i = [0i32; 4];
            _mm_storeu_si128(
                i.as_mut_ptr().cast(),
                _mm_add_epi32(_mm_mullo_epi32(yi, vw), xi),
            );
            // Plain loads, not gathers: AVX2 gathers are slow on some CPUs
            // (this one's, an AMD EPYC, took as long as the scalar code).
            let at = |o: usize| {
                let p = |k: usize| *base.add(i[k] as usize + o);
                _mm_setr_ps(p(0), p(1), p(2), p(3))
            };
            let (a, b, cc, d) = (at(0), at(1), at(w), at(w + 1));
            let top = _mm_add_ps(a, _mm_mul_ps(_mm_sub_ps(b, a), fx));
            let bot = _mm_add_ps(cc, _mm_mul_ps(_mm_sub_ps(d, cc), fx));
            let v = _mm_add_ps(top, _mm_mul_ps(_mm_sub_ps(bot, top), fy));
            _mm_storeu_ps(out.as_mut_ptr().add(4 * blk), v);
        }
    }
    true
}

/// Result of the ring test at one point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ring {
    pub edges: [Vector2<f64>; 2],
    pub polarity: Vector2<f64>,
    pub contrast: f32,
    /// The level at the centre minus the angular mean of the sectors (dark
    /// level plus the bright sectors' share of the ring times the
    /// contrast), in units of bright minus dark sector level. At an
    /// X-junction the blurred centre is that mean (about 0, whatever the
    /// sector widths); on a thin line, whose two crossings of the ring look
    /// like two narrow sectors of one colour, the centre lies on the line
    /// and the offset is far from 0 (towards the narrow sectors' level).
    /// Also far from 0 where the ring reaches past the four squares around
    /// a corner (squares smaller than the ring at the detection level).
    pub centre_offset: f32,
}

multiversion! {
/// Test whether the intensities on a circle of radius `r` around (x, y) show
/// the four alternating sectors of a chessboard X-corner: exactly four
/// crossings of the mid level, opposite crossings about pi apart, opposite
/// sectors of the same level. (With AVX2 for the rounding instructions:
/// without SSE4.1 every `floor` is a library call.)
pub(crate) fn ring_test(img: &Plane, x: f64, y: f64, r: f64, min_contrast: f32) -> Option<Ring> {
    let mut s = [0f32; RING_SAMPLES];
    let step = std::f64::consts::TAU / RING_SAMPLES as f64;
    let table = ring_table();
    // Away from the border (nearly always) the clamping of `sample` is a
    // no-op and can be skipped; a margin covers the rounding of the ring.
    let inside = x - r >= 1e-6
        && y - r >= 1e-6
        && x + r < (img.w as f64 - 1.0) - 1e-6
        && y + r < (img.h as f64 - 1.0) - 1e-6;
    let sample = |x: f64, y: f64| {
        if inside {
            img.sample_inside(x, y)
        } else {
            img.sample(x, y)
        }
    };
    // With AVX2 the whole ring at once, in less than the scalar code takes
    // for the eight samples below.
    #[allow(unused_mut)]
    let mut all = false;
    #[cfg(target_arch = "x86_64")]
    if inside && std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        all = unsafe { ring_samples_avx2(img, x, y, r, &mut s) };
    }
    // Every fourth sample first: most peaks of a noisy or flat frame fail
    // the contrast test on those alone, at a quarter of the cost.
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    for k in (0..RING_SAMPLES).step_by(4) {
        let v = if all {
            s[k]
        } else {
            let (c, sn) = table[k];
            sample(x + r * c, y + r * sn)
        };
        s[k] = v;
        lo = lo.min(v);
        hi = hi.max(v);
    }
    // (Half the contrast: eight samples can miss the extremes.)
    if !(hi - lo >= 0.5 * min_contrast) {
        return None;
    }
    // Point symmetry: opposite samples of an X-junction lie in sectors of
    // one colour (all four pairs, bar those on an edge line); across a
    // plain edge they lie on opposite sides. Clutter is mostly edges.
    let mid = 0.5 * (lo + hi);
    let same_side = (0..4)
        .filter(|&i| (s[4 * i] > mid) == (s[4 * i + 16] > mid))
        .count();
    if same_side < 2 {
        return None;
    }
    for k in 0..RING_SAMPLES {
        if k % 4 != 0 && !all {
            let (c, sn) = table[k];
            s[k] = sample(x + r * c, y + r * sn);
        }
    }
    // (Compares, not `f32::min`/`max`, whose NaN rule costs a few
    // instructions each; the same values, as samples are never NaN.)
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    for &v in &s {
        if v < lo {
            lo = v;
        }
        if v > hi {
            hi = v;
        }
    }
    let contrast = hi - lo;
    if !(contrast >= min_contrast) {
        return None;
    }
    let thr = 0.5 * (lo + hi);
    // Crossings of the mid level (between samples k and k + 1, bit k), and
    // exactly four of them: counted on a bit mask of the bright samples,
    // cheaper than a branch per sample on clutter, where most rings fail.
    // (Shifted in by one from the last sample: a variable shift carries an
    // overflow check per sample in this profile.)
    let bright = s
        .iter()
        .rev()
        .fold(0u32, |m, &v| (m << 1) | (v > thr) as u32);
    let mut cross = bright ^ bright.rotate_right(1);
    if cross.count_ones() != 4 {
        return None;
    }
    // As fractional sample positions.
    let mut crossings = [0f64; 4];
    // Sector after the first crossing is bright when its sample is.
    let first_bright = bright & (1 << ((cross.trailing_zeros() as usize + 1) % RING_SAMPLES)) != 0;
    for c in crossings.iter_mut() {
        let k = cross.trailing_zeros() as usize;
        cross &= cross - 1;
        let (a, b) = (s[k], s[(k + 1) % RING_SAMPLES]);
        let f = ((thr - a) / (b - a)) as f64;
        *c = k as f64 + f;
    }
    // Sector lengths and mean levels.
    let mut means = [0f32; 4];
    for i in 0..4 {
        let start = crossings[i];
        let end = if i == 3 {
            crossings[0] + RING_SAMPLES as f64
        } else {
            crossings[i + 1]
        };
        if end - start < 1.8 {
            return None;
        }
        // The samples strictly inside the sector (k < end for an integer k
        // is k < ceil(end)).
        let (mut sum, mut cnt) = (0f32, 0f32);
        for k in start.floor() as usize + 1..end.ceil() as usize {
            sum += s[k % RING_SAMPLES];
            cnt += 1.0;
        }
        means[i] = if cnt > 0.0 { sum / cnt } else { thr };
    }
    // Opposite sectors share a level; bright and dark are well apart.
    let (b0, b1, d0, d1) = if first_bright {
        (means[0], means[2], means[1], means[3])
    } else {
        (means[1], means[3], means[0], means[2])
    };
    if (b0 - b1).abs() > 0.45 * contrast || (d0 - d1).abs() > 0.45 * contrast {
        return None;
    }
    if b0.min(b1) - d0.max(d1) < 0.4 * contrast {
        return None;
    }
    let ang = crossings.map(|c| c * step);
    let pi = std::f64::consts::PI;
    let opposite = |a: f64, b: f64| {
        let d = (b - a - pi).abs();
        d < 0.6
    };
    if !opposite(ang[0], ang[2]) || !opposite(ang[1], ang[3]) {
        return None;
    }
    let axial_mean = |a: f64, b: f64| {
        let v = Vector2::new(
            (2.0 * a).cos() + (2.0 * b).cos(),
            (2.0 * a).sin() + (2.0 * b).sin(),
        );
        let t = 0.5 * v.y.atan2(v.x);
        Vector2::new(t.cos(), t.sin())
    };
    let e0 = axial_mean(ang[0], ang[2]);
    let e1 = axial_mean(ang[1], ang[3]);
    // The two edges must not be nearly parallel.
    if e0.dot(&e1).abs() > 0.94 {
        return None;
    }
    // Bisector of the bright sectors (doubled angle).
    let (bs, be) = if first_bright {
        (ang[0], ang[1])
    } else {
        (ang[1], ang[2])
    };
    let mid = 0.5 * (bs + be);
    let polarity = Vector2::new((2.0 * mid).cos(), (2.0 * mid).sin());
    // The bright sectors' share of the ring, from the crossings.
    let bright_share = if first_bright {
        (crossings[1] - crossings[0]) + (crossings[3] - crossings[2])
    } else {
        (crossings[2] - crossings[1]) + (crossings[0] + RING_SAMPLES as f64 - crossings[3])
    } / RING_SAMPLES as f64;
    let (bright, dark) = (0.5 * (b0 + b1), 0.5 * (d0 + d1));
    let expected = dark + bright_share as f32 * (bright - dark);
    let centre_offset = (sample(x, y) - expected) / (bright - dark);
    Some(Ring {
        edges: [e0, e1],
        polarity,
        contrast,
        centre_offset,
    })
}
}

multiversion! {
    /// Local maxima of `response` above `min_response` at least `border`
    /// from the edges, as (response, x, y) in scan order. (With AVX2 the
    /// test of eight pixels at once against the threshold, which is most of
    /// the scan, is a single vector compare.)
    fn response_peaks(response: &Plane, border: usize, min_response: f32) -> Vec<(f32, usize, usize)> {
        let (w, h) = (response.w, response.h);
        let mut peaks: Vec<(f32, usize, usize)> = Vec::new();
        // Eight values from `r[at..]`.
        fn eight(r: &[f32], at: usize) -> Option<&[f32; 8]> {
            r.get(at..at + 8).and_then(|c| c.try_into().ok())
        }
        for y in border..h - border {
            let row = &response.data[y * w..(y + 1) * w];
            let up = &response.data[(y - 1) * w..y * w];
            let dn = &response.data[(y + 1) * w..(y + 2) * w];
            let mut x = border;
            let end = w - border;
            while x < end {
                // Most of a frame is far below the threshold: skip eight such
                // pixels at once (each would fail the first test below, so the
                // peaks found are the same); eight with some above it (many,
                // on clutter) are tested at once without a branch per test
                // (with AVX2, vector compares), and only their peaks visited.
                if let Some(c) = eight(row, x).filter(|_| x + 8 <= end) {
                    if !c.iter().fold(false, |a, &v| a | (v > min_response)) {
                        x += 8;
                        continue;
                    }
                    let n = [
                        eight(row, x - 1),
                        eight(row, x + 1),
                        eight(up, x - 1),
                        eight(up, x),
                        eight(up, x + 1),
                        eight(dn, x - 1),
                        eight(dn, x),
                        eight(dn, x + 1),
                    ];
                    if let [Some(l), Some(r), Some(ul), Some(u), Some(ur), Some(dl), Some(d), Some(dr)] = n {
                        // Byte i is 1 where pixel x + i is a peak (the same
                        // tests as below).
                        let mut hit = [0u8; 8];
                        for i in 0..8 {
                            let v = c[i];
                            hit[i] = ((v > min_response)
                                & (v >= l[i])
                                & (v > r[i])
                                & (v >= ul[i])
                                & (v >= u[i])
                                & (v >= ur[i])
                                & (v > dl[i])
                                & (v > d[i])
                                & (v > dr[i])) as u8;
                        }
                        let mut bits = u64::from_le_bytes(hit);
                        while bits != 0 {
                            let i = (bits.trailing_zeros() / 8) as usize;
                            bits &= bits - 1;
                            peaks.push((c[i], x + i, y));
                        }
                        x += 8;
                        continue;
                    }
                }
                let v = row[x];
                if v > min_response
                    && v >= row[x - 1]
                    && v > row[x + 1]
                    && v >= up[x - 1]
                    && v >= up[x]
                    && v >= up[x + 1]
                    && v > dn[x - 1]
                    && v > dn[x]
                    && v > dn[x + 1]
                {
                    peaks.push((v, x, y));
                    x += 2;
                    continue;
                }
                x += 1;
            }
        }
        peaks
    }
}

/// Find and verify X-corner candidates.
///
/// `response` is the saddle response of `smooth`; at most `max_candidates`
/// of the strongest local maxima above `min_response` are ring-tested.
pub(crate) fn find_candidates(
    smooth: &Plane,
    response: &Plane,
    min_response: f32,
    max_candidates: usize,
    ring_radius: f64,
    min_contrast: f32,
) -> Vec<Candidate> {
    let (w, h) = (response.w, response.h);
    let border = (ring_radius.ceil() as usize + 1).max(2);
    if w <= 2 * border || h <= 2 * border {
        return Vec::new();
    }
    let mut peaks = response_peaks(response, border, min_response);
    // Strongest first (ties in scan order); bounded work however cluttered
    // the frame is. Only the ranks that matter are ordered: a full sort of
    // the thousands of peaks of a line-cluttered frame cost more than the
    // response.
    let order = |a: &(f32, usize, usize), b: &(f32, usize, usize)| {
        b.0.total_cmp(&a.0).then((a.2, a.1).cmp(&(b.2, b.1)))
    };
    // Noise on strong edges makes weak peaks in proportion to the contrast;
    // corners of one board have responses within a small factor of each
    // other, so peaks far below the strong ones are not worth a ring test.
    if peaks.len() > RELATIVE_RANK {
        let reference = peaks.select_nth_unstable_by(RELATIVE_RANK, order).1 .0;
        let floor = RELATIVE_FLOOR * reference;
        peaks.retain(|p| p.0 >= floor);
    }
    if peaks.len() > max_candidates {
        peaks.select_nth_unstable_by(max_candidates, order);
        peaks.truncate(max_candidates);
    }
    // The survivors are ordered (strongest first) once tested: the ring
    // test does not depend on the order, and few peaks of clutter pass.
    let mut out = Vec::with_capacity(peaks.len());
    for &(v, x, y) in &peaks {
        // Quadratic peak interpolation in x and y separately.
        let fit = |m: f32, c: f32, p: f32| {
            let den = m - 2.0 * c + p;
            if den < 0.0 {
                (0.5 * (m - p) / den).clamp(-0.5, 0.5) as f64
            } else {
                0.0
            }
        };
        let dx = fit(response.at(x - 1, y), v, response.at(x + 1, y));
        let dy = fit(response.at(x, y - 1), v, response.at(x, y + 1));
        let px = x as f64 + dx;
        let py = y as f64 + dy;
        if let Some(ring) = ring_test(smooth, px, py, ring_radius, min_contrast) {
            let c = Candidate {
                pos: Vector2::new(px, py),
                edges: ring.edges,
                polarity: ring.polarity,
                strength: v,
                contrast: ring.contrast,
                centre_offset: ring.centre_offset,
            };
            out.push(((v, x, y), c));
        }
    }
    out.sort_unstable_by(|a, b| order(&a.0, &b.0));
    out.into_iter().map(|(_, c)| c).collect()
}

/// Polarity classes of the seed index: equal arcs of the polarity's doubled
/// angle.
const POLARITY_CLASSES: usize = 8;

/// A candidate's polarity class (see [`SpatialIndex::by_polarity`]).
fn polarity_class(polarity: &Vector2<f64>) -> usize {
    let a = polarity.y.atan2(polarity.x) + std::f64::consts::PI;
    ((a / std::f64::consts::TAU * POLARITY_CLASSES as f64) as usize) % POLARITY_CLASSES
}

/// A uniform bucket grid over candidate positions for neighbour queries,
/// optionally split by polarity class (one grid of buckets per class). The
/// buckets are one array (counting sort), class by class, row by row, each
/// bucket's candidates in index order, so a row of buckets is one slice.
pub(crate) struct SpatialIndex {
    cell: f64,
    cols: usize,
    rows: usize,
    /// Polarity classes per bucket (1: not split).
    classes: usize,
    /// `items[start[b]..start[b + 1]]` are the candidates of slot `b`
    /// (class `b / (cols * rows)`, bucket `b % (cols * rows)`).
    start: Vec<u32>,
    items: Vec<u32>,
}

impl SpatialIndex {
    pub fn new(cands: &[Candidate], w: usize, h: usize, cell: f64) -> Self {
        Self::build(cands, w, h, cell, 1)
    }

    /// An index whose buckets are split by polarity class, for
    /// [`Self::for_each_near_opposite`].
    pub fn by_polarity(cands: &[Candidate], w: usize, h: usize, cell: f64) -> Self {
        Self::build(cands, w, h, cell, POLARITY_CLASSES)
    }

    fn build(cands: &[Candidate], w: usize, h: usize, cell: f64, classes: usize) -> Self {
        let cols = ((w as f64 / cell).ceil() as usize).max(1);
        let rows = ((h as f64 / cell).ceil() as usize).max(1);
        let slot = |c: &Candidate| {
            let bx = ((c.pos.x / cell) as usize).min(cols - 1);
            let by = ((c.pos.y / cell) as usize).min(rows - 1);
            let class = if classes > 1 {
                polarity_class(&c.polarity)
            } else {
                0
            };
            (class * rows + by) * cols + bx
        };
        let slots: Vec<usize> = cands.iter().map(slot).collect();
        let mut start = vec![0u32; cols * rows * classes + 1];
        for &b in &slots {
            start[b + 1] += 1;
        }
        for b in 1..start.len() {
            start[b] += start[b - 1];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; cands.len()];
        for (i, &b) in slots.iter().enumerate() {
            items[fill[b] as usize] = i as u32;
            fill[b] += 1;
        }
        Self {
            cell,
            cols,
            rows,
            classes,
            start,
            items,
        }
    }

    /// The bucket range covering the disc of `radius` around `p`.
    fn bucket_range(&self, p: &Vector2<f64>, radius: f64) -> Option<[usize; 4]> {
        if !(p.x.is_finite() && p.y.is_finite() && radius.is_finite()) {
            return None;
        }
        let x0 = ((p.x - radius) / self.cell).floor().max(0.0) as usize;
        let y0 = ((p.y - radius) / self.cell).floor().max(0.0) as usize;
        let x1 = (((p.x + radius) / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let y1 = (((p.y + radius) / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        (x0 <= x1 && y0 <= y1).then_some([x0, y0, x1, y1])
    }

    /// Call `f` with every candidate index within `radius` of `p`'s bucket
    /// neighbourhood (a superset of the disc; callers check the distance).
    pub fn for_each_near(&self, p: &Vector2<f64>, radius: f64, mut f: impl FnMut(usize)) {
        let Some([x0, y0, x1, y1]) = self.bucket_range(p, radius) else {
            return;
        };
        for class in 0..self.classes {
            self.for_each_in_class(class, [x0, y0, x1, y1], &mut f);
        }
    }

    /// Every candidate of polarity class `class` in the buckets `range`.
    fn for_each_in_class(&self, class: usize, range: [usize; 4], f: &mut impl FnMut(usize)) {
        let [x0, y0, x1, y1] = range;
        for by in y0..=y1 {
            let row = (class * self.rows + by) * self.cols;
            let (a, b) = (self.start[row + x0], self.start[row + x1 + 1]);
            for &i in &self.items[a as usize..b as usize] {
                f(i as usize);
            }
        }
    }

    /// [`Self::for_each_near`] restricted to the polarity classes that can
    /// hold a candidate of the opposite polarity to `polarity` (see
    /// [`Candidate::opposite_polarity`]; a superset, callers check it).
    /// Edge neighbours of a chessboard corner have the opposite polarity,
    /// so a seed's search skips about half of the candidates.
    pub fn for_each_near_opposite(
        &self,
        p: &Vector2<f64>,
        radius: f64,
        polarity: &Vector2<f64>,
        mut f: impl FnMut(usize),
    ) {
        let k = self.classes;
        if k == 1 {
            return self.for_each_near(p, radius, f);
        }
        let Some(range) = self.bucket_range(p, radius) else {
            return;
        };
        // Opposite means a doubled-angle difference beyond acos(-0.3), so
        // within pi - acos(-0.3) of the antipode; the margin covers rounding.
        let half = std::f64::consts::PI - (-0.3f64).acos() + 0.02;
        let w = std::f64::consts::TAU / k as f64;
        let anti = polarity.y.atan2(polarity.x) + 2.0 * std::f64::consts::PI;
        let first = ((anti - half) / w).floor() as usize;
        let last = ((anti + half) / w).floor() as usize;
        for class in first..=last.min(first + k - 1) {
            self.for_each_in_class(class % k, range, &mut f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_candidates(n: usize, w: f64, h: f64, seed: u64) -> Vec<Candidate> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let t: f64 = rng.random_range(-4.0..4.0);
                let e: f64 = rng.random_range(0.0..3.2);
                Candidate {
                    pos: Vector2::new(rng.random_range(0.0..w), rng.random_range(0.0..h)),
                    edges: [
                        Vector2::new(e.cos(), e.sin()),
                        Vector2::new(-e.sin(), e.cos()),
                    ],
                    polarity: Vector2::new(t.cos(), t.sin()),
                    strength: 1.0,
                    contrast: 50.0,
                    centre_offset: 0.0,
                }
            })
            .collect()
    }

    /// The vector ring sampler gives the scalar sampler's bits at every
    /// point, and refuses rings that reach outside the plane.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_ring_samples_equal_scalar_ones() {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (w, h) = (97usize, 61usize);
        let mut img = Plane::new(w, h);
        img.data
            .iter_mut()
            .for_each(|v| *v = rng.random_range(0.0..255.0));
        let table = ring_table();
        let mut tested = 0;
        for _ in 0..2000 {
            let r: f64 = rng.random_range(1.0..6.0);
            let x: f64 = rng.random_range(-2.0..w as f64 + 2.0);
            let y: f64 = rng.random_range(-2.0..h as f64 + 2.0);
            let mut out = [f32::NAN; RING_SAMPLES];
            // SAFETY: AVX2 is available (checked above).
            let ok = unsafe { ring_samples_avx2(&img, x, y, r, &mut out) };
            let inside = x - r >= 0.0
                && y - r >= 0.0
                && ((x + r) as usize + 1) < w
                && ((y + r) as usize + 1) < h;
            assert_eq!(ok, inside, "at ({x}, {y}) radius {r}");
            if ok {
                tested += 1;
                for (k, &(c, sn)) in table.iter().enumerate() {
                    let v = img.sample_inside(x + r * c, y + r * sn);
                    assert_eq!(
                        out[k].to_bits(),
                        v.to_bits(),
                        "sample {k} at ({x}, {y}) radius {r}"
                    );
                }
            } else {
                assert!(out.iter().all(|v| v.is_nan()));
            }
        }
        assert!(tested > 500);
    }

    /// The polarity-split search finds every candidate of opposite polarity
    /// in the disc that the plain search finds (and the plain index visits
    /// each bucket's candidates in index order, as the seeds rely on).
    #[test]
    fn opposite_polarity_search_misses_nothing() {
        let (w, h) = (640usize, 360usize);
        let cands = random_candidates(3000, w as f64, h as f64, 7);
        let plain = SpatialIndex::new(&cands, w, h, 16.0);
        let split = SpatialIndex::by_polarity(&cands, w, h, 45.0);
        let mut checked = 0;
        for (a, ca) in cands.iter().enumerate().step_by(7) {
            for r in [10.0, 45.0, 180.0] {
                let keep = |b: usize| {
                    b != a && ca.opposite_polarity(&cands[b]) && (cands[b].pos - ca.pos).norm() <= r
                };
                let mut want = Vec::new();
                plain.for_each_near(&ca.pos, r, |b| want.push(b));
                let mut visited = want.clone();
                visited.sort_unstable();
                visited.dedup();
                assert_eq!(visited.len(), want.len(), "a bucket visited twice");
                want.retain(|&b| keep(b));
                let mut got = Vec::new();
                split.for_each_near_opposite(&ca.pos, r, &ca.polarity, |b| got.push(b));
                got.retain(|&b| keep(b));
                want.sort_unstable();
                got.sort_unstable();
                assert_eq!(got, want, "candidate {a}, radius {r}");
                checked += want.len();
            }
        }
        assert!(checked > 1000, "too few neighbours to tell: {checked}");
        // Index order within one bucket of the plain index.
        let mut seen = Vec::new();
        plain.for_each_near(&Vector2::new(8.0, 8.0), 0.0, |b| seen.push(b));
        assert!(!seen.is_empty() && seen.windows(2).all(|p| p[0] < p[1]));
    }
}

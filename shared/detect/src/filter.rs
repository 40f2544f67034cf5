//! Image filters used by the detector: 2x2 box downsampling, separable
//! Gaussian blur and the saddle (negative Hessian determinant) response, all
//! on a float plane so they vectorize and never overflow.

use crate::image::GrayImage;

/// Compile a hot loop twice: as is, and with AVX2 enabled, picked at run
/// time. The baseline x86-64 target (SSE2) cannot widen bytes to floats
/// efficiently, which made these filters 4-6x slower than they need to be.
/// Both versions compute bit-identical results (no fast-math, no FMA
/// contraction), so detections do not depend on the CPU.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx2") {
                    #[target_feature(enable = "avx2")]
                    unsafe fn fast($($arg: $ty),*) -> $ret $body
                    // SAFETY: the CPU supports AVX2 (checked just above).
                    return unsafe { fast($($arg),*) };
                }
            }
            $body
        }
    };
}
pub(crate) use multiversion;

/// A dense float image.
#[derive(Debug, Clone)]
pub(crate) struct Plane {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

thread_local! {
    /// Buffers of dropped planes, reused by the next ones on this thread.
    /// Fresh megabyte-sized allocations are returned to the OS on free and
    /// page-faulted back in on every frame, which cost more than filtering.
    static POOL: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A buffer of `len` floats from the pool when possible. Its contents are
/// whatever the previous plane left (valid floats, never uninitialized
/// memory): callers that do not overwrite every element must zero it.
/// Zeroing megabyte planes that are about to be overwritten showed in
/// profiles of frames without a board.
fn pooled(len: usize) -> Vec<f32> {
    let mut v = POOL
        .with(|p| {
            let mut p = p.borrow_mut();
            let best = p
                .iter()
                .enumerate()
                .filter(|(_, b)| b.capacity() >= len)
                .min_by_key(|(_, b)| b.capacity())
                .map(|(i, _)| i);
            best.map(|i| p.swap_remove(i))
        })
        .unwrap_or_default();
    if v.len() >= len {
        v.truncate(len);
    } else {
        v.resize(len, 0.0);
    }
    v
}

impl Drop for Plane {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.data);
        if v.capacity() > 0 {
            POOL.with(|p| {
                let mut p = p.borrow_mut();
                if p.len() < 8 {
                    p.push(v);
                }
            });
        }
    }
}

impl Plane {
    /// A zeroed plane.
    pub fn new(w: usize, h: usize) -> Self {
        let mut p = Self::overwritten(w, h);
        p.data.fill(0.0);
        p
    }

    /// A plane whose every element the caller is about to write (its
    /// contents are stale values from the pool).
    fn overwritten(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            data: pooled(w * h),
        }
    }

    /// Copy a grayscale image, halving it `levels` times by averaging 2x2
    /// blocks. A pixel (i, j) of the result has its centre at
    /// `2^levels * (i, j) + (2^levels - 1) / 2` in the input (OpenCV pixel
    /// convention), see [`level_to_full`].
    pub fn from_gray_downsampled(img: &GrayImage<'_>, levels: u32) -> Self {
        downsample(img, levels)
    }
}

/// Largest pyramid step done in one pass from the bytes: a block of
/// `8 x 8` bytes sums to at most 16320, which fits the `u16` accumulators.
const MAX_DIRECT_LEVELS: u32 = 3;

multiversion! {
    fn downsample(img: &GrayImage<'_>, levels: u32) -> Plane {
        if levels == 0 {
            let (w, h) = (img.width(), img.height());
            let mut out = Plane::overwritten(w, h);
            for (y, dst) in out.data.chunks_exact_mut(w.max(1)).enumerate().take(h) {
                for (d, &v) in dst.iter_mut().zip(img.row(y)) {
                    *d = v as f32;
                }
            }
            return out;
        }
        // One pass from the bytes: the block sums of `2^levels x 2^levels`
        // bytes, scaled. That is bit-identical to halving repeatedly (every
        // intermediate average is a small multiple of a power of two, exact
        // in f32) and reads the image once, in integer lanes that vectorize
        // on u8 -> u16 widening.
        let direct = levels.min(MAX_DIRECT_LEVELS);
        let b = 1usize << direct;
        let (w, h) = (img.width() >> direct, img.height() >> direct);
        let mut out = Plane::overwritten(w, h);
        let scale = 1.0 / (b * b) as f32;
        let mut acc = vec![0u16; w * b];
        // Wrapping adds: the sums cannot overflow (see MAX_DIRECT_LEVELS),
        // and the release profile's overflow checks would keep these loops
        // scalar.
        for (y, dst) in out.data.chunks_exact_mut(w.max(1)).enumerate().take(h) {
            for (a, &v) in acc.iter_mut().zip(&img.row(b * y)[..w * b]) {
                *a = v as u16;
            }
            for k in 1..b {
                let src = &img.row(b * y + k)[..w * b];
                for (a, &v) in acc.iter_mut().zip(src) {
                    *a = a.wrapping_add(v as u16);
                }
            }
            match b {
                2 => block_sums::<2>(&acc, dst, scale),
                4 => block_sums::<4>(&acc, dst, scale),
                _ => block_sums::<8>(&acc, dst, scale),
            }
        }
        for _ in direct..levels {
            out = out.halved();
        }
        out
    }
}

/// `dst[i] = scale * (sum of acc[B i .. B i + B])`, with the block size a
/// constant so the loop vectorizes.
#[inline(always)]
fn block_sums<const B: usize>(acc: &[u16], dst: &mut [f32], scale: f32) {
    for (d, block) in dst.iter_mut().zip(acc.chunks_exact(B)) {
        let s = block.iter().fold(0u16, |s, &v| s.wrapping_add(v));
        *d = s as f32 * scale;
    }
}

impl Plane {
    /// Average 2x2 blocks: the next pyramid level.
    pub fn halved(&self) -> Plane {
        let (w, h) = (self.w / 2, self.h / 2);
        let mut out = Plane::overwritten(w, h);
        for (y, dst) in out.data.chunks_exact_mut(w.max(1)).enumerate().take(h) {
            let r0 = &self.data[2 * y * self.w..2 * y * self.w + 2 * w];
            let r1 = &self.data[(2 * y + 1) * self.w..(2 * y + 1) * self.w + 2 * w];
            for ((d, a), b) in dst
                .iter_mut()
                .zip(r0.chunks_exact(2))
                .zip(r1.chunks_exact(2))
            {
                *d = (a[0] + a[1] + b[0] + b[1]) * 0.25;
            }
        }
        out
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }

    /// Bilinear sample with clamping at the borders.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> f32 {
        let maxx = (self.w - 1) as f64;
        let maxy = (self.h - 1) as f64;
        let x = x.clamp(0.0, maxx);
        let y = y.clamp(0.0, maxy);
        // Clamped to be non-negative: truncation is floor.
        let x0 = (x as usize).min(self.w.saturating_sub(2));
        let y0 = (y as usize).min(self.h.saturating_sub(2));
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let x1 = (x0 + 1).min(self.w - 1);
        let y1 = (y0 + 1).min(self.h - 1);
        let a = self.at(x0, y0);
        let b = self.at(x1, y0);
        let c = self.at(x0, y1);
        let d = self.at(x1, y1);
        let top = a + (b - a) * fx;
        let bot = c + (d - c) * fx;
        top + (bot - top) * fy
    }

    /// Bilinear sample at a point with `0 <= x < w - 1` and `0 <= y < h - 1`
    /// (the caller checks): [`Plane::sample`] without its clamping, same
    /// value.
    #[inline]
    pub fn sample_inside(&self, x: f64, y: f64) -> f32 {
        // Non-negative: truncation is floor. Through i32 (planes are far
        // smaller than 2^31 a side): f64 <-> usize conversions take a dozen
        // instructions each on the baseline target, and the release
        // profile's overflow checks made the index arithmetic cost more
        // than the sample (in range by the caller's check; the slicing
        // still checks).
        let (xi, yi) = (x as i32, y as i32);
        let fx = (x - xi as f64) as f32;
        let fy = (y - yi as f64) as f32;
        let i = (yi as usize).wrapping_mul(self.w).wrapping_add(xi as usize);
        let j = i.wrapping_add(self.w);
        let (top, bot) = (
            &self.data[i..i.wrapping_add(2)],
            &self.data[j..j.wrapping_add(2)],
        );
        let (a, b, c, d) = (top[0], top[1], bot[0], bot[1]);
        let top = a + (b - a) * fx;
        let bot = c + (d - c) * fx;
        top + (bot - top) * fy
    }

    /// Separable Gaussian blur with standard deviation `sigma` (pixels),
    /// borders replicated.
    pub fn gaussian(&self, sigma: f64) -> Plane {
        gaussian(self, sigma)
    }

    /// See [`saddle_response`].
    pub fn saddle_response(&self) -> Plane {
        saddle_response(self)
    }
}

multiversion! {
    fn gaussian(src: &Plane, sigma: f64) -> Plane {
        let radius = (2.0 * sigma).ceil().max(1.0) as usize;
        let kernel: Vec<f32> = {
            let k: Vec<f64> = (0..=2 * radius)
                .map(|i| {
                    let d = i as f64 - radius as f64;
                    (-d * d / (2.0 * sigma * sigma)).exp()
                })
                .collect();
            let s: f64 = k.iter().sum();
            k.iter().map(|v| (v / s) as f32).collect()
        };
        let (w, h) = (src.w, src.h);
        let mut tmp = Plane::overwritten(w, h);
        let mut padded = vec![0f32; w + 2 * radius];
        for y in 0..h {
            let src = &src.data[y * w..(y + 1) * w];
            padded[radius..radius + w].copy_from_slice(src);
            for i in 0..radius {
                padded[i] = src[0];
                padded[radius + w + i] = src[w - 1];
            }
            let dst = &mut tmp.data[y * w..(y + 1) * w];
            if let Ok(k) = <[f32; 5]>::try_from(&kernel[..]) {
                // The detector's pre-smoothing (sigma 1): one pass per row
                // instead of one per tap.
                // (Not `array::from_fn`: a call per row that cost a tenth of
                // the blur.)
                let taps: [&[f32]; 5] = [
                    &padded[..w],
                    &padded[1..1 + w],
                    &padded[2..2 + w],
                    &padded[3..3 + w],
                    &padded[4..4 + w],
                ];
                for (x, d) in dst.iter_mut().enumerate() {
                    *d = taps5(&k, [taps[0][x], taps[1][x], taps[2][x], taps[3][x], taps[4][x]]);
                }
                continue;
            }
            dst.iter_mut().for_each(|d| *d = 0.0);
            for (k, &kv) in kernel.iter().enumerate() {
                for (d, &p) in dst.iter_mut().zip(&padded[k..k + w]) {
                    *d += kv * p;
                }
            }
        }
        let mut out = Plane::overwritten(w, h);
        let row = |k: usize, y: usize| {
            let sy = (y as isize + k as isize - radius as isize).clamp(0, h as isize - 1) as usize;
            &tmp.data[sy * w..(sy + 1) * w]
        };
        for y in 0..h {
            let dst = &mut out.data[y * w..(y + 1) * w];
            if let Ok(k) = <[f32; 5]>::try_from(&kernel[..]) {
                let taps: [&[f32]; 5] = [row(0, y), row(1, y), row(2, y), row(3, y), row(4, y)];
                for (x, d) in dst.iter_mut().enumerate() {
                    *d = taps5(&k, [taps[0][x], taps[1][x], taps[2][x], taps[3][x], taps[4][x]]);
                }
                continue;
            }
            // Zeroed row by row, while it is in cache.
            dst.fill(0.0);
            for (k, &kv) in kernel.iter().enumerate() {
                for (d, &p) in dst.iter_mut().zip(row(k, y)) {
                    *d += kv * p;
                }
            }
        }
        out
    }
}

/// A five-tap filter, accumulated in the order of the general loop (from
/// zero, tap by tap; no FMA), so both give the same bits.
#[inline(always)]
pub(crate) fn taps5(k: &[f32; 5], p: [f32; 5]) -> f32 {
    let mut d = 0.0f32;
    d += k[0] * p[0];
    d += k[1] * p[1];
    d += k[2] * p[2];
    d += k[3] * p[3];
    d += k[4] * p[4];
    d
}

multiversion! {
    /// Saddle response `Ixy^2 - Ixx Iyy` (the negated Hessian determinant),
    /// clamped at zero: positive at X-junctions, about zero on edges and flat
    /// areas, negative (clamped) on blobs. An X-junction looks the same at
    /// every scale, so one small scale finds corners of squares of any size.
    /// The one-pixel border is zero.
    fn saddle_response(src: &Plane) -> Plane {
        let (w, h) = (src.w, src.h);
        if w < 3 || h < 3 {
            return Plane::new(w, h);
        }
        let mut out = Plane::overwritten(w, h);
        out.data[..w].fill(0.0);
        out.data[(h - 1) * w..].fill(0.0);
        for y in 1..h - 1 {
            let up = &src.data[(y - 1) * w..y * w];
            let mid = &src.data[y * w..(y + 1) * w];
            let dn = &src.data[(y + 1) * w..(y + 2) * w];
            let dst = &mut out.data[y * w..(y + 1) * w];
            dst[0] = 0.0;
            dst[w - 1] = 0.0;
            for x in 1..w - 1 {
                let c = mid[x];
                let ixx = mid[x + 1] - 2.0 * c + mid[x - 1];
                let iyy = dn[x] - 2.0 * c + up[x];
                let ixy = 0.25 * (dn[x + 1] - dn[x - 1] - up[x + 1] + up[x - 1]);
                let v = ixy * ixy - ixx * iyy;
                // A select, not `f32::max` (whose NaN rule stops vectorization).
                dst[x] = if v > 0.0 { v } else { 0.0 };
            }
        }
        out
    }
}

/// Map a coordinate at pyramid level `levels` to full resolution.
#[inline]
pub(crate) fn level_to_full(v: f64, levels: u32) -> f64 {
    let f = (1u32 << levels) as f64;
    v * f + (f - 1.0) * 0.5
}

/// Map a full-resolution coordinate to pyramid level `levels`.
#[cfg(test)]
pub(crate) fn full_to_level(v: f64, levels: u32) -> f64 {
    let f = (1u32 << levels) as f64;
    (v - (f - 1.0) * 0.5) / f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_mapping_round_trips() {
        for l in 0..4 {
            for v in [0.0, 1.5, 100.25] {
                assert!((full_to_level(level_to_full(v, l), l) - v).abs() < 1e-12);
            }
        }
        // The centre of the first 2x2 block is at 0.5 in full resolution.
        assert_eq!(level_to_full(0.0, 1), 0.5);
    }

    /// The one-pass block sums give the same bits as halving level by
    /// level (the coarse detection level is the finer one halved).
    #[test]
    fn direct_downsampling_equals_repeated_halving() {
        let (w, h) = (203, 117);
        let data: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 256) as u8).collect();
        let img = GrayImage::new(&data, w, h, w).unwrap();
        let one = downsample(&img, 1);
        for levels in 2..=5 {
            let mut halved = one.halved();
            for _ in 2..levels {
                halved = halved.halved();
            }
            let direct = downsample(&img, levels);
            assert_eq!((direct.w, direct.h), (halved.w, halved.h));
            assert_eq!(direct.data, halved.data, "level {levels}");
        }
    }

    #[test]
    fn gaussian_preserves_constant() {
        let mut p = Plane::new(7, 5);
        p.data.iter_mut().for_each(|v| *v = 42.0);
        let g = p.gaussian(1.3);
        assert!(g.data.iter().all(|v| (v - 42.0).abs() < 1e-3));
    }
}

//! Views that repeat a geometry, and how much their errors repeat with it.
//!
//! A detector's error at a corner is partly a function of the image there
//! (blur, perspective, the lens model's misfit), so views of the same board
//! pose repeat it: 15 runs of one procedure do not average it down 15
//! times, while a covariance that counts every view as independent shrinks
//! as if they did (15 simulated runs left the mount's roll 5.7 sd off).
//!
//! Contract: in two steps, because the first depends on the corners only
//! and the second on each solve's residuals.
//! 1. [`RepeatPairs::find`] compares every pair of views over their common
//!    corners (the costly part, pairs x corners) once: two views repeat a
//!    geometry when their common corners differ by little more than a shift
//!    ([`REPEAT_SHIFT_FX`], [`REPEAT_SHAPE_FX`], fractions of the focal
//!    length, so each pair keeps the focal length above which it repeats
//!    and one search serves any solve's camera). [`RepeatPairs::subset`]
//!    carries it to a subset of the views (the ones a solve used).
//! 2. [`RepeatPairs::repeats`] groups the views that repeat each other at a
//!    solve's focal length (transitively), measures the intraclass
//!    correlation `rho` of the fitted residuals of the same corner in views
//!    of one group (pairwise, over both coordinates, clamped to [0, 1], and
//!    ignored within 3 standard errors of 0) and gives each group of `R`
//!    views the design effect `1 + (R - 1) rho` (Kish): its corners carry
//!    the information of `R / (1 + (R - 1) rho)` independent views. It
//!    returns `None` when no view repeats another or their residuals do not
//!    correlate, so a session of distinct views is solved as before.
//!
//! [`repeats`] is both steps at once, for a caller with one solve.
//! Both solvers weight each view's information by `1 / design effect`
//! (the intrinsics' normal equations, the bundle's whitening), exact when
//! groups differ in size; the residual sigma stays the plain fitted one.

use nalgebra::Vector2;

/// Two views of one camera repeat a geometry (the same station revisited on
/// a later run, off by the localization's error: about 1 cm and 0.5 degree,
/// which shifts the board by about 10 px at 1 m and barely changes its
/// shape) when their common corners differ by a mean shift of less than
/// this fraction of the focal length...
pub const REPEAT_SHIFT_FX: f64 = 0.05;
/// ...and, once that shift is removed, by less than this fraction RMS
/// (1.35 px at fx 900). Measured on the 15 simulated runs of
/// `pipeline.sim.toml` (1 cm / 0.5 degree localization): the 2730 pairs of
/// repeats differ in shape by less than 0.5 px, distinct stations by 4 px
/// or more (the board seen from waypoints 0.4 m apart at the same range)
/// and mostly by tens of pixels (turns, lift heights).
pub const REPEAT_SHAPE_FX: f64 = 0.0015;

/// How repeated geometry dilutes a set of views' information.
#[derive(Debug, Clone, PartialEq)]
pub struct Repeats {
    /// Per view: the factor its corner sigma is scaled by, `sqrt(1 + (R -
    /// 1) rho)` (1 for a view that repeats none); its information is
    /// weighted by `1 / scale^2`.
    pub view_scale: Vec<f64>,
    /// Views counted (those of the solve).
    pub views: usize,
    /// Groups of two or more views.
    pub groups: usize,
    /// Views in those groups.
    pub repeated_views: usize,
    /// The residuals' intraclass correlation within groups.
    pub rho: f64,
    /// What the counted views are worth as independent views: `sum 1 /
    /// scale^2` over them.
    pub effective_views: f64,
}

impl Repeats {
    /// One sentence for a result's notes.
    pub fn note(&self) -> String {
        let n = self.views;
        format!(
            "{} of {n} views repeat the geometry of {} stations (the same station on later runs): their residuals correlate (intraclass correlation {:.2}), as a detector's or a lens model's systematic error repeats with the image, so the corners count as {:.1} independent views in the covariance, not {n}",
            self.repeated_views, self.groups, self.rho, self.effective_views
        )
    }

    /// Per view: the weight of its information, `1 / view_scale^2` (1 for
    /// a view that repeats none).
    pub fn view_weights(&self) -> Vec<f64> {
        self.view_scale.iter().map(|s| 1.0 / (s * s)).collect()
    }

    /// How much the repetition inflates a mean's variance over independent
    /// views: the views over what they are worth, at least 1.
    pub fn design_effect(&self) -> f64 {
        let d = self.views as f64 / self.effective_views;
        if d.is_finite() {
            d.max(1.0)
        } else {
            1.0
        }
    }
}

/// Which views of one camera repeat which ([`RepeatPairs::find`], step 1
/// of the module's contract): every pair of views with enough common
/// corners and the focal length above which the pair repeats a geometry.
/// Holds 16 bytes per such pair.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RepeatPairs {
    views: usize,
    /// `(a, b, fx)` with `a < b`: views `a` and `b` repeat each other for a
    /// focal length above `fx` (pixels).
    pairs: Vec<(u32, u32, f64)>,
}

impl RepeatPairs {
    /// The pairs among `corners` (per view, row-major, `None` = not seen):
    /// two views whose common corners (at least half the longest view's
    /// corner list, and 4) differ by a mean shift `d` and, that removed, by
    /// `s` RMS repeat each other for a focal length `fx` with `d <
    /// REPEAT_SHIFT_FX fx` and `s < REPEAT_SHAPE_FX fx`.
    pub fn find(corners: &[&[Option<Vector2<f64>>]]) -> Self {
        let n = corners.len();
        let mut pairs = Vec::new();
        let Some(longest) = corners.iter().map(|c| c.len()).max() else {
            return Self { views: n, pairs };
        };
        let min_common = (longest / 2).max(4);
        let mut d = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                d.clear();
                for (ca, cb) in corners[a].iter().zip(corners[b]) {
                    if let (Some(ca), Some(cb)) = (ca, cb) {
                        d.push(cb - ca);
                    }
                }
                if d.len() < min_common {
                    continue;
                }
                let shift = d.iter().sum::<Vector2<f64>>() / d.len() as f64;
                let shape = (d.iter().map(|x| (x - shift).norm_squared()).sum::<f64>()
                    / d.len() as f64)
                    .sqrt();
                let fx = (shift.norm() / REPEAT_SHIFT_FX).max(shape / REPEAT_SHAPE_FX);
                // A non-finite corner repeats nothing.
                if fx.is_finite() {
                    pairs.push((a as u32, b as u32, fx));
                }
            }
        }
        Self { views: n, pairs }
    }

    /// Number of views searched.
    pub fn views(&self) -> usize {
        self.views
    }

    /// The pairs among `keep` (indices of this search's views; out of range
    /// or repeated ones are left out), renumbered as positions in `keep`:
    /// what [`Self::find`] would give on those views alone.
    pub fn subset(&self, keep: &[usize]) -> Self {
        let mut index = vec![u32::MAX; self.views];
        for (k, &i) in keep.iter().enumerate() {
            if let Some(slot) = index.get_mut(i) {
                if *slot == u32::MAX {
                    *slot = k as u32;
                }
            }
        }
        let mut pairs: Vec<(u32, u32, f64)> = self
            .pairs
            .iter()
            .filter_map(|&(a, b, fx)| {
                let (a, b) = (index[a as usize], index[b as usize]);
                (a != u32::MAX && b != u32::MAX).then(|| (a.min(b), a.max(b), fx))
            })
            .collect();
        pairs.sort_by_key(|&(a, b, _)| (a, b));
        Self {
            views: keep.len(),
            pairs,
        }
    }

    /// Step 2 of the module's contract: the repeats at focal length `fx`
    /// (pixels) with the solve's fitted `residuals` (pixels, per view of
    /// this search and corner; a missing view or corner has none).
    pub fn repeats(&self, fx: f64, residuals: &[&[Option<Vector2<f64>>]]) -> Option<Repeats> {
        let n = self.views;
        // Union-find over views that repeat each other.
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for &(a, b, limit) in &self.pairs {
            if limit < fx {
                let (ra, rb) = (root(&mut parent, a as usize), root(&mut parent, b as usize));
                parent[ra] = rb;
            }
        }
        let group: Vec<usize> = (0..n).map(|i| root(&mut parent, i)).collect();
        let mut size = vec![0usize; n];
        for &g in &group {
            size[g] += 1;
        }
        if size.iter().all(|&k| k < 2) {
            return None;
        }
        let none: &[Option<Vector2<f64>>] = &[];
        let of = |v: usize| residuals.get(v).copied().unwrap_or(none);
        let (mut num, mut den, mut products) = (0.0, 0.0, 0usize);
        for a in 0..n {
            for b in a + 1..n {
                if group[a] != group[b] {
                    continue;
                }
                for (ea, eb) in of(a).iter().zip(of(b)) {
                    if let (Some(ea), Some(eb)) = (ea, eb) {
                        if ea.iter().chain(eb.iter()).all(|x| x.is_finite()) {
                            num += ea.dot(eb);
                            den += 0.5 * (ea.norm_squared() + eb.norm_squared());
                            products += 2;
                        }
                    }
                }
            }
        }
        let rho = if den > 0.0 {
            (num / den).clamp(0.0, 1.0)
        } else {
            0.0
        };
        // Independent residuals give rho about 0 with a standard error of about
        // 1 / sqrt(products): a rho within 3 of those is noise, not repetition.
        if !(rho > 3.0 / (products.max(1) as f64).sqrt()) {
            return None;
        }
        let view_scale: Vec<f64> = group
            .iter()
            .map(|&g| (1.0 + (size[g] as f64 - 1.0) * rho).sqrt())
            .collect();
        Some(Repeats {
            views: n,
            groups: size.iter().filter(|&&k| k >= 2).count(),
            repeated_views: size.iter().filter(|&&k| k >= 2).sum(),
            effective_views: view_scale.iter().map(|k| 1.0 / (k * k)).sum(),
            view_scale,
            rho,
        })
    }
}

/// Both steps at once: the repeats among `corners` (per view, row-major,
/// `None` = not seen) with their fitted `residuals` (pixels, same layout),
/// for a camera of focal length `fx` (pixels).
pub fn repeats(
    corners: &[&[Option<Vector2<f64>>]],
    residuals: &[&[Option<Vector2<f64>>]],
    fx: f64,
) -> Option<Repeats> {
    RepeatPairs::find(corners).repeats(fx, residuals)
}
#[cfg(test)]
mod tests {
    use super::*;

    fn grid(dx: f64, dy: f64, scale: f64) -> Vec<Option<Vector2<f64>>> {
        (0..54)
            .map(|k| {
                let (c, r) = ((k % 9) as f64, (k / 9) as f64);
                Some(Vector2::new(
                    300.0 + dx + scale * 40.0 * c,
                    200.0 + dy + scale * 40.0 * r,
                ))
            })
            .collect()
    }

    #[test]
    fn shifted_copies_group_and_their_shared_residuals_set_rho() {
        // Two geometries, three repeats each (shifted by a few px); a third
        // view of another scale is its own.
        let views = [
            grid(0.0, 0.0, 1.0),
            grid(8.0, -5.0, 1.0),
            grid(-6.0, 3.0, 1.0),
            grid(0.0, 250.0, 1.0),
            grid(7.0, 255.0, 1.0),
            grid(-3.0, 246.0, 1.0),
            grid(0.0, 0.0, 1.3),
        ];
        let corners: Vec<&[Option<Vector2<f64>>]> = views.iter().map(|v| v.as_slice()).collect();
        // Residuals: the same per-corner pattern in every repeat.
        let pattern: Vec<Option<Vector2<f64>>> = (0..54)
            .map(|k| Some(Vector2::new((k as f64).sin(), (k as f64 * 1.7).cos()) * 0.1))
            .collect();
        let residuals = vec![pattern; 7];
        let res: Vec<&[Option<Vector2<f64>>]> = residuals.iter().map(|r| r.as_slice()).collect();
        let r = repeats(&corners, &res, 900.0).unwrap();
        assert_eq!(r.views, 7);
        assert_eq!((r.groups, r.repeated_views), (2, 6));
        assert!((r.rho - 1.0).abs() < 1e-12, "{}", r.rho);
        assert!(
            (r.effective_views - 3.0).abs() < 1e-9,
            "{}",
            r.effective_views
        );
        assert_eq!(r.view_scale[6], 1.0);
        // Residuals that alternate in sign between repeats do not correlate.
        let mut residuals = residuals;
        for (v, res) in residuals.iter_mut().enumerate() {
            if v % 2 == 1 {
                for e in res.iter_mut().flatten() {
                    *e = -*e;
                }
            }
        }
        let res: Vec<&[Option<Vector2<f64>>]> = residuals.iter().map(|r| r.as_slice()).collect();
        assert!(repeats(&corners, &res, 900.0).is_none_or(|r| r.rho < 0.1));
        // No repeats at all: nothing to say.
        let distinct = [grid(0.0, 0.0, 1.0), grid(0.0, 250.0, 1.0)];
        let corners: Vec<&[Option<Vector2<f64>>]> = distinct.iter().map(|v| v.as_slice()).collect();
        assert!(repeats(&corners, &res[..2], 900.0).is_none());
    }

    #[test]
    fn one_search_serves_any_focal_length_and_any_subset_of_its_views() {
        // Shifted by 8 px (a shift limit of 0.05 fx: they repeat above fx
        // 160) with a 0.3 px change of shape (a shape limit of 0.0015 fx:
        // above fx 200).
        let mut b = grid(8.0, 0.0, 1.0);
        for (k, c) in b.iter_mut().enumerate() {
            if let Some(c) = c {
                c.y += if k % 2 == 0 { 0.3 } else { -0.3 };
            }
        }
        let views = [
            grid(0.0, 0.0, 1.0),
            b,
            grid(0.0, 250.0, 1.0),
            grid(3.0, 252.0, 1.0),
        ];
        let corners: Vec<&[Option<Vector2<f64>>]> = views.iter().map(|v| v.as_slice()).collect();
        let pattern: Vec<Option<Vector2<f64>>> = (0..54)
            .map(|k| Some(Vector2::new((k as f64).cos(), (k as f64 * 0.7).sin()) * 0.1))
            .collect();
        let res: Vec<&[Option<Vector2<f64>>]> = vec![pattern.as_slice(); 4];
        let pairs = RepeatPairs::find(&corners);
        assert_eq!(pairs.views(), 4);
        // The second geometry (3.6 px apart, same shape) repeats above fx
        // 72; the first pair only above fx 200.
        let groups = |fx: f64| {
            pairs
                .repeats(fx, &res)
                .map(|r| (r.groups, r.repeated_views))
        };
        assert_eq!(groups(150.0), Some((1, 2)));
        assert_eq!(groups(199.0), Some((1, 2)));
        assert_eq!(groups(201.0), Some((2, 4)));
        assert_eq!(groups(50.0), None);
        // A subset is what a search of those views alone finds, renumbered
        // (out-of-range and repeated indices are left out).
        let keep = [3, 0, 1, 9, 0];
        let sub = pairs.subset(&keep);
        let kept: Vec<&[Option<Vector2<f64>>]> = [3, 0, 1].iter().map(|&i| corners[i]).collect();
        let alone = RepeatPairs::find(&kept);
        assert_eq!(sub.views(), 5);
        assert_eq!(sub.pairs, alone.pairs);
        let r = sub.repeats(900.0, &res).unwrap();
        assert_eq!((r.groups, r.repeated_views, r.views), (1, 2, 5));
        assert_eq!(r.view_scale[0], 1.0);
        assert!(r.view_scale[1] > 1.0 && r.view_scale[1] == r.view_scale[2]);
        // Weights are the inverse design effects; the mean design effect
        // is the views over what they are worth.
        let w = r.view_weights();
        assert!((w.iter().sum::<f64>() - r.effective_views).abs() < 1e-12);
        assert!((r.design_effect() - 5.0 / r.effective_views).abs() < 1e-12);
    }
}

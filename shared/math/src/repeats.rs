//! Views that repeat a geometry, and how much their errors repeat with it.
//!
//! A detector's error at a corner is partly a function of the image there
//! (blur, perspective, the lens model's misfit), so views of the same board
//! pose repeat it: 15 runs of one procedure do not average it down 15
//! times, while a covariance that counts every view as independent shrinks
//! as if they did (15 simulated runs left the mount's roll 5.7 sd off).
//!
//! Contract: [`repeats`] groups the views whose common corners differ by
//! little more than a shift ([`REPEAT_SHIFT_FX`], [`REPEAT_SHAPE_FX`]),
//! measures the intraclass correlation `rho` of the fitted residuals of the
//! same corner in views of one group (pairwise, over both coordinates,
//! clamped to [0, 1], and ignored within 3 standard errors of 0) and gives each group of `R` views the design effect
//! `1 + (R - 1) rho` (Kish): its corners carry the information of `R / (1 +
//! (R - 1) rho)` independent views. It returns `None` when no view repeats
//! another or their residuals do not correlate, so a session of distinct
//! views is solved as before.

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
    /// 1) rho)` (1 for a view that repeats none).
    pub view_scale: Vec<f64>,
    /// Groups of two or more views.
    pub groups: usize,
    /// Views in those groups.
    pub repeated_views: usize,
    /// The residuals' intraclass correlation within groups.
    pub rho: f64,
    /// What the views are worth as independent views: `sum 1 / scale^2`.
    pub effective_views: f64,
}

impl Repeats {
    /// One sentence for a result's notes.
    pub fn note(&self) -> String {
        let n = self.view_scale.len();
        format!(
            "{} of {n} views repeat the geometry of {} stations (the same station on later runs): their residuals correlate (intraclass correlation {:.2}), as a detector's or a lens model's systematic error repeats with the image, so the corners count as {:.1} independent views in the covariance, not {n}",
            self.repeated_views, self.groups, self.rho, self.effective_views
        )
    }
}

/// The repeats among `corners` (per view, row-major, `None` = not seen)
/// with their fitted `residuals` (pixels, same layout), for a camera of
/// focal length `fx` (pixels).
pub fn repeats(
    corners: &[&[Option<Vector2<f64>>]],
    residuals: &[Vec<Option<Vector2<f64>>>],
    fx: f64,
) -> Option<Repeats> {
    let n = corners.len();
    let (shift_limit, shape_limit) = (REPEAT_SHIFT_FX * fx, REPEAT_SHAPE_FX * fx);
    let min_common = (corners.iter().map(|c| c.len()).max()? / 2).max(4);
    // Union-find over views that repeat each other.
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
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
            let shape =
                (d.iter().map(|x| (x - shift).norm_squared()).sum::<f64>() / d.len() as f64).sqrt();
            if shift.norm() < shift_limit && shape < shape_limit {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra] = rb;
            }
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
    let (mut num, mut den, mut products) = (0.0, 0.0, 0usize);
    for a in 0..n {
        for b in a + 1..n {
            if group[a] != group[b] {
                continue;
            }
            for (ea, eb) in residuals[a].iter().zip(&residuals[b]) {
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
        groups: size.iter().filter(|&&k| k >= 2).count(),
        repeated_views: size.iter().filter(|&&k| k >= 2).sum(),
        effective_views: view_scale.iter().map(|k| 1.0 / (k * k)).sum(),
        view_scale,
        rho,
    })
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
        let r = repeats(&corners, &residuals, 900.0).unwrap();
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
        assert!(repeats(&corners, &residuals, 900.0).is_none_or(|r| r.rho < 0.1));
        // No repeats at all: nothing to say.
        let distinct = [grid(0.0, 0.0, 1.0), grid(0.0, 250.0, 1.0)];
        let corners: Vec<&[Option<Vector2<f64>>]> = distinct.iter().map(|v| v.as_slice()).collect();
        assert!(repeats(&corners, &residuals[..2], 900.0).is_none());
    }
}

//! Whether the lens model fits: the covariance of a calibration is honest
//! about corner noise and silent about a model that cannot represent the
//! lens. This module measures the misfit the covariance does not see.
//!
//! # Contract
//! [`assess_fit`] takes a finished [`Calibration`] and the views and options
//! it was solved from, and returns a [`FitAssessment`]:
//! * **Spatial structure of the residuals.** The used corners' residuals are
//!   binned over the image (`STRUCTURE_BINS`); under a model that fits, each
//!   bin's mean residual is noise of variance `sigma^2 / n`, so
//!   `chi2 = sum_b n_b |mean_b|^2 / sigma_w^2` (with `sigma_w^2` the pooled
//!   within-bin variance) is about chi-square with `2 B` degrees of freedom.
//!   `structure_z = (chi2 - 2B) / sqrt(4B)` is its normal score: about 0 for
//!   noise, large when the residuals have a pattern (a swirl, all outwards at
//!   the edges). The ratio of residual RMS to the detector's noise, when the
//!   caller knows it, is the second test.
//! * **Cross-validation, as mrcal does it.** The used views are split into
//!   two disjoint halves (alternating in input order), each half is solved
//!   alone, and the two projections are compared over an image grid after
//!   the best common rotation of the rays (a rotation is not a lens error).
//!   Beside it, what noise alone would give: each grid point's
//!   `sqrt(u_a^2 + u_b^2)` from the halves' own aligned projection
//!   uncertainties.
//! * **The verdict.** `misfit` when the structure test's score exceeds
//!   [`MISFIT_Z`], the residual RMS exceeds [`MISFIT_NOISE_RATIO`] times
//!   the detector's noise, or the halves disagree by more than
//!   [`MISFIT_CV_RATIO`] times what noise predicts; then the other models are tried on the same views
//!   and the simplest whose residuals show no structure is named.
//!
//! Key design decision: the verdict rests on the structure of the residuals
//! against their own within-bin scatter, so it needs no noise level from
//! outside and does not fire on noisy but well-modelled corners; the
//! cross-validation figure says how large the misfit's effect is, in pixels,
//! next to the noise-only uncertainty.

use nalgebra::{Matrix3, Vector2, Vector3};

use super::{calibrate_with_repeats, Calibration, CalibrationOptions, ViewObservation};
use crate::camera::{Camera, CameraModel};
use crate::repeats::RepeatPairs;
use crate::Board;

/// Bins of the residual-structure test, across and down the image.
pub const STRUCTURE_BINS: (usize, usize) = (8, 6);
/// A bin needs this many corners to enter the structure test.
const MIN_BIN_CORNERS: usize = 8;
/// The structure test's normal score above which the model is called a
/// misfit (one-sided p of about 2e-4 per test under a model that fits).
pub const MISFIT_Z: f64 = 3.5;
/// Residual RMS above this many times the detector's noise calls a misfit
/// (when the caller knows the detector's noise).
pub const MISFIT_NOISE_RATIO: f64 = 2.0;
/// The halves' difference (p90) above this many times what noise alone
/// predicts calls a misfit: where no corner landed the residuals cannot
/// show a pattern, but two halves extrapolate differently. Measured with
/// `model_misfit --trials 200`: the ratio's 95th percentile is 1.9 on
/// brown5 lenses, its 5th percentile 1.7 on KB4 ones.
pub const MISFIT_CV_RATIO: f64 = 2.5;
/// The cross-validation grid is `CV_GRID x CV_GRID` pixels.
const CV_GRID: usize = 17;

/// The residual-structure test.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualStructure {
    /// Bins that entered (at least `MIN_BIN_CORNERS` corners).
    pub bins: usize,
    /// `sum_b n_b |mean_b|^2 / sigma_w^2`.
    pub chi2: f64,
    /// Its degrees of freedom, `2 * bins`.
    pub dof: usize,
    /// Normal score of `chi2`: about 0 when the model fits.
    pub z: f64,
    /// Normal score of the radial test (mean radial residual binned by the
    /// distance from the principal point), `None` with too few corners.
    pub radial_z: Option<f64>,
    /// The largest bin mean residual, pixels.
    pub max_bin_mean_px: f64,
}

impl ResidualStructure {
    /// Whether either test's score exceeds [`MISFIT_Z`].
    pub fn fires(&self) -> bool {
        self.z > MISFIT_Z || self.radial_z.is_some_and(|z| z > MISFIT_Z)
    }
}

/// The two halves' disagreement over the image.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossValidation {
    /// Views in each half (of the alternating split).
    pub views: [usize; 2],
    /// Median, 90th percentile and largest difference of the halves'
    /// projections over the covered part of a 17x17 grid ([`covered_grid`]),
    /// pixels, after the best common rotation; the median and p90 are the
    /// mean over two splits (alternating views; the first against the
    /// second half in input order), the largest is over both.
    pub diff_p50_px: f64,
    /// See `diff_p50_px`.
    pub diff_p90_px: f64,
    /// See `diff_p50_px`.
    pub diff_max_px: f64,
    /// 90th percentile of what noise alone predicts for that difference,
    /// `sqrt(u_a^2 + u_b^2)` per grid point, pixels.
    pub noise_p90_px: f64,
}

/// What [`assess_fit`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct FitAssessment {
    /// The structure test, `None` with fewer than 2 bins filled.
    pub structure: Option<ResidualStructure>,
    /// Residual RMS over the detector's noise, when the noise was given.
    pub noise_ratio: Option<f64>,
    /// The halves' comparison, `None` with fewer than 6 used views or when a
    /// half does not solve.
    pub cross_validation: Option<CrossValidation>,
    /// The model does not fit the data (see the module docs).
    pub misfit: bool,
    /// When `misfit`: the simplest other model whose residuals show no
    /// structure on the same views, with its structure score.
    pub better_model: Option<(CameraModel, f64)>,
    /// When a better model was found: the 90th percentile of its
    /// projections' difference from the fitted model's over the covered
    /// grid, pixels, after the best common rotation. Halves of the views
    /// share a misfit's bias, so their difference misses most of it; this
    /// one does not.
    pub model_difference_p90_px: Option<f64>,
}

impl FitAssessment {
    /// The best estimate of the fit's projection error beyond noise, p90
    /// over the covered image, pixels: half the halves' difference (each
    /// half errs `sqrt 2` times as much as the whole, and their difference
    /// `sqrt 2` times one half) or the difference to the better model,
    /// whichever is larger.
    pub fn projection_error_p90_px(&self) -> Option<f64> {
        let cv = self.cross_validation.as_ref().map(|c| c.diff_p90_px / 2.0);
        match (cv, self.model_difference_p90_px) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }
}

/// The residual-structure test of `cal`, solved from `views` (the corner
/// pixels bin the residuals).
pub fn residual_structure(
    cal: &Calibration,
    views: &[ViewObservation],
) -> Option<ResidualStructure> {
    let (bx, by) = STRUCTURE_BINS;
    let [w, h] = cal.image_size;
    let mut samples = Vec::new();
    for_each_used_residual(cal, views, |p, r| {
        let i = ((p.x / w as f64 * bx as f64).floor() as isize).clamp(0, bx as isize - 1) as usize;
        let j = ((p.y / h as f64 * by as f64).floor() as isize).clamp(0, by as isize - 1) as usize;
        samples.push(Sample {
            bin: j * bx + i,
            value: [r.x, r.y],
        });
    });
    let t = binned_chi2(&samples, 2, bx * by)?;
    let chi2 = t.chi2 / design_effect(cal);
    Some(ResidualStructure {
        bins: t.bins,
        chi2,
        dof: t.dof,
        z: chi2_normal_score(chi2, t.dof),
        max_bin_mean_px: t.max_mean,
        radial_z: radial_structure(cal, views),
    })
}

/// Calls `f(corner pixel, residual)` for each finite residual of a
/// view `cal` used.
fn for_each_used_residual(
    cal: &Calibration,
    views: &[ViewObservation],
    mut f: impl FnMut(&Vector2<f64>, &Vector2<f64>),
) {
    for (vi, residuals) in cal.residuals.iter().enumerate() {
        if cal.camera_from_board.get(vi).is_none_or(Option::is_none) {
            continue;
        }
        for (ci, r) in residuals.iter().enumerate() {
            let (Some(r), Some(Some(p))) = (r, views.get(vi).and_then(|v| v.corners.get(ci)))
            else {
                continue;
            };
            if r.x.is_finite() && r.y.is_finite() {
                f(p, r);
            }
        }
    }
}

/// One residual (or its radial part, `value[1] = 0`), in a bin.
struct Sample {
    bin: usize,
    value: [f64; 2],
}

/// What [`binned_chi2`] found.
struct BinnedChi2 {
    bins: usize,
    chi2: f64,
    dof: usize,
    max_mean: f64,
}

/// The chi-square of the bins' mean residuals against the pooled
/// within-bin scatter: `chi2 = sum_b n_b |mean_b|^2 / sigma_w^2` with
/// `dim * bins` degrees of freedom, over the bins with at least
/// `MIN_BIN_CORNERS` samples.
///
/// Key design decision: the noise level is the corners' scatter inside a
/// bin, not the views' disagreement there. A misfit does not leave the
/// same mean in a bin whichever view lands there (each view's pose takes
/// up part of it, differently), so a test against the views' scatter
/// loses half its power on a KB4 lens (measured with `model_misfit`: 52%
/// instead of 97% fired). The price: errors shared by the corners of one
/// view (a board that is not flat) count as structure too, which is a
/// misfit of the board model rather than the lens; the cross-validation
/// figure beside it says whether it matters.
fn binned_chi2(samples: &[Sample], dim: usize, bins: usize) -> Option<BinnedChi2> {
    let mut n = vec![0usize; bins];
    let mut sum = vec![[0.0f64; 2]; bins];
    let mut sq = vec![0.0f64; bins];
    for s in samples {
        n[s.bin] += 1;
        for k in 0..dim {
            sum[s.bin][k] += s.value[k];
            sq[s.bin] += s.value[k] * s.value[k];
        }
    }
    let filled: Vec<usize> = (0..bins).filter(|&b| n[b] >= MIN_BIN_CORNERS).collect();
    if filled.len() < 2 {
        return None;
    }
    let mean_sq = |b: usize| -> f64 {
        sum[b][..dim]
            .iter()
            .map(|v| (v / n[b] as f64).powi(2))
            .sum()
    };
    let (mut within, mut within_dof) = (0.0, 0usize);
    for &b in &filled {
        within += sq[b] - n[b] as f64 * mean_sq(b);
        within_dof += dim * (n[b] - 1);
    }
    let sigma2 = within / within_dof.max(1) as f64;
    if !(sigma2 > 0.0) {
        return None;
    }
    let mut chi2 = 0.0;
    let mut max_mean = 0.0f64;
    for &b in &filled {
        chi2 += n[b] as f64 * mean_sq(b) / sigma2;
        max_mean = max_mean.max(mean_sq(b).sqrt());
    }
    Some(BinnedChi2 {
        bins: filled.len(),
        chi2,
        dof: dim * filled.len(),
        max_mean,
    })
}

/// The normal score of `chi2` with `dof` degrees of freedom (Wilson and
/// Hilferty's cube-root transform: accurate in the tail for a few degrees
/// of freedom already).
fn chi2_normal_score(chi2: f64, dof: usize) -> f64 {
    let k = dof as f64;
    let v = 2.0 / (9.0 * k);
    ((chi2 / k).cbrt() - (1.0 - v)) / v.sqrt()
}

/// Radial bins of the radial test.
const RADIAL_BINS: usize = 12;

/// The radial test: each used corner's residual along the direction from
/// the principal point, binned by its distance from it; a lens the model
/// cannot bend into shape leaves a mean radial residual that changes with
/// the radius. Returns the normal score of its chi-square
/// ([`binned_chi2`]; `None` with fewer than 2 bins filled).
fn radial_structure(cal: &Calibration, views: &[ViewObservation]) -> Option<f64> {
    let c = Vector2::new(cal.camera.cx, cal.camera.cy);
    let [w, h] = cal.image_size;
    let r_max = [
        Vector2::new(0.0, 0.0),
        Vector2::new(w as f64, 0.0),
        Vector2::new(0.0, h as f64),
        Vector2::new(w as f64, h as f64),
    ]
    .iter()
    .map(|q| (q - c).norm())
    .fold(1.0, f64::max);
    let mut samples = Vec::new();
    for_each_used_residual(cal, views, |p, r| {
        let d = p - c;
        let dist = d.norm();
        if dist >= 1.0 {
            samples.push(Sample {
                bin: ((dist / r_max * RADIAL_BINS as f64) as usize).min(RADIAL_BINS - 1),
                value: [r.dot(&(d / dist)), 0.0],
            });
        }
    });
    let t = binned_chi2(&samples, 1, RADIAL_BINS)?;
    Some(chi2_normal_score(t.chi2 / design_effect(cal), t.dof))
}

/// How much repeated views ([`Calibration::repeats`]) inflate a bin mean's
/// variance over independent corners: the used views over what they are
/// worth as independent ones ([`crate::repeats::Repeats::design_effect`]; 1
/// without repeats). Views that repeat a geometry put their correlated
/// residuals into the same bins, so their means scatter by that much more
/// under a model that fits.
fn design_effect(cal: &Calibration) -> f64 {
    cal.repeats
        .as_ref()
        .map_or(1.0, crate::repeats::Repeats::design_effect)
}

/// The pixels of an `n x n` grid from `(0, 0)` to `(width - 1, height - 1)`
/// that lie within one grid step of a corner `cal` used: the part of the
/// image the views covered, where a projection error can be judged.
pub fn covered_grid(cal: &Calibration, views: &[ViewObservation], n: usize) -> Vec<Vector2<f64>> {
    let [w, h] = cal.image_size;
    let n = n.max(2);
    let step = ((w as f64 - 1.0) / (n - 1) as f64).max((h as f64 - 1.0) / (n - 1) as f64);
    let cell = step.max(1.0);
    let (gx, gy) = (
        (w as f64 / cell).ceil() as usize + 1,
        (h as f64 / cell).ceil() as usize + 1,
    );
    // Corners hashed into cells of one step, so each grid pixel looks at
    // the 3x3 cells around it only.
    let mut cells: Vec<Vec<Vector2<f64>>> = vec![Vec::new(); gx * gy];
    for (vi, residuals) in cal.residuals.iter().enumerate() {
        if cal.camera_from_board.get(vi).is_none_or(Option::is_none) {
            continue;
        }
        for (ci, r) in residuals.iter().enumerate() {
            if let (Some(_), Some(Some(p))) = (r, views.get(vi).and_then(|v| v.corners.get(ci))) {
                let (i, j) = ((p.x / cell) as usize, (p.y / cell) as usize);
                if i < gx && j < gy {
                    cells[j * gx + i].push(*p);
                }
            }
        }
    }
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let p = Vector2::new(
                (w as f64 - 1.0) * i as f64 / (n - 1) as f64,
                (h as f64 - 1.0) * j as f64 / (n - 1) as f64,
            );
            let (ci, cj) = ((p.x / cell) as usize, (p.y / cell) as usize);
            let near = (ci.saturating_sub(1)..=(ci + 1).min(gx - 1)).any(|a| {
                (cj.saturating_sub(1)..=(cj + 1).min(gy - 1))
                    .any(|b| cells[b * gx + a].iter().any(|q| (q - p).norm() <= step))
            });
            if near {
                out.push(p);
            }
        }
    }
    out
}

/// The best rotation `R` (by Gauss-Newton) with `b.project(R ray)` closest
/// to each pixel of `pixels`, where `ray = a.unproject(pixel)`; returns the
/// per-pixel differences after it (pixels `a` cannot unproject are left
/// out). A rotation of all rays is not a lens error, so it is taken out.
pub fn aligned_projection_difference(
    a: &Camera,
    b: &Camera,
    pixels: &[Vector2<f64>],
) -> Vec<(Vector2<f64>, f64)> {
    let rays: Vec<(Vector2<f64>, Vector3<f64>)> = pixels
        .iter()
        .filter_map(|p| {
            let ray = a.unproject(p).ok()?;
            (ray.z > 0.0).then(|| (*p, ray / ray.z))
        })
        .collect();
    let mut rot = Matrix3::identity();
    for _ in 0..8 {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jtr = Vector3::<f64>::zeros();
        for (p, ray) in &rays {
            let r = rot * ray;
            let Some(jac) = b.project_with_jacobian(&r) else {
                continue;
            };
            let e = jac.pixel - p;
            let jw = jac.d_point * (-r.cross_matrix());
            jtj += jw.transpose() * jw;
            jtr += jw.transpose() * e;
        }
        let Some(step) = jtj.try_inverse().map(|inv| -(inv * jtr)) else {
            break;
        };
        rot = nalgebra::Rotation3::new(step).into_inner() * rot;
        if step.norm() < 1e-12 {
            break;
        }
    }
    rays.iter()
        .filter_map(|(p, ray)| b.project(&(rot * ray)).map(|q| (*p, (q - p).norm())))
        .collect()
}

/// The `q` quantile of `v` (sorted in place; nearest rank), NaN when empty.
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The halves' cross-validation of the views `cal` used.
pub fn cross_validate(
    board: &Board,
    views: &[ViewObservation],
    options: &CalibrationOptions,
    cal: &Calibration,
) -> Option<CrossValidation> {
    cross_validate_over(
        board,
        views,
        options,
        cal,
        &covered_grid(cal, views, CV_GRID),
        None,
    )
}

/// [`cross_validate`], comparing the halves at `pixels` (the covered grid).
fn cross_validate_over(
    board: &Board,
    views: &[ViewObservation],
    options: &CalibrationOptions,
    cal: &Calibration,
    pixels: &[Vector2<f64>],
    repeats: Option<&RepeatPairs>,
) -> Option<CrossValidation> {
    // Input indices of the used views.
    let used: Vec<usize> = (0..views.len())
        .filter(|&i| cal.camera_from_board.get(i).is_some_and(|p| p.is_some()))
        .collect();
    let repeats = repeats.filter(|r| r.views() == views.len());
    if used.len() < 6 {
        return None;
    }
    let opts = CalibrationOptions {
        initial: Some(cal.camera.clone()),
        ..options.clone()
    };
    // Two splits, averaged: alternating views and the first against the
    // second half in input order (in a robot session, different waypoints
    // and heights). One split is one draw of the error field; two halve
    // the spread of the figure.
    let n = used.len();
    let solve = |pick: &dyn Fn(usize) -> bool| {
        let half: Vec<usize> = used
            .iter()
            .enumerate()
            .filter(|(i, _)| pick(*i))
            .map(|(_, &v)| v)
            .collect();
        let vs: Vec<ViewObservation> = half.iter().map(|&v| views[v].clone()).collect();
        let pairs = repeats.map(|r| r.subset(&half));
        calibrate_with_repeats(board, cal.image_size, &vs, &opts, pairs.as_ref()).ok()
    };
    let (a, b) = (solve(&|i| i % 2 == 0)?, solve(&|i| i % 2 == 1)?);
    let second = solve(&|i| i < n / 2).zip(solve(&|i| i >= n / 2));
    let diffs = |x: &Calibration, y: &Calibration| -> Vec<f64> {
        aligned_projection_difference(&x.camera, &y.camera, pixels)
            .into_iter()
            .map(|(_, d)| d)
            .collect()
    };
    let mut diff = diffs(&a, &b);
    let mut diff2 = second
        .as_ref()
        .map(|(c, d)| diffs(c, d))
        .unwrap_or_default();
    let covered = |p: &Vector2<f64>| pixels.iter().any(|q| (q - p).norm() < 0.5);
    let ua = a.aligned_projection_uncertainty_grid(CV_GRID);
    let ub = b.aligned_projection_uncertainty_grid(CV_GRID);
    let mut noise: Vec<f64> = ua
        .iter()
        .zip(&ub)
        .filter(|((p, _), _)| covered(p))
        .map(|((_, x), (_, y))| x.hypot(*y))
        .filter(|v| v.is_finite())
        .collect();
    if diff.is_empty() {
        return None;
    }
    let max = diff.iter().chain(&diff2).cloned().fold(0.0, f64::max);
    let both = |v: &mut Vec<f64>, w: &mut Vec<f64>, q: f64| {
        let x = percentile(v, q);
        if w.is_empty() {
            x
        } else {
            0.5 * (x + percentile(w, q))
        }
    };
    Some(CrossValidation {
        views: [a.views_used(), b.views_used()],
        diff_p50_px: both(&mut diff, &mut diff2, 0.5),
        diff_p90_px: both(&mut diff, &mut diff2, 0.9),
        diff_max_px: max,
        noise_p90_px: percentile(&mut noise, 0.9),
    })
}

/// The models tried, simplest first, when the fitted one does not fit.
const MODELS_BY_COMPLEXITY: [CameraModel; 3] = [
    CameraModel::Brown5,
    CameraModel::KannalaBrandt4,
    CameraModel::Brown8,
];

/// See the module docs. `detector_noise_px` is the detector's per-coordinate
/// corner noise when the caller knows it.
pub fn assess_fit(
    board: &Board,
    views: &[ViewObservation],
    options: &CalibrationOptions,
    cal: &Calibration,
    detector_noise_px: Option<f64>,
) -> FitAssessment {
    assess_fit_with_repeats(board, views, options, cal, detector_noise_px, None)
}

/// [`assess_fit`] with `repeats`, the [`RepeatPairs::find`] of `views`'
/// corners, for its solves (the halves, the other models) to carry
/// instead of searching their views again; a search of another number of
/// views is ignored.
pub fn assess_fit_with_repeats(
    board: &Board,
    views: &[ViewObservation],
    options: &CalibrationOptions,
    cal: &Calibration,
    detector_noise_px: Option<f64>,
    repeats: Option<&RepeatPairs>,
) -> FitAssessment {
    let repeats = repeats.filter(|r| r.views() == views.len());
    let structure = residual_structure(cal, views);
    let noise_ratio = detector_noise_px
        .filter(|n| *n > 0.0)
        .map(|n| cal.residual_sigma_px / n);
    let pixels = covered_grid(cal, views, CV_GRID);
    let cross_validation = cross_validate_over(board, views, options, cal, &pixels, repeats);
    let misfit = structure.as_ref().is_some_and(ResidualStructure::fires)
        || noise_ratio.is_some_and(|r| r > MISFIT_NOISE_RATIO)
        || cross_validation
            .as_ref()
            .is_some_and(|c| c.diff_p90_px > MISFIT_CV_RATIO * c.noise_p90_px);
    let better = if misfit {
        MODELS_BY_COMPLEXITY
            .iter()
            .filter(|m| **m != cal.camera.model)
            .find_map(|&model| {
                let opts = CalibrationOptions {
                    model,
                    initial: None,
                    ..options.clone()
                };
                let other =
                    calibrate_with_repeats(board, cal.image_size, views, &opts, repeats).ok()?;
                let s = residual_structure(&other, views)?;
                (!s.fires()).then(|| {
                    let score = s.z.max(s.radial_z.unwrap_or(f64::NEG_INFINITY));
                    let mut d: Vec<f64> =
                        aligned_projection_difference(&other.camera, &cal.camera, &pixels)
                            .into_iter()
                            .map(|(_, d)| d)
                            .collect();
                    (
                        (model, score),
                        (!d.is_empty()).then(|| percentile(&mut d, 0.9)),
                    )
                })
            })
    } else {
        None
    };
    let (better_model, model_difference_p90_px) = better.unzip();
    FitAssessment {
        structure,
        noise_ratio,
        cross_validation,
        misfit,
        better_model,
        model_difference_p90_px: model_difference_p90_px.flatten(),
    }
}

//! Outlier rejection between Levenberg-Marquardt rounds.
//!
//! Contract: [`reject_outliers`] removes, per round, either the single worst
//! view (when its RMS exceeds [`OutlierRejection::view_rms_ratio`] times the
//! median view RMS and [`OutlierRejection::view_floor_px`]) or else every
//! corner whose residual norm exceeds [`OutlierRejection::corner_sigmas`]
//! robust standard deviations (1.4826 x the median absolute residual
//! coordinate) and [`OutlierRejection::corner_floor_px`], never leaving a
//! view with fewer than 6 corners and never taking a view when only 3
//! remain. Every removal is recorded as a [`Removal`] with its reason; the
//! caller re-solves after each round that removed something.
//!
//! Design: a whole view is judged first, because a mislabelled or blurred
//! board must go as one rather than be nibbled away corner by corner into
//! something that fits.

use nalgebra::Vector2;

use super::lm::SolverView;
use super::{Removal, ViewObservation};
use crate::camera::Camera;

/// Iterative rejection of outlier corners and views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierRejection {
    /// Off: one solve, every corner kept (`--no-outlier-rejection`).
    pub enabled: bool,
    /// A corner is an outlier when its residual norm exceeds this many robust
    /// standard deviations (per coordinate) of all residuals.
    pub corner_sigmas: f64,
    /// ... and exceeds this many pixels (so noise-free data keeps its corners).
    pub corner_floor_px: f64,
    /// A view is an outlier when its RMS exceeds this multiple of the median
    /// view RMS and `view_floor_px`.
    pub view_rms_ratio: f64,
    /// ... and exceeds this many pixels.
    pub view_floor_px: f64,
    /// Rounds of reject-and-resolve.
    pub max_rounds: usize,
}

impl Default for OutlierRejection {
    fn default() -> Self {
        Self {
            enabled: true,
            corner_sigmas: 5.0,
            corner_floor_px: 0.1,
            view_rms_ratio: 3.0,
            view_floor_px: 0.5,
            max_rounds: 5,
        }
    }
}

/// Remove outlier corners (all of them in one round) or else the single worst
/// outlier view. Returns whether anything was removed.
pub(super) fn reject_outliers(
    camera: &Camera,
    views: &mut Vec<SolverView>,
    inputs: &[ViewObservation],
    rules: &OutlierRejection,
    removed: &mut Vec<Removal>,
) -> bool {
    let mut components = Vec::new();
    let mut view_rms = Vec::with_capacity(views.len());
    let mut norms: Vec<Vec<f64>> = Vec::with_capacity(views.len());
    for v in views.iter() {
        let mut sq = 0.0;
        let mut vn = Vec::with_capacity(v.corners.len());
        for (_, o, px) in &v.corners {
            let r = camera
                .project(&(v.pose * o).coords)
                .map_or(Vector2::repeat(f64::INFINITY), |u| px - u);
            components.push(r.x.abs());
            components.push(r.y.abs());
            sq += r.norm_squared();
            vn.push(r.norm());
        }
        view_rms.push((sq / v.corners.len().max(1) as f64).sqrt());
        norms.push(vn);
    }
    // A whole view first: a mislabelled or blurred board shows as one view
    // far worse than the rest, and its corners must not be nibbled away one
    // by one into something that fits.
    if views.len() > 3 {
        let med = median(&mut view_rms.clone());
        let view_threshold = (rules.view_rms_ratio * med).max(rules.view_floor_px);
        let (worst, &worst_rms) = view_rms
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("at least one view");
        if worst_rms > view_threshold {
            let v = views.remove(worst);
            removed.push(Removal {
                view: inputs[v.input_index].name.clone(),
                corner: None,
                residual_px: worst_rms,
                reason: format!(
                    "view RMS {worst_rms:.2} px exceeds {view_threshold:.2} px ({}x the median view)",
                    rules.view_rms_ratio
                ),
            });
            return true;
        }
    }
    // Robust sigma per coordinate from the median absolute residual.
    let sigma = 1.4826 * median(&mut components);
    let corner_threshold = (rules.corner_sigmas * sigma).max(rules.corner_floor_px);
    let mut any = false;
    for (v, vn) in views.iter_mut().zip(&norms) {
        // Keep at least a homography's worth of corners in a view.
        let outliers = vn.iter().filter(|&&e| e > corner_threshold).count();
        if outliers == 0 || v.corners.len() - outliers < 6 {
            continue;
        }
        let name = &inputs[v.input_index].name;
        let mut k = 0;
        v.corners.retain(|(ci, _, _)| {
            let e = vn[k];
            k += 1;
            if e > corner_threshold {
                removed.push(Removal {
                    view: name.clone(),
                    corner: Some(*ci),
                    residual_px: e,
                    reason: format!(
                        "residual {e:.2} px exceeds {corner_threshold:.2} px ({} sigma)",
                        rules.corner_sigmas
                    ),
                });
                false
            } else {
                true
            }
        });
        any = true;
    }
    any
}

/// Median of `values` (sorted in place), 0 when empty.
fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

//! The paper's aggregation over repeated calibration runs, and its
//! comparison with one joint solve.
//!
//! The paper (its sec. V, eq. 16 and 21) calibrates `n` times, computes for
//! each parameter the standard score `z_i = (d_i - mean(d)) / std(d)` over the
//! runs, drops the values with `|z| > 1`, and averages the rest; the averaged
//! parameters form the reported intrinsic matrix. [`zscore_average`] does
//! exactly that, parameter by parameter (each parameter keeps its own set of
//! runs, as the paper's per-parameter table implies). Under normal noise
//! `|z| > 1` discards about a third of good runs, which is why rigcal's
//! default is one joint solve over all views of all runs.

/// The z-score-filtered mean of one parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct FilteredMean {
    /// Mean of the kept runs (NaN when the threshold keeps none).
    pub mean: f64,
    /// Indices of the runs kept (|z| <= threshold).
    pub kept: Vec<usize>,
    /// Standard deviation of all runs (population, as the paper's eq. 21).
    pub spread: f64,
}

/// Drop values whose |z| exceeds `threshold` and average the rest. With
/// zero spread (all equal, or one value) every value is kept. `None` for an
/// empty input or non-finite values.
pub fn zscore_filtered_mean(values: &[f64], threshold: f64) -> Option<FilteredMean> {
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let spread = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let kept: Vec<usize> = if spread > 0.0 {
        (0..values.len())
            .filter(|&i| ((values[i] - mean) / spread).abs() <= threshold)
            .collect()
    } else {
        (0..values.len()).collect()
    };
    let m = kept.iter().map(|&i| values[i]).sum::<f64>() / kept.len() as f64;
    Some(FilteredMean {
        mean: m,
        kept,
        spread,
    })
}

/// Apply [`zscore_filtered_mean`] to every parameter of a set of runs
/// (`runs[i]` = parameter vector of run `i`, all the same length).
pub fn zscore_average(runs: &[Vec<f64>], threshold: f64) -> Option<Vec<FilteredMean>> {
    let n = runs.first()?.len();
    if runs.iter().any(|r| r.len() != n) {
        return None;
    }
    (0..n)
        .map(|k| zscore_filtered_mean(&runs.iter().map(|r| r[k]).collect::<Vec<_>>(), threshold))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_values_beyond_one_standard_score() {
        let v = [10.0, 10.2, 9.8, 10.1, 9.9, 14.0];
        let f = zscore_filtered_mean(&v, 1.0).unwrap();
        assert!(!f.kept.contains(&5));
        assert!((f.mean - 10.0).abs() < 0.1, "{f:?}");
    }

    #[test]
    fn equal_values_are_all_kept() {
        let f = zscore_filtered_mean(&[3.0, 3.0, 3.0], 1.0).unwrap();
        assert_eq!(f.kept, vec![0, 1, 2]);
        assert_eq!(f.mean, 3.0);
        assert!(zscore_filtered_mean(&[], 1.0).is_none());
        assert!(zscore_filtered_mean(&[f64::NAN], 1.0).is_none());
    }
}

//! The solver's running estimate: what its `progress` output carries (a
//! `CalibrationResult` flagged `FLAG_PROGRESS`, JSON) while views come in,
//! so the sequencer can report the focal length's uncertainty during the
//! procedure. It is the running calibration of the views so far
//! (intrinsics only, the solver's coverage guidance), not a result: no
//! file is written from it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// One camera's running calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningCalibration {
    /// The camera.
    pub camera: String,
    /// Views the running calibration used.
    pub views: usize,
    /// Intrinsics by parameter name (`fx`, `fy`, `cx`, `cy`, `k1`, ...).
    pub intrinsics: BTreeMap<String, f64>,
    /// Their standard deviations (1 sigma), by the same names.
    pub std_dev: BTreeMap<String, f64>,
    /// Projection uncertainty (1 sigma) over 90% of the image, pixels.
    pub projection_uncertainty_p90_px: Option<f64>,
    /// The coverage guidance's verdict.
    pub good_enough: bool,
}

impl RunningCalibration {
    /// fx and its standard deviation, when the running calibration has them
    /// (finite).
    pub fn focal(&self) -> Option<(f64, f64)> {
        let fx = *self.intrinsics.get("fx")?;
        let sd = *self.std_dev.get("fx")?;
        (fx.is_finite() && sd.is_finite()).then_some((fx, sd))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_focal_length_needs_both_the_value_and_a_finite_sd() {
        let mut r = RunningCalibration {
            camera: "rgb".into(),
            views: 12,
            intrinsics: [("fx".to_string(), 900.5)].into(),
            std_dev: [("fx".to_string(), 0.7)].into(),
            projection_uncertainty_p90_px: Some(0.2),
            good_enough: false,
        };
        let text = serde_json::to_string(&r).unwrap();
        let back: RunningCalibration = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
        assert_eq!(r.focal(), Some((900.5, 0.7)));
        r.std_dev.insert("fx".into(), f64::INFINITY);
        assert_eq!(r.focal(), None);
        r.std_dev.clear();
        assert_eq!(r.focal(), None);
    }
}

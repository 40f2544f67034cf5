//! The one robust loss of the crate: `rho(e)` of a residual norm `e`, and
//! the iteratively-reweighted-least-squares weight `rho'(e) / e` that the
//! Gauss-Newton normal equations use.
//!
//! Contract: every function takes the *squared* norm `e2 = |r|^2` of a
//! residual block, and the loss's parameter (`threshold_px`, `scale_px`) is
//! in the units of that residual. The intrinsics bundle adjustment
//! ([`crate::calibrate`]) applies it to 2-D pixel residuals, so there the
//! parameter is in pixels (hence the field names, which the command line and
//! `calibration.json` use); [`crate::lsq`] applies it to *whitened* block
//! residuals, so there the parameter is in standard deviations (a caller
//! with a loss in pixels divides by its sigma first, as
//! [`crate::stereo`] does).
//!
//! Design: one type for both solvers, so Huber is written once. The
//! formulas are those both solvers had before they shared this module, to
//! the last bit: `e = sqrt(e2)`, Huber `rho = e2 / 2` for `e <= c` and
//! `c e - c^2 / 2` beyond with weight `c / e`; Cauchy
//! `rho = c^2 / 2 ln(1 + e2 / c^2)` with weight `1 / (1 + e2 / c^2)`.
//!
//! ```
//! use rigcal_math::loss::RobustLoss;
//! let huber = RobustLoss::Huber { threshold_px: 1.0 };
//! assert_eq!(huber.cost(0.25), 0.125); // quadratic inside the threshold
//! assert_eq!(huber.cost(4.0), 1.5); // c e - c^2 / 2 beyond it
//! assert_eq!(huber.weight(4.0), 0.5); // c / e
//! ```

/// A robust loss on a residual norm `e`; see the module docs for the units
/// of its parameter.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub enum RobustLoss {
    /// Plain least squares: `rho = e^2 / 2`, weight 1.
    #[default]
    None,
    /// Quadratic up to `threshold_px`, linear beyond.
    Huber {
        /// The norm where the loss turns linear, in the residual's units.
        threshold_px: f64,
    },
    /// `c^2 / 2 log(1 + (e / c)^2)`.
    Cauchy {
        /// The scale `c`, in the residual's units.
        scale_px: f64,
    },
}

impl RobustLoss {
    /// IRLS weight of a residual whose squared norm is `e2`: 1 for plain
    /// least squares and inside Huber's threshold, in (0, 1] otherwise.
    pub fn weight(&self, e2: f64) -> f64 {
        match *self {
            RobustLoss::None => 1.0,
            RobustLoss::Huber { threshold_px: c } => {
                let e = e2.sqrt();
                if e <= c {
                    1.0
                } else {
                    c / e
                }
            }
            RobustLoss::Cauchy { scale_px: c } => 1.0 / (1.0 + e2 / (c * c)),
        }
    }

    /// Loss value `rho` of a residual whose squared norm is `e2`.
    pub fn cost(&self, e2: f64) -> f64 {
        match *self {
            RobustLoss::None => 0.5 * e2,
            RobustLoss::Huber { threshold_px: c } => {
                let e = e2.sqrt();
                if e <= c {
                    0.5 * e2
                } else {
                    c * e - 0.5 * c * c
                }
            }
            RobustLoss::Cauchy { scale_px: c } => 0.5 * c * c * (1.0 + e2 / (c * c)).ln(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_is_continuous_at_its_threshold_and_cauchy_down_weights() {
        let h = RobustLoss::Huber { threshold_px: 2.0 };
        let below = h.cost(4.0 - 1e-9);
        let above = h.cost(4.0 + 1e-9);
        assert!((below - above).abs() < 1e-8, "{below} vs {above}");
        assert_eq!(h.weight(16.0), 0.5);
        let c = RobustLoss::Cauchy { scale_px: 1.0 };
        assert_eq!(c.weight(0.0), 1.0);
        assert!(c.weight(9.0) < 0.11 && c.cost(9.0) < RobustLoss::None.cost(9.0));
    }
}

//! Small SO(3)/SE(3) helpers used by the optimizers.
//!
//! Poses are `nalgebra::Isometry3<f64>` named `a_from_b` (maps points in b to
//! a). Optimizers perturb poses on the left: `a_from_b <- (exp(dw), dt) *
//! a_from_b` with `dw` a rotation vector, so the Jacobian of a transformed
//! point `p_a = R p_b + t` is `[-[p_a]x | I]` regardless of the current
//! rotation (see CONVENTIONS.md).

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

/// `[v]x`, the cross-product matrix: `skew(a) * b == a.cross(&b)`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Apply a left perturbation `delta = [dw; dt]` to a pose.
pub fn perturb_left(pose: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let dw = Vector3::new(delta[0], delta[1], delta[2]);
    let dt = Vector3::new(delta[3], delta[4], delta[5]);
    let dr = UnitQuaternion::from_scaled_axis(dw);
    Isometry3::from_parts(
        Translation3::from(dr * pose.translation.vector + dt),
        dr * pose.rotation,
    )
}

/// The 6-vector `[rotation vector; translation]` of a pose (OpenCV's rvec, tvec).
pub fn to_rvec_tvec(pose: &Isometry3<f64>) -> Vector6<f64> {
    let w = pose.rotation.scaled_axis();
    let t = pose.translation.vector;
    Vector6::new(w.x, w.y, w.z, t.x, t.y, t.z)
}

/// Inverse of [`to_rvec_tvec`].
pub fn from_rvec_tvec(v: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(v[3], v[4], v[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2])),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn left_perturbation_jacobian_is_minus_skew() {
        let pose = from_rvec_tvec(&Vector6::new(0.3, -0.2, 0.9, 0.1, 0.2, 1.5));
        let p = Vector3::new(0.05, -0.1, 0.0);
        let pa = pose * nalgebra::Point3::from(p);
        let eps = 1e-7;
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = eps;
            let pp = perturb_left(&pose, &d) * nalgebra::Point3::from(p);
            let mut dm = Vector6::zeros();
            dm[k] = -eps;
            let pm = perturb_left(&pose, &dm) * nalgebra::Point3::from(p);
            let fd = (pp - pm) / (2.0 * eps);
            let analytic = if k < 3 {
                -skew(&pa.coords).column(k).into_owned()
            } else {
                Matrix3::identity().column(k - 3).into_owned()
            };
            assert!(
                (fd - analytic).norm() < 1e-7,
                "column {k}: {fd} vs {analytic}"
            );
        }
    }

    #[test]
    fn rvec_round_trip() {
        let v = Vector6::new(0.3, -0.2, 0.9, 0.1, 0.2, 1.5);
        let back = to_rvec_tvec(&from_rvec_tvec(&v));
        assert!((v - back).norm() < 1e-12);
    }
}

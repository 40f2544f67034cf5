//! Plane-to-image homographies: normalized DLT, then Levenberg-Marquardt
//! refinement of the image-space (geometric) error.
//!
//! `H` maps board-plane points `(X, Y, 1)` to image points `s (u, v, 1)`. The
//! DLT (Hartley's normalization: centroid to the origin, mean distance
//! sqrt(2)) minimizes an algebraic error; the refinement then minimizes
//! `sum |x_i - H(X_i)|^2` over the 8 degrees of freedom, which is the maximum
//! likelihood estimate under isotropic pixel noise.
//!
//! Degenerate input (fewer than 4 points, collinear points, non-finite values)
//! returns [`HomographyError`] rather than a meaningless matrix.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

/// Why a homography could not be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HomographyError {
    /// Fewer than 4 point pairs.
    #[error("a homography needs at least 4 point pairs, got {got}")]
    TooFewPoints {
        /// Point pairs given.
        got: usize,
    },
    /// The points do not span the plane.
    #[error("the points are collinear (or nearly), so they do not fix a homography")]
    Collinear,
    /// A point has a NaN or infinite coordinate.
    #[error("a point is NaN or infinite")]
    NonFinite,
}

/// Relative size of the smallest to the largest spread of a point set below
/// which it is called collinear.
const COLLINEAR_RATIO: f64 = 1e-6;

/// Hartley normalization `T` with `T * (x, y, 1)` centred and of mean distance sqrt(2).
fn normalization(points: &[Vector2<f64>]) -> Result<Matrix3<f64>, HomographyError> {
    let n = points.len() as f64;
    let c = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mut cov = nalgebra::Matrix2::zeros();
    let mut mean_dist = 0.0;
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
        mean_dist += d.norm();
    }
    mean_dist /= n;
    let eig = cov.symmetric_eigen();
    let (lo, hi) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if !(hi > 0.0) || lo <= COLLINEAR_RATIO * COLLINEAR_RATIO * hi || mean_dist <= 0.0 {
        return Err(HomographyError::Collinear);
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Ok(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply(h: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(q.x / q.z, q.y / q.z)
}

/// Map a point by a homography.
pub fn transform(h: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    apply(h, p)
}

fn check(plane: &[Vector2<f64>], image: &[Vector2<f64>]) -> Result<(), HomographyError> {
    assert_eq!(plane.len(), image.len(), "point lists must pair up");
    if plane.len() < 4 {
        return Err(HomographyError::TooFewPoints { got: plane.len() });
    }
    if plane
        .iter()
        .chain(image)
        .any(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(HomographyError::NonFinite);
    }
    Ok(())
}

/// Normalized DLT estimate of `H` with `image ~ H * plane`, scaled so `H[(2,2)] = 1`
/// when possible (else unit Frobenius norm).
pub fn dlt(
    plane: &[Vector2<f64>],
    image: &[Vector2<f64>],
) -> Result<Matrix3<f64>, HomographyError> {
    check(plane, image)?;
    let tp = normalization(plane)?;
    let ti = normalization(image)?;
    // Accumulate A^T A (9x9) directly: the null vector of A is its eigenvector
    // of the smallest eigenvalue. After normalization this is well conditioned.
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (p, q) in plane.iter().zip(image) {
        let p = apply(&tp, p);
        let q = apply(&ti, q);
        let rows = [
            SVector::<f64, 9>::from_column_slice(&[
                -p.x,
                -p.y,
                -1.0,
                0.0,
                0.0,
                0.0,
                q.x * p.x,
                q.x * p.y,
                q.x,
            ]),
            SVector::<f64, 9>::from_column_slice(&[
                0.0,
                0.0,
                0.0,
                -p.x,
                -p.y,
                -1.0,
                q.y * p.x,
                q.y * p.y,
                q.y,
            ]),
        ];
        for r in &rows {
            ata += r * r.transpose();
        }
    }
    let eig = ata.symmetric_eigen();
    let (imin, _) =
        eig.eigenvalues
            .iter()
            .enumerate()
            .fold(
                (0, f64::INFINITY),
                |(bi, bv), (i, &v)| if v < bv { (i, v) } else { (bi, bv) },
            );
    let h = eig.eigenvectors.column(imin);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let ti_inv = ti.try_inverse().ok_or(HomographyError::Collinear)?;
    let hm = ti_inv * hn * tp;
    Ok(normalize_scale(hm))
}

fn normalize_scale(h: Matrix3<f64>) -> Matrix3<f64> {
    if h[(2, 2)].abs() > 1e-12 * h.norm() {
        h / h[(2, 2)]
    } else {
        h / h.norm()
    }
}

/// DLT followed by Levenberg-Marquardt on the geometric image error.
pub fn estimate(
    plane: &[Vector2<f64>],
    image: &[Vector2<f64>],
) -> Result<Matrix3<f64>, HomographyError> {
    let h0 = dlt(plane, image)?;
    Ok(refine(&h0, plane, image))
}

/// Sum of squared image-space errors of `H`.
pub fn squared_error(h: &Matrix3<f64>, plane: &[Vector2<f64>], image: &[Vector2<f64>]) -> f64 {
    plane
        .iter()
        .zip(image)
        .map(|(p, q)| (apply(h, p) - q).norm_squared())
        .sum()
}

/// Levenberg-Marquardt over all 9 entries of `H` (the scale direction is
/// damped away and the result renormalized), minimizing the image error.
pub fn refine(h0: &Matrix3<f64>, plane: &[Vector2<f64>], image: &[Vector2<f64>]) -> Matrix3<f64> {
    let mut h = *h0;
    let mut cost = squared_error(&h, plane, image);
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let mut jtj = SMatrix::<f64, 9, 9>::zeros();
        let mut jtr = SVector::<f64, 9>::zeros();
        for (p, q) in plane.iter().zip(image) {
            let w = h[(2, 0)] * p.x + h[(2, 1)] * p.y + h[(2, 2)];
            let u = (h[(0, 0)] * p.x + h[(0, 1)] * p.y + h[(0, 2)]) / w;
            let v = (h[(1, 0)] * p.x + h[(1, 1)] * p.y + h[(1, 2)]) / w;
            let r = Vector2::new(q.x - u, q.y - v);
            let iw = 1.0 / w;
            // d(u, v)/dh (row-major h); the residual is q - (u, v).
            let ju = SVector::<f64, 9>::from_column_slice(&[
                p.x * iw,
                p.y * iw,
                iw,
                0.0,
                0.0,
                0.0,
                -u * p.x * iw,
                -u * p.y * iw,
                -u * iw,
            ]);
            let jv = SVector::<f64, 9>::from_column_slice(&[
                0.0,
                0.0,
                0.0,
                p.x * iw,
                p.y * iw,
                iw,
                -v * p.x * iw,
                -v * p.y * iw,
                -v * iw,
            ]);
            jtj += ju * ju.transpose() + jv * jv.transpose();
            jtr += ju * r.x + jv * r.y;
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for i in 0..9 {
                a[(i, i)] += lambda * (a[(i, i)] + 1e-12);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = normalize_scale(
                h + Matrix3::new(
                    step[0], step[1], step[2], step[3], step[4], step[5], step[6], step[7], step[8],
                ),
            );
            let c = squared_error(&cand, plane, image);
            if c.is_finite() && c < cost {
                let rel = (cost - c) / cost.max(1e-300);
                h = cand;
                cost = c;
                lambda = (lambda * 0.3).max(1e-12);
                // Beyond 1e-10 the DLT-initialized fit only polishes noise.
                improved = rel > 1e-10;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Vec<Vector2<f64>> {
        (0..6)
            .flat_map(|r| (0..9).map(move |c| Vector2::new(c as f64 * 0.03, r as f64 * 0.03)))
            .collect()
    }

    #[test]
    fn recovers_an_exact_homography() {
        let h = Matrix3::new(900.0, 20.0, 300.0, -15.0, 880.0, 200.0, 0.1, -0.2, 1.0);
        let plane = grid();
        let image: Vec<_> = plane.iter().map(|p| apply(&h, p)).collect();
        let est = estimate(&plane, &image).unwrap();
        assert!((est - h).norm() / h.norm() < 1e-9, "{est} vs {h}");
    }

    #[test]
    fn refinement_does_not_worsen_the_dlt() {
        let h = Matrix3::new(900.0, 20.0, 300.0, -15.0, 880.0, 200.0, 0.1, -0.2, 1.0);
        let plane = grid();
        let image: Vec<_> = plane
            .iter()
            .enumerate()
            .map(|(i, p)| {
                apply(&h, p)
                    + Vector2::new(
                        ((i * 7) % 5) as f64 * 0.2 - 0.4,
                        ((i * 3) % 7) as f64 * 0.1 - 0.3,
                    )
            })
            .collect();
        let d = dlt(&plane, &image).unwrap();
        let r = refine(&d, &plane, &image);
        assert!(squared_error(&r, &plane, &image) <= squared_error(&d, &plane, &image));
    }

    #[test]
    fn collinear_points_are_an_error() {
        let plane: Vec<_> = (0..9).map(|c| Vector2::new(c as f64 * 0.03, 0.0)).collect();
        let image: Vec<_> = (0..9).map(|c| Vector2::new(c as f64 * 30.0, 5.0)).collect();
        assert_eq!(dlt(&plane, &image), Err(HomographyError::Collinear));
        assert_eq!(
            dlt(&plane[..3], &image[..3]),
            Err(HomographyError::TooFewPoints { got: 3 })
        );
    }
}

//! Initial estimates for calibration: Zhang's closed form for `K` from plane
//! homographies, the pose of a view from its homography, and the linear
//! least-squares initialization of radial distortion.
//!
//! Zhang (2000): each homography `H = [h1 h2 h3] ~ K [r1 r2 t]` gives two
//! linear constraints on `B = K^-T K^-1`, `h1^T B h2 = 0` and
//! `h1^T B h1 - h2^T B h2 = 0`; stacked as `V b = 0`,
//! `b = [B11, B12, B22, B13, B23, B33]`, solved by the smallest eigenvector.
//! Then (the corrected formulas of the paper's eq. 15):
//!
//! ```text
//! v0 = (B12 B13 - B11 B23) / (B11 B22 - B12^2)
//! lambda = B33 - (B13^2 + v0 (B12 B13 - B11 B23)) / B11
//! fx = sqrt(lambda / B11),  fy = sqrt(lambda B11 / (B11 B22 - B12^2))
//! gamma = -B12 fx^2 fy / lambda,  u0 = gamma v0 / fy - B13 fx^2 / lambda
//! ```
//!
//! With near-fronto-parallel views the system is near-singular and the closed
//! form can return an imaginary focal length or a principal point far off the
//! image. [`initial_intrinsics`] then falls back to OpenCV's initialization
//! (principal point at the image centre, solve only for `fx`, `fy`), and says
//! which one it used.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector2, Vector3,
};

/// The closed-form pinhole intrinsics (no distortion).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeIntrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Skew `gamma` of Zhang's `K` (pixels); the camera models have none.
    pub skew: f64,
}

/// Which initializer produced the intrinsics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitMethod {
    /// Zhang's closed form.
    Zhang,
    /// Principal point at the image centre, focal lengths by least squares
    /// (used when Zhang's closed form is not physical).
    CentredPrincipalPoint,
    /// Principal point at the image centre, the focal length chosen from a
    /// logarithmic sweep by reprojection error (used when neither closed
    /// form is physical, e.g. with fronto-parallel views).
    FocalSweep,
    /// The caller's initial camera (no initializer ran).
    Provided,
}

fn v_row(h: &Matrix3<f64>, i: usize, j: usize) -> SVector<f64, 6> {
    let hi = h.column(i);
    let hj = h.column(j);
    SVector::<f64, 6>::from_column_slice(&[
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ])
}

/// Zhang's closed form. `None` when the result is not a physical camera.
pub fn zhang_closed_form(homographies: &[Matrix3<f64>]) -> Option<PinholeIntrinsics> {
    if homographies.len() < 3 {
        return None;
    }
    let mut vtv = SMatrix::<f64, 6, 6>::zeros();
    for h in homographies {
        // Condition each homography to unit norm so views weigh alike.
        let h = h / h.norm();
        let a = v_row(&h, 0, 1);
        let b = v_row(&h, 0, 0) - v_row(&h, 1, 1);
        vtv += a * a.transpose() + b * b.transpose();
    }
    let eig = vtv.symmetric_eigen();
    let imin = eig.eigenvalues.imin();
    let mut b = eig.eigenvectors.column(imin).into_owned();
    if b[0] < 0.0 {
        b = -b;
    }
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    if !(b11 > 0.0 && den > 0.0) {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    if !(lambda / b11 > 0.0) {
        return None;
    }
    let fx = (lambda / b11).sqrt();
    let fy = (lambda * b11 / den).sqrt();
    let skew = -b12 * fx * fx * fy / lambda;
    let u0 = skew * v0 / fy - b13 * fx * fx / lambda;
    let k = PinholeIntrinsics {
        fx,
        fy,
        cx: u0,
        cy: v0,
        skew,
    };
    [fx, fy, u0, v0, skew]
        .iter()
        .all(|v| v.is_finite())
        .then_some(k)
}

/// OpenCV's `initIntrinsicParams2D`: the principal point at the image centre,
/// then `1/fx^2`, `1/fy^2` by linear least squares from the orthogonality
/// constraints of every homography.
pub fn centred_principal_point(
    homographies: &[Matrix3<f64>],
    image_size: [u32; 2],
) -> Option<PinholeIntrinsics> {
    let cx = (image_size[0] as f64 - 1.0) * 0.5;
    let cy = (image_size[1] as f64 - 1.0) * 0.5;
    let n = homographies.len();
    let mut a = DMatrix::<f64>::zeros(2 * n, 2);
    let mut rhs = nalgebra::DVector::<f64>::zeros(2 * n);
    let shift = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    for (i, h) in homographies.iter().enumerate() {
        let h = shift * h;
        let h = h / h.norm();
        // Vanishing points of the board axes and the diagonals.
        let h1 = h.column(0);
        let h2 = h.column(1);
        let d1 = (h1 + h2) * 0.5;
        let d2 = (h1 - h2) * 0.5;
        // h1^T B h2 = 0 and d1^T B d2 = 0 with B = diag(1/fx^2, 1/fy^2, 1)
        a[(2 * i, 0)] = h1[0] * h2[0];
        a[(2 * i, 1)] = h1[1] * h2[1];
        rhs[2 * i] = -h1[2] * h2[2];
        a[(2 * i + 1, 0)] = d1[0] * d2[0];
        a[(2 * i + 1, 1)] = d1[1] * d2[1];
        rhs[2 * i + 1] = -d1[2] * d2[2];
    }
    let sol = a.svd(true, true).solve(&rhs, 1e-15).ok()?;
    let (ifx2, ify2) = (sol[0], sol[1]);
    if !(ifx2 > 0.0 && ify2 > 0.0) {
        return None;
    }
    Some(PinholeIntrinsics {
        fx: (1.0 / ifx2).sqrt(),
        fy: (1.0 / ify2).sqrt(),
        cx,
        cy,
        skew: 0.0,
    })
}

/// Zhang's closed form when it is physical and plausible (focal lengths
/// within a factor 3 of each other, principal point within the image), else
/// the centred-principal-point initializer.
pub fn initial_intrinsics(
    homographies: &[Matrix3<f64>],
    image_size: [u32; 2],
) -> Option<(PinholeIntrinsics, InitMethod)> {
    let (w, h) = (image_size[0] as f64, image_size[1] as f64);
    if let Some(k) = zhang_closed_form(homographies) {
        let aspect = k.fx / k.fy;
        let plausible = (1.0 / 3.0..3.0).contains(&aspect)
            && (0.0..w).contains(&k.cx)
            && (0.0..h).contains(&k.cy)
            && k.fx > 0.05 * w
            && k.fx < 100.0 * w
            && k.skew.abs() < 0.1 * k.fx;
        if plausible {
            return Some((k, InitMethod::Zhang));
        }
    }
    if let Some(k) = centred_principal_point(homographies, image_size) {
        if k.fx > 0.05 * w && k.fx < 100.0 * w && (1.0 / 3.0..3.0).contains(&(k.fx / k.fy)) {
            return Some((k, InitMethod::CentredPrincipalPoint));
        }
    }
    None
}

/// The focal length (square pixels, principal point at the image centre)
/// that minimizes the total reprojection error of planar poses, searched
/// over `[0.2, 20] * width` on a logarithmic grid and then refined by a
/// golden-section search. `views` pairs board-plane points with pixels.
pub fn focal_sweep(
    views: &[(Vec<nalgebra::Point3<f64>>, Vec<Vector2<f64>>)],
    image_size: [u32; 2],
) -> Option<PinholeIntrinsics> {
    let w = image_size[0] as f64;
    let cx = (image_size[0] as f64 - 1.0) * 0.5;
    let cy = (image_size[1] as f64 - 1.0) * 0.5;
    let cost = |f: f64| -> f64 {
        let cam = crate::Camera::brown5(f, f, cx, cy, [0.0; 5]);
        views
            .iter()
            .map(|(obj, px)| match crate::pnp::planar_pose(&cam, obj, px) {
                Ok(p) => p.rms_px * p.rms_px * obj.len() as f64,
                Err(_) => f64::INFINITY,
            })
            .sum()
    };
    let grid: Vec<f64> = (0..=40)
        .map(|i| w * 0.2 * 100f64.powf(i as f64 / 40.0))
        .collect();
    let costs: Vec<f64> = grid.iter().map(|&f| cost(f)).collect();
    let best = (0..grid.len())
        .filter(|&i| costs[i].is_finite())
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))?;
    let mut lo = grid[best.saturating_sub(1)].ln();
    let mut hi = grid[(best + 1).min(grid.len() - 1)].ln();
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..30 {
        let a = hi - phi * (hi - lo);
        let b = lo + phi * (hi - lo);
        if cost(a.exp()) < cost(b.exp()) {
            hi = b;
        } else {
            lo = a;
        }
    }
    let f = (0.5 * (lo + hi)).exp();
    Some(PinholeIntrinsics {
        fx: f,
        fy: f,
        cx,
        cy,
        skew: 0.0,
    })
}

/// The pose `camera_from_board` from a homography `H ~ K [r1 r2 t]`; the
/// rotation is the nearest rotation to `[r1 r2 r1 x r2]`, and the sign is
/// chosen so the board is in front of the camera.
pub fn pose_from_homography(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<Isometry3<f64>> {
    let kinv = k.try_inverse()?;
    let m = kinv * h;
    let n1 = m.column(0).norm();
    let n2 = m.column(1).norm();
    if !(n1 > 0.0 && n2 > 0.0) {
        return None;
    }
    let mut scale = 2.0 / (n1 + n2);
    if m[(2, 2)] * scale < 0.0 {
        scale = -scale;
    }
    let r1 = m.column(0) * scale;
    let r2 = m.column(1) * scale;
    let t = m.column(2) * scale;
    let r3 = r1.cross(&r2);
    let approx = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = approx.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        r = u2 * vt;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Some(Isometry3::from_parts(
        Translation3::from(Vector3::from(t)),
        rot,
    ))
}

/// Linear least squares for radial `k1, k2` (Zhang 2000, sec. 3.3): with the
/// undistorted projections `(u, v)` and normalized coordinates `(x, y)`, the
/// observed `(u~, v~)` satisfy `u~ - u = (u - cx)(k1 r^2 + k2 r^4)` (and alike
/// for v). Returns `[k1, k2]`, or zeros when the system is singular.
pub fn radial_distortion_init(
    samples: &[(Vector2<f64>, Vector2<f64>, Vector2<f64>)],
    cx: f64,
    cy: f64,
) -> [f64; 2] {
    // samples: (normalized undistorted xy, ideal pixel uv, observed pixel)
    let mut ata = nalgebra::Matrix2::<f64>::zeros();
    let mut atb = Vector2::<f64>::zeros();
    for (n, ideal, obs) in samples {
        let r2 = n.norm_squared();
        let rows = [
            (
                Vector2::new((ideal.x - cx) * r2, (ideal.x - cx) * r2 * r2),
                obs.x - ideal.x,
            ),
            (
                Vector2::new((ideal.y - cy) * r2, (ideal.y - cy) * r2 * r2),
                obs.y - ideal.y,
            ),
        ];
        for (a, b) in rows {
            ata += a * a.transpose();
            atb += a * b;
        }
    }
    match ata.try_inverse() {
        Some(inv) if ata.determinant().abs() > 1e-18 * ata.norm_squared() => {
            let k = inv * atb;
            if k.x.is_finite() && k.y.is_finite() {
                [k.x, k.y]
            } else {
                [0.0, 0.0]
            }
        }
        _ => [0.0, 0.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::homography;

    fn views() -> Vec<Isometry3<f64>> {
        [
            (0.3, -0.2, 0.1, -0.1, -0.05, 0.6),
            (-0.4, 0.1, -0.2, -0.12, -0.08, 0.7),
            (0.1, 0.5, 0.3, -0.05, -0.1, 0.55),
            (-0.2, -0.4, 0.0, -0.15, -0.02, 0.8),
        ]
        .iter()
        .map(|&(a, b, c, x, y, z)| {
            Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_euler_angles(a, b, c),
            )
        })
        .collect()
    }

    #[test]
    fn closed_form_recovers_exact_intrinsics_and_poses() {
        let k = Matrix3::new(900.0, 0.0, 641.0, 0.0, 910.0, 362.0, 0.0, 0.0, 1.0);
        let plane: Vec<Vector2<f64>> = (0..6)
            .flat_map(|r| (0..9).map(move |c| Vector2::new(c as f64 * 0.03, r as f64 * 0.03)))
            .collect();
        let mut hs = Vec::new();
        for pose in views() {
            let image: Vec<_> = plane
                .iter()
                .map(|p| {
                    let q = k * (pose * nalgebra::Point3::new(p.x, p.y, 0.0)).coords;
                    Vector2::new(q.x / q.z, q.y / q.z)
                })
                .collect();
            let h = homography::estimate(&plane, &image).unwrap();
            let back = pose_from_homography(&k, &h).unwrap();
            assert!((back.translation.vector - pose.translation.vector).norm() < 1e-9);
            assert!(back.rotation.angle_to(&pose.rotation) < 1e-9);
            hs.push(h);
        }
        let est = zhang_closed_form(&hs).unwrap();
        assert!(
            (est.fx - 900.0).abs() < 1e-6 && (est.fy - 910.0).abs() < 1e-6,
            "{est:?}"
        );
        assert!(
            (est.cx - 641.0).abs() < 1e-6 && (est.cy - 362.0).abs() < 1e-6,
            "{est:?}"
        );
        assert!(est.skew.abs() < 1e-6);
        let c = centred_principal_point(&hs, [1280, 720]).unwrap();
        assert!((c.fx - 900.0).abs() < 10.0, "{c:?}");
    }

    #[test]
    fn fewer_than_three_views_give_no_closed_form() {
        assert!(zhang_closed_form(&[Matrix3::identity(), Matrix3::identity()]).is_none());
    }
}

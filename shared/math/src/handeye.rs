//! Hand-eye calibration, `A X = X B`, from robot motion and a static target.
//!
//! Inputs are absolute poses: `hand_in_base[i]` (a ground robot's base in
//! its odometry frame, or an arm's flange in its base) and `target_in_camera[i]`
//! (the board's pose from PnP) at the same instants. For every pair `i < j`
//! (as OpenCV's `calibrateHandEye` does),
//! `A = hand_in_base[j]^-1 hand_in_base[i]`,
//! `B = target_in_camera[j] target_in_camera[i]^-1`, and `X = hand_from_camera`.
//!
//! Rotation by Park & Martin (1994): with `alpha = log(R_A)`, `beta = log(R_B)`,
//! `M = sum beta alpha^T`, `R_X = (M^T M)^-1/2 M^T`; translation by linear
//! least squares on `(R_A - I) t_X = R_X t_B - t_A`.
//!
//! # Planar motion
//! A ground robot only turns about its vertical axis. Then all `alpha` are
//! parallel: the rotation equations fix the mount's tilt but not its
//! rotation about that axis, and the translation along the axis (the
//! camera height) never enters the equations. [`hand_eye`] detects this and
//! reports the unobservable directions instead of a pose; with a height
//! prior it solves the rotation about the axis jointly with the in-plane
//! translation from the translation equations. That needs motion along an
//! arc: turns in place about one point commute with any rotation of the
//! mount about the axis, so they show only the lever arm's length, and the
//! yaw is reported unobservable.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

/// What [`hand_eye`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEye {
    /// `hand_from_camera`, when every direction was determined.
    pub hand_from_camera: Option<Isometry3<f64>>,
    /// Directions the motion could not determine (human-readable).
    pub unobservable: Vec<String>,
    /// Whether the planar-motion case was detected.
    pub planar: bool,
    /// The common rotation axis in the hand frame (planar case).
    pub axis: Option<Vector3<f64>>,
    /// RMS of the translation equations' residuals, metres.
    pub translation_rms_m: f64,
    /// Relative motions (pose pairs within a group) that went into the solve.
    pub pairs: usize,
}

/// Why no estimate could be made at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    /// Fewer poses than the solve needs, over every group.
    #[error("hand-eye needs at least {need} pose pairs, got {got}")]
    TooFewPoses {
        /// Poses needed (3).
        need: usize,
        /// Poses given.
        got: usize,
    },
    /// A hand or target pose has a NaN or infinite component.
    #[error("pose {index} is not finite")]
    NonFinite {
        /// The pose's index, counted over every group in order.
        index: usize,
    },
    /// No relative motion rotates enough to fix the rotation.
    #[error("the hand never rotates: rotation is unobservable")]
    NoRotation,
}

/// Motions with less rotation than this carry no rotation information.
const MIN_ROTATION_RAD: f64 = 1e-3;
/// Rotation axes within this fraction (second/first singular value) are one axis.
const PLANAR_RATIO: f64 = 0.02;

fn finite(p: &Isometry3<f64>) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

/// Solve `A X = X B`. `height_prior` (metres along the common rotation axis
/// of the hand frame, oriented upwards, i.e. the camera height for a ground
/// robot) is used only in the planar case.
pub fn hand_eye(
    hand_in_base: &[Isometry3<f64>],
    target_in_camera: &[Isometry3<f64>],
    height_prior: Option<f64>,
) -> Result<HandEye, HandEyeError> {
    let n = hand_in_base.len().min(target_in_camera.len());
    hand_eye_groups(
        &[(&hand_in_base[..n], &target_in_camera[..n])],
        height_prior,
    )
}

/// [`hand_eye`] with motions formed only within each group: for a ground
/// robot whose wheel odometry is only trusted over short motions (the turns
/// at one waypoint), each waypoint is a group.
pub fn hand_eye_groups(
    groups: &[(&[Isometry3<f64>], &[Isometry3<f64>])],
    height_prior: Option<f64>,
) -> Result<HandEye, HandEyeError> {
    let mut motions = Vec::new();
    let mut poses = 0;
    for (hands, targets) in groups {
        let n = hands.len().min(targets.len());
        for i in 0..n {
            if !finite(&hands[i]) || !finite(&targets[i]) {
                return Err(HandEyeError::NonFinite { index: poses + i });
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                let a = hands[j].inverse() * hands[i];
                let b = targets[j] * targets[i].inverse();
                motions.push((a, b));
            }
        }
        poses += n;
    }
    if poses < 3 {
        return Err(HandEyeError::TooFewPoses {
            need: 3,
            got: poses,
        });
    }
    let rotating: Vec<&(Isometry3<f64>, Isometry3<f64>)> = motions
        .iter()
        .filter(|(a, _)| a.rotation.angle() > MIN_ROTATION_RAD)
        .collect();
    if rotating.len() < 2 {
        return Err(HandEyeError::NoRotation);
    }
    // Are the rotation axes all parallel?
    let axes = DMatrix::from_fn(3, rotating.len(), |r, c| {
        let w = rotating[c].0.rotation.scaled_axis();
        w[r] / w.norm()
    });
    let sv = axes.clone().svd(true, false);
    let mut s = sv.singular_values.as_slice().to_vec();
    s.sort_by(|a, b| b.total_cmp(a));
    let planar = s.len() < 2 || s[1] < PLANAR_RATIO * s[0];

    if !planar {
        let r = park_rotation(&rotating);
        let (t, rms) = solve_translation(&motions, &r, None);
        return Ok(HandEye {
            hand_from_camera: Some(Isometry3::from_parts(Translation3::from(t), r)),
            unobservable: Vec::new(),
            planar: false,
            axis: None,
            translation_rms_m: rms,
            pairs: motions.len(),
        });
    }

    // Planar: common axis in the hand frame (a) and camera frame (b).
    let u = sv.u.expect("computed");
    let imax = sv.singular_values.imax();
    let mut a_axis = Vector3::new(u[(0, imax)], u[(1, imax)], u[(2, imax)]);
    // Orient the axis upwards (+z of the hand frame) so a height prior
    // means height; an axis lying in the hand's xy plane keeps its sign
    // from the first rotation.
    let up = if a_axis.z.abs() > 0.1 {
        a_axis.z
    } else {
        a_axis.dot(&rotating[0].0.rotation.scaled_axis())
    };
    if up < 0.0 {
        a_axis = -a_axis;
    }
    let mut b_mean = Vector3::zeros();
    for (a, b) in &rotating {
        let sign = if a.rotation.scaled_axis().dot(&a_axis) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        b_mean += b.rotation.scaled_axis().normalize() * sign;
    }
    let b_axis = b_mean.normalize();
    let r0 = UnitQuaternion::rotation_between(&b_axis, &a_axis).unwrap_or_else(|| {
        // Antiparallel: any half turn about a perpendicular axis.
        let perp = b_axis
            .cross(&Vector3::x())
            .try_normalize(1e-9)
            .unwrap_or_else(|| b_axis.cross(&Vector3::y()).normalize());
        UnitQuaternion::from_axis_angle(&Unit::new_normalize(perp), std::f64::consts::PI)
    });
    let mut unobservable = vec![
        "translation along the rotation axis (the camera height for a ground robot)".to_string(),
    ];
    let Some(height) = height_prior else {
        unobservable.push(
            "rotation about the rotation axis (yaw), unless solved with a height prior".into(),
        );
        return Ok(HandEye {
            hand_from_camera: None,
            unobservable,
            planar: true,
            axis: Some(a_axis),
            translation_rms_m: f64::NAN,
            pairs: motions.len(),
        });
    };
    unobservable.clear();
    // Unknowns: t (3, with t.a fixed by the prior), c = cos psi, s = sin psi.
    // Rot(a, psi) u = (a.u) a + c (u - (a.u) a) + s (a x u).
    let rows = 3 * motions.len() + 1;
    let mut m = DMatrix::<f64>::zeros(rows, 5);
    let mut rhs = DVector::<f64>::zeros(rows);
    for (k, (a, b)) in motions.iter().enumerate() {
        let ra = a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        let uvec = r0 * b.translation.vector;
        let along = a_axis.dot(&uvec);
        let perp = uvec - a_axis * along;
        let cross = a_axis.cross(&uvec);
        for r in 0..3 {
            let row = 3 * k + r;
            for c in 0..3 {
                m[(row, c)] = ra[(r, c)];
            }
            m[(row, 3)] = -perp[r];
            m[(row, 4)] = -cross[r];
            rhs[row] = along * a_axis[r] - a.translation.vector[r];
        }
    }
    // The height prior: a . t = height (weighted strongly: it is a constraint).
    let w = 1e3;
    for c in 0..3 {
        m[(rows - 1, c)] = w * a_axis[c];
    }
    rhs[rows - 1] = w * height;
    // (c, s) must be a unit vector: for in-place turns (t_A = 0) the
    // in-plane equations are homogeneous and a free least squares would
    // return c = s = 0. So t is eliminated by least squares for each psi
    // and psi found by a grid and golden-section search.
    let mt = m.columns(0, 3).into_owned();
    let mcs = m.columns(3, 2).into_owned();
    let mtm_inv = (mt.transpose() * &mt)
        .try_inverse()
        .ok_or(HandEyeError::NoRotation)?;
    let cost = |psi: f64| -> f64 {
        let q = nalgebra::DVector::from_vec(vec![psi.cos(), psi.sin()]);
        let r = &rhs - &mcs * q;
        let t = &mtm_inv * (mt.transpose() * &r);
        (&mt * t - r).norm_squared()
    };
    let steps = 720;
    let best = (0..steps)
        .map(|k| -std::f64::consts::PI + std::f64::consts::TAU * k as f64 / steps as f64)
        .min_by(|a, b| cost(*a).total_cmp(&cost(*b)))
        .expect("steps");
    let (mut lo, mut hi) = (
        best - std::f64::consts::TAU / steps as f64,
        best + std::f64::consts::TAU / steps as f64,
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let (x1, x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if cost(x1) < cost(x2) {
            hi = x2;
        } else {
            lo = x1;
        }
    }
    let psi = 0.5 * (lo + hi);
    // Is psi determined at all? Pure in-place turns about the base origin
    // commute with any rotation about the axis, so the cost is flat in psi
    // (only the lever arm's length is seen). From the curvature and the
    // residual level: sigma_psi^2 ~ 2 s^2 / cost''.
    let h = 1e-3;
    let curvature = (cost(psi + h) - 2.0 * cost(psi) + cost(psi - h)) / (h * h);
    let dof = (rows as f64 - 5.0).max(1.0);
    let s2 = (cost(psi) / dof).max(1e-18);
    let sigma_psi = if curvature > 0.0 {
        (2.0 * s2 / curvature).sqrt()
    } else {
        f64::INFINITY
    };
    if sigma_psi > 5f64.to_radians() {
        return Ok(HandEye {
            hand_from_camera: None,
            unobservable: vec![format!(
                "rotation about the rotation axis (yaw; sigma about {:.0} deg): the motions are turns about one point, which any rotation of the mount about that axis explains; drive along an arc",
                sigma_psi.to_degrees().min(180.0)
            )],
            planar: true,
            axis: Some(a_axis),
            translation_rms_m: f64::NAN,
            pairs: motions.len(),
        });
    }
    let r = UnitQuaternion::from_axis_angle(&Unit::new_normalize(a_axis), psi) * r0;
    let (t, rms) = solve_translation(&motions, &r, Some((&a_axis, height)));
    let lever = (t - a_axis * a_axis.dot(&t)).norm();
    if lever < 0.01 {
        unobservable.push(
            "rotation about the axis is weak: the camera is within 1 cm of the rotation axis"
                .into(),
        );
    }
    Ok(HandEye {
        hand_from_camera: Some(Isometry3::from_parts(Translation3::from(t), r)),
        unobservable,
        planar: true,
        axis: Some(a_axis),
        translation_rms_m: rms,
        pairs: motions.len(),
    })
}

fn park_rotation(rotating: &[&(Isometry3<f64>, Isometry3<f64>)]) -> UnitQuaternion<f64> {
    let mut m = Matrix3::zeros();
    for (a, b) in rotating {
        m += b.rotation.scaled_axis() * a.rotation.scaled_axis().transpose();
    }
    // R = (M^T M)^-1/2 M^T
    let mtm = m.transpose() * m;
    let eig = mtm.symmetric_eigen();
    let inv_sqrt = eig.eigenvectors
        * Matrix3::from_diagonal(&eig.eigenvalues.map(|v| 1.0 / v.max(1e-300).sqrt()))
        * eig.eigenvectors.transpose();
    let r = inv_sqrt * m.transpose();
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r))
}

/// Least squares for `t` in `(R_A - I) t = R_X t_B - t_A`, optionally with
/// `axis . t = height` as a (heavily weighted) constraint.
fn solve_translation(
    motions: &[(Isometry3<f64>, Isometry3<f64>)],
    r: &UnitQuaternion<f64>,
    prior: Option<(&Vector3<f64>, f64)>,
) -> (Vector3<f64>, f64) {
    let (mut ctc, mut ctd) = match prior {
        Some((axis, height)) => {
            let w2 = 1e6;
            (axis * axis.transpose() * w2, axis * (w2 * height))
        }
        None => (Matrix3::zeros(), Vector3::zeros()),
    };
    for (a, b) in motions {
        let c = a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        let d = r * b.translation.vector - a.translation.vector;
        ctc += c.transpose() * c;
        ctd += c.transpose() * d;
    }
    let t = ctc.try_inverse().map_or(Vector3::zeros(), |inv| inv * ctd);
    (t, translation_rms(motions, r, &t))
}

fn translation_rms(
    motions: &[(Isometry3<f64>, Isometry3<f64>)],
    r: &UnitQuaternion<f64>,
    t: &Vector3<f64>,
) -> f64 {
    let sq: f64 = motions
        .iter()
        .map(|(a, b)| {
            (a.rotation * t + a.translation.vector - r * b.translation.vector - t).norm_squared()
        })
        .sum();
    (sq / motions.len().max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mount() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.156, 0.042, 0.798),
            UnitQuaternion::from_euler_angles(-1.56, 0.01, -1.58),
        )
    }

    #[test]
    fn six_dof_motion_recovers_the_mount() {
        let x = mount();
        let target = Isometry3::new(Vector3::new(1.5, 0.2, 0.5), Vector3::new(0.1, 0.2, 0.3));
        let hands: Vec<Isometry3<f64>> = (0..8)
            .map(|i| {
                let f = i as f64;
                Isometry3::new(
                    Vector3::new(0.1 * f, -0.05 * f, 0.02 * f),
                    Vector3::new(0.2 * (f * 0.7).sin(), 0.3 * (f * 1.3).cos(), 0.25 * f),
                )
            })
            .collect();
        let targets: Vec<_> = hands.iter().map(|h| (h * x).inverse() * target).collect();
        let he = hand_eye(&hands, &targets, None).unwrap();
        let est = he.hand_from_camera.unwrap();
        assert!(!he.planar);
        assert!((est.translation.vector - x.translation.vector).norm() < 1e-9);
        assert!(est.rotation.angle_to(&x.rotation) < 1e-9);
    }

    #[test]
    fn planar_motion_reports_the_height_as_unobservable() {
        let x = mount();
        let board = Isometry3::new(Vector3::new(2.0, 0.0, 0.8), Vector3::new(0.0, 0.0, 0.0));
        let hands: Vec<Isometry3<f64>> = (0..6)
            .map(|i| {
                let f = i as f64;
                Isometry3::new(
                    Vector3::new(0.8 + 0.1 * f, 0.05 * (f - 2.0), 0.0),
                    Vector3::new(0.0, 0.0, 0.15 * (f - 2.5)),
                )
            })
            .collect();
        let targets: Vec<_> = hands.iter().map(|h| (h * x).inverse() * board).collect();
        let he = hand_eye(&hands, &targets, None).unwrap();
        assert!(he.planar && he.hand_from_camera.is_none(), "{he:?}");
        assert!(he.unobservable.iter().any(|u| u.contains("height")));
        let he = hand_eye(&hands, &targets, Some(0.798)).unwrap();
        let est = he.hand_from_camera.unwrap();
        assert!(
            (est.translation.vector - x.translation.vector).norm() < 1e-6,
            "{est}"
        );
        assert!(est.rotation.angle_to(&x.rotation) < 1e-6);
    }

    #[test]
    fn bad_input_is_an_error() {
        let p = vec![Isometry3::identity(); 2];
        assert!(matches!(
            hand_eye(&p, &p, None),
            Err(HandEyeError::TooFewPoses { .. })
        ));
        let p = vec![Isometry3::identity(); 4];
        assert_eq!(hand_eye(&p, &p, None), Err(HandEyeError::NoRotation));
    }
}

#[cfg(test)]
mod in_place_turns {
    use super::*;

    #[test]
    fn in_place_turns_leave_the_yaw_unobservable_even_with_a_height_prior() {
        let x = Isometry3::from_parts(
            Translation3::new(0.156, 0.042, 0.798),
            UnitQuaternion::from_euler_angles(-1.56, 0.01, -1.58),
        );
        let board = Isometry3::new(Vector3::new(2.0, 0.0, 0.8), Vector3::new(0.0, 0.0, 0.0));
        let mut groups = Vec::new();
        for k in 0..5 {
            let base = Isometry3::new(
                Vector3::new(1.0 + 0.1 * k as f64, 0.1 * (k as f64 - 2.0), 0.0),
                Vector3::new(0.0, 0.0, 0.05 * k as f64),
            );
            let hands: Vec<Isometry3<f64>> = [-0.35, 0.0, 0.35]
                .iter()
                .map(|yaw| base * Isometry3::new(Vector3::zeros(), Vector3::new(0.0, 0.0, *yaw)))
                .collect();
            // The odometry frame of each waypoint is arbitrary.
            let drift = Isometry3::new(
                Vector3::new(0.3 * k as f64, -0.2, 0.0),
                Vector3::new(0.0, 0.0, 0.4 * k as f64),
            );
            let targets: Vec<_> = hands.iter().map(|h| (h * x).inverse() * board).collect();
            let odom: Vec<_> = hands.iter().map(|h| drift * h).collect();
            groups.push((odom, targets));
        }
        let slices: Vec<(&[Isometry3<f64>], &[Isometry3<f64>])> = groups
            .iter()
            .map(|(a, b)| (a.as_slice(), b.as_slice()))
            .collect();
        let he = hand_eye_groups(&slices, Some(0.798)).unwrap();
        assert!(he.hand_from_camera.is_none(), "{he:?}");
        assert!(he.unobservable[0].contains("yaw"), "{:?}", he.unobservable);
    }
}

//! Stereo rectification, as OpenCV computes it: [`stereo_rectify`] gives
//! the `R1 R2 P1 P2 Q` of `cv2.stereoRectify` (for `brown5` / `brown8`) or
//! of `cv2.fisheye.stereoRectify` (for `kb4`), with OpenCV's defaults
//! (`CALIB_ZERO_DISPARITY`, new image size = image size).
//!
//! The key design decision: follow OpenCV operation for operation, its
//! numerical shortcuts included, rather than compute "the" rectification
//! more exactly. Files written from this (opencv.yaml, camera_info.yaml)
//! must hold what OpenCV would have written, and rectified images must
//! match OpenCV's. So the image corners are undistorted with OpenCV's five
//! unconverged fixed-point iterations (`cvUndistortPoints`' default
//! criteria) and rounded to `f32` where OpenCV stores them in `f32`
//! matrices. Against `cv2.stereoRectify` on the bundled stereo pair the
//! difference is in the last digits of `f64` (about 1e-14 relative; see
//! `tests/tests/formats.rs`, which runs `cv2`).
//!
//! Conventions: `right_from_left` maps points of the left (first) camera
//! into the right camera's frame: OpenCV's `R`, `T`. `R1` (`R2`) rotates
//! left (right) camera points into the common rectified frame; `P1`, `P2`
//! project rectified points to rectified pixels, `P2[0][3] = Tx * f` with
//! `Tx` the baseline in that frame (negative when the right camera is to
//! the right); `Q` maps `(u, v, disparity, 1)` to homogeneous 3-D points.
//!
//! ```
//! use nalgebra::{Isometry3, Vector3};
//! use rigcal_math::{stereo::stereo_rectify, Camera};
//! let cam = Camera::brown5(500.0, 500.0, 320.0, 240.0, [-0.2, 0.05, 0.0, 0.0, 0.0]);
//! let right_from_left = Isometry3::new(Vector3::new(-0.1, 0.0, 0.0), Vector3::new(0.0, 0.01, 0.0));
//! let r = stereo_rectify(&cam, &cam, [640, 480], &right_from_left, -1.0).unwrap();
//! assert!(r.p2[(0, 3)] < 0.0);
//! assert_eq!(r.p1[(1, 1)], r.p2[(1, 1)]);
//! ```

use nalgebra::{Isometry3, Matrix3, Matrix3x4, Matrix4, Rotation3, Vector2, Vector3};

use crate::{Camera, CameraModel, MathError};

/// The rectification of a stereo pair: what `cv2.stereoRectify` returns
/// (without the valid-pixel rectangles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoRectification {
    /// Rotation from the left camera's frame into the rectified frame
    /// (OpenCV's `R1`).
    pub r1: Matrix3<f64>,
    /// Rotation from the right camera's frame into the rectified frame
    /// (OpenCV's `R2`).
    pub r2: Matrix3<f64>,
    /// Projection of the left rectified frame to rectified pixels
    /// (`[[f, 0, cx1, 0], [0, f, cy, 0], [0, 0, 1, 0]]`), OpenCV's `P1`.
    pub p1: Matrix3x4<f64>,
    /// Projection of the left rectified frame into the right rectified
    /// image (`P2[idx][3] = T_rect[idx] * f`, the baseline times the focal
    /// length, along x for a horizontal pair), OpenCV's `P2`.
    pub p2: Matrix3x4<f64>,
    /// Disparity-to-depth matrix (OpenCV's `Q`): `Q * (u, v, d, 1)` is a
    /// homogeneous point in the left rectified frame.
    pub q: Matrix4<f64>,
}

/// The rectification of the pair `left`, `right` (both of `image_size`,
/// `[width, height]` pixels), with `right_from_left` mapping left-camera
/// points into the right camera (OpenCV's `R`, `T`; any length unit, which
/// `P2` and `Q` then carry).
///
/// `alpha` is OpenCV's free scaling: negative (OpenCV's default `-1`) keeps
/// OpenCV's default focal length (the mean of the two cameras' focal
/// lengths across the baseline) and centres; between 0 (only valid pixels
/// visible) and 1 (every source pixel kept) it scales between those, and
/// values above 1 act as 1, as in OpenCV. For `kb4` pairs the
/// `cv2.fisheye.stereoRectify` algorithm runs instead (horizontal pairs
/// only, as there), with `alpha` as its `balance` (clamped to `[0, 1]`, so
/// a negative `alpha` is the fisheye default 0) and `fov_scale = 1`.
///
/// Errors: the cameras differ in model, a parameter is not finite, the
/// image size is zero, or the baseline is zero (no rectification exists)
/// are [`MathError::InvalidCamera`] / [`MathError::DegenerateStereo`].
pub fn stereo_rectify(
    left: &Camera,
    right: &Camera,
    image_size: [u32; 2],
    right_from_left: &Isometry3<f64>,
    alpha: f64,
) -> Result<StereoRectification, MathError> {
    if left.model != right.model {
        return Err(MathError::InvalidCamera(format!(
            "a stereo pair needs one model for both cameras, not {} and {}",
            left.model, right.model
        )));
    }
    for cam in [left, right] {
        if !cam.params().iter().all(|v| v.is_finite()) || cam.fx == 0.0 || cam.fy == 0.0 {
            return Err(MathError::InvalidCamera(
                "camera parameters must be finite with non-zero focal lengths".into(),
            ));
        }
    }
    if image_size[0] == 0 || image_size[1] == 0 {
        return Err(MathError::DegenerateStereo(format!(
            "image size {}x{} is empty",
            image_size[0], image_size[1]
        )));
    }
    let t = right_from_left.translation.vector;
    if !(t.norm() > 0.0) || !t.iter().all(|v| v.is_finite()) {
        return Err(MathError::DegenerateStereo(
            "the baseline is zero (or not finite): the cameras share a centre".into(),
        ));
    }
    let rotation = right_from_left.rotation.to_rotation_matrix();
    if !rotation.matrix().iter().all(|v| v.is_finite()) {
        return Err(MathError::DegenerateStereo(
            "the rotation is not finite".into(),
        ));
    }
    match left.model {
        CameraModel::Brown5 | CameraModel::Brown8 => {
            Ok(pinhole(left, right, image_size, &rotation, &t, alpha))
        }
        CameraModel::KannalaBrandt4 => fisheye(left, right, image_size, &rotation, &t, alpha),
    }
}

/// `R`'s rotation vector halved and negated, as a rotation: turning both
/// cameras by half of `R` each gives them one orientation.
fn half_rotation(rotation: &Rotation3<f64>) -> Matrix3<f64> {
    let om = rotation.scaled_axis();
    *Rotation3::new(om * -0.5).matrix()
}

/// The rotation that takes `t` onto the axis `uu` (a unit axis vector of
/// the same sign), as OpenCV builds it: axis `t x uu`, angle
/// `acos(|t[idx]| / |t|)`.
fn global_rotation(t: &Vector3<f64>, uu: &Vector3<f64>, c: f64) -> Matrix3<f64> {
    let ww = t.cross(uu);
    let nw = ww.norm();
    let ww = if nw > 0.0 {
        ww * ((c.abs() / t.norm()).acos() / nw)
    } else {
        ww
    };
    *Rotation3::new(ww).matrix()
}

fn f32r(v: f64) -> f64 {
    v as f32 as f64
}

/// `cvUndistortPoints` with its default criteria (exactly five fixed-point
/// iterations, not a converged inverse), for the Brown models; then, as
/// OpenCV does with `R` and `P`, rotated by `r` and projected by `p`
/// (3x3), or left normalized when `p` is `None`. With `as_f32` the result
/// is rounded to `f32`, as OpenCV's 32-bit point matrices store it.
fn undistort_legacy(
    cam: &Camera,
    pixel: Vector2<f64>,
    r: Option<&Matrix3<f64>>,
    p: Option<&Matrix3<f64>>,
    as_f32: bool,
) -> Vector2<f64> {
    let k = &cam.distortion;
    let (k1, k2, p1, p2, k3) = (k[0], k[1], k[2], k[3], k[4]);
    let (k4, k5, k6) = match cam.model {
        CameraModel::Brown8 => (k[5], k[6], k[7]),
        _ => (0.0, 0.0, 0.0),
    };
    let x0 = (pixel.x - cam.cx) * (1.0 / cam.fx);
    let y0 = (pixel.y - cam.cy) * (1.0 / cam.fy);
    let (mut x, mut y) = (x0, y0);
    for _ in 0..5 {
        let r2 = x * x + y * y;
        let icdist =
            (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
        if icdist < 0.0 {
            x = x0;
            y = y0;
            break;
        }
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        x = (x0 - dx) * icdist;
        y = (y0 - dy) * icdist;
    }
    let mut rr = r.copied().unwrap_or_else(Matrix3::identity);
    if let Some(p) = p {
        rr = p * rr;
    }
    let v = rr * Vector3::new(x, y, 1.0);
    let w = 1.0 / v.z;
    if as_f32 {
        Vector2::new(f32r(v.x * w), f32r(v.y * w))
    } else {
        Vector2::new(v.x * w, v.y * w)
    }
}

/// OpenCV's `getUndistortRectangles`: the largest rectangle inside, and
/// the smallest around, the rectified image of a 9x9 grid of pixel centres
/// spanning the source image (`(0, 0)` to `(w - 1, h - 1)`), as
/// `(x, y, width, height)`.
fn rectangles(cam: &Camera, size: [u32; 2], r: &Matrix3<f64>, p: &Matrix3<f64>) -> [[f64; 4]; 2] {
    const N: u32 = 9;
    let (mut ix0, mut ix1, mut iy0, mut iy1) = (f64::MIN, f64::MAX, f64::MIN, f64::MAX);
    let (mut ox0, mut ox1, mut oy0, mut oy1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for y in 0..N {
        for x in 0..N {
            let px = x as f64 * (size[0] as f64 - 1.0) / (N - 1) as f64;
            let py = y as f64 * (size[1] as f64 - 1.0) / (N - 1) as f64;
            let q = undistort_legacy(cam, Vector2::new(px, py), Some(r), Some(p), false);
            ox0 = ox0.min(q.x);
            ox1 = ox1.max(q.x);
            oy0 = oy0.min(q.y);
            oy1 = oy1.max(q.y);
            if x == 0 {
                ix0 = ix0.max(q.x);
            }
            if x == N - 1 {
                ix1 = ix1.min(q.x);
            }
            if y == 0 {
                iy0 = iy0.max(q.y);
            }
            if y == N - 1 {
                iy1 = iy1.min(q.y);
            }
        }
    }
    [
        [ix0, iy0, ix1 - ix0, iy1 - iy0],
        [ox0, oy0, ox1 - ox0, oy1 - oy0],
    ]
}

/// `cvStereoRectify` for the Brown models.
fn pinhole(
    left: &Camera,
    right: &Camera,
    size: [u32; 2],
    rotation: &Rotation3<f64>,
    tvec: &Vector3<f64>,
    alpha: f64,
) -> StereoRectification {
    let (nx, ny) = (size[0] as f64, size[1] as f64);
    let r_r = half_rotation(rotation);
    let t = r_r * tvec;
    // Horizontal pair (idx 0) unless the baseline is mostly vertical.
    let idx = if t.x.abs() > t.y.abs() { 0 } else { 1 };
    let c = t[idx];
    let mut uu = Vector3::zeros();
    uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
    let w_r = global_rotation(&t, &uu, c);
    let r1 = w_r * r_r.transpose();
    let r2 = w_r * r_r;
    let t = r2 * tvec;

    // The new image size is the image size (OpenCV's default), so the ratio
    // is 1/2 and the focal length the mean of the two across the baseline.
    let k_of = |cam: &Camera| if idx == 0 { cam.fy } else { cam.fx };
    let mut fc_new = (k_of(left) + k_of(right)) * 0.5;
    let mut cc_new = [Vector2::zeros(); 2];
    for (k, (cam, r)) in [(left, &r1), (right, &r2)].into_iter().enumerate() {
        let mut sum = Vector2::zeros();
        for i in 0..4 {
            let j = if i < 2 { 0.0 } else { 1.0 };
            let px = Vector2::new(f32r((i % 2) as f64 * (nx - 1.0)), f32r(j * (ny - 1.0)));
            let n = undistort_legacy(cam, px, None, None, true);
            // cvProjectPoints2 of (x, y, 1) rotated by R_k, focal fc_new,
            // centre 0, stored as f32.
            let p = r * Vector3::new(n.x, n.y, 1.0);
            let z = 1.0 / p.z;
            sum += Vector2::new(f32r(fc_new * p.x * z), f32r(fc_new * p.y * z));
        }
        let avg = sum / 4.0;
        cc_new[k] = Vector2::new((nx - 1.0) / 2.0 - avg.x, (ny - 1.0) / 2.0 - avg.y);
    }
    // CALIB_ZERO_DISPARITY: one principal point for both.
    let mean = (cc_new[0] + cc_new[1]) * 0.5;
    cc_new = [mean, mean];

    let projection =
        |cc: Vector2<f64>, f: f64| Matrix3::new(f, 0.0, cc.x, 0.0, f, cc.y, 0.0, 0.0, 1.0);
    let mut s = 1.0;
    if alpha >= 0.0 {
        let alpha = alpha.min(1.0);
        let [in1, out1] = rectangles(left, size, &r1, &projection(cc_new[0], fc_new));
        let [in2, out2] = rectangles(right, size, &r2, &projection(cc_new[1], fc_new));
        // New size = image size, so cx1 = cx1_0 etc.; the far edges are
        // the last pixel centres, `w - 1` and `h - 1`.
        let ratio = |cc: Vector2<f64>, rect: [f64; 4], pick: fn(f64, f64) -> f64| {
            let (x, y, w, h) = (rect[0], rect[1], rect[2], rect[3]);
            let a = cc.x / (cc.x - x);
            let b = cc.y / (cc.y - y);
            let c = (nx - 1.0 - cc.x) / (x + w - cc.x);
            let d = (ny - 1.0 - cc.y) / (y + h - cc.y);
            pick(pick(pick(a, b), c), d)
        };
        let s0 = ratio(cc_new[0], in1, f64::max).max(ratio(cc_new[1], in2, f64::max));
        let s1 = ratio(cc_new[0], out1, f64::min).min(ratio(cc_new[1], out2, f64::min));
        s = s0 * (1.0 - alpha) + s1 * alpha;
    }
    let tx_f = t[idx] * fc_new;
    fc_new *= s;
    let mut p1 = Matrix3x4::zeros();
    p1.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&projection(cc_new[0], fc_new));
    let mut p2 = Matrix3x4::zeros();
    p2.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&projection(cc_new[1], fc_new));
    p2[(idx, 3)] = s * tx_f;
    let disparity_offset = if idx == 0 {
        cc_new[0].x - cc_new[1].x
    } else {
        cc_new[0].y - cc_new[1].y
    };
    let q = Matrix4::new(
        1.0,
        0.0,
        0.0,
        -cc_new[0].x,
        0.0,
        1.0,
        0.0,
        -cc_new[0].y,
        0.0,
        0.0,
        0.0,
        fc_new,
        0.0,
        0.0,
        -1.0 / t[idx],
        disparity_offset / t[idx],
    );
    StereoRectification { r1, r2, p1, p2, q }
}

/// `cv::fisheye::undistortPoints` with its default criteria (Newton, at
/// most 10 steps, until the step is under 1e-8), rotated by `r`:
/// normalized rectified coordinates, or `None` where OpenCV gives its
/// `-1e6` marker (unconverged or flipped).
fn fisheye_undistort(cam: &Camera, pixel: Vector2<f64>, r: &Matrix3<f64>) -> Option<Vector2<f64>> {
    let k = &cam.distortion;
    let pw = Vector2::new((pixel.x - cam.cx) / cam.fx, (pixel.y - cam.cy) / cam.fy);
    let theta_d = pw
        .norm()
        .clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
    let mut theta = theta_d;
    let mut scale = 0.0;
    let mut converged = false;
    if theta_d.abs() > 1e-8 {
        for _ in 0..10 {
            let t2 = theta * theta;
            let (t4, t6, t8) = (t2 * t2, t2 * t2 * t2, t2 * t2 * t2 * t2);
            let fix = (theta * (1.0 + k[0] * t2 + k[1] * t4 + k[2] * t6 + k[3] * t8) - theta_d)
                / (1.0 + 3.0 * k[0] * t2 + 5.0 * k[1] * t4 + 7.0 * k[2] * t6 + 9.0 * k[3] * t8);
            theta -= fix;
            if fix.abs() < 1e-8 {
                converged = true;
                break;
            }
        }
        scale = theta.tan() / theta_d;
    } else {
        converged = true;
    }
    let flipped = (theta_d < 0.0 && theta > 0.0) || (theta_d > 0.0 && theta < 0.0);
    if !converged || flipped {
        return None;
    }
    let pu = pw * scale;
    let pr = r * Vector3::new(pu.x, pu.y, 1.0);
    Some(Vector2::new(pr.x / pr.z, pr.y / pr.z))
}

/// `cv::fisheye::estimateNewCameraMatrixForUndistortRectify` with the new
/// size equal to the image size and `fov_scale = 1`: `(f, cx, cy)` (the
/// focal length along y, as `fisheye::stereoRectify` uses it).
fn fisheye_new_camera(
    cam: &Camera,
    size: [u32; 2],
    r: &Matrix3<f64>,
    balance: f64,
) -> Result<(f64, f64, f64), MathError> {
    let (w, h) = (size[0], size[1]);
    let balance = balance.clamp(0.0, 1.0);
    // Integer halves, as OpenCV's `w/2`.
    let edges = [
        Vector2::new((w / 2) as f64, 0.0),
        Vector2::new(w as f64, (h / 2) as f64),
        Vector2::new((w / 2) as f64, h as f64),
        Vector2::new(0.0, (h / 2) as f64),
    ];
    let mut pts = [Vector2::zeros(); 4];
    for (p, e) in pts.iter_mut().zip(edges) {
        *p = fisheye_undistort(cam, e, r).unwrap_or(Vector2::new(-1e6, -1e6));
    }
    let mut cn = pts.iter().sum::<Vector2<f64>>() / 4.0;
    let aspect = cam.fx / cam.fy;
    cn.y *= aspect;
    for p in &mut pts {
        p.y *= aspect;
    }
    let (mut minx, mut miny, mut maxx, mut maxy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in &pts {
        miny = miny.min(p.y);
        maxy = maxy.max(p.y);
        minx = minx.min(p.x);
        maxx = maxx.max(p.x);
    }
    let (wf, hf) = (w as f64, h as f64);
    let f1 = wf * 0.5 / (cn.x - minx);
    let f2 = wf * 0.5 / (maxx - cn.x);
    let f3 = hf * 0.5 * aspect / (cn.y - miny);
    let f4 = hf * 0.5 * aspect / (maxy - cn.y);
    let fmin = f1.min(f2.min(f3.min(f4)));
    let fmax = f1.max(f2.max(f3.max(f4)));
    let f = balance * fmin + (1.0 - balance) * fmax;
    let cx = -cn.x * f + wf * 0.5;
    let cy = (-cn.y * f + hf * aspect * 0.5) / aspect;
    let fy = f / aspect;
    if ![fy, cx, cy].iter().all(|v| v.is_finite()) {
        return Err(MathError::DegenerateStereo(
            "the fisheye rectification has no finite camera matrix (image edges beyond 180 degrees?)"
                .into(),
        ));
    }
    Ok((fy, cx, cy))
}

/// `cv::fisheye::stereoRectify` (horizontal pairs), `CALIB_ZERO_DISPARITY`.
fn fisheye(
    left: &Camera,
    right: &Camera,
    size: [u32; 2],
    rotation: &Rotation3<f64>,
    tvec: &Vector3<f64>,
    balance: f64,
) -> Result<StereoRectification, MathError> {
    let r_r = half_rotation(rotation);
    let t = r_r * tvec;
    let uu = Vector3::new(if t.x > 0.0 { 1.0 } else { -1.0 }, 0.0, 0.0);
    let w_r = global_rotation(&t, &uu, t.x);
    let r1 = w_r * r_r.transpose();
    let r2 = w_r * r_r;
    let tnew = r2 * tvec;
    let (f1, cx1, cy1) = fisheye_new_camera(left, size, &r1, balance)?;
    let (f2, cx2, cy2) = fisheye_new_camera(right, size, &r2, balance)?;
    let fc_new = f1.min(f2);
    let cc = Vector2::new((cx1 + cx2) * 0.5, (cy1 + cy2) * 0.5);
    let p1 = Matrix3x4::new(
        fc_new, 0.0, cc.x, 0.0, 0.0, fc_new, cc.y, 0.0, 0.0, 0.0, 1.0, 0.0,
    );
    let p2 = Matrix3x4::new(
        fc_new,
        0.0,
        cc.x,
        tnew.x * fc_new,
        0.0,
        fc_new,
        cc.y,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
    );
    let q = Matrix4::new(
        1.0,
        0.0,
        0.0,
        -cc.x,
        0.0,
        1.0,
        0.0,
        -cc.y,
        0.0,
        0.0,
        0.0,
        fc_new,
        0.0,
        0.0,
        -1.0 / tnew.x,
        0.0,
    );
    Ok(StereoRectification { r1, r2, p1, p2, q })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pair() -> (Camera, Camera, Isometry3<f64>) {
        let l = Camera::brown5(
            532.8,
            532.9,
            342.5,
            233.9,
            [-0.28, 0.1, 0.001, -0.0003, 0.0],
        );
        let r = Camera::brown5(
            537.4,
            536.9,
            326.4,
            250.2,
            [-0.29, 0.11, 0.0005, 0.0002, -0.02],
        );
        let t = Isometry3::new(
            Vector3::new(-0.1, 0.001, 0.0005),
            Vector3::new(0.004, 0.0091, -0.0019),
        );
        (l, r, t)
    }

    /// Rectified, a left point and its right image share a row, and Q
    /// triangulates it back to its depth.
    #[test]
    fn rectified_rows_agree_and_q_gives_depth() {
        let (l, r, t) = pair();
        for alpha in [-1.0, 0.0, 0.5, 1.0] {
            let rect = stereo_rectify(&l, &r, [640, 480], &t, alpha).unwrap();
            let p_left = Vector3::new(0.3, -0.2, 2.0);
            let p_right = t * nalgebra::Point3::from(p_left);
            let a = rect.p1 * (rect.r1 * p_left).push(1.0);
            let b = rect.p1 * (rect.r2 * p_right.coords).push(1.0);
            let (ua, va) = (a.x / a.z, a.y / a.z);
            let (ub, vb) = (b.x / b.z, b.y / b.z);
            assert!((va - vb).abs() < 1e-9, "alpha {alpha}: rows {va} vs {vb}");
            let x = rect.q * nalgebra::Vector4::new(ua, va, ua - ub, 1.0);
            let depth = x.z / x.w;
            let expected = (rect.r1 * p_left).z;
            assert!(
                (depth - expected).abs() < 1e-9,
                "alpha {alpha}: {depth} vs {expected}"
            );
        }
    }

    #[test]
    fn degenerate_pairs_are_errors() {
        let (l, r, _) = pair();
        let same_centre = Isometry3::identity();
        assert!(matches!(
            stereo_rectify(&l, &r, [640, 480], &same_centre, -1.0),
            Err(MathError::DegenerateStereo(_))
        ));
        let kb = Camera::kb4(500.0, 500.0, 320.0, 240.0, [0.0; 4]);
        let (_, _, t) = pair();
        assert!(stereo_rectify(&l, &kb, [640, 480], &t, -1.0).is_err());
        assert!(stereo_rectify(&l, &r, [0, 480], &t, -1.0).is_err());
    }

    #[test]
    fn fisheye_pairs_rectify_to_common_rows() {
        let l = Camera::kb4(400.0, 401.0, 320.0, 240.0, [0.02, -0.01, 0.003, 0.0]);
        let r = Camera::kb4(402.0, 400.0, 318.0, 243.0, [0.01, -0.005, 0.001, 0.0]);
        let (_, _, t) = pair();
        let rect = stereo_rectify(&l, &r, [640, 480], &t, -1.0).unwrap();
        let p_left = Vector3::new(0.3, -0.2, 2.0);
        let p_right = t * nalgebra::Point3::from(p_left);
        let a = rect.r1 * p_left;
        let b = rect.r2 * p_right.coords;
        assert!((a.y / a.z - b.y / b.z).abs() < 1e-12);
        assert!(rect.p2[(0, 3)] < 0.0);
    }
}

//! A Kalibr camchain YAML (`camchain.yaml`, what `kalibr_calibrate_cameras`
//! writes and its other tools read):
//!
//! ```yaml
//! cam0:
//!   camera_model: pinhole
//!   intrinsics: [fu, fv, pu, pv]
//!   distortion_model: radtan          # equidistant for kb4
//!   distortion_coeffs: [k1, k2, r1, r2]
//!   resolution: [640, 480]
//!   rostopic: /rigcal/left/image
//! cam1:
//!   T_cn_cnm1:                        # cam0's points into cam1's frame
//!   - [r00, r01, r02, t0]
//!   ...
//! ```
//!
//! Kalibr's `radtan` has `k1 k2 p1 p2` only: a brown5 `k3` that is not zero
//! is left out, and brown8 (which Kalibr has no model for) is written as
//! radtan with its first four coefficients; both say so in a YAML comment
//! and in the warnings returned (the writers print them). kb4 is Kalibr's
//! `equidistant`, the same model and coefficients. The camchain orders the
//! cameras by the stereo pairs: the first pair's left camera, then each
//! camera as it is reached through a pair; cameras no pair reaches are not
//! in the chain (a comment lists them).

use std::collections::BTreeSet;
use std::fmt::Write;
use std::path::Path;

use nalgebra::Matrix4;
use rigcal_math::{Camera, CameraModel};
use yaml_rust2::Yaml;

use crate::yaml::{float_list, Doc};
use crate::{camera_result, CameraResult, ExportError, ResultSet, StereoPair};

/// Whether a parsed document looks like a camchain (`cam0` with
/// `intrinsics`).
pub fn is_kalibr(doc: &Yaml) -> bool {
    !matches!(doc["cam0"]["intrinsics"], Yaml::BadValue)
}

fn m4(m: &[[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| m[r][c])
}

/// The inverse of a rigid transform, `[R^T | -R^T t]` (exact where a
/// general inverse would round).
fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let rt = m.fixed_view::<3, 3>(0, 0).transpose();
    let t = -(rt * m.fixed_view::<3, 1>(0, 3));
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    out
}

/// `cameras` as a camchain with `pairs` giving the transforms; the text and
/// what it could not hold. With one camera (or no pairs) only the first
/// camera is written.
pub fn render_kalibr(cameras: &[CameraResult], pairs: &[StereoPair]) -> (String, Vec<String>) {
    let mut out = String::from("# Kalibr camchain, written by rigcal\n");
    let mut warnings = Vec::new();
    let chain = chain(cameras, pairs);
    let left_out: Vec<&str> = cameras
        .iter()
        .filter(|c| !chain.iter().any(|(id, _)| *id == c.id))
        .map(|c| c.id.as_str())
        .collect();
    if !left_out.is_empty() && chain.len() > 1 {
        let _ = writeln!(
            out,
            "# not in the chain (no stereo result links them): {}",
            left_out.join(", ")
        );
    }
    for (n, (id, cn_from_c0)) in chain.iter().enumerate() {
        let Some(cam) = cameras.iter().find(|c| &c.id == id) else {
            continue;
        };
        let c = &cam.camera;
        let (model, coeffs, note) = distortion(c);
        let _ = writeln!(out, "cam{n}:");
        if let Some(note) = note {
            let _ = writeln!(out, "  # {note}");
            warnings.push(format!("camera {id}: {note}"));
        }
        if n > 0 {
            let prev = &chain[n - 1].1;
            let t = cn_from_c0 * rigid_inverse(prev);
            let _ = writeln!(out, "  T_cn_cnm1:");
            for r in 0..4 {
                let row: Vec<f64> = (0..4).map(|k| t[(r, k)]).collect();
                let _ = writeln!(out, "  - {}", float_list(&row));
            }
        }
        let _ = writeln!(out, "  camera_model: pinhole");
        let _ = writeln!(
            out,
            "  intrinsics: {}",
            float_list(&[c.fx, c.fy, c.cx, c.cy])
        );
        let _ = writeln!(out, "  distortion_model: {model}");
        let _ = writeln!(out, "  distortion_coeffs: {}", float_list(&coeffs));
        let _ = writeln!(
            out,
            "  resolution: [{}, {}]",
            cam.image_size[0], cam.image_size[1]
        );
        let _ = writeln!(out, "  rostopic: /rigcal/{id}/image");
    }
    (out, warnings)
}

/// Kalibr's model and coefficients for `c`, with what was lost.
fn distortion(c: &Camera) -> (&'static str, Vec<f64>, Option<String>) {
    let d = c.distortion_coefficients();
    match c.model {
        CameraModel::KannalaBrandt4 => ("equidistant", d.to_vec(), None),
        CameraModel::Brown5 => {
            let note = (d[4] != 0.0).then(|| {
                format!(
                    "k3 = {} left out: Kalibr's radtan has k1 k2 p1 p2 only (calibrate with --fix-k3 for an exact camchain)",
                    d[4]
                )
            });
            ("radtan", d[..4].to_vec(), note)
        }
        CameraModel::Brown8 => (
            "radtan",
            d[..4].to_vec(),
            Some(format!(
                "brown8 (rational) has no Kalibr model: written as radtan with k1 k2 p1 p2, k3 k4 k5 k6 = {:?} left out; the projection differs away from the centre",
                &d[4..]
            )),
        ),
    }
}

/// The cameras in chain order with each one's `cam_from_cam0` (4x4):
/// breadth-first from the first pair's left camera through the pairs.
fn chain<'a>(cameras: &'a [CameraResult], pairs: &[StereoPair]) -> Vec<(&'a str, Matrix4<f64>)> {
    let known = |id: &str| cameras.iter().any(|c| c.id == id);
    let pairs: Vec<&StereoPair> = pairs
        .iter()
        .filter(|p| known(&p.left) && known(&p.right))
        .collect();
    let Some(first) = pairs
        .first()
        .map(|p| p.left.as_str())
        .or_else(|| cameras.first().map(|c| c.id.as_str()))
    else {
        return Vec::new();
    };
    let id_of = |s: &str| -> &'a str {
        cameras
            .iter()
            .find(|c| c.id == s)
            .map(|c| c.id.as_str())
            .expect("known")
    };
    let mut out = vec![(id_of(first), Matrix4::identity())];
    let mut seen: BTreeSet<String> = BTreeSet::from([first.to_string()]);
    let mut i = 0;
    while i < out.len() {
        let (id, from0) = (out[i].0, out[i].1);
        for p in &pairs {
            // The entry maps right into left: left_from_right.
            let l_from_r = m4(&p.left_from_right);
            let next = if p.left == id && !seen.contains(&p.right) {
                Some((p.right.as_str(), rigid_inverse(&l_from_r)))
            } else if p.right == id && !seen.contains(&p.left) {
                Some((p.left.as_str(), l_from_r))
            } else {
                None
            };
            if let Some((n, n_from_id)) = next {
                seen.insert(n.to_string());
                out.push((id_of(n), n_from_id * from0));
            }
        }
        i += 1;
    }
    out
}

/// Reads a camchain: its cameras (ids from `rostopic`
/// `/rigcal/<id>/image`, else `cam0`, `cam1`, ...) and each `T_cn_cnm1`
/// as the stereo pair `cam n-1 -> cam n`.
pub fn read(path: &Path, map: &Yaml) -> Result<ResultSet, ExportError> {
    let doc = Doc { path };
    let mut set = ResultSet::default();
    for n in 0.. {
        let key = format!("cam{n}");
        let cam = &map[key.as_str()];
        if matches!(cam, Yaml::BadValue) {
            break;
        }
        if doc.string(cam, "camera_model")? != "pinhole" {
            return Err(ExportError::format(
                path,
                format!("`{key}.camera_model` is not pinhole, the only projection rigcal has"),
            ));
        }
        let intr = doc.numbers(cam, "intrinsics")?;
        if intr.len() != 4 {
            return Err(ExportError::format(
                path,
                format!("`{key}.intrinsics` needs 4 values"),
            ));
        }
        let coeffs = doc.numbers(cam, "distortion_coeffs")?;
        let (model, dist) = match doc.string(cam, "distortion_model")? {
            "radtan" if coeffs.len() == 4 => {
                let mut d = coeffs.clone();
                d.push(0.0);
                (CameraModel::Brown5, d)
            }
            "equidistant" if coeffs.len() == 4 => (CameraModel::KannalaBrandt4, coeffs.clone()),
            other => {
                return Err(ExportError::format(
                    path,
                    format!("`{key}`: distortion model `{other}` with {} coefficients is not one rigcal reads (radtan or equidistant, 4 each)", coeffs.len()),
                ))
            }
        };
        let res = doc.numbers(cam, "resolution")?;
        let size_ok = res.len() == 2
            && res
                .iter()
                .all(|v| v.fract() == 0.0 && *v >= 1.0 && *v <= u32::MAX as f64);
        if !size_ok {
            return Err(ExportError::format(
                path,
                format!("`{key}.resolution` is not [width, height]"),
            ));
        }
        let id = cam["rostopic"]
            .as_str()
            .and_then(|t| t.strip_prefix("/rigcal/")?.strip_suffix("/image"))
            .map_or_else(|| key.clone(), str::to_string);
        let k = [
            [intr[0], 0.0, intr[2]],
            [0.0, intr[1], intr[3]],
            [0.0, 0.0, 1.0],
        ];
        let c = camera_result(
            path,
            id,
            model,
            &k,
            &dist,
            [res[0] as u32, res[1] as u32],
            None,
        )?;
        if n > 0 {
            let t = doc
                .get(cam, "T_cn_cnm1")
                .map_err(|_| ExportError::format(path, format!("`{key}.T_cn_cnm1` is missing")))?;
            let rows = t.as_vec().filter(|r| r.len() == 4).ok_or_else(|| {
                ExportError::format(path, format!("`{key}.T_cn_cnm1` is not 4 rows"))
            })?;
            let mut m = Matrix4::zeros();
            for (r, row) in rows.iter().enumerate() {
                let v = doc.number_list(row, &format!("{key}.T_cn_cnm1[{r}]"))?;
                if v.len() != 4 {
                    return Err(ExportError::format(
                        path,
                        format!("`{key}.T_cn_cnm1[{r}]` needs 4 values"),
                    ));
                }
                for (k, x) in v.iter().enumerate() {
                    m[(r, k)] = *x;
                }
            }
            // T_cn_cnm1 = right_from_left for the pair (cam n-1, cam n).
            let left: &CameraResult = &set.cameras[n - 1];
            let r = m.fixed_view::<3, 3>(0, 0).into_owned();
            let tv = nalgebra::Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
            set.pairs.push(StereoPair::from_opencv(
                left.id.clone(),
                c.id.clone(),
                &r,
                &tv,
            ));
        }
        set.cameras.push(c);
    }
    if set.cameras.is_empty() {
        return Err(ExportError::format(path, "no `cam0`"));
    }
    Ok(set)
}

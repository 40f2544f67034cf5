//! The source paper's camera-to-base method (eq. 17-21).
//!
//! Contract: [`paper`] returns the translation of `base_from_camera` as the
//! z-score filtered mean over the usable views of `c_base - R_nominal
//! c_camera`, `c_camera` the centroid of the six corners of
//! [`paper_corner_indices`] in the camera (from depth where every one has
//! it, else from a PnP pose) and `c_base` the same corners in the base frame
//! from the rig geometry and localization. The rotation is the configured
//! nominal one, not estimated; the standard deviations are standard errors
//! of the kept views' mean and have no rotation part. No usable view is
//! [`ExtrinsicError::TooFewViews`]. [`paper_with_bias_bound`] returns the
//! same estimate with standard deviations that also cover the fixed
//! rotation's bias (bounded with an estimated rotation).
//!
//! It is kept as the paper wrote it, bias included (a misaligned mount puts
//! about 17 mm per degree per metre of range into the translation), so that
//! rigcal's estimators can be compared against it.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::{
    board_pose, usable, AxisStdDev, Extrinsic, ExtrinsicError, ExtrinsicView, Method, Rig,
};
use crate::aggregate::zscore_filtered_mean;
use crate::{Board, Camera};

/// The six corners the paper averages (indices 7, 14, 17, 24, 27, 34 of a
/// 9x6 board); for other boards, every corner.
pub fn paper_corner_indices(board: &Board) -> Vec<usize> {
    if board.cols() == 9 && board.rows() == 6 {
        vec![7, 14, 17, 24, 27, 34]
    } else {
        (0..board.corner_count()).collect()
    }
}

/// The paper's method (eq. 17-21): translation by vector addition with a
/// fixed nominal rotation, z-score filtered mean over the views. Its
/// standard deviations are the spread of the views only: see
/// [`paper_with_bias_bound`] for ones that cover the fixed rotation's bias.
pub fn paper(
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    nominal_base_from_camera: &UnitQuaternion<f64>,
    zscore: f64,
) -> Result<Extrinsic, ExtrinsicError> {
    paper_impl(
        camera,
        board,
        rig,
        views,
        nominal_base_from_camera,
        zscore,
        None,
    )
}

/// The paper's method as [`paper`] computes it (the same translation, the
/// rotation still the nominal one), with standard deviations that cover
/// the bias of its fixed rotation. `estimated_base_from_camera` is an
/// estimate of the true mount rotation (the `se3` entry's): the bias bound
/// is the angle between it and the nominal rotation times the mean
/// camera-to-corners range of the views (a rotation error `a` moves
/// `R c_camera` by at most `a |c_camera|`). Each axis' standard deviation
/// is the root-sum-square of the views' spread and that bound; a note gives
/// both.
pub fn paper_with_bias_bound(
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    nominal_base_from_camera: &UnitQuaternion<f64>,
    zscore: f64,
    estimated_base_from_camera: &UnitQuaternion<f64>,
) -> Result<Extrinsic, ExtrinsicError> {
    paper_impl(
        camera,
        board,
        rig,
        views,
        nominal_base_from_camera,
        zscore,
        Some(estimated_base_from_camera),
    )
}

fn paper_impl(
    camera: &Camera,
    board: &Board,
    rig: &Rig,
    views: &[ExtrinsicView],
    nominal_base_from_camera: &UnitQuaternion<f64>,
    zscore: f64,
    estimated: Option<&UnitQuaternion<f64>>,
) -> Result<Extrinsic, ExtrinsicError> {
    let mut notes = vec![match estimated {
        None => "rotation fixed to the nominal mount (eq. 19), not estimated; a misaligned mount biases the translation by about 17 mm per degree per metre of range, which the standard deviations do not contain".to_string(),
        Some(_) => "rotation fixed to the nominal mount (eq. 19), not estimated; a misaligned mount biases the translation by about 17 mm per degree per metre of range".to_string(),
    }];
    let mut ranges = Vec::new();
    let idx = paper_corner_indices(board);
    let obj = board.object_points();
    let mut translations = Vec::new();
    let mut used_depth = 0;
    for view in usable(views, board, rig, &mut notes) {
        let depth_points: Option<Vec<(usize, Vector3<f64>)>> =
            view.corner_depth_m.as_ref().and_then(|d| {
                let pts: Vec<(usize, Vector3<f64>)> = idx
                    .iter()
                    .filter_map(|&i| {
                        let px = view.corners[i]?;
                        let z = (*d.get(i)?)?;
                        if !(z.is_finite() && z > 0.0) {
                            return None;
                        }
                        let ray = camera.unproject(&px).ok()?;
                        (ray.z > 0.0).then(|| ray * (z / ray.z))
                    })
                    .zip(idx.iter())
                    .map(|(p, &i)| (i, p))
                    .collect();
                (pts.len() == idx.len()).then_some(pts)
            });
        let cam_points: Vec<(usize, Vector3<f64>)> = match depth_points {
            Some(p) => {
                used_depth += 1;
                p
            }
            None => match board_pose(camera, board, view) {
                Some(pose) => idx.iter().map(|&i| (i, (pose * obj[i]).coords)).collect(),
                None => {
                    notes.push(format!(
                        "view '{}' not used: no depth for the six corners and no PnP pose",
                        view.name
                    ));
                    continue;
                }
            },
        };
        let base_from_board =
            view.map_from_base.isometry().inverse() * rig.map_from_board(view.lift_height_m);
        let n = cam_points.len() as f64;
        let c_cam = cam_points.iter().fold(Vector3::zeros(), |a, (_, p)| a + p) / n;
        let c_base = cam_points.iter().fold(Vector3::zeros(), |a, (i, _)| {
            a + (base_from_board * obj[*i]).coords
        }) / n;
        translations.push(c_base - nominal_base_from_camera * c_cam);
        ranges.push(c_cam.norm());
    }
    if translations.len() < 1 {
        return Err(ExtrinsicError::TooFewViews {
            method: "the paper's method",
            need: 1,
            got: 0,
        });
    }
    if used_depth < translations.len() {
        notes.push(format!(
            "{} of {} views had no depth at the six corners; their board points came from PnP",
            translations.len() - used_depth,
            translations.len()
        ));
    }
    let mut t = Vector3::zeros();
    let mut sd = [0.0; 3];
    for k in 0..3 {
        let vals: Vec<f64> = translations.iter().map(|v| v[k]).collect();
        let f = zscore_filtered_mean(&vals, zscore).expect("finite translations");
        t[k] = f.mean;
        let kept: Vec<f64> = f.kept.iter().map(|&i| vals[i]).collect();
        let m = kept.len() as f64;
        let var = kept.iter().map(|v| (v - f.mean).powi(2)).sum::<f64>() / (m - 1.0).max(1.0);
        sd[k] = (var / m).sqrt();
    }
    notes.push(format!(
        "z-score filter |z| > {zscore} per axis over {} views; the views' spread (standard errors of the kept views' mean) is {:.2}/{:.2}/{:.2} mm in x/y/z",
        translations.len(),
        sd[0] * 1e3,
        sd[1] * 1e3,
        sd[2] * 1e3
    ));
    if let Some(r) = estimated {
        let angle = r.angle_to(nominal_base_from_camera);
        let range = ranges.iter().sum::<f64>() / ranges.len() as f64;
        let bound = angle * range;
        for v in &mut sd {
            *v = (*v * *v + bound * bound).sqrt();
        }
        notes.push(format!(
            "bias bound {:.1} mm: the estimated (se3) rotation is {:.3} deg from the nominal one, times the mean range {:.3} m to the corners; each standard deviation is the root-sum-square of the spread and this bound",
            bound * 1e3,
            angle.to_degrees(),
            range
        ));
    }
    Ok(Extrinsic {
        parent: "base".into(),
        child: "camera".into(),
        method: Method::Paper,
        parent_from_child: Isometry3::from_parts(Translation3::from(t), *nominal_base_from_camera),
        covariance: None,
        std_dev: AxisStdDev {
            x_mm: Some(sd[0] * 1e3),
            y_mm: Some(sd[1] * 1e3),
            z_mm: Some(sd[2] * 1e3),
            roll_deg: None,
            pitch_deg: None,
            yaw_deg: None,
        },
        notes,
    })
}

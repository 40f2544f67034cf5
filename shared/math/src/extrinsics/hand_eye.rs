//! Hand-eye calibration (method c) of the camera-to-base mount from a
//! session's wheel odometry.
//!
//! Contract: [`hand_eye_from_odometry`] pairs each view's wheel-odometry base
//! pose with its PnP board pose, forms relative motions only within each
//! waypoint (odometry drifts between waypoints), and solves Park's AX = XB
//! ([`crate::handeye`]). A ground robot's planar motion leaves the camera
//! height unobservable: without a height prior that is
//! [`ExtrinsicError::Unobservable`] naming the directions; a robot that
//! never turns at a waypoint leaves the rotation unobservable too. The
//! result has no covariance.

use nalgebra::Isometry3;

use super::{board_pose, AxisStdDev, Extrinsic, ExtrinsicError, ExtrinsicView, Method};
use crate::{Board, Camera};

/// Hand-eye (method c) from a session: wheel-odometry base poses and PnP
/// board poses, with motions only within each waypoint (odometry drifts
/// between waypoints). A ground robot's planar motion leaves the camera
/// height unobservable: without `height_prior` this returns
/// [`ExtrinsicError::Unobservable`] naming the directions; with it (e.g. the
/// height the rig geometry gives), the mount.
pub fn hand_eye_from_odometry(
    camera: &Camera,
    board: &Board,
    views: &[ExtrinsicView],
    height_prior: Option<f64>,
) -> Result<Extrinsic, ExtrinsicError> {
    let mut groups: std::collections::BTreeMap<usize, (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>)> =
        Default::default();
    let mut used = 0;
    for v in views {
        let (Some(odom), Some(pose)) = (v.odom_from_base, board_pose(camera, board, v)) else {
            continue;
        };
        if !odom.is_finite() {
            continue;
        }
        let g = groups.entry(v.waypoint).or_default();
        g.0.push(odom.isometry());
        g.1.push(pose);
        used += 1;
    }
    let slices: Vec<(&[Isometry3<f64>], &[Isometry3<f64>])> = groups
        .values()
        .map(|(a, b)| (a.as_slice(), b.as_slice()))
        .collect();
    let he = crate::handeye::hand_eye_groups(&slices, height_prior).map_err(|e| match e {
        crate::handeye::HandEyeError::TooFewPoses { need, got } => ExtrinsicError::TooFewViews {
            method: "hand_eye",
            need,
            got,
        },
        crate::handeye::HandEyeError::NoRotation => ExtrinsicError::Unobservable(
            "the robot never turns at a waypoint, so no rotation is seen in relative odometry: the mount rotation is unobservable from motion".into(),
        ),
        other => ExtrinsicError::SolveFailed(other.to_string()),
    })?;
    match he.hand_from_camera {
        Some(x) => {
            let mut notes = vec![format!(
                "Park's AX = XB over {} relative motions within waypoints ({used} views)",
                he.pairs
            )];
            if he.planar {
                notes.push(format!(
                    "planar motion: the camera height is not observable from motion; fixed to {:.4} m",
                    height_prior.unwrap_or(f64::NAN)
                ));
            }
            notes.extend(he.unobservable.iter().map(|u| format!("weak: {u}")));
            Ok(Extrinsic {
                parent: "base".into(),
                child: "camera".into(),
                method: Method::HandEye,
                parent_from_child: x,
                covariance: None,
                std_dev: AxisStdDev::default(),
                notes,
            })
        }
        None => Err(ExtrinsicError::Unobservable(format!(
            "planar motion: unobservable {}",
            he.unobservable.join("; ")
        ))),
    }
}

//! The simulated robot world: what the sim nodes (`sim-robot`,
//! `sim-camera`) and `rigcal synth session` share, so there is one
//! simulator, not two.
//!
//! * [`unit`]: the simulated RGB-D unit's cameras (true intrinsics, their
//!   place on the unit, pixel format);
//! * [`render_frame`] and [`render_depth`]: a camera's frame and registered
//!   depth of the board;
//! * [`noisy_corners`]: a camera's true corners plus noise, for
//!   corner-level simulations;
//! * [`truth_json`]: `truth.json`, the simulation's ground truth in the
//!   form `calibration.json` and the extrinsics entries use.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rigcal_detect::render::{render_view, RenderParams};
use rigcal_math::extrinsics::{Planar, Rig};
use rigcal_math::synth;
use rigcal_math::{Board, Camera};
use rigcal_messages::{
    CameraId, Corner, Corners, PixelFormat, Pose, PoseFrame, WireType, MAX_CORNERS,
};
use rigcal_report::extrinsics::ExtrinsicEntry;

/// One simulated camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Unit {
    /// Its id.
    pub id: String,
    /// True intrinsics.
    pub camera: Camera,
    /// Its pose in the first camera's frame.
    pub first_from_this: Isometry3<f64>,
    /// Pixel format of its frames.
    pub format: PixelFormat,
    /// `[width, height]`.
    pub image_size: [u32; 2],
}

/// The simulated RGB-D unit: the colour camera, and two IR cameras with a
/// 50 mm baseline, the left one 15 mm to the colour camera's left (as on a
/// RealSense D435), with a small rotation each; all 1280x720.
pub fn unit(id: &str) -> Option<Unit> {
    let (camera, first_from_this, format) = match id {
        "rgb" => (
            Camera::brown5(900.0, 900.0, 640.0, 360.0, [-0.05, 0.02, 0.0, 0.0, 0.0]),
            Isometry3::identity(),
            PixelFormat::Rgb8,
        ),
        "ir_left" => (
            Camera::brown5(640.0, 640.0, 640.0, 360.0, [-0.02, 0.005, 0.0, 0.0, 0.0]),
            Isometry3::new(
                Vector3::new(-0.015, 0.0005, 0.0002),
                Vector3::new(0.002, -0.003, 0.001),
            ),
            PixelFormat::Gray8,
        ),
        "ir_right" => (
            Camera::brown5(641.0, 641.0, 638.0, 361.0, [-0.02, 0.005, 0.0, 0.0, 0.0]),
            Isometry3::new(
                Vector3::new(0.035, 0.0003, -0.0004),
                Vector3::new(-0.001, 0.002, -0.002),
            ),
            PixelFormat::Gray8,
        ),
        _ => return None,
    };
    Some(Unit {
        id: id.to_string(),
        camera,
        first_from_this,
        format,
        image_size: [1280, 720],
    })
}

/// The render settings of a simulated frame: the detector issue's clean
/// recipe with the given blur and noise.
pub fn render_params(blur_sigma: f64, noise_sigma: f64) -> RenderParams {
    RenderParams {
        blur_sigma,
        noise_sigma,
        ..RenderParams::clean()
    }
}

/// A camera's frame of the board: the pixels in the unit's format and the
/// true corners (`None` = outside the image).
pub fn render_frame(
    unit: &Unit,
    board: &Board,
    camera_from_board: &Isometry3<f64>,
    params: &RenderParams,
    seed: u64,
) -> (Vec<u8>, Vec<Option<[f64; 2]>>) {
    let [w, h] = unit.image_size;
    let rendered = render_view(
        &unit.camera,
        board,
        camera_from_board,
        w as usize,
        h as usize,
        params,
        seed,
    );
    let pixels = match unit.format {
        PixelFormat::Rgb8 => rendered
            .image
            .data
            .iter()
            .flat_map(|&g| [g, g, g])
            .collect(),
        _ => rendered.image.data,
    };
    (pixels, rendered.corners)
}

/// Registered depth (camera z, mm, little-endian u16; 0 = no return) of the
/// board plane, with relative Gaussian noise; the background has no return.
pub fn render_depth(
    camera: &Camera,
    board: &Board,
    camera_from_board: &Isometry3<f64>,
    width: u32,
    height: u32,
    rel_noise: f64,
    rng: &mut synth::SynthRng,
) -> Vec<u8> {
    let board_from_camera = camera_from_board.inverse();
    let origin = board_from_camera.translation.vector;
    let s = board.square_m();
    let (xmax, ymax) = ((board.cols() as f64) * s, (board.rows() as f64) * s);
    let mut out = Vec::with_capacity((width * height * 2) as usize);
    for v in 0..height {
        for u in 0..width {
            let mut mm = 0u16;
            if let Ok(ray) = camera.unproject(&nalgebra::Vector2::new(u as f64, v as f64)) {
                let d = board_from_camera.rotation * ray;
                if d.z.abs() > 1e-9 {
                    let lambda = -origin.z / d.z;
                    let p = origin + d * lambda;
                    // The printed area including one square of margin.
                    if lambda > 0.0 && p.x > -s && p.y > -s && p.x < xmax && p.y < ymax {
                        let z = (ray * lambda).z * (1.0 + rel_noise * synth::standard_normal(rng));
                        mm = (z * 1e3).round().clamp(0.0, u16::MAX as f64) as u16;
                    }
                }
            }
            out.extend_from_slice(&mm.to_le_bytes());
        }
    }
    out
}

/// The truth of one view.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthView {
    /// The view's name.
    pub name: String,
    /// The sequence number of its frames (and corners).
    pub frame_seq: u64,
    /// Its station.
    pub station: usize,
    /// Its waypoint number.
    pub waypoint: usize,
    /// The base's true pose.
    pub true_map_from_base: Planar,
    /// The lift's true height, metres.
    pub true_lift_height_m: f64,
}

/// `truth.json`: true intrinsics in `calibration.json`'s form, the true
/// mount and camera-to-camera transforms as `extrinsics` entries, the
/// nominal mount, the rig and the true pose of every view.
pub fn truth_json(
    units: &[Unit],
    base_from_camera: &Isometry3<f64>,
    rig: &Rig,
    views: &[TruthView],
    seed: u64,
) -> serde_json::Value {
    let mut cameras = serde_json::Map::new();
    let mut extrinsics = Vec::new();
    let first = units.first().map(|u| u.id.as_str()).unwrap_or("");
    for u in units {
        let k = u.camera.camera_matrix();
        cameras.insert(
            u.id.clone(),
            serde_json::json!({
                "image_size": u.image_size,
                "model": u.camera.model.name(),
                "camera_matrix": [[k[(0, 0)], 0.0, k[(0, 2)]], [0.0, k[(1, 1)], k[(1, 2)]], [0.0, 0.0, 1.0]],
                "distortion": u.camera.distortion_coefficients(),
            }),
        );
        let base_from_this = base_from_camera * u.first_from_this;
        extrinsics.push(ExtrinsicEntry::truth(
            "base",
            &format!("camera_{}", u.id),
            &base_from_this,
        ));
        if u.id != first {
            extrinsics.push(ExtrinsicEntry::truth(
                &format!("camera_{first}"),
                &format!("camera_{}", u.id),
                &u.first_from_this,
            ));
        }
    }
    let m = rigcal_report::extrinsics::matrix_of;
    serde_json::json!({
        "seed": seed,
        "cameras": cameras,
        "extrinsics": extrinsics,
        "nominal_base_from_camera": m(&Isometry3::from_parts(
            Translation3::from(base_from_camera.translation.vector),
            synth::nominal_mount_rotation(),
        )),
        "rig": {
            "map_from_rig": m(&rig.map_from_rig),
            "lift_axis": [rig.lift_axis.x, rig.lift_axis.y, rig.lift_axis.z],
            "rig_from_board_at_zero": m(&rig.rig_from_board_at_zero),
            "height_range_m": [rig.height_range_m.0, rig.height_range_m.1],
        },
        "views": views.iter().map(|v| serde_json::json!({
            "name": v.name,
            "frame_seq": v.frame_seq,
            "station": v.station,
            "waypoint": v.waypoint,
            "true_map_from_base": [v.true_map_from_base.x, v.true_map_from_base.y, v.true_map_from_base.yaw],
            "true_lift_height_m": v.true_lift_height_m,
        })).collect::<Vec<_>>(),
    })
}

/// A camera's true corners (`None` = outside the image) plus Gaussian
/// noise of `sigma` pixels as a `Corners` message of a 9x6-or-smaller
/// `board`: labelled, `found` when every corner is in the image, `partial`
/// when only some are.
#[allow(clippy::too_many_arguments)]
pub fn noisy_corners(
    truth: &[Option<[f64; 2]>],
    board: (u32, u32),
    sigma: f64,
    rng: &mut synth::SynthRng,
    seq: u64,
    stamp_ns: u64,
    camera_id: CameraId,
    image_size: [u32; 2],
) -> Corners {
    let mut corners = [Corner {
        x: 0.0,
        y: 0.0,
        quality: 0.0,
        valid: 0,
    }; MAX_CORNERS];
    let mut count = 0u32;
    for (i, c) in truth.iter().enumerate().take(MAX_CORNERS) {
        if let Some([x, y]) = c {
            corners[i] = Corner {
                x: x + sigma * synth::standard_normal(rng),
                y: y + sigma * synth::standard_normal(rng),
                quality: 1.0,
                valid: 1,
            };
            count += 1;
        }
    }
    Corners {
        version: Corners::VERSION,
        flags: 0,
        frame_seq: seq,
        stamp_ns,
        camera_id,
        image_width: image_size[0],
        image_height: image_size[1],
        board_cols: board.0,
        board_rows: board.1,
        found: u32::from(count as usize == truth.len()),
        partial: u32::from(count > 0 && (count as usize) < truth.len()),
        count,
        sharpness: 0.0,
        corners,
    }
}

/// A unit quaternion (x, y, z, w) of a heading.
pub fn quaternion_xyzw(yaw: f64) -> [f64; 4] {
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    [q.i, q.j, q.k, q.w]
}

/// A planar base pose as a `Pose` message, with a diagonal covariance of
/// `sigma_xy` (m) on x and y and `sigma_yaw` (rad) on yaw.
pub fn pose_message(
    frame: PoseFrame,
    seq: u64,
    stamp_ns: u64,
    p: &Planar,
    sigma_xy: f64,
    sigma_yaw: f64,
) -> Pose {
    let mut covariance = [0.0; 36];
    covariance[0] = sigma_xy * sigma_xy;
    covariance[7] = sigma_xy * sigma_xy;
    covariance[35] = sigma_yaw * sigma_yaw;
    Pose {
        version: Pose::VERSION,
        frame: frame.code(),
        seq,
        stamp_ns,
        position: [p.x, p.y, 0.0],
        orientation_xyzw: quaternion_xyzw(p.yaw),
        covariance,
    }
}

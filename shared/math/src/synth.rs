//! Seeded synthetic ground truth shared by tests, benchmarks and tools:
//! cameras, board poses that cover the image, and noisy corner observations.
//!
//! Every generator takes an explicit RNG (use [`rng`] with a seed), so a
//! seed reproduces the same data on every machine.
//!
//! ```
//! use rigcal_math::{synth, Board};
//! let mut rng = synth::rng(7);
//! let camera = synth::default_camera();
//! let board = Board::new(9, 6, 0.03).unwrap();
//! let poses = synth::board_poses(&mut rng, &camera, [1280, 720], &board, &synth::PoseSpec::default(), 15).unwrap();
//! let views = synth::observe(&mut rng, &camera, [1280, 720], &board, &poses, 0.3);
//! assert_eq!(views.len(), 15);
//! assert!(views.iter().all(|v| v.iter().all(|c| c.is_some())));
//! ```

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::{Board, Camera};

/// The RNG every generator uses.
pub type SynthRng = ChaCha8Rng;

/// A seeded RNG.
pub fn rng(seed: u64) -> SynthRng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A 1280x720 camera with moderate barrel distortion, the reference camera
/// of the issue's recovery figures (fx = 900).
pub fn default_camera() -> Camera {
    Camera::brown5(900.0, 900.0, 640.0, 360.0, [-0.2, 0.05, 0.0, 0.0, 0.0])
}

/// How board poses are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSpec {
    /// Largest tilt of the board plane away from fronto-parallel, degrees.
    pub max_tilt_deg: f64,
    /// Smallest tilt, degrees (0 allows fronto-parallel views).
    pub min_tilt_deg: f64,
    /// Camera-to-board-centre distance range, metres.
    pub distance_m: (f64, f64),
    /// Largest rotation of the board about its own normal, degrees.
    pub max_roll_deg: f64,
    /// Margin kept between every corner and the image border, pixels.
    pub margin_px: f64,
}

impl Default for PoseSpec {
    fn default() -> Self {
        Self {
            max_tilt_deg: 50.0,
            min_tilt_deg: 0.0,
            distance_m: (0.35, 0.8),
            max_roll_deg: 20.0,
            margin_px: 10.0,
        }
    }
}

impl PoseSpec {
    /// Near-fronto-parallel views (tilt at most `max_tilt_deg`).
    pub fn fronto_parallel(max_tilt_deg: f64) -> Self {
        Self {
            max_tilt_deg,
            ..Self::default()
        }
    }
}

/// No board pose of a [`PoseSpec`] keeps every corner inside the image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "no board pose fits the {}x{} image (pose {} of {n}, {tries} tries): a {}x{} board of {} m squares is too large for distances {:.2}..{:.2} m with a {:.1} px margin",
    image_size[0], image_size[1], found + 1, board.cols(), board.rows(), board.square_m(),
    distance_m.0, distance_m.1, margin_px
)]
pub struct NoPoseFits {
    /// The image asked for, pixels.
    pub image_size: [u32; 2],
    /// The board.
    pub board: Board,
    /// The spec's distance range, metres.
    pub distance_m: (f64, f64),
    /// The spec's margin, pixels.
    pub margin_px: f64,
    /// Poses asked for.
    pub n: usize,
    /// Poses found before it gave up.
    pub found: usize,
    /// Draws tried for the next pose.
    pub tries: usize,
}

/// Draws tried for one pose before [`board_poses`] gives up.
pub const POSE_TRIES: usize = 100_000;

/// `n` poses `camera_from_board` with every corner inside the image. The
/// board centres are spread over a jittered grid of image cells so the views
/// cover the image; tilt directions are uniform, tilt magnitudes uniform in
/// `[min_tilt, max_tilt]`. When [`POSE_TRIES`] draws in a row give no pose
/// that fits (the board too large for the distances and the margin), it
/// says so instead.
pub fn board_poses(
    rng: &mut SynthRng,
    camera: &Camera,
    image_size: [u32; 2],
    board: &Board,
    spec: &PoseSpec,
    n: usize,
) -> Result<Vec<Isometry3<f64>>, NoPoseFits> {
    let (w, h) = (image_size[0] as f64, image_size[1] as f64);
    let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
    let rows = n.div_ceil(cols);
    let mut poses = Vec::with_capacity(n);
    let mut attempts = 0usize;
    while poses.len() < n {
        attempts += 1;
        let cell = poses.len();
        let (ci, ri) = (cell % cols, (cell / cols) % rows);
        // After many failures in a cell, relax towards the image centre.
        let relax = (attempts as f64 / 200.0).min(1.0);
        let tx = ((ci as f64 + rng.random::<f64>()) / cols as f64) * (1.0 - relax) + 0.5 * relax;
        let ty = ((ri as f64 + rng.random::<f64>()) / rows as f64) * (1.0 - relax) + 0.5 * relax;
        let target = Vector2::new(0.15 * w + 0.7 * w * tx, 0.15 * h + 0.7 * h * ty);
        if let Some(pose) = pose_towards(rng, camera, board, spec, &target) {
            let inside = board.object_points().iter().all(|p| {
                camera.project(&(pose * p).coords).is_some_and(|u| {
                    u.x >= spec.margin_px
                        && u.y >= spec.margin_px
                        && u.x <= w - 1.0 - spec.margin_px
                        && u.y <= h - 1.0 - spec.margin_px
                })
            });
            if inside {
                poses.push(pose);
                attempts = 0;
            }
        }
        if attempts >= POSE_TRIES {
            return Err(NoPoseFits {
                image_size,
                board: *board,
                distance_m: spec.distance_m,
                margin_px: spec.margin_px,
                n,
                found: poses.len(),
                tries: attempts,
            });
        }
    }
    Ok(poses)
}

fn pose_towards(
    rng: &mut SynthRng,
    camera: &Camera,
    board: &Board,
    spec: &PoseSpec,
    target: &Vector2<f64>,
) -> Option<Isometry3<f64>> {
    let ray = camera.unproject(target).ok()?;
    let dist = rng.random_range(spec.distance_m.0..=spec.distance_m.1);
    let centre_cam = ray * (dist / ray.norm());
    // Fronto-parallel: board x along camera x, board y along camera y, board
    // normal (z) along the camera's z (the camera sees the printed side).
    let tilt = rng
        .random_range(spec.min_tilt_deg..=spec.max_tilt_deg.max(spec.min_tilt_deg))
        .to_radians();
    let dir = rng.random_range(0.0..std::f64::consts::TAU);
    let axis = Unit::new_normalize(Vector3::new(dir.cos(), dir.sin(), 0.0));
    let roll = rng
        .random_range(-spec.max_roll_deg..=spec.max_roll_deg)
        .to_radians();
    let rotation = UnitQuaternion::from_axis_angle(&axis, tilt)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    // Place the board centre on the ray.
    let centre_board = board.centre().coords;
    let t = centre_cam - rotation * centre_board;
    Some(Isometry3::from_parts(Translation3::from(t), rotation))
}

/// Observed pixels of every corner of every view with isotropic Gaussian
/// noise `sigma_px` per coordinate; `None` where a corner does not project.
pub fn observe(
    rng: &mut SynthRng,
    camera: &Camera,
    image_size: [u32; 2],
    board: &Board,
    poses: &[Isometry3<f64>],
    sigma_px: f64,
) -> Vec<Vec<Option<Vector2<f64>>>> {
    let noise = Normal::new(0.0, sigma_px.max(0.0)).expect("sigma is finite");
    let (w, h) = (image_size[0] as f64, image_size[1] as f64);
    poses
        .iter()
        .map(|pose| {
            board
                .object_points()
                .iter()
                .map(|p: &Point3<f64>| {
                    let u = camera.project(&(pose * p).coords)?;
                    let n = Vector2::new(noise.sample(rng), noise.sample(rng));
                    let v = u + n;
                    (v.x > -0.5 && v.y > -0.5 && v.x < w - 0.5 && v.y < h - 0.5).then_some(v)
                })
                .collect()
        })
        .collect()
}

/// A standard normal sample (for callers that add their own noise).
pub fn standard_normal(rng: &mut SynthRng) -> f64 {
    Normal::new(0.0, 1.0).expect("valid").sample(rng)
}

/// A simulated on-robot calibration session (corner level; images are
/// rendered on top of it by the detector crate's renderer).
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSpec {
    /// The true camera.
    pub camera: Camera,
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// The true mount.
    pub base_from_camera: Isometry3<f64>,
    /// The true rig.
    pub rig: crate::extrinsics::Rig,
    /// Map waypoints (x, y, yaw towards the rig).
    pub waypoints: Vec<crate::extrinsics::Planar>,
    /// Lift heights visited at every station, metres.
    pub heights_m: Vec<f64>,
    /// Extra in-place yaw offsets at every waypoint, radians (0 is always visited).
    pub turns_rad: Vec<f64>,
    /// Repetitions of the whole procedure.
    pub runs: usize,
    /// Noise added to every measurement (1 sigma).
    pub noise: crate::extrinsics::NoiseModel,
    /// Relative depth noise (1 sigma, e.g. 0.01 for 1%); `None` = no depth.
    pub depth_noise: Option<f64>,
    /// Fewer visible corners than this drops the view.
    pub min_corners: usize,
}

/// The paper's nominal mount rotation (eq. 19): camera z along base x,
/// camera x along base -y, camera y along base -z.
pub fn nominal_mount_rotation() -> UnitQuaternion<f64> {
    let r = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r))
}

impl SessionSpec {
    /// The paper's procedure: a chest camera at about 0.8 m (the paper's
    /// measured mount), misaligned by about 1 degree against the nominal
    /// rotation, 5 waypoints x 2 lift heights, one run, the given noise.
    pub fn paper_like() -> Self {
        use crate::extrinsics::{NoiseModel, Planar, Rig};
        let misalignment = UnitQuaternion::from_euler_angles(
            0.8f64.to_radians(),
            -0.7f64.to_radians(),
            1.0f64.to_radians(),
        );
        let base_from_camera = Isometry3::from_parts(
            Translation3::new(0.156, 0.042, 0.798),
            misalignment * nominal_mount_rotation(),
        );
        // The board faces the robot (which looks along map +x): board x along
        // map -y, board y along map -z (rows downwards), normal along +x.
        let r = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let board_rot =
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
        let rig = Rig {
            map_from_rig: Isometry3::from_parts(
                Translation3::new(2.0, 0.0, 0.0),
                UnitQuaternion::identity(),
            ),
            lift_axis: Vector3::z_axis(),
            rig_from_board_at_zero: Isometry3::from_parts(
                Translation3::new(0.0, 0.12, 0.80),
                board_rot,
            ),
            height_range_m: (0.0, 0.30),
        };
        // Camera-to-board ranges from about 0.65 m to 1.25 m (about 1 m, the
        // paper's setting): the variety of ranges separates the camera's
        // height from its pitch.
        let toward_rig = |x: f64, y: f64| Planar::new(x, y, (-y).atan2(2.0 - x));
        let waypoints = vec![
            toward_rig(1.20, 0.00),
            toward_rig(1.00, 0.20),
            toward_rig(1.00, -0.20),
            toward_rig(0.75, 0.10),
            toward_rig(0.60, -0.10),
        ];
        Self {
            camera: Camera::brown5(900.0, 900.0, 640.0, 360.0, [-0.05, 0.02, 0.0, 0.0, 0.0]),
            image_size: [1280, 720],
            base_from_camera,
            rig,
            waypoints,
            heights_m: vec![0.0, 0.2],
            turns_rad: Vec::new(),
            runs: 1,
            noise: NoiseModel::default(),
            depth_noise: Some(0.01),
            min_corners: 12,
        }
    }
}

/// A generated session: views with their measurements, and the truth.
#[derive(Debug, Clone)]
pub struct Session {
    /// The views as a robot would record them (noisy measurements).
    pub views: Vec<crate::extrinsics::ExtrinsicView>,
    /// True base pose of every view.
    pub true_map_from_base: Vec<crate::extrinsics::Planar>,
    /// True lift height of every view, metres.
    pub true_heights_m: Vec<f64>,
}

/// Generate a session. Noise magnitudes of zero give exact measurements.
pub fn session(rng: &mut SynthRng, spec: &SessionSpec, board: &Board) -> Session {
    use crate::extrinsics::{ExtrinsicView, Planar};
    let gauss = |rng: &mut SynthRng, s: f64| {
        if s > 0.0 {
            s * standard_normal(rng)
        } else {
            0.0
        }
    };
    let mut views = Vec::new();
    let mut truth_poses = Vec::new();
    let mut truth_heights = Vec::new();
    let mut station = 0;
    let (w, h) = (spec.image_size[0] as f64, spec.image_size[1] as f64);
    let n = &spec.noise;
    for run in 0..spec.runs {
        for (wi, wp) in spec.waypoints.iter().enumerate() {
            let waypoint = run * spec.waypoints.len() + wi;
            // The odometry frame drifts arbitrarily between waypoints; only
            // relative motion within a waypoint is meaningful.
            let drift = Planar::new(gauss(rng, 0.5), gauss(rng, 0.5), gauss(rng, 0.3));
            let mut anchor: Option<(Planar, Planar)> = None;
            let mut turns = vec![0.0];
            turns.extend(spec.turns_rad.iter().copied().filter(|t| *t != 0.0));
            for turn in turns {
                let true_pose = Planar::new(wp.x, wp.y, wp.yaw + turn);
                let loc = Planar::new(
                    true_pose.x + gauss(rng, n.loc_xy_m),
                    true_pose.y + gauss(rng, n.loc_xy_m),
                    true_pose.yaw + gauss(rng, n.loc_yaw_rad),
                );
                let odom = match anchor {
                    None => {
                        let o = compose_planar(&drift, &true_pose);
                        anchor = Some((true_pose, o));
                        o
                    }
                    Some((true_anchor, odom_anchor)) => {
                        let rel = true_anchor.between(&true_pose);
                        let noisy = Planar::new(
                            rel.x + gauss(rng, n.odom_xy_m),
                            rel.y + gauss(rng, n.odom_xy_m),
                            rel.yaw + gauss(rng, n.odom_yaw_rad),
                        );
                        compose_planar(&odom_anchor, &noisy)
                    }
                };
                for &height in &spec.heights_m {
                    let true_h = height;
                    let reported_h = height + gauss(rng, n.lift_m);
                    let camera_from_board = (true_pose.isometry() * spec.base_from_camera)
                        .inverse()
                        * spec.rig.map_from_board(true_h);
                    let mut corners = Vec::with_capacity(board.corner_count());
                    let mut depth = Vec::with_capacity(board.corner_count());
                    for p in board.object_points() {
                        let pc = (camera_from_board * p).coords;
                        let seen = spec.camera.project(&pc).filter(|u| {
                            u.x >= 0.0 && u.y >= 0.0 && u.x <= w - 1.0 && u.y <= h - 1.0
                        });
                        match seen {
                            Some(u) => {
                                corners.push(Some(
                                    u + Vector2::new(
                                        gauss(rng, n.corner_px),
                                        gauss(rng, n.corner_px),
                                    ),
                                ));
                                depth.push(spec.depth_noise.map(|d| pc.z * (1.0 + gauss(rng, d))));
                            }
                            None => {
                                corners.push(None);
                                depth.push(None);
                            }
                        }
                    }
                    if corners.iter().flatten().count() < spec.min_corners {
                        continue;
                    }
                    views.push(ExtrinsicView {
                        name: format!(
                            "run{run}_wp{wi}_yaw{:+.0}_h{:.0}",
                            turn.to_degrees(),
                            height * 1000.0
                        ),
                        station,
                        waypoint,
                        map_from_base: loc,
                        odom_from_base: Some(odom),
                        lift_height_m: reported_h,
                        corners,
                        corner_depth_m: spec.depth_noise.map(|_| depth),
                    });
                    truth_poses.push(true_pose);
                    truth_heights.push(true_h);
                }
                station += 1;
            }
        }
    }
    Session {
        views,
        true_map_from_base: truth_poses,
        true_heights_m: truth_heights,
    }
}

/// `a ∘ b` of two planar poses (b expressed in a's frame).
pub fn compose_planar(
    a: &crate::extrinsics::Planar,
    b: &crate::extrinsics::Planar,
) -> crate::extrinsics::Planar {
    let (s, c) = a.yaw.sin_cos();
    crate::extrinsics::Planar::new(
        a.x + c * b.x - s * b.y,
        a.y + s * b.x + c * b.y,
        a.yaw + b.yaw,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_board_too_large_for_the_distances_is_an_error_naming_why() {
        let camera = default_camera();
        let board = Board::new(9, 6, 0.3).unwrap();
        let spec = PoseSpec {
            distance_m: (0.35, 0.4),
            ..PoseSpec::default()
        };
        let err = board_poses(&mut rng(1), &camera, [1280, 720], &board, &spec, 3).unwrap_err();
        assert_eq!((err.found, err.n, err.tries), (0, 3, POSE_TRIES));
        let text = err.to_string();
        assert!(
            text.contains("1280x720") && text.contains("9x6 board of 0.3 m squares"),
            "{text}"
        );
        // The same board from far enough away fits.
        let far = PoseSpec {
            distance_m: (6.0, 8.0),
            ..PoseSpec::default()
        };
        assert_eq!(
            board_poses(&mut rng(1), &camera, [1280, 720], &board, &far, 3)
                .unwrap()
                .len(),
            3
        );
    }
}

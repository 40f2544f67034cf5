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
//! let poses = synth::board_poses(&mut rng, &camera, [1280, 720], &board, &synth::PoseSpec::default(), 15);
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

/// `n` poses `camera_from_board` with every corner inside the image. The
/// board centres are spread over a jittered grid of image cells so the views
/// cover the image; tilt directions are uniform, tilt magnitudes uniform in
/// `[min_tilt, max_tilt]`.
pub fn board_poses(
    rng: &mut SynthRng,
    camera: &Camera,
    image_size: [u32; 2],
    board: &Board,
    spec: &PoseSpec,
    n: usize,
) -> Vec<Isometry3<f64>> {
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
        assert!(
            attempts < 100_000,
            "no board pose fits the image: board too large for the distance range"
        );
    }
    poses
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

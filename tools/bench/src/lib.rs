//! Shared pieces of the bench binaries: synthetic trial sets and timing.

use std::time::Instant;

use rigcal_math::calibrate::ViewObservation;
use rigcal_math::synth::{self, PoseSpec};
use rigcal_math::{Board, Camera};

/// One synthetic data set: truth, board and noisy views.
pub struct Trial {
    /// The seed the poses and the noise were drawn from; the same seed
    /// gives the same trial, bit for bit.
    pub seed: u64,
    /// The camera the corners were projected with
    /// (`rigcal_math::synth::default_camera`: fx = fy = 900 px, brown5).
    pub truth: Camera,
    /// The 9x6 board with 30 mm squares.
    pub board: Board,
    /// `[width, height]`, pixels: `[1280, 720]`.
    pub image_size: [u32; 2],
    /// The noisy observations, named `view000`, `view001`, ...; corners in
    /// pixels, OpenCV pixel convention, `None` where a corner does not
    /// project.
    pub views: Vec<ViewObservation>,
}

/// The reference set: 9x6 board, 1280x720, `n` views drawn by `spec`,
/// `sigma` px noise, fully seeded.
pub fn trial(seed: u64, n: usize, spec: &PoseSpec, sigma: f64) -> Trial {
    let mut rng = synth::rng(seed);
    let truth = synth::default_camera();
    let board = Board::new(9, 6, 0.03).expect("valid board");
    let image_size = [1280, 720];
    let poses = synth::board_poses(&mut rng, &truth, image_size, &board, spec, n);
    let obs = synth::observe(&mut rng, &truth, image_size, &board, &poses, sigma);
    let views = obs
        .into_iter()
        .enumerate()
        .map(|(i, corners)| ViewObservation {
            name: format!("view{i:03}"),
            corners,
        })
        .collect();
    Trial {
        seed,
        truth,
        board,
        image_size,
        views,
    }
}

/// The trial's corners in rigcal's corners.json shape (for the OpenCV script).
pub fn corners_json(t: &Trial) -> serde_json::Value {
    serde_json::json!({
        "image_size": t.image_size,
        "board": {"cols": t.board.cols(), "rows": t.board.rows(), "square_m": t.board.square_m()},
        "views": t.views.iter().map(|v| serde_json::json!({
            "name": v.name,
            "corners": v.corners.iter().map(|c| c.map(|p| [p.x, p.y])).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}

/// Median wall time (ms) of `f` over `repeats` runs (the upper median for
/// an even count). Panics when `repeats` is 0.
pub fn median_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(|a, b| a.total_cmp(b));
    times[times.len() / 2]
}

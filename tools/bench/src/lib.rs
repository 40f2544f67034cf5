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
    let poses = synth::board_poses(&mut rng, &truth, image_size, &board, spec, n)
        .expect("the benches draw poses a 9x6 board of 3 cm squares fits");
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

/// The 4x4 row-major `matrix` of a calibration.json extrinsic entry as an
/// isometry (`p_parent = T p_child`).
pub fn matrix_isometry(m: &serde_json::Value) -> anyhow::Result<nalgebra::Isometry3<f64>> {
    use anyhow::Context;
    let g = |r: usize, c: usize| -> anyhow::Result<f64> {
        m[r][c].as_f64().context("matrix entry is not a number")
    };
    let mut r = nalgebra::Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = g(i, j)?;
        }
    }
    let rot = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix(&r));
    Ok(nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(g(0, 3)?, g(1, 3)?, g(2, 3)?),
        rot,
    ))
}

/// A JSON file, with its path in the error.
pub fn read_json(p: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    use anyhow::Context;
    let text =
        std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
    Ok(serde_json::from_str(&text)?)
}

/// Runs `cmd` to the end; a failure carries its stderr.
pub fn run_command(cmd: &mut std::process::Command) -> anyhow::Result<()> {
    use anyhow::Context;
    let out = cmd
        .output()
        .with_context(|| format!("cannot run {cmd:?}"))?;
    if !out.status.success() {
        anyhow::bail!(
            "{cmd:?} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// The `rigcal` binary: `given`, or the one beside this executable (cargo
/// builds both into `target/release/`).
pub fn rigcal_binary(given: Option<&std::path::Path>) -> anyhow::Result<std::path::PathBuf> {
    use anyhow::Context;
    match given {
        Some(p) => Ok(p.to_path_buf()),
        None => Ok(std::env::current_exe()?
            .parent()
            .context("the benchmark's executable has no folder")?
            .join("rigcal")),
    }
}

/// The per-seed loop of the session benchmarks: for each seed, the session
/// `root/s<seed>` that `rigcal synth session --seed SEED SYNTH_ARGS` writes
/// (anew when `fresh`; otherwise one already there, with its
/// `truth.json`, is kept), then `each(seed, session)`; their results in
/// seed order.
pub fn per_seed_session<T>(
    rigcal: &std::path::Path,
    root: &std::path::Path,
    seeds: std::ops::Range<u64>,
    synth_args: &[&str],
    fresh: bool,
    mut each: impl FnMut(u64, &std::path::Path) -> anyhow::Result<T>,
) -> anyhow::Result<Vec<T>> {
    std::fs::create_dir_all(root)?;
    let mut out = Vec::new();
    for seed in seeds {
        let dir = root.join(format!("s{seed}"));
        if fresh {
            let _ = std::fs::remove_dir_all(&dir);
        }
        if fresh || !dir.join("truth.json").exists() {
            run_command(
                std::process::Command::new(rigcal)
                    .args(["synth", "session", "--seed", &seed.to_string()])
                    .args(synth_args)
                    .arg("--out")
                    .arg(&dir),
            )?;
        }
        out.push(each(seed, &dir)?);
    }
    Ok(out)
}

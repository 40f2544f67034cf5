//! Seeded fuzzing of [`label_with_hint`] on rendered partial boards: every
//! case comes from a ChaCha stream, so a failure names its seed and replays.
//!
//! Cases: a 9x6 board at a random pose (tilted up to 30 degrees, any
//! in-plane rotation, 0.45 to 0.8 m) cut by exactly one image side, as a
//! robot's turned view sees it: its other three edges lie inside the image
//! with room for the detector to see that the board ends there. Those the
//! detector refuses alone and returns as an unlabelled grid are labelled:
//!
//! * with the right hint (the true projection of every corner, sigma 1 px):
//!   never a wrong label, and most are labelled;
//! * with deliberately wrong hints: the true projection moved by a random
//!   offset (up to three squares, also whole squares exactly), rotated
//!   about a random point (any angle, also quarter turns), scaled (0.6 to
//!   1.5), jittered per corner, with a sigma from 0.3 to 60 px; a hint whose
//!   error at the true labels is within its own sigma is not wrong and is
//!   not counted. Not one wrong label.
//!
//! On such boards every other labelling is ruled out by the board edges in
//! view, so a wrong hint can only be refused. (A board cut on two sides can
//! be shifted along both: a hint wrong by exactly whole squares there is a
//! prior the image cannot contradict; see the `hint` module docs.)
//!
//! `RIGCAL_HINT_FUZZ_CASES=N` changes the number of partial boards (default
//! 200).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rigcal_detect::render::{render_view, RenderParams};
use rigcal_detect::{
    detect_chessboard, label_with_hint, BoardSize, DetectorConfig, GrayImage, LabellingHint,
};
use rigcal_math::{Board, Camera};

const W: usize = 640;
const H: usize = 480;

struct Case {
    /// True pixel of every board corner, also outside the image.
    truth: Vec<Option<[f64; 2]>>,
    grid: rigcal_detect::UnlabelledGrid,
    /// True label of each grid corner (same order as `grid.corners`).
    labels: Vec<(usize, usize)>,
    square_px: f64,
}

fn camera() -> Camera {
    Camera::brown5(500.0, 500.0, 319.5, 239.5, [-0.1, 0.0, 0.0, 0.0, 0.0])
}

/// A random pose whose board is cut by exactly one image side, its other
/// edges (and one square beyond them) well inside.
fn random_case(rng: &mut ChaCha8Rng, seed: u64) -> Option<Case> {
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam = camera();
    let r =
        UnitQuaternion::from_euler_angles(0.0, 0.0, rng.random_range(0.0..std::f64::consts::TAU))
            * UnitQuaternion::from_euler_angles(
                rng.random_range(-0.5..0.5f64),
                rng.random_range(-0.5..0.5f64),
                0.0,
            );
    let z = rng.random_range(0.45..0.8);
    // The board's centre near a random image side, so that side cuts it.
    let along = rng.random_range(0.3..0.7);
    let across = rng.random_range(-60.0..60.0);
    let (u, v) = match rng.random_range(0..4) {
        0 => (across, along * H as f64),
        1 => (W as f64 - 1.0 - across, along * H as f64),
        2 => (along * W as f64, across),
        _ => (along * W as f64, H as f64 - 1.0 - across),
    };
    let centre_cam = Vector3::new((u - 319.5) / 500.0 * z, (v - 239.5) / 500.0 * z, z);
    let t = centre_cam - r * board.centre().coords;
    let pose = Isometry3::from_parts(Translation3::from(t), r);
    let project = |row: f64, col: f64| -> Option<[f64; 2]> {
        let p = pose * nalgebra::Point3::new(col * 0.03, row * 0.03, 0.0);
        (p.z > 0.05)
            .then(|| cam.project(&p.coords))
            .flatten()
            .map(|q| [q.x, q.y])
    };
    let margin = 20.0;
    let deep = |p: Option<[f64; 2]>| {
        p.is_some_and(|[x, y]| {
            x >= margin
                && y >= margin
                && x <= W as f64 - 1.0 - margin
                && y <= H as f64 - 1.0 - margin
        })
    };
    // Each edge of the board as (corner, the virtual corner one square
    // beyond it) pairs. An edge is seen ending when at least two pairs lie
    // well inside the image; it is cut away when none of its corners is in
    // the image.
    let edges: [Vec<[(f64, f64); 2]>; 4] = [
        (0..9)
            .map(|c| [(0.0, c as f64), (-1.0, c as f64)])
            .collect(),
        (0..9).map(|c| [(5.0, c as f64), (6.0, c as f64)]).collect(),
        (0..6)
            .map(|r| [(r as f64, 0.0), (r as f64, -1.0)])
            .collect(),
        (0..6).map(|r| [(r as f64, 8.0), (r as f64, 9.0)]).collect(),
    ];
    let in_image = |p: Option<[f64; 2]>| {
        p.is_some_and(|[x, y]| x >= 0.0 && y >= 0.0 && x <= W as f64 - 1.0 && y <= H as f64 - 1.0)
    };
    let seen = edges
        .iter()
        .filter(|e| {
            e.iter()
                .filter(|[a, b]| deep(project(a.0, a.1)) && deep(project(b.0, b.1)))
                .count()
                >= 2
        })
        .count();
    let gone = edges
        .iter()
        .filter(|e| e.iter().all(|[a, _]| !in_image(project(a.0, a.1))))
        .count();
    if (seen, gone) != (3, 1) {
        return None;
    }
    let view = render_view(&cam, &board, &pose, W, H, &RenderParams::clean(), seed);
    let image = GrayImage::new(&view.image.data, W, H, W).unwrap();
    let d = detect_chessboard(&image, &DetectorConfig::new(BoardSize::new(9, 6).unwrap()));
    let grid = d.unlabelled?;
    let truth: Vec<Option<[f64; 2]>> = (0..6)
        .flat_map(|r| (0..9).map(move |c| (r, c)))
        .map(|(r, c)| project(r as f64, c as f64))
        .collect();
    let mut labels = Vec::new();
    for c in &grid.corners {
        let (k, dist) = truth
            .iter()
            .enumerate()
            .filter_map(|(k, t)| t.map(|[x, y]| (k, (c.x - x).hypot(c.y - y))))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        assert!(
            dist < 1.5,
            "seed {seed}: an unlabelled grid corner at ({}, {}) is {dist:.1} px from every board corner",
            c.x,
            c.y
        );
        labels.push((k / 9, k % 9));
    }
    let a = truth[0]?;
    let b = truth[1]?;
    let square_px = (a[0] - b[0]).hypot(a[1] - b[1]);
    Some(Case {
        truth,
        grid,
        labels,
        square_px,
    })
}

/// Median distance between the hint's prediction at the true labels and
/// the true positions, relative to its sigma.
fn error_in_sigma(case: &Case, hint: &LabellingHint) -> f64 {
    let mut d: Vec<f64> = case
        .labels
        .iter()
        .zip(&case.grid.corners)
        .map(|(&(r, c), k)| match hint.predicted[r * 9 + c] {
            Some([x, y]) => (x - k.x).hypot(y - k.y),
            None => f64::INFINITY,
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2] / hint.sigma_px
}

fn wrong_hint(rng: &mut ChaCha8Rng, case: &Case) -> LabellingHint {
    let s = case.square_px;
    let (mut ox, mut oy) = (0.0, 0.0);
    let (mut angle, mut scale) = (0.0f64, 1.0f64);
    let centre = [
        rng.random_range(0.0..W as f64),
        rng.random_range(0.0..H as f64),
    ];
    let mut jitter = 0.0;
    for _ in 0..rng.random_range(1..=3) {
        match rng.random_range(0..6) {
            0 => {
                ox = rng.random_range(-3.0..3.0) * s;
                oy = rng.random_range(-3.0..3.0) * s;
            }
            1 => {
                // Whole squares along the board's own axes.
                let (a, b) = (case.truth[0].unwrap(), case.truth[1].unwrap());
                let (ux, uy) = ((b[0] - a[0]) / s, (b[1] - a[1]) / s);
                let (n, m) = (
                    rng.random_range(-3..=3) as f64,
                    rng.random_range(-3..=3) as f64,
                );
                ox = (n * ux - m * uy) * s;
                oy = (n * uy + m * ux) * s;
            }
            2 => angle = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            3 => angle = rng.random_range(1..=3) as f64 * std::f64::consts::FRAC_PI_2,
            4 => scale = rng.random_range(0.6..1.5),
            _ => jitter = rng.random_range(0.0..0.5) * s,
        }
    }
    let sigma_px = (rng.random_range(0.3f64.ln()..60f64.ln())).exp();
    let (sn, cs) = angle.sin_cos();
    let predicted = case
        .truth
        .iter()
        .map(|t| {
            t.map(|[x, y]| {
                let (dx, dy) = (x - centre[0], y - centre[1]);
                [
                    centre[0]
                        + scale * (cs * dx - sn * dy)
                        + ox
                        + jitter * rng.random_range(-1.0..1.0),
                    centre[1]
                        + scale * (sn * dx + cs * dy)
                        + oy
                        + jitter * rng.random_range(-1.0..1.0),
                ]
            })
        })
        .collect();
    LabellingHint {
        predicted,
        sigma_px,
    }
}

#[test]
fn wrong_hints_never_label_a_partial_board_wrong() {
    let cases: usize = std::env::var("RIGCAL_HINT_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let board = BoardSize::new(9, 6).unwrap();
    let (mut found, mut attempts) = (0, 0u64);
    let (mut right_labelled, mut wrong_tried, mut wrong_refused) = (0, 0, 0);
    while found < cases {
        attempts += 1;
        assert!(
            attempts < 200 * cases as u64 + 1000,
            "too few partial boards"
        );
        let seed = 0x41 + attempts;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let Some(case) = random_case(&mut rng, seed) else {
            continue;
        };
        found += 1;
        let check = |out: &[rigcal_detect::Corner], what: &str| {
            for c in out {
                let k = case
                    .grid
                    .corners
                    .iter()
                    .position(|g| g.x == c.x && g.y == c.y)
                    .expect("a labelled corner is a grid corner");
                assert_eq!(
                    (c.row, c.col),
                    case.labels[k],
                    "seed {seed}, {what}: corner at ({:.1}, {:.1}) labelled wrong",
                    c.x,
                    c.y
                );
            }
        };
        let right = LabellingHint {
            predicted: case.truth.clone(),
            sigma_px: 1.0,
        };
        if let Ok(out) = label_with_hint(&case.grid, board, &right) {
            check(&out, "right hint");
            right_labelled += 1;
        }
        for k in 0..40 {
            let hint = wrong_hint(&mut rng, &case);
            if error_in_sigma(&case, &hint) <= 3.0 {
                continue;
            }
            wrong_tried += 1;
            match label_with_hint(&case.grid, board, &hint) {
                Ok(out) => check(
                    &out,
                    &format!("wrong hint {k} (sigma {:.1})", hint.sigma_px),
                ),
                Err(_) => wrong_refused += 1,
            }
        }
    }
    eprintln!(
        "{found} partial boards ({attempts} poses): the right hint labelled {right_labelled}; {wrong_refused} of {wrong_tried} wrong hints refused"
    );
    assert_eq!(wrong_refused, wrong_tried);
    assert!(
        right_labelled * 10 >= found * 9,
        "the right hint labelled only {right_labelled} of {found}"
    );
}

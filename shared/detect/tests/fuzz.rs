//! Seeded fuzzing of the detector's entry point (a property test without a
//! framework: every case comes from a ChaCha stream, so a failure names its
//! seed and replays exactly).
//!
//! Properties, for every input: no panic; a malformed buffer is an error,
//! never a panic; a detection's corners are finite, inside the image,
//! labelled within the board, unique and in row-major order; `found` means
//! every corner. For rendered boards (random pose, blur, noise, contrast,
//! board size and crop) additionally: every reported corner is the right
//! one (within 1 px of the true corner carrying its label) — the precision
//! contract.
//!
//! `RIGCAL_FUZZ_CASES=N` changes the number of random-image cases (default
//! 4000), `RIGCAL_FUZZ_BOARDS=N` that of rendered boards (default 1200, so
//! the cases named in the history, up to 1204, are among them).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rigcal_detect::render::{render_view, RenderParams};
use rigcal_detect::{detect_chessboard, BoardSize, Detection, DetectorConfig, GrayImage};

fn check_invariants(d: &Detection, w: usize, h: usize, case: &str) {
    let board = d.board;
    let mut last = None;
    for c in &d.corners {
        assert!(
            c.x.is_finite() && c.y.is_finite(),
            "{case}: non-finite corner"
        );
        assert!(
            c.x >= 0.0 && c.y >= 0.0 && c.x <= w as f64 - 1.0 && c.y <= h as f64 - 1.0,
            "{case}: corner outside the image"
        );
        assert!(
            c.row < board.rows() && c.col < board.cols(),
            "{case}: label outside the board"
        );
        let k = c.row * board.cols() + c.col;
        assert!(
            last.is_none_or(|l| k > l),
            "{case}: corners not unique and row-major"
        );
        last = Some(k);
        assert!(
            (0.0..=1.0).contains(&c.quality),
            "{case}: quality out of range"
        );
    }
    assert_eq!(
        d.found,
        d.corners.len() == board.corner_count(),
        "{case}: found flag"
    );
    assert!(!(d.found && d.partial), "{case}: both found and partial");
    if !d.found && !d.partial {
        assert!(d.corners.is_empty(), "{case}: corners without a detection");
    }
}

#[test]
fn random_images_never_break_the_detector() {
    let cases: u64 = std::env::var("RIGCAL_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4000);
    let mut rng = ChaCha8Rng::seed_from_u64(0xF022);
    // Shapes that have broken image code before: empty, lines, tiny.
    let mut shapes: Vec<(usize, usize)> = vec![
        (0, 0),
        (1, 1),
        (0, 7),
        (7, 0),
        (1, 500),
        (500, 1),
        (2, 2),
        (15, 15),
        (16, 16),
        (17, 33),
    ];
    for _ in 0..cases {
        shapes.push((rng.random_range(0..260), rng.random_range(0..200)));
    }
    for (i, &(w, h)) in shapes.iter().enumerate() {
        let case = format!("case {i} ({w}x{h})");
        let stride = w + rng.random_range(0..4usize);
        let kind: u32 = rng.random_range(0..5);
        let len = if h == 0 { 0 } else { (h - 1) * stride + w };
        let mut data = vec![0u8; len];
        match kind {
            0 => rng.fill(&mut data[..]),
            1 => data.iter_mut().for_each(|v| *v = 255),
            2 => {
                // Random blocks: lots of edges and junctions.
                let cell = rng.random_range(1..12usize);
                let levels: Vec<u8> = (0..64).map(|_| rng.random()).collect();
                for y in 0..h {
                    for x in 0..w {
                        data[y * stride + x] = levels[((x / cell) * 7 + (y / cell) * 13) % 64];
                    }
                }
            }
            3 => {
                // A checkerboard of random period, phase and contrast.
                let p = rng.random_range(2..20usize);
                let (a, b): (u8, u8) = (rng.random(), rng.random());
                for y in 0..h {
                    for x in 0..w {
                        data[y * stride + x] = if ((x / p) + (y / p)) % 2 == 0 { a } else { b };
                    }
                }
            }
            _ => {
                let v: u8 = rng.random();
                data.iter_mut().for_each(|p| *p = v);
            }
        }
        let cols = rng.random_range(2..14);
        let rows = rng.random_range(2..14);
        let board = BoardSize::new(cols, rows).unwrap();
        let img = GrayImage::new(&data, w, h, stride)
            .unwrap_or_else(|e| panic!("{case}: valid geometry refused: {e}"));
        let d = detect_chessboard(&img, &DetectorConfig::new(board));
        check_invariants(&d, w, h, &case);
        // A truncated buffer is an error, not a panic.
        if len > 0 {
            assert!(
                GrayImage::new(&data[..len - 1], w, h, stride).is_err(),
                "{case}: short buffer accepted"
            );
        }
    }
    eprintln!("fuzz: {} random images checked", shapes.len());
}

#[test]
fn malformed_geometry_is_an_error() {
    let data = [0u8; 16];
    assert!(
        GrayImage::new(&data, 5, 4, 4).is_err(),
        "stride below width"
    );
    assert!(GrayImage::new(&data, 4, 5, 4).is_err(), "buffer too short");
    assert!(
        GrayImage::new(&data, usize::MAX, 2, usize::MAX).is_err(),
        "overflowing geometry"
    );
    assert!(
        GrayImage::new(&[], 0, 0, 0).is_ok(),
        "an empty image is valid"
    );
    assert!(BoardSize::new(1, 6).is_err() && BoardSize::new(9, 65).is_err());
    assert_eq!(BoardSize::parse("9x6"), BoardSize::new(9, 6).ok());
    assert_eq!(BoardSize::parse("0x6"), None);
    assert_eq!(BoardSize::parse("nine"), None);
}

/// Rendered boards under random conditions: whatever is reported must be
/// right. Board sizes vary, and one in four cases asks for the wrong size.
#[test]
fn rendered_boards_never_give_a_wrong_corner() {
    let cases: u64 = std::env::var("RIGCAL_FUZZ_BOARDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1200);
    let mut rng = ChaCha8Rng::seed_from_u64(0xB0A2D);
    let (w, h) = (480usize, 360usize);
    let mut found = 0;
    let mut partial = 0;
    for i in 0..cases {
        let cols = rng.random_range(3..11);
        let rows = rng.random_range(3..9);
        let board = rigcal_math::Board::new(cols, rows, 0.02).unwrap();
        let k1 = rng.random_range(-0.3..0.05);
        let f = rng.random_range(300.0..600.0);
        let camera = rigcal_math::Camera::brown5(f, f, 239.5, 179.5, [k1, 0.0, 0.0, 0.0, 0.0]);
        let spec = rigcal_math::synth::PoseSpec {
            max_tilt_deg: 55.0,
            distance_m: (0.2, 0.6),
            max_roll_deg: 180.0,
            margin_px: -60.0,
            ..Default::default()
        };
        let pose = rigcal_math::synth::board_poses(
            &mut rigcal_math::synth::rng(i),
            &camera,
            [w as u32, h as u32],
            &board,
            &spec,
            1,
        )
        .unwrap()[0];
        let mut params = if rng.random_bool(0.5) {
            RenderParams::clean()
        } else {
            RenderParams::hard()
        };
        params.blur_sigma = rng.random_range(0.0..2.5);
        params.noise_sigma = rng.random_range(0.0..8.0);
        let v = render_view(&camera, &board, &pose, w, h, &params, i);
        let asked = if rng.random_bool(0.25) {
            BoardSize::new(cols + 1, rows).unwrap()
        } else {
            BoardSize::new(cols, rows).unwrap()
        };
        let d = detect_chessboard(&v.image.view(), &DetectorConfig::new(asked));
        let case = format!("board case {i} ({cols}x{rows}, asked {asked})");
        check_invariants(&d, w, h, &case);
        if asked.cols() != cols {
            // A board cut by the image edge may be part of a larger board:
            // a partial detection is then consistent with the data. A full
            // one, or any with the whole board in view, is not.
            // Cut = some corner of the outer squares is out of view: then the
            // visible pattern cannot tell this board from a larger one.
            let sq = board.square_m();
            let cut = (-1..=rows as i64).any(|r| {
                (-1..=cols as i64).any(|c| {
                    let p = pose * nalgebra::Point3::new(c as f64 * sq, r as f64 * sq, 0.0);
                    rigcal_detect::render::visible_pixel(&camera, &p.coords, w, h).is_none()
                })
            });
            assert!(
                !d.found && (d.corners.is_empty() || cut),
                "{case}: a wrong board size gave corners"
            );
            continue;
        }
        // A board with rows + cols even looks the same turned by 180
        // degrees: either labelling is right (the detector's rule picks one
        // consistently), but it must be one of them for every corner.
        // A square board also looks the same turned by 90 degrees.
        let symmetric = (rows + cols) % 2 == 0;
        // Wrong = 1 px off or more, or a quarter of the way to another
        // corner (on squares a few pixels wide). A corner 2 px off on
        // 9 px squares used to pass as "not wrong" (case 1025: a thin
        // rhombus whose far sides pulled the line fit); it is not right
        // either, and nothing the detector reports may be that far off.
        let near_gap = |r: usize, cc: usize| {
            let t = v.corners[r * cols + cc]?;
            let gap = v
                .corners
                .iter()
                .flatten()
                .filter(|o| o != &&t)
                .map(|o| (o[0] - t[0]).hypot(o[1] - t[1]))
                .fold(f64::INFINITY, f64::min);
            Some((t, gap))
        };
        let ok = |c: &rigcal_detect::Corner, r: usize, cc: usize| {
            near_gap(r, cc).is_some_and(|(t, gap)| {
                let e = (c.x - t[0]).hypot(c.y - t[1]);
                e < 1.0 && e < 0.25 * gap
            })
        };
        let matches = |turn: u32| {
            d.corners.iter().all(|c| {
                let (r, cc) = match turn {
                    0 => (c.row, c.col),
                    1 => (rows - 1 - c.row, cols - 1 - c.col),
                    2 => (c.col, rows - 1 - c.row),
                    _ => (cols - 1 - c.col, c.row),
                };
                r < rows && cc < cols && ok(c, r, cc)
            })
        };
        let square = rows == cols;
        if !(matches(0) || (symmetric && matches(1)) || (square && (matches(2) || matches(3)))) {
            let c = d
                .corners
                .iter()
                .find(|c| !ok(c, c.row, c.col))
                .unwrap_or(&d.corners[0]);
            panic!(
                "{case}: corner ({}, {}) at ({:.1}, {:.1}) sigma {:.3} is wrong (truth {:?}); blur {:.2} noise {:.2} dark {} light {} k1 {k1:.3}",
                c.row, c.col, c.x, c.y, c.sigma_px, v.corners[c.row * cols + c.col], params.blur_sigma, params.noise_sigma, params.dark, params.light
            );
        }
        found += d.found as u32;
        partial += d.partial as u32;
    }
    eprintln!("fuzz: {cases} rendered boards, {found} found, {partial} partial, no wrong corner");
}

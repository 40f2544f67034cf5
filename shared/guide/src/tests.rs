use super::*;
use rigcal_math::synth::{board_poses, default_camera, observe, rng, PoseSpec};

const SIZE: [u32; 2] = [1280, 720];

fn guide_with(spec: &PoseSpec, n: usize, seed: u64) -> Guide {
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam = default_camera();
    let mut r = rng(seed);
    let poses = board_poses(&mut r, &cam, SIZE, &board, spec, n).unwrap();
    let views = observe(&mut r, &cam, SIZE, &board, &poses, 0.1);
    let mut g = Guide::new(board, SIZE, GuideOptions::default());
    for (i, v) in views.into_iter().enumerate() {
        assert!(g.add(&format!("v{i}"), v));
    }
    g
}

#[test]
fn metrics_follow_ros_definitions() {
    // A 3x2 board drawn as an axis-aligned rectangle 200x100 px centred in
    // a 1000x500 image: X = Y = 0.5 (centred), size sqrt(2e4 / 5e5), no skew.
    let pts = [
        (400.0, 200.0),
        (500.0, 200.0),
        (600.0, 200.0),
        (400.0, 300.0),
        (500.0, 300.0),
        (600.0, 300.0),
    ];
    let corners: Vec<_> = pts.iter().map(|&(x, y)| Some(Vector2::new(x, y))).collect();
    let m = ViewMetrics::of(&corners, 3, 2, [1000, 500]).unwrap();
    assert!(
        (m.x - 0.5).abs() < 1e-9 && (m.y - 0.5).abs() < 1e-9,
        "{m:?}"
    );
    assert!((m.size - (2e4f64 / 5e5).sqrt()).abs() < 1e-9);
    assert!(m.skew.abs() < 1e-9);
    // Shear the right column down by 50 px: the top-right angle opens.
    let mut sheared = corners.clone();
    for i in [2, 5] {
        sheared[i] = sheared[i].map(|p| p + Vector2::new(0.0, 50.0));
    }
    assert!(ViewMetrics::of(&sheared, 3, 2, [1000, 500]).unwrap().skew > 0.3);
    // A missing outer corner: not measured.
    let mut partial = corners;
    partial[5] = None;
    assert!(ViewMetrics::of(&partial, 3, 2, [1000, 500]).is_none());
}

#[test]
fn a_board_kept_in_the_middle_is_told_to_go_to_the_corners() {
    let spec = PoseSpec {
        distance_m: (1.2, 1.6),
        margin_px: 245.0,
        ..PoseSpec::default()
    };
    let mut g = guide_with(&spec, 25, 3);
    let s = g.status();
    assert!(!s.good_enough, "{}", s.render());
    for r in CORNER_REGIONS {
        assert_eq!(s.regions[r], 0, "{}", s.render());
    }
    let text = s.render();
    assert!(
        text.contains("never reached the image's top-left corner, top-right corner, bottom-left corner and bottom-right corner"),
        "{text}"
    );
    assert!(
        text.contains("next: move the board into the top-left corner"),
        "{text}"
    );
    assert!(s.uncertainty.is_some());
}

#[test]
fn a_well_covered_camera_is_good_enough() {
    let mut g = guide_with(&PoseSpec::default(), 60, 5);
    let s = g.status();
    let text = s.render();
    assert!(s.good_enough, "{text}");
    assert!(text.contains("good enough"), "{text}");
    assert!(s.bars.iter().all(|b| b.progress > 0.5), "{text}");
    assert_eq!(s.std_dev.len(), 9);
}

#[test]
fn few_views_are_not_good_enough_and_bad_detections_do_not_count() {
    let mut g = guide_with(&PoseSpec::default(), 4, 7);
    assert!(!g.status().good_enough);
    assert!(!g.add("short", vec![None; 3]));
    let mut nan = vec![Some(Vector2::new(1.0, 1.0)); 54];
    nan[0] = Some(Vector2::new(f64::NAN, 1.0));
    assert!(!g.add("nan", nan));
    assert_eq!(g.views(), 4);
    let empty = Guide::new(
        Board::new(9, 6, 0.03).unwrap(),
        SIZE,
        GuideOptions::default(),
    )
    .status();
    assert_eq!(empty.next, "show the board to the camera");
}

#[test]
fn streamed_views_are_solved_on_a_schedule_and_announced_once_per_change() {
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam = default_camera();
    let mut r = rng(5);
    let spec = PoseSpec::default();
    let poses = board_poses(&mut r, &cam, SIZE, &board, &spec, 80).unwrap();
    let views = observe(&mut r, &cam, SIZE, &board, &poses, 0.1);
    let mut g = Guide::new(board, SIZE, GuideOptions::default());
    let mut announcer = Announcer::default();
    let (mut solves, mut lines) = (Vec::new(), 0);
    for (i, v) in views.into_iter().enumerate() {
        assert!(g.add(&format!("v{i}"), v));
        if g.worth_solving() {
            let s = g.status();
            solves.push(s.views);
            lines += usize::from(announcer.announce("cam", &s).is_some());
            // Said once: the same status again says nothing.
            assert!(announcer.announce("cam", &s).is_none());
        }
    }
    // Every view up to 20, then each time the views grew by a tenth.
    let expect: Vec<usize> = (1..=20)
        .chain([22, 25, 28, 31, 35, 39, 43, 48, 53, 59, 65, 72, 80])
        .collect();
    assert_eq!(solves, expect);
    assert!(lines >= 1 && lines <= solves.len(), "{lines}");
    let s = g.status();
    assert_eq!(s.headline().starts_with("next: "), !s.good_enough);
}

#[test]
fn noise_free_parallel_views_are_never_good_enough() {
    // The live fake camera's case: the same few fronto-parallel frames over
    // and over, located perfectly. The residuals are ~0, but nothing pins
    // the focal length against the board's distance.
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam = default_camera();
    let mut r = rng(11);
    let spec = PoseSpec {
        distance_m: (0.3, 0.9),
        ..PoseSpec::fronto_parallel(2.0)
    };
    let poses = board_poses(&mut r, &cam, SIZE, &board, &spec, 40).unwrap();
    let views = observe(&mut r, &cam, SIZE, &board, &poses, 0.0);
    let mut g = Guide::new(board, SIZE, GuideOptions::default());
    for (i, v) in views.into_iter().enumerate() {
        assert!(g.add(&format!("v{i}"), v));
    }
    let s = g.status();
    let text = s.render();
    // The figure itself is honest too (the covariance's sigma floor):
    // tens of pixels, not 0.00.
    assert!(s.uncertainty.as_ref().unwrap().p90_px > 1.0, "{text}");
    assert!(!s.good_enough, "{text}");
    assert!(text.contains("the views are nearly parallel"), "{text}");
    assert!(s.headline().starts_with("next: "), "{text}");
}

#[test]
fn the_selector_takes_a_view_once_and_new_places_again() {
    let board = Board::new(9, 6, 0.03).unwrap();
    let cam = default_camera();
    let mut r = rng(13);
    let poses = board_poses(&mut r, &cam, SIZE, &board, &PoseSpec::default(), 6).unwrap();
    let views = observe(&mut r, &cam, SIZE, &board, &poses, 0.1);
    let mut sel = ViewSelector::new(0.2);
    assert!(sel.offer(&views[0], 9, 6, SIZE));
    // The same view again, a tenth of a pixel off: a copy.
    let jittered: Vec<_> = views[0]
        .iter()
        .map(|c| c.map(|p| p + Vector2::new(0.1, -0.1)))
        .collect();
    assert!(!sel.offer(&jittered, 9, 6, SIZE));
    // The sweep's other poses are elsewhere in the image.
    let taken = views[1..]
        .iter()
        .filter(|v| sel.offer(v, 9, 6, SIZE))
        .count();
    assert!(taken >= 4, "{taken} of 5 other poses taken");
    // A partial view is measured by what is seen; no corner: never taken.
    let mut partial = views[0].clone();
    for c in partial.iter_mut().skip(20) {
        *c = None;
    }
    assert!(sel.offer(&partial, 9, 6, SIZE));
    assert!(!sel.offer(&vec![None; 54], 9, 6, SIZE));
    // Off, every view is taken.
    let mut all = ViewSelector::new(0.0);
    assert!(all.offer(&views[0], 9, 6, SIZE) && all.offer(&views[0], 9, 6, SIZE));
}

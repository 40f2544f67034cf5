//! Intrinsics from the rig views of simulated sessions: fx error versus the
//! in-place turns made at each waypoint (20 seeds each). The paper's recipe
//! (no turns, 10 near-fronto-parallel views) is ill-conditioned; oblique
//! views from turns fix it.
use rigcal_math::calibrate::{calibrate, CalibrationOptions, ViewObservation};
use rigcal_math::extrinsics::ExtrinsicView;
use rigcal_math::synth::{self, SessionSpec};
use rigcal_math::Board;

fn main() {
    let board = Board::new(9, 6, 0.03).unwrap();
    for turns in [
        vec![],
        vec![-15.0, 15.0],
        vec![-20.0, 20.0],
        vec![-25.0, 25.0],
        vec![-35.0, 35.0],
        vec![-25.0, -12.0, 12.0, 25.0],
    ] {
        let spec = SessionSpec {
            turns_rad: turns.iter().map(|t: &f64| t.to_radians()).collect(),
            ..SessionSpec::paper_like()
        };
        let mut worst: f64 = 0.0;
        let mut nviews = 0;
        let mut sq = 0.0;
        for seed in 0..20 {
            let s = synth::session(&mut synth::rng(600 + seed), &spec, &board);
            nviews += s.views.len();
            let views: Vec<ViewObservation> =
                s.views.iter().map(ExtrinsicView::observation).collect();
            let cal = calibrate(
                &board,
                spec.image_size,
                &views,
                &CalibrationOptions::default(),
            )
            .unwrap();
            let e = (cal.camera.fx / spec.camera.fx - 1.0).abs();
            worst = worst.max(e);
            sq += e * e;
        }
        println!(
            "turns {turns:?}: {:.1} views, fx error RMS {:.3}% worst {:.3}%",
            nviews as f64 / 20.0,
            (sq / 20.0f64).sqrt() * 100.0,
            worst * 100.0
        );
    }
}

//! Camera-to-base estimators on simulated sessions (corner level). The
//! issue's full figures come from tools/bench's extrinsics_accuracy.

use nalgebra::Isometry3;
use rigcal_math::extrinsics::{
    joint, paper, transform_error, Extrinsic, ExtrinsicError, ExtrinsicView, JointKind, NoiseModel,
};
use rigcal_math::synth::{self, nominal_mount_rotation, SessionSpec};
use rigcal_math::Board;

fn board() -> Board {
    Board::new(9, 6, 0.03).unwrap()
}

/// The paper's method on a session of `spec` (nominal rotation, |z| > 1).
fn run_paper(spec: &SessionSpec, views: &[ExtrinsicView]) -> Result<Extrinsic, ExtrinsicError> {
    paper(
        &spec.camera,
        &board(),
        &spec.rig,
        views,
        &nominal_mount_rotation(),
        1.0,
    )
}

/// Issue 14's sessions: the paper's procedure with +-15 deg turns and
/// 0.25 px corner noise.
fn turned_noisy_spec() -> SessionSpec {
    SessionSpec {
        turns_rad: vec![(-15f64).to_radians(), 15f64.to_radians()],
        noise: NoiseModel {
            corner_px: 0.25,
            ..NoiseModel::default()
        },
        ..SessionSpec::paper_like()
    }
}

/// A joint estimator on a session of `spec`, with the spec's noise model.
fn run_joint(
    kind: JointKind,
    spec: &SessionSpec,
    views: &[ExtrinsicView],
) -> Result<Extrinsic, ExtrinsicError> {
    joint(kind, &spec.camera, &board(), &spec.rig, views, &spec.noise)
}

#[test]
fn noise_free_sessions_recover_the_truth() {
    let base = SessionSpec::paper_like();
    let spec = SessionSpec {
        noise: NoiseModel::exact(),
        depth_noise: Some(0.0),
        base_from_camera: Isometry3::from_parts(
            base.base_from_camera.translation,
            nominal_mount_rotation(),
        ),
        ..base
    };
    let s = synth::session(&mut synth::rng(1), &spec, &board());
    let a = run_paper(&spec, &s.views).unwrap();
    let b = run_joint(JointKind::Se3, &spec, &s.views).unwrap();
    for e in [&a, &b] {
        let (dt, dr) = transform_error(&e.parent_from_child, &spec.base_from_camera);
        assert!(dt.norm() < 1e-6, "{:?}: {dt}", e.method);
        assert!(dr.norm().to_degrees() < 1e-6, "{:?}: {dr}", e.method);
    }
    // A misaligned mount: (b) still recovers it, (a) cannot by construction.
    let spec = SessionSpec {
        noise: NoiseModel::exact(),
        depth_noise: Some(0.0),
        ..SessionSpec::paper_like()
    };
    let s = synth::session(&mut synth::rng(2), &spec, &board());
    let b = run_joint(JointKind::Se3, &spec, &s.views).unwrap();
    let (dt, dr) = transform_error(&b.parent_from_child, &spec.base_from_camera);
    assert!(
        dt.norm() < 1e-6 && dr.norm().to_degrees() < 1e-6,
        "{dt} {dr}"
    );
    let a = run_paper(&spec, &s.views).unwrap();
    let (dt, _) = transform_error(&a.parent_from_child, &spec.base_from_camera);
    assert!(
        dt.norm() > 0.01,
        "the fixed rotation must bias the paper's translation: {dt}"
    );
}

struct Rms {
    t: [f64; 3],
    r: [f64; 3],
    sd_t: [f64; 3],
    sd_r: [f64; 3],
}

fn rms_over(spec: &SessionSpec, kind: JointKind, seeds: u64) -> Rms {
    let mut out = Rms {
        t: [0.0; 3],
        r: [0.0; 3],
        sd_t: [0.0; 3],
        sd_r: [0.0; 3],
    };
    for seed in 0..seeds {
        let s = synth::session(&mut synth::rng(77 + seed), spec, &board());
        let e = run_joint(kind, &spec, &s.views).unwrap();
        let (dt, dr) = transform_error(&e.parent_from_child, &spec.base_from_camera);
        let sd = e.std_dev;
        let sdt = [sd.x_mm.unwrap(), sd.y_mm.unwrap(), sd.z_mm.unwrap()];
        let sdr = [
            sd.roll_deg.unwrap(),
            sd.pitch_deg.unwrap(),
            sd.yaw_deg.unwrap(),
        ];
        for k in 0..3 {
            out.t[k] += (dt[k] * 1e3).powi(2);
            out.r[k] += dr[k].to_degrees().powi(2);
            out.sd_t[k] += sdt[k].powi(2);
            out.sd_r[k] += sdr[k].powi(2);
        }
    }
    let n = seeds as f64;
    for k in 0..3 {
        out.t[k] = (out.t[k] / n).sqrt();
        out.r[k] = (out.r[k] / n).sqrt();
        out.sd_t[k] = (out.sd_t[k] / n).sqrt();
        out.sd_r[k] = (out.sd_r[k] / n).sqrt();
    }
    out
}

#[test]
fn se3_reaches_the_localization_bound_and_says_so() {
    let spec = SessionSpec::paper_like();
    let r = rms_over(&spec, JointKind::Se3, 40);
    assert!(r.t[2] <= 0.3, "z RMS {} mm", r.t[2]);
    assert!(
        r.r[0] <= 0.02 && r.r[1] <= 0.02,
        "roll/pitch RMS {:?} deg",
        r.r
    );
    // x, y and yaw are limited by localization: sigma / sqrt(5 stations).
    assert!(
        (r.sd_t[0] - 10.0 / 5f64.sqrt()).abs() < 0.5,
        "reported x sd {}",
        r.sd_t[0]
    );
    assert!(
        (r.sd_r[2] - 0.5 / 5f64.sqrt()).abs() < 0.03,
        "reported yaw sd {}",
        r.sd_r[2]
    );
    // 40 seeds: an RMS is itself uncertain by about 11%.
    for (e, s) in [
        (r.t[0], r.sd_t[0]),
        (r.t[1], r.sd_t[1]),
        (r.r[2], r.sd_r[2]),
    ] {
        assert!((0.7..1.3).contains(&(e / s)), "RMS {e} vs reported {s}");
    }
}

#[test]
fn relative_odometry_of_in_place_turns_beats_localization_in_x_and_y() {
    let spec = SessionSpec {
        turns_rad: vec![(-35f64).to_radians(), 35f64.to_radians()],
        ..SessionSpec::paper_like()
    };
    let b = rms_over(&spec, JointKind::Se3, 30);
    let d = rms_over(&spec, JointKind::Fused, 30);
    for k in 0..2 {
        assert!(
            d.t[k] * 2.0 < b.t[k],
            "axis {k}: fused {} vs se3 {}",
            d.t[k],
            b.t[k]
        );
        assert!(
            (0.7..1.4).contains(&(d.t[k] / d.sd_t[k])),
            "fused axis {k}: RMS {} vs sd {}",
            d.t[k],
            d.sd_t[k]
        );
    }
}

#[test]
fn bad_views_are_named_and_skipped() {
    let spec = SessionSpec::paper_like();
    let mut s = synth::session(&mut synth::rng(5), &spec, &board());
    s.views[0].map_from_base.x = f64::NAN;
    s.views[1].lift_height_m = 5.0;
    s.views[2].corner_depth_m = None;
    // The board of view 3 is 3 cm away from where the rig says.
    let shift = 40.0;
    for c in s.views[3].corners.iter_mut().flatten() {
        c.y += shift;
    }
    let b = run_joint(JointKind::Se3, &spec, &s.views).unwrap();
    let notes = b.notes.join("\n");
    assert!(
        notes.contains(&s.views[0].name) && notes.contains("not finite"),
        "{notes}"
    );
    assert!(
        notes.contains(&s.views[1].name) && notes.contains("outside the rig's range"),
        "{notes}"
    );
    assert!(
        notes.contains(&s.views[3].name) && notes.contains("inconsistent with the rig"),
        "{notes}"
    );
    let a = run_paper(&spec, &s.views).unwrap();
    assert!(a.notes.join("\n").contains("no depth"), "{:?}", a.notes);

    let few = &s.views[4..5];
    let err = run_joint(JointKind::Se3, &spec, &few).unwrap_err();
    assert!(
        matches!(err, ExtrinsicError::TooFewViews { got: 1, .. }),
        "{err}"
    );
}

/// The paper's intrinsics recipe (10 near-fronto-parallel rig images) is
/// flagged; in-place turns at each waypoint make the board oblique and fix it.
#[test]
fn rig_views_alone_are_flagged_and_turns_fix_the_focal_length() {
    use rigcal_math::calibrate::{
        calibrate, CalibrationOptions, CalibrationWarning, ViewObservation,
    };
    let as_views = |s: &synth::Session| -> Vec<ViewObservation> {
        s.views.iter().map(ExtrinsicView::observation).collect()
    };
    let spec = SessionSpec::paper_like();
    let mut worst_flat: f64 = 0.0;
    let mut sq_turns = 0.0;
    let seeds = 10;
    for seed in 0..seeds {
        let s = synth::session(&mut synth::rng(600 + seed), &spec, &board());
        let cal = calibrate(
            &board(),
            spec.image_size,
            &as_views(&s),
            &CalibrationOptions::default(),
        )
        .unwrap();
        assert!(
            cal.warnings.iter().any(|w| matches!(
                w,
                CalibrationWarning::IllConditionedFocalLength { .. }
                    | CalibrationWarning::NearlyParallelViews { .. }
            )),
            "seed {seed}: {:?}",
            cal.warnings
        );
        worst_flat = worst_flat.max((cal.camera.fx / spec.camera.fx - 1.0).abs());
        // The board must stay in view: with fx = 900 at 1280 px the half
        // field of view is 35 deg, so the turns stay within 25 deg.
        let turned = SessionSpec {
            turns_rad: [-25.0f64, -12.0, 12.0, 25.0]
                .iter()
                .map(|t| t.to_radians())
                .collect(),
            ..spec.clone()
        };
        let s = synth::session(&mut synth::rng(600 + seed), &turned, &board());
        let cal = calibrate(
            &board(),
            spec.image_size,
            &as_views(&s),
            &CalibrationOptions::default(),
        )
        .unwrap();
        sq_turns += (cal.camera.fx / spec.camera.fx - 1.0).powi(2);
    }
    let rms_turns = (sq_turns / seeds as f64).sqrt();
    println!(
        "fx error: rig views only worst {:.2}%, with turns RMS {:.3}%",
        worst_flat * 100.0,
        rms_turns * 100.0
    );
    assert!(
        worst_flat > 0.01,
        "the rig-only recipe should be visibly off: {worst_flat}"
    );
    assert!(rms_turns < 0.005, "with turns: {rms_turns}");
}

/// Issue 14 section 0: on a session with in-place turns of +-15 deg and
/// 0.25 px corners, the intrinsics calibrated from the session's own views
/// are uncertain (cy by about 2 px, i.e. 0.13 deg of pitch). The bundle
/// over intrinsics and mount must carry that into the mount's covariance:
/// every axis' error within 4 sd (the fixed-intrinsics solve is off by
/// about 25 sd in pitch), and the refined fx within 4 sd as well.
#[test]
fn the_bundle_over_intrinsics_and_mount_reports_an_uncertainty_that_covers_its_error() {
    use rigcal_math::calibrate::{calibrate, CalibrationOptions};
    use rigcal_math::extrinsics::joint_bundle;
    let spec = turned_noisy_spec();
    let options = CalibrationOptions::default();
    for seed in [3, 4] {
        let s = synth::session(&mut synth::rng(900 + seed), &spec, &board());
        let views: Vec<_> = s.views.iter().map(ExtrinsicView::observation).collect();
        let cal = calibrate(&board(), spec.image_size, &views, &options).unwrap();
        for kind in [JointKind::Se3, JointKind::Fused] {
            let b = joint_bundle(
                kind,
                &cal.camera,
                &options.fix,
                &board(),
                &spec.rig,
                &s.views,
                &spec.noise,
            )
            .unwrap();
            let e = &b.extrinsic;
            let (dt, dr) = transform_error(&e.parent_from_child, &spec.base_from_camera);
            let sd = e.std_dev;
            let pairs = [
                (dt.x * 1e3, sd.x_mm),
                (dt.y * 1e3, sd.y_mm),
                (dt.z * 1e3, sd.z_mm),
                (dr.x.to_degrees(), sd.roll_deg),
                (dr.y.to_degrees(), sd.pitch_deg),
                (dr.z.to_degrees(), sd.yaw_deg),
            ];
            for (axis, (err, sd)) in ["x", "y", "z", "roll", "pitch", "yaw"].iter().zip(pairs) {
                let sd = sd.unwrap();
                assert!(
                    err.abs() <= 4.0 * sd,
                    "seed {seed} {kind:?} {axis}: error {err} vs sd {sd}"
                );
            }
            let cov = b.intrinsics_covariance.as_ref().unwrap();
            let fx_err = b.camera.fx - spec.camera.fx;
            assert!(
                fx_err.abs() <= 4.0 * cov[(0, 0)].sqrt(),
                "seed {seed} {kind:?}: fx error {fx_err} vs sd {}",
                cov[(0, 0)].sqrt()
            );
            assert!(
                e.notes.iter().any(|n| n.contains("intrinsics")),
                "{:?}",
                e.notes
            );
        }
    }
}

/// Issue 14 section 4: the paper's fixed rotation biases its translation by
/// about the misalignment times the range; with the bias bound folded in,
/// its standard deviations cover its error, and a note says how.
#[test]
fn the_paper_entry_with_its_bias_bound_covers_its_error() {
    use rigcal_math::extrinsics::paper_with_bias_bound;
    let spec = SessionSpec::paper_like();
    for seed in [1, 2] {
        let s = synth::session(&mut synth::rng(950 + seed), &spec, &board());
        let se3 = run_joint(JointKind::Se3, &spec, &s.views).unwrap();
        let plain = run_paper(&spec, &s.views).unwrap();
        let bounded = paper_with_bias_bound(
            &spec.camera,
            &board(),
            &spec.rig,
            &s.views,
            &nominal_mount_rotation(),
            1.0,
            &se3.parent_from_child.rotation,
        )
        .unwrap();
        assert_eq!(plain.parent_from_child, bounded.parent_from_child);
        let (dt, _) = transform_error(&bounded.parent_from_child, &spec.base_from_camera);
        let sd = bounded.std_dev;
        let plain_sd = plain.std_dev;
        for (k, (s, p)) in [
            (sd.x_mm, plain_sd.x_mm),
            (sd.y_mm, plain_sd.y_mm),
            (sd.z_mm, plain_sd.z_mm),
        ]
        .into_iter()
        .enumerate()
        {
            let (s, p) = (s.unwrap(), p.unwrap());
            assert!(s > p, "axis {k}: {s} vs the spread {p}");
            assert!(
                (dt[k] * 1e3).abs() <= 2.0 * s,
                "seed {seed} axis {k}: error {} mm vs sd {s} mm",
                dt[k] * 1e3
            );
        }
        assert!(
            bounded.notes.iter().any(|n| n.contains("bias bound")),
            "{:?}",
            bounded.notes
        );
    }
}

/// Repeated runs of one procedure see each station's board where they saw
/// it before, so a corner error that is a function of the image (a
/// detector's or a lens model's systematic error) repeats with every run
/// instead of averaging down. The bundle must see the repetition in its
/// residuals and widen the covariance by it, so the error stays covered
/// (issue 11: 15 runs left roll 5.7 sd off); white noise must not set it
/// off, so a session of independent errors keeps its covariance.
#[test]
fn views_that_repeat_a_geometry_with_a_systematic_corner_error_widen_the_covariance() {
    use rigcal_math::calibrate::{calibrate, CalibrationOptions};
    use rigcal_math::extrinsics::joint_bundle;
    let spec = SessionSpec {
        turns_rad: vec![(-15f64).to_radians(), 15f64.to_radians()],
        runs: 4,
        noise: NoiseModel {
            corner_px: 0.0,
            ..NoiseModel::default()
        },
        ..SessionSpec::paper_like()
    };
    let start = NoiseModel {
        corner_px: 0.1,
        ..spec.noise
    };
    let options = CalibrationOptions::default();
    let mut worst = [0.0f64; 2];
    for seed in 0..3u64 {
        let s = synth::session(&mut synth::rng(1300 + seed), &spec, &board());
        let mut rng = synth::rng(77 + seed);
        for (k, systematic) in [0.0, 0.12].into_iter().enumerate() {
            let mut views = s.views.clone();
            for v in &mut views {
                // The station's geometry: the view's name without its run.
                let geometry = v.name.split_once('_').map_or("", |(_, g)| g).to_string();
                for (ci, c) in v.corners.iter_mut().enumerate() {
                    let Some(c) = c else { continue };
                    // An error fixed by the geometry and the corner (the
                    // same in every run's view of that station), plus
                    // white noise.
                    let mut g = synth::rng(
                        geometry
                            .bytes()
                            .fold(ci as u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64)),
                    );
                    *c += nalgebra::Vector2::new(
                        systematic * synth::standard_normal(&mut g)
                            + 0.04 * synth::standard_normal(&mut rng),
                        systematic * synth::standard_normal(&mut g)
                            + 0.04 * synth::standard_normal(&mut rng),
                    );
                }
            }
            let obs: Vec<_> = views.iter().map(ExtrinsicView::observation).collect();
            let cal = calibrate(&board(), spec.image_size, &obs, &options).unwrap();
            let b = joint_bundle(
                JointKind::Se3,
                &cal.camera,
                &options.fix,
                &board(),
                &spec.rig,
                &views,
                &start,
            )
            .unwrap();
            let e = &b.extrinsic;
            let note = e.notes.iter().find(|n| n.contains("repeat the geometry"));
            let ratios = e.error_over_sd(&spec.base_from_camera);
            assert!(ratios.iter().all(|r| r.is_finite()), "{ratios:?}");
            if seed == 0 {
                // One search of the views' corners, made before and handed
                // to both solves, gives what each solve's own search gives.
                let corners: Vec<&[Option<nalgebra::Vector2<f64>>]> =
                    views.iter().map(|v| v.corners.as_slice()).collect();
                let pairs = rigcal_math::repeats::RepeatPairs::find(&corners);
                let cal2 = rigcal_math::calibrate::calibrate_with_repeats(
                    &board(),
                    spec.image_size,
                    &obs,
                    &options,
                    Some(&pairs),
                )
                .unwrap();
                assert_eq!(cal2.covariance, cal.covariance);
                assert_eq!(cal2.repeats, cal.repeats);
                assert_eq!(cal.repeats.is_some(), systematic > 0.0);
                let b2 = rigcal_math::extrinsics::joint_bundle_with_repeats(
                    JointKind::Se3,
                    &cal.camera,
                    &options.fix,
                    &board(),
                    &spec.rig,
                    &views,
                    &start,
                    Some(&pairs),
                )
                .unwrap();
                assert_eq!(b2.extrinsic, b.extrinsic);
            }
            println!("seed {seed} systematic {systematic}: error/sd {ratios:.2?}; {note:?}");
            worst[k] = ratios.iter().fold(worst[k], |w, r| w.max(r.abs()));
            // The repetition is seen where it is there, and only there.
            assert_eq!(note.is_some(), systematic > 0.0, "{:?}", e.notes);
        }
    }
    println!(
        "worst |error|/sd: white {:.2}, systematic {:.2}",
        worst[0], worst[1]
    );
    // Counting every view as independent leaves the systematic case 3.4 sd
    // off on seed 0 (pitch).
    assert!(worst[0] < 3.0, "white: {}", worst[0]);
    assert!(worst[1] < 3.0, "systematic: {}", worst[1]);
}

/// A sound view with noisy corners is not an outlier: one view's PnP pins
/// its board's tilt to about a degree at 0.25 px (centimetres of implied
/// height), so the rig-consistency test allows for what the view alone can
/// tell; a view whose lift height is 5 cm off, or whose board is labelled
/// one row off, is still removed.
#[test]
fn noisy_corners_are_not_outliers_but_a_wrong_height_is() {
    use rigcal_math::calibrate::{calibrate, CalibrationOptions};
    use rigcal_math::extrinsics::joint_bundle;
    let spec = turned_noisy_spec();
    let options = CalibrationOptions::default();
    let cols = board().cols() as usize;
    for seed in 0..6 {
        let mut s = synth::session(&mut synth::rng(900 + seed), &spec, &board());
        let views: Vec<_> = s.views.iter().map(ExtrinsicView::observation).collect();
        let cal = calibrate(&board(), spec.image_size, &views, &options).unwrap();
        let solve = |views: &[ExtrinsicView]| {
            joint_bundle(
                JointKind::Se3,
                &cal.camera,
                &options.fix,
                &board(),
                &spec.rig,
                views,
                &spec.noise,
            )
            .unwrap()
            .extrinsic
            .notes
        };
        let notes = solve(&s.views);
        assert!(
            !notes.iter().any(|n| n.contains("removed")),
            "seed {seed}: {notes:#?}"
        );
        let high = 3 + seed as usize;
        s.views[high].lift_height_m += 0.05;
        // One row off (3 cm up or down the lift axis): every corner takes
        // the label of the one below it. (One column off moves the mount
        // sideways, which the localization's noise hides.)
        let shifted = 12 + seed as usize;
        let c = &mut s.views[shifted].corners;
        let moved: Vec<_> = (0..c.len())
            .map(|i| c.get(i + cols).copied().flatten())
            .collect();
        *c = moved;
        let notes = solve(&s.views).join("\n");
        for v in [high, shifted] {
            assert!(
                notes.contains(&format!("view '{}' removed", s.views[v].name)),
                "seed {seed}, view {v}: {notes}"
            );
        }
    }
}

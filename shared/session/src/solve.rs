//! [`solve`]: the whole session solve, from assembled views to result
//! files: intrinsics per camera, camera-to-camera (stereo) and, with a
//! scene, camera-to-base by every method. Every method that cannot run
//! says why in `skipped` instead of failing the whole result.

use std::collections::BTreeMap;

use rigcal_math::calibrate::misfit::assess_fit_with_repeats;
use rigcal_math::calibrate::{calibrate_with_repeats, CalibrationOptions, ViewObservation};
use rigcal_math::extrinsics::{self, JointKind, Method};
use rigcal_math::repeats::RepeatPairs;
use rigcal_math::stereo::stereo_calibrate;
use rigcal_math::{Board, Camera};
use rigcal_report::calibration::CalibrationFile;
use rigcal_report::extrinsics::{EntryIntrinsics, ExtrinsicEntry, SkippedMethod};

use crate::{Scene, SessionAssembler};

/// Everything a session solve produced.
#[derive(Debug, Clone)]
pub struct SessionResult {
    /// One calibration.json per camera (with its extrinsics entries).
    pub files: BTreeMap<String, CalibrationFile>,
    /// All extrinsics, for the per-run summary.
    pub extrinsics: Vec<ExtrinsicEntry>,
    /// Every method that could not run, and why.
    pub skipped: Vec<SkippedMethod>,
    /// The session's notes (unusable messages, views without context, failures).
    pub notes: Vec<String>,
    /// Cameras whose intrinsics failed, and why (they have no file).
    pub failed: BTreeMap<String, String>,
    /// Where the session happened (summary.json's `scene`): the rig, the
    /// stations the robot stopped at and the board poses; `None` without a
    /// `[scene]` or without views of the reference camera.
    pub scene: Option<SceneSummary>,
}

/// summary.json's `scene`: what a top-down or side view of the session
/// needs, in the `map` frame (metres; `T_a_b` maps b-points into a, 4x4
/// row-major).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SceneSummary {
    /// The camera whose views placed the stations (`camera_<id>`): the one
    /// whose base extrinsics the methods estimate.
    pub reference: String,
    /// The rig's pose on the map.
    pub map_from_rig: [[f64; 4]; 4],
    /// The board: inner corners and square size.
    pub board: BoardSummary,
    /// Every stop of the robot with a view of the reference camera, in
    /// stamp order.
    pub stations: Vec<StationSummary>,
    /// The board's pose on the map at each distinct lift height of those
    /// views (rounded to the millimetre), lowest first.
    pub board_poses: Vec<BoardPose>,
}

/// The board of [`SceneSummary::board`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BoardSummary {
    /// Inner corners per row.
    pub cols: usize,
    /// Inner corners per column.
    pub rows: usize,
    /// Square side, metres.
    pub square_m: f64,
}

/// One stop of the robot ([`SceneSummary::stations`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StationSummary {
    /// The station's index (a stop of the robot; in-place turns are new
    /// stations).
    pub station: usize,
    /// The waypoint it was at.
    pub waypoint: usize,
    /// The measured (localization) base pose: metres on the map floor and
    /// heading in degrees, counter-clockwise from the map's x axis.
    pub map_from_base: PlanarSummary,
    /// Views of the reference camera taken there.
    pub views: usize,
    /// Their lift heights, metres, rounded to the millimetre, distinct,
    /// lowest first.
    pub lift_heights_m: Vec<f64>,
}

/// A planar pose: `x_m`, `y_m` on the map floor, `yaw_deg` about the vertical.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlanarSummary {
    /// Metres along the map's x axis.
    pub x_m: f64,
    /// Metres along the map's y axis.
    pub y_m: f64,
    /// Heading, degrees, counter-clockwise from the map's x axis.
    pub yaw_deg: f64,
}

/// The board on the map at one lift height ([`SceneSummary::board_poses`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BoardPose {
    /// The lift's measured height, metres, rounded to the millimetre.
    pub lift_height_m: f64,
    /// `T_map_board` at that height, from the rig geometry.
    pub map_from_board: [[f64; 4]; 4],
}

/// The distinct heights of `v` to the millimetre (measured heights differ
/// by the lift's noise), lowest first.
fn distinct_sorted(v: Vec<f64>) -> Vec<f64> {
    let mut v: Vec<f64> = v
        .into_iter()
        .map(|h| (h * 1e3).round() / 1e3 + 0.0)
        .collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

impl SceneSummary {
    fn new(
        scene: &Scene,
        reference: &str,
        views: &[rigcal_math::extrinsics::ExtrinsicView],
    ) -> Self {
        let mut stations: Vec<StationSummary> = Vec::new();
        let mut heights = Vec::new();
        for v in views {
            heights.push(v.lift_height_m);
            match stations.iter_mut().find(|s| s.station == v.station) {
                Some(s) => {
                    s.views += 1;
                    s.lift_heights_m.push(v.lift_height_m);
                }
                None => stations.push(StationSummary {
                    station: v.station,
                    waypoint: v.waypoint,
                    map_from_base: PlanarSummary {
                        x_m: v.map_from_base.x,
                        y_m: v.map_from_base.y,
                        yaw_deg: v.map_from_base.yaw.to_degrees(),
                    },
                    views: 1,
                    lift_heights_m: vec![v.lift_height_m],
                }),
            }
        }
        for s in &mut stations {
            s.lift_heights_m = distinct_sorted(std::mem::take(&mut s.lift_heights_m));
        }
        let b = &scene.board;
        Self {
            reference: frame_name(reference),
            map_from_rig: rigcal_report::extrinsics::matrix_of(&scene.rig.map_from_rig),
            board: BoardSummary {
                cols: b.cols(),
                rows: b.rows(),
                square_m: b.square_m(),
            },
            stations,
            board_poses: distinct_sorted(heights)
                .into_iter()
                .map(|h| BoardPose {
                    lift_height_m: h,
                    map_from_board: rigcal_report::extrinsics::matrix_of(
                        &scene.rig.map_from_board(h),
                    ),
                })
                .collect(),
        }
    }
}

impl SessionResult {
    /// The run's summary document (`summary.json`): every extrinsic, every
    /// method that could not run and why, the notes, and (with a scene) the
    /// `scene` the session happened in.
    pub fn summary_json(&self) -> String {
        let mut summary = serde_json::json!({
            "extrinsics": self.extrinsics,
            "extrinsics_skipped": self.skipped,
            "notes": self.notes,
        });
        if let Some(scene) = &self.scene {
            summary["scene"] = serde_json::to_value(scene).expect("a scene always serializes");
        }
        serde_json::to_string_pretty(&summary).expect("a summary always serializes") + "\n"
    }
}

/// `pairs` (the search of `cv.all`) carried to `cv.views`, matched by frame
/// sequence number; `None` when a view is not among `cv.all` with the same
/// corners (then the bundle searches its views itself).
pub(crate) fn extrinsic_view_pairs(
    pairs: &RepeatPairs,
    cv: &crate::CameraViews,
) -> Option<RepeatPairs> {
    let index: BTreeMap<u64, usize> = cv
        .all
        .iter()
        .enumerate()
        .map(|(i, (seq, _))| (*seq, i))
        .collect();
    let keep: Vec<usize> = cv
        .views
        .iter()
        .zip(&cv.frame_seq)
        .map(|(v, seq)| {
            let &i = index.get(seq)?;
            (cv.all[i].1.corners == v.corners).then_some(i)
        })
        .collect::<Option<_>>()?;
    (keep.len() == cv.views.len() && pairs.views() == cv.all.len()).then(|| pairs.subset(&keep))
}

fn frame_name(camera: &str) -> String {
    format!("camera_{camera}")
}

/// The whole solve. `reference` is the camera whose base extrinsic is
/// estimated directly (the first camera if `None`). Without a scene (a desk
/// calibration, the bundled stereo pairs) the camera-to-base methods are
/// listed as skipped and the intrinsics and camera-to-camera still run.
pub fn solve(
    board: &Board,
    scene: Option<&Scene>,
    assembler: &SessionAssembler,
    options: &CalibrationOptions,
    reference: Option<&str>,
) -> SessionResult {
    let mut assembled = assembler.assemble();
    let mut files = BTreeMap::new();
    let mut extrinsics_all = Vec::new();
    let mut skipped = Vec::new();
    let mut notes = assembled.notes.clone();
    // Partial boards the detector could not label alone: labelled from the
    // pose prior (the reference camera's mount is what predicts them).
    if let Some(scene) = scene {
        let hinted = reference.map(str::to_string).or_else(|| {
            assembled
                .cameras
                .iter()
                .find(|(_, cv)| !cv.all.is_empty())
                .map(|(id, _)| id.clone())
        });
        for (id, cv) in assembled.cameras.iter_mut() {
            if Some(id) == hinted.as_ref() {
                crate::hinted::label_partial_views(id, board, scene, cv, options, &mut notes);
            } else if !cv.unlabelled.is_empty() {
                notes.push(format!(
                    "camera {id}: {} partial view(s) the detector could not label alone were not labelled: the pose prior predicts the reference camera's views only",
                    cv.unlabelled.len()
                ));
            }
        }
    }
    let mut failed = BTreeMap::new();
    if scene.is_some() {
        for (camera, n) in &assembled.without_context {
            notes.push(format!(
                "camera {camera}: {n} view(s) had no waypoint, localization or lift height before them; used for the intrinsics only"
            ));
        }
    }
    let mut cameras: BTreeMap<String, Camera> = BTreeMap::new();
    // Which views repeat which, per camera: searched once from the corners
    // (every pair of views), for the intrinsics and both bundles.
    let mut repeat_pairs: BTreeMap<String, RepeatPairs> = BTreeMap::new();
    for (id, cv) in &assembled.cameras {
        if cv.all.is_empty() {
            // Only unlabelled grids came from it.
            continue;
        }
        let views: Vec<ViewObservation> = cv.all.iter().map(|(_, v)| v.clone()).collect();
        let corners: Vec<&[Option<nalgebra::Vector2<f64>>]> =
            views.iter().map(|v| v.corners.as_slice()).collect();
        let pairs = RepeatPairs::find(&corners);
        match calibrate_with_repeats(board, cv.image_size, &views, options, Some(&pairs)) {
            Ok(cal) => {
                let mut f = CalibrationFile::new(&cal, &views, options);
                f.set_model_fit(&assess_fit_with_repeats(
                    board,
                    &views,
                    options,
                    &cal,
                    None,
                    Some(&pairs),
                ));
                f.camera = Some(id.clone());
                cameras.insert(id.clone(), cal.camera);
                files.insert(id.clone(), f);
            }
            Err(e) => {
                let why = format!("camera {id}: intrinsics failed: {e}");
                notes.push(why.clone());
                failed.insert(id.clone(), why);
                for m in [Method::Paper, Method::Se3, Method::Fused, Method::Stereo] {
                    skipped.push(SkippedMethod::new(
                        m,
                        &frame_name(id),
                        format!("no intrinsics: {e}"),
                    ));
                }
            }
        }
        repeat_pairs.insert(id.clone(), pairs);
    }
    let Some(reference) = reference
        .map(str::to_string)
        .or_else(|| cameras.keys().next().cloned())
    else {
        return SessionResult {
            files,
            extrinsics: extrinsics_all,
            skipped,
            notes,
            failed,
            scene: None,
        };
    };
    let scene_summary = scene.and_then(|s| {
        let views = &assembled.cameras.get(&reference)?.views;
        (!views.is_empty()).then(|| SceneSummary::new(s, &reference, views))
    });
    let mut per_camera: BTreeMap<String, Vec<ExtrinsicEntry>> = BTreeMap::new();
    let child = frame_name(&reference);
    if scene.is_none() && cameras.contains_key(&reference) {
        for m in [Method::Paper, Method::Se3, Method::Fused] {
            skipped.push(SkippedMethod::new(
                m,
                &child,
                "no [scene] (rig geometry) configured",
            ));
        }
    }
    if let (Some(scene), Some(camera), Some(cv)) = (
        scene,
        cameras.get(&reference),
        assembled.cameras.get(&reference),
    ) {
        // se3 and fused: one bundle over the intrinsics (from the
        // intrinsics-only calibration, with its free parameters), the mount,
        // the station poses and the lift heights, so the mount's covariance
        // carries the intrinsics' uncertainty.
        let mut joint_entries = Vec::new();
        let mut se3_rotation = None;
        let pairs = repeat_pairs
            .get(&reference)
            .and_then(|p| extrinsic_view_pairs(p, cv));
        for (kind, method) in [
            (JointKind::Se3, Method::Se3),
            (JointKind::Fused, Method::Fused),
        ] {
            match extrinsics::joint_bundle_with_repeats(
                kind,
                camera,
                &options.fix,
                board,
                &scene.rig,
                &cv.views,
                &scene.noise,
                pairs.as_ref(),
            ) {
                Ok(b) => {
                    if kind == JointKind::Se3 {
                        se3_rotation = Some(b.extrinsic.parent_from_child.rotation);
                    }
                    let mut entry = ExtrinsicEntry::new(&b.extrinsic, "base", &child);
                    entry.intrinsics = Some(EntryIntrinsics::new(
                        &b.camera,
                        b.intrinsics_covariance.as_ref(),
                    ));
                    joint_entries.push(entry);
                }
                Err(e) => skipped.push(SkippedMethod::new(method, &child, e.to_string())),
            }
        }
        // The paper's method, its standard deviations covering the bias of
        // its fixed rotation (bounded with se3's rotation) where se3 ran.
        match scene.nominal_rotation {
            Some(nominal) => {
                let paper = match &se3_rotation {
                    Some(r) => extrinsics::paper_with_bias_bound(
                        camera, board, &scene.rig, &cv.views, &nominal, 1.0, r,
                    ),
                    None => extrinsics::paper(camera, board, &scene.rig, &cv.views, &nominal, 1.0)
                        .map(|mut e| {
                            e.notes.push("no se3 estimate to bound the fixed rotation's bias with: the standard deviations are the views' spread only".into());
                            e
                        }),
                };
                match paper {
                    Ok(e) => per_camera
                        .entry(reference.clone())
                        .or_default()
                        .push(ExtrinsicEntry::new(&e, "base", &child)),
                    Err(e) => {
                        skipped.push(SkippedMethod::new(Method::Paper, &child, e.to_string()))
                    }
                }
            }
            None => skipped.push(SkippedMethod::new(
                Method::Paper,
                &child,
                "no [scene] nominal_mount configured",
            )),
        }
        per_camera
            .entry(reference.clone())
            .or_default()
            .extend(joint_entries);
        // Hand-eye from odometry: on planar motion the height is unobservable
        // (said as such); with the height the rig geometry gives (se3's z)
        // it recovers the rest.
        match extrinsics::hand_eye_from_odometry(camera, board, &cv.views, None) {
            Ok(e) => per_camera
                .entry(reference.clone())
                .or_default()
                .push(ExtrinsicEntry::new(&e, "base", &child)),
            Err(e) => {
                let height = per_camera
                    .get(&reference)
                    .and_then(|v| v.iter().find(|x| x.method == "se3"))
                    .map(|x| x.matrix[2][3]);
                let with_prior = height
                    .map(|h| extrinsics::hand_eye_from_odometry(camera, board, &cv.views, Some(h)));
                match with_prior {
                    Some(Ok(mut he)) => {
                        he.notes.insert(0, format!("without a height prior: {e}"));
                        per_camera
                            .entry(reference.clone())
                            .or_default()
                            .push(ExtrinsicEntry::new(&he, "base", &child));
                    }
                    Some(Err(e2)) => skipped.push(SkippedMethod::new(
                        Method::HandEye,
                        &child,
                        format!("{e}; with the rig's height as a prior: {e2}"),
                    )),
                    None => {
                        skipped.push(SkippedMethod::new(Method::HandEye, &child, e.to_string()))
                    }
                }
            }
        }
    }
    // Camera-to-camera: every other camera against the reference, frames
    // paired by sequence number.
    if let Some(ref_views) = assembled.cameras.get(&reference) {
        for (id, cv) in &assembled.cameras {
            if *id == reference {
                continue;
            }
            let child = frame_name(id);
            let mut a = Vec::new();
            let mut b = Vec::new();
            for (seq, view) in &ref_views.all {
                if let Some((_, other)) = cv.all.iter().find(|(s, _)| s == seq) {
                    a.push(view.clone());
                    b.push(other.clone());
                }
            }
            match stereo_calibrate(
                board,
                [ref_views.image_size, cv.image_size],
                [&a, &b],
                options,
            ) {
                Ok(s) => {
                    let entry = ExtrinsicEntry::new(&s.extrinsic, &frame_name(&reference), &child);
                    per_camera.entry(id.clone()).or_default().push(entry);
                }
                Err(e) => skipped.push(SkippedMethod::new(Method::Stereo, &child, e.to_string())),
            }
        }
    }
    for (id, entries) in per_camera {
        extrinsics_all.extend(entries.iter().cloned());
        if let Some(f) = files.get_mut(&id) {
            f.extrinsics = entries;
        }
    }
    for f in files.values_mut() {
        let child = frame_name(f.camera.as_deref().unwrap_or(""));
        f.extrinsics_skipped = skipped
            .iter()
            .filter(|s| s.child == child)
            .cloned()
            .collect();
    }
    SessionResult {
        files,
        extrinsics: extrinsics_all,
        skipped,
        notes,
        failed,
        scene: scene_summary,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Event;
    use rigcal_math::extrinsics;

    #[test]
    fn the_search_of_all_views_carries_to_the_extrinsic_views_by_frame() {
        let board = Board::new(9, 6, 0.03).unwrap();
        let spec = rigcal_math::synth::SessionSpec {
            runs: 2,
            ..rigcal_math::synth::SessionSpec::paper_like()
        };
        let s = rigcal_math::synth::session(&mut rigcal_math::synth::rng(5), &spec, &board);
        // Every view among all; every other one with robot context too.
        let mut cv = crate::CameraViews::default();
        for (i, v) in s.views.iter().enumerate() {
            cv.all.push((10 + i as u64, v.observation()));
            if i % 2 == 0 {
                cv.views.push(v.clone());
                cv.frame_seq.push(10 + i as u64);
            }
        }
        let corners: Vec<&[Option<nalgebra::Vector2<f64>>]> =
            cv.all.iter().map(|(_, v)| v.corners.as_slice()).collect();
        let pairs = RepeatPairs::find(&corners);
        let carried = extrinsic_view_pairs(&pairs, &cv).unwrap();
        let kept: Vec<&[Option<nalgebra::Vector2<f64>>]> =
            cv.views.iter().map(|v| v.corners.as_slice()).collect();
        assert_eq!(carried, RepeatPairs::find(&kept));
        // A view whose corners are not its frame's among all: no carrying.
        cv.views[1].corners[0] = None;
        assert!(extrinsic_view_pairs(&pairs, &cv).is_none());
        // Nor a search of other views.
        cv.views[1].corners = cv.all[2].1.corners.clone();
        assert!(extrinsic_view_pairs(&pairs, &cv).is_some());
        assert!(extrinsic_view_pairs(&RepeatPairs::find(&corners[1..]), &cv).is_none());
    }
    #[test]
    fn a_simulated_session_solves_end_to_end() {
        let spec = rigcal_math::synth::SessionSpec::paper_like();
        let board = Board::new(9, 6, 0.03).unwrap();
        let s = rigcal_math::synth::session(&mut rigcal_math::synth::rng(3), &spec, &board);
        let scene = Scene {
            rig: spec.rig,
            nominal_rotation: Some(rigcal_math::synth::nominal_mount_rotation()),
            noise: spec.noise,
            board,
        };
        let mut asm = SessionAssembler::new();
        let mut last_station = usize::MAX;
        // Pushed in reverse: the assembler orders by stamp, not arrival.
        let mut events = Vec::new();
        for (i, v) in s.views.iter().enumerate() {
            let t = 1000 * i as u64;
            if v.station != last_station {
                last_station = v.station;
                events.push((
                    t,
                    Event::GoToWaypoint {
                        waypoint: v.waypoint as u32,
                    },
                ));
                events.push((t, Event::localization(v.map_from_base)));
            }
            events.push((
                t + 1,
                Event::Lift {
                    height_m: v.lift_height_m,
                },
            ));
            events.push((
                t + 2,
                Event::corners("rgb", i as u64, spec.image_size, &v.corners),
            ));
        }
        for (t, e) in events.into_iter().rev() {
            asm.push(t, e);
        }
        let r = solve(
            &scene.board,
            Some(&scene),
            &asm,
            &CalibrationOptions::default(),
            None,
        );
        let f = &r.files["rgb"];
        let methods: Vec<&str> = f.extrinsics.iter().map(|e| e.method.as_str()).collect();
        assert_eq!(methods, ["paper", "se3", "fused"]);
        // se3 and fused say which intrinsics they were solved with; the
        // paper's entry says how its standard deviations cover its bias.
        for e in &f.extrinsics[1..] {
            let i = e.intrinsics.as_ref().expect("the bundle's intrinsics");
            assert!(
                (i.camera_matrix[0][0] - spec.camera.fx).abs() < 20.0,
                "{i:?}"
            );
            assert!(i.std_dev["fx"] > 0.0, "{i:?}");
        }
        assert!(
            f.extrinsics[0]
                .notes
                .iter()
                .any(|n| n.contains("bias bound")),
            "{:?}",
            f.extrinsics[0].notes
        );
        let se3 = f.extrinsics[1].isometry();
        let (dt, _) = extrinsics::transform_error(&se3, &spec.base_from_camera);
        assert!(dt.norm() < 0.03, "{dt}");
    }
}

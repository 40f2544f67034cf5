//! The plots of a robot session (summary.json with a `scene`): top-down and
//! side views of the rig, board poses, stations and cameras on the map, and
//! every method's camera-to-base mount in the base frame with its 1-sigma
//! ellipse.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SMatrix, Vector3};
use plotters::prelude::*;
use rigcal_report::extrinsics::ExtrinsicEntry;

use crate::draw::{arrow, render, short, Area, DrawResult, Plot, SANS};
use crate::input::{isometry, SceneInput, SessionInput};
use crate::ReportHtmlError;

const PLOT_W: u32 = 980;
const PLOT_H: u32 = 640;

/// Methods in the order they are preferred for placing the cameras on the
/// map (the most precise first).
const PLACEMENT_ORDER: [&str; 4] = ["fused", "se3", "paper", "hand_eye"];

/// A fixed colour per method, so every plot and the legend agree.
pub(crate) fn method_colour(method: &str) -> RGBColor {
    match method {
        "paper" => RGBColor(214, 39, 40),
        "se3" => RGBColor(31, 119, 180),
        "fused" => RGBColor(44, 160, 44),
        "hand_eye" => RGBColor(148, 103, 189),
        _ => RGBColor(127, 127, 127),
    }
}

fn waypoint_colour(w: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    C[w % C.len()]
}

/// The session's base mounts (`parent` = `base`, child the reference camera).
fn mounts<'a>(session: &'a SessionInput, scene: &SceneInput) -> Vec<&'a ExtrinsicEntry> {
    session
        .extrinsics
        .iter()
        .filter(|e| e.parent == "base" && e.child == scene.reference)
        .collect()
}

/// Every plot of the session; `plot_dir` is where the PNGs go.
pub(crate) fn plots(session: &SessionInput, plot_dir: &Path) -> Result<Vec<Plot>, ReportHtmlError> {
    let Some(scene) = &session.scene else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    let mounts = mounts(session, scene);
    let placement = PLACEMENT_ORDER
        .iter()
        .find_map(|m| mounts.iter().find(|e| e.method == *m))
        .copied();
    let placed = placement.map_or(
        "no camera-to-base estimate: cameras not drawn".to_string(),
        |e| {
            format!(
                "the {} camera is placed at each station with the `{}` mount",
                scene.reference, e.method
            )
        },
    );
    if !scene.stations.is_empty() || !scene.board_poses.is_empty() {
        let caption = format!(
            "The session on the map, seen from above (metres): the lift rig, the board at each of its {} lift height(s), the {} station(s) the robot stopped at (dot: base origin as localization measured it, line: heading; colour: waypoint) and {placed} (black dot, line: its optical axis).",
            scene.board_poses.len(),
            scene.stations.len()
        );
        let name = "session-scene-top.png";
        let png = render(&plot_dir.join(name), (PLOT_W, PLOT_H), |root| {
            scene_top(root, scene, placement)
        })?;
        out.push(Plot {
            file_name: name.into(),
            title: "Session: top-down view".into(),
            caption,
            png,
            size: (PLOT_W, PLOT_H),
        });
        let caption = format!(
            "The same session from the side (metres): horizontal is the distance from the stations' mean position towards the rig, vertical the height above the floor. The board is drawn at each lift height; {placed}, with a line to the board's centre at each height."
        );
        let name = "session-scene-side.png";
        let png = render(&plot_dir.join(name), (PLOT_W, PLOT_H), |root| {
            scene_side(root, scene, placement)
        })?;
        out.push(Plot {
            file_name: name.into(),
            title: "Session: side view".into(),
            caption,
            png,
            size: (PLOT_W, PLOT_H),
        });
    }
    if !mounts.is_empty() {
        let list = mounts
            .iter()
            .map(|e| {
                let t = [e.matrix[0][3], e.matrix[1][3], e.matrix[2][3]];
                format!(
                    "{} ({:.1}, {:.1}, {:.1}) mm",
                    e.method,
                    t[0] * 1e3,
                    t[1] * 1e3,
                    t[2] * 1e3
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
        for (name, title, axes, what) in [
            (
                "session-mount-top.png",
                "Camera mount in the base frame: top-down",
                (0usize, 1usize),
                "x forward, y left",
            ),
            (
                "session-mount-side.png",
                "Camera mount in the base frame: side",
                (0, 2),
                "x forward, z up",
            ),
        ] {
            let caption = format!(
                "Where each method puts the {} camera's optical centre in the base frame ({what}, millimetres), with its 1-sigma ellipse (from the entry's 6x6 covariance, or its per-axis standard deviations where it has none); estimates that coincide are drawn wider first, so both show. Estimates: {list}.",
                scene.reference
            );
            let png = render(&plot_dir.join(name), (PLOT_W, PLOT_H), |root| {
                mount_view(root, title, &mounts, axes)
            })?;
            out.push(Plot {
                file_name: name.into(),
                title: title.into(),
                caption,
                png,
                size: (PLOT_W, PLOT_H),
            });
        }
    }
    Ok(out)
}

fn board_corners(scene: &SceneInput, map_from_board: &Isometry3<f64>) -> [Point3<f64>; 4] {
    let (w, h) = (
        (scene.board.cols.saturating_sub(1)) as f64 * scene.board.square_m,
        (scene.board.rows.saturating_sub(1)) as f64 * scene.board.square_m,
    );
    [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)].map(|(x, y)| map_from_board * Point3::new(x, y, 0.0))
}

fn station_pose(s: &crate::input::StationInput) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(s.map_from_base.x_m, s.map_from_base.y_m, 0.0),
        Vector3::z() * s.map_from_base.yaw_deg.to_radians(),
    )
}

/// A range around `values` with `margin`, widened to at least `min_span`.
fn span(values: impl Iterator<Item = f64>, margin: f64, min_span: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let (mut lo, mut hi) = (lo - margin, hi + margin);
    if hi - lo < min_span {
        let m = 0.5 * (lo + hi);
        lo = m - 0.5 * min_span;
        hi = m + 0.5 * min_span;
    }
    (lo, hi)
}

/// Widens one of the two ranges so a metre is as long on both axes of a
/// chart `pw x ph` pixels.
fn equal_aspect(x: (f64, f64), y: (f64, f64), pw: f64, ph: f64) -> ((f64, f64), (f64, f64)) {
    let (sx, sy) = ((x.1 - x.0) / pw, (y.1 - y.0) / ph);
    if sx > sy {
        let m = 0.5 * (y.0 + y.1);
        let half = 0.5 * sx * ph;
        (x, (m - half, m + half))
    } else {
        let m = 0.5 * (x.0 + x.1);
        let half = 0.5 * sy * pw;
        ((m - half, m + half), y)
    }
}

fn scene_top(root: &Area, scene: &SceneInput, placement: Option<&ExtrinsicEntry>) -> DrawResult {
    let rig = isometry(&scene.map_from_rig);
    let boards: Vec<(f64, [Point3<f64>; 4])> = scene
        .board_poses
        .iter()
        .map(|b| {
            (
                b.lift_height_m,
                board_corners(scene, &isometry(&b.map_from_board)),
            )
        })
        .collect();
    let base_from_camera = placement.map(|e| isometry(&e.matrix));
    let cameras: Vec<(Point3<f64>, Point3<f64>)> = base_from_camera
        .map(|bc| {
            scene
                .stations
                .iter()
                .map(|s| {
                    let mc = station_pose(s) * bc;
                    (mc * Point3::origin(), mc * Point3::new(0.0, 0.0, 0.15))
                })
                .collect()
        })
        .unwrap_or_default();
    let xs = scene
        .stations
        .iter()
        .map(|s| s.map_from_base.x_m)
        .chain(boards.iter().flat_map(|(_, c)| c.iter().map(|p| p.x)))
        .chain(std::iter::once(rig.translation.x))
        .chain(cameras.iter().map(|c| c.0.x));
    let ys = scene
        .stations
        .iter()
        .map(|s| s.map_from_base.y_m)
        .chain(boards.iter().flat_map(|(_, c)| c.iter().map(|p| p.y)))
        .chain(std::iter::once(rig.translation.y))
        .chain(cameras.iter().map(|c| c.0.y));
    let (x, y) = equal_aspect(
        span(xs, 0.3, 0.5),
        span(ys, 0.3, 0.5),
        (PLOT_W - 100) as f64,
        (PLOT_H - 110) as f64,
    );
    let mut chart = ChartBuilder::on(root)
        .caption("Session on the map, top-down", (SANS, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .x_desc("map x (m)")
        .y_desc("map y (m)")
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| short(*v))
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [
                (rig.translation.x - 0.05, rig.translation.y - 0.05),
                (rig.translation.x + 0.05, rig.translation.y + 0.05),
            ],
            BLACK.stroke_width(2),
        )))?
        .label("lift rig (its origin)")
        .legend(|(x, y)| Rectangle::new([(x + 3, y - 5), (x + 13, y + 5)], BLACK.stroke_width(2)));
    let green = RGBColor(0, 128, 0);
    chart
        .draw_series(boards.iter().map(|(_, c)| {
            PathElement::new(
                c.iter()
                    .chain(std::iter::once(&c[0]))
                    .map(|p| (p.x, p.y))
                    .collect::<Vec<_>>(),
                green.stroke_width(3),
            )
        }))?
        .label("board (at every lift height)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], green.stroke_width(3)));
    let mut waypoints: Vec<usize> = scene.stations.iter().map(|s| s.waypoint).collect();
    waypoints.sort();
    waypoints.dedup();
    for w in waypoints {
        let colour = waypoint_colour(w);
        let stations: Vec<_> = scene.stations.iter().filter(|s| s.waypoint == w).collect();
        for s in &stations {
            let p = station_pose(s);
            let a = (p.translation.x, p.translation.y);
            let tip = p * Point3::new(0.12, 0.0, 0.0);
            for seg in arrow(a, (tip.x, tip.y), 0.03) {
                chart.draw_series(std::iter::once(PathElement::new(
                    seg,
                    colour.stroke_width(2),
                )))?;
            }
        }
        chart
            .draw_series(stations.iter().map(|s| {
                Circle::new(
                    (s.map_from_base.x_m, s.map_from_base.y_m),
                    4,
                    colour.filled(),
                )
            }))?
            .label(format!("waypoint {w}: base origin and heading"))
            .legend(move |(x, y)| Circle::new((x + 8, y), 4, colour.filled()));
    }
    if let Some(e) = placement {
        let orange = BLACK;
        chart.draw_series(cameras.iter().map(|(c, z)| {
            PathElement::new(vec![(c.x, c.y), (z.x, z.y)], orange.stroke_width(1))
        }))?;
        chart
            .draw_series(
                cameras
                    .iter()
                    .map(|(c, _)| Circle::new((c.x, c.y), 3, orange.filled())),
            )?
            .label(format!("{} ({} mount)", scene.reference, e.method))
            .legend(move |(x, y)| Circle::new((x + 8, y), 3, orange.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.3))
        .label_font((SANS, 13))
        .draw()?;
    Ok(())
}

fn scene_side(root: &Area, scene: &SceneInput, placement: Option<&ExtrinsicEntry>) -> DrawResult {
    let rig = isometry(&scene.map_from_rig);
    let n = scene.stations.len().max(1) as f64;
    let origin = Vector3::new(
        scene
            .stations
            .iter()
            .map(|s| s.map_from_base.x_m)
            .sum::<f64>()
            / n,
        scene
            .stations
            .iter()
            .map(|s| s.map_from_base.y_m)
            .sum::<f64>()
            / n,
        0.0,
    );
    let mut dir = Vector3::new(
        rig.translation.x - origin.x,
        rig.translation.y - origin.y,
        0.0,
    );
    if dir.norm() < 1e-6 {
        dir = Vector3::x();
    }
    let dir = dir.normalize();
    let along = |p: &Point3<f64>| (p.coords - origin).dot(&dir);
    let boards: Vec<(f64, [Point3<f64>; 4])> = scene
        .board_poses
        .iter()
        .map(|b| {
            (
                b.lift_height_m,
                board_corners(scene, &isometry(&b.map_from_board)),
            )
        })
        .collect();
    let cameras: Vec<Point3<f64>> = placement
        .map(|e| {
            let bc = isometry(&e.matrix);
            scene
                .stations
                .iter()
                .map(|s| station_pose(s) * bc * Point3::origin())
                .collect()
        })
        .unwrap_or_default();
    let hs = boards
        .iter()
        .flat_map(|(_, c)| c.iter().map(along))
        .chain(
            scene
                .stations
                .iter()
                .map(|s| along(&Point3::new(s.map_from_base.x_m, s.map_from_base.y_m, 0.0))),
        )
        .chain(cameras.iter().map(along))
        .chain(std::iter::once(along(&Point3::from(
            rig.translation.vector,
        ))));
    let zs = boards
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.z))
        .chain(cameras.iter().map(|c| c.z))
        .chain([0.0]);
    let (x, y) = equal_aspect(
        span(hs, 0.3, 0.5),
        span(zs, 0.15, 0.5),
        (PLOT_W - 100) as f64,
        (PLOT_H - 110) as f64,
    );
    let mut chart = ChartBuilder::on(root)
        .caption("Session from the side", (SANS, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .x_desc("distance towards the rig (m)")
        .y_desc("height above the floor (m)")
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| short(*v))
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(x.0, 0.0), (x.1, 0.0)],
        BLACK.mix(0.6).stroke_width(2),
    )))?;
    let green = RGBColor(0, 128, 0);
    for (h, c) in &boards {
        let a: Vec<f64> = c.iter().map(along).collect();
        let z: Vec<f64> = c.iter().map(|p| p.z).collect();
        let (a0, a1) = (
            a.iter().cloned().fold(f64::INFINITY, f64::min),
            a.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        );
        let (z0, z1) = (
            z.iter().cloned().fold(f64::INFINITY, f64::min),
            z.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        );
        chart.draw_series(std::iter::once(Rectangle::new(
            [(a0 - 0.005, z0), (a1 + 0.005, z1)],
            green.mix(0.5).filled(),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("lift {:.2} m", h),
            (a1 + 0.02, z1),
            (SANS, 13),
        )))?;
    }
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (0.0, 0.0)],
            green.filled(),
        )))?
        .label("board at each lift height")
        .legend(move |(x, y)| Rectangle::new([(x + 3, y - 5), (x + 13, y + 5)], green.filled()));
    chart
        .draw_series(scene.stations.iter().map(|s| {
            let a = along(&Point3::new(s.map_from_base.x_m, s.map_from_base.y_m, 0.0));
            Circle::new((a, 0.0), 4, waypoint_colour(s.waypoint).filled())
        }))?
        .label("base origin at each station (colour: waypoint)")
        .legend(|(x, y)| Circle::new((x + 8, y), 4, waypoint_colour(0).filled()));
    if let Some(e) = placement {
        let orange = BLACK;
        for c in &cameras {
            for (_, b) in &boards {
                let centre = Point3::from((b[0].coords + b[2].coords) * 0.5);
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(along(c), c.z), (along(&centre), centre.z)],
                    orange.mix(0.15).stroke_width(1),
                )))?;
            }
        }
        chart
            .draw_series(
                cameras
                    .iter()
                    .map(|c| Circle::new((along(c), c.z), 3, orange.filled())),
            )?
            .label(format!("{} ({} mount)", scene.reference, e.method))
            .legend(move |(x, y)| Circle::new((x + 8, y), 3, orange.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.3))
        .label_font((SANS, 13))
        .draw()?;
    Ok(())
}

/// The covariance (m^2) of an entry's translation, from its 6x6 covariance
/// in the left-perturbation tangent `[dw, dt]`: `t' = exp(dw) t + dt`, so
/// `d t' = -[t]x dw + dt`; else the diagonal of its standard deviations.
pub(crate) fn position_covariance(e: &ExtrinsicEntry) -> Option<Matrix3<f64>> {
    let t = Vector3::new(e.matrix[0][3], e.matrix[1][3], e.matrix[2][3]);
    if let Some(c) = &e.covariance {
        if c.len() == 6 && c.iter().all(|r| r.len() == 6) {
            let cov = Matrix6::from_fn(|r, k| c[r][k]);
            let mut j = SMatrix::<f64, 3, 6>::zeros();
            j.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(-t.cross_matrix()));
            j.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&Matrix3::identity());
            let p = j * cov * j.transpose();
            if p.iter().all(|v| v.is_finite()) {
                return Some(p);
            }
        }
    }
    let s = &e.std_dev;
    match (s.x_mm, s.y_mm, s.z_mm) {
        (Some(x), Some(y), Some(z)) => Some(Matrix3::from_diagonal(
            &Vector3::new(x, y, z).map(|v| (v * 1e-3).powi(2)),
        )),
        _ => None,
    }
}

/// Points of the 1-sigma ellipse of a 2x2 covariance around `c`.
fn ellipse(c: (f64, f64), cov: [[f64; 2]; 2]) -> Vec<(f64, f64)> {
    let m = nalgebra::Matrix2::new(cov[0][0], cov[0][1], cov[1][0], cov[1][1]);
    let eig = m.symmetric_eigen();
    (0..=72)
        .map(|i| {
            let a = i as f64 / 72.0 * std::f64::consts::TAU;
            let v = eig.eigenvectors.column(0) * eig.eigenvalues[0].max(0.0).sqrt() * a.cos()
                + eig.eigenvectors.column(1) * eig.eigenvalues[1].max(0.0).sqrt() * a.sin();
            (c.0 + v[0], c.1 + v[1])
        })
        .collect()
}

fn mount_view(
    root: &Area,
    title: &str,
    mounts: &[&ExtrinsicEntry],
    (i, j): (usize, usize),
) -> DrawResult {
    let axis_name = ["x (mm, forward)", "y (mm, left)", "z (mm, up)"];
    let pts: Vec<(f64, f64, Option<Matrix3<f64>>)> = mounts
        .iter()
        .map(|e| {
            (
                e.matrix[i][3] * 1e3,
                e.matrix[j][3] * 1e3,
                position_covariance(e).map(|c| c * 1e6),
            )
        })
        .collect();
    let reach = |k: usize, p: &(f64, f64, Option<Matrix3<f64>>)| {
        let sd = p.2.map_or(0.0, |c| c[(k, k)].max(0.0).sqrt());
        // Ellipses wider than half a metre would hide the others.
        sd.min(500.0)
    };
    let xs = pts.iter().flat_map(|p| {
        let r = reach(i, p);
        [p.0 - r, p.0 + r]
    });
    let ys = pts.iter().flat_map(|p| {
        let r = reach(j, p);
        [p.1 - r, p.1 + r]
    });
    let (x, y) = equal_aspect(
        span(xs, 3.0, 10.0),
        span(ys, 3.0, 10.0),
        (PLOT_W - 100) as f64,
        (PLOT_H - 110) as f64,
    );
    let mut chart = ChartBuilder::on(root)
        .caption(title, (SANS, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .x_desc(axis_name[i])
        .y_desc(axis_name[j])
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| short(*v))
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    for (k, (e, p)) in mounts.iter().zip(&pts).enumerate() {
        let colour = method_colour(&e.method);
        // Earlier methods wider, so coinciding estimates (fused is se3
        // without turns) both show.
        let width = 2 + 2 * (mounts.len() - 1 - k) as u32;
        let sd = p.2.map(|c| {
            let cov = [[c[(i, i)], c[(i, j)]], [c[(j, i)], c[(j, j)]]];
            (cov, c[(i, i)].max(0.0).sqrt(), c[(j, j)].max(0.0).sqrt())
        });
        if let Some((cov, _, _)) = sd {
            chart.draw_series(std::iter::once(PathElement::new(
                ellipse((p.0, p.1), cov),
                colour.stroke_width(width),
            )))?;
        }
        chart
            .draw_series(std::iter::once(Cross::new(
                (p.0, p.1),
                4 + 2 * width as i32,
                colour.stroke_width(width),
            )))?
            .label(match sd {
                Some((_, a, b)) => format!("{}: sd {:.1} x {:.1} mm", e.method, a, b),
                None => format!("{}: no uncertainty given", e.method),
            })
            .legend(move |(x, y)| Cross::new((x + 8, y), 5, colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.3))
        .label_font((SANS, 14))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_report::extrinsics::StdDevEntry;

    #[test]
    fn position_covariance_carries_the_rotation_through_the_lever_arm() {
        // A pure rotation uncertainty about z of 0.01 rad at t = (1, 0, 0)
        // moves the point 10 mm along y, nowhere else.
        let mut c = vec![vec![0.0; 6]; 6];
        c[2][2] = 1e-4;
        let e = ExtrinsicEntry {
            parent: "base".into(),
            child: "camera_rgb".into(),
            method: "se3".into(),
            matrix: [
                [1.0, 0.0, 0.0, 1.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            std_dev: StdDevEntry {
                x_mm: None,
                y_mm: None,
                z_mm: None,
                roll_deg: None,
                pitch_deg: None,
                yaw_deg: None,
            },
            covariance: Some(c),
            notes: vec![],
            intrinsics: None,
        };
        let p = position_covariance(&e).unwrap();
        assert!((p[(1, 1)].sqrt() - 0.01).abs() < 1e-12, "{p}");
        assert!(p[(0, 0)].abs() < 1e-15 && p[(2, 2)].abs() < 1e-15, "{p}");
    }
}

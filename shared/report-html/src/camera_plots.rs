//! The plots of one camera: residual vectors, per-view RMS, residual
//! histogram, corner coverage, projection uncertainty and distortion field.
//! A plot without data (no residuals in the file, a singular covariance) is
//! left out; the camera's notes say why.

use std::path::Path;

use nalgebra::Vector2;
use plotters::prelude::*;
use rigcal_math::calibrate::projection_uncertainty_px;

use crate::draw::{
    arrow, colour_bar, image_chart, render, short, viridis, Area, DrawResult, Plot, SANS,
};
use crate::input::CameraResult;
use crate::ReportHtmlError;

/// The projection uncertainty the map outlines, pixels.
pub(crate) const GOOD_UNCERTAINTY_PX: f64 = 0.1;
/// Width of the colour bar beside image-plane plots, pixels.
const BAR_W: u32 = 120;
/// Width of every plot, pixels.
const PLOT_W: u32 = 980;

/// Plot size for an image-plane plot of `[w, h]` with a colour bar.
fn image_plot_size([w, h]: [u32; 2]) -> (u32, u32) {
    let inner_w = (PLOT_W - BAR_W - 92) as f64;
    let inner_h = (inner_w * h as f64 / w as f64).clamp(200.0, 900.0);
    (PLOT_W, inner_h as u32 + 112)
}

/// A magnification for people: `50`, `0.5`.
fn times(s: f64) -> String {
    if s >= 1.0 {
        format!("{s:.0}")
    } else {
        short(s)
    }
}

/// `1, 2, 5 x 10^k` at or below `v` (> 0).
fn nice_below(v: f64) -> f64 {
    if !(v > 0.0 && v.is_finite()) {
        return 1.0;
    }
    let e = 10f64.powf(v.log10().floor());
    let m = v / e;
    let n = if m >= 5.0 {
        5.0
    } else if m >= 2.0 {
        2.0
    } else {
        1.0
    };
    n * e
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Every plot of `camera` that has data; `plot_dir` is where the PNGs go
/// (named by errors).
/// What could not be drawn is pushed to `notes`.
pub(crate) fn plots(
    camera: &CameraResult,
    plot_dir: &Path,
    notes: &mut Vec<String>,
) -> Result<Vec<Plot>, ReportHtmlError> {
    let mut out = Vec::new();
    let mut add =
        |name: &str, title: String, caption: String, size, draw: &dyn Fn(&Area) -> DrawResult| {
            let png = render(&plot_dir.join(name), size, draw)?;
            out.push(Plot {
                file_name: name.to_string(),
                title,
                caption,
                png,
                size,
            });
            Ok::<(), ReportHtmlError>(())
        };
    let id = &camera.id;
    let residuals: Vec<([f64; 2], [f64; 2])> = camera
        .residuals
        .iter()
        .flat_map(|v| v.corners.iter().map(|c| (c.1, c.2)))
        .filter(|(p, d)| p.iter().chain(d).all(|x| x.is_finite()))
        .collect();
    if !residuals.is_empty() {
        let mut norms: Vec<f64> = residuals.iter().map(|(_, d)| d[0].hypot(d[1])).collect();
        norms.sort_by(f64::total_cmp);
        let p99 = percentile(&norms, 0.99).max(1e-6);
        let scale = nice_below(0.08 * camera.image_size[0] as f64 / p99);
        let reference_px = nice_below(p99);
        let caption = format!(
            "Every used corner's residual (observed minus projected position), {} corners of {} views, drawn from where the corner was seen and magnified {}x; the black arrow at the top right is a {} px residual at the same scale. Random directions are noise; a pattern (a swirl, all outwards at the edges, one region pointing one way) means the model or the corners are off there.",
            residuals.len(),
            camera.residuals.len(),
            times(scale),
            short(reference_px)
        );
        let size = image_plot_size(camera.image_size);
        add(
            "residuals.png",
            format!("{id}: residual vectors"),
            caption,
            size,
            &|root| residual_vectors(root, camera, &residuals, scale, reference_px),
        )?;
        let caption = match camera.residual_sigma_px {
            Some(s) if s > 0.0 => format!(
                "Histogram of the {} residual lengths (pixels). The red curve is the Rayleigh density a Gaussian corner noise of {:.3} px per coordinate (the solver's residual sigma) would give, scaled to the same count: bars far above it on the right are outliers, a histogram wider than the curve means more noise than the covariance assumes.",
                norms.len(),
                s
            ),
            _ => format!(
                "Histogram of the {} residual lengths (pixels); the file has no residual sigma to compare with.",
                norms.len()
            ),
        };
        add(
            "histogram.png",
            format!("{id}: residual histogram"),
            caption,
            (PLOT_W, 520),
            &|root| histogram(root, &norms, camera.residual_sigma_px),
        )?;
        let (cols, rows) = coverage_grid(camera.image_size);
        let caption = format!(
            "How many used corners fell in each of {cols} x {rows} cells of the sensor, over all used views. White cells saw no corner: there the calibration is an extrapolation, and more views with the board there would help most."
        );
        add(
            "coverage.png",
            format!("{id}: corner coverage"),
            caption,
            image_plot_size(camera.image_size),
            &|root| coverage(root, camera, &residuals),
        )?;
    }
    if !camera.views.is_empty() {
        let removed = camera.views.iter().filter(|v| !v.used).count();
        let caption = format!(
            "RMS reprojection error of each of the {} input views, in input order (blue: used). A red triangle marks each of the {} view(s) not used, with a red bar at its RMS when it was removed as an outlier (none for a view that never entered the solve; the list of removed views says why). The dashed line is the overall RMS.",
            camera.views.len(),
            removed
        );
        add(
            "view_rms.png",
            format!("{id}: RMS per view"),
            caption,
            (PLOT_W, 480),
            &|root| view_rms(root, camera),
        )?;
    }
    if let (Some(cam), Some(cov)) = (&camera.camera, &camera.covariance) {
        if !cov.iter().all(|x| x.is_finite()) {
            notes.push(format!(
                "{}: the covariance is singular (infinite): no projection-uncertainty map",
                camera.dir.join(crate::CALIBRATION_FILE).display()
            ));
        } else {
            let grid = uncertainty_grid(cam, cov, camera.image_size);
            if grid.values.iter().any(|v| v.is_some()) {
                let vals: Vec<f64> = grid.values.iter().flatten().copied().collect();
                let below = vals.iter().filter(|v| **v < GOOD_UNCERTAINTY_PX).count();
                let centre = projection_uncertainty_px(cam, cov, &Vector2::new(cam.cx, cam.cy));
                let caption = format!(
                    "1-sigma uncertainty of where a fixed viewing ray lands in the image (pixels, worst direction), from the intrinsics covariance through the {} model's Jacobian (J Sigma J^T); pose and corner noise are not included. {} At the principal point: {} px; worst: {} px.",
                    camera.model,
                    if below == 0 {
                        format!("Nowhere is it below {GOOD_UNCERTAINTY_PX} px, so there is no red outline; the white outline encloses the area below 1 px.")
                    } else {
                        format!("Inside the red outline it is below {GOOD_UNCERTAINTY_PX} px ({:.0}% of the image), inside the white one below 1 px.", 100.0 * below as f64 / vals.len() as f64)
                    },
                    centre.map_or("-".into(), |c| format!("{c:.3}")),
                    format_args!("{:.3}", vals.iter().cloned().fold(0.0, f64::max))
                );
                add(
                    "uncertainty.png",
                    format!("{id}: projection uncertainty"),
                    caption,
                    image_plot_size(camera.image_size),
                    &|root| uncertainty(root, camera, &grid),
                )?;
            }
        }
    }
    if let Some(cam) = &camera.camera {
        let field = distortion_field(cam, camera.image_size, 64, 48);
        if field.iter().any(|v| v.is_some()) {
            let max = field
                .iter()
                .flatten()
                .map(|d| d[0].hypot(d[1]))
                .fold(0.0, f64::max);
            let arrow_scale = arrow_scale(max, camera.image_size);
            let caption = format!(
                "How far the lens moves each pixel from where an ideal pinhole camera with the same fx, fy, cx, cy would image the same ray (pixels): colour is the distance, arrows go from the pinhole position to the actual one{}. Largest: {:.1} px.",
                if arrow_scale == 1.0 {
                    " (true length)".to_string()
                } else {
                    format!(", drawn at {}x their length", times(arrow_scale))
                },
                max
            );
            add(
                "distortion.png",
                format!("{id}: distortion field"),
                caption,
                image_plot_size(camera.image_size),
                &|root| distortion(root, camera, cam, &field, max, arrow_scale),
            )?;
        }
    }
    let pair = crate::before_after::before_after(camera, &plot_dir.join("undistortion.png"), notes);
    out.extend(pair);
    Ok(out)
}

fn residual_vectors(
    root: &Area,
    camera: &CameraResult,
    residuals: &[([f64; 2], [f64; 2])],
    scale: f64,
    reference_px: f64,
) -> DrawResult {
    let (main, _) = root.split_horizontally(PLOT_W - BAR_W);
    let (mut chart, plane) = image_chart(
        &main,
        &format!("Residual vectors, magnified {}x", times(scale)),
        camera.image_size,
    )?;
    let colour = RGBColor(31, 90, 180);
    chart.draw_series(residuals.iter().map(|(p, d)| {
        let a = plane.at(p[0], p[1]);
        let b = plane.at(p[0] + scale * d[0], p[1] + scale * d[1]);
        PathElement::new(vec![a, b], colour.mix(0.75).stroke_width(1))
    }))?;
    chart.draw_series(
        residuals
            .iter()
            .map(|(p, _)| Circle::new(plane.at(p[0], p[1]), 1, colour.filled())),
    )?;
    let [w, _] = camera.image_size;
    let len = scale * reference_px;
    let y = plane.at(0.0, 0.04 * camera.image_size[1] as f64).1;
    let x0 = w as f64 * 0.80;
    let x1 = x0 + len;
    for seg in arrow((x0, y), (x1, y), len.min(w as f64 * 0.015)) {
        chart.draw_series(std::iter::once(PathElement::new(
            seg,
            BLACK.stroke_width(2),
        )))?;
    }
    chart.draw_series(std::iter::once(Text::new(
        format!("= {} px residual", short(reference_px)),
        (
            x1 + 0.01 * w as f64,
            y + 0.015 * camera.image_size[1] as f64,
        ),
        (SANS, 14),
    )))?;
    Ok(())
}

fn histogram(root: &Area, norms: &[f64], sigma: Option<f64>) -> DrawResult {
    let p995 = percentile(norms, 0.995);
    let top = match sigma {
        Some(s) if s > 0.0 => p995.max(4.0 * s),
        _ => p995,
    }
    .max(1e-3);
    let bins = 40usize;
    let bw = top / bins as f64;
    let mut counts = vec![0usize; bins];
    let mut over = 0;
    for &r in norms {
        let i = (r / bw) as usize;
        if i < bins {
            counts[i] += 1;
        } else {
            over += 1;
        }
    }
    let n = norms.len() as f64;
    let expected = |r: f64, s: f64| n * bw * r / (s * s) * (-r * r / (2.0 * s * s)).exp();
    let mut ymax = *counts.iter().max().unwrap_or(&1) as f64;
    if let Some(s) = sigma.filter(|s| *s > 0.0) {
        ymax = ymax.max(expected(s, s));
    }
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Residual lengths against the expected distribution",
            (SANS, 20),
        )
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..top, 0.0..ymax * 1.08)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .x_desc("residual length |observed - projected| (pixels)")
        .y_desc("corners per bin")
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, c)| {
            Rectangle::new(
                [(i as f64 * bw, 0.0), ((i as f64 + 1.0) * bw, *c as f64)],
                RGBColor(31, 90, 180).mix(0.7).filled(),
            )
        }))?
        .label(format!(
            "observed ({} corners{})",
            norms.len(),
            if over > 0 {
                format!(", {over} beyond {} px not shown", short(top))
            } else {
                String::new()
            }
        ))
        .legend(|(x, y)| {
            Rectangle::new(
                [(x, y - 5), (x + 16, y + 5)],
                RGBColor(31, 90, 180).filled(),
            )
        });
    if let Some(s) = sigma.filter(|s| *s > 0.0) {
        chart
            .draw_series(LineSeries::new(
                (0..=200).map(|i| {
                    let r = top * i as f64 / 200.0;
                    (r, expected(r, s))
                }),
                RED.stroke_width(2),
            ))?
            .label(format!(
                "Rayleigh, sigma = {s:.3} px per coordinate (solver)"
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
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

fn coverage_grid([w, h]: [u32; 2]) -> (usize, usize) {
    let cols = 32usize;
    let rows = ((cols as f64 * h as f64 / w as f64).round() as usize).clamp(4, 64);
    (cols, rows)
}

fn coverage(root: &Area, camera: &CameraResult, residuals: &[([f64; 2], [f64; 2])]) -> DrawResult {
    let [w, h] = camera.image_size;
    let (cols, rows) = coverage_grid(camera.image_size);
    let (cw, ch) = (w as f64 / cols as f64, h as f64 / rows as f64);
    let mut counts = vec![0usize; cols * rows];
    for (p, _) in residuals {
        // OpenCV convention: pixel centres at integers, the image spans
        // -0.5 .. w - 0.5.
        let c = ((p[0] + 0.5) / cw).floor();
        let r = ((p[1] + 0.5) / ch).floor();
        if c >= 0.0 && r >= 0.0 && (c as usize) < cols && (r as usize) < rows {
            counts[r as usize * cols + c as usize] += 1;
        }
    }
    let max = *counts.iter().max().unwrap_or(&1) as f64;
    let (main, bar) = root.split_horizontally(PLOT_W - BAR_W);
    let (mut chart, plane) =
        image_chart(&main, "Corners per cell of the sensor", camera.image_size)?;
    chart.draw_series(
        counts
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(i, n)| {
                let (c, r) = ((i % cols) as f64, (i / cols) as f64);
                Rectangle::new(
                    [
                        plane.at(c * cw, r * ch),
                        plane.at((c + 1.0) * cw, (r + 1.0) * ch),
                    ],
                    viridis(*n as f64 / max).filled(),
                )
            }),
    )?;
    colour_bar(&bar, 0.0, max, "corners per cell", false)?;
    Ok(())
}

/// Projection uncertainty at the centres of a grid of cells over the image.
pub(crate) struct UncertaintyGrid {
    pub cols: usize,
    pub rows: usize,
    /// Row-major, `None` where the pixel cannot be unprojected.
    pub values: Vec<Option<f64>>,
}

pub(crate) fn uncertainty_grid(
    cam: &rigcal_math::Camera,
    cov: &nalgebra::DMatrix<f64>,
    [w, h]: [u32; 2],
) -> UncertaintyGrid {
    let cols = 96usize;
    let rows = ((cols as f64 * h as f64 / w as f64).round() as usize).clamp(8, 192);
    let mut values = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for c in 0..cols {
            let u = (c as f64 + 0.5) * w as f64 / cols as f64 - 0.5;
            let v = (r as f64 + 0.5) * h as f64 / rows as f64 - 0.5;
            values.push(
                projection_uncertainty_px(cam, cov, &Vector2::new(u, v)).filter(|x| x.is_finite()),
            );
        }
    }
    UncertaintyGrid { cols, rows, values }
}

fn uncertainty(root: &Area, camera: &CameraResult, grid: &UncertaintyGrid) -> DrawResult {
    let [w, h] = camera.image_size;
    let (cw, ch) = (w as f64 / grid.cols as f64, h as f64 / grid.rows as f64);
    let vals = || grid.values.iter().flatten().cloned();
    // A log colour scale: the corners are often 100x worse than the centre,
    // and a linear scale would paint the middle one flat colour.
    let hi = vals().fold(0.0, f64::max).max(1e-9).log10();
    let lo = vals()
        .fold(f64::INFINITY, f64::min)
        .max(1e-9)
        .log10()
        .min(hi - 0.5);
    let (main, bar) = root.split_horizontally(PLOT_W - BAR_W);
    let (mut chart, plane) =
        image_chart(&main, "Projection uncertainty, 1 sigma", camera.image_size)?;
    let cell = |c: usize, r: usize| {
        [
            plane.at(c as f64 * cw, r as f64 * ch),
            plane.at((c + 1) as f64 * cw, (r + 1) as f64 * ch),
        ]
    };
    chart.draw_series((0..grid.rows * grid.cols).map(|i| {
        let colour = match grid.values[i] {
            Some(v) => viridis((v.max(1e-9).log10() - lo) / (hi - lo)),
            None => RGBColor(200, 200, 200),
        };
        Rectangle::new(cell(i % grid.cols, i / grid.cols), colour.filled())
    }))?;
    let mut outlined = false;
    for (limit, colour) in [(GOOD_UNCERTAINTY_PX, RED), (1.0, WHITE)] {
        let edges = outline(grid, limit, &plane, cw, ch);
        if edges.is_empty() {
            continue;
        }
        outlined = true;
        chart
            .draw_series(
                edges
                    .into_iter()
                    .map(move |e| PathElement::new(e, colour.stroke_width(3))),
            )?
            .label(format!("below {limit} px inside"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(3))
            });
    }
    if outlined {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(RGBColor(150, 150, 150).mix(0.9))
            .border_style(BLACK.mix(0.3))
            .label_font((SANS, 14))
            .draw()?;
    }
    colour_bar(
        &bar,
        lo,
        hi,
        "uncertainty (pixels, 1 sigma, log scale)",
        true,
    )?;
    Ok(())
}

/// Every cell edge between a cell below `limit` and one that is not (or the
/// image border next to one below), in chart coordinates.
fn outline(
    grid: &UncertaintyGrid,
    limit: f64,
    plane: &crate::draw::ImagePlane,
    cw: f64,
    ch: f64,
) -> Vec<Vec<(f64, f64)>> {
    let below = |c: isize, r: isize| {
        c >= 0
            && r >= 0
            && (c as usize) < grid.cols
            && (r as usize) < grid.rows
            && grid.values[r as usize * grid.cols + c as usize].is_some_and(|v| v < limit)
    };
    let mut edges = Vec::new();
    for r in 0..grid.rows as isize {
        for c in 0..grid.cols as isize {
            if !below(c, r) {
                continue;
            }
            let (x0, x1) = (c as f64 * cw, (c + 1) as f64 * cw);
            let (y0, y1) = (r as f64 * ch, (r + 1) as f64 * ch);
            if !below(c - 1, r) {
                edges.push(vec![plane.at(x0, y0), plane.at(x0, y1)]);
            }
            if !below(c + 1, r) {
                edges.push(vec![plane.at(x1, y0), plane.at(x1, y1)]);
            }
            if !below(c, r - 1) {
                edges.push(vec![plane.at(x0, y0), plane.at(x1, y0)]);
            }
            if !below(c, r + 1) {
                edges.push(vec![plane.at(x0, y1), plane.at(x1, y1)]);
            }
        }
    }
    edges
}

/// Per grid cell centre: actual pixel minus the pinhole pixel of its ray
/// (`None` where the pixel cannot be unprojected).
fn distortion_field(
    cam: &rigcal_math::Camera,
    [w, h]: [u32; 2],
    cols: usize,
    rows: usize,
) -> Vec<Option<[f64; 2]>> {
    let mut out = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for c in 0..cols {
            let u = (c as f64 + 0.5) * w as f64 / cols as f64 - 0.5;
            let v = (r as f64 + 0.5) * h as f64 / rows as f64 - 0.5;
            let d = cam
                .unproject(&Vector2::new(u, v))
                .ok()
                .filter(|ray| ray.z > 1e-9)
                .map(|ray| {
                    let pu = cam.fx * ray.x / ray.z + cam.cx;
                    let pv = cam.fy * ray.y / ray.z + cam.cy;
                    [u - pu, v - pv]
                });
            out.push(d.filter(|d| d[0].is_finite() && d[1].is_finite()));
        }
    }
    out
}

/// The `1, 2, 5 x 10^k` magnification that makes the longest arrow at most
/// about 6% of the width (below 1: arrows are shortened).
fn arrow_scale(max: f64, [w, _]: [u32; 2]) -> f64 {
    if max <= 0.0 {
        return 1.0;
    }
    nice_below(0.06 * w as f64 / max)
}

fn distortion(
    root: &Area,
    camera: &CameraResult,
    cam: &rigcal_math::Camera,
    field: &[Option<[f64; 2]>],
    max: f64,
    arrow_scale: f64,
) -> DrawResult {
    let [w, h] = camera.image_size;
    let (cols, rows) = (64usize, 48usize);
    let (cw, ch) = (w as f64 / cols as f64, h as f64 / rows as f64);
    let (main, bar) = root.split_horizontally(PLOT_W - BAR_W);
    let (mut chart, plane) = image_chart(
        &main,
        "Distortion: actual minus pinhole position",
        camera.image_size,
    )?;
    chart.draw_series(field.iter().enumerate().map(|(i, d)| {
        let (c, r) = ((i % cols) as f64, (i / cols) as f64);
        let colour = match d {
            Some(d) => viridis(d[0].hypot(d[1]) / max.max(1e-9)),
            None => RGBColor(200, 200, 200),
        };
        Rectangle::new(
            [
                plane.at(c * cw, r * ch),
                plane.at((c + 1.0) * cw, (r + 1.0) * ch),
            ],
            colour.filled(),
        )
    }))?;
    // Arrows on every fourth cell.
    for r in (1..rows).step_by(4) {
        for c in (1..cols).step_by(4) {
            let Some(d) = field[r * cols + c] else {
                continue;
            };
            let u = (c as f64 + 0.5) * cw - 0.5;
            let v = (r as f64 + 0.5) * ch - 0.5;
            let a = plane.at(u - arrow_scale * d[0], v - arrow_scale * d[1]);
            let b = plane.at(u, v);
            for seg in arrow(a, b, w as f64 * 0.008) {
                chart.draw_series(std::iter::once(PathElement::new(
                    seg,
                    WHITE.stroke_width(2),
                )))?;
            }
        }
    }
    chart
        .draw_series(std::iter::once(Cross::new(
            plane.at(cam.cx, cam.cy),
            8,
            RED.stroke_width(2),
        )))?
        .label("principal point (cx, cy)")
        .legend(|(x, y)| Cross::new((x + 8, y), 5, RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((SANS, 14))
        .draw()?;
    colour_bar(&bar, 0.0, max, "distortion (pixels)", false)?;
    Ok(())
}

fn view_rms(root: &Area, camera: &CameraResult) -> DrawResult {
    let views = &camera.views;
    let removed_rms = |name: &str| {
        camera
            .removed
            .iter()
            .find(|r| r.view == name && r.corner.is_none())
            .and_then(|r| r.residual_px)
    };
    let ymax = views
        .iter()
        .filter_map(|v| v.rms_px.or_else(|| removed_rms(&v.name)))
        .fold(0.0, f64::max)
        .max(camera.rms_px.unwrap_or(0.0))
        .max(1e-3)
        * 1.15;
    let n = views.len() as f64;
    let mut chart = ChartBuilder::on(root)
        .caption("RMS reprojection error per view", (SANS, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(-0.5..n - 0.5, 0.0..ymax)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .disable_x_mesh()
        .x_desc("view (input order, from 0)")
        .y_desc("RMS (pixels)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| short(*v))
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    let half = 0.4;
    let blue = RGBColor(31, 90, 180);
    chart
        .draw_series(views.iter().enumerate().filter_map(|(i, v)| {
            v.rms_px.filter(|_| v.used).map(|r| {
                Rectangle::new(
                    [(i as f64 - half, 0.0), (i as f64 + half, r)],
                    blue.filled(),
                )
            })
        }))?
        .label("used")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], blue.filled()));
    let removed: Vec<(usize, Option<f64>)> = views
        .iter()
        .enumerate()
        .filter(|(_, v)| !v.used)
        .map(|(i, v)| (i, removed_rms(&v.name)))
        .collect();
    if !removed.is_empty() {
        chart
            .draw_series(removed.iter().filter_map(|(i, r)| {
                r.map(|r| {
                    Rectangle::new(
                        [(*i as f64 - half, 0.0), (*i as f64 + half, r)],
                        RED.filled(),
                    )
                })
            }))?
            .label("removed as an outlier (RMS when removed)")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], RED.filled()));
        chart
            .draw_series(
                removed
                    .iter()
                    .map(|(i, _)| TriangleMarker::new((*i as f64, ymax * 0.03), 7, RED.filled())),
            )?
            .label("not used")
            .legend(|(x, y)| TriangleMarker::new((x + 8, y), 6, RED.filled()));
    }
    if let Some(rms) = camera.rms_px {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(-0.5, rms), (n - 0.5, rms)],
                8,
                5,
                BLACK.stroke_width(1),
            ))?
            .label(format!("overall RMS {rms:.3} px"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(1)));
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

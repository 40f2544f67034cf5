//! Drawing helpers shared by the plots: rendering into an RGB buffer and
//! encoding it as PNG, the compiled-in font, a colour map and its bar, and
//! charts over the image plane (y pointing down, as in the image).

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::ReportHtmlError;

/// The font of every plot (see `fonts/SOURCE.md`).
static FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
/// The family name plots ask for.
pub(crate) const SANS: &str = "sans-serif";

/// A finished plot.
#[derive(Debug, Clone)]
pub(crate) struct Plot {
    /// The PNG's file name (`residuals.png`, ...).
    pub file_name: String,
    /// The heading shown above it.
    pub title: String,
    /// What it shows and how to read it, one paragraph.
    pub caption: String,
    /// The encoded PNG.
    pub png: Vec<u8>,
    /// Width and height in pixels.
    pub size: (u32, u32),
}

pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
pub(crate) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(SANS, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err("the compiled-in font (fonts/DejaVuSans.ttf) does not load".into())
    }
}

/// Draws a `width x height` plot on white and encodes it as PNG; `path` is
/// the file it is for, named by the error.
pub(crate) fn render(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&Area) -> DrawResult,
) -> Result<Vec<u8>, ReportHtmlError> {
    let fail = |message: String| ReportHtmlError::Plot {
        path: path.to_path_buf(),
        message,
    };
    register_font().map_err(fail)?;
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root).map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let img = image::RgbImage::from_raw(width, height, buf)
        .ok_or_else(|| fail("buffer size does not match the plot".into()))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| fail(e.to_string()))?;
    Ok(png)
}

/// Viridis (perceptually uniform, readable in grey), `t` in [0, 1].
pub(crate) fn viridis(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let lerp = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// A vertical colour bar for values `lo..hi` (viridis), labelled `label`;
/// with `log`, `lo..hi` are log10 of the values (ticks show the values).
pub(crate) fn colour_bar(area: &Area, lo: f64, hi: f64, label: &str, log: bool) -> DrawResult {
    let hi = if hi > lo { hi } else { lo + 1.0 };
    let mut chart = ChartBuilder::on(area)
        .margin_top(50)
        .margin_bottom(58)
        .margin_right(8)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_desc(label)
        .y_labels(8)
        .y_label_formatter(&|v| {
            if log {
                short(10f64.powf(*v))
            } else {
                short(*v)
            }
        })
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    let n = 120;
    chart.draw_series((0..n).map(|i| {
        let a = lo + (hi - lo) * i as f64 / n as f64;
        let b = lo + (hi - lo) * (i + 1) as f64 / n as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis(i as f64 / (n - 1) as f64).filled(),
        )
    }))?;
    Ok(())
}

/// A number for a tick label: few digits, no trailing noise.
pub(crate) fn short(v: f64) -> String {
    let a = v.abs();
    if a < 1e-9 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 0.1 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// A chart over the image plane `0..width x 0..height` pixels, y down as in
/// the image: the chart's y is `-v` (labelled `v`), so ticks fall on round
/// pixel rows; use [`ImagePlane::at`].
pub(crate) struct ImagePlane;

impl ImagePlane {
    /// Chart coordinates of image pixel `(u, v)`.
    pub fn at(&self, u: f64, v: f64) -> (f64, f64) {
        (u, -v)
    }
}

/// Builds the image-plane chart on `area`, with `title`, axes in pixels and
/// the image's outline.
pub(crate) fn image_chart<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
    [w, h]: [u32; 2],
) -> Result<(Chart<'a, 'b>, ImagePlane), Box<dyn std::error::Error>> {
    let (w, h) = (w as f64, h as f64);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (SANS, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..w, -h..0.0)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .x_desc("u (pixels, right)")
        .y_desc("v (pixels, down)")
        .y_label_formatter(&|v| format!("{:.0}", -v + 0.0))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style((SANS, 13))
        .axis_desc_style((SANS, 14))
        .draw()?;
    Ok((chart, ImagePlane))
}

/// Line segments of an arrow from `a` to `b` (chart coordinates): the shaft
/// and, when `head` > 0, two barbs of that length.
pub(crate) fn arrow(a: (f64, f64), b: (f64, f64), head: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![vec![a, b]];
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    if head > 0.0 && len > 0.0 {
        let (ux, uy) = (dx / len, dy / len);
        let h = head.min(len * 0.5);
        for s in [1.0, -1.0] {
            // 25 degrees off the shaft, back from the tip.
            let (c, si) = (0.906, 0.423 * s);
            let bx = -(ux * c - uy * si) * h;
            let by = -(ux * si + uy * c) * h;
            out.push(vec![b, (b.0 + bx, b.1 + by)]);
        }
    }
    out
}

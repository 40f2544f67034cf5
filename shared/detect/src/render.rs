//! Seeded synthetic chessboard images with exact ground-truth corners,
//! shared by the detector's tests, the regression ratchet and the benchmark.
//!
//! Each pixel is ray-cast through the (distorted) camera onto the board
//! plane: the rays through the pixel's four corners are intersected with the
//! plane, and a pixel whose corners do not all fall in one square is
//! super-sampled (8x8) by interpolating the board coordinates between them
//! (the mapping is smooth at pixel scale, so that is exact to ~1e-4 px).
//! Then Gaussian blur, vignetting, a lighting gradient and Gaussian noise
//! are applied, in that order, and the image is quantized to 8 bits.
//! Ground truth is `camera.project(camera_from_board * object_point)`.
//!
//! The board has `(rows + 1) x (cols + 1)` squares; square `(i, j)` spans
//! `x in [(j-1) s, j s]`, `y in [(i-1) s, i s]` on the board and is dark when
//! `i + j` is even, so the square diagonally outside inner corner (0, 0) is
//! dark (the labelling rule of the detector). A light margin surrounds the
//! squares.
//!
//! ```
//! use rigcal_detect::render::{render_view, RenderParams};
//! use rigcal_detect::BoardSize;
//! use rigcal_math::synth;
//! let camera = rigcal_math::Camera::brown5(900.0, 900.0, 320.0, 240.0, [-0.28, 0.0, 0.0, 0.0, 0.0]);
//! let board = rigcal_math::Board::new(9, 6, 0.03).unwrap();
//! let pose = synth::board_poses(&mut synth::rng(1), &camera, [640, 480], &board, &synth::PoseSpec::default(), 1).unwrap()[0];
//! let view = render_view(&camera, &board, &pose, 640, 480, &RenderParams::clean(), 1);
//! assert_eq!(view.corners.len(), 54);
//! assert_eq!(view.image.data.len(), 640 * 480);
//! # let _ = BoardSize::new(9, 6);
//! ```

use nalgebra::{Isometry3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rigcal_math::{Board, Camera};

use crate::filter::Plane;
use crate::image::GrayBuffer;
use crate::BoardSize;

/// Appearance of a rendered view.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderParams {
    /// Level of dark squares (0..255).
    pub dark: f64,
    /// Level of light squares and the margin.
    pub light: f64,
    /// Level outside the board.
    pub background: f64,
    /// Light margin around the squares, in squares.
    pub margin_squares: f64,
    /// Gaussian blur standard deviation, pixels (0 = none).
    pub blur_sigma: f64,
    /// Gaussian noise standard deviation, grey levels.
    pub noise_sigma: f64,
    /// Relative darkening at the image corners (`1 - v r^2`, r = 1 at a corner).
    pub vignette: f64,
    /// Lighting gradient: levels added from the left edge (-g/2) to the right (+g/2).
    pub gradient: f64,
    /// Linear motion blur: length of the smear, pixels (0 = none), applied
    /// before the Gaussian blur. The kernel is centred, so the true corners
    /// do not move.
    pub motion_blur_px: f64,
    /// Direction of the motion blur, radians from the image x axis.
    pub motion_blur_angle: f64,
    /// JPEG quality (1..=100) the finished image is encoded at and decoded
    /// from (block artefacts and ringing at the edges); `None` = none.
    pub jpeg_quality: Option<u8>,
    /// Outside the board and its margin, line clutter (filled ellipses and
    /// rectangles crossed by thin bright and dark segments, seeded by the
    /// view's seed) instead of the flat `background` level.
    pub background_clutter: bool,
}

impl RenderParams {
    /// The issue's clean views: blur 1 px, noise 3/255.
    pub fn clean() -> Self {
        Self {
            dark: 30.0,
            light: 220.0,
            background: 110.0,
            margin_squares: 0.8,
            blur_sigma: 1.0,
            noise_sigma: 3.0,
            vignette: 0.0,
            gradient: 0.0,
            motion_blur_px: 0.0,
            motion_blur_angle: 0.0,
            jpeg_quality: None,
            background_clutter: false,
        }
    }

    /// The issue's hard views: blur 2.5 px, contrast 70..140, noise 6/255,
    /// plus vignetting and a lighting gradient.
    pub fn hard() -> Self {
        Self {
            dark: 70.0,
            light: 140.0,
            background: 100.0,
            margin_squares: 0.8,
            blur_sigma: 2.5,
            noise_sigma: 6.0,
            vignette: 0.2,
            gradient: 20.0,
            motion_blur_px: 0.0,
            motion_blur_angle: 0.0,
            jpeg_quality: None,
            background_clutter: false,
        }
    }
}

impl RenderParams {
    /// These settings, then JPEG at `quality` (see `jpeg_quality`).
    pub fn with_jpeg(self, quality: u8) -> Self {
        Self {
            jpeg_quality: Some(quality),
            ..self
        }
    }
}

/// A rendered view and its ground truth.
#[derive(Debug, Clone)]
pub struct RenderedView {
    /// The image.
    pub image: GrayBuffer,
    /// True corner positions row-major (`row * cols + col`); `None` where a
    /// corner is not in the image.
    pub corners: Vec<Option<[f64; 2]>>,
}

/// The camera used by the issue's rendered set: 1280x720, fx = fy = 900,
/// k1 = -0.28.
pub fn issue_camera() -> Camera {
    Camera::brown5(900.0, 900.0, 639.5, 359.5, [-0.28, 0.0, 0.0, 0.0, 0.0])
}

/// Render `board` seen by `camera` at `camera_from_board`. `seed` drives the
/// noise only; the same arguments give the same image.
pub fn render_view(
    camera: &Camera,
    board: &Board,
    camera_from_board: &Isometry3<f64>,
    width: usize,
    height: usize,
    params: &RenderParams,
    seed: u64,
) -> RenderedView {
    let s = board.square_m();
    let (cols, rows) = (board.cols(), board.rows());
    let board_from_camera = camera_from_board.inverse();
    let origin = board_from_camera.translation.vector;
    // Viewing rays are unprojected exactly on a lattice of pixel corners
    // every `RAY_STEP` pixels; in between, the interpolated ray gets one
    // Newton step against the forward distortion (with the lattice's own
    // derivatives), which makes it exact to ~1e-7 px at a fraction of the
    // cost of unprojecting every pixel corner. Each ray is then intersected
    // with the board plane exactly.
    const RAY_STEP: usize = 8;
    let k = camera.camera_matrix();
    let (fx, fy, cx0, cy0) = (k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]);
    let gw = width + 1;
    let gh = height + 1;
    let lw = gw.div_ceil(RAY_STEP) + 1;
    let lh = gh.div_ceil(RAY_STEP) + 1;
    let mut lattice = vec![None::<Vector2<f64>>; lw * lh];
    for j in 0..lh {
        for i in 0..lw {
            let px = Vector2::new((i * RAY_STEP) as f64 - 0.5, (j * RAY_STEP) as f64 - 0.5);
            lattice[j * lw + i] = camera
                .unproject(&px)
                .ok()
                .filter(|r| r.z > 1e-9)
                .map(|r| Vector2::new(r.x / r.z, r.y / r.z));
        }
    }
    let mut grid = vec![Vector2::new(f64::NAN, f64::NAN); gw * gh];
    for j in 0..gh {
        let (lj, fj) = (j / RAY_STEP, (j % RAY_STEP) as f64 / RAY_STEP as f64);
        for i in 0..gw {
            let (li, fi) = (i / RAY_STEP, (i % RAY_STEP) as f64 / RAY_STEP as f64);
            let corners = [
                lattice[lj * lw + li],
                lattice[lj * lw + li + 1],
                lattice[(lj + 1) * lw + li],
                lattice[(lj + 1) * lw + li + 1],
            ];
            // A cell touching pixels no ray reaches (beyond the invertible
            // range of a strong distortion, in the image corners) is left as
            // background: unprojection fails slowly there.
            let [Some(a), Some(b), Some(c), Some(d)] = corners else {
                continue;
            };
            let mut xy = (a * (1.0 - fi) + b * fi) * (1.0 - fj) + (c * (1.0 - fi) + d * fi) * fj;
            if fi != 0.0 || fj != 0.0 {
                // d(normalized)/d(pixel) from the lattice cell.
                let dx = ((b - a) * (1.0 - fj) + (d - c) * fj) / RAY_STEP as f64;
                let dy = ((c - a) * (1.0 - fi) + (d - b) * fi) / RAY_STEP as f64;
                let (xd, yd) = camera.distort(xy.x, xy.y);
                let r = Vector2::new(
                    fx * xd + cx0 - (i as f64 - 0.5),
                    fy * yd + cy0 - (j as f64 - 0.5),
                );
                xy -= dx * r.x + dy * r.y;
            }
            if let Some(p) = intersect(&board_from_camera, &origin, &Vector3::new(xy.x, xy.y, 1.0))
            {
                grid[j * gw + i] = p / s;
            }
        }
    }
    let margin = params.margin_squares.max(0.0);
    let (nc, nr) = (cols as f64, rows as f64);
    // Region id and level of a board point (in squares).
    let region = |b: Vector2<f64>| -> (i64, f64) {
        if !(b.x.is_finite() && b.y.is_finite()) {
            return (-2, params.background);
        }
        if b.x >= -1.0 && b.x < nc && b.y >= -1.0 && b.y < nr {
            let j = (b.x.floor() as i64) + 1;
            let i = (b.y.floor() as i64) + 1;
            let level = if (i + j) % 2 == 0 {
                params.dark
            } else {
                params.light
            };
            return (i * 1000 + j, level);
        }
        if b.x >= -1.0 - margin && b.x < nc + margin && b.y >= -1.0 - margin && b.y < nr + margin {
            return (-1, params.light);
        }
        (-2, params.background)
    };
    // Outside the board (region -2) a pixel takes the background plane's
    // level: flat, or line clutter.
    let background = params.background_clutter.then(|| {
        let mut bg = Plane::new(width, height);
        bg.data
            .iter_mut()
            .for_each(|v| *v = params.background as f32);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xc1a7_7e2b);
        line_clutter(&mut bg, &mut rng, &LineClutter::SPARSE);
        bg
    });
    let mut plane = Plane::new(width, height);
    const SS: usize = 8;
    for y in 0..height {
        for x in 0..width {
            let bg = background
                .as_ref()
                .map_or(params.background, |b| b.data[y * width + x] as f64);
            let region = |b: Vector2<f64>| match region(b) {
                (-2, _) => (-2, bg),
                r => r,
            };
            let b00 = grid[y * gw + x];
            let b10 = grid[y * gw + x + 1];
            let b01 = grid[(y + 1) * gw + x];
            let b11 = grid[(y + 1) * gw + x + 1];
            let (r00, l00) = region(b00);
            let uniform = region(b10).0 == r00 && region(b01).0 == r00 && region(b11).0 == r00;
            let v = if uniform {
                l00
            } else {
                let mut acc = 0.0;
                for sy in 0..SS {
                    let fy = (sy as f64 + 0.5) / SS as f64;
                    for sx in 0..SS {
                        let fx = (sx as f64 + 0.5) / SS as f64;
                        let top = b00 * (1.0 - fx) + b10 * fx;
                        let bot = b01 * (1.0 - fx) + b11 * fx;
                        acc += region(top * (1.0 - fy) + bot * fy).1;
                    }
                }
                acc / (SS * SS) as f64
            };
            plane.data[y * width + x] = v as f32;
        }
    }
    let corners = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| (r, c)))
        .map(|(r, c)| {
            let p = camera_from_board * board.object_point(r, c);
            visible_pixel(camera, &p.coords, width, height)
        })
        .collect();
    RenderedView {
        image: finish(plane, params, seed),
        corners,
    }
}

/// Board-plane point (metres) hit by a camera ray, if in front.
fn intersect(
    board_from_camera: &Isometry3<f64>,
    origin: &Vector3<f64>,
    ray: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    let d = board_from_camera.rotation * ray;
    if d.z.abs() <= 1e-12 {
        return None;
    }
    let t = -origin.z / d.z;
    (t > 0.0).then(|| {
        let p = origin + d * t;
        Vector2::new(p.x, p.y)
    })
}

/// Where a camera-frame point shows in the image, if it does. Beyond the
/// range where the distortion is invertible `project` folds back into the
/// image; such points are not visible (their ray does not come back).
pub fn visible_pixel(
    camera: &Camera,
    p: &Vector3<f64>,
    width: usize,
    height: usize,
) -> Option<[f64; 2]> {
    let u = camera.project(p)?;
    if !(u.x >= 0.0 && u.y >= 0.0 && u.x <= (width as f64 - 1.0) && u.y <= (height as f64 - 1.0)) {
        return None;
    }
    let ray = camera.unproject(&u).ok()?;
    (ray.dot(&p.normalize()) > 1.0 - 1e-9).then_some([u.x, u.y])
}

/// Motion blur, blur, vignette, gradient, noise, quantize, JPEG.
fn finish(plane: Plane, params: &RenderParams, seed: u64) -> GrayBuffer {
    let (w, h) = (plane.w, plane.h);
    let plane = if params.motion_blur_px > 0.0 {
        motion_blur(&plane, params.motion_blur_px, params.motion_blur_angle)
    } else {
        plane
    };
    let mut plane = if params.blur_sigma > 0.0 {
        plane.gaussian(params.blur_sigma)
    } else {
        plane
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, params.noise_sigma.max(0.0)).ok();
    let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
    let rmax2 = (cx * cx + cy * cy).max(1.0);
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let mut v = plane.data[y * w + x] as f64;
            v *= 1.0 - params.vignette * (dx * dx + dy * dy) / rmax2;
            v += params.gradient * (x as f64 / (w.max(2) - 1) as f64 - 0.5);
            if let Some(n) = &noise {
                if params.noise_sigma > 0.0 {
                    v += n.sample(&mut rng);
                }
            }
            plane.data[y * w + x] = v as f32;
        }
    }
    let image = GrayBuffer {
        data: plane
            .data
            .iter()
            .map(|&v| v.round().clamp(0.0, 255.0) as u8)
            .collect(),
        width: w,
        height: h,
    };
    match params.jpeg_quality {
        Some(q) => jpeg_round_trip(&image, q).unwrap_or(image),
        None => image,
    }
}

/// A centred linear smear of `length` pixels along `angle` (bilinear
/// samples every half pixel, averaged).
fn motion_blur(plane: &Plane, length: f64, angle: f64) -> Plane {
    let (w, h) = (plane.w, plane.h);
    let taps = (2.0 * length).ceil().max(1.0) as usize + 1;
    let (dx, dy) = (angle.cos(), angle.sin());
    let offsets: Vec<(f64, f64)> = (0..taps)
        .map(|k| {
            let t = length * (k as f64 / (taps - 1) as f64 - 0.5);
            (t * dx, t * dy)
        })
        .collect();
    let mut out = Plane::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let sum: f32 = offsets
                .iter()
                .map(|&(ox, oy)| plane.sample(x as f64 + ox, y as f64 + oy))
                .sum();
            out.data[y * w + x] = sum / taps as f32;
        }
    }
    out
}

/// `image` encoded as a JPEG of quality `quality` and decoded again; `None`
/// if the codec refuses (the caller keeps the uncompressed image).
fn jpeg_round_trip(image: &GrayBuffer, quality: u8) -> Option<GrayBuffer> {
    use ::image::codecs::jpeg::JpegEncoder;
    let mut bytes = Vec::new();
    JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100))
        .encode(
            &image.data,
            u32::try_from(image.width).ok()?,
            u32::try_from(image.height).ok()?,
            ::image::ExtendedColorType::L8,
        )
        .ok()?;
    let decoded = ::image::load_from_memory_with_format(&bytes, ::image::ImageFormat::Jpeg)
        .ok()?
        .to_luma8();
    (decoded.width() as usize == image.width && decoded.height() as usize == image.height).then(
        || GrayBuffer {
            data: decoded.into_raw(),
            width: image.width,
            height: image.height,
        },
    )
}

/// A fronto-parallel board with `square_px` pixel squares centred in a
/// `width x height` undistorted image (handy for examples and unit tests).
pub fn render_fronto_parallel(
    board: BoardSize,
    width: usize,
    height: usize,
    square_px: f64,
    params: &RenderParams,
    seed: u64,
) -> RenderedView {
    let f = 1000.0;
    let camera = Camera::brown5(
        f,
        f,
        0.5 * (width as f64 - 1.0),
        0.5 * (height as f64 - 1.0),
        [0.0; 5],
    );
    let b = Board::new(board.cols(), board.rows(), 0.01).expect("BoardSize is valid");
    let z = f * 0.01 / square_px;
    let centre = b.centre().coords;
    let pose = Isometry3::translation(-centre.x, -centre.y, z - centre.z);
    render_view(&camera, &b, &pose, width, height, params, seed)
}

/// A frame without a board: `kind` 0 = noisy flat grey, 1 = clutter
/// (random rectangles, discs and lines of random levels), 2 = line clutter
/// (dozens of long, thin, bright and dark line segments crossing filled
/// ellipses and rectangles of many grey levels: every crossing is an
/// X-junction a saddle detector responds to), 3 = dense line clutter (twice
/// the shapes, some filled with grey ramps, and twice the segments), then blurred, noised, vignetted and compressed like
/// `params`.
pub fn render_boardless(
    width: usize,
    height: usize,
    kind: u32,
    params: &RenderParams,
    seed: u64,
) -> GrayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_b0a2d);
    let mut plane = Plane::new(width, height);
    plane
        .data
        .iter_mut()
        .for_each(|v| *v = params.background as f32);
    match kind {
        2 => line_clutter(&mut plane, &mut rng, &LineClutter::SPARSE),
        3 => line_clutter(&mut plane, &mut rng, &LineClutter::DENSE),
        _ => {}
    }
    if kind == 1 {
        let (w, h) = (width as f64, height as f64);
        for _ in 0..150 {
            let level: f32 = rng.random_range(10.0..245.0);
            let shape: u32 = rng.random_range(0..3);
            let cx = rng.random_range(0.0..w);
            let cy = rng.random_range(0.0..h);
            let a = rng.random_range(5.0..w / 6.0);
            let b = rng.random_range(5.0..h / 6.0);
            let ang: f64 = rng.random_range(0.0..std::f64::consts::PI);
            let (ca, sa) = (ang.cos(), ang.sin());
            let x0 = (cx - a - b).max(0.0) as usize;
            let x1 = ((cx + a + b) as usize).min(width.saturating_sub(1));
            let y0 = (cy - a - b).max(0.0) as usize;
            let y1 = ((cy + a + b) as usize).min(height.saturating_sub(1));
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let dx = x as f64 - cx;
                    let dy = y as f64 - cy;
                    let u = dx * ca + dy * sa;
                    let v = -dx * sa + dy * ca;
                    let inside = match shape {
                        0 => u.abs() <= a && v.abs() <= b,
                        1 => (u / a).powi(2) + (v / b).powi(2) <= 1.0,
                        _ => u.abs() <= a && v.abs() <= 1.5,
                    };
                    if inside {
                        plane.data[y * width + x] = level;
                    }
                }
            }
        }
    }
    finish(plane, params, seed)
}

/// How much line clutter to draw.
struct LineClutter {
    shapes: usize,
    segments: usize,
    /// Fill some shapes with a linear grey ramp instead of one level.
    ramps: bool,
    /// Half widths of the segments, pixels.
    half_width: (f64, f64),
}

impl LineClutter {
    /// `render_boardless` kind 2 (and the clutter behind boards).
    const SPARSE: Self = Self {
        shapes: 30,
        segments: 50,
        ramps: false,
        half_width: (0.5, 1.5),
    };
    /// `render_boardless` kind 3.
    const DENSE: Self = Self {
        shapes: 60,
        segments: 100,
        ramps: true,
        half_width: (0.5, 1.2),
    };
}

/// Line clutter: filled ellipses and rectangles, then line segments a
/// quarter to all of the image width long, bright or dark, drawn over them
/// (kind 2: 30 shapes and 50 segments 1 to 3 px wide).
fn line_clutter(plane: &mut Plane, rng: &mut ChaCha8Rng, spec: &LineClutter) {
    let (width, height) = (plane.w, plane.h);
    let (w, h) = (width as f64, height as f64);
    let fill = |plane: &mut Plane,
                level: &dyn Fn(f64, f64) -> f32,
                bbox: [f64; 4],
                inside: &dyn Fn(f64, f64) -> bool| {
        let x0 = bbox[0].max(0.0) as usize;
        let x1 = (bbox[1].max(0.0) as usize).min(width - 1);
        let y0 = bbox[2].max(0.0) as usize;
        let y1 = (bbox[3].max(0.0) as usize).min(height - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                if inside(x as f64, y as f64) {
                    plane.data[y * width + x] = level(x as f64, y as f64);
                }
            }
        }
    };
    for _ in 0..spec.shapes {
        let level: f32 = rng.random_range(0.0..255.0);
        let (cx, cy) = (rng.random_range(0.0..w), rng.random_range(0.0..h));
        let (a, b) = (
            rng.random_range(10.0..w / 5.0),
            rng.random_range(10.0..h / 4.0),
        );
        let ang: f64 = rng.random_range(0.0..std::f64::consts::PI);
        let (ca, sa) = (ang.cos(), ang.sin());
        let ellipse = rng.random_bool(0.5);
        let r = a.max(b);
        // A ramp of up to +-80 levels across the shape, along a random
        // direction (drawn only for ramped clutter, so kind 2 is unchanged).
        let ramp = if spec.ramps && rng.random_bool(0.5) {
            let g: f64 = rng.random_range(-80.0..80.0) / r;
            let t: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            (g * t.cos(), g * t.sin())
        } else {
            (0.0, 0.0)
        };
        let shade = |x: f64, y: f64| {
            (level as f64 + ramp.0 * (x - cx) + ramp.1 * (y - cy)).clamp(0.0, 255.0) as f32
        };
        fill(plane, &shade, [cx - r, cx + r, cy - r, cy + r], &|x, y| {
            let (u, v) = (
                (x - cx) * ca + (y - cy) * sa,
                -(x - cx) * sa + (y - cy) * ca,
            );
            if ellipse {
                (u / a).powi(2) + (v / b).powi(2) <= 1.0
            } else {
                u.abs() <= a && v.abs() <= b
            }
        });
    }
    for _ in 0..spec.segments {
        let level: f32 = if rng.random_bool(0.5) {
            rng.random_range(200.0..255.0)
        } else {
            rng.random_range(0.0..50.0)
        };
        let len = rng.random_range(w / 4.0..w);
        let half_width = rng.random_range(spec.half_width.0..spec.half_width.1);
        let (cx, cy) = (rng.random_range(0.0..w), rng.random_range(0.0..h));
        let ang: f64 = rng.random_range(0.0..std::f64::consts::PI);
        let (ca, sa) = (ang.cos(), ang.sin());
        let (ex, ey) = (0.5 * len * ca, 0.5 * len * sa);
        let bbox = [
            cx - ex.abs() - 2.0,
            cx + ex.abs() + 2.0,
            cy - ey.abs() - 2.0,
            cy + ey.abs() + 2.0,
        ];
        fill(plane, &|_, _| level, bbox, &|x, y| {
            let (u, v) = (
                (x - cx) * ca + (y - cy) * sa,
                -(x - cx) * sa + (y - cy) * ca,
            );
            u.abs() <= 0.5 * len && v.abs() <= half_width
        });
    }
}

/// Which recipe a [`steep_set`] starts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SteepRecipe {
    /// [`RenderParams::clean`]; every other view has a cluttered
    /// background, every third is a quality-90 JPEG.
    Clean,
    /// [`RenderParams::hard`]; every other view has a cluttered background,
    /// two in three are JPEGs of quality 60 to 85, half are smeared by a
    /// 2 to 5 px motion blur in a random direction.
    Hard,
}

/// One view of a [`steep_set`].
#[derive(Debug, Clone)]
pub struct SteepView {
    /// The render settings of this view.
    pub params: RenderParams,
    /// The board's pose in the camera frame (re-render it with other
    /// settings through [`render_view`] and `seed * 1000 + index`).
    pub pose: Isometry3<f64>,
    /// The image and its truth.
    pub view: RenderedView,
    /// The shortest distance between edge-adjacent true corners, pixels
    /// (the far side's squares).
    pub min_square_px: f64,
}

/// The camera, board and pose spread of [`steep_set`]: [`issue_camera`], a
/// 9x6 board of 20 mm squares at 0.35 to 0.85 m, tilted 30 to 60 degrees
/// (rolled up to 30).
pub fn steep_spec() -> (Camera, Board, rigcal_math::synth::PoseSpec) {
    let spec = rigcal_math::synth::PoseSpec {
        max_tilt_deg: 60.0,
        min_tilt_deg: 30.0,
        distance_m: (0.35, 0.85),
        max_roll_deg: 30.0,
        margin_px: 10.0,
    };
    let board = Board::new(9, 6, 0.02).expect("a valid board");
    (issue_camera(), board, spec)
}

/// `n` seeded 1280x720 views of steep, small boards (the far side's
/// squares 8 to 30 px wide): [`steep_spec`]'s poses, kept only when the whole board and a
/// quiet zone of one square around it are in the image (the margin is one
/// square wide), rendered with `recipe`.
pub fn steep_set(recipe: SteepRecipe, seed: u64, n: usize) -> Vec<SteepView> {
    let (camera, board, spec) = steep_spec();
    let (w, h) = (1280usize, 720usize);
    let s = board.square_m();
    let (cols, rows) = (board.cols() as f64, board.rows() as f64);
    // The quiet zone's outline (board metres), every half square.
    let mut outline = Vec::new();
    let (x0, x1, y0, y1) = (-2.0 * s, (cols + 1.0) * s, -2.0 * s, (rows + 1.0) * s);
    let steps = (2.0 * (cols + 3.0)) as usize;
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        outline.push(Vector3::new(x0 + t * (x1 - x0), y0, 0.0));
        outline.push(Vector3::new(x0 + t * (x1 - x0), y1, 0.0));
        outline.push(Vector3::new(x0, y0 + t * (y1 - y0), 0.0));
        outline.push(Vector3::new(x1, y0 + t * (y1 - y0), 0.0));
    }
    let mut rng = rigcal_math::synth::rng(seed);
    let mut looks = ChaCha8Rng::seed_from_u64(seed ^ 0x0005_7ee9);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let poses = rigcal_math::synth::board_poses(
            &mut rng,
            &camera,
            [w as u32, h as u32],
            &board,
            &spec,
            n,
        )
        .expect("steep_spec's poses fit its own 1280x720 camera");
        for pose in poses {
            if out.len() == n {
                break;
            }
            let in_view = outline.iter().all(|p| {
                visible_pixel(&camera, &(pose * nalgebra::Point3::from(*p)).coords, w, h).is_some()
            });
            if !in_view {
                continue;
            }
            let k = out.len();
            let mut params = match recipe {
                SteepRecipe::Clean => RenderParams::clean(),
                SteepRecipe::Hard => RenderParams::hard(),
            };
            params.margin_squares = 1.0;
            params.background_clutter = k % 2 == 1;
            match recipe {
                SteepRecipe::Clean => {
                    params.jpeg_quality = (k % 3 == 2).then_some(90);
                }
                SteepRecipe::Hard => {
                    params.jpeg_quality = (k % 3 != 0).then(|| looks.random_range(60..=85));
                    if looks.random_bool(0.5) {
                        params.motion_blur_px = looks.random_range(2.0..5.0);
                        params.motion_blur_angle = looks.random_range(0.0..std::f64::consts::PI);
                    }
                }
            }
            let view = render_view(
                &camera,
                &board,
                &pose,
                w,
                h,
                &params,
                seed * 1000 + k as u64,
            );
            let (bc, br) = (board.cols(), board.rows());
            let at = |r: usize, c: usize| {
                (r < br && c < bc)
                    .then(|| view.corners[r * bc + c])
                    .flatten()
            };
            let mut min_square_px = f64::INFINITY;
            for r in 0..br {
                for c in 0..bc {
                    for (a, b) in [(at(r, c), at(r, c + 1)), (at(r, c), at(r + 1, c))] {
                        if let (Some(a), Some(b)) = (a, b) {
                            min_square_px = min_square_px.min((a[0] - b[0]).hypot(a[1] - b[1]));
                        }
                    }
                }
            }
            out.push(SteepView {
                params,
                pose,
                view,
                min_square_px,
            });
        }
    }
    out
}

//! Synthetic devices (`fake = true`): the capture path without the kernel.
//!
//! Contract: every device renders the pipeline's board a few times at open
//! (`rigcal_detect::render`): a hand-held sweep of [`SWEEP_VIEWS`] views
//! through a pinhole lens with mild barrel distortion (fx = 0.9 x width),
//! the board tilted up to 45 degrees and spread over the whole image, as a
//! person calibrating by hand would show it (so `rigcal guide --fake` can
//! reach "good enough"); it falls back to two fronto-parallel views when the
//! board cannot be placed whole. It encodes the renders in the requested fourcc (YUYV with neutral chroma, MJPEG, GREY,
//! a Z16 ramp) and hands them out cyclically at the requested fps. The
//! driver gets the size and fourcc it asked for. Pacing is a `timerfd`, so
//! the capture loop polls it like a V4L2 fd; when the loop falls behind,
//! the missed ticks become sequence gaps, as a driver's dropped frames do.

use std::io;
use std::os::fd::RawFd;

use rigcal_detect::render::{render_fronto_parallel, render_view, RenderParams};
use rigcal_detect::BoardSize;
use rigcal_math::synth::{board_poses, PoseSpec};
use rigcal_math::{Board, Camera};

use crate::device::{
    Device, DeviceError, DeviceLayer, DriverFrame, Negotiated, Request, SourceFormat,
};

/// Views in a synthetic device's sweep.
pub const SWEEP_VIEWS: usize = 24;

/// The grey images a synthetic device cycles through: [`SWEEP_VIEWS`]
/// posed views (see the module docs), or two fronto-parallel ones when the
/// board cannot be posed whole in a `w x h` image.
fn sweep(board: BoardSize, w: usize, h: usize) -> Vec<Vec<u8>> {
    let fronto = || {
        let fit = (w as f64 / (board.cols() + 3) as f64).min(h as f64 / (board.rows() + 3) as f64);
        [0.9, 0.7]
            .into_iter()
            .enumerate()
            .map(|(i, scale)| {
                render_fronto_parallel(
                    board,
                    w,
                    h,
                    fit * scale,
                    &RenderParams::clean(),
                    i as u64 + 1,
                )
                .image
                .data
            })
            .collect()
    };
    let f = 0.9 * w as f64;
    let camera = Camera::brown5(
        f,
        f,
        (w as f64 - 1.0) / 2.0,
        (h as f64 - 1.0) / 2.0,
        [-0.1, 0.02, 0.0, 0.0, 0.0],
    );
    let Ok(target) = Board::new(board.cols(), board.rows(), 0.03) else {
        return fronto();
    };
    // Distances at which the board spans about 35% to 65% of the image
    // width (a wide board) or height (a tall one).
    let (bw, bh) = (
        (board.cols() + 1) as f64 * 0.03,
        (board.rows() + 1) as f64 * 0.03,
    );
    let near = (f * bw / (0.65 * w as f64)).max(f * bh / (0.65 * h as f64));
    let spec = PoseSpec {
        max_tilt_deg: 45.0,
        min_tilt_deg: 10.0,
        distance_m: (near, near * 1.8),
        max_roll_deg: 20.0,
        // Inner corners stay this far inside: the outer squares and a
        // quiet zone around them are in view too (the detector checks the
        // board's border), 1.6 squares at the near distance.
        margin_px: 1.6 * f * 0.03 / near,
    };
    // No sweep pose fits a board this large for the image: the fronto-
    // parallel view still shows it.
    let poses = board_poses(
        &mut rigcal_math::synth::rng(1),
        &camera,
        [w as u32, h as u32],
        &target,
        &spec,
        SWEEP_VIEWS,
    );
    match poses {
        Ok(poses) => poses
            .iter()
            .enumerate()
            .map(|(i, pose)| {
                render_view(
                    &camera,
                    &target,
                    pose,
                    w,
                    h,
                    &RenderParams::clean(),
                    i as u64 + 1,
                )
                .image
                .data
            })
            .collect(),
        Err(_) => fronto(),
    }
}

/// Opens synthetic devices showing a `cols x rows` board.
#[derive(Debug, Clone, Copy)]
pub struct SyntheticLayer {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
}

struct SyntheticDevice {
    timer: RawFd,
    format: Negotiated,
    frames: Vec<Vec<u8>>,
    sequence: u32,
    pending: u64,
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// `CLOCK_MONOTONIC` now, ns (the clock of V4L2 buffer timestamps).
pub fn monotonic_now_ns() -> u64 {
    monotonic_ns()
}

fn encode(
    gray: &[u8],
    w: u32,
    h: u32,
    format: SourceFormat,
    path: &str,
) -> Result<Vec<u8>, DeviceError> {
    Ok(match format {
        SourceFormat::Grey => gray.to_vec(),
        SourceFormat::Yuyv => gray
            .chunks(2)
            .flat_map(|p| [p[0], 128, *p.get(1).unwrap_or(&p[0]), 128])
            .collect(),
        SourceFormat::Z16 => (0..w * h)
            .flat_map(|i| (800 + (i % w) as u16 / 4).to_le_bytes())
            .collect(),
        SourceFormat::Mjpeg => {
            let img = image::GrayImage::from_raw(w, h, gray.to_vec()).ok_or_else(|| {
                DeviceError::Unsupported {
                    path: path.to_string(),
                    reason: "synthetic render has the wrong size".into(),
                }
            })?;
            let rgb = image::DynamicImage::ImageLuma8(img).to_rgb8();
            let mut out = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
                .encode_image(&rgb)
                .map_err(|e| DeviceError::Unsupported {
                    path: path.to_string(),
                    reason: format!("synthetic MJPEG: {e}"),
                })?;
            out
        }
    })
}

impl DeviceLayer for SyntheticLayer {
    fn open(&mut self, path: &str, request: &Request) -> Result<Box<dyn Device>, DeviceError> {
        let (w, h) = (request.width, request.height);
        let board = BoardSize::new(self.cols as usize, self.rows as usize).map_err(|e| {
            DeviceError::Unsupported {
                path: path.to_string(),
                reason: format!("board {}x{}: {e}", self.cols, self.rows),
            }
        })?;
        let mut frames = Vec::new();
        for image in sweep(board, w as usize, h as usize) {
            frames.push(encode(&image, w, h, request.format, path)?);
        }
        // SAFETY: plain timerfd calls on a descriptor we own (closed in Drop).
        let timer = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if timer < 0 {
            return Err(DeviceError::from_io(
                path,
                "timerfd_create",
                io::Error::last_os_error(),
            ));
        }
        let period = 1_000_000_000u64 / request.fps.max(1) as u64;
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: (period / 1_000_000_000) as _,
                tv_nsec: (period % 1_000_000_000) as _,
            },
            it_value: libc::timespec {
                tv_sec: (period / 1_000_000_000) as _,
                tv_nsec: (period % 1_000_000_000) as _,
            },
        };
        // SAFETY: see above.
        if unsafe { libc::timerfd_settime(timer, 0, &spec, std::ptr::null_mut()) } != 0 {
            let e = io::Error::last_os_error();
            unsafe { libc::close(timer) };
            return Err(DeviceError::from_io(path, "timerfd_settime", e));
        }
        Ok(Box::new(SyntheticDevice {
            timer,
            format: Negotiated {
                width: w,
                height: h,
                fourcc: request.format.fourcc(),
                bytes_per_line: w * request.format.bytes_per_pixel(),
                interval: (1, request.fps.max(1)),
            },
            frames,
            sequence: 0,
            pending: 0,
        }))
    }
}

impl Device for SyntheticDevice {
    fn format(&self) -> Negotiated {
        self.format
    }

    fn poll_fd(&self) -> Option<RawFd> {
        Some(self.timer)
    }

    fn dequeue(&mut self, f: &mut dyn FnMut(DriverFrame<'_>)) -> Result<bool, DeviceError> {
        let mut ticks = 0u64;
        // SAFETY: reads 8 bytes into a u64 we own from our timerfd.
        let n = unsafe { libc::read(self.timer, (&mut ticks as *mut u64).cast(), 8) };
        if n == 8 {
            self.pending += ticks;
        }
        if self.pending == 0 {
            return Ok(false);
        }
        // Ticks missed since the last dequeue are frames "the driver"
        // dropped: the sequence jumps over them.
        self.sequence = self.sequence.wrapping_add(self.pending as u32);
        self.pending = 0;
        let frame = &self.frames[self.sequence as usize % self.frames.len()];
        f(DriverFrame {
            bytes: frame,
            sequence: self.sequence,
            timestamp_ns: monotonic_ns(),
        });
        Ok(true)
    }
}

impl Drop for SyntheticDevice {
    fn drop(&mut self) {
        // SAFETY: our timerfd, closed once.
        unsafe { libc::close(self.timer) };
    }
}

//! Synthetic devices (`fake = true`): the capture path without the kernel.
//!
//! Contract: every device renders the pipeline's board a few times at open
//! (`rigcal_detect::render`, fronto-parallel at two scales), encodes the
//! renders in the requested fourcc (YUYV with neutral chroma, MJPEG, GREY,
//! a Z16 ramp) and hands them out cyclically at the requested fps. The
//! driver gets the size and fourcc it asked for. Pacing is a `timerfd`, so
//! the capture loop polls it like a V4L2 fd; when the loop falls behind,
//! the missed ticks become sequence gaps, as a driver's dropped frames do.

use std::io;
use std::os::fd::RawFd;

use rigcal_detect::render::{render_fronto_parallel, RenderParams};
use rigcal_detect::BoardSize;

use crate::device::{
    Device, DeviceError, DeviceLayer, DriverFrame, Negotiated, Request, SourceFormat,
};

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
        let fit = (w as f64 / (self.cols + 3) as f64).min(h as f64 / (self.rows + 3) as f64);
        let mut frames = Vec::new();
        for (i, scale) in [0.9, 0.7].into_iter().enumerate() {
            let view = render_fronto_parallel(
                board,
                w as usize,
                h as usize,
                fit * scale,
                &RenderParams::clean(),
                i as u64 + 1,
            );
            frames.push(encode(&view.image.data, w, h, request.format, path)?);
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

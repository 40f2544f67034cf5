//! The device layer: what the capture loop needs of a video device, as a
//! trait, so the loop runs unchanged against the kernel ([`crate::v4l2`]),
//! synthetic devices ([`crate::fake::SyntheticLayer`]) and the scripted
//! fakes of the unit tests.
//!
//! Contract: [`DeviceLayer::open`] negotiates the format (the driver may set
//! another size or fourcc than asked; the returned [`Negotiated`] is what it
//! set), maps the buffers and starts streaming. [`Device::dequeue`] hands
//! one filled driver buffer to a callback (borrowed: the callback converts
//! it straight into shared memory, the only copy) and requeues it. A device
//! that disappeared says so with [`DeviceError::Gone`], which the loop
//! answers by reopening with backoff.

use std::os::fd::RawFd;

/// A pixel layout a device can deliver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceFormat {
    /// Packed 4:2:2 Y0 U Y1 V, 2 bytes per pixel.
    Yuyv,
    /// Motion JPEG: one JPEG per frame.
    Mjpeg,
    /// 8-bit grey (`GREY`, `Y8`): IR cameras.
    Grey,
    /// 16-bit little-endian depth (`Z16`), millimetres on RealSense units.
    Z16,
}

impl SourceFormat {
    /// The V4L2 fourcc code.
    pub fn fourcc(self) -> u32 {
        let b: [u8; 4] = match self {
            Self::Yuyv => *b"YUYV",
            Self::Mjpeg => *b"MJPG",
            Self::Grey => *b"GREY",
            Self::Z16 => *b"Z16 ",
        };
        u32::from_le_bytes(b)
    }

    /// The format of a fourcc code, `None` for one this node does not convert.
    pub fn from_fourcc(code: u32) -> Option<Self> {
        match &code.to_le_bytes() {
            b"YUYV" => Some(Self::Yuyv),
            b"MJPG" => Some(Self::Mjpeg),
            b"GREY" | b"Y8  " => Some(Self::Grey),
            b"Z16 " => Some(Self::Z16),
            _ => None,
        }
    }

    /// The format of a fourcc name of `pipeline.toml` (`YUYV`, `MJPG`,
    /// `GREY`, `Y8`, `Z16`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "YUYV" => Some(Self::Yuyv),
            "MJPG" => Some(Self::Mjpeg),
            "GREY" | "Y8" => Some(Self::Grey),
            "Z16" => Some(Self::Z16),
            _ => None,
        }
    }

    /// Bytes per pixel of the uncompressed formats (MJPEG: 0).
    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Yuyv | Self::Z16 => 2,
            Self::Grey => 1,
            Self::Mjpeg => 0,
        }
    }
}

/// Prints a fourcc code as its four characters (`YUYV`), unprintable bytes
/// as `?`.
pub fn fourcc_name(code: u32) -> String {
    code.to_le_bytes()
        .iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect::<String>()
        .trim_end_matches('?')
        .to_string()
}

/// What the capture node asks of a device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixel layout.
    pub format: SourceFormat,
    /// Frames per second.
    pub fps: u32,
    /// Driver buffers to map.
    pub buffers: u32,
}

/// What the driver set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Negotiated {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The fourcc code the driver set (may differ from the request's).
    pub fourcc: u32,
    /// Bytes from one row to the next (0 for MJPEG).
    pub bytes_per_line: u32,
    /// Frame interval the driver set, as numerator/denominator seconds
    /// (`(0, 0)` when the driver did not say).
    pub interval: (u32, u32),
}

impl Negotiated {
    /// The frame rate the driver set, `None` when it did not say.
    pub fn fps(&self) -> Option<f64> {
        (self.interval.0 > 0).then(|| self.interval.1 as f64 / self.interval.0 as f64)
    }
}

/// One filled driver buffer.
#[derive(Debug)]
pub struct DriverFrame<'a> {
    /// The bytes the driver wrote (`bytesused`).
    pub bytes: &'a [u8],
    /// The driver's frame sequence number (gaps are frames it dropped).
    pub sequence: u32,
    /// The driver's capture time, ns on `CLOCK_MONOTONIC` (0: none).
    pub timestamp_ns: u64,
}

/// Why a device failed.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The device is gone (unplugged: ENODEV, EIO, ENOENT, ENXIO); the loop
    /// reopens it with backoff.
    #[error("{path}: device gone ({source})")]
    Gone {
        /// The device node.
        path: String,
        /// The system's error.
        source: std::io::Error,
    },
    /// Any other failure of a device call.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The device node.
        path: String,
        /// The call that failed.
        what: &'static str,
        /// The system's error.
        source: std::io::Error,
    },
    /// The device cannot deliver what the node needs.
    #[error("{path}: {reason}")]
    Unsupported {
        /// The device node.
        path: String,
        /// What is missing.
        reason: String,
    },
}

impl DeviceError {
    /// An `Io` error, or `Gone` when the errno means the device went away.
    pub fn from_io(path: &str, what: &'static str, source: std::io::Error) -> Self {
        let gone = matches!(
            source.raw_os_error(),
            Some(libc::ENODEV) | Some(libc::EIO) | Some(libc::ENOENT) | Some(libc::ENXIO)
        );
        if gone {
            Self::Gone {
                path: path.to_string(),
                source,
            }
        } else {
            Self::Io {
                path: path.to_string(),
                what,
                source,
            }
        }
    }
}

/// An open, streaming device.
pub trait Device {
    /// The format the driver set.
    fn format(&self) -> Negotiated;
    /// A descriptor that polls readable when a frame is ready; `None` when
    /// the device has none ([`Device::dequeue`] is then called every turn).
    fn poll_fd(&self) -> Option<RawFd>;
    /// Hands the next filled buffer to `f` and requeues it; `Ok(false)`
    /// when no frame is ready (never blocks).
    fn dequeue(&mut self, f: &mut dyn FnMut(DriverFrame<'_>)) -> Result<bool, DeviceError>;
}

/// Opens devices.
pub trait DeviceLayer {
    /// Opens `path`, negotiates `request`, maps the buffers, starts streaming.
    fn open(&mut self, path: &str, request: &Request) -> Result<Box<dyn Device>, DeviceError>;
}

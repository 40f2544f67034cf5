//! Plain grayscale pixel buffers: a borrowed view ([`GrayImage`]) that the
//! detector reads, and an owned buffer ([`GrayBuffer`]) that the renderer and
//! tests produce.

use crate::DetectError;

/// A borrowed 8-bit grayscale image: `height` rows of `width` pixels, each row
/// starting `stride` bytes after the previous one.
///
/// Construction checks the geometry once so the detector can index without
/// further checks (and without panicking on external input).
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayImage<'a> {
    /// Wrap a buffer. Fails when the buffer is too short for the geometry or
    /// the stride is smaller than the width. A 0x0 image is valid (it simply
    /// contains no board).
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, DetectError> {
        if stride < width {
            return Err(DetectError::StrideTooSmall { width, stride });
        }
        let needed = if height == 0 {
            0
        } else {
            (height - 1)
                .checked_mul(stride)
                .and_then(|v| v.checked_add(width))
                .ok_or(DetectError::BufferTooSmall {
                    needed: usize::MAX,
                    got: data.len(),
                })?
        };
        if data.len() < needed {
            return Err(DetectError::BufferTooSmall {
                needed,
                got: data.len(),
            });
        }
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes from one row to the next.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// One row of pixels.
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }

    /// The underlying bytes (row `y` starts at `y * stride`).
    pub(crate) fn data(&self) -> &'a [u8] {
        self.data
    }

    /// The pixel at (x, y); callers keep x < width, y < height.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.stride + x]
    }
}

/// An owned, tightly packed 8-bit grayscale image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayBuffer {
    /// Row-major pixels, `width * height` bytes.
    pub data: Vec<u8>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl GrayBuffer {
    /// A view of this buffer for the detector.
    pub fn view(&self) -> GrayImage<'_> {
        GrayImage {
            data: &self.data,
            width: self.width,
            height: self.height,
            stride: self.width,
        }
    }

    /// Encode as binary PGM (P5), a format every image tool (and OpenCV) reads.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        out.extend_from_slice(&self.data);
        out
    }
}

/// Convert interleaved 8-bit RGB to grayscale with the ITU-R BT.601 weights
/// OpenCV uses (`0.299 R + 0.587 G + 0.114 B`), in fixed point.
pub fn rgb_to_gray(rgb: &[u8], width: usize, height: usize) -> Result<GrayBuffer, DetectError> {
    let needed = width
        .checked_mul(height)
        .and_then(|v| v.checked_mul(3))
        .ok_or(DetectError::BufferTooSmall {
            needed: usize::MAX,
            got: rgb.len(),
        })?;
    if rgb.len() < needed {
        return Err(DetectError::BufferTooSmall {
            needed,
            got: rgb.len(),
        });
    }
    let data = rgb[..needed]
        .chunks_exact(3)
        .map(|p| {
            ((p[0] as u32 * 4899 + p[1] as u32 * 9617 + p[2] as u32 * 1868 + 8192) >> 14) as u8
        })
        .collect();
    Ok(GrayBuffer {
        data,
        width,
        height,
    })
}

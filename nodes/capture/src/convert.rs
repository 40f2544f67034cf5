//! Pixel conversions from a driver buffer straight into the frame's
//! shared-memory payload: YUYV to RGB8 (BT.601, limited range, the range UVC
//! cameras send) or Gray8 (its luma), MJPEG to RGB8 or Gray8 (decoded by
//! the `image` crate), GREY/Y8 to Gray8 and Z16 to Depth16 (row copies that
//! drop the driver's row padding).
//!
//! Contract: [`check`] validates a driver buffer against the negotiated
//! format before anything is loaned (a short buffer or a JPEG of another
//! size is refused with the reason); [`convert`] then writes exactly
//! [`output_len`] bytes. Output rows are packed (stride = width x bytes per
//! pixel).

use image::ImageDecoder;
use rigcal_messages::PixelFormat;

use crate::device::{Negotiated, SourceFormat};

/// Why a driver buffer could not be converted.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConvertError {
    /// The buffer holds fewer bytes than the negotiated format needs.
    #[error("the driver buffer holds {got} bytes, the format needs {need}")]
    Short {
        /// Bytes in the buffer.
        got: usize,
        /// Bytes needed.
        need: usize,
    },
    /// An MJPEG frame that does not decode, or decodes to another size.
    #[error("MJPEG frame: {0}")]
    Jpeg(String),
    /// A source and output format this module does not convert between.
    #[error("cannot convert {from:?} to {to:?}")]
    Unsupported {
        /// The driver's format.
        from: SourceFormat,
        /// The requested output.
        to: PixelFormat,
    },
}

/// The frame format a source format is published as (`gray`: YUYV and
/// MJPEG as Gray8 instead of RGB8).
pub fn output_format(src: SourceFormat, gray: bool) -> PixelFormat {
    match src {
        SourceFormat::Yuyv | SourceFormat::Mjpeg if gray => PixelFormat::Gray8,
        SourceFormat::Yuyv | SourceFormat::Mjpeg => PixelFormat::Rgb8,
        SourceFormat::Grey => PixelFormat::Gray8,
        SourceFormat::Z16 => PixelFormat::Depth16,
    }
}

/// Bytes per pixel of an output format.
pub fn output_bpp(f: PixelFormat) -> usize {
    match f {
        PixelFormat::Gray8 => 1,
        PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
        PixelFormat::Yuyv | PixelFormat::Depth16 => 2,
    }
}

/// Payload bytes of a packed `w x h` frame of `f`.
pub fn output_len(f: PixelFormat, w: u32, h: u32) -> usize {
    output_bpp(f) * w as usize * h as usize
}

/// Bytes per source row: the driver's `bytesperline`, or the packed width
/// when it left it 0.
fn src_stride(src: SourceFormat, fmt: &Negotiated) -> usize {
    let packed = (fmt.width * src.bytes_per_pixel()) as usize;
    (fmt.bytes_per_line as usize).max(packed)
}

/// Checks that `bytes` can be converted (see the module docs).
pub fn check(src: SourceFormat, fmt: &Negotiated, bytes: &[u8]) -> Result<(), ConvertError> {
    if src == SourceFormat::Mjpeg {
        let d = image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(bytes))
            .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
        let (w, h) = d.dimensions();
        if (w, h) != (fmt.width, fmt.height) {
            return Err(ConvertError::Jpeg(format!(
                "{w}x{h}, the driver said {}x{}",
                fmt.width, fmt.height
            )));
        }
        return Ok(());
    }
    let stride = src_stride(src, fmt);
    let h = fmt.height as usize;
    let need = if h == 0 {
        0
    } else {
        stride * (h - 1) + (fmt.width * src.bytes_per_pixel()) as usize
    };
    if bytes.len() < need {
        return Err(ConvertError::Short {
            got: bytes.len(),
            need,
        });
    }
    Ok(())
}

#[inline]
fn clamp8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// One YUV (BT.601, limited range) pixel as RGB, integer arithmetic
/// (8-bit fixed point of 1.164, 1.596, 0.391, 0.813, 2.018).
#[inline]
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = 298 * (y as i32 - 16);
    let d = u as i32 - 128;
    let e = v as i32 - 128;
    [
        clamp8((c + 409 * e + 128) >> 8),
        clamp8((c - 100 * d - 208 * e + 128) >> 8),
        clamp8((c + 516 * d + 128) >> 8),
    ]
}

/// Converts one checked driver buffer into `dst` (exactly
/// [`output_len`] bytes). `scratch` is reused between calls (MJPEG to
/// gray decodes through it).
pub fn convert(
    src: SourceFormat,
    fmt: &Negotiated,
    bytes: &[u8],
    out: PixelFormat,
    dst: &mut [u8],
    scratch: &mut Vec<u8>,
) -> Result<(), ConvertError> {
    let (w, h) = (fmt.width as usize, fmt.height as usize);
    let need = output_len(out, fmt.width, fmt.height);
    if dst.len() != need {
        return Err(ConvertError::Short {
            got: dst.len(),
            need,
        });
    }
    let stride = src_stride(src, fmt);
    match (src, out) {
        (SourceFormat::Yuyv, PixelFormat::Rgb8) => {
            for (row, out_row) in dst.chunks_exact_mut(w * 3).enumerate().take(h) {
                let line = &bytes[row * stride..row * stride + w * 2];
                for (px, o) in line.chunks_exact(4).zip(out_row.chunks_exact_mut(6)) {
                    let (y0, u, y1, v) = (px[0], px[1], px[2], px[3]);
                    o[..3].copy_from_slice(&yuv_to_rgb(y0, u, v));
                    o[3..].copy_from_slice(&yuv_to_rgb(y1, u, v));
                }
                if w % 2 == 1 {
                    // An odd width's last pixel has Y and U but no V.
                    let i = (w - 1) * 2;
                    let p = yuv_to_rgb(line[i], line[i + 1], 128);
                    out_row[(w - 1) * 3..].copy_from_slice(&p);
                }
            }
        }
        (SourceFormat::Yuyv, PixelFormat::Gray8) => {
            for (row, out_row) in dst.chunks_exact_mut(w).enumerate().take(h) {
                let line = &bytes[row * stride..row * stride + w * 2];
                for (o, px) in out_row.iter_mut().zip(line.chunks_exact(2)) {
                    *o = px[0];
                }
            }
        }
        (SourceFormat::Grey, PixelFormat::Gray8) | (SourceFormat::Z16, PixelFormat::Depth16) => {
            let row_bytes = w * src.bytes_per_pixel() as usize;
            for (row, out_row) in dst.chunks_exact_mut(row_bytes).enumerate().take(h) {
                out_row.copy_from_slice(&bytes[row * stride..row * stride + row_bytes]);
            }
        }
        (SourceFormat::Mjpeg, PixelFormat::Rgb8 | PixelFormat::Gray8) => {
            let d = image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(bytes))
                .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
            let (jw, jh) = d.dimensions();
            if (jw, jh) != (fmt.width, fmt.height) {
                return Err(ConvertError::Jpeg(format!(
                    "{jw}x{jh}, the driver said {w}x{h}"
                )));
            }
            let color = d.color_type();
            match (color, out) {
                (image::ColorType::Rgb8, PixelFormat::Rgb8)
                | (image::ColorType::L8, PixelFormat::Gray8) => {
                    // Decoded in place: the only copy.
                    d.read_image(dst)
                        .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
                }
                (image::ColorType::Rgb8, _) | (image::ColorType::L8, _) => {
                    scratch.resize(d.total_bytes() as usize, 0);
                    d.read_image(scratch)
                        .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
                    if color == image::ColorType::L8 {
                        for (o, &g) in dst.chunks_exact_mut(3).zip(scratch.iter()) {
                            o.copy_from_slice(&[g, g, g]);
                        }
                    } else {
                        for (o, p) in dst.iter_mut().zip(scratch.chunks_exact(3)) {
                            *o = rgb_luma(p[0], p[1], p[2]);
                        }
                    }
                }
                (other, _) => {
                    return Err(ConvertError::Jpeg(format!(
                        "decodes to {other:?}; only RGB and grey JPEGs are converted"
                    )))
                }
            }
        }
        (from, to) => return Err(ConvertError::Unsupported { from, to }),
    }
    Ok(())
}

/// BT.601 luma of an RGB pixel (0.299 R + 0.587 G + 0.114 B, rounded).
#[inline]
pub fn rgb_luma(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmt(w: u32, h: u32, src: SourceFormat, bpl: u32) -> Negotiated {
        Negotiated {
            width: w,
            height: h,
            fourcc: src.fourcc(),
            bytes_per_line: bpl,
            interval: (1, 30),
        }
    }

    /// Reference values computed by hand from the BT.601 limited-range
    /// equations R = 1.164(Y-16) + 1.596(V-128), G = 1.164(Y-16) -
    /// 0.391(U-128) - 0.813(V-128), B = 1.164(Y-16) + 2.018(U-128).
    #[test]
    fn yuyv_to_rgb_matches_bt601_by_hand() {
        // white, black, 75% red bar (Y 65 U 100 V 212 -> 1.164*49 +
        // 1.596*84 = 191.1; 57.0 + 10.9 - 68.3 = -0.4; 57.0 - 56.5 = 0.5),
        // mid grey (Y 126 -> 1.164*110 = 128.0).
        let cases = [
            ((235, 128, 128), [255, 255, 255]),
            ((16, 128, 128), [0, 0, 0]),
            ((65, 100, 212), [191, 0, 1]),
            ((126, 128, 128), [128, 128, 128]),
        ];
        for ((y, u, v), want) in cases {
            let got = yuv_to_rgb(y, u, v);
            for c in 0..3 {
                assert!(
                    (got[c] as i32 - want[c] as i32).abs() <= 1,
                    "YUV {y},{u},{v}: got {got:?}, want {want:?}"
                );
            }
        }
        // A 2x2 image with row padding (bytesperline 8 > 4): each pair of
        // pixels shares U and V; gray keeps Y.
        let bytes = [
            235, 128, 16, 128, 9, 9, 9, 9, // row 0: white, black; padding
            65, 100, 126, 212, 9, 9, 9, 9, // row 1: Y 65 and 126 with U 100 V 212
        ];
        let f = fmt(2, 2, SourceFormat::Yuyv, 8);
        check(SourceFormat::Yuyv, &f, &bytes).unwrap();
        let mut rgb = vec![0u8; 12];
        convert(
            SourceFormat::Yuyv,
            &f,
            &bytes,
            PixelFormat::Rgb8,
            &mut rgb,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(&rgb[..6], &[255, 255, 255, 0, 0, 0]);
        assert_eq!(&rgb[6..9], &yuv_to_rgb(65, 100, 212));
        assert_eq!(&rgb[9..], &yuv_to_rgb(126, 100, 212));
        let mut gray = vec![0u8; 4];
        convert(
            SourceFormat::Yuyv,
            &f,
            &bytes,
            PixelFormat::Gray8,
            &mut gray,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(gray, [235, 16, 65, 126]);
        // Short buffers are refused before anything is written.
        assert_eq!(
            check(SourceFormat::Yuyv, &f, &bytes[..10]),
            Err(ConvertError::Short { got: 10, need: 12 })
        );
    }

    #[test]
    fn grey_and_z16_drop_row_padding() {
        let f = fmt(3, 2, SourceFormat::Grey, 4);
        let bytes = [1, 2, 3, 0, 4, 5, 6, 0];
        let mut out = vec![0u8; 6];
        convert(
            SourceFormat::Grey,
            &f,
            &bytes,
            PixelFormat::Gray8,
            &mut out,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(out, [1, 2, 3, 4, 5, 6]);
        let f = fmt(2, 1, SourceFormat::Z16, 0);
        let depth = 1234u16
            .to_le_bytes()
            .into_iter()
            .chain(7u16.to_le_bytes())
            .collect::<Vec<_>>();
        let mut out = vec![0u8; 4];
        convert(
            SourceFormat::Z16,
            &f,
            &depth,
            PixelFormat::Depth16,
            &mut out,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(u16::from_le_bytes([out[0], out[1]]), 1234);
        assert_eq!(u16::from_le_bytes([out[2], out[3]]), 7);
    }

    #[test]
    fn mjpeg_decodes_like_the_image_crate() {
        // A known picture: gradients in R and G, encoded once.
        let (w, h) = (32u32, 16u32);
        let img = image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 8) as u8, (y * 16) as u8, 100])
        });
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode_image(&img)
            .unwrap();
        let reference = image::load_from_memory(&jpeg).unwrap().to_rgb8();
        let f = fmt(w, h, SourceFormat::Mjpeg, 0);
        check(SourceFormat::Mjpeg, &f, &jpeg).unwrap();
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        convert(
            SourceFormat::Mjpeg,
            &f,
            &jpeg,
            PixelFormat::Rgb8,
            &mut rgb,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(rgb, reference.as_raw().as_slice());
        let mut gray = vec![0u8; (w * h) as usize];
        convert(
            SourceFormat::Mjpeg,
            &f,
            &jpeg,
            PixelFormat::Gray8,
            &mut gray,
            &mut Vec::new(),
        )
        .unwrap();
        let p = reference.get_pixel(5, 7);
        assert_eq!(gray[7 * w as usize + 5], rgb_luma(p[0], p[1], p[2]));
        // A JPEG of another size than the driver said, and garbage: refused.
        let wrong = fmt(64, 16, SourceFormat::Mjpeg, 0);
        assert!(matches!(
            check(SourceFormat::Mjpeg, &wrong, &jpeg),
            Err(ConvertError::Jpeg(_))
        ));
        assert!(check(SourceFormat::Mjpeg, &f, &[0xff, 0xd8, 1, 2]).is_err());
    }
}

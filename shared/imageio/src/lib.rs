//! Encoded camera images to the detector's 8-bit gray.
//!
//! Contract: every place rigcal turns an encoded image into pixels (`rigcal
//! detect` and `calibrate` on files, the replay node on a folder or on a
//! recording's `sensor_msgs/msg/CompressedImage`, `rigcal solve-session`)
//! goes through [`decode_gray`], so the same bytes give the same pixels and
//! the same calibration everywhere. Colour is converted with OpenCV's
//! BT.601 weights ([`rigcal_detect::rgb_to_gray`]).
//!
//! Bad input is an error, never a panic or a silently wrong image:
//! - the format is guessed from the bytes, not the file name;
//! - images over [`MAX_SIDE`] on a side, or needing more than [`MAX_ALLOC`]
//!   to decode, are refused before decoding;
//! - a JPEG with no end-of-image marker after its last scan is refused as
//!   truncated (the decoder would fill the missing rows with grey and the
//!   detector could report a board from the half that is there).
//!
//! ```
//! let png = {
//!     let mut v = Vec::new();
//!     image::GrayImage::from_pixel(4, 2, image::Luma([7]))
//!         .write_to(&mut std::io::Cursor::new(&mut v), image::ImageFormat::Png)
//!         .unwrap();
//!     v
//! };
//! let g = rigcal_imageio::decode_gray(&png).unwrap();
//! assert_eq!((g.width, g.height, g.data[0]), (4, 2, 7));
//! assert!(rigcal_imageio::decode_gray(b"not an image").is_err());
//! ```

use std::io::Cursor;
use std::path::Path;

pub mod remap;

use rigcal_detect::rgb_to_gray;
pub use rigcal_detect::GrayBuffer;

/// Largest image side accepted; larger images are refused before decoding.
pub const MAX_SIDE: u32 = 32_768;
/// Largest decoding allocation (a 16k x 16k RGB image needs 768 MiB).
pub const MAX_ALLOC: u64 = 1 << 30;

/// File extensions a directory listing picks up as images.
pub const IMAGE_EXTENSIONS: &[&str] = &[
    "jpg", "jpeg", "png", "pgm", "ppm", "pnm", "pbm", "tif", "tiff", "bmp",
];

/// Why bytes or a file could not be turned into gray pixels. The message
/// does not name the file: callers that have a path add it.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// The file could not be read ([`read_gray`] only).
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    /// The first bytes are not a format rigcal decodes (empty input
    /// included).
    #[error("not an image (unknown format)")]
    UnknownFormat,
    /// A JPEG without an end-of-image marker after its last scan: cut off,
    /// so refused rather than decoded with grey rows.
    #[error("truncated JPEG: no end-of-image marker after the last scan")]
    TruncatedJpeg,
    /// The decoder failed: corrupt data, an image over [`MAX_SIDE`] or
    /// [`MAX_ALLOC`], or an unsupported variant of a known format; the
    /// decoder's own message.
    #[error("cannot decode: {0}")]
    Decode(String),
}

/// The encoding of an image, from its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// JPEG (JFIF or EXIF), starts with FF D8 FF.
    Jpeg,
    /// PNG.
    Png,
    /// Any other format the decoder reads (PNM, TIFF, BMP).
    Other,
}

impl Encoding {
    /// What `bytes` hold, if it is an image format rigcal decodes.
    pub fn of(bytes: &[u8]) -> Option<Self> {
        format_of(bytes).map(|(e, _)| e)
    }

    /// The `format` field of a `sensor_msgs/msg/CompressedImage` carrying
    /// it (what image_transport's compressed plugin writes), for JPEG and
    /// PNG, the two formats ROS tools decode.
    pub fn ros_format(self) -> Option<&'static str> {
        match self {
            Self::Jpeg => Some("jpeg"),
            Self::Png => Some("png"),
            Self::Other => None,
        }
    }
}

/// Whether a path names an image by its extension (directory listings).
pub fn has_image_extension(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// Decodes an image to 8-bit gray.
///
/// Gray images come out as they are (deeper than 8 bits: scaled to 8
/// bits; alpha dropped); colour ones are converted with OpenCV's BT.601
/// weights (`cv::cvtColor(.., COLOR_RGB2GRAY)`), alpha dropped, not
/// composited. The result is tightly packed: `width * height` bytes,
/// row-major, row 0 at the top. Errors as listed at [`DecodeError`].
pub fn decode_gray(bytes: &[u8]) -> Result<GrayBuffer, DecodeError> {
    let img = decode_image(bytes)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if img.color().has_color() {
        let rgb = img.to_rgb8();
        rgb_to_gray(rgb.as_raw(), w, h).map_err(|e| DecodeError::Decode(e.to_string()))
    } else {
        Ok(GrayBuffer {
            data: img.to_luma8().into_raw(),
            width: w,
            height: h,
        })
    }
}

/// Decodes an image as it is (colour, depth and alpha kept), with the same
/// format guessing, size limits and truncation check as [`decode_gray`]:
/// for tools that write images back (`rigcal undistort`), not for the
/// detector.
pub fn decode_image(bytes: &[u8]) -> Result<image::DynamicImage, DecodeError> {
    let (encoding, format) = format_of(bytes).ok_or(DecodeError::UnknownFormat)?;
    if encoding == Encoding::Jpeg && !jpeg_is_complete(bytes) {
        return Err(DecodeError::TruncatedJpeg);
    }
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_ALLOC);
    reader.limits(limits);
    reader
        .decode()
        .map_err(|e| DecodeError::Decode(e.to_string()))
}

/// The format the bytes start with, if the decoder reads it.
fn format_of(bytes: &[u8]) -> Option<(Encoding, image::ImageFormat)> {
    let format = image::guess_format(bytes).ok()?;
    let encoding = match format {
        image::ImageFormat::Jpeg => Encoding::Jpeg,
        image::ImageFormat::Png => Encoding::Png,
        f if f.reading_enabled() => Encoding::Other,
        _ => return None,
    };
    Some((encoding, format))
}

/// Reads and decodes an image file to 8-bit gray, as [`decode_gray`]. The
/// format comes from the bytes, not the extension.
pub fn read_gray(path: &Path) -> Result<GrayBuffer, DecodeError> {
    decode_gray(&std::fs::read(path)?)
}

/// Whether a JPEG has an end-of-image marker (FF D9) after its last
/// start-of-scan (FF DA). Inside entropy-coded data an FF byte is always
/// followed by 00 or a restart marker, so FF D9 there is the real end; an
/// EXIF thumbnail's own end marker comes before the main scan and does not
/// count.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let last_scan = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    match last_scan {
        Some(at) => bytes[at..].windows(2).any(|w| w == [0xFF, 0xD9]),
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(img: &image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
        let mut v = Vec::new();
        img.write_to(&mut Cursor::new(&mut v), format).unwrap();
        v
    }

    fn gradient() -> image::DynamicImage {
        image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, ((x + y) * 2) as u8])
        }))
    }

    #[test]
    fn colour_is_converted_with_opencv_weights() {
        let img = gradient();
        let g = decode_gray(&encode(&img, image::ImageFormat::Png)).unwrap();
        let p = img.to_rgb8().get_pixel(10, 20).0;
        let want = (0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).round();
        assert!((g.data[20 * 64 + 10] as f64 - want).abs() <= 1.0);
        assert_eq!((g.width, g.height), (64, 48));
    }

    #[test]
    fn a_cut_jpeg_is_refused_and_a_whole_one_decodes() {
        let jpeg = encode(&gradient(), image::ImageFormat::Jpeg);
        assert_eq!(Encoding::of(&jpeg), Some(Encoding::Jpeg));
        assert!(decode_gray(&jpeg).is_ok());
        // Trailing bytes after the end marker are what some cameras write.
        let mut padded = jpeg.clone();
        padded.extend_from_slice(&[0; 16]);
        assert!(decode_gray(&padded).is_ok());
        for cut in [jpeg.len() - 2, jpeg.len() / 2, jpeg.len() / 3, 40] {
            let e = decode_gray(&jpeg[..cut]).unwrap_err();
            assert!(
                matches!(e, DecodeError::TruncatedJpeg | DecodeError::Decode(_)),
                "cut at {cut}: {e}"
            );
        }
        assert!(matches!(
            decode_gray(&jpeg[..jpeg.len() / 2]).unwrap_err(),
            DecodeError::TruncatedJpeg
        ));
    }

    #[test]
    fn a_cut_png_or_garbage_is_an_error() {
        let png = encode(&gradient(), image::ImageFormat::Png);
        assert_eq!(
            Encoding::of(&png).and_then(Encoding::ros_format),
            Some("png")
        );
        assert!(decode_gray(&png[..png.len() / 2]).is_err());
        assert!(matches!(decode_gray(b""), Err(DecodeError::UnknownFormat)));
        assert!(matches!(
            decode_gray(b"hello"),
            Err(DecodeError::UnknownFormat)
        ));
    }

    #[test]
    fn a_missing_file_is_an_io_error() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            read_gray(&dir.path().join("nope.png")),
            Err(DecodeError::Io(_))
        ));
    }
}

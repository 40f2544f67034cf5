//! Resampling an image through a [`RemapTable`] (undistortion,
//! rectification): bilinear, with samples outside the image taken as 0,
//! which is `cv2.remap(.., INTER_LINEAR, BORDER_CONSTANT, 0)` without its
//! 1/32-pixel quantization of the coordinates.

use image::{DynamicImage, ImageBuffer, Pixel};
use num_from_f64::FromF64;
use rigcal_math::undistort::RemapTable;

/// `image` resampled at the table's source coordinates; the result has the
/// table's size and the image's colour type (8-bit gray, gray+alpha, RGB,
/// RGBA and 16-bit gray are kept; other types are converted to 8-bit RGB or
/// RGBA first).
pub fn remap(image: &DynamicImage, table: &RemapTable) -> DynamicImage {
    match image {
        DynamicImage::ImageLuma8(i) => DynamicImage::ImageLuma8(remap_buffer(i, table)),
        DynamicImage::ImageLumaA8(i) => DynamicImage::ImageLumaA8(remap_buffer(i, table)),
        DynamicImage::ImageRgb8(i) => DynamicImage::ImageRgb8(remap_buffer(i, table)),
        DynamicImage::ImageRgba8(i) => DynamicImage::ImageRgba8(remap_buffer(i, table)),
        DynamicImage::ImageLuma16(i) => DynamicImage::ImageLuma16(remap_buffer(i, table)),
        other if other.color().has_alpha() => {
            DynamicImage::ImageRgba8(remap_buffer(&other.to_rgba8(), table))
        }
        other => DynamicImage::ImageRgb8(remap_buffer(&other.to_rgb8(), table)),
    }
}

fn remap_buffer<P>(
    src: &ImageBuffer<P, Vec<P::Subpixel>>,
    table: &RemapTable,
) -> ImageBuffer<P, Vec<P::Subpixel>>
where
    P: Pixel,
    P::Subpixel: Into<f64> + FromF64,
{
    let n = P::CHANNEL_COUNT as usize;
    let (w, h) = (src.width() as i64, src.height() as i64);
    let raw = src.as_raw();
    let mut out = vec![P::Subpixel::from_f64(0.0); table.width * table.height * n];
    let sample = |x: i64, y: i64, c: usize| -> f64 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            raw[((y * w + x) as usize) * n + c].into()
        }
    };
    for (i, s) in table.source.iter().enumerate() {
        let (x, y) = (s[0] as f64, s[1] as f64);
        if !(x.is_finite() && y.is_finite())
            || x <= -1.0
            || y <= -1.0
            || x >= w as f64
            || y >= h as f64
        {
            continue;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (a, b) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        for c in 0..n {
            let v = (1.0 - a) * (1.0 - b) * sample(x0, y0, c)
                + a * (1.0 - b) * sample(x0 + 1, y0, c)
                + (1.0 - a) * b * sample(x0, y0 + 1, c)
                + a * b * sample(x0 + 1, y0 + 1, c);
            out[i * n + c] = P::Subpixel::from_f64(v);
        }
    }
    ImageBuffer::from_raw(table.width as u32, table.height as u32, out)
        .expect("the output buffer has the table's size")
}

/// Rounding a resampled value back into a channel type.
mod num_from_f64 {
    /// Conversion of an interpolated value into a channel, rounded to the
    /// nearest and clamped to the type's range.
    pub trait FromF64 {
        /// The channel value nearest `v`.
        fn from_f64(v: f64) -> Self;
    }
    impl FromF64 for u8 {
        fn from_f64(v: f64) -> Self {
            v.round().clamp(0.0, 255.0) as u8
        }
    }
    impl FromF64 for u16 {
        fn from_f64(v: f64) -> Self {
            v.round().clamp(0.0, 65535.0) as u16
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Luma, Rgb};
    use rigcal_math::undistort::undistort_map;
    use rigcal_math::Camera;

    fn table(width: usize, height: usize, f: impl Fn(usize, usize) -> [f32; 2]) -> RemapTable {
        let mut source = Vec::new();
        for v in 0..height {
            for u in 0..width {
                source.push(f(u, v));
            }
        }
        RemapTable {
            width,
            height,
            source,
        }
    }

    #[test]
    fn bilinear_between_pixels_and_zero_outside() {
        let img = DynamicImage::ImageLuma8(image::GrayImage::from_fn(4, 2, |x, y| {
            Luma([(x * 40 + y * 100) as u8])
        }));
        let t = table(3, 1, |u, _| match u {
            0 => [0.5, 0.5],   // mean of 0, 40, 100, 140
            1 => [-0.5, 0.0],  // half of pixel (0, 0) = 0, half outside
            _ => [10.0, 10.0], // outside
        });
        let out = remap(&img, &t).to_luma8();
        assert_eq!(out.get_pixel(0, 0).0[0], 70);
        assert_eq!(out.get_pixel(1, 0).0[0], 0);
        assert_eq!(out.get_pixel(2, 0).0[0], 0);
        let t = table(1, 1, |_, _| [2.0, 1.0]);
        assert_eq!(remap(&img, &t).to_luma8().get_pixel(0, 0).0[0], 180);
    }

    #[test]
    fn colour_and_depth_keep_their_type() {
        let rgb = DynamicImage::ImageRgb8(image::RgbImage::from_pixel(8, 8, Rgb([10, 20, 30])));
        let cam = Camera::brown5(8.0, 8.0, 3.5, 3.5, [0.0; 5]);
        let t = undistort_map(&cam, 8, 8).unwrap();
        let out = remap(&rgb, &t);
        assert_eq!(out.color(), image::ColorType::Rgb8);
        assert_eq!(out.to_rgb8().get_pixel(3, 3).0, [10, 20, 30]);
        let depth =
            DynamicImage::ImageLuma16(image::ImageBuffer::from_pixel(8, 8, Luma([4000u16])));
        let out = remap(&depth, &t);
        assert_eq!(out.color(), image::ColorType::L16);
        assert_eq!(out.to_luma16().get_pixel(4, 4).0[0], 4000);
    }
}

//! Image scaling for every path that changes a frame's resolution: the
//! detector's input, the online batch and its augmentation, the segmenter's
//! windows and masks, contact sheets.
//!
//! The filter is bilinear (a triangle kernel, widened when shrinking so that
//! every source pixel counts: the `image` crate's `FilterType::Triangle`),
//! computed by `fast_image_resize` with SIMD and fixed-point weights: a
//! 720 x 720 frame to 300 x 300 takes ~0.9 ms instead of ~9.5 ms, within
//! one grey level of the `image` crate's result. A frame used to be scaled
//! five times per online round and once per detected frame, which made
//! scaling a tenth of the training step.

use crate::geometry::BBox;
use fast_image_resize::images::{Image, ImageRef};
use fast_image_resize::{
    FilterType, IntoImageView, IntoImageViewMut, PixelType, ResizeAlg, ResizeOptions, Resizer,
};
use image::{GrayImage, RgbImage};

/// `region` of `src` (in its pixels; the whole image when `None`) scaled onto
/// all of `dst`.
fn resize_into(src: &impl IntoImageView, dst: &mut impl IntoImageViewMut, region: Option<BBox>) {
    let mut options = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::Bilinear));
    if let Some(r) = region {
        options = options.crop(r.x, r.y, r.w, r.h);
    }
    // Errors only come from mismatched pixel types, empty images or a crop
    // outside the source; the callers' types match and their regions are
    // clipped to the image, so a failure is a bug here.
    Resizer::new()
        .resize(src, dst, &options)
        .expect("resize: matching pixel types and an in-bounds region");
}

/// `image` scaled to `width` x `height`.
pub fn rgb(image: &RgbImage, width: u32, height: u32) -> RgbImage {
    if image.dimensions() == (width, height) {
        return image.clone();
    }
    let mut out = RgbImage::new(width, height);
    resize_into(image, &mut out, None);
    out
}

/// The `region` of `image` (in its pixels, clipped to it) scaled to `width`
/// x `height`, without copying the region out first.
///
/// # Panics
/// If `region` lies wholly outside the image.
pub fn rgb_region(image: &RgbImage, region: BBox, width: u32, height: u32) -> RgbImage {
    let (w, h) = image.dimensions();
    let region = region
        .intersection(&BBox::new(0.0, 0.0, w as f64, h as f64))
        .expect("resize: a region inside the image");
    let mut out = RgbImage::new(width, height);
    resize_into(image, &mut out, Some(region));
    out
}

/// A grey `image` scaled to `width` x `height`.
pub fn gray(image: &GrayImage, width: u32, height: u32) -> GrayImage {
    let mut out = GrayImage::new(width, height);
    resize_into(image, &mut out, None);
    out
}

/// A `width` x `height` plane of floats (row-major) scaled to `out_width` x
/// `out_height`.
pub fn plane(values: &[f32], width: u32, height: u32, out_width: u32, out_height: u32) -> Vec<f32> {
    let src = ImageRef::new(width, height, bytemuck::cast_slice(values), PixelType::F32)
        .expect("resize: a plane of width x height floats");
    let mut dst = Image::new(out_width, out_height, PixelType::F32);
    resize_into(&src, &mut dst, None);
    bytemuck::cast_slice(dst.buffer()).to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{imageops, Rgb};

    /// A smooth colour ramp with some texture, like a frame.
    fn frame(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            Rgb([
                (x * 255 / w) as u8,
                (y * 255 / h) as u8,
                ((x * 7 + y * 13) % 256) as u8,
            ])
        })
    }

    #[test]
    fn matches_the_image_crates_triangle_filter_within_a_level() {
        for (w, h, ow, oh) in [(720, 720, 300, 300), (97, 61, 300, 300), (1280, 720, 300, 300)] {
            let src = frame(w, h);
            let ours = rgb(&src, ow, oh);
            let reference = imageops::resize(&src, ow, oh, imageops::FilterType::Triangle);
            let worst = ours
                .as_raw()
                .iter()
                .zip(reference.as_raw())
                .map(|(a, b)| a.abs_diff(*b))
                .max();
            assert!(worst <= Some(1), "{w}x{h} -> {ow}x{oh}: differs by {worst:?}");
        }
    }

    #[test]
    fn a_region_equals_its_copy_resized_away_from_its_edges() {
        let src = frame(200, 150);
        let ours = rgb_region(&src, BBox::new(30.0, 20.0, 100.0, 80.0), 50, 40);
        let copy = imageops::crop_imm(&src, 30, 20, 100, 80).to_image();
        let reference = rgb(&copy, 50, 40);
        // The filter reads the pixels just outside the region where a copy
        // has none, so only the outermost output pixels may differ.
        for (x, y, p) in ours
            .enumerate_pixels()
            .filter(|(x, y, _)| (1..49).contains(x) && (1..39).contains(y))
        {
            let q = reference.get_pixel(x, y);
            let worst = p.0.iter().zip(q.0).map(|(a, b)| a.abs_diff(b)).max();
            assert!(worst <= Some(1), "({x}, {y}): {p:?} vs {q:?}");
        }
        // A region reaching past the edge is clipped, not refused.
        assert_eq!(
            rgb_region(&src, BBox::new(150.0, 100.0, 100.0, 100.0), 10, 10).dimensions(),
            (10, 10)
        );
    }

    #[test]
    fn planes_and_grey_images_keep_constants_and_sizes() {
        let up = plane(&[2.5; 6], 3, 2, 30, 20);
        assert_eq!(up.len(), 600);
        assert!(up.iter().all(|v| (v - 2.5).abs() < 1e-6));
        let grey = gray(&GrayImage::from_pixel(40, 30, image::Luma([200])), 8, 6);
        assert!(grey.pixels().all(|p| p.0[0] == 200));
    }
}

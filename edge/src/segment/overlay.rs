//! What one click gave, drawn on the frame for a user to check by eye
//! (`segment --image F --click X,Y --out FILE.png`): the mask of the last
//! window tinted, that window's outline, the tight box, the training box
//! after the +20 % rule, and the click.

use super::SegmentResult;
use crate::geometry::BBox;
use crate::scenario::preview::{draw_box, fill_rect};
use image::{Rgb, RgbImage};

/// Tint of mask pixels.
pub const MASK: Rgb<u8> = Rgb([255, 0, 200]);
/// Outline of the window the network saw last.
pub const WINDOW: Rgb<u8> = Rgb([160, 160, 160]);
/// The tight box.
pub const TIGHT: Rgb<u8> = Rgb([40, 255, 60]);
/// The training box (after the +20 % rule).
pub const TRAINING: Rgb<u8> = Rgb([255, 220, 0]);
/// The click.
pub const CLICK: Rgb<u8> = Rgb([255, 40, 40]);

/// `image` with `result` (from a click at `click`) drawn over it.
pub fn draw(image: &RgbImage, click: (f64, f64), result: &SegmentResult) -> RgbImage {
    let mut out = image.clone();
    let (ox, oy) = result.mask.origin;
    for (x, y, m) in result.mask.mask.enumerate_pixels() {
        if m.0[0] == 0 {
            continue;
        }
        if let Some(p) = out.get_pixel_mut_checked(ox + x, oy + y) {
            for (c, t) in p.0.iter_mut().zip(MASK.0) {
                *c = ((*c as u16 + t as u16) / 2) as u8;
            }
        }
    }
    let (mw, mh) = result.mask.mask.dimensions();
    let window = BBox::new(ox as f64, oy as f64, mw as f64, mh as f64);
    draw_box(&mut out, &window, WINDOW, 1);
    draw_box(&mut out, &result.bbox, TRAINING, 1);
    draw_box(&mut out, &result.tight, TIGHT, 2);
    let (cx, cy) = (click.0.max(0.0) as u32, click.1.max(0.0) as u32);
    fill_rect(&mut out, cx.saturating_sub(4), cy, 9, 1, CLICK);
    fill_rect(&mut out, cx, cy.saturating_sub(4), 1, 9, CLICK);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::WindowMask;
    use image::GrayImage;

    #[test]
    fn the_mask_boxes_and_click_land_where_they_belong() {
        let image = RgbImage::from_pixel(100, 80, Rgb([0, 0, 0]));
        let mut mask = GrayImage::new(40, 40);
        mask.put_pixel(10, 10, image::Luma([255]));
        let result = SegmentResult {
            bbox: BBox::new(20.0, 20.0, 30.0, 30.0),
            tight: BBox::new(25.0, 25.0, 20.0, 20.0),
            region: Some(BBox::new(25.0, 25.0, 20.0, 20.0)),
            mask: WindowMask {
                origin: (10, 5),
                mask,
            },
            windows: 1,
            ms: 1.0,
        };
        let out = draw(&image, (35.0, 35.0), &result);
        assert_eq!(*out.get_pixel(20, 15), Rgb([127, 0, 100]), "tinted mask pixel");
        assert_eq!(*out.get_pixel(21, 15), Rgb([0, 0, 0]), "background kept");
        assert_eq!(*out.get_pixel(10, 5), WINDOW);
        assert_eq!(*out.get_pixel(20, 20), TRAINING);
        assert_eq!(*out.get_pixel(26, 26), TIGHT);
        assert_eq!(*out.get_pixel(35, 35), CLICK);
        assert_eq!(*out.get_pixel(39, 35), CLICK);
    }
}

//! Contact sheets: a grid of downscaled frames with their boxes and frame
//! numbers, for a person to judge a sequence or a batch of scenes at a
//! glance. The drawing helpers (boxes, digits) are reusable on any image.

use crate::geometry::BBox;
use image::{Rgb, RgbImage};

/// Ground-truth green.
pub const TRUTH: Rgb<u8> = Rgb([40, 255, 60]);
/// Marker red (absent target, warnings).
pub const ALERT: Rgb<u8> = Rgb([255, 50, 40]);

/// One cell of a contact sheet, already at its final size.
#[derive(Clone, Debug)]
pub struct Tile {
    /// The downscaled image.
    pub image: RgbImage,
    /// Boxes in the tile's pixels, with their colours.
    pub boxes: Vec<(BBox, Rgb<u8>)>,
    /// Caption drawn in the top-left corner (digits, `#`, `-`, space).
    pub caption: String,
    /// Draw a red corner marker (e.g. the target is absent).
    pub flagged: bool,
}

impl Tile {
    /// A tile of `side` pixels wide from a full-size `frame` and boxes in its pixels.
    pub fn new(frame: &RgbImage, boxes: &[(BBox, Rgb<u8>)], caption: String, side: u32) -> Self {
        let scale = side as f64 / frame.width() as f64;
        let height = ((frame.height() as f64 * scale).round() as u32).max(1);
        Self {
            image: crate::resize::rgb(frame, side, height),
            boxes: boxes.iter().map(|(b, c)| (b.scaled(scale, scale), *c)).collect(),
            caption,
            flagged: false,
        }
    }
}

/// `count` indices spread evenly over `0..n` (first and last included).
pub fn evenly_spaced(n: usize, count: usize) -> Vec<usize> {
    match (n, count) {
        (0, _) | (_, 0) => Vec::new(),
        (_, 1) => vec![0],
        _ => {
            let mut v: Vec<usize> = (0..count).map(|k| k * (n - 1) / (count - 1)).collect();
            v.dedup();
            v
        }
    }
}

/// Lays `tiles` out in rows of `columns` on a dark background with 2-pixel
/// gaps and draws their boxes, captions and markers.
pub fn contact_sheet(tiles: &[Tile], columns: usize) -> RgbImage {
    let columns = columns.max(1);
    let cell_w = tiles.iter().map(|t| t.image.width()).max().unwrap_or(1);
    let cell_h = tiles.iter().map(|t| t.image.height()).max().unwrap_or(1);
    let rows = tiles.len().div_ceil(columns).max(1);
    let gap = 2;
    let width = columns as u32 * (cell_w + gap) + gap;
    let height = rows as u32 * (cell_h + gap) + gap;
    let mut sheet = RgbImage::from_pixel(width, height, Rgb([20, 20, 20]));
    for (k, tile) in tiles.iter().enumerate() {
        let x0 = gap + (k % columns) as u32 * (cell_w + gap);
        let y0 = gap + (k / columns) as u32 * (cell_h + gap);
        image::imageops::replace(&mut sheet, &tile.image, x0 as i64, y0 as i64);
        for (b, colour) in &tile.boxes {
            draw_box(
                &mut sheet,
                &BBox::new(b.x + x0 as f64, b.y + y0 as f64, b.w, b.h),
                *colour,
                1,
            );
        }
        fill_rect(
            &mut sheet,
            x0,
            y0,
            4 * tile.caption.len() as u32 * 2 + 4,
            14,
            Rgb([0, 0, 0]),
        );
        draw_text(&mut sheet, x0 + 2, y0 + 2, &tile.caption, Rgb([255, 255, 255]), 2);
        if tile.flagged {
            fill_rect(&mut sheet, x0 + tile.image.width() - 10, y0, 10, 10, ALERT);
        }
    }
    sheet
}

/// Draws the outline of `b` (clipped to the image), `thickness` pixels
/// wide inside the box. A box under a pixel is drawn as one pixel.
pub fn draw_box(img: &mut RgbImage, b: &BBox, colour: Rgb<u8>, thickness: u32) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let x0 = b.x.floor() as i64;
    let y0 = b.y.floor() as i64;
    let x1 = (b.right().ceil() as i64 - 1).max(x0);
    let y1 = (b.bottom().ceil() as i64 - 1).max(y0);
    let mut put = |x: i64, y: i64| {
        if x >= 0 && y >= 0 && x < w && y < h {
            img.put_pixel(x as u32, y as u32, colour);
        }
    };
    for t in 0..thickness as i64 {
        for x in x0..=x1 {
            put(x, y0 + t);
            put(x, y1 - t);
        }
        for y in y0..=y1 {
            put(x0 + t, y);
            put(x1 - t, y);
        }
    }
}

/// Fills a rectangle (clipped to the image).
pub fn fill_rect(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, colour: Rgb<u8>) {
    for yy in y..(y + h).min(img.height()) {
        for xx in x..(x + w).min(img.width()) {
            img.put_pixel(xx, yy, colour);
        }
    }
}

/// 3x5 glyphs, one row per `u8` (3 low bits, leftmost = 4).
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '#' => [5, 7, 5, 7, 5],
        '-' => [0, 0, 7, 0, 0],
        ' ' => [0; 5],
        _ => return None,
    })
}

/// Draws `text` (digits, `#`, `-`, space; other characters are skipped)
/// with its top-left corner at `x, y`, each font pixel `scale` pixels wide.
pub fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, colour: Rgb<u8>, scale: u32) {
    let mut cx = x;
    for g in text.chars().filter_map(glyph) {
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    fill_rect(
                        img,
                        cx + col * scale,
                        y + row as u32 * scale,
                        scale,
                        scale,
                        colour,
                    );
                }
            }
        }
        cx += 4 * scale;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_and_sheets_land_where_expected() {
        let mut img = RgbImage::new(20, 20);
        draw_box(&mut img, &BBox::new(5.0, 5.0, 10.0, 4.0), TRUTH, 1);
        assert_eq!(*img.get_pixel(5, 5), TRUTH);
        assert_eq!(*img.get_pixel(14, 8), TRUTH);
        assert_eq!(*img.get_pixel(10, 7), Rgb([0, 0, 0]));
        assert_eq!(evenly_spaced(10, 4), vec![0, 3, 6, 9]);
        let tile = Tile::new(&img, &[], "#1".into(), 10);
        let sheet = contact_sheet(&[tile.clone(), tile.clone(), tile], 2);
        assert_eq!((sheet.width(), sheet.height()), (2 * 12 + 2, 2 * 12 + 2));
    }
}

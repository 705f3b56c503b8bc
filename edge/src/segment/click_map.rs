//! What the network sees: a square window of the frame around the click,
//! resized to the network's fixed input, as four planes: RGB and the
//! click-distance channel of Xu et al. 2016.
//!
//! The window is what keeps full resolution without a full-resolution
//! network: it starts at [`initial_side`] (near the input size, so small
//! objects are seen at about native resolution) and [`Window::grown`]
//! doubles it while the selected region touches a window edge that is not a
//! frame edge, so large objects are seen whole.

use crate::geometry::BBox;
use crate::resize;
use image::{imageops, RgbImage};

/// Xu et al.'s truncation of the distance channel.
pub const DISTANCE_TRUNCATION: f32 = 255.0;

/// A rectangle of the frame, in whole pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width.
    pub w: u32,
    /// Height.
    pub h: u32,
}

/// The first window's side on a frame of `frame` (width, height) for a
/// network input of `input` pixels: a sixth of the smaller frame dimension,
/// but never under the input, so small objects are not upsampled into blur
/// (on 720-line video, where the scenarios' targets are 10 to 70 px, 120 px:
/// close to native resolution at a 96-pixel input).
pub fn initial_side(frame: (u32, u32), input: usize) -> u32 {
    (frame.0.min(frame.1) / 6).max(input as u32)
}

impl Window {
    /// The `side x side` square centred on `click` (frame coordinates),
    /// moved inside the frame and cut to it where the frame is smaller.
    pub fn around(click: (f64, f64), side: u32, frame: (u32, u32)) -> Self {
        let place = |c: f64, n: u32| {
            let len = side.clamp(1, n);
            let start = (c - len as f64 / 2.0).round().clamp(0.0, (n - len) as f64) as u32;
            (start, len)
        };
        let ((x, w), (y, h)) = (place(click.0, frame.0), place(click.1, frame.1));
        Self { x, y, w, h }
    }

    /// The window of twice the side around `click`, or `None` when this one
    /// already spans the frame.
    pub fn grown(&self, click: (f64, f64), frame: (u32, u32)) -> Option<Self> {
        if self.w >= frame.0 && self.h >= frame.1 {
            return None;
        }
        Some(Self::around(click, 2 * self.w.max(self.h), frame))
    }

    /// True when `bbox` (frame coordinates) reaches an edge of this window
    /// that is not an edge of the frame: the object may go on outside.
    pub fn cuts(&self, bbox: &crate::geometry::BBox, frame: (u32, u32)) -> bool {
        let (x1, y1) = (self.x + self.w, self.y + self.h);
        (self.x > 0 && bbox.x <= self.x as f64)
            || (self.y > 0 && bbox.y <= self.y as f64)
            || (x1 < frame.0 && bbox.right() >= x1 as f64)
            || (y1 < frame.1 && bbox.bottom() >= y1 as f64)
    }

    /// `p` (frame coordinates) in the coordinates of this window resized to
    /// `input x input`.
    pub fn to_input(&self, p: (f64, f64), input: usize) -> (f64, f64) {
        (
            (p.0 - self.x as f64) * input as f64 / self.w as f64,
            (p.1 - self.y as f64) * input as f64 / self.h as f64,
        )
    }
}

/// The window's pixels resized to `input x input` (bilinear).
pub fn crop_resized(image: &RgbImage, window: &Window, input: usize) -> RgbImage {
    if (window.w, window.h) == (input as u32, input as u32) {
        return imageops::crop_imm(image, window.x, window.y, window.w, window.h).to_image();
    }
    let region = BBox::new(window.x as f64, window.y as f64, window.w as f64, window.h as f64);
    resize::rgb_region(image, region, input as u32, input as u32)
}

/// The four input planes, channel-major (4 x S x S for an S x S `patch`):
/// R, G, B as `(v - 128) / 64`, then the click's distance channel. The
/// distance is measured in input pixels and scaled so that half the input
/// side is 255, so the channel is the same at every window size; truncated
/// at [`DISTANCE_TRUNCATION`] and mapped to `[-1, 1]`.
pub fn encode(patch: &RgbImage, click: (f64, f64)) -> Vec<f32> {
    let (w, h) = patch.dimensions();
    let n = (w * h) as usize;
    let mut planes = vec![0f32; 4 * n];
    for (i, p) in patch.pixels().enumerate() {
        for c in 0..3 {
            planes[c * n + i] = (p.0[c] as f32 - 128.0) / 64.0;
        }
    }
    let scale = DISTANCE_TRUNCATION as f64 / (w.min(h) as f64 / 2.0);
    for y in 0..h {
        for x in 0..w {
            let d = ((x as f64 + 0.5 - click.0).hypot(y as f64 + 0.5 - click.1) * scale) as f32;
            planes[3 * n + (y * w + x) as usize] =
                d.min(DISTANCE_TRUNCATION) / (DISTANCE_TRUNCATION / 2.0) - 1.0;
        }
    }
    planes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::BBox;
    use image::Rgb;

    #[test]
    fn windows_stay_inside_the_frame() {
        let frame = (1280, 720);
        assert_eq!(
            Window::around((640.0, 360.0), 120, frame),
            Window {
                x: 580,
                y: 300,
                w: 120,
                h: 120
            }
        );
        assert_eq!(
            Window::around((5.0, 715.0), 120, frame),
            Window {
                x: 0,
                y: 600,
                w: 120,
                h: 120
            }
        );
        // Wider than the frame is tall: the square is cut to the frame's height.
        assert_eq!(
            Window::around((1000.0, 100.0), 960, frame),
            Window {
                x: 320,
                y: 0,
                w: 960,
                h: 720
            }
        );
        assert_eq!(initial_side((1280, 720), 128), 128);
        assert_eq!(initial_side((1920, 1080), 128), 180);
        assert_eq!(initial_side((64, 64), 128), 128);
    }

    #[test]
    fn windows_grow_until_they_span_the_frame() {
        let frame = (720, 720);
        let click = (300.0, 300.0);
        let mut w = Window::around(click, 120, frame);
        let mut sides = vec![w.w];
        while let Some(next) = w.grown(click, frame) {
            w = next;
            sides.push(w.w);
        }
        assert_eq!(sides, [120, 240, 480, 720]);
        assert_eq!(
            w,
            Window {
                x: 0,
                y: 0,
                w: 720,
                h: 720
            }
        );
    }

    #[test]
    fn only_inner_window_edges_cut_an_object() {
        let frame = (720, 720);
        let w = Window {
            x: 0,
            y: 100,
            w: 200,
            h: 200,
        };
        // Touches the left edge, which is the frame's: not cut.
        assert!(!w.cuts(&BBox::new(0.0, 150.0, 50.0, 50.0), frame));
        assert!(w.cuts(&BBox::new(20.0, 100.0, 50.0, 50.0), frame));
        assert!(w.cuts(&BBox::new(150.0, 150.0, 50.0, 50.0), frame));
        assert!(!w.cuts(&BBox::new(150.0, 150.0, 49.0, 50.0), frame));
    }

    #[test]
    fn distance_channel_is_zero_distance_at_the_click_and_truncates() {
        let patch = RgbImage::from_pixel(64, 64, Rgb([192, 128, 64]));
        let planes = encode(&patch, (10.5, 20.5));
        let n = 64 * 64;
        assert_eq!(&planes[..1], &[1.0]);
        assert_eq!(planes[n], 0.0);
        assert_eq!(planes[2 * n], -1.0);
        let d = |x: usize, y: usize| planes[3 * n + y * 64 + x];
        assert_eq!(d(10, 20), -1.0);
        // 8 input pixels at 255 / 32 per pixel: 63.75 of 255.
        assert!((d(18, 20) - (63.75 / 127.5 - 1.0)).abs() < 1e-5, "{}", d(18, 20));
        assert_eq!(d(63, 63), 1.0);
    }

    #[test]
    fn input_coordinates_follow_the_resize() {
        let w = Window {
            x: 100,
            y: 50,
            w: 256,
            h: 256,
        };
        assert_eq!(w.to_input((228.0, 178.0), 128), (64.0, 64.0));
        let image = RgbImage::from_fn(400, 400, |x, _| Rgb([(x / 2) as u8, 0, 0]));
        let patch = crop_resized(&image, &w, 128);
        assert_eq!(patch.dimensions(), (128, 128));
        let left = patch.get_pixel(0, 0).0[0] as i32;
        assert!((left - 50).abs() <= 1, "{left}");
    }
}

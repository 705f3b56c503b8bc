//! The paper's post-processing (Section III-B), from a binary mask to the
//! box that trains the detector:
//! 1. the mask's connected regions (8-connectivity);
//! 2. the region the click landed in or, when it landed on background, the
//!    region closest to the click;
//! 3. the smallest box around that region; with no region at all, a
//!    [`FALLBACK_SIDE`] x [`FALLBACK_SIDE`] box centred on the click;
//! 4. when the box's smaller side is under a tenth of the image dimension
//!    (read as the smaller of the frame's width and height), both sides grow
//!    by 20 % about the centre, because the segmenter tends to cut long,
//!    thin objects short;
//! 5. the box clipped to the frame.

use crate::geometry::BBox;
use image::GrayImage;

/// Side of the box made when the mask has no region.
pub const FALLBACK_SIDE: f64 = 20.0;

/// A box whose smaller side is under this share of the frame's smaller
/// dimension is enlarged.
pub const THIN_SHARE: f64 = 0.1;

/// Growth of both sides of a thin box.
pub const THIN_GROWTH: f64 = 1.2;

/// Growth of both sides of the region's box for a tracker to start from
/// ([`track_box`]).
pub const TRACK_GROWTH: f64 = 1.05;

/// A binary mask over a window of the frame: non-zero pixels are object.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowMask {
    /// The window's top-left pixel in the frame.
    pub origin: (u32, u32),
    /// The mask, one pixel per frame pixel of the window.
    pub mask: GrayImage,
}

/// The connected regions of a mask.
#[derive(Clone, Debug, PartialEq)]
pub struct Regions {
    width: u32,
    height: u32,
    /// Per pixel, row-major: 0 for background, `k + 1` for region `k`.
    labels: Vec<u32>,
    count: u32,
}

impl Regions {
    /// Labels the 8-connected regions of `mask`'s non-zero pixels in
    /// row-major order of their first pixel.
    pub fn label(mask: &GrayImage) -> Self {
        let (width, height) = mask.dimensions();
        let (w, h) = (width as usize, height as usize);
        let fg = mask.as_raw();
        let mut labels = vec![0u32; w * h];
        let mut count = 0;
        let mut stack = Vec::new();
        for start in 0..w * h {
            if fg[start] == 0 || labels[start] != 0 {
                continue;
            }
            count += 1;
            labels[start] = count;
            stack.push(start);
            while let Some(i) = stack.pop() {
                let (x, y) = (i % w, i / w);
                for ny in y.saturating_sub(1)..(y + 2).min(h) {
                    for nx in x.saturating_sub(1)..(x + 2).min(w) {
                        let j = ny * w + nx;
                        if fg[j] != 0 && labels[j] == 0 {
                            labels[j] = count;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        Self {
            width,
            height,
            labels,
            count,
        }
    }

    /// Number of regions.
    pub fn count(&self) -> usize {
        self.count as usize
    }

    /// The region (0-based) containing the pixel under `click` (mask
    /// coordinates, continuous) or else the one with the pixel whose centre
    /// is closest to it (the first in row-major order on a tie); `None`
    /// without regions.
    pub fn select(&self, click: (f64, f64)) -> Option<usize> {
        let w = self.width as usize;
        let (cx, cy) = (click.0.floor(), click.1.floor());
        if (0.0..self.width as f64).contains(&cx) && (0.0..self.height as f64).contains(&cy) {
            let label = self.labels[cy as usize * w + cx as usize];
            if label != 0 {
                return Some(label as usize - 1);
            }
        }
        let mut best: Option<(f64, u32)> = None;
        for (i, &label) in self.labels.iter().enumerate() {
            if label == 0 {
                continue;
            }
            let (px, py) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let d = (px - click.0).powi(2) + (py - click.1).powi(2);
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, label));
            }
        }
        best.map(|(_, label)| label as usize - 1)
    }

    /// The smallest box around region `k` (mask coordinates, pixel edges).
    pub fn bbox(&self, k: usize) -> Option<BBox> {
        let w = self.width as usize;
        let label = k as u32 + 1;
        let mut extent: Option<(usize, usize, usize, usize)> = None;
        for (i, _) in self.labels.iter().enumerate().filter(|(_, &l)| l == label) {
            let (x, y) = (i % w, i / w);
            let e = extent.get_or_insert((x, y, x, y));
            *e = (e.0.min(x), e.1.min(y), e.2.max(x), e.3.max(y));
        }
        extent.map(|(x0, y0, x1, y1)| {
            BBox::from_corners(x0 as f64, y0 as f64, x1 as f64 + 1.0, y1 as f64 + 1.0)
        })
    }
}

/// The box of the region [`Regions::select`] picks for `click` (frame
/// coordinates), in frame coordinates, before steps 3 to 5; `None` when the
/// mask is empty.
pub fn region_box(window: &WindowMask, click: (f64, f64)) -> Option<BBox> {
    let (ox, oy) = (window.origin.0 as f64, window.origin.1 as f64);
    let regions = Regions::label(&window.mask);
    let k = regions.select((click.0 - ox, click.1 - oy))?;
    regions.bbox(k).map(|b| BBox::new(b.x + ox, b.y + oy, b.w, b.h))
}

/// Steps 3 and 5 without step 4: the region's box, or the fallback box when
/// there is none, clipped to the `frame` (width, height). The segmenter's
/// quality is measured on this tight box (`mean_tight_iou`): the 20 % rule
/// is the detector's training convention, not the object's extent.
pub fn tight_box(region: Option<BBox>, click: (f64, f64), frame: (u32, u32)) -> BBox {
    clip_keeping_click(region.unwrap_or_else(|| fallback(click)), click, frame)
}

/// Steps 3 to 5: the fallback box when there is no region, the thin-box
/// enlargement and the clip to the `frame` (width, height).
pub fn finish_box(region: Option<BBox>, click: (f64, f64), frame: (u32, u32)) -> BBox {
    let mut b = region.unwrap_or_else(|| fallback(click));
    if b.w.min(b.h) < THIN_SHARE * frame.0.min(frame.1) as f64 {
        b = b.grown(THIN_GROWTH);
    }
    clip_keeping_click(b, click, frame)
}

/// The [`FALLBACK_SIDE`] square centred on the click.
fn fallback(click: (f64, f64)) -> BBox {
    BBox::from_center(click.0, click.1, FALLBACK_SIDE, FALLBACK_SIDE)
}

/// `b` clipped to the `frame`. A click inside the frame always leaves some
/// box: when nothing of `b` is left, the click's own pixel.
fn clip_keeping_click(b: BBox, click: (f64, f64), frame: (u32, u32)) -> BBox {
    let (fw, fh) = (frame.0 as f64, frame.1 as f64);
    b.clip(fw, fh).unwrap_or_else(|| {
        BBox::new(
            click.0.floor().clamp(0.0, fw - 1.0),
            click.1.floor().clamp(0.0, fh - 1.0),
            1.0,
            1.0,
        )
    })
}

/// The box a tracker starts from for a click: the clicked region's box
/// grown by [`TRACK_GROWTH`] and clipped to the `frame`, or `trained` (the
/// paper's box) when there is no region. The paper's 20 % growth of thin
/// boxes helps the detector's training but starts a tracker at an IoU of
/// at most 0.69 with the object, so a little drift then crosses the
/// scripted user's 0.5. Over the 20 rendered folders of seeds 1-5 (`track
/// --init click|region`), tracking clicks fall from 634 with the paper's
/// box to 555, 504, 521 and 578 with growths of 1, 1.05, 1.1 and 1.15.
pub fn track_box(region: Option<BBox>, trained: BBox, frame: (u32, u32)) -> BBox {
    region
        .and_then(|r| r.grown(TRACK_GROWTH).clip(frame.0 as f64, frame.1 as f64))
        .unwrap_or(trained)
}

/// The whole post-processing: the box for `click` (frame coordinates) from
/// `window`'s mask on a frame of size `frame`.
pub fn click_box(window: &WindowMask, click: (f64, f64), frame: (u32, u32)) -> BBox {
    finish_box(region_box(window, click), click, frame)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// A `w x h` mask with the given filled rectangles (x0, y0, x1, y1 exclusive).
    fn mask(w: u32, h: u32, rects: &[(u32, u32, u32, u32)]) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let inside = rects
                .iter()
                .any(|&(x0, y0, x1, y1)| (x0..x1).contains(&x) && (y0..y1).contains(&y));
            Luma([if inside { 255 } else { 0 }])
        })
    }

    #[test]
    fn the_track_box_is_the_region_grown_a_little_or_the_trained_box() {
        let trained = BBox::new(1.0, 2.0, 30.0, 30.0);
        let region = BBox::new(100.0, 100.0, 20.0, 10.0);
        let b = track_box(Some(region), trained, (640, 480));
        assert_eq!(b.center(), region.center());
        assert!((b.w - 21.0).abs() < 1e-9 && (b.h - 10.5).abs() < 1e-9, "{b:?}");
        assert_eq!(track_box(None, trained, (640, 480)), trained);
        // Clipped at the frame's edge.
        let edge = track_box(Some(BBox::new(630.0, 0.0, 10.0, 10.0)), trained, (640, 480));
        assert!(edge.x + edge.w <= 640.0 && edge.y >= 0.0, "{edge:?}");
    }

    #[test]
    fn regions_are_eight_connected() {
        // Two squares touching only at a corner form one region; a third apart.
        let m = mask(20, 20, &[(0, 0, 3, 3), (3, 3, 6, 6), (10, 10, 12, 12)]);
        let r = Regions::label(&m);
        assert_eq!(r.count(), 2);
        assert_eq!(r.bbox(0), Some(BBox::new(0.0, 0.0, 6.0, 6.0)));
        assert_eq!(r.bbox(1), Some(BBox::new(10.0, 10.0, 2.0, 2.0)));
        assert_eq!(r.bbox(2), None);
    }

    #[test]
    fn the_clicked_region_wins_over_a_bigger_one() {
        let window = WindowMask {
            origin: (100, 50),
            mask: mask(200, 200, &[(10, 10, 110, 110), (150, 20, 160, 190)]),
        };
        // A click inside the thin right region, in frame coordinates.
        let b = region_box(&window, (100.0 + 155.5, 50.0 + 100.2)).unwrap();
        assert_eq!(b, BBox::new(250.0, 70.0, 10.0, 170.0));
        let b = region_box(&window, (100.0 + 12.0, 50.0 + 108.9)).unwrap();
        assert_eq!(b, BBox::new(110.0, 60.0, 100.0, 100.0));
    }

    #[test]
    fn a_click_on_background_takes_the_closest_region() {
        let m = mask(100, 100, &[(0, 0, 30, 30), (60, 40, 70, 50)]);
        let window = WindowMask {
            origin: (0, 0),
            mask: m,
        };
        // 15.5 px from the small region's nearest pixel centre, 21.9 px from the big one's.
        assert_eq!(
            region_box(&window, (45.0, 45.0)),
            Some(BBox::new(60.0, 40.0, 10.0, 10.0))
        );
        assert_eq!(
            region_box(&window, (20.0, 40.0)),
            Some(BBox::new(0.0, 0.0, 30.0, 30.0))
        );
        // Clicks off the window still find the closest region.
        assert_eq!(
            region_box(&window, (150.0, 45.0)),
            Some(BBox::new(60.0, 40.0, 10.0, 10.0))
        );
    }

    #[test]
    fn an_empty_mask_gives_the_enlarged_fallback_box() {
        let window = WindowMask {
            origin: (0, 0),
            mask: mask(50, 50, &[]),
        };
        assert_eq!(region_box(&window, (25.0, 25.0)), None);
        // 20 x 20 is thin next to a 720 frame: it grows to 24 x 24.
        let b = click_box(&window, (300.0, 200.0), (720, 720));
        assert_eq!(b, BBox::new(288.0, 188.0, 24.0, 24.0));
        // On a 150-pixel frame 20 >= 15: no growth.
        assert_eq!(
            finish_box(None, (70.0, 70.0), (150, 150)),
            BBox::new(60.0, 60.0, 20.0, 20.0)
        );
    }

    #[test]
    fn the_tight_box_is_the_region_or_the_fallback_without_growth() {
        let region = BBox::new(100.0, 100.0, 30.0, 20.0);
        assert_eq!(tight_box(Some(region), (0.0, 0.0), (720, 720)), region);
        assert_eq!(
            tight_box(None, (300.0, 200.0), (720, 720)),
            BBox::new(290.0, 190.0, 20.0, 20.0)
        );
        assert_eq!(
            tight_box(None, (0.0, 0.0), (720, 720)),
            BBox::new(0.0, 0.0, 10.0, 10.0)
        );
    }

    #[test]
    fn thin_boxes_grow_by_a_fifth_about_their_centre() {
        // The smaller frame dimension (720) sets the threshold: 72 px.
        let thin = finish_box(
            Some(BBox::new(100.0, 100.0, 300.0, 50.0)),
            (0.0, 0.0),
            (1280, 720),
        );
        assert_eq!(thin, BBox::new(70.0, 95.0, 360.0, 60.0));
        let wide = BBox::new(100.0, 100.0, 300.0, 72.0);
        assert_eq!(finish_box(Some(wide), (0.0, 0.0), (1280, 720)), wide);
    }

    #[test]
    fn boxes_are_clipped_to_the_frame() {
        let b = finish_box(Some(BBox::new(0.0, 690.0, 40.0, 30.0)), (5.0, 700.0), (720, 720));
        // Grown to 48 x 36 about (20, 705), then clipped at the left and bottom.
        assert_eq!(b, BBox::new(0.0, 687.0, 44.0, 33.0));
        let corner = finish_box(None, (0.0, 0.0), (720, 720));
        assert_eq!(corner, BBox::new(0.0, 0.0, 12.0, 12.0));
    }
}

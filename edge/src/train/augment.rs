//! Data augmentation of Section III-A: random crop keeping at least a quarter
//! of the box, mirror with p = 0.5, hue / saturation / contrast / brightness
//! jitter, and (pretraining, and the online batch's rescaled frame) shrinking
//! onto a canvas of the mean colour.

use crate::detect::detector::MEAN_RGB;
use crate::geometry::BBox;
use crate::resize;
use image::{imageops, Rgb, RgbImage};
use rand::Rng;

/// A training image and its object boxes, in its pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// The image.
    pub image: RgbImage,
    /// Object boxes.
    pub boxes: Vec<BBox>,
}

/// Share of each box a random crop must keep (the paper's "minimum IoU of the
/// crop to the box" is, in the SSD-TensorFlow code it used, TensorFlow's
/// `min_object_covered`: the covered fraction of the box). Boxes covered less
/// are dropped from the crop.
pub const MIN_COVERED: f64 = 0.25;

/// Tries at finding a valid crop before the image is left uncropped.
const CROP_TRIES: usize = 50;

/// The pretraining shrink factor and its probability.
pub const PRETRAIN_SHRINK: f64 = 0.25;

/// The full pretraining augmentation: jitter (with `light`, as
/// [`photometric`]'s), shrink to 1/4 with p = 0.5, crop, mirror.
pub fn pretraining(sample: &Sample, light: f32, rng: &mut impl Rng) -> Sample {
    let mut s = photometric(sample.clone(), light, rng);
    if rng.random_bool(0.5) {
        s = shrink_onto_canvas(&s, PRETRAIN_SHRINK, rng);
    }
    mirror(random_crop(&s, rng), rng)
}

/// What the online batch's duplicates show of their frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DuplicateView {
    /// The paper's: a random crop ([`random_crop`]'s ranges), which zooms in
    /// by up to 3.2x and may keep as little as [`MIN_COVERED`] of the box.
    #[default]
    Cropped,
    /// Beyond the paper: the whole frame, jittered and mirrored, so the
    /// duplicates keep the object whole and at its size. It suits a test
    /// phase of small targets: person-finder's peak doubles (`toot
    /// --strategy bbox --runs 1`, seeds 1-5: P_max 0.17-0.23 against
    /// 0.08-0.12), while car-chaser's falls by 0.03-0.06
    /// (docs/decisions/no-crop.md).
    Whole,
}

/// How the online batch is augmented beyond its raw frame; the default is
/// the paper's batch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BatchAugment {
    /// How much of its frame a duplicate shows.
    pub view: DuplicateView,
    /// Largest relative change of the light's red and blue gains in the
    /// duplicates' [`photometric`] jitter; 0, the paper's jitter, leaves the
    /// light's colour.
    pub light: f32,
    /// Decoys pasted onto the shrunk copy ([`paste_decoys`]); 0 is the
    /// paper's batch.
    pub decoys: usize,
}

/// The augmentation of the online batch's duplicates: cropped as
/// `augment.view` says, then scaled to `side` x `side` (the detector's
/// input), then jitter (with `augment.light`) and mirror. The jitter is a
/// per-pixel map, so applying it after the crop and the resize changes
/// nothing but the number of pixels it runs on (a 720-line frame has 5.8
/// times as many as a 300-pixel input). The crop is read straight from
/// `sample`'s pixels while scaling, never copied out.
pub fn online(sample: &Sample, side: u32, augment: BatchAugment, rng: &mut impl Rng) -> Sample {
    let region = match augment.view {
        DuplicateView::Cropped => crop_region(sample, rng),
        DuplicateView::Whole => None,
    };
    let cropped = match region {
        Some((crop, boxes)) => {
            let (fx, fy) = (side as f64 / crop.w, side as f64 / crop.h);
            Sample {
                image: resize::rgb_region(&sample.image, crop, side, side),
                boxes: boxes.iter().map(|b| b.scaled(fx, fy)).collect(),
            }
        }
        None => resized(sample, side),
    };
    mirror(photometric(cropped, augment.light, rng), rng)
}

/// `sample` scaled to `side` x `side`, its boxes with it.
pub fn resized(sample: &Sample, side: u32) -> Sample {
    let (w, h) = sample.image.dimensions();
    if (w, h) == (side, side) {
        return sample.clone();
    }
    let (fx, fy) = (side as f64 / w as f64, side as f64 / h as f64);
    Sample {
        image: resize::rgb(&sample.image, side, side),
        boxes: sample
            .boxes
            .iter()
            .map(|b| BBox::new(b.x * fx, b.y * fy, b.w * fx, b.h * fy))
            .collect(),
    }
}

/// A random crop of 10 % to 100 % of the area with aspect ratio 0.6 to 1.67
/// (SSD-TensorFlow's ranges) that keeps [`MIN_COVERED`] of every box, the
/// boxes clipped to it. Without boxes any such crop is valid; when none is
/// found in `CROP_TRIES` (50) tries, the sample is left whole.
pub fn random_crop(sample: &Sample, rng: &mut impl Rng) -> Sample {
    match crop_region(sample, rng) {
        Some((crop, boxes)) => Sample {
            image: imageops::crop_imm(
                &sample.image,
                crop.x as u32,
                crop.y as u32,
                crop.w as u32,
                crop.h as u32,
            )
            .to_image(),
            boxes,
        },
        None => sample.clone(),
    }
}

/// [`random_crop`]'s choice: the crop (whole pixels, inside the image) and
/// the boxes clipped to it in its coordinates, or `None` when no try fits.
fn crop_region(sample: &Sample, rng: &mut impl Rng) -> Option<(BBox, Vec<BBox>)> {
    let (w, h) = (sample.image.width() as f64, sample.image.height() as f64);
    for _ in 0..CROP_TRIES {
        let area = rng.random_range(0.1..=1.0) * w * h;
        let ratio = rng.random_range(0.6f64..1.67);
        let (cw, ch) = (
            (area * ratio).sqrt().min(w).floor(),
            (area / ratio).sqrt().min(h).floor(),
        );
        if cw < 1.0 || ch < 1.0 {
            continue;
        }
        let (cx, cy) = (
            rng.random_range(0.0..=w - cw).floor(),
            rng.random_range(0.0..=h - ch).floor(),
        );
        let crop = BBox::new(cx, cy, cw, ch);
        let covered = |b: &BBox| b.intersection(&crop).map_or(0.0, |i| i.area()) / b.area();
        if sample.boxes.iter().any(|b| covered(b) < MIN_COVERED) {
            continue;
        }
        let boxes = sample
            .boxes
            .iter()
            .filter_map(|b| b.intersection(&crop))
            .map(|b| BBox::new(b.x - cx, b.y - cy, b.w, b.h))
            .collect();
        return Some((crop, boxes));
    }
    None
}

/// Horizontal mirror with p = 0.5, in place.
pub fn mirror(mut sample: Sample, rng: &mut impl Rng) -> Sample {
    if !rng.random_bool(0.5) {
        return sample;
    }
    let w = sample.image.width() as f64;
    imageops::flip_horizontal_in_place(&mut sample.image);
    for b in &mut sample.boxes {
        *b = BBox::new(w - b.right(), b.y, b.w, b.h);
    }
    sample
}

/// The image scaled by `factor` (<= 1) placed at a random spot of a canvas of
/// its own size in [`MEAN_RGB`], the boxes moved with it.
pub fn shrink_onto_canvas(sample: &Sample, factor: f64, rng: &mut impl Rng) -> Sample {
    let (w, h) = sample.image.dimensions();
    let (sw, sh) = (
        ((w as f64 * factor).round() as u32).max(1),
        ((h as f64 * factor).round() as u32).max(1),
    );
    let small = resize::rgb(&sample.image, sw, sh);
    let (ox, oy) = (rng.random_range(0..=w - sw), rng.random_range(0..=h - sh));
    let mut canvas = RgbImage::from_pixel(w, h, Rgb(MEAN_RGB.map(|c| c as u8)));
    imageops::replace(&mut canvas, &small, ox as i64, oy as i64);
    let (fx, fy) = (sw as f64 / w as f64, sh as f64 / h as f64);
    let boxes = sample
        .boxes
        .iter()
        .map(|b| BBox::new(ox as f64 + b.x * fx, oy as f64 + b.y * fy, b.w * fx, b.h * fy))
        .collect();
    Sample { image: canvas, boxes }
}

/// Smallest hue rotation of a decoy, in degrees of YIQ's chroma plane (a
/// quarter turn: orange becomes green or violet, blue becomes orange or
/// green), far outside the ±18 degrees of [`photometric`]'s jitter, so a decoy
/// is never a colour the jitter gives the target itself.
pub const DECOY_MIN_HUE: f32 = 90.0;

/// Tries at placing a decoy clear of the target before it is left out.
const DECOY_TRIES: usize = 20;

/// Beyond the paper: pastes `count` decoys onto `sample`, each a copy of the
/// target cut from `frame` at `bbox`, its hue rotated by a random angle of
/// [`DECOY_MIN_HUE`] to 180 degrees either way, scaled to the size of
/// `sample`'s first box (the target there) and placed where it does not
/// touch that box. The boxes are unchanged, so the decoys are background:
/// the rounds learn that the target's shape in another colour is not the
/// target, which the frames themselves seldom show (a blue car with the
/// target's stripes, a red roof of its size). A decoy as large as the image
/// is left out.
pub fn paste_decoys(sample: &mut Sample, frame: &RgbImage, bbox: BBox, count: usize, rng: &mut impl Rng) {
    let Some(&target) = sample.boxes.first() else {
        return;
    };
    let (w, h) = sample.image.dimensions();
    let (dw, dh) = ((target.w.round() as u32).max(1), (target.h.round() as u32).max(1));
    if count == 0 || dw >= w || dh >= h {
        return;
    }
    // One scaled copy of the target; each decoy only turns its colours.
    let copy = resize::rgb_region(frame, bbox, dw, dh);
    for _ in 0..count {
        let spot = (0..DECOY_TRIES)
            .map(|_| (rng.random_range(0..=w - dw), rng.random_range(0..=h - dh)))
            .find(|&(x, y)| {
                BBox::new(x as f64, y as f64, dw as f64, dh as f64)
                    .intersection(&target)
                    .is_none()
            });
        let Some((x, y)) = spot else { continue };
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let hue = ColourMap::hue_rotation(sign * rng.random_range(DECOY_MIN_HUE..=180.0));
        let mut decoy = copy.clone();
        decoy.pixels_mut().for_each(|p| p.0 = hue.apply(p.0));
        imageops::replace(&mut sample.image, &decoy, x.into(), y.into());
    }
}

/// A per-pixel colour change: channel gains and a brightness offset, then
/// saturation and hue on the chroma plane of YIQ (scale, rotate).
struct ColourMap {
    gains: [f32; 3],
    brightness: f32,
    saturation: f32,
    /// Sine and cosine of the hue rotation.
    sin: f32,
    cos: f32,
}

impl ColourMap {
    /// A rotation of the hue by `degrees` alone.
    fn hue_rotation(degrees: f32) -> Self {
        let (sin, cos) = degrees.to_radians().sin_cos();
        Self {
            gains: [1.0; 3],
            brightness: 0.0,
            saturation: 1.0,
            sin,
            cos,
        }
    }

    fn apply(&self, pixel: [u8; 3]) -> [u8; 3] {
        let Self {
            gains,
            brightness,
            saturation,
            sin,
            cos,
        } = *self;
        let [r, g, b] = [0, 1, 2].map(|c| f32::from(pixel[c]) * gains[c] + brightness);
        let y = 0.299 * r + 0.587 * g + 0.114 * b;
        let (i, q) = (
            0.596 * r - 0.274 * g - 0.322 * b,
            0.211 * r - 0.523 * g + 0.312 * b,
        );
        let (i, q) = (saturation * (i * cos - q * sin), saturation * (i * sin + q * cos));
        [
            y + 0.956 * i + 0.621 * q,
            y - 0.272 * i - 0.647 * q,
            y - 1.106 * i + 1.703 * q,
        ]
        .map(rounded_byte)
    }
}

/// SSD's photometric distortion: each of brightness (+-32), contrast
/// (x 0.5..1.5), saturation (x 0.5..1.5) and hue (+-18 degrees) with p = 0.5.
/// With `light` > 0, beyond SSD, the colour of the light changes too (with
/// p = 0.5): the red and blue channels are scaled by gains drawn from
/// `1 +- light` each, green fixed, as a warmer or cooler sun or another
/// white balance would. Boxes are unchanged; the pixels change in place.
pub fn photometric(mut sample: Sample, light: f32, rng: &mut impl Rng) -> Sample {
    let mut maybe = |lo: f32, hi: f32, identity: f32| {
        if rng.random_bool(0.5) {
            rng.random_range(lo..hi)
        } else {
            identity
        }
    };
    let brightness = maybe(-32.0, 32.0, 0.0);
    let contrast = maybe(0.5, 1.5, 1.0);
    let saturation = maybe(0.5, 1.5, 1.0);
    let (sin, cos) = maybe(-18.0, 18.0, 0.0).to_radians().sin_cos();
    // Drawn only when asked for, so that `light` 0 draws the numbers SSD's
    // jitter always drew.
    let [red, blue] = if light > 0.0 && rng.random_bool(0.5) {
        [(); 2].map(|()| rng.random_range(1.0 - light..1.0 + light))
    } else {
        [1.0; 2]
    };
    let map = ColourMap {
        gains: [red * contrast, contrast, blue * contrast],
        brightness,
        saturation,
        sin,
        cos,
    };
    sample.image.pixels_mut().for_each(|p| p.0 = map.apply(p.0));
    sample
}

/// `c.round().clamp(0.0, 255.0) as u8`, exactly, without a call to libm's
/// `roundf` per channel (`f32::round` compiles to one on x86-64's baseline,
/// and it was a third of [`photometric`]'s time). After the clamp the
/// truncation is the floor and the fraction is exact.
fn rounded_byte(c: f32) -> u8 {
    let c = c.clamp(0.0, 255.0);
    let floor = c as u8;
    floor + u8::from(c - f32::from(floor) >= 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A 64 x 48 image, black except a white box at 20..30 x 10..26.
    fn sample() -> Sample {
        let b = BBox::new(20.0, 10.0, 10.0, 16.0);
        let image = RgbImage::from_fn(64, 48, |x, y| {
            if (20..30).contains(&x) && (10..26).contains(&y) {
                Rgb([255, 255, 255])
            } else {
                Rgb([0, 0, 0])
            }
        });
        Sample {
            image,
            boxes: vec![b],
        }
    }

    #[test]
    fn rounded_byte_is_round_then_clamp() {
        let halves = (-2..258).map(|k| k as f32 + 0.5);
        let edges = halves.flat_map(|h| [h.next_down(), h, h.next_up()]);
        let sweep = (-300..26_100).map(|i| i as f32 * 0.01);
        for c in edges
            .chain(sweep)
            .chain([f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0])
        {
            assert_eq!(rounded_byte(c), c.round().clamp(0.0, 255.0) as u8, "{c}");
        }
    }

    /// The bounding box of the white pixels.
    fn white(image: &RgbImage) -> BBox {
        let pts: Vec<(u32, u32)> = image
            .enumerate_pixels()
            .filter(|p| p.2 .0[0] > 200)
            .map(|p| (p.0, p.1))
            .collect();
        let (x0, x1) = (
            pts.iter().map(|p| p.0).min().unwrap(),
            pts.iter().map(|p| p.0).max().unwrap(),
        );
        let (y0, y1) = (
            pts.iter().map(|p| p.1).min().unwrap(),
            pts.iter().map(|p| p.1).max().unwrap(),
        );
        BBox::from_corners(x0 as f64, y0 as f64, x1 as f64 + 1.0, y1 as f64 + 1.0)
    }

    #[test]
    fn geometric_augmentations_move_boxes_with_the_pixels() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let s = sample();
        for _ in 0..20 {
            let c = random_crop(&s, &mut rng);
            assert_eq!(c.boxes.len(), 1);
            let kept = c.boxes[0].area() / s.boxes[0].area();
            assert!(kept >= MIN_COVERED - 1e-9, "{kept}");
            assert_eq!(white(&c.image), c.boxes[0]);
            let m = mirror(c, &mut rng);
            assert_eq!(white(&m.image), m.boxes[0]);
        }
        let shrunk = shrink_onto_canvas(&s, 0.5, &mut rng);
        assert_eq!(shrunk.image.dimensions(), (64, 48));
        let (got, want) = (white(&shrunk.image), shrunk.boxes[0]);
        assert!(
            (got.x - want.x).abs() <= 1.0 && (got.w - want.w).abs() <= 1.0,
            "{got:?} {want:?}"
        );
        assert_eq!(want.w, 5.0);
        assert_eq!(*shrunk.image.get_pixel(0, 0), *shrunk.image.get_pixel(63, 47));
    }

    #[test]
    fn photometric_jitter_keeps_boxes_and_changes_pixels() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let s = Sample {
            image: RgbImage::from_pixel(8, 8, Rgb([200, 60, 30])),
            boxes: sample().boxes,
        };
        let changed = (0..10)
            .filter(|_| photometric(s.clone(), 0.0, &mut rng).image != s.image)
            .count();
        assert!(changed >= 5, "{changed}");
        assert_eq!(photometric(s.clone(), 0.0, &mut rng).boxes, s.boxes);
    }

    /// The hue of a colour on YIQ's chroma plane, in degrees.
    fn hue(p: [u8; 3]) -> f32 {
        let [r, g, b] = p.map(f32::from);
        let (i, q) = (
            0.596 * r - 0.274 * g - 0.322 * b,
            0.211 * r - 0.523 * g + 0.312 * b,
        );
        q.atan2(i).to_degrees()
    }

    #[test]
    fn decoys_are_the_target_in_another_colour_away_from_it() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let orange = Rgb([230, 120, 20]);
        let grey = Rgb([90, 90, 90]);
        let target = BBox::new(40.0, 30.0, 20.0, 12.0);
        let inside = |b: &BBox, x: u32, y: u32| {
            let (x, y) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            (b.x..b.right()).contains(&x) && (b.y..b.bottom()).contains(&y)
        };
        let frame = RgbImage::from_fn(120, 90, |x, y| if inside(&target, x, y) { orange } else { grey });
        // The shrunk copy: the target at half size on a grey canvas.
        let small = BBox::new(10.0, 50.0, 10.0, 6.0);
        let shrunk = Sample {
            image: RgbImage::from_fn(120, 90, |x, y| if inside(&small, x, y) { orange } else { grey }),
            boxes: vec![small],
        };
        for count in [0, 1, 3] {
            let mut s = shrunk.clone();
            paste_decoys(&mut s, &frame, target, count, &mut rng);
            assert_eq!(s.boxes, shrunk.boxes, "decoys are background");
            let changed: Vec<(u32, u32, [u8; 3])> = s
                .image
                .enumerate_pixels()
                .filter(|(x, y, p)| **p != *shrunk.image.get_pixel(*x, *y))
                .map(|(x, y, p)| (x, y, p.0))
                .collect();
            // Each decoy is a target-sized patch of one rotated colour
            // outside the target (overlapping decoys may hide each other).
            assert!(changed.len() <= count * 60 && (count == 0) == changed.is_empty());
            for &(x, y, p) in &changed {
                assert!(!inside(&small, x, y));
                let turn = (hue(p) - hue(orange.0)).rem_euclid(360.0);
                assert!(
                    (DECOY_MIN_HUE - 1.0..=361.0 - DECOY_MIN_HUE).contains(&turn),
                    "{p:?}"
                );
            }
        }
        // A target as large as the image leaves no room.
        let mut whole = Sample {
            image: frame.clone(),
            boxes: vec![BBox::new(0.0, 0.0, 120.0, 90.0)],
        };
        paste_decoys(&mut whole, &frame, target, 2, &mut rng);
        assert_eq!(whole.image, frame);
    }

    #[test]
    fn only_the_light_jitter_tints_a_grey_image() {
        // Brightness, contrast, saturation and hue keep grey grey; a
        // coloured light does not.
        let grey = Sample {
            image: RgbImage::from_pixel(4, 4, Rgb([128, 128, 128])),
            boxes: Vec::new(),
        };
        let tinted = |light: f32, rng: &mut ChaCha8Rng| {
            let p = photometric(grey.clone(), light, rng).image.get_pixel(0, 0).0;
            p[0] != p[1] || p[1] != p[2]
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        assert!((0..40).all(|_| !tinted(0.0, &mut rng)));
        let n = (0..40).filter(|_| tinted(0.3, &mut rng)).count();
        assert!((5..40).contains(&n), "{n} of 40 tinted");
    }

    /// Whole-frame duplicates with a light jitter of `light`.
    fn whole(light: f32) -> BatchAugment {
        BatchAugment {
            view: DuplicateView::Whole,
            light,
            ..BatchAugment::default()
        }
    }

    #[test]
    fn whole_duplicates_keep_the_box_at_the_input_scale() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let whole = whole(0.0);
        // 64 x 48 -> 32 x 32: the 10 x 16 box becomes 5 x 32/3, mirrored or not.
        let (scaled, mirrored) = (
            BBox::new(10.0, 10.0 * 2.0 / 3.0, 5.0, 16.0 * 2.0 / 3.0),
            BBox::new(17.0, 10.0 * 2.0 / 3.0, 5.0, 16.0 * 2.0 / 3.0),
        );
        let mut seen = [false; 2];
        for _ in 0..20 {
            let out = online(&sample(), 32, whole, &mut rng);
            assert_eq!(out.image.dimensions(), (32, 32));
            let b = out.boxes[0];
            assert!(b.is_close(&scaled, 1e-9) || b.is_close(&mirrored, 1e-9), "{b:?}");
            seen[usize::from(b.is_close(&mirrored, 1e-9))] = true;
        }
        // Cropped duplicates change the box's size.
        let sizes: Vec<f64> = (0..20)
            .map(|_| online(&sample(), 32, BatchAugment::default(), &mut rng).boxes[0].w)
            .collect();
        assert_eq!(seen, [true, true]);
        assert!(sizes.iter().any(|&w| (w - 5.0).abs() > 0.5), "{sizes:?}");
    }

    #[test]
    fn pipelines_keep_a_box_inside_the_image() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let whole = whole(0.3);
        for _ in 0..20 {
            for out in [
                pretraining(&sample(), 0.3, &mut rng),
                online(&sample(), 40, BatchAugment::default(), &mut rng),
                online(&sample(), 40, whole, &mut rng),
            ] {
                let (w, h) = out.image.dimensions();
                let b = out.boxes[0];
                assert!(
                    b.is_valid()
                        && b.x >= 0.0
                        && b.y >= 0.0
                        && b.right() <= w as f64
                        && b.bottom() <= h as f64
                );
            }
        }
    }
}

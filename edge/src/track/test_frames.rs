//! Synthetic frames for the tracker tests: a smooth texture that can be
//! shifted and scaled by exact, sub-pixel amounts.

use image::{Rgb, RgbImage};

/// Grey level of the texture at continuous point `(u, v)`: waves from 6 to
/// 120 px long in several directions, so every window of every pyramid level
/// has gradients both ways (as real images do) and nothing repeats within a
/// test frame.
fn texture(u: f64, v: f64) -> u8 {
    const WAVES: [(f64, f64, f64, f64); 6] = [
        (0.05, 0.3, 30.0, 0.0),
        (0.08, 2.1, 25.0, 1.0),
        (0.15, 1.2, 20.0, 2.0),
        (0.27, 2.7, 15.0, 0.5),
        (0.45, 0.8, 12.0, 1.5),
        (0.9, 1.9, 8.0, 2.5),
    ];
    let value = WAVES
        .iter()
        .map(|&(k, angle, amplitude, phase): &(f64, f64, f64, f64)| {
            amplitude * (k * (u * angle.cos() + v * angle.sin()) + phase).sin()
        })
        .sum::<f64>();
    (128.0 + value).clamp(0.0, 255.0) as u8
}

/// A `w x h` frame of the texture moved by `(dx, dy)` and scaled by `scale`
/// about the frame centre: the content at `p` appears at
/// `centre + scale * (p - centre) + (dx, dy)`.
pub fn textured(w: u32, h: u32, dx: f64, dy: f64, scale: f64) -> RgbImage {
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    RgbImage::from_fn(w, h, |x, y| {
        let u = (x as f64 + 0.5 - dx - cx) / scale + cx;
        let v = (y as f64 + 0.5 - dy - cy) / scale + cy;
        Rgb([texture(u, v); 3])
    })
}

/// A `w x h` flat grey frame with a disc of the texture, `radius` pixels
/// across before scaling, at the frame centre, the whole scaled by `scale`
/// about the centre.
pub fn textured_disc(w: u32, h: u32, radius: f64, scale: f64) -> RgbImage {
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    RgbImage::from_fn(w, h, |x, y| {
        let u = (x as f64 + 0.5 - cx) / scale;
        let v = (y as f64 + 0.5 - cy) / scale;
        let inside = u.hypot(v) <= radius;
        Rgb([if inside { texture(u + cx, v + cy) } else { 128 }; 3])
    })
}

/// A `w x h` frame of two flat tones split by a soft diagonal edge (where
/// `u + 0.6 v = edge`) with a patch of the texture in `patch` (`x, y, w, h`),
/// the whole moved by `(dx, dy)`: a camera's jump over a scene with little
/// texture but the target's.
pub fn patch_by_edge(w: u32, h: u32, patch: [f64; 4], edge: f64, dx: f64, dy: f64) -> RgbImage {
    let [px, py, pw, ph] = patch;
    RgbImage::from_fn(w, h, |x, y| {
        let (u, v) = (x as f64 + 0.5 - dx, y as f64 + 0.5 - dy);
        let grey = if (px..px + pw).contains(&u) && (py..py + ph).contains(&v) {
            texture(u, v)
        } else {
            (130.0 + 30.0 * ((u + 0.6 * v - edge) / 3.0).clamp(-1.0, 1.0)) as u8
        };
        Rgb([grey; 3])
    })
}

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

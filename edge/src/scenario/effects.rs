//! The camera's imperfections, applied to a composed frame: motion blur,
//! moving cloud shadows, exposure and colour of the light, haze with
//! altitude, vignetting and sensor noise, then 8-bit quantisation (JPEG
//! compression comes last, in the sequence writer).

use super::camera::{apply, Camera};
use super::compose::Canvas;
use super::noise::{fbm, lattice};
use image::RgbImage;

/// The light and sensor settings of one frame.
#[derive(Clone, Copy, Debug)]
pub struct Exposure {
    /// Overall gain.
    pub gain: f32,
    /// Colour of the light.
    pub tint: [f32; 3],
    /// Darkness of cloud shadows (0: clear sky).
    pub clouds: f32,
    /// Seed of the cloud field.
    pub cloud_seed: u32,
    /// How far the clouds have drifted, metres (wind times time).
    pub cloud_drift: [f32; 2],
    /// Camera altitude, metres (haze grows with it).
    pub altitude: f32,
    /// Sensor noise, standard deviation in 8-bit levels.
    pub noise: f32,
    /// Seed of this frame's noise.
    pub noise_seed: u32,
}

/// Smears the canvas along `smear` pixels (the scene's motion during the
/// exposure); nothing happens under a pixel of motion.
pub fn motion_blur(canvas: &mut Canvas, smear: [f64; 2]) {
    let len = smear[0].hypot(smear[1]);
    if len < 1.0 {
        return;
    }
    let (w, h) = canvas.size();
    let (w, h) = (w as i64, h as i64);
    let taps = (len.ceil() as usize + 1).min(24);
    let offsets: Vec<(i64, i64)> = (0..taps)
        .map(|k| {
            let f = k as f64 / (taps - 1) as f64 - 0.5;
            ((smear[0] * f).round() as i64, (smear[1] * f).round() as i64)
        })
        .collect();
    let src = canvas.rgb.clone();
    let norm = 1.0 / taps as f32;
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for &(dx, dy) in &offsets {
                let p = src[((y + dy).clamp(0, h - 1) * w + (x + dx).clamp(0, w - 1)) as usize];
                acc = [acc[0] + p[0], acc[1] + p[1], acc[2] + p[2]];
            }
            canvas.rgb[(y * w + x) as usize] = acc.map(|a| a * norm);
        }
    }
}

/// Applies clouds, light, haze, vignetting and noise, and quantises.
pub fn develop(canvas: &Canvas, cam: &Camera, e: &Exposure) -> RgbImage {
    let (w, h) = canvas.size();
    // Cloud shadows are smooth: evaluate them on a coarse grid of ground points.
    const CELL: u32 = 16;
    let (gw, gh) = (w / CELL + 2, h / CELL + 2);
    let shadow: Vec<f32> = (0..gw * gh)
        .map(|k| {
            let (u, v) = ((k % gw * CELL) as f64, (k / gw * CELL) as f64);
            apply(cam.to_ground(), u, v).map_or(1.0, |(x, y)| {
                let c = fbm(
                    e.cloud_seed,
                    (x as f32 + e.cloud_drift[0]) / 90.0,
                    (y as f32 + e.cloud_drift[1]) / 90.0,
                    3,
                );
                let cover = ((c - 0.5) / 0.12).clamp(0.0, 1.0);
                1.0 - e.clouds * cover * cover * (3.0 - 2.0 * cover)
            })
        })
        .collect();
    let haze = 1.0 - (-e.altitude / 1400.0).exp();
    let haze_colour = [0.72, 0.76, 0.8];
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let r2 = 1.0 / (cx * cx + cy * cy);
    let sigma = e.noise / 255.0 * 2.45;
    let mut out = RgbImage::new(w, h);
    let at = |a: u32, b: u32| shadow[(b * gw + a) as usize];
    for (y, row) in out.chunks_exact_mut(3 * w as usize).enumerate() {
        let y = y as u32;
        let gy = y as f32 / CELL as f32;
        let iy = gy as u32;
        let ty = gy - iy as f32;
        let dy = y as f32 - cy;
        let first = y as usize * w as usize;
        for (x, px) in row.chunks_exact_mut(3).enumerate() {
            let x = x as u32;
            let gx = x as f32 / CELL as f32;
            let ix = gx as u32;
            let tx = gx - ix as f32;
            let top = at(ix, iy) + (at(ix + 1, iy) - at(ix, iy)) * tx;
            let bottom = at(ix, iy + 1) + (at(ix + 1, iy + 1) - at(ix, iy + 1)) * tx;
            let cloud = top + (bottom - top) * ty;
            let dx = x as f32 - cx;
            let vignette = 1.0 - 0.28 * (dx * dx + dy * dy) * r2;
            let gain = e.gain * cloud * vignette;
            let (xi, yi) = (x as i32, y as i32);
            // One hash per pixel, split into four uniform bytes: two for the
            // luminance noise (their sum is near-Gaussian), one per chroma channel.
            let bits = (lattice(e.noise_seed, xi, yi) * 16_777_216.0) as u32
                ^ ((lattice(e.noise_seed ^ 0xa5a5, yi, xi) * 256.0) as u32 * 0x0100_0000);
            let byte = |k: u32| ((bits >> (8 * k)) & 0xff) as f32 * (1.0 / 255.0);
            let luma_noise = (byte(0) + byte(1) - 1.0) * sigma;
            let p = canvas.rgb[first + x as usize];
            for (c, out) in px.iter_mut().enumerate() {
                let lit = p[c] * gain * e.tint[c];
                let hazy = lit + (haze_colour[c] * e.gain - lit) * haze;
                let chroma = (byte(2 + c as u32 % 2) - 0.5) * sigma * 0.8;
                *out = ((hazy + luma_noise + chroma) * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

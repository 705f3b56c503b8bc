//! Sprites: things drawn per frame on top of the terrain (vehicles, people,
//! tree canopies, bridges), painted once into a small mip-mapped raster in
//! their own metric frame and projected through the camera at output
//! resolution, so they stay sharp close up and never alias far away.
//!
//! A sprite's frame: `u` metres along its heading (forward = +u), `v` metres
//! to its right, origin at its centre.

use super::texture::{premultiplied, Texture, Wrap};

/// A painted sprite.
#[derive(Clone, Debug)]
pub struct Sprite {
    /// The raster: texture `x` runs along `u`, `y` along `v`.
    pub texture: Texture,
    /// Raster texels per metre.
    pub texels_per_metre: f32,
    /// Raster extent along `u` and `v`, metres (the shape plus a margin).
    pub extent: [f32; 2],
    /// Area of the opaque part (alpha >= 0.5), square metres.
    pub area: f32,
    /// Height above the ground, metres: how long its shadow is.
    pub height: f32,
}

impl Sprite {
    /// The silhouette of this sprite's shadow when it stands at `heading`
    /// under a sun towards `sun` (unit ground vector) casting `reach` metres
    /// per metre of height: its outline swept away from the sun, as a black
    /// sprite centred where this one is. Static things get theirs once,
    /// so drawing their shadow costs one sample per pixel.
    pub fn shadow_silhouette(&self, heading: f64, sun: [f32; 2], reach: f32) -> Sprite {
        let length = self.height * reach;
        let (cx, cy) = (-sun[0] * length, -sun[1] * length);
        let (s, c) = (heading.sin() as f32, heading.cos() as f32);
        let cast = [c * cx + s * cy, -s * cx + c * cy];
        let tpm = self.texels_per_metre;
        let extent = [
            self.extent[0] + 2.0 * cast[0].abs(),
            self.extent[1] + 2.0 * cast[1].abs(),
        ];
        let mut p = Painter::new(extent, tpm);
        let (w, h) = (p.width, p.height);
        // The outline itself, centred in the larger raster.
        let margin = [
            (extent[0] - self.extent[0]) / 2.0 * tpm,
            (extent[1] - self.extent[1]) / 2.0 * tpm,
        ];
        let mut swept: Vec<f32> = (0..w * h)
            .map(|k| {
                let (i, j) = ((k % w) as f32 + 0.5, (k / w) as f32 + 0.5);
                self.texture.alpha(0, i - margin[0], j - margin[1])
            })
            .collect();
        // The sweep is a running maximum over `taps` copies one texel apart
        // along the cast; doubling the covered copies each pass costs
        // log2(taps) passes instead of `taps` samples per texel.
        let taps = ((cast[0].hypot(cast[1]) * tpm).ceil() as usize + 1).max(2);
        let step = [
            cast[0] * tpm / (taps - 1) as f32,
            cast[1] * tpm / (taps - 1) as f32,
        ];
        let mut covered = 1;
        while covered < taps {
            let shift = covered.min(taps - covered) as f32;
            swept = shifted_max(&swept, w, h, [step[0] * shift, step[1] * shift]);
            covered += shift as usize;
        }
        for (px, a) in p.rgba.iter_mut().zip(swept) {
            *px = [0.0, 0.0, 0.0, a];
        }
        p.finish(0.0)
    }
}

/// `max(a(p), a(p - offset))` for every texel `p` of the `w x h` raster `a`,
/// sampled bilinearly, zero outside.
fn shifted_max(a: &[f32], w: usize, h: usize, offset: [f32; 2]) -> Vec<f32> {
    let at = |x: isize, y: isize| {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            a[y as usize * w + x as usize]
        } else {
            0.0
        }
    };
    let (fx, fy) = (offset[0].floor(), offset[1].floor());
    let (tx, ty) = (offset[0] - fx, offset[1] - fy);
    let (ox, oy) = (fx as isize, fy as isize);
    (0..w * h)
        .map(|k| {
            // p - offset lies between texels (x - 1, y - 1) and (x, y).
            let (x, y) = ((k % w) as isize - ox, (k / w) as isize - oy);
            let near = at(x, y) * (1.0 - tx) + at(x - 1, y) * tx;
            let far = at(x, y - 1) * (1.0 - tx) + at(x - 1, y - 1) * tx;
            a[k].max(near * (1.0 - ty) + far * ty)
        })
        .collect()
}

/// Paints a sprite from signed-distance shapes, back to front.
pub struct Painter {
    width: usize,
    height: usize,
    texels_per_metre: f32,
    extent: [f32; 2],
    rgba: Vec<[f32; 4]>,
}

impl Painter {
    /// A transparent canvas of `extent` metres (along `u`, `v`).
    pub fn new(extent: [f32; 2], texels_per_metre: f32) -> Self {
        let width = ((extent[0] * texels_per_metre).ceil() as usize).max(2);
        let height = ((extent[1] * texels_per_metre).ceil() as usize).max(2);
        Self {
            width,
            height,
            texels_per_metre,
            extent,
            rgba: vec![[0.0; 4]; width * height],
        }
    }

    /// Composites a shape over the canvas: `sdf(u, v)` is its signed distance
    /// in metres (negative inside), `colour(u, v)` its colour, `opacity` its alpha.
    /// Edges are anti-aliased over one texel.
    pub fn fill(
        &mut self,
        sdf: impl Fn(f32, f32) -> f32,
        colour: impl Fn(f32, f32) -> [f32; 3],
        opacity: f32,
    ) {
        let tpm = self.texels_per_metre;
        for j in 0..self.height {
            let v = (j as f32 + 0.5) / tpm - self.extent[1] / 2.0;
            for i in 0..self.width {
                let u = (i as f32 + 0.5) / tpm - self.extent[0] / 2.0;
                let cover = (0.5 - sdf(u, v) * tpm).clamp(0.0, 1.0) * opacity;
                if cover <= 0.0 {
                    continue;
                }
                let c = colour(u, v);
                let px = &mut self.rgba[j * self.width + i];
                for k in 0..3 {
                    px[k] = c[k] * cover + px[k] * (1.0 - cover);
                }
                px[3] = cover + px[3] * (1.0 - cover);
            }
        }
    }

    /// The finished sprite; `height` sets its shadow's length.
    pub fn finish(self, height: f32) -> Sprite {
        let opaque = self.rgba.iter().filter(|p| p[3] >= 0.5).count();
        let texels = self
            .rgba
            .iter()
            .map(|p| {
                let a = p[3];
                let straight = if a > 0.0 {
                    [p[0] / a, p[1] / a, p[2] / a]
                } else {
                    [0.0; 3]
                };
                premultiplied(straight, a)
            })
            .collect();
        Sprite {
            texture: Texture::new(self.width, self.height, texels, Wrap::Transparent),
            texels_per_metre: self.texels_per_metre,
            extent: self.extent,
            area: opaque as f32 / (self.texels_per_metre * self.texels_per_metre),
            height,
        }
    }
}

/// Signed distance to a box centred at `c` with half sizes `half` and corner
/// radius `r`.
pub fn rounded_box(u: f32, v: f32, c: [f32; 2], half: [f32; 2], r: f32) -> f32 {
    let qx = (u - c[0]).abs() - (half[0] - r);
    let qy = (v - c[1]).abs() - (half[1] - r);
    let outside = (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt();
    outside + qx.max(qy).min(0.0) - r
}

/// Approximate signed distance to an ellipse centred at `c` with semi-axes `ab`.
pub fn ellipse(u: f32, v: f32, c: [f32; 2], ab: [f32; 2]) -> f32 {
    let (x, y) = ((u - c[0]) / ab[0], (v - c[1]) / ab[1]);
    ((x * x + y * y).sqrt() - 1.0) * ab[0].min(ab[1])
}

/// Scales a colour, keeping it in `[0, 1]`.
pub fn shade(c: [f32; 3], k: f32) -> [f32; 3] {
    c.map(|v| (v * k).clamp(0.0, 1.0))
}

/// Linear blend from `a` (t = 0) to `b` (t = 1).
pub fn blend(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn painted_area_matches_the_shape() {
        let mut p = Painter::new([4.0, 2.0], 20.0);
        p.fill(
            |u, v| rounded_box(u, v, [0.0, 0.0], [1.5, 0.5], 0.0),
            |_, _| [1.0, 0.0, 0.0],
            1.0,
        );
        let s = p.finish(1.0);
        assert!((s.area - 3.0).abs() < 0.1, "{}", s.area);
        assert_eq!(s.texture.texel(40, 20), [255, 0, 0, 255]);
        assert_eq!(s.texture.texel(1, 1)[3], 0);
    }

    #[test]
    fn shadow_silhouette_is_the_outline_swept_away_from_the_sun() {
        // A 1 m square, 2 m tall, at 10 texels per metre; the sun in the
        // west at 45 degrees casts 2 m towards +u.
        let mut p = Painter::new([1.0, 1.0], 10.0);
        p.fill(
            |u, v| rounded_box(u, v, [0.0, 0.0], [0.5, 0.5], 0.0),
            |_, _| [1.0; 3],
            1.0,
        );
        let s = p.finish(2.0).shadow_silhouette(0.0, [-1.0, 0.0], 1.0);
        assert_eq!(s.extent, [5.0, 1.0]);
        let alpha = |u: f32| s.texture.texel(((u + 2.5) * 10.0) as usize, 5)[3];
        for u in [-0.4, 0.0, 1.0, 2.0, 2.4] {
            assert!(alpha(u) > 240, "u {u}: {}", alpha(u));
        }
        for u in [-2.4, -1.0, -0.7] {
            assert_eq!(alpha(u), 0, "u {u}");
        }
        assert!((s.area - 3.0).abs() < 0.15, "{}", s.area);
    }
}

//! Compositing a frame: the terrain seen through the camera, then sprites
//! (their shadows, their pixels) back to front, with a label buffer that
//! records which labelled sprite owns each pixel after everything above it
//! has been drawn: the exact visible extent of the target or of each object.

use super::camera::{apply, mul, Camera, Mat3};
use super::noise::value;
use super::sprite::Sprite;
use super::world::World;
use crate::geometry::BBox;

/// A rectangle of pixels `x0, y0, x1, y1` (end exclusive).
type PixelRect = (usize, usize, usize, usize);

/// A placed sprite's screen-to-texel homography, its footprint (texels per
/// pixel) and the pixel rectangle it covers.
type SpriteMapping = (Mat3, f32, PixelRect);

/// Calls `f(pixel index, texel x, texel y)` for each pixel centre of
/// `bounds` in front of the camera, in a `width`-wide canvas, stepping the
/// homography's numerators and denominator along each row.
fn for_each_pixel(width: usize, to_texel: &Mat3, bounds: PixelRect, mut f: impl FnMut(usize, f64, f64)) {
    let h = to_texel;
    for v in bounds.1..bounds.3 {
        let (u0, vc) = (bounds.0 as f64 + 0.5, v as f64 + 0.5);
        let mut p = [
            h[0][0] * u0 + h[0][1] * vc + h[0][2],
            h[1][0] * u0 + h[1][1] * vc + h[1][2],
            h[2][0] * u0 + h[2][1] * vc + h[2][2],
        ];
        for u in bounds.0..bounds.2 {
            // As in `camera::apply`: points at or behind infinity have no texel.
            if p[2] > 1e-12 {
                f(v * width + u, p[0] / p[2], p[1] / p[2]);
            }
            p = [p[0] + h[0][0], p[1] + h[1][0], p[2] + h[2][0]];
        }
    }
}

/// A frame being composed: linear-light RGB in `[0, 1]` and per-pixel labels
/// (0 = nothing labelled).
pub struct Canvas {
    width: u32,
    height: u32,
    /// Pixels, row-major.
    pub rgb: Vec<[f32; 3]>,
    /// Owner of each pixel, row-major.
    pub labels: Vec<u16>,
}

/// Where and how a sprite is drawn.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// Centre on the ground, metres.
    pub position: [f64; 2],
    /// Direction of the sprite's `+u`, radians from east towards south.
    pub heading: f64,
}

impl Canvas {
    /// A black, unlabelled `width x height` canvas.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self {
            width,
            height,
            rgb: vec![[0.0; 3]; n],
            labels: vec![0; n],
        }
    }

    /// Canvas size in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Fills the canvas with the terrain as `cam` sees it. Where the terrain
    /// is magnified past its resolution, fine world-anchored grain is added
    /// so close-ups are not smooth.
    pub fn terrain(&mut self, world: &World, cam: &Camera, grain_seed: u32) {
        let tpm = world.style.texels_per_metre;
        let g = cam.to_ground();
        let w = self.width as usize;
        for (v, row) in self.rgb.chunks_mut(w).enumerate() {
            let vc = v as f64 + 0.5;
            // Ground depth is constant along a row (the camera never rolls),
            // so one mip level per row is exact.
            let mid = apply(g, self.width as f64 / 2.0, vc);
            let footprint = mid.map_or(1e6, |(x, y)| tpm / cam.pixels_per_metre(x, y)) as f32;
            let lod = world.terrain.lod(footprint);
            let grain = (0.14 * (1.0 - footprint)).max(0.0);
            let mut p = [
                g[0][0] * 0.5 + g[0][1] * vc + g[0][2],
                g[1][0] * 0.5 + g[1][1] * vc + g[1][2],
                g[2][0] * 0.5 + g[2][1] * vc + g[2][2],
            ];
            for px in row.iter_mut() {
                let (x, y) = (p[0] / p[2], p[1] / p[2]);
                let (tx, ty) = ((x * tpm) as f32, (y * tpm) as f32);
                let t = world.terrain.sample(tx, ty, lod);
                let k = if grain > 0.0 {
                    1.0 + grain * (value(grain_seed, tx * 2.5, ty * 2.5) - 0.5)
                } else {
                    1.0
                };
                *px = [t[0] * k, t[1] * k, t[2] * k];
                p = [p[0] + g[0][0], p[1] + g[1][0], p[2] + g[2][0]];
            }
        }
    }

    /// Draws `sprite` at `at`; where it is at least half opaque, the pixel's
    /// label becomes `label` (when given: 0 for an occluder, k for object k).
    pub fn draw(&mut self, cam: &Camera, sprite: &Sprite, at: Placement, label: Option<u16>) {
        let Some((to_texel, footprint, bounds)) = self.sprite_mapping(cam, sprite, at, [0.0, 0.0]) else {
            return;
        };
        let lod = sprite.texture.lod(footprint);
        let (rgb, labels) = (&mut self.rgb, &mut self.labels);
        for_each_pixel(self.width as usize, &to_texel, bounds, |i, tx, ty| {
            let s = sprite.texture.sample(tx as f32, ty as f32, lod);
            if s[3] <= 0.0 {
                return;
            }
            let d = &mut rgb[i];
            for c in 0..3 {
                d[c] = s[c] + d[c] * (1.0 - s[3]);
            }
            if let (Some(l), true) = (label, s[3] >= 0.5) {
                labels[i] = l;
            }
        });
    }

    /// Darkens the ground and whatever is already drawn under `sprite`'s
    /// shadow: its silhouette swept away from the sun (`sun`, a unit ground
    /// vector towards it) over `reach` metres per metre of sprite height.
    pub fn shadow(
        &mut self,
        cam: &Camera,
        sprite: &Sprite,
        at: Placement,
        sun: [f32; 2],
        reach: f32,
        strength: f32,
    ) {
        let length = (sprite.height * reach) as f64;
        let cast = [-sun[0] as f64 * length, -sun[1] as f64 * length];
        let Some((to_texel, footprint, bounds)) = self.sprite_mapping(cam, sprite, at, cast) else {
            return;
        };
        // The sweep in texel units: a pixel is shadowed when a point between
        // it and `length` metres towards the sun is inside the silhouette.
        let (s, c) = at.heading.sin_cos();
        let tpm = sprite.texels_per_metre as f64;
        let step = [
            -(c * cast[0] + s * cast[1]) * tpm,
            -(-s * cast[0] + c * cast[1]) * tpm,
        ];
        let taps = ((step[0].hypot(step[1]) / (3.0 * footprint.max(1.0) as f64)).ceil() as usize).clamp(2, 6);
        let level = sprite
            .texture
            .level_for(footprint.max(1.0) * 2.0 + sprite.texels_per_metre * 0.15);
        self.darken_by(&to_texel, bounds, strength, |tx, ty| {
            (0..taps)
                .map(|k| {
                    let f = k as f64 / (taps - 1) as f64;
                    sprite
                        .texture
                        .alpha(level, (tx + step[0] * f) as f32, (ty + step[1] * f) as f32)
                })
                .fold(0.0f32, f32::max)
        });
    }

    /// Darkens what is under a precomputed shadow `silhouette`
    /// (see [`Sprite::shadow_silhouette`]) placed at `at`.
    pub fn darken(&mut self, cam: &Camera, silhouette: &Sprite, at: Placement, strength: f32) {
        let Some((to_texel, footprint, bounds)) = self.sprite_mapping(cam, silhouette, at, [0.0, 0.0]) else {
            return;
        };
        // Shadows have soft edges: read a blurrier level than the footprint asks.
        let level = silhouette
            .texture
            .level_for(footprint.max(1.0) * 1.5 + silhouette.texels_per_metre * 0.15);
        self.darken_by(&to_texel, bounds, strength, |tx, ty| {
            silhouette.texture.alpha(level, tx as f32, ty as f32)
        });
    }

    /// Darkens each pixel of `bounds` by `strength` times `alpha` of its
    /// texel position under `to_texel`.
    fn darken_by(
        &mut self,
        to_texel: &Mat3,
        bounds: PixelRect,
        strength: f32,
        alpha: impl Fn(f64, f64) -> f32,
    ) {
        let rgb = &mut self.rgb;
        for_each_pixel(self.width as usize, to_texel, bounds, |i, tx, ty| {
            let a = alpha(tx, ty);
            if a > 0.0 {
                let k = 1.0 - strength * a;
                let d = &mut rgb[i];
                *d = [d[0] * k, d[1] * k, d[2] * k];
            }
        });
    }

    /// The screen-to-texel homography of a placed sprite, its footprint
    /// (texels per pixel) and the pixel rectangle `x0, y0, x1, y1` it covers
    /// (grown to include the sprite shifted by `extra` metres), or `None`
    /// when it is off-screen or too small to matter.
    fn sprite_mapping(
        &self,
        cam: &Camera,
        sprite: &Sprite,
        at: Placement,
        extra: [f64; 2],
    ) -> Option<SpriteMapping> {
        let ppm = cam.pixels_per_metre(at.position[0], at.position[1]);
        let (s, c) = at.heading.sin_cos();
        let (hu, hv) = (sprite.extent[0] as f64 / 2.0, sprite.extent[1] as f64 / 2.0);
        let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for shift in [[0.0, 0.0], extra] {
            for (du, dv) in [(-hu, -hv), (hu, -hv), (hu, hv), (-hu, hv)] {
                let x = at.position[0] + du * c - dv * s + shift[0];
                let y = at.position[1] + du * s + dv * c + shift[1];
                let (px, py) = cam.project(x, y)?;
                b = [b[0].min(px), b[1].min(py), b[2].max(px), b[3].max(py)];
            }
        }
        let (w, h) = (self.width as f64, self.height as f64);
        let x0 = b[0].floor().max(0.0);
        let y0 = b[1].floor().max(0.0);
        let x1 = (b[2].ceil() + 1.0).min(w);
        let y1 = (b[3].ceil() + 1.0).min(h);
        if x0 >= x1 || y0 >= y1 {
            return None;
        }
        let tpm = sprite.texels_per_metre as f64;
        let (px, py) = (at.position[0], at.position[1]);
        let (tw, th) = (sprite.texture.width() as f64, sprite.texture.height() as f64);
        let to_sprite: Mat3 = [
            [tpm * c, tpm * s, -tpm * (c * px + s * py) + tw / 2.0],
            [-tpm * s, tpm * c, -tpm * (-s * px + c * py) + th / 2.0],
            [0.0, 0.0, 1.0],
        ];
        let footprint = (tpm / ppm) as f32;
        Some((
            mul(&to_sprite, cam.to_ground()),
            footprint,
            (x0 as usize, y0 as usize, x1 as usize, y1 as usize),
        ))
    }

    /// The box and pixel count of each label `1..=labels` (entry `k` for
    /// label `k + 1`; `None` where no pixel carries it), in one pass.
    pub fn labelled_extents(&self, labels: u16) -> Vec<Option<(BBox, usize)>> {
        let w = self.width as usize;
        let mut found = vec![([usize::MAX, usize::MAX, 0, 0], 0usize); labels as usize];
        for (i, &l) in self.labels.iter().enumerate() {
            if let Some((b, count)) = (l as usize).checked_sub(1).and_then(|k| found.get_mut(k)) {
                let (x, y) = (i % w, i / w);
                *b = [b[0].min(x), b[1].min(y), b[2].max(x + 1), b[3].max(y + 1)];
                *count += 1;
            }
        }
        found
            .into_iter()
            .map(|(b, count)| {
                (count > 0).then(|| {
                    (
                        BBox::from_corners(b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64),
                        count,
                    )
                })
            })
            .collect()
    }
}

//! RGBA rasters with a mip pyramid, sampled with trilinear filtering so that
//! zooming out never aliases and zooming in stays smooth.

/// How a sample outside the raster is answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    /// Mirror the raster at its edges (the terrain: the world continues
    /// plausibly past its border).
    Mirror,
    /// Fully transparent outside (sprites).
    Transparent,
}

/// One level of the pyramid: premultiplied RGBA, row-major.
#[derive(Clone, Debug)]
struct Level {
    width: usize,
    height: usize,
    texels: Vec<[u8; 4]>,
}

/// A premultiplied-alpha RGBA raster with its mip pyramid (each level half
/// the size of the previous, down to 1x1).
#[derive(Clone, Debug)]
pub struct Texture {
    levels: Vec<Level>,
    wrap: Wrap,
}

impl Texture {
    /// A texture from `width x height` premultiplied RGBA texels (row-major);
    /// builds the pyramid by 2x2 box filtering.
    ///
    /// # Panics
    /// When `texels.len() != width * height` or a side is 0: the callers are
    /// the renderer's own generators, so this is a programming error.
    pub fn new(width: usize, height: usize, texels: Vec<[u8; 4]>, wrap: Wrap) -> Self {
        assert!(
            width > 0 && height > 0 && texels.len() == width * height,
            "bad texture size"
        );
        let mut levels = vec![Level {
            width,
            height,
            texels,
        }];
        while let Some(last) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
            levels.push(downsample(last));
        }
        Self { levels, wrap }
    }

    /// Width of the finest level, in texels.
    pub fn width(&self) -> usize {
        self.levels[0].width
    }

    /// Height of the finest level, in texels.
    pub fn height(&self) -> usize {
        self.levels[0].height
    }

    /// The finest level's texel at `x, y` (premultiplied RGBA).
    pub fn texel(&self, x: usize, y: usize) -> [u8; 4] {
        let l = &self.levels[0];
        l.texels[y.min(l.height - 1) * l.width + x.min(l.width - 1)]
    }

    /// The (fractional) pyramid level for a footprint of `footprint`
    /// texels per output pixel.
    pub fn lod(&self, footprint: f32) -> f32 {
        footprint.max(1.0).log2().min((self.levels.len() - 1) as f32)
    }

    /// Trilinear sample at `x, y` in finest-level texel units (texel centres
    /// at `i + 0.5`) at pyramid level `lod` (from [`Texture::lod`]).
    /// Returns premultiplied RGBA in `[0, 1]`.
    #[inline]
    pub fn sample(&self, x: f32, y: f32, lod: f32) -> [f32; 4] {
        let l0 = lod as usize;
        if self.beyond(x, y, l0 + 1) {
            return [0.0; 4];
        }
        // Blend two levels only around the midpoint between them: half the
        // cost of full trilinear filtering, and still no popping while zooming.
        let t = ((lod - l0 as f32 - 0.5) * 2.5 + 0.5).clamp(0.0, 1.0);
        if t <= 0.0 || l0 + 1 >= self.levels.len() {
            return self.bilinear(l0, x, y);
        }
        let b = self.bilinear(l0 + 1, x, y);
        if t >= 1.0 {
            return b;
        }
        let a = self.bilinear(l0, x, y);
        std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t)
    }

    /// The pyramid level that best matches `footprint` texels per pixel.
    pub fn level_for(&self, footprint: f32) -> usize {
        (footprint.max(1.0).log2().round() as usize).min(self.levels.len() - 1)
    }

    /// Bilinear alpha at `x, y` (finest-level texel units) on `level`: what
    /// shadows need, at a quarter of the cost of a colour sample.
    #[inline]
    pub fn alpha(&self, level: usize, x: f32, y: f32) -> f32 {
        if self.beyond(x, y, level) {
            return 0.0;
        }
        let l = &self.levels[level];
        let scale = 1.0 / (1u32 << level) as f32;
        let (x, y) = (x * scale - 0.5, y * scale - 0.5);
        let (ix, iy) = (fast_floor(x), fast_floor(y));
        let (tx, ty) = (x - ix as f32, y - iy as f32);
        let [a, b, c, d] = self.quad(l, ix, iy).map(|t| t[3] as f32);
        let top = a + (b - a) * tx;
        let bottom = c + (d - c) * tx;
        (top + (bottom - top) * ty) * (1.0 / 255.0)
    }

    /// True when `x, y` is so far outside a transparent raster that no
    /// texel of levels up to `level` reaches it (sprites' bounding boxes
    /// are mostly such pixels, and the wrapped fetch is the slow path).
    #[inline]
    fn beyond(&self, x: f32, y: f32, level: usize) -> bool {
        // A level-`level` texel is 2^level finest texels wide; the level's
        // last texel may overhang the raster by one less, and bilinear
        // filtering reaches half a texel further.
        let reach = (2u32 << level.min(29)) as f32;
        let l = &self.levels[0];
        self.wrap == Wrap::Transparent
            && (x <= -reach || y <= -reach || x >= l.width as f32 + reach || y >= l.height as f32 + reach)
    }

    #[inline]
    fn bilinear(&self, level: usize, x: f32, y: f32) -> [f32; 4] {
        let l = &self.levels[level];
        let scale = 1.0 / (1u32 << level) as f32;
        let (x, y) = (x * scale - 0.5, y * scale - 0.5);
        let (ix, iy) = (fast_floor(x), fast_floor(y));
        let (tx, ty) = (x - ix as f32, y - iy as f32);
        let [a, b, c, d] = self.quad(l, ix, iy);
        std::array::from_fn(|i| {
            let (a, b, c, d) = (a[i] as f32, b[i] as f32, c[i] as f32, d[i] as f32);
            let top = a + (b - a) * tx;
            let bottom = c + (d - c) * tx;
            (top + (bottom - top) * ty) * (1.0 / 255.0)
        })
    }

    /// The 2x2 texels with top-left `ix, iy` on level `l`, wrapped as the
    /// texture says. Inside the raster (the common case) no wrapping runs.
    #[inline]
    fn quad(&self, l: &Level, ix: i32, iy: i32) -> [[u8; 4]; 4] {
        let (w, h) = (l.width as i32, l.height as i32);
        if ix >= 0 && iy >= 0 && ix + 1 < w && iy + 1 < h {
            let i = iy as usize * l.width + ix as usize;
            return [
                l.texels[i],
                l.texels[i + 1],
                l.texels[i + l.width],
                l.texels[i + l.width + 1],
            ];
        }
        let fetch = |cx: i32, cy: i32| match self.wrap {
            Wrap::Transparent if cx < 0 || cy < 0 || cx >= w || cy >= h => [0; 4],
            Wrap::Transparent => l.texels[cy as usize * l.width + cx as usize],
            Wrap::Mirror => l.texels[mirror(cy as i64, l.height) * l.width + mirror(cx as i64, l.width)],
        };
        [
            fetch(ix, iy),
            fetch(ix + 1, iy),
            fetch(ix, iy + 1),
            fetch(ix + 1, iy + 1),
        ]
    }
}

/// `floor` without a libm call (the default x86-64 target has no SSE4.1
/// rounding instruction); coordinates far outside `i32` saturate harmlessly.
#[inline]
pub fn fast_floor(x: f32) -> i32 {
    let i = x as i32;
    i - ((i as f32) > x) as i32
}

#[inline]
fn mirror(i: i64, n: usize) -> usize {
    let period = 2 * n as i64;
    let m = i.rem_euclid(period);
    (if m < n as i64 { m } else { period - 1 - m }) as usize
}

fn downsample(src: &Level) -> Level {
    let width = src.width.div_ceil(2);
    let height = src.height.div_ceil(2);
    let mut texels = Vec::with_capacity(width * height);
    for y in 0..height {
        let (y0, y1) = (2 * y, (2 * y + 1).min(src.height - 1));
        for x in 0..width {
            let (x0, x1) = (2 * x, (2 * x + 1).min(src.width - 1));
            let quad = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)].map(|(i, j)| src.texels[j * src.width + i]);
            texels.push(std::array::from_fn(|c| {
                ((quad.iter().map(|t| t[c] as u32).sum::<u32>() + 2) / 4) as u8
            }));
        }
    }
    Level {
        width,
        height,
        texels,
    }
}

/// Premultiplies a straight-alpha colour in `[0, 1]` into a texel.
#[inline]
pub fn premultiplied(rgb: [f32; 3], alpha: f32) -> [u8; 4] {
    let a = alpha.clamp(0.0, 1.0);
    let q = |v: f32| (v.clamp(0.0, 1.0) * a * 255.0 + 0.5) as u8;
    [q(rgb[0]), q(rgb[1]), q(rgb[2]), (a * 255.0 + 0.5) as u8]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_averages_and_sampling_interpolates() {
        let texels = vec![
            [0, 0, 0, 255],
            [255, 255, 255, 255],
            [0, 0, 0, 255],
            [255, 255, 255, 255],
        ];
        let t = Texture::new(2, 2, texels, Wrap::Transparent);
        assert_eq!(t.levels.len(), 2);
        assert_eq!(t.levels[1].texels[0], [128, 128, 128, 255]);
        // Between the two columns at the finest level: half grey.
        let mid = t.sample(1.0, 1.0, t.lod(1.0));
        assert!((mid[0] - 0.5).abs() < 0.01 && (mid[3] - 1.0).abs() < 0.01);
        // Far outside a transparent texture: nothing.
        assert_eq!(t.sample(-10.0, 1.0, 0.0), [0.0; 4]);
        // A large footprint reads the coarsest level.
        assert!((t.sample(1.0, 1.0, t.lod(8.0))[0] - 0.5).abs() < 0.01);
    }

    #[test]
    fn mirror_wraps_back_into_the_raster() {
        assert_eq!(mirror(-1, 4), 0);
        assert_eq!(mirror(4, 4), 3);
        assert_eq!(mirror(9, 4), 1);
    }
}

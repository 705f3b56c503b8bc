//! Grey images and the Gaussian image pyramid that Lucas-Kanade runs on.
//!
//! Coordinates here are *sample* coordinates: the centre of pixel `(i, j)` is
//! at `(i, j)` (OpenCV's convention), so level `l + 1` of the pyramid maps to
//! level `l` by a plain factor 2. A [`BBox`](crate::geometry::BBox) corner
//! at continuous `x` is sample `x - 0.5`.
//!
//! A pyramid may cover only a region of the frame (the search area around a
//! target): grey conversion and filtering then cost that region's pixels, not
//! the frame's. Its levels hold region pixels; [`Pyramid::origin`] maps them
//! back to frame coordinates.

use image::RgbImage;
use multiversion::multiversion;

/// A rectangle of whole pixels: top-left pixel `x, y`, size `w x h`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Region {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Width.
    pub w: usize,
    /// Height.
    pub h: usize,
}

impl Region {
    /// The whole of a `width x height` frame.
    pub fn whole(width: usize, height: usize) -> Self {
        Self {
            x: 0,
            y: 0,
            w: width,
            h: height,
        }
    }
}

/// An 8-bit grey image stored row by row.
#[derive(Clone, Debug, Default)]
pub struct GreyImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl GreyImage {
    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixels, row by row.
    pub fn pixels(&self) -> &[u8] {
        &self.data
    }

    /// Converts `region` of `frame` (inside it) to grey in place, reusing this
    /// image's buffer. The weights are OpenCV's fixed-point BT.601 ones
    /// (`0.299 R + 0.587 G + 0.114 B`), so both trackers of a comparison see
    /// the same grey levels.
    pub fn set_from_rgb(&mut self, frame: &RgbImage, region: Region) {
        self.resize(region.w, region.h);
        let stride = frame.width() as usize * 3;
        let rows = frame.as_raw().chunks_exact(stride).skip(region.y);
        for (out, row) in self.data.chunks_exact_mut(region.w.max(1)).zip(rows) {
            grey_row(&row[region.x * 3..][..region.w * 3], out);
        }
    }

    fn resize(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0);
    }

    /// Bilinearly samples the `w x h` grid of points whose top-left point is
    /// `(x, y)` (sample coordinates, unit spacing) into `out[..w * h]`, row by
    /// row. Points outside the image take the nearest border pixel. All points
    /// share one fractional offset, so the weights are computed once.
    pub fn sample_grid(&self, x: f32, y: f32, w: usize, h: usize, out: &mut [f32]) {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let weights = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
        // `as` saturates, so NaN or huge coordinates land on the border safely.
        let (ix, iy) = (x0 as isize, y0 as isize);
        let (iw, ih) = (self.width as isize, self.height as isize);
        let out = &mut out[..w * h];
        if ix >= 0 && iy >= 0 && ix + (w as isize) < iw && iy + (h as isize) < ih {
            let start = iy as usize * self.width + ix as usize;
            bilinear_rows(&self.data[start..], self.width, weights, w, out);
        } else {
            for (r, out_row) in out.chunks_exact_mut(w).enumerate() {
                let cy = iy.saturating_add(r as isize);
                for (c, o) in out_row.iter_mut().enumerate() {
                    let cx = ix.saturating_add(c as isize);
                    *o = weights[0] * self.clamped(cx, cy)
                        + weights[1] * self.clamped(cx + 1, cy)
                        + weights[2] * self.clamped(cx, cy + 1)
                        + weights[3] * self.clamped(cx + 1, cy + 1);
                }
            }
        }
    }

    /// Bilinearly samples the `w x h` grid of points
    /// `(x + c * step.0, y + r * step.1)` (sample coordinates) into
    /// `out[..w * h]`, row by row. Points outside the image take the nearest
    /// border pixel.
    pub fn sample_spaced(&self, x: f32, y: f32, step: (f32, f32), w: usize, h: usize, out: &mut [f32]) {
        for (r, out_row) in out[..w * h].chunks_exact_mut(w).enumerate() {
            let py = y + r as f32 * step.1;
            let y0 = py.floor();
            let (fy, iy) = (py - y0, y0 as isize);
            for (c, o) in out_row.iter_mut().enumerate() {
                let px = x + c as f32 * step.0;
                let x0 = px.floor();
                let (fx, ix) = (px - x0, x0 as isize);
                let (top_left, top_right) = (self.clamped(ix, iy), self.clamped(ix + 1, iy));
                let (bottom_left, bottom_right) = (self.clamped(ix, iy + 1), self.clamped(ix + 1, iy + 1));
                let top = top_left + fx * (top_right - top_left);
                let bottom = bottom_left + fx * (bottom_right - bottom_left);
                *o = top + fy * (bottom - top);
            }
        }
    }

    /// The pixel at `(x, y)`, or at the nearest border pixel outside.
    fn clamped(&self, x: isize, y: isize) -> f32 {
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        self.data[y * self.width + x] as f32
    }
}

/// A Gaussian pyramid: level 0 is the grey frame, each further level half the
/// size of the one below (OpenCV's `pyrDown`: 5x5 binomial filter, reflected
/// borders). Its buffers are reused from frame to frame.
#[derive(Clone, Debug, Default)]
pub struct Pyramid {
    levels: Vec<GreyImage>,
    used: usize,
    row: Vec<u16>,
    origin: (usize, usize),
    frame: (usize, usize),
}

impl Pyramid {
    /// Rebuilds the pyramid from `region` of `frame` (clipped to the frame)
    /// with up to `max_levels` levels, stopping early where a level would be
    /// smaller than `min_side` pixels. The region's corner is moved up-left
    /// to a multiple of `2^(max_levels - 1)`, so every level's pixels lie on
    /// the grid of the whole frame's pyramid.
    pub fn build(&mut self, frame: &RgbImage, region: Region, max_levels: usize, min_side: usize) {
        let (width, height) = (frame.width() as usize, frame.height() as usize);
        let align = 1 << max_levels.saturating_sub(1).min(16);
        let (x, y) = (
            region.x.min(width) / align * align,
            region.y.min(height) / align * align,
        );
        let clipped = Region {
            x,
            y,
            w: (region.x + region.w).min(width).saturating_sub(x),
            h: (region.y + region.h).min(height).saturating_sub(y),
        };
        self.origin = (x, y);
        self.frame = (width, height);
        if self.levels.is_empty() {
            self.levels.push(GreyImage::default());
        }
        self.levels[0].set_from_rgb(frame, clipped);
        self.used = 1;
        while self.used < max_levels {
            let below = &self.levels[self.used - 1];
            let (w, h) = (below.width.div_ceil(2), below.height.div_ceil(2));
            if w.min(h) < min_side {
                break;
            }
            if self.levels.len() == self.used {
                self.levels.push(GreyImage::default());
            }
            let (lower, upper) = self.levels.split_at_mut(self.used);
            pyr_down(&lower[self.used - 1], &mut upper[0], &mut self.row);
            self.used += 1;
        }
    }

    /// The levels built by the last [`Pyramid::build`], finest first.
    pub fn levels(&self) -> &[GreyImage] {
        &self.levels[..self.used]
    }

    /// Size `(width, height)` of the frame the pyramid was built from,
    /// `(0, 0)` before the first build.
    pub fn frame_size(&self) -> (usize, usize) {
        self.frame
    }

    /// The frame pixel at the top-left of level 0: frame coordinates minus
    /// the origin are level-0 coordinates.
    pub fn origin(&self) -> (f32, f32) {
        (self.origin.0 as f32, self.origin.1 as f32)
    }
}

/// Bilinear samples of `data` (rows `stride` apart) with one set of
/// `weights` for every point, `w` points per row, into `out` row by row.
#[multiversion(targets("x86_64+avx2"))]
fn bilinear_rows(data: &[u8], stride: usize, weights: [f32; 4], w: usize, out: &mut [f32]) {
    for (r, out_row) in out.chunks_exact_mut(w).enumerate() {
        let top = &data[r * stride..][..w + 1];
        let bottom = &data[(r + 1) * stride..][..w + 1];
        for (c, o) in out_row.iter_mut().enumerate() {
            *o = weights[0] * top[c] as f32
                + weights[1] * top[c + 1] as f32
                + weights[2] * bottom[c] as f32
                + weights[3] * bottom[c + 1] as f32;
        }
    }
}

/// Converts a row of RGB pixels to grey (see [`GreyImage::set_from_rgb`]).
/// Compiled for several instruction sets, the best chosen at run time: with
/// AVX2 the compiler unpacks the interleaved channels many pixels at once.
#[multiversion(targets("x86_64+avx2"))]
fn grey_row(rgb: &[u8], out: &mut [u8]) {
    for (grey, rgb) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        let sum = 4899 * rgb[0] as u32 + 9617 * rgb[1] as u32 + 1868 * rgb[2] as u32;
        *grey = ((sum + (1 << 13)) >> 14) as u8;
    }
}

/// Index `i` reflected into `0..n` without repeating the edge (OpenCV's
/// `BORDER_REFLECT_101`), for `i` at most two steps outside.
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * n - 2 - i
    } else {
        i
    };
    r.clamp(0, n - 1) as usize
}

/// Halves `src` into `dst` with the 5x5 binomial kernel `[1 4 6 4 1]^2 / 256`
/// centred on every even pixel. `row` is scratch for one vertically filtered
/// source row.
#[multiversion(targets("x86_64+avx2"))]
fn pyr_down(src: &GreyImage, dst: &mut GreyImage, row: &mut Vec<u16>) {
    let (sw, sh) = (src.width, src.height);
    dst.resize(sw.div_ceil(2), sh.div_ceil(2));
    // Two extra entries at each end hold the reflected border columns.
    row.resize(sw + 4, 0);
    for y in 0..dst.height {
        let rows: [&[u8]; 5] = std::array::from_fn(|k| {
            let sy = reflect(2 * y as isize + k as isize - 2, sh);
            &src.data[sy * sw..][..sw]
        });
        for (x, v) in row[2..sw + 2].iter_mut().enumerate() {
            *v = rows[0][x] as u16
                + 4 * rows[1][x] as u16
                + 6 * rows[2][x] as u16
                + 4 * rows[3][x] as u16
                + rows[4][x] as u16;
        }
        for k in 0..2 {
            row[1 - k] = row[2 + reflect(-(k as isize) - 1, sw)];
            row[sw + 2 + k] = row[2 + reflect(sw as isize + k as isize, sw)];
        }
        let out = &mut dst.data[y * dst.width..][..dst.width];
        for (x, o) in out.iter_mut().enumerate() {
            let r = &row[2 * x..][..5];
            let sum = r[0] as u32 + 4 * r[1] as u32 + 6 * r[2] as u32 + 4 * r[3] as u32 + r[4] as u32;
            *o = ((sum + 128) >> 8) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    #[test]
    fn grey_matches_opencv_weights() {
        let frame = RgbImage::from_fn(2, 1, |x, _| {
            if x == 0 {
                Rgb([255, 0, 0])
            } else {
                Rgb([10, 200, 30])
            }
        });
        let mut grey = GreyImage::default();
        grey.set_from_rgb(&frame, Region::whole(2, 1));
        // 0.299 * 255 = 76.2; 0.299 * 10 + 0.587 * 200 + 0.114 * 30 = 123.8.
        assert_eq!(grey.pixels(), &[76, 124]);
    }

    #[test]
    fn pyramid_halves_and_keeps_flat_images_flat() {
        let frame = RgbImage::from_pixel(41, 20, Rgb([90, 90, 90]));
        let mut pyramid = Pyramid::default();
        pyramid.build(&frame, Region::whole(41, 20), 6, 5);
        let sizes: Vec<_> = pyramid.levels().iter().map(|l| (l.width(), l.height())).collect();
        assert_eq!(sizes, [(41, 20), (21, 10), (11, 5)]);
        assert!(pyramid
            .levels()
            .iter()
            .all(|l| l.pixels().iter().all(|&p| p == 90)));
    }

    #[test]
    fn spaced_sampling_interpolates_and_clamps_at_borders() {
        // Columns 0, 40, 80, 120 and rows alike: a plane, so bilinear
        // sampling is exact at any spacing.
        let frame = RgbImage::from_fn(4, 4, |x, y| Rgb([(x * 40 + y * 10) as u8; 3]));
        let mut grey = GreyImage::default();
        grey.set_from_rgb(&frame, Region::whole(4, 4));
        let mut out = [0.0f32; 6];
        grey.sample_spaced(0.25, 0.5, (1.5, 2.0), 3, 2, &mut out);
        assert_eq!(out, [15.0, 75.0, 125.0, 35.0, 95.0, 145.0]);
        // x = 3.25 (third column) is past the last pixel and reads it; left
        // of the image, the first column.
        grey.sample_spaced(-1.0, 0.0, (1.0, 1.0), 2, 1, &mut out);
        assert_eq!(out[..2], [0.0, 0.0]);
    }

    #[test]
    fn sampling_interpolates_and_clamps_at_borders() {
        let frame = RgbImage::from_fn(4, 4, |x, _| Rgb([(x * 40) as u8; 3]));
        let mut grey = GreyImage::default();
        grey.set_from_rgb(&frame, Region::whole(4, 4));
        let mut out = [0.0f32; 6];
        grey.sample_grid(0.5, 1.0, 3, 2, &mut out);
        assert_eq!(out, [20.0, 60.0, 100.0, 20.0, 60.0, 100.0]);
        // Left of the image the border column repeats.
        grey.sample_grid(-3.0, -3.0, 2, 1, &mut out);
        assert_eq!(&out[..2], &[0.0, 0.0]);
    }

    #[test]
    fn a_region_pyramid_matches_the_whole_frame_inside() {
        let frame = RgbImage::from_fn(96, 80, |x, y| Rgb([((x * 7 + y * 3) % 251) as u8; 3]));
        let (mut whole, mut part) = (Pyramid::default(), Pyramid::default());
        whole.build(&frame, Region::whole(96, 80), 3, 5);
        part.build(
            &frame,
            Region {
                x: 37,
                y: 21,
                w: 40,
                h: 50,
            },
            3,
            5,
        );
        assert_eq!(part.origin(), (36.0, 20.0));
        // Level 1, away from the region's borders.
        let (w, p) = (&whole.levels()[1], &part.levels()[1]);
        for (y, x) in [(4, 4), (10, 12), (15, 5)] {
            assert_eq!(
                p.pixels()[y * p.width() + x],
                w.pixels()[(y + 10) * w.width() + x + 18]
            );
        }
    }
}

//! Stride-1 convolutions without unfolding: `y = sum over taps t of W_t x_t`,
//! with `W_t` the `O x C` weights at kernel tap `t` and `x_t` the input
//! shifted by the tap's offset.
//!
//! On a zero-padded copy of the input whose rows are `Wp = W + 2 padding`
//! wide, every tap's shift is one constant offset in memory, so `x_t` is a
//! plain strided view of the copy and each term one matrix product (inner
//! dimension C) accumulated onto the output. The output is computed on the
//! padded grid, `H'` rows of `Wp` columns whose last `Wp - W'` are junk, and
//! cropped. The gradients run the same way: the input gradient as products
//! added onto shifted windows of a padded gradient, the weight gradient of
//! tap `t` as one product with `x_t` (the output gradient's junk columns
//! zeroed so they add nothing). One padded copy per image replaces im2col's
//! `k^2` copies of the input, at the price of `k^2` passes over the output.

use super::super::channel_affine::ChannelAffine;
use super::super::matmul::{matmul, parallelism_for, MatRef};
use super::{sized, ConvShape};
use rayon::prelude::*;

/// One image's padded input (or input gradient) and output (or output
/// gradient) on the padded grid.
#[derive(Default)]
struct Scratch {
    input: Vec<f32>,
    grid: Vec<f32>,
}

impl ConvShape {
    /// Whether the convolution runs by taps: stride 1, not pointwise (which
    /// needs no unfolding at all), and fewer output channels than input
    /// ones. Taps pass over the output `k^2` times where im2col copies the
    /// input `k^2` times, so they pay where the output is the smaller: the
    /// SSD heads (64 -> 24 channels and the like) ran 1.3-1.8x faster
    /// forward and backward, equal layers (64 -> 64) level, and 256 -> 256
    /// on a 10x10 map slower (`bench --ops`).
    pub(super) fn by_taps(&self) -> bool {
        self.geometry.stride == 1 && !self.pointwise() && self.out_channels < self.channels
    }

    fn padded_width(&self) -> usize {
        self.width + 2 * self.geometry.padding
    }

    /// Elements per channel of the padded input: its rows, and the slack
    /// that the last tap's view reads past them (junk columns only).
    fn padded_plane(&self) -> usize {
        let g = self.geometry;
        (self.height + 2 * g.padding) * self.padded_width() + (g.kernel - 1) * g.dilation
    }

    /// Columns of the output grid.
    fn grid_columns(&self) -> usize {
        self.out_height * self.padded_width()
    }

    /// Where tap `t`'s view starts in a padded plane.
    fn tap_offset(&self, t: usize) -> usize {
        let g = self.geometry;
        ((t / g.kernel) * self.padded_width() + t % g.kernel) * g.dilation
    }

    fn taps(&self) -> usize {
        self.geometry.kernel * self.geometry.kernel
    }

    /// The weights `w (O, C, k, k)` at tap `t`, an `O x C` view.
    fn tap_weights<'a>(&self, w: &'a [f32], t: usize) -> MatRef<'a> {
        let taps = self.taps();
        MatRef::with_strides(
            &w[t..],
            self.out_channels,
            self.channels,
            self.channels * taps,
            taps,
        )
    }

    /// The padded input `padded` shifted to tap `t`, a `C x grid` view.
    fn tap_input<'a>(&self, padded: &'a [f32], t: usize) -> MatRef<'a> {
        MatRef::strided(
            &padded[self.tap_offset(t)..],
            self.channels,
            self.grid_columns(),
            self.padded_plane(),
        )
    }

    /// Image `x (C, H, W)` zero-padded into `scratch`. A scratch buffer
    /// serves one convolution's images only, so its border, zeroed when it
    /// is first sized, stays zero: each image overwrites the interior alone.
    fn pad<'a>(&self, x: &[f32], scratch: &'a mut Vec<f32>) -> &'a [f32] {
        let (plane, wp, p) = (self.padded_plane(), self.padded_width(), self.geometry.padding);
        if scratch.len() != self.channels * plane {
            scratch.clear();
            scratch.resize(self.channels * plane, 0.0);
        }
        let padded = scratch.as_mut_slice();
        for (dst, src) in padded.chunks_mut(plane).zip(x.chunks(self.in_plane())) {
            for (dst, src) in dst[p * wp + p..].chunks_mut(wp).zip(src.chunks(self.width)) {
                dst[..self.width].copy_from_slice(src);
            }
        }
        padded
    }

    /// The interior of padded planes `padded` into image `x (C, H, W)`.
    fn crop_input(&self, padded: &[f32], x: &mut [f32]) {
        let (plane, wp, p) = (self.padded_plane(), self.padded_width(), self.geometry.padding);
        for (src, dst) in padded.chunks(plane).zip(x.chunks_mut(self.in_plane())) {
            for (src, dst) in src[p * wp + p..].chunks(wp).zip(dst.chunks_mut(self.width)) {
                dst.copy_from_slice(&src[..self.width]);
            }
        }
    }

    /// Output gradient `dy (O, H', W')` spread onto the grid in `scratch`,
    /// junk columns zero.
    fn spread<'a>(&self, dy: &[f32], scratch: &'a mut Vec<f32>) -> &'a [f32] {
        let (wp, wo) = (self.padded_width(), self.out_width);
        let grid = sized(scratch, self.out_channels * self.grid_columns());
        for (dst, src) in grid.chunks_mut(wp).zip(dy.chunks(wo)) {
            dst[..wo].copy_from_slice(src);
            dst[wo..].fill(0.0);
        }
        grid
    }

    /// `y = conv(x, w)`, one task per image.
    pub(super) fn forward_by_taps(
        &self,
        x: &[f32],
        w: &[f32],
        y: &mut [f32],
        epilogue: Option<&ChannelAffine>,
    ) {
        let (columns, wp, wo) = (self.grid_columns(), self.padded_width(), self.out_width);
        let parallelism = parallelism_for(self.batch);
        y.par_chunks_mut(self.out_channels * self.out_plane())
            .zip(x.par_chunks(self.channels * self.in_plane()))
            .for_each_init(Scratch::default, |scratch, (y, x)| {
                let padded = self.pad(x, &mut scratch.input);
                let grid = sized(&mut scratch.grid, self.out_channels * columns);
                for t in 0..self.taps() {
                    let (w_t, x_t) = (self.tap_weights(w, t), self.tap_input(padded, t));
                    matmul(grid, columns, w_t, x_t, t > 0, parallelism);
                }
                for (src, dst) in grid.chunks(wp).zip(y.chunks_mut(wo)) {
                    dst.copy_from_slice(&src[..wo]);
                }
                if let Some(epilogue) = epilogue {
                    for (o, plane) in y.chunks_mut(self.out_plane()).enumerate() {
                        epilogue.apply(o, plane);
                    }
                }
            });
    }

    /// `dx` = the input gradient of `dy`, one task per image.
    pub(super) fn input_grad_by_taps(&self, dy: &[f32], w: &[f32], dx: &mut [f32]) {
        let (columns, plane) = (self.grid_columns(), self.padded_plane());
        let parallelism = parallelism_for(self.batch);
        dx.par_chunks_mut(self.channels * self.in_plane())
            .zip(dy.par_chunks(self.out_channels * self.out_plane()))
            .for_each_init(Scratch::default, |scratch, (dx, dy)| {
                let dy = MatRef::new(self.spread(dy, &mut scratch.grid), self.out_channels, columns);
                let padded = sized(&mut scratch.input, self.channels * plane);
                padded.fill(0.0);
                for t in 0..self.taps() {
                    let window = &mut padded[self.tap_offset(t)..];
                    matmul(window, plane, self.tap_weights(w, t).t(), dy, true, parallelism);
                }
                self.crop_input(padded, dx);
            });
    }

    /// `dw` = the weight gradient of `dy`, from
    /// [`ConvShape::partial_weight_grads`] laid out tap after tap (each tap's
    /// `O x C` block contiguous, not `k^2` apart as in `dw`).
    pub(super) fn weight_grad_by_taps(&self, x: &[f32], dy: &[f32], dw: &mut [f32]) {
        let columns = self.grid_columns();
        let (taps, block) = (self.taps(), self.out_channels * self.channels);
        let parallelism = parallelism_for(self.batch);
        let partials = self.partial_weight_grads(x, dy, dw.len(), |scratch: &mut Scratch, dw, x, dy| {
            let padded = self.pad(x, &mut scratch.input);
            let dy = MatRef::new(self.spread(dy, &mut scratch.grid), self.out_channels, columns);
            for (t, dw_t) in dw.chunks_mut(block).enumerate() {
                matmul(
                    dw_t,
                    self.channels,
                    dy,
                    self.tap_input(padded, t).t(),
                    false,
                    parallelism,
                );
            }
        });
        for partial in partials.chunks(dw.len()) {
            for (t, partial) in partial.chunks(block).enumerate() {
                dw[t..]
                    .iter_mut()
                    .step_by(taps)
                    .zip(partial)
                    .for_each(|(d, p)| *d += p);
            }
        }
    }
}

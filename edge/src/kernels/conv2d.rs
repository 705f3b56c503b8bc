//! Dense 2-d convolution, NCHW, as matrix products over unfolded input
//! (im2col), a band of output rows at a time so that the unfolded band stays
//! in cache and bands of one image can run on different threads.
//!
//! For image `n`, with `cols` the unfolded input (one row per input channel
//! and kernel tap, one column per output pixel) and `W` the weights as an
//! `O x (C k k)` matrix:
//! - forward: `y_n = W cols`;
//! - input gradient: `cols' = W^T dy_n`, folded back (col2im) onto `dx_n`;
//! - weight gradient: `dW = sum_n dy_n cols^T`.
//!
//! Pointwise convolutions (1x1, stride 1, no padding) skip the unfolding:
//! the image already is `cols`; other stride-1 convolutions avoid it too, as
//! sums of shifted products (submodule `taps`).

use super::conv_op::{self, ConvKernel};
use super::matmul::{matmul, matmul_unchecked, parallelism_for, MatRef};
use super::ConvGeometry;
use super::{channel_affine::ChannelAffine, threads, KernelError};
use candle_core::{Result, Tensor};
use rayon::prelude::*;
use std::ops::Range;

mod taps;

/// Bytes of unfolded input a band aims at. gemm blocks its operands for the
/// caches itself but packs the weights again on every call, so fewer, wider
/// bands pay: on a 2-core AMD EPYC (512 KiB L2 a core, 32 MiB L3) VGG16-SSD300's
/// forward took 430-460 ms with 2-4 MiB bands against 495-505 with 512 KiB,
/// and the light SSD's step and inference were level (`bench`, interleaved).
const BAND_BYTES: usize = 2 * 1024 * 1024;

/// Dense convolution `x (N, C, H, W)` by `w (O, C, k, k)` -> `(N, O, H', W')`,
/// without bias, as a differentiable candle op (both gradients; any layout
/// in, contiguous copies are made if needed).
pub fn conv2d(x: &Tensor, w: &Tensor, geometry: ConvGeometry) -> Result<Tensor> {
    conv_op::apply::<ConvShape>(x, w, geometry)
}

/// [`conv2d`] followed by `epilogue` (a bias or a folded BatchNorm, and a
/// ReLU), applied to each band of the output as it is written, while it is
/// in cache. For inference: the output is off candle's graph.
pub fn conv2d_inference(
    x: &Tensor,
    w: &Tensor,
    geometry: ConvGeometry,
    epilogue: &ChannelAffine,
) -> Result<Tensor> {
    conv_op::apply_inference::<ConvShape>(x, w, geometry, epilogue)
}

/// The gradients of [`conv2d`] of `x` by `w` for the output gradient `dy`,
/// computed directly rather than by candle's backward pass: the input's (when
/// `input`) and the weights'. `x` and `w` must be contiguous.
pub fn conv2d_gradients(
    x: &Tensor,
    w: &Tensor,
    dy: &Tensor,
    geometry: ConvGeometry,
    input: bool,
) -> Result<(Option<Tensor>, Tensor)> {
    let (dx, dw) = conv_op::gradients::<ConvShape>(x, w, dy, geometry, input, true)?;
    Ok((dx, dw.expect("the weight gradient was asked for")))
}

/// The sizes of one convolution, and its loops.
#[derive(Clone, Copy, Debug)]
pub(super) struct ConvShape {
    batch: usize,
    channels: usize,
    height: usize,
    width: usize,
    out_channels: usize,
    out_height: usize,
    out_width: usize,
    geometry: ConvGeometry,
}

impl ConvShape {
    pub(super) fn in_plane(&self) -> usize {
        self.height * self.width
    }

    pub(super) fn out_plane(&self) -> usize {
        self.out_height * self.out_width
    }

    /// Rows of the unfolded input: one per channel and kernel tap.
    fn unfolded_rows(&self) -> usize {
        self.channels * self.geometry.kernel * self.geometry.kernel
    }

    fn pointwise(&self) -> bool {
        let g = self.geometry;
        g.kernel == 1 && g.stride == 1 && g.padding == 0
    }

    /// Output rows per band: few enough for [`BAND_BYTES`], and at least
    /// `min_bands` bands per image where the rows allow.
    fn band_rows(&self, min_bands: usize) -> usize {
        let row_bytes = self.unfolded_rows() * self.out_width * std::mem::size_of::<f32>();
        let for_cache = BAND_BYTES / row_bytes.max(1);
        let for_threads = self.out_height.div_ceil(min_bands.max(1));
        for_cache.min(for_threads).max(1)
    }

    /// The bands of `rows` output rows, top to bottom.
    fn bands(&self, rows: usize) -> impl Iterator<Item = Range<usize>> {
        let height = self.out_height;
        (0..height)
            .step_by(rows)
            .map(move |start| start..(start + rows).min(height))
    }

    /// For a stride-1 convolution, the convolution that maps its output
    /// gradient to its input gradient: stride 1, input and output channels
    /// swapped, padding `dilation (k - 1) - padding` (which restores the
    /// input's sides). Run forwards by the weights of
    /// [`ConvShape::flipped_transposed_weights`], it replaces a product and
    /// a fold (col2im, `k^2` overlapping scatter-adds) by the forward pass's
    /// unfold and a product with a `k^2` times longer inner dimension.
    /// `None` for other strides, pointwise convolutions (no fold to save) and
    /// paddings wider than the kernel's reach.
    fn transposed(&self) -> Option<ConvShape> {
        let g = self.geometry;
        let reach = g.dilation * (g.kernel - 1);
        (g.stride == 1 && !self.pointwise() && g.padding <= reach).then(|| ConvShape {
            batch: self.batch,
            channels: self.out_channels,
            height: self.out_height,
            width: self.out_width,
            out_channels: self.channels,
            out_height: self.height,
            out_width: self.width,
            geometry: ConvGeometry {
                padding: reach - g.padding,
                ..g
            },
        })
    }

    /// The weights `w (O, C, k, k)` as `(C, O, k, k)`, each kernel turned by
    /// 180 degrees: `w'[c][o][i][j] = w[o][c][k-1-i][k-1-j]`.
    fn flipped_transposed_weights(&self, w: &[f32]) -> Vec<f32> {
        let (o, c, taps) = (self.out_channels, self.channels, self.geometry.kernel.pow(2));
        let mut flipped = vec![0.0; w.len()];
        for (oc, kernel) in w.chunks_exact(taps).enumerate() {
            let (out, input) = (oc / c, oc % c);
            let dst = &mut flipped[(input * o + out) * taps..][..taps];
            dst.iter_mut().zip(kernel.iter().rev()).for_each(|(d, s)| *d = *s);
        }
        flipped
    }

    /// Calls `visit(unfolded_row, column, input, len)` for every run of
    /// output pixels in `rows` whose input pixels for `unfolded_row` lie
    /// inside the image: column `column + i` of the band (row-major over its
    /// pixels) reads input element `input + i * stride` of the image.
    /// Pixels not visited read zero padding.
    pub(super) fn for_each_run(&self, rows: Range<usize>, mut visit: impl FnMut(usize, usize, usize, usize)) {
        let ConvGeometry {
            kernel,
            stride,
            padding,
            dilation,
        } = self.geometry;
        for c in 0..self.channels {
            for ky in 0..kernel {
                let (y_lo, y_hi) = inside(self.out_height, self.height, stride, ky * dilation, padding);
                let band = rows.start.max(y_lo)..rows.end.min(y_hi);
                for kx in 0..kernel {
                    let (x_lo, x_hi) = inside(self.out_width, self.width, stride, kx * dilation, padding);
                    if x_lo == x_hi {
                        continue;
                    }
                    let row = (c * kernel + ky) * kernel + kx;
                    for oy in band.clone() {
                        let iy = oy * stride + ky * dilation - padding;
                        let ix = x_lo * stride + kx * dilation - padding;
                        let column = (oy - rows.start) * self.out_width + x_lo;
                        visit(
                            row,
                            column,
                            c * self.in_plane() + iy * self.width + ix,
                            x_hi - x_lo,
                        );
                    }
                }
            }
        }
    }

    /// One weight gradient of `len` elements per image, each filled by
    /// `fill(scratch, partial, x_n, dy_n)` from the image's input and output
    /// gradient, images spread over rayon's pool: partial sums for the caller
    /// to add in image order, so that the result does not depend on
    /// scheduling.
    pub(super) fn partial_weight_grads<S: Default>(
        &self,
        x: &[f32],
        dy: &[f32],
        len: usize,
        fill: impl Fn(&mut S, &mut [f32], &[f32], &[f32]) + Sync + Send,
    ) -> Vec<f32> {
        let mut partials = vec![0.0; self.batch * len];
        partials
            .par_chunks_mut(len)
            .zip(x.par_chunks(self.channels * self.in_plane()))
            .zip(dy.par_chunks(self.out_channels * self.out_plane()))
            .for_each_init(S::default, |scratch, ((dw, x), dy)| fill(scratch, dw, x, dy));
        partials
    }

    /// Output rows `rows` of one image's output gradient `dy`, as an
    /// `out_channels x pixels` view.
    fn band_gradient<'a>(&self, dy: &'a [f32], rows: &Range<usize>) -> MatRef<'a> {
        let pixels = rows.len() * self.out_width;
        MatRef::strided(
            &dy[rows.start * self.out_width..],
            self.out_channels,
            pixels,
            self.out_plane(),
        )
    }

    /// The unfolded input of output rows `rows` of image `x`, as a
    /// `unfolded_rows x pixels` matrix: a view of `x` for pointwise
    /// convolutions, else unfolded into `scratch`.
    fn columns<'a>(&self, x: &'a [f32], rows: Range<usize>, scratch: &'a mut Vec<f32>) -> MatRef<'a> {
        let pixels = rows.len() * self.out_width;
        if self.pointwise() {
            return MatRef::strided(
                &x[rows.start * self.width..],
                self.channels,
                pixels,
                self.in_plane(),
            );
        }
        let cols = sized(scratch, self.unfolded_rows() * pixels);
        cols.fill(0.0);
        let stride = self.geometry.stride;
        self.for_each_run(rows, |row, column, input, len| {
            let dst = &mut cols[row * pixels + column..][..len];
            if stride == 1 {
                dst.copy_from_slice(&x[input..][..len]);
            } else {
                dst.iter_mut()
                    .zip(x[input..].iter().step_by(stride))
                    .for_each(|(d, s)| *d = *s);
            }
        });
        MatRef::new(cols, self.unfolded_rows(), pixels)
    }
}

impl ConvKernel for ConvShape {
    const OP: &'static str = "conv2d";

    /// The convolution of an input of dimensions `x` by weights `w`.
    fn new(x: [usize; 4], w: [usize; 4], geometry: ConvGeometry) -> std::result::Result<Self, KernelError> {
        let [batch, channels, height, width] = x;
        let k = geometry.kernel;
        if w[1..] != [channels, k, k] {
            return Err(KernelError::Shape {
                op: Self::OP,
                operand: "weight",
                got: w.to_vec(),
                expected: format!("(out, {channels}, {k}, {k})"),
            });
        }
        let reach = geometry.dilation * (k - 1) + 1;
        if height + 2 * geometry.padding < reach
            || width + 2 * geometry.padding < reach
            || geometry.stride == 0
        {
            return Err(KernelError::Shape {
                op: Self::OP,
                operand: "input",
                got: x.to_vec(),
                expected: format!("sides of at least {reach} with padding {}", geometry.padding),
            });
        }
        Ok(Self {
            batch,
            channels,
            height,
            width,
            out_channels: w[0],
            out_height: geometry.output_size(height),
            out_width: geometry.output_size(width),
            geometry,
        })
    }

    /// (N, O, H', W').
    fn output_dims(&self) -> [usize; 4] {
        [self.batch, self.out_channels, self.out_height, self.out_width]
    }

    /// `y = conv(x, w)`; tasks are (image, band) pairs. This and both
    /// gradients run by taps instead where [`ConvShape::by_taps`] says so.
    fn forward(&self, x: &[f32], w: &[f32], y: &mut [f32], epilogue: Option<&ChannelAffine>) {
        if self.by_taps() {
            return self.forward_by_taps(x, w, y, epilogue);
        }
        let rows = self.band_rows(threads().div_ceil(self.batch));
        let bands = self.out_height.div_ceil(rows);
        let tasks = self.batch * bands;
        let weights = MatRef::new(w, self.out_channels, self.unfolded_rows());
        let parallelism = parallelism_for(tasks);
        let y = SharedOutput(y.as_mut_ptr());
        (0..tasks)
            .into_par_iter()
            .for_each_init(Vec::new, |scratch, task| {
                let (n, band) = (task / bands, task % bands);
                let band = band * rows..((band + 1) * rows).min(self.out_height);
                let image = &x[n * self.channels * self.in_plane()..][..self.channels * self.in_plane()];
                let start = n * self.out_channels * self.out_plane() + band.start * self.out_width;
                let pixels = band.len() * self.out_width;
                let cols = self.columns(image, band, scratch);
                // SAFETY: `y` holds the whole output; task (n, band) alone writes
                // the band's pixels of image n's output channels (out_channels
                // rows of cols.cols elements, out_plane apart, from `start`).
                unsafe { matmul_unchecked(y.at(start), self.out_plane(), weights, cols, false, parallelism) }
                if let Some(epilogue) = epilogue {
                    for o in 0..self.out_channels {
                        // SAFETY: row o of the band just written, as above.
                        let row = unsafe { y.slice(start + o * self.out_plane(), pixels) };
                        epilogue.apply(o, row);
                    }
                }
            });
    }

    /// `dx` (zeroed) += the input gradient of `dy`; one task per image.
    fn input_grad(&self, dy: &[f32], w: &[f32], dx: &mut [f32]) {
        if self.by_taps() {
            return self.input_grad_by_taps(dy, w, dx);
        }
        if let Some(transposed) = self.transposed() {
            return transposed.forward(dy, &self.flipped_transposed_weights(w), dx, None);
        }
        let rows = self.band_rows(1);
        let weights_t = MatRef::new(w, self.out_channels, self.unfolded_rows()).t();
        let parallelism = parallelism_for(self.batch);
        let stride = self.geometry.stride;
        dx.par_chunks_mut(self.channels * self.in_plane())
            .zip(dy.par_chunks(self.out_channels * self.out_plane()))
            .for_each_init(Vec::new, |scratch, (dx, dy)| {
                for band in self.bands(rows) {
                    let pixels = band.len() * self.out_width;
                    let dy = self.band_gradient(dy, &band);
                    if self.pointwise() {
                        let dx = &mut dx[band.start * self.width..];
                        matmul(dx, self.in_plane(), weights_t, dy, false, parallelism);
                        continue;
                    }
                    let cols = sized(scratch, self.unfolded_rows() * pixels);
                    matmul(cols, pixels, weights_t, dy, false, parallelism);
                    self.for_each_run(band, |row, column, input, len| {
                        let src = &cols[row * pixels + column..][..len];
                        let add = |(d, s): (&mut f32, &f32)| *d += s;
                        // Stride 1 as a plain slice zip: it vectorises, `step_by` does not.
                        if stride == 1 {
                            dx[input..][..len].iter_mut().zip(src).for_each(add);
                        } else {
                            dx[input..].iter_mut().step_by(stride).zip(src).for_each(add);
                        }
                    });
                }
            });
    }

    /// `dw` = the weight gradient of `dy`, from [`ConvShape::partial_weight_grads`].
    fn weight_grad(&self, x: &[f32], dy: &[f32], dw: &mut [f32]) {
        if self.by_taps() {
            return self.weight_grad_by_taps(x, dy, dw);
        }
        let rows = self.band_rows(1);
        let parallelism = parallelism_for(self.batch);
        let partials = self.partial_weight_grads(x, dy, dw.len(), |scratch: &mut Vec<f32>, dw, x, dy| {
            for (i, band) in self.bands(rows).enumerate() {
                let dy = self.band_gradient(dy, &band);
                let cols = self.columns(x, band, scratch);
                matmul(dw, self.unfolded_rows(), dy, cols.t(), i > 0, parallelism);
            }
        });
        for partial in partials.chunks(dw.len()) {
            dw.iter_mut().zip(partial).for_each(|(d, p)| *d += p);
        }
    }
}

/// Output positions `lo..hi` (of `outputs`) whose input position
/// `o * stride + offset - padding` lies inside `0..input`.
pub(super) fn inside(
    outputs: usize,
    input: usize,
    stride: usize,
    offset: usize,
    padding: usize,
) -> (usize, usize) {
    let hi = (input + padding)
        .saturating_sub(offset)
        .div_ceil(stride)
        .min(outputs);
    let lo = padding.saturating_sub(offset).div_ceil(stride).min(hi);
    (lo, hi)
}

/// The first `len` elements of `scratch`, grown if needed (contents stale).
pub(super) fn sized(scratch: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if scratch.len() < len {
        scratch.resize(len, 0.0);
    }
    &mut scratch[..len]
}

/// The output buffer, shared by tasks that write disjoint parts of it.
#[derive(Clone, Copy)]
struct SharedOutput(*mut f32);

// SAFETY: only `forward` builds one, and its tasks write disjoint elements.
unsafe impl Send for SharedOutput {}
unsafe impl Sync for SharedOutput {}

impl SharedOutput {
    /// The element `offset` past the start.
    fn at(self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }

    /// The `len` elements from `offset`.
    ///
    /// # Safety
    /// They must lie inside the buffer, and no other task may touch them
    /// while the slice lives.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self, offset: usize, len: usize) -> &mut [f32] {
        // SAFETY: the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.at(offset), len) }
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{assert_same_op, check_against_finite_differences, uniform};
    use super::*;

    fn geometry(kernel: usize, stride: usize, padding: usize, dilation: usize) -> ConvGeometry {
        ConvGeometry {
            kernel,
            stride,
            padding,
            dilation,
        }
    }

    /// Input dims, output channels and geometry of the cases: odd sides,
    /// stride 2, padding, dilation, pointwise, batch 1 and 4; stride-1 cases
    /// with fewer outputs than inputs run by taps, the others by im2col
    /// with the input gradient as a transposed convolution (save a 1x1
    /// kernel with padding, wider than its reach).
    /// (Candle's input gradient has the wrong width where a stride-2
    /// convolution drops a different number of rows and columns, so the
    /// cases avoid it.)
    fn cases() -> Vec<([usize; 4], usize, ConvGeometry)> {
        vec![
            ([1, 3, 7, 9], 5, geometry(3, 1, 1, 1)),
            ([4, 3, 9, 7], 6, geometry(3, 2, 1, 1)),
            ([2, 4, 11, 10], 3, geometry(3, 1, 2, 2)),
            ([4, 5, 6, 7], 4, geometry(1, 1, 0, 1)),
            ([1, 2, 5, 5], 3, geometry(3, 1, 0, 1)),
            ([3, 2, 9, 7], 2, geometry(1, 2, 0, 1)),
            ([4, 6, 8, 7], 4, geometry(3, 1, 1, 1)),
            ([1, 5, 6, 6], 2, geometry(3, 1, 0, 1)),
            ([2, 3, 9, 8], 5, geometry(3, 1, 2, 2)),
            ([1, 2, 6, 5], 4, geometry(1, 1, 1, 1)),
        ]
    }

    fn reference(g: ConvGeometry) -> impl Fn(&[Tensor]) -> Result<Tensor> {
        move |t: &[Tensor]| t[0].conv2d(&t[1], g.padding, g.stride, g.dilation, 1)
    }

    fn kernel(g: ConvGeometry) -> impl Fn(&[Tensor]) -> Result<Tensor> {
        move |t: &[Tensor]| conv2d(&t[0], &t[1], g)
    }

    #[test]
    fn matches_candles_convolution_and_its_gradients() -> Result<()> {
        for (i, (dims, out, g)) in cases().into_iter().enumerate() {
            let inputs = [
                uniform(&dims, i as u64)?,
                uniform(&[out, dims[1], g.kernel, g.kernel], 50 + i as u64)?,
            ];
            assert_same_op(&inputs, &kernel(g), &reference(g), 1e-5, &format!("case {i}"))?;
        }
        Ok(())
    }

    #[test]
    fn gradients_match_finite_differences() -> Result<()> {
        let mut cases = cases();
        cases.push(([2, 3, 9, 8], 4, geometry(3, 2, 1, 1)));
        for (i, (dims, out, g)) in cases.into_iter().enumerate() {
            let inputs = [
                uniform(&dims, i as u64)?,
                uniform(&[out, dims[1], g.kernel, g.kernel], 50 + i as u64)?,
            ];
            check_against_finite_differences(&inputs, 1e-2, &kernel(g))?;
        }
        Ok(())
    }

    #[test]
    fn bands_split_large_images_without_changing_the_result() -> Result<()> {
        // 40 channels of 3x3 taps over 64 columns: 92 KiB of unfolded input
        // per output row, so the 30 rows take two bands.
        let g = geometry(3, 1, 1, 1);
        let shape = ConvShape::new([1, 40, 30, 64], [2, 40, 3, 3], g)?;
        assert!(shape.band_rows(1) < 30);
        let inputs = [uniform(&[1, 40, 30, 64], 1)?, uniform(&[2, 40, 3, 3], 2)?];
        assert_same_op(&inputs, &kernel(g), &reference(g), 1e-4, "banded")
    }

    #[test]
    fn taps_run_the_stride_one_cases_with_fewer_outputs() -> std::result::Result<(), KernelError> {
        let by_taps = |x, w| Ok::<_, KernelError>(ConvShape::new(x, w, geometry(3, 1, 1, 1))?.by_taps());
        assert!(by_taps([4, 6, 8, 7], [4, 6, 3, 3])?);
        assert!(
            !by_taps([1, 3, 7, 9], [5, 3, 3, 3])?,
            "more outputs than inputs: im2col"
        );
        assert!(
            !ConvShape::new([4, 3, 9, 7], [2, 3, 3, 3], geometry(3, 2, 1, 1))?.by_taps(),
            "stride 2"
        );
        Ok(())
    }

    #[test]
    fn refuses_mismatched_weights() {
        let x = Tensor::zeros((1, 3, 5, 5), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
        let w = Tensor::zeros((2, 4, 3, 3), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
        let err = conv2d(&x, &w, geometry(3, 1, 1, 1)).unwrap_err().to_string();
        assert!(err.contains("weight has shape [2, 4, 3, 3]"), "{err}");
    }
}

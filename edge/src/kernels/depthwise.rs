//! Depthwise 2-d convolution (groups == channels: one `k x k` filter per
//! channel, the building block of MobileNet-style backbones), which candle
//! runs as one small convolution per channel. Here each (image, channel)
//! plane is one task of direct loops over the runs of
//! `ConvShape::for_each_run` for a one-channel image; stride-1 runs are
//! contiguous and vectorise.

use super::conv2d::ConvShape;
use super::conv_op::{self, ConvKernel};
use super::ConvGeometry;
use super::{channel_affine::ChannelAffine, KernelError};
use candle_core::{Result, Tensor};
use rayon::prelude::*;

/// Depthwise convolution `x (N, C, H, W)` by `w (C, 1, k, k)` ->
/// `(N, C, H', W')`, without bias, as a differentiable candle op
/// (contiguous copies are made if needed).
pub fn depthwise_conv2d(x: &Tensor, w: &Tensor, geometry: ConvGeometry) -> Result<Tensor> {
    conv_op::apply::<DepthwiseShape>(x, w, geometry)
}

/// The sizes of one depthwise convolution: its batch and channels, and the
/// one-channel convolution each plane goes through.
#[derive(Clone, Copy, Debug)]
struct DepthwiseShape {
    batch: usize,
    channels: usize,
    plane: ConvShape,
    geometry: ConvGeometry,
}

impl DepthwiseShape {
    /// Every output row of a plane.
    fn all_rows(&self) -> std::ops::Range<usize> {
        0..self.plane.output_dims()[2]
    }

    /// The filter of plane `i` (planes run over images, then channels).
    fn filter<'a>(&self, w: &'a [f32], i: usize) -> &'a [f32] {
        let taps = self.geometry.kernel * self.geometry.kernel;
        &w[i % self.channels * taps..][..taps]
    }
}

impl ConvKernel for DepthwiseShape {
    const OP: &'static str = "depthwise_conv2d";

    fn new(x: [usize; 4], w: [usize; 4], geometry: ConvGeometry) -> std::result::Result<Self, KernelError> {
        let [batch, channels, h, width] = x;
        let k = geometry.kernel;
        if w != [channels, 1, k, k] {
            return Err(KernelError::Shape {
                op: Self::OP,
                operand: "weight",
                got: w.to_vec(),
                expected: format!("({channels}, 1, {k}, {k})"),
            });
        }
        Ok(Self {
            batch,
            channels,
            plane: ConvShape::new([1, 1, h, width], [1, 1, k, k], geometry)?,
            geometry,
        })
    }

    fn output_dims(&self) -> [usize; 4] {
        let [_, _, h, w] = self.plane.output_dims();
        [self.batch, self.channels, h, w]
    }

    /// One task per (image, channel) plane.
    fn forward(&self, x: &[f32], w: &[f32], y: &mut [f32], epilogue: Option<&ChannelAffine>) {
        let stride = self.geometry.stride;
        y.par_chunks_mut(self.plane.out_plane())
            .zip(x.par_chunks(self.plane.in_plane()))
            .enumerate()
            .for_each(|(i, (y, x))| {
                let w = self.filter(w, i);
                self.plane
                    .for_each_run(self.all_rows(), |tap, column, input, len| {
                        let taps = x[input..].iter().step_by(stride);
                        y[column..][..len]
                            .iter_mut()
                            .zip(taps)
                            .for_each(|(y, x)| *y += w[tap] * x);
                    });
                if let Some(epilogue) = epilogue {
                    epilogue.apply(i % self.channels, y);
                }
            });
    }

    /// One task per (image, channel) plane.
    fn input_grad(&self, dy: &[f32], w: &[f32], dx: &mut [f32]) {
        let stride = self.geometry.stride;
        dx.par_chunks_mut(self.plane.in_plane())
            .zip(dy.par_chunks(self.plane.out_plane()))
            .enumerate()
            .for_each(|(i, (dx, dy))| {
                let w = self.filter(w, i);
                self.plane
                    .for_each_run(self.all_rows(), |tap, column, input, len| {
                        let taps = dx[input..].iter_mut().step_by(stride);
                        taps.zip(&dy[column..][..len])
                            .for_each(|(dx, dy)| *dx += w[tap] * dy);
                    });
            });
    }

    /// One task per channel, summing its images in order.
    fn weight_grad(&self, x: &[f32], dy: &[f32], dw: &mut [f32]) {
        let (stride, taps) = (self.geometry.stride, self.geometry.kernel * self.geometry.kernel);
        let (in_plane, out_plane) = (self.plane.in_plane(), self.plane.out_plane());
        dw.par_chunks_mut(taps).enumerate().for_each(|(c, dw)| {
            for n in 0..self.batch {
                let plane = n * self.channels + c;
                let (x, dy) = (
                    &x[plane * in_plane..][..in_plane],
                    &dy[plane * out_plane..][..out_plane],
                );
                self.plane
                    .for_each_run(self.all_rows(), |tap, column, input, len| {
                        let xs = x[input..].iter().step_by(stride);
                        dw[tap] += dy[column..][..len]
                            .iter()
                            .zip(xs)
                            .map(|(dy, x)| dy * x)
                            .sum::<f32>();
                    });
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{assert_close, assert_same_op, check_against_finite_differences, uniform};
    use super::*;

    #[test]
    fn matches_candles_grouped_convolution_and_finite_differences() -> Result<()> {
        let g = |kernel, stride, padding, dilation| ConvGeometry {
            kernel,
            stride,
            padding,
            dilation,
        };
        let cases = [
            ([1, 3, 7, 9], g(3, 1, 1, 1)),
            ([4, 5, 9, 7], g(3, 2, 1, 1)),
            ([2, 4, 11, 10], g(3, 1, 2, 2)),
            ([4, 2, 7, 5], g(5, 2, 2, 1)),
        ];
        for (i, (dims, g)) in cases.into_iter().enumerate() {
            let inputs = [
                uniform(&dims, i as u64)?,
                uniform(&[dims[1], 1, g.kernel, g.kernel], 9 + i as u64)?,
            ];
            let ours = |t: &[Tensor]| depthwise_conv2d(&t[0], &t[1], g);
            let reference = |t: &[Tensor]| t[0].conv2d(&t[1], g.padding, g.stride, g.dilation, dims[1]);
            assert_same_op(&inputs, &ours, &reference, 1e-5, &format!("case {i}"))?;
            check_against_finite_differences(&inputs, 1e-2, &ours)?;
        }
        // At inference, with a bias and ReLU applied as each plane is written.
        let (x, w, bias) = (
            uniform(&[2, 3, 7, 6], 30)?,
            uniform(&[3, 1, 3, 3], 31)?,
            uniform(&[3], 32)?,
        );
        let epilogue = ChannelAffine::bias(Some(&bias), 3, true)?;
        let fused = conv_op::apply_inference::<DepthwiseShape>(&x, &w, g(3, 1, 1, 1), &epilogue)?;
        let separate = depthwise_conv2d(&x, &w, g(3, 1, 1, 1))?
            .broadcast_add(&bias.reshape((1, 3, 1, 1))?)?
            .relu()?;
        assert_close(&fused, &separate, 0.0, "fused epilogue")?;
        // Where candle's input gradient has the wrong width: 9 x 8, stride 2.
        let inputs = [uniform(&[2, 3, 9, 8], 20)?, uniform(&[3, 1, 3, 3], 21)?];
        check_against_finite_differences(&inputs, 1e-2, &|t| depthwise_conv2d(&t[0], &t[1], g(3, 2, 1, 1)))
    }
}

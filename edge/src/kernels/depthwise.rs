//! Depthwise 2-d convolution (groups == channels: one `k x k` filter per
//! channel, the building block of MobileNet-style backbones), which candle
//! runs as one small convolution per channel. Here each (image, channel)
//! plane is one task of direct loops over the runs of
//! [`ConvShape::for_each_run`] for a one-channel image; stride-1 runs are
//! contiguous and vectorise.

use super::conv2d::ConvShape;
use super::{dims4, f32_slice, KernelError};
use crate::detect::ops::ConvGeometry;
use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

const OP: &str = "depthwise_conv2d";

/// Depthwise convolution `x (N, C, H, W)` by `w (C, 1, k, k)` ->
/// `(N, C, H', W')`, without bias, as a differentiable candle op.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DepthwiseConv2d(pub ConvGeometry);

/// Applies [`DepthwiseConv2d`] (contiguous copies are made if needed).
pub fn depthwise_conv2d(x: &Tensor, w: &Tensor, geometry: ConvGeometry) -> Result<Tensor> {
    x.contiguous()?
        .apply_op2(&w.contiguous()?, DepthwiseConv2d(geometry))
}

impl CustomOp2 for DepthwiseConv2d {
    fn name(&self) -> &'static str {
        OP
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let shape = DepthwiseShape::new(dims4(OP, "input", l1)?, dims4(OP, "weight", l2)?, self.0)?;
        let (x, w) = (f32_slice(OP, "input", s1, l1)?, f32_slice(OP, "weight", s2, l2)?);
        let mut y = vec![0.0; shape.output_dims().iter().product()];
        let stride = self.0.stride;
        y.par_chunks_mut(shape.plane.out_plane())
            .zip(x.par_chunks(shape.plane.in_plane()))
            .enumerate()
            .for_each(|(i, (y, x))| {
                let w = shape.filter(w, i);
                shape
                    .plane
                    .for_each_run(shape.all_rows(), |tap, column, input, len| {
                        let taps = x[input..].iter().step_by(stride);
                        y[column..][..len]
                            .iter_mut()
                            .zip(taps)
                            .for_each(|(y, x)| *y += w[tap] * x);
                    });
            });
        Ok((CpuStorage::F32(y), Shape::from_dims(&shape.output_dims())))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let dy = dy.contiguous()?;
        let dx = x
            .track_op()
            .then(|| dy.apply_op2_no_bwd(w, &InputGrad(self.0, x.dims4()?.into())))
            .transpose()?;
        let dw = w
            .track_op()
            .then(|| x.apply_op2_no_bwd(&dy, &WeightGrad(self.0, w.dims4()?.into())))
            .transpose()?;
        Ok((dx, dw))
    }
}

/// `(dy, w) -> dx` for an input of the given dimensions.
struct InputGrad(ConvGeometry, [usize; 4]);

impl CustomOp2 for InputGrad {
    fn name(&self) -> &'static str {
        "depthwise_conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let shape = DepthwiseShape::new(self.1, dims4(OP, "weight", l2)?, self.0)?;
        shape.check_output(l1)?;
        let (dy, w) = (
            f32_slice(OP, "output gradient", s1, l1)?,
            f32_slice(OP, "weight", s2, l2)?,
        );
        let mut dx = vec![0.0; self.1.iter().product()];
        let stride = self.0.stride;
        dx.par_chunks_mut(shape.plane.in_plane())
            .zip(dy.par_chunks(shape.plane.out_plane()))
            .enumerate()
            .for_each(|(i, (dx, dy))| {
                let w = shape.filter(w, i);
                shape
                    .plane
                    .for_each_run(shape.all_rows(), |tap, column, input, len| {
                        let taps = dx[input..].iter_mut().step_by(stride);
                        taps.zip(&dy[column..][..len])
                            .for_each(|(dx, dy)| *dx += w[tap] * dy);
                    });
            });
        Ok((CpuStorage::F32(dx), Shape::from_dims(&self.1)))
    }
}

/// `(x, dy) -> dw` for weights of the given dimensions; one task per
/// channel, summing its images in order.
struct WeightGrad(ConvGeometry, [usize; 4]);

impl CustomOp2 for WeightGrad {
    fn name(&self) -> &'static str {
        "depthwise_conv2d-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let shape = DepthwiseShape::new(dims4(OP, "input", l1)?, self.1, self.0)?;
        shape.check_output(l2)?;
        let (x, dy) = (
            f32_slice(OP, "input", s1, l1)?,
            f32_slice(OP, "output gradient", s2, l2)?,
        );
        let mut dw = vec![0.0; self.1.iter().product()];
        let (stride, taps) = (self.0.stride, self.0.kernel * self.0.kernel);
        let (in_plane, out_plane) = (shape.plane.in_plane(), shape.plane.out_plane());
        dw.par_chunks_mut(taps).enumerate().for_each(|(c, dw)| {
            for n in 0..shape.batch {
                let plane = n * shape.channels + c;
                let (x, dy) = (
                    &x[plane * in_plane..][..in_plane],
                    &dy[plane * out_plane..][..out_plane],
                );
                shape
                    .plane
                    .for_each_run(shape.all_rows(), |tap, column, input, len| {
                        let xs = x[input..].iter().step_by(stride);
                        dw[tap] += dy[column..][..len]
                            .iter()
                            .zip(xs)
                            .map(|(dy, x)| dy * x)
                            .sum::<f32>();
                    });
            }
        });
        Ok((CpuStorage::F32(dw), Shape::from_dims(&self.1)))
    }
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
    fn new(x: [usize; 4], w: [usize; 4], geometry: ConvGeometry) -> std::result::Result<Self, KernelError> {
        let [batch, channels, h, width] = x;
        let k = geometry.kernel;
        if w != [channels, 1, k, k] {
            return Err(KernelError::Shape {
                op: OP,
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

    fn check_output(&self, layout: &Layout) -> std::result::Result<(), KernelError> {
        if layout.dims() == self.output_dims() {
            return Ok(());
        }
        Err(KernelError::Shape {
            op: OP,
            operand: "output gradient",
            got: layout.dims().to_vec(),
            expected: format!("{:?}", self.output_dims()),
        })
    }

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

#[cfg(test)]
mod tests {
    use super::super::testing::{assert_close, check_against_finite_differences, gradients, uniform};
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
            let (y, grads) = gradients(&inputs, &ours)?;
            let (y_ref, grads_ref) = gradients(&inputs, &reference)?;
            assert_close(&y, &y_ref, 1e-5, &format!("case {i} output"))?;
            assert_close(
                &grads[0],
                &grads_ref[0],
                1e-5,
                &format!("case {i} input gradient"),
            )?;
            assert_close(
                &grads[1],
                &grads_ref[1],
                1e-5,
                &format!("case {i} weight gradient"),
            )?;
            check_against_finite_differences(&inputs, 1e-2, &ours)?;
        }
        // Where candle's input gradient has the wrong width: 9 x 8, stride 2.
        let inputs = [uniform(&[2, 3, 9, 8], 20)?, uniform(&[3, 1, 3, 3], 21)?];
        check_against_finite_differences(&inputs, 1e-2, &|t| depthwise_conv2d(&t[0], &t[1], g(3, 2, 1, 1)))
    }
}

//! The tensor operations the detector spends its time in, in one place so
//! that the models need not know which implementation runs them: on the CPU
//! the [`crate::kernels`] (custom ops with forward and backward), elsewhere
//! (CUDA) and inside [`kernels::with_reference_ops`] candle's own ops. Every
//! function stays differentiable and works on any device.

/// The kernels' convolution geometry, which the models describe their
/// layers with.
pub use crate::kernels::ConvGeometry;
use crate::kernels::{self, channel_affine::ChannelAffine, max_pool::PoolGeometry};
use candle_core::{ModuleT, Result, Tensor};
use candle_nn::BatchNorm;

/// Dense 2-d convolution: `x` (N, C, H, W), `weight` (O, C, k, k), optional
/// `bias` (O) -> (N, O, H', W').
pub fn conv2d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, g: ConvGeometry) -> Result<Tensor> {
    let y = if kernels::serve(x.device()) {
        kernels::conv2d::conv2d(x, weight, g)?
    } else {
        x.conv2d(weight, g.padding, g.stride, g.dilation, 1)?
    };
    add_bias(y, bias)
}

/// At inference: [`conv2d`], then `bn` on its running statistics (or the
/// `bias`), then ReLU when `relu`. On the CPU kernels this is one op that
/// applies the per-channel map to each band of the output as it writes it
/// ([`kernels::conv2d::conv2d_inference`]): the same values as the separate
/// ops, to the bit, without their passes over the whole map, but off
/// candle's graph. Elsewhere, and for a bias and a BatchNorm together, the
/// separate ops.
pub fn conv2d_inference(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    bn: Option<&BatchNorm>,
    relu: bool,
    g: ConvGeometry,
) -> Result<Tensor> {
    if kernels::serve(x.device()) {
        let epilogue = match (bias, bn) {
            (_, None) => Some(ChannelAffine::bias(bias, weight.dim(0)?, relu)?),
            (None, Some(bn)) if bn.weight_and_bias().is_some() => {
                Some(kernels::batch_norm::folded(bn, relu)?)
            }
            _ => None,
        };
        if let Some(epilogue) = epilogue {
            return kernels::conv2d::conv2d_inference(x, weight, g, &epilogue);
        }
    }
    let y = conv2d(x, weight, bias, g)?;
    match bn {
        Some(bn) => batch_norm(&y, bn, false, relu),
        None if relu => y.relu(),
        None => Ok(y),
    }
}

/// Depthwise 2-d convolution (one filter per channel): `x` (N, C, H, W),
/// `weight` (C, 1, k, k), optional `bias` (C) -> (N, C, H', W').
pub fn depthwise_conv2d(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    g: ConvGeometry,
) -> Result<Tensor> {
    let y = if kernels::serve(x.device()) {
        kernels::depthwise::depthwise_conv2d(x, weight, g)?
    } else {
        x.conv2d(weight, g.padding, g.stride, g.dilation, x.dim(1)?)?
    };
    add_bias(y, bias)
}

/// `bn` applied to `x` (N, C, H, W) with batch statistics (updating the
/// running ones) when `train`, with the running ones otherwise, then ReLU
/// when `relu`.
pub fn batch_norm(x: &Tensor, bn: &BatchNorm, train: bool, relu: bool) -> Result<Tensor> {
    if kernels::serve(x.device()) && bn.weight_and_bias().is_some() {
        return kernels::batch_norm::batch_norm(x, bn, train, relu);
    }
    let y = bn.forward_t(x, train)?;
    if relu {
        y.relu()
    } else {
        Ok(y)
    }
}

/// `y` (N, O, H, W) plus a per-channel `bias` (O), if any.
fn add_bias(y: Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
    match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1))?),
        None => Ok(y),
    }
}

/// Max pooling over `kernel x kernel` windows at `stride`, with `padding`
/// cells of `-inf` on each side and, with `ceil`, as many more at the bottom
/// and right as a last window needs where the windows would not cover the
/// input (Caffe's ceil mode).
pub fn max_pool2d(x: &Tensor, kernel: usize, stride: usize, padding: usize, ceil: bool) -> Result<Tensor> {
    if kernels::serve(x.device()) {
        let geometry = PoolGeometry {
            kernel,
            stride,
            padding,
            ceil,
        };
        return kernels::max_pool::max_pool2d(x, geometry);
    }
    reference_max_pool2d(x, kernel, stride, padding, ceil)
}

/// [`max_pool2d`] from candle's differentiable ops: for kernel == stride the
/// maximum over each window's axes (candle's own pool scales its gradient by
/// 1 / kernel^2), for stride 1 (SSD's 3x3 pool5) the maximum over the
/// `kernel^2` shifted views of the padded input.
fn reference_max_pool2d(
    x: &Tensor,
    kernel: usize,
    stride: usize,
    padding: usize,
    ceil: bool,
) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let extra = |n: usize| match (n + 2 * padding - kernel) % stride {
        r if ceil && r != 0 => stride - r,
        _ => 0,
    };
    let x = pad_neg_inf(x, padding, padding + extra(h), padding, padding + extra(w))?;
    if kernel == stride {
        let (n, c, ph, pw) = x.dims4()?;
        let (oh, ow) = (ph / kernel, pw / kernel);
        let windows = x.narrow(2, 0, oh * kernel)?.narrow(3, 0, ow * kernel)?;
        return windows.reshape((n, c, oh, kernel, ow, kernel))?.max(5)?.max(3);
    }
    if stride != 1 {
        candle_core::bail!("max_pool2d: kernel {kernel} with stride {stride} is not supported");
    }
    let (_, _, ph, pw) = x.dims4()?;
    let (oh, ow) = (ph - kernel + 1, pw - kernel + 1);
    let mut y = x.narrow(2, 0, oh)?.narrow(3, 0, ow)?;
    for dy in 0..kernel {
        for dx in 0..kernel {
            if dy + dx > 0 {
                y = y.maximum(&x.narrow(2, dy, oh)?.narrow(3, dx, ow)?)?;
            }
        }
    }
    Ok(y)
}

/// Pads the last two dimensions with `-inf` (the identity of max).
fn pad_neg_inf(x: &Tensor, top: usize, bottom: usize, left: usize, right: usize) -> Result<Tensor> {
    let pad = |x: Tensor, dim: usize, before: usize, after: usize| -> Result<Tensor> {
        if before + after == 0 {
            return Ok(x);
        }
        let mut shape = x.dims().to_vec();
        let side = |n: usize, shape: &mut Vec<usize>| -> Result<Tensor> {
            shape[dim] = n;
            Tensor::full(f32::NEG_INFINITY, shape.as_slice(), x.device())?.to_dtype(x.dtype())
        };
        let mut parts = Vec::with_capacity(3);
        if before > 0 {
            parts.push(side(before, &mut shape)?);
        }
        parts.push(x.clone());
        if after > 0 {
            parts.push(side(after, &mut shape)?);
        }
        Tensor::cat(&parts, dim)
    };
    pad(pad(x.clone(), 2, top, bottom)?, 3, left, right)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testing::{assert_close, uniform};
    use crate::train::{Adam, AdamParams};
    use candle_core::{DType, Device, Var};
    use candle_nn::{VarBuilder, VarMap};

    #[test]
    fn fused_inference_convolution_gives_the_separate_ops_values_to_the_bit() -> Result<()> {
        let g = |kernel, stride, padding| ConvGeometry {
            kernel,
            stride,
            padding,
            dilation: 1,
        };
        // im2col in bands (stride 1 and 2), taps (fewer outputs), pointwise.
        let cases = [
            ([1, 40, 30, 64], 48, g(3, 1, 1)),
            ([2, 6, 9, 7], 5, g(3, 2, 1)),
            ([2, 8, 7, 9], 4, g(3, 1, 1)),
            ([3, 6, 5, 5], 7, g(1, 1, 0)),
        ];
        for (i, (dims, out, g)) in cases.into_iter().enumerate() {
            let seed = 10 * i as u64;
            let x = uniform(&dims, seed)?;
            let w = uniform(&[out, dims[1], g.kernel, g.kernel], seed + 1)?;
            let bias = uniform(&[out], seed + 2)?;
            let bn = BatchNorm::new(
                out,
                uniform(&[out], seed + 3)?,
                (uniform(&[out], seed + 4)? + 1.5)?,
                uniform(&[out], seed + 5)?,
                uniform(&[out], seed + 6)?,
                1e-5,
            )?;
            let separate = conv2d(&x, &w, None, g)?;
            let runs = [
                (Some(&bias), None, true, conv2d(&x, &w, Some(&bias), g)?.relu()?),
                (Some(&bias), None, false, conv2d(&x, &w, Some(&bias), g)?),
                (None, Some(&bn), true, batch_norm(&separate, &bn, false, true)?),
                (None, Some(&bn), false, batch_norm(&separate, &bn, false, false)?),
            ];
            for (bias, bn, relu, want) in runs {
                let got = conv2d_inference(&x, &w, bias, bn, relu, g)?;
                let what = format!("case {i}, bias {}, relu {relu}", bias.is_some());
                assert_close(&got, &want, 0.0, &what)?;
            }
        }
        Ok(())
    }

    #[test]
    fn stride_one_pool_matches_a_direct_loop_and_has_a_gradient() -> Result<()> {
        let dev = Device::Cpu;
        let data: Vec<f32> = (0..2 * 5 * 6).map(|i| ((i * 37) % 23) as f32 - 11.0).collect();
        let x = Var::from_vec(data.clone(), (1, 2, 5, 6), &dev)?;
        let y = max_pool2d(x.as_tensor(), 3, 1, 1, false)?;
        assert_eq!(y.dims(), [1, 2, 5, 6]);
        let got: Vec<f32> = y.flatten_all()?.to_vec1()?;
        let at = |c: usize, i: isize, j: isize| -> f32 {
            if (0..5).contains(&i) && (0..6).contains(&j) {
                data[c * 30 + i as usize * 6 + j as usize]
            } else {
                f32::NEG_INFINITY
            }
        };
        for c in 0..2 {
            for i in 0..5isize {
                for j in 0..6isize {
                    let want = (-1..=1)
                        .flat_map(|dy| (-1..=1).map(move |dx| (dy, dx)))
                        .map(|(dy, dx)| at(c, i + dy, j + dx))
                        .fold(f32::NEG_INFINITY, f32::max);
                    assert_eq!(got[c * 30 + i as usize * 6 + j as usize], want);
                }
            }
        }
        let grads = y.sum_all()?.backward()?;
        let g: Vec<f32> = grads.get(&x).expect("gradient").flatten_all()?.to_vec1()?;
        // Each output's gradient goes to its window's maximum: the total is the output count.
        assert!((g.iter().sum::<f32>() - 60.0).abs() < 1e-4);
        Ok(())
    }

    #[test]
    fn ceil_mode_keeps_the_last_partial_window() -> Result<()> {
        let x = Tensor::arange(0f32, 25.0, &Device::Cpu)?.reshape((1, 1, 5, 5))?;
        let y = max_pool2d(&x, 2, 2, 0, true)?;
        assert_eq!(y.dims(), [1, 1, 3, 3]);
        assert_eq!(
            y.flatten_all()?.to_vec1::<f32>()?,
            [6.0, 8.0, 9.0, 16.0, 18.0, 19.0, 21.0, 23.0, 24.0]
        );
        assert_eq!(max_pool2d(&x, 2, 2, 0, false)?.dims(), [1, 1, 2, 2]);
        Ok(())
    }

    #[test]
    fn pool_kernel_matches_the_reference_ops_with_gradients() -> Result<()> {
        let dev = Device::Cpu;
        // Distinct values, so that both pick the same maximum in each window.
        let data: Vec<f32> = (0..2 * 3 * 9 * 11).map(|i| ((i * 89) % 197) as f32).collect();
        let x = Var::from_vec(data, (2, 3, 9, 11), &dev)?;
        for (kernel, stride, padding, ceil) in [(3, 1, 1, false), (2, 2, 0, true), (3, 3, 0, true)] {
            let run = || -> Result<(Vec<f32>, Vec<f32>)> {
                let y = max_pool2d(x.as_tensor(), kernel, stride, padding, ceil)?;
                let r = Tensor::arange(0f32, y.elem_count() as f32, &dev)?.reshape(y.shape())?;
                let grads = (&y * r)?.sum_all()?.backward()?;
                let g = grads.get(&x).expect("gradient").flatten_all()?.to_vec1()?;
                Ok((y.flatten_all()?.to_vec1()?, g))
            };
            let ours = run()?;
            let reference = kernels::with_reference_ops(run)?;
            assert_eq!(ours, reference, "kernel {kernel} stride {stride} ceil {ceil}");
        }
        Ok(())
    }

    /// The losses of eight Adam steps of a small network that uses every
    /// kernel (dense convolutions strided and pointwise, BatchNorm in
    /// training mode, a depthwise convolution, SSD's stride-1 pool),
    /// fitting a fixed target from fixed initial weights.
    fn loss_curve() -> Result<Vec<f32>> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let g = |kernel, stride, padding| ConvGeometry {
            kernel,
            stride,
            padding,
            dilation: 1,
        };
        let (x, target) = (uniform(&[4, 3, 13, 11], 1)?, uniform(&[4, 4, 7, 6], 2)?);
        let mut seed = 10;
        let mut weight = |name: &str, dims: &[usize]| -> Result<Tensor> {
            seed += 1;
            let w = vb.get(dims, name)?;
            varmap
                .data()
                .lock()
                .expect("VarMap lock")
                .get(name)
                .expect("just made")
                .set(&(uniform(dims, seed)? * 0.5)?)?;
            Ok(w)
        };
        let (w1, w2, w3) = (
            weight("w1", &[8, 3, 3, 3])?,
            weight("w2", &[8, 1, 3, 3])?,
            weight("w3", &[4, 8, 1, 1])?,
        );
        let bias = weight("b3", &[4])?;
        let bn = candle_nn::batch_norm(8, 1e-5, vb.pp("bn"))?;
        let mut adam = Adam::new(
            &varmap,
            AdamParams {
                lr: 1e-2,
                ..Default::default()
            },
        )?;
        (0..8)
            .map(|_| {
                let y = conv2d(&x, &w1, None, g(3, 2, 1))?;
                let y = batch_norm(&y, &bn, true, true)?;
                let y = depthwise_conv2d(&y, &w2, None, g(3, 1, 1))?;
                let y = max_pool2d(&y, 3, 1, 1, false)?;
                let y = conv2d(&y, &w3, Some(&bias), g(1, 1, 0))?;
                let loss = (y - &target)?.sqr()?.mean_all()?;
                adam.backward_step(&loss)?;
                loss.to_scalar::<f32>()
            })
            .collect()
    }

    #[test]
    fn training_follows_the_reference_ops_loss_curve() -> Result<()> {
        let ours = loss_curve()?;
        let reference = kernels::with_reference_ops(loss_curve)?;
        assert!(ours.last() < ours.first(), "the network learns: {ours:?}");
        for (a, b) in ours.iter().zip(&reference) {
            assert!((a - b).abs() <= 1e-4 * b.abs(), "{ours:?} vs {reference:?}");
        }
        Ok(())
    }
}

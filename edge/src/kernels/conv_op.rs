//! The candle side that every convolution kernel shares: one differentiable
//! op whose backward runs the same kernel's two gradients as ops of their
//! own, generic over a [`ConvKernel`] that does the arithmetic on
//! contiguous slices.

use super::ConvGeometry;
use super::{channel_affine::ChannelAffine, check_output_grad, dims4, f32_slice, KernelError};
use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use std::marker::PhantomData;

/// A convolution's arithmetic for given operand sizes. Every output buffer
/// it is handed is zeroed and has the right length.
pub(super) trait ConvKernel: Sized + 'static {
    /// The op's name, in errors.
    const OP: &'static str;

    /// The convolution of an input of dimensions `x` by weights `w`, or why
    /// they do not fit together.
    fn new(x: [usize; 4], w: [usize; 4], geometry: ConvGeometry) -> std::result::Result<Self, KernelError>;

    /// The output's dimensions, (N, O, H', W').
    fn output_dims(&self) -> [usize; 4];

    /// `y = conv(x, w)`, then `epilogue` on every output channel when given
    /// (applied by the kernel as it writes each part of `y`).
    fn forward(&self, x: &[f32], w: &[f32], y: &mut [f32], epilogue: Option<&ChannelAffine>);

    /// `dx` = the input gradient of the output gradient `dy`.
    fn input_grad(&self, dy: &[f32], w: &[f32], dx: &mut [f32]);

    /// `dw` = the weight gradient of the output gradient `dy` for input `x`.
    fn weight_grad(&self, x: &[f32], dy: &[f32], dw: &mut [f32]);
}

/// Applies `K`'s convolution of `x` by `w` as a differentiable op
/// (contiguous copies are made if needed).
pub(super) fn apply<K: ConvKernel>(x: &Tensor, w: &Tensor, geometry: ConvGeometry) -> Result<Tensor> {
    x.contiguous()?
        .apply_op2(&w.contiguous()?, ConvOp::<K>::new(geometry, Pass::Forward))
}

/// `K`'s convolution of `x` by `w` followed by `epilogue`, off candle's
/// graph (inference: no gradient flows through it).
pub(super) fn apply_inference<K: ConvKernel>(
    x: &Tensor,
    w: &Tensor,
    geometry: ConvGeometry,
    epilogue: &ChannelAffine,
) -> Result<Tensor> {
    let op = ConvOp::<K> {
        epilogue: Some(epilogue),
        ..ConvOp::new(geometry, Pass::Forward)
    };
    x.contiguous()?.apply_op2_no_bwd(&w.contiguous()?, &op)
}

/// Which of the kernel's computations an op runs.
#[derive(Clone, Copy, Debug)]
enum Pass {
    /// `(x, w) -> y`, differentiable.
    Forward,
    /// `(dy, w) -> dx` for an input of these dimensions.
    InputGrad([usize; 4]),
    /// `(x, dy) -> dw` for weights of these dimensions.
    WeightGrad([usize; 4]),
}

struct ConvOp<'a, K> {
    geometry: ConvGeometry,
    pass: Pass,
    /// For [`Pass::Forward`] off the graph only.
    epilogue: Option<&'a ChannelAffine>,
    kernel: PhantomData<fn() -> K>,
}

impl<K> ConvOp<'_, K> {
    fn new(geometry: ConvGeometry, pass: Pass) -> Self {
        Self {
            geometry,
            pass,
            epilogue: None,
            kernel: PhantomData,
        }
    }
}

impl<K: ConvKernel> CustomOp2 for ConvOp<'_, K> {
    fn name(&self) -> &'static str {
        K::OP
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let op = K::OP;
        let (dims, out) = match self.pass {
            Pass::Forward => {
                let kernel = K::new(dims4(op, "input", l1)?, dims4(op, "weight", l2)?, self.geometry)?;
                let (x, w) = (f32_slice(op, "input", s1, l1)?, f32_slice(op, "weight", s2, l2)?);
                let dims = kernel.output_dims();
                if let Some(epilogue) = self.epilogue.filter(|e| e.channels() != dims[1]) {
                    return Err(KernelError::Shape {
                        op,
                        operand: "epilogue",
                        got: vec![epilogue.channels()],
                        expected: format!("({})", dims[1]),
                    }
                    .into());
                }
                let mut y = vec![0.0; dims.iter().product()];
                kernel.forward(x, w, &mut y, self.epilogue);
                (dims, y)
            }
            Pass::InputGrad(dims) => {
                let kernel = K::new(dims, dims4(op, "weight", l2)?, self.geometry)?;
                check_output_grad(op, l1, &kernel.output_dims())?;
                let (dy, w) = (
                    f32_slice(op, "output gradient", s1, l1)?,
                    f32_slice(op, "weight", s2, l2)?,
                );
                let mut dx = vec![0.0; dims.iter().product()];
                kernel.input_grad(dy, w, &mut dx);
                (dims, dx)
            }
            Pass::WeightGrad(dims) => {
                let kernel = K::new(dims4(op, "input", l1)?, dims, self.geometry)?;
                check_output_grad(op, l2, &kernel.output_dims())?;
                let (x, dy) = (
                    f32_slice(op, "input", s1, l1)?,
                    f32_slice(op, "output gradient", s2, l2)?,
                );
                let mut dw = vec![0.0; dims.iter().product()];
                kernel.weight_grad(x, dy, &mut dw);
                (dims, dw)
            }
        };
        Ok((CpuStorage::F32(out), Shape::from_dims(&dims)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        // The network's input image needs no gradient: skip the first layer's col2im.
        gradients::<K>(x, w, dy, self.geometry, x.track_op(), w.track_op())
    }
}

/// The gradients of `K`'s convolution of `x` by `w` for the output gradient
/// `dy`: the input's when `input`, the weights' when `weights`. Neither is
/// recorded for a backward pass of its own.
pub(super) fn gradients<K: ConvKernel>(
    x: &Tensor,
    w: &Tensor,
    dy: &Tensor,
    geometry: ConvGeometry,
    input: bool,
    weights: bool,
) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let dy = dy.contiguous()?;
    let grad = |a: &Tensor, b: &Tensor, pass| a.apply_op2_no_bwd(b, &ConvOp::<K>::new(geometry, pass));
    let dx = input
        .then(|| grad(&dy, w, Pass::InputGrad(x.dims4()?.into())))
        .transpose()?;
    let dw = weights
        .then(|| grad(x, &dy, Pass::WeightGrad(w.dims4()?.into())))
        .transpose()?;
    Ok((dx, dw))
}

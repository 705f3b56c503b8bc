//! Fast CPU kernels for the operations training spends its time in, as
//! candle custom ops with forward and backward passes (issue 5).
//!
//! Candle's own CPU ops are slow where the detector needs speed: the input
//! gradient of a convolution is a naive transposed-convolution loop, grouped
//! convolutions run one group at a time, max-pool has no backward pass unless
//! kernel == stride, and an optimizer step is a dozen allocating tensor ops.
//! These kernels work on contiguous NCHW `f32` tensors, spread the work over
//! rayon's thread pool and do their arithmetic in the `gemm` crate's SIMD
//! matrix products. [`crate::detect::ops`] and [`crate::train::Adam`] route
//! CPU tensors here and keep candle's ops on other devices.
//!
//! - [`conv2d`]: dense convolution (im2col + matrix product per band of
//!   output rows) and its input and weight gradients;
//! - [`depthwise`]: one filter per channel (groups == channels);
//! - [`max_pool`]: max-pool with any window, stride, padding and ceil mode;
//! - [`batch_norm`]: BatchNorm (batch or running statistics) fused with
//!   ReLU;
//! - [`adam`]: Adam's moment and parameter updates in place;
//! - [`channel_affine`]: a per-channel scale, shift and ReLU, which a
//!   convolution at inference applies as it writes its output
//!   ([`conv2d::conv2d_inference`]: the bias, or a BatchNorm on its running
//!   statistics, folded in).
//!
//! The convolution and BatchNorm gradients can also be had directly
//! ([`conv2d::conv2d_gradients`], [`batch_norm::batch_norm_untracked`]), for
//! the SSD's hand-written backward pass through its heads and backbone
//! ([`crate::detect::Ssd::loss_and_gradients`]).

pub mod adam;
pub mod batch_norm;
pub mod channel_affine;
pub mod conv2d;
mod conv_op;
pub mod depthwise;
mod matmul;
pub mod max_pool;

use candle_core::{CpuStorage, Device, Layout};
use std::cell::Cell;

/// Convolution geometry (square kernels, the same on both axes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Kernel side.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub padding: usize,
    /// Dilation.
    pub dilation: usize,
}

impl ConvGeometry {
    /// Output side for an input side `n`.
    pub fn output_size(&self, n: usize) -> usize {
        (n + 2 * self.padding - self.dilation * (self.kernel - 1) - 1) / self.stride + 1
    }
}

thread_local! {
    /// Set inside [`with_reference_ops`].
    static REFERENCE_OPS: Cell<bool> = const { Cell::new(false) };
}

/// Whether tensors on `device` go through these kernels: on the CPU, except
/// inside [`with_reference_ops`].
pub fn serve(device: &Device) -> bool {
    device.is_cpu() && !REFERENCE_OPS.get()
}

/// Runs `f` on a thread of rayon's pool (inline when already on one), and
/// returns its result. The kernels' parallel loops then start from a pool
/// worker; from any other thread each loop is handed to the pool and waited
/// for, a sleep and a wake-up per op, which cost a 300 x 300 inference of the
/// light SSD 2.2 ms of 11 on this project's 2-core machine. Inside
/// [`with_reference_ops`], `f` uses candle's ops on the worker too.
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let reference = REFERENCE_OPS.get();
    rayon::scope(|_| with_reference_setting(reference, f))
}

/// Runs `f` with candle's own ops on every device, on this thread: for the
/// tests and benchmarks that compare the kernels with them. Forward passes
/// record which op they used, so backward passes follow without the switch.
pub fn with_reference_ops<T>(f: impl FnOnce() -> T) -> T {
    with_reference_setting(true, f)
}

/// Runs `f` with [`REFERENCE_OPS`] set to `reference` on this thread, and
/// restores the previous setting afterwards, even if `f` panics.
fn with_reference_setting<T>(reference: bool, f: impl FnOnce() -> T) -> T {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            REFERENCE_OPS.set(self.0);
        }
    }
    let _restore = Restore(REFERENCE_OPS.replace(reference));
    f()
}

/// A tensor a kernel cannot work on.
#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    /// The kernels read and write plain contiguous `f32` buffers.
    #[error("{op}: {operand} must be a contiguous f32 tensor")]
    NotContiguousF32 {
        /// The kernel.
        op: &'static str,
        /// Which operand.
        operand: &'static str,
    },
    /// An operand's shape does not fit the others'.
    #[error("{op}: {operand} has shape {got:?}, expected {expected}")]
    Shape {
        /// The kernel.
        op: &'static str,
        /// Which operand.
        operand: &'static str,
        /// Its shape.
        got: Vec<usize>,
        /// What was expected, in words.
        expected: String,
    },
}

impl From<KernelError> for candle_core::Error {
    fn from(e: KernelError) -> Self {
        candle_core::Error::wrap(e)
    }
}

/// The elements of a contiguous `f32` operand.
fn f32_slice<'a>(
    op: &'static str,
    operand: &'static str,
    storage: &'a CpuStorage,
    layout: &Layout,
) -> Result<&'a [f32], KernelError> {
    match (storage, layout.contiguous_offsets()) {
        (CpuStorage::F32(data), Some((start, end))) => Ok(&data[start..end]),
        _ => Err(KernelError::NotContiguousF32 { op, operand }),
    }
}

/// The elements of a contiguous `f32` operand, to update in place.
fn f32_slice_mut<'a>(
    op: &'static str,
    operand: &'static str,
    storage: &'a mut CpuStorage,
    layout: &Layout,
) -> Result<&'a mut [f32], KernelError> {
    match (storage, layout.contiguous_offsets()) {
        (CpuStorage::F32(data), Some((start, end))) => Ok(&mut data[start..end]),
        _ => Err(KernelError::NotContiguousF32 { op, operand }),
    }
}

/// The dimensions of a 4-d operand.
fn dims4(op: &'static str, operand: &'static str, layout: &Layout) -> Result<[usize; 4], KernelError> {
    layout.dims().try_into().map_err(|_| KernelError::Shape {
        op,
        operand,
        got: layout.dims().to_vec(),
        expected: "4 dimensions".into(),
    })
}

/// Checks that the output gradient at `layout` has the forward output's
/// dimensions `expected`.
fn check_output_grad(op: &'static str, layout: &Layout, expected: &[usize]) -> Result<(), KernelError> {
    if layout.dims() == expected {
        return Ok(());
    }
    Err(KernelError::Shape {
        op,
        operand: "output gradient",
        got: layout.dims().to_vec(),
        expected: format!("{expected:?}"),
    })
}

/// Threads of rayon's pool, which the kernels share out work to.
fn threads() -> usize {
    rayon::current_num_threads()
}

/// Helpers for the kernels' tests: seeded inputs, comparisons and a
/// finite-difference gradient check.
#[cfg(test)]
pub(crate) mod testing {
    use candle_core::{Device, Result, Tensor, Var};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Uniform values in [-1, 1) from `seed`, on the CPU.
    pub fn uniform(dims: &[usize], seed: u64) -> Result<Tensor> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let data: Vec<f32> = (0..dims.iter().product())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        Tensor::from_vec(data, dims, &Device::Cpu)
    }

    /// Asserts that `a` and `b` have one shape and differ by at most
    /// `tol * (1 + |b|)` anywhere.
    pub fn assert_close(a: &Tensor, b: &Tensor, tol: f32, what: &str) -> Result<()> {
        assert_eq!(a.dims(), b.dims(), "{what}: shapes");
        let (a, b): (Vec<f32>, Vec<f32>) = (a.flatten_all()?.to_vec1()?, b.flatten_all()?.to_vec1()?);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{what}[{i}]: {x} vs {y}");
        }
        Ok(())
    }

    /// The gradients of `sum(f(inputs) * r)` for fixed random `r`, one per
    /// input, from candle's backward pass through `f`.
    pub fn gradients(
        inputs: &[Tensor],
        f: &dyn Fn(&[Tensor]) -> Result<Tensor>,
    ) -> Result<(Tensor, Vec<Tensor>)> {
        let vars = inputs.iter().map(Var::from_tensor).collect::<Result<Vec<_>>>()?;
        let tensors: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let y = f(&tensors)?;
        let r = uniform(y.dims(), 99)?;
        let grads = (&y * &r)?.sum_all()?.backward()?;
        let g = vars
            .iter()
            .map(|v| Ok(grads.get(v).expect("every input has a gradient").clone()))
            .collect::<Result<_>>()?;
        Ok((y, g))
    }

    /// Asserts that `ours` and `reference` give the same output and the same
    /// gradient for every input, within `tol` ([`assert_close`]).
    pub fn assert_same_op(
        inputs: &[Tensor],
        ours: &dyn Fn(&[Tensor]) -> Result<Tensor>,
        reference: &dyn Fn(&[Tensor]) -> Result<Tensor>,
        tol: f32,
        what: &str,
    ) -> Result<()> {
        let (y, grads) = gradients(inputs, ours)?;
        let (y_ref, grads_ref) = gradients(inputs, reference)?;
        assert_close(&y, &y_ref, tol, &format!("{what}: output"))?;
        for (k, (g, g_ref)) in grads.iter().zip(&grads_ref).enumerate() {
            assert_close(g, g_ref, tol, &format!("{what}: gradient of input {k}"))?;
        }
        Ok(())
    }

    /// Checks [`gradients`] against central differences at a dozen
    /// elements of each input. `f` must be smooth within `eps` of the
    /// inputs (for max-pool: window values further apart than `2 eps`).
    pub fn check_against_finite_differences(
        inputs: &[Tensor],
        eps: f32,
        f: &dyn Fn(&[Tensor]) -> Result<Tensor>,
    ) -> Result<()> {
        let (y, grads) = gradients(inputs, f)?;
        let r = uniform(y.dims(), 99)?;
        let loss = |ts: &[Tensor]| -> Result<f32> { (f(ts)? * &r)?.sum_all()?.to_scalar::<f32>() };
        for (i, (input, grad)) in inputs.iter().zip(&grads).enumerate() {
            let base: Vec<f32> = input.flatten_all()?.to_vec1()?;
            let grad: Vec<f32> = grad.flatten_all()?.to_vec1()?;
            for j in (0..base.len()).step_by(base.len().div_ceil(12)) {
                let at = |d: f32| -> Result<f32> {
                    let mut v = base.clone();
                    v[j] += d;
                    let mut ts = inputs.to_vec();
                    ts[i] = Tensor::from_vec(v, input.dims(), &Device::Cpu)?;
                    loss(&ts)
                };
                let numeric = (at(eps)? - at(-eps)?) / (2.0 * eps);
                let tol = 2e-2 * (1.0 + grad[j].abs());
                assert!(
                    (numeric - grad[j]).abs() <= tol,
                    "input {i}[{j}]: {} vs {numeric}",
                    grad[j]
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::ConvGeometry;

    #[test]
    fn work_moved_onto_the_pool_keeps_the_choice_of_ops() {
        let reference_on_pool = || super::on_pool(|| super::REFERENCE_OPS.get());
        assert!(!reference_on_pool());
        assert!(super::with_reference_ops(reference_on_pool));
        assert!(!super::REFERENCE_OPS.get(), "restored afterwards");
    }

    #[test]
    fn conv_geometry_output_sizes() {
        let g = |kernel, stride, padding, dilation| ConvGeometry {
            kernel,
            stride,
            padding,
            dilation,
        };
        assert_eq!(g(3, 2, 1, 1).output_size(75), 38);
        assert_eq!(g(3, 1, 6, 6).output_size(19), 19);
        assert_eq!(g(3, 1, 0, 1).output_size(3), 1);
    }
}

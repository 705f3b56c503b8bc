//! Max pooling over `kernel x kernel` windows at any stride, with `-inf`
//! padding and ceil mode, and its backward pass (candle's pool has one only
//! when kernel == stride). The gradient of each output goes to the first
//! maximum of its window in row-major order; one task per (image, channel)
//! plane.

use super::{check_output_grad, dims4, f32_slice, KernelError};
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;
use std::ops::Range;

const OP: &str = "max_pool2d";

/// A pool's windows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolGeometry {
    /// Window side.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// `-inf` cells on each side.
    pub padding: usize,
    /// Caffe's ceil mode: one more output where the windows at `stride`
    /// would not reach the last row or column.
    pub ceil: bool,
}

impl PoolGeometry {
    /// Output side for an input side `n` (`None` if no window fits).
    pub fn output_size(&self, n: usize) -> Option<usize> {
        let span = (n + 2 * self.padding).checked_sub(self.kernel)?;
        Some(span / self.stride + 1 + usize::from(self.ceil && span % self.stride != 0))
    }
}

/// Max pooling of `x (N, C, H, W)` as a differentiable candle op.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaxPool2d(pub PoolGeometry);

/// Applies [`MaxPool2d`] (a contiguous copy of `x` is made if needed).
pub fn max_pool2d(x: &Tensor, geometry: PoolGeometry) -> Result<Tensor> {
    x.contiguous()?.apply_op1(MaxPool2d(geometry))
}

impl CustomOp1 for MaxPool2d {
    fn name(&self) -> &'static str {
        OP
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let shape = PoolShape::new(dims4(OP, "input", layout)?, self.0)?;
        let x = f32_slice(OP, "input", storage, layout)?;
        let mut y = vec![0.0; shape.output_dims().iter().product()];
        y.par_chunks_mut(shape.out_plane())
            .zip(x.par_chunks(shape.in_plane()))
            .for_each_init(Vec::new, |column_max, (y, x)| shape.pool_plane(x, y, column_max));
        Ok((CpuStorage::F32(y), Shape::from_dims(&shape.output_dims())))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(&dy.contiguous()?, &MaxPoolGrad(self.0))?))
    }
}

/// `(x, dy) -> dx`.
struct MaxPoolGrad(PoolGeometry);

impl CustomOp2 for MaxPoolGrad {
    fn name(&self) -> &'static str {
        "max_pool2d-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let shape = PoolShape::new(dims4(OP, "input", l1)?, self.0)?;
        check_output_grad(OP, l2, &shape.output_dims())?;
        let (x, dy) = (
            f32_slice(OP, "input", s1, l1)?,
            f32_slice(OP, "output gradient", s2, l2)?,
        );
        let mut dx = vec![0.0; x.len()];
        dx.par_chunks_mut(shape.in_plane())
            .zip(x.par_chunks(shape.in_plane()))
            .zip(dy.par_chunks(shape.out_plane()))
            .for_each(|((dx, x), dy)| {
                for (out, g) in dy.iter().enumerate() {
                    if let Some(i) = shape.argmax(x, out) {
                        dx[i] += g;
                    }
                }
            });
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// The sizes of one pool.
#[derive(Clone, Copy, Debug)]
struct PoolShape {
    dims: [usize; 4],
    out_height: usize,
    out_width: usize,
    geometry: PoolGeometry,
}

impl PoolShape {
    fn new(dims: [usize; 4], geometry: PoolGeometry) -> std::result::Result<Self, KernelError> {
        let sides = (geometry.output_size(dims[2]), geometry.output_size(dims[3]));
        match sides {
            (Some(out_height), Some(out_width)) if geometry.stride > 0 => Ok(Self {
                dims,
                out_height,
                out_width,
                geometry,
            }),
            _ => Err(KernelError::Shape {
                op: OP,
                operand: "input",
                got: dims.to_vec(),
                expected: format!(
                    "sides of at least {} with padding {}",
                    geometry.kernel, geometry.padding
                ),
            }),
        }
    }

    fn output_dims(&self) -> [usize; 4] {
        [self.dims[0], self.dims[1], self.out_height, self.out_width]
    }

    fn in_plane(&self) -> usize {
        self.dims[2] * self.dims[3]
    }

    fn out_plane(&self) -> usize {
        self.out_height * self.out_width
    }

    /// The input rows (or columns) of window `out` along a side of `side`
    /// cells, clipped to the input (empty if it lies wholly in the padding).
    fn window(&self, out: usize, side: usize) -> Range<usize> {
        let PoolGeometry {
            kernel,
            stride,
            padding,
            ..
        } = self.geometry;
        let start = out * stride;
        start.saturating_sub(padding)..(start + kernel).saturating_sub(padding).min(side)
    }

    /// The maxima of one input plane `x` into output plane `y`: for each
    /// output row, the elementwise maximum of its window's input rows into
    /// `column_max` (a pass that vectorises), then each window's maximum
    /// along that row: the value of [`PoolShape::argmax`]'s element for
    /// inputs without NaN, `-inf` for windows wholly in the padding.
    fn pool_plane(&self, x: &[f32], y: &mut [f32], column_max: &mut Vec<f32>) {
        let (h, w) = (self.dims[2], self.dims[3]);
        column_max.resize(w, 0.0);
        for (out_row, y) in y.chunks_exact_mut(self.out_width).enumerate() {
            column_max.fill(f32::NEG_INFINITY);
            let rows = self.window(out_row, h);
            for row in x[rows.start * w..rows.end * w].chunks_exact(w) {
                column_max.iter_mut().zip(row).for_each(|(m, v)| *m = m.max(*v));
            }
            for (out_col, y) in y.iter_mut().enumerate() {
                *y = column_max[self.window(out_col, w)]
                    .iter()
                    .fold(f32::NEG_INFINITY, |m, v| m.max(*v));
            }
        }
    }

    /// Index in the input plane `x` of the first maximum of output `out`'s
    /// window (`None` if the window lies wholly in the padding).
    fn argmax(&self, x: &[f32], out: usize) -> Option<usize> {
        let (h, w) = (self.dims[2], self.dims[3]);
        let (rows, cols) = (
            self.window(out / self.out_width, h),
            self.window(out % self.out_width, w),
        );
        let mut best: Option<usize> = None;
        for r in rows {
            for c in cols.clone() {
                let i = r * w + c;
                if best.is_none_or(|b| x[i] > x[b]) {
                    best = Some(i);
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{assert_close, check_against_finite_differences, gradients, uniform};
    use super::*;
    use candle_core::Device;

    fn pool(kernel: usize, stride: usize, padding: usize, ceil: bool) -> PoolGeometry {
        PoolGeometry {
            kernel,
            stride,
            padding,
            ceil,
        }
    }

    /// Distinct values 0.1 apart in a scrambled order, so that a
    /// finite-difference step never changes a window's maximum.
    fn distinct(dims: &[usize]) -> Result<Tensor> {
        let n: usize = dims.iter().product();
        let data: Vec<f32> = (0..n)
            .map(|i| ((i * 7919) % n) as f32 * 0.1 - n as f32 * 0.05)
            .collect();
        Tensor::from_vec(data, dims, &Device::Cpu)
    }

    #[test]
    fn matches_candles_pool_and_its_gradient_up_to_candles_scale() -> Result<()> {
        for (i, dims) in [[1, 3, 8, 6], [4, 2, 10, 12]].into_iter().enumerate() {
            let x = [uniform(&dims, i as u64)?];
            let (y, g) = gradients(&x, &|t| max_pool2d(&t[0], pool(2, 2, 0, false)))?;
            let (y_ref, g_ref) = gradients(&x, &|t| t[0].max_pool2d(2))?;
            assert_close(&y, &y_ref, 0.0, "output")?;
            // Candle 0.11.1 divides the gradient by the window's area (its
            // backward scales by an average pool of the argmax mask); the
            // finite differences below confirm the unscaled gradient.
            assert_close(&g[0], &(&g_ref[0] * 4.0)?, 0.0, "input gradient")?;
        }
        Ok(())
    }

    #[test]
    fn gradients_match_finite_differences() -> Result<()> {
        let cases = [
            ([1, 2, 7, 9], pool(3, 1, 1, false)), // SSD's pool5
            ([4, 3, 9, 7], pool(2, 2, 0, true)),  // ceil mode on odd sides
            ([2, 2, 11, 10], pool(3, 2, 1, false)),
        ];
        for (dims, g) in cases {
            check_against_finite_differences(&[distinct(&dims)?], 1e-2, &|t| max_pool2d(&t[0], g))?;
        }
        Ok(())
    }

    #[test]
    fn ceil_mode_and_padding_sizes() {
        assert_eq!(pool(2, 2, 0, true).output_size(75), Some(38));
        assert_eq!(pool(2, 2, 0, false).output_size(75), Some(37));
        assert_eq!(pool(3, 1, 1, false).output_size(19), Some(19));
        assert_eq!(pool(3, 1, 0, false).output_size(2), None);
    }
}

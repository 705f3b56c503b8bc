//! Strided `f32` matrix products through the `gemm` crate (the SIMD kernels
//! candle's own matmul uses), behind bounds-checked views.

use gemm::Parallelism;

/// A read-only matrix inside a slice: element (i, j) is
/// `data[i * row_stride + j * col_stride]`.
#[derive(Clone, Copy, Debug)]
pub(super) struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major `rows x cols` matrix whose rows start `row_stride` apart.
    ///
    /// # Panics
    /// If the slice is too short for it.
    pub(super) fn strided(data: &'a [f32], rows: usize, cols: usize, row_stride: usize) -> Self {
        Self::with_strides(data, rows, cols, row_stride, 1)
    }

    /// A `rows x cols` matrix whose element (i, j) is
    /// `data[i * row_stride + j * col_stride]`.
    ///
    /// # Panics
    /// If the slice is too short for it.
    pub(super) fn with_strides(
        data: &'a [f32],
        rows: usize,
        cols: usize,
        row_stride: usize,
        col_stride: usize,
    ) -> Self {
        let m = Self {
            data,
            rows,
            cols,
            row_stride,
            col_stride,
        };
        assert!(m.span() <= data.len(), "matrix view past the end of its slice");
        m
    }

    /// A dense row-major `rows x cols` matrix.
    pub(super) fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }

    /// The transpose (a view of the same elements).
    pub(super) fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    /// Elements from the first to one past the last.
    fn span(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            0
        } else {
            (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride + 1
        }
    }
}

/// `dst = a b`, or `dst += a b` with `accumulate`, where `dst` is a row-major
/// `a.rows x b.cols` matrix whose rows start `dst_row_stride` apart.
///
/// # Panics
/// If the inner dimensions differ or `dst` is too short.
pub(super) fn matmul(
    dst: &mut [f32],
    dst_row_stride: usize,
    a: MatRef,
    b: MatRef,
    accumulate: bool,
    parallelism: Parallelism,
) {
    // Bounds-checks the destination (panics if `dst` is too short).
    MatRef::strided(dst, a.rows, b.cols, dst_row_stride);
    // SAFETY: `dst` holds every element written, and the exclusive borrow
    // keeps `a`, `b` and other threads from touching it.
    unsafe { matmul_unchecked(dst.as_mut_ptr(), dst_row_stride, a, b, accumulate, parallelism) }
}

/// [`matmul`] into a raw destination, for callers that write disjoint blocks
/// of one buffer from several threads.
///
/// # Safety
/// `dst` must be valid for writes of `a.rows` rows of `b.cols` elements
/// starting `dst_row_stride` apart, none of which `a`, `b` or another thread
/// reads or writes during the call.
pub(super) unsafe fn matmul_unchecked(
    dst: *mut f32,
    dst_row_stride: usize,
    a: MatRef,
    b: MatRef,
    accumulate: bool,
    parallelism: Parallelism,
) {
    assert_eq!(a.cols, b.rows, "matmul: inner dimensions differ");
    let s = |n: usize| n as isize;
    // SAFETY: the views are bounds-checked, the caller vouches for `dst`.
    unsafe {
        gemm::gemm(
            a.rows,
            b.cols,
            a.cols,
            dst,
            1,
            s(dst_row_stride),
            accumulate,
            a.data.as_ptr(),
            s(a.col_stride),
            s(a.row_stride),
            b.data.as_ptr(),
            s(b.col_stride),
            s(b.row_stride),
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        )
    }
}

/// Parallelism for one product among `tasks` running side by side: let
/// `gemm` spread a product over the pool only when there are fewer tasks
/// than threads to keep busy.
pub(super) fn parallelism_for(tasks: usize) -> Parallelism {
    let threads = super::threads();
    if tasks >= threads {
        Parallelism::None
    } else {
        Parallelism::Rayon(threads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_and_transposed_products() {
        // a = [[1, 2, 3], [4, 5, 6]] inside a wider buffer (row stride 4).
        let a = [1.0, 2.0, 3.0, -9.0, 4.0, 5.0, 6.0];
        let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]; // 3 x 2
        let mut dst = [7.0; 6]; // 2 x 2 at row stride 3
        matmul(
            &mut dst,
            3,
            MatRef::strided(&a, 2, 3, 4),
            MatRef::new(&b, 3, 2),
            false,
            Parallelism::None,
        );
        assert_eq!([dst[0], dst[1], dst[3], dst[4]], [4.0, 5.0, 10.0, 11.0]);
        assert_eq!(dst[2], 7.0, "cells outside the view are left alone");

        // a^T a accumulated onto the identity.
        let mut ata = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let a = MatRef::strided(&a, 2, 3, 4);
        matmul(&mut ata, 3, a.t(), a, true, Parallelism::None);
        assert_eq!(ata, [18.0, 22.0, 27.0, 22.0, 30.0, 36.0, 27.0, 36.0, 46.0]);
    }
}

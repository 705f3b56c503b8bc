//! Adam's update as in-place element-wise kernels, so that a step allocates
//! nothing: [`MomentUpdate`] for each moment, then [`ParamUpdate`] for the
//! variable. Candle's ops take about ten passes with as many allocations
//! per variable; these take three, spread over the thread pool.

use super::{f32_slice, f32_slice_mut, KernelError};
use candle_core::{CpuStorage, InplaceOp2, InplaceOp3, Layout, Result};
use rayon::prelude::*;

/// Elements per parallel task: large enough to amortise scheduling.
const CHUNK: usize = 1 << 14;

/// An exponential moving average of the gradient `g` (or, with `squared`,
/// of `g^2`), in place: `m = decay m + (1 - decay) g`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentUpdate {
    /// Weight of the old moment (Adam's beta1 or beta2); in `f64` so that
    /// `1 - decay` is rounded once, as candle's ops round it.
    pub decay: f64,
    /// Average the squared gradient (the second moment).
    pub squared: bool,
}

impl InplaceOp2 for MomentUpdate {
    fn name(&self) -> &'static str {
        "adam-moment"
    }

    fn cpu_fwd(&self, s1: &mut CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<()> {
        let m = f32_slice_mut(self.name(), "moment", s1, l1)?;
        let g = f32_slice(self.name(), "gradient", s2, l2)?;
        check_len(self.name(), "gradient", m.len(), l2)?;
        let (decay, gain) = (self.decay as f32, (1.0 - self.decay) as f32);
        m.par_chunks_mut(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .for_each(|(m, g)| {
                if self.squared {
                    m.iter_mut()
                        .zip(g)
                        .for_each(|(m, g)| *m = decay * *m + gain * (g * g));
                } else {
                    m.iter_mut().zip(g).for_each(|(m, g)| *m = decay * *m + gain * g);
                }
            });
        Ok(())
    }
}

/// Adam's variable update from its moments `m` and `v`, in place:
/// `p -= lr (m scale_m) / (sqrt(v scale_v) + eps)`, the scales being the
/// bias corrections `1 / (1 - beta^t)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamUpdate {
    /// Learning rate.
    pub lr: f32,
    /// First moment's bias correction.
    pub scale_m: f32,
    /// Second moment's bias correction.
    pub scale_v: f32,
    /// Added to the second moment's root.
    pub eps: f32,
}

impl InplaceOp3 for ParamUpdate {
    fn name(&self) -> &'static str {
        "adam-param"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<()> {
        let p = f32_slice_mut(self.name(), "variable", s1, l1)?;
        let m = f32_slice(self.name(), "first moment", s2, l2)?;
        let v = f32_slice(self.name(), "second moment", s3, l3)?;
        check_len(self.name(), "first moment", p.len(), l2)?;
        check_len(self.name(), "second moment", p.len(), l3)?;
        let Self {
            lr,
            scale_m,
            scale_v,
            eps,
        } = *self;
        p.par_chunks_mut(CHUNK)
            .zip(m.par_chunks(CHUNK).zip(v.par_chunks(CHUNK)))
            .for_each(|(p, (m, v))| {
                for ((p, m), v) in p.iter_mut().zip(m).zip(v) {
                    *p -= lr * ((m * scale_m) / ((v * scale_v).sqrt() + eps));
                }
            });
        Ok(())
    }
}

/// Checks that an operand has `len` elements.
fn check_len(
    op: &'static str,
    operand: &'static str,
    len: usize,
    layout: &Layout,
) -> std::result::Result<(), KernelError> {
    if layout.shape().elem_count() == len {
        return Ok(());
    }
    Err(KernelError::Shape {
        op,
        operand,
        got: layout.dims().to_vec(),
        expected: format!("{len} elements"),
    })
}

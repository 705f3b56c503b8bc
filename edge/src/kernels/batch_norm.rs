//! BatchNorm over the channels of NCHW maps, fused with an optional ReLU,
//! for candle_nn's [`BatchNorm`] layers: in training mode with the batch's
//! statistics (and the same running-statistics update as candle_nn: momentum
//! and unbiased variance), at inference with the running ones. Candle runs
//! either as a dozen element-wise tensor ops, each a pass over the map with
//! its own allocation and backward node; here the forward pass is two passes
//! (statistics, then normalise + affine + ReLU) and the backward pass two
//! (per-channel sums, then the input gradient).

use super::{channel_affine::ChannelAffine, dims4, f32_slice, KernelError};
use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor, Var};
use candle_nn::BatchNorm;
use rayon::prelude::*;

const OP: &str = "batch_norm";

/// `bn` applied to `x (N, C, H, W)`, with batch statistics (updating `bn`'s
/// running ones) when `train`, then ReLU when `relu`, as a differentiable
/// candle op. `bn` must be affine (candle_nn's default).
pub fn batch_norm(x: &Tensor, bn: &BatchNorm, train: bool, relu: bool) -> Result<Tensor> {
    let (gamma, beta) = affine(bn)?;
    let x = x.contiguous()?;
    let norm = Normalisation::new(&x, bn, train, relu)?;
    x.apply_op3(&gamma.contiguous()?, &beta.contiguous()?, norm)
}

/// [`batch_norm`] kept off candle's graph, for a backward pass written by
/// hand: the output, and what [`BatchNormGradients::of`] needs besides the
/// operands.
pub fn batch_norm_untracked(
    x: &Tensor,
    bn: &BatchNorm,
    train: bool,
    relu: bool,
) -> Result<(Tensor, BatchNormGradients)> {
    let (gamma, beta) = affine(bn)?;
    let x = x.contiguous()?;
    let norm = Normalisation::new(&x, bn, train, relu)?;
    let y = x.apply_op3_no_bwd(&gamma.detach().contiguous()?, &beta.detach().contiguous()?, &norm)?;
    Ok((y, BatchNormGradients(norm)))
}

/// `bn` on its running statistics, then ReLU when `relu`, as a per-channel
/// map: what [`batch_norm`] computes at inference, to the bit, for a
/// convolution to apply as it writes its output. `bn` must be affine.
pub fn folded(bn: &BatchNorm, relu: bool) -> Result<ChannelAffine> {
    let (gamma, beta) = affine(bn)?;
    let norm = Normalisation::running(bn, relu)?;
    Ok(norm.affine(&gamma.to_vec1::<f32>()?, &beta.to_vec1::<f32>()?))
}

/// The statistics one [`batch_norm_untracked`] call normalised with.
pub struct BatchNormGradients(Normalisation);

impl BatchNormGradients {
    /// The gradients of input `x`, `gamma` and `beta` for the gradient `dy`
    /// of the output `y`.
    pub fn of(&self, x: &Tensor, gamma: &Tensor, y: &Tensor, dy: &Tensor) -> Result<[Tensor; 3]> {
        let (dx, dgamma, dbeta) = self.0.gradients(x, gamma, y, dy, true)?;
        Ok([dx.expect("the input gradient was asked for"), dgamma, dbeta])
    }
}

/// `bn`'s scale and shift.
fn affine(bn: &BatchNorm) -> Result<(&Tensor, &Tensor)> {
    match bn.weight_and_bias() {
        Some(affine) => Ok(affine),
        None => candle_core::bail!("{OP}: only affine BatchNorm layers are fused"),
    }
}

/// candle_nn's update: `running = (1 - m) running + m batch`, with the
/// unbiased variance of the `count` values per channel.
fn update_running_stats(bn: &BatchNorm, mean: &[f32], var: &[f32], count: usize) -> Result<()> {
    let m = bn.momentum() as f32;
    let unbias = count as f32 / (count as f32 - 1.0);
    let blend = |running: &Tensor, batch: &[f32], scale: f32| -> Result<()> {
        let old = running.to_vec1::<f32>()?;
        let new: Vec<f32> = old
            .iter()
            .zip(batch)
            .map(|(r, b)| (1.0 - m) * r + m * scale * b)
            .collect();
        // The layer's running statistics are variables (from its VarBuilder):
        // `from_tensor` shares their storage, so `set` updates them in place.
        Var::from_tensor(running)?.set(&Tensor::from_vec(new, old.len(), running.device())?)
    };
    blend(bn.running_mean(), mean, 1.0)?;
    blend(bn.running_var(), var, unbias)
}

/// `x (N, C, H, W)` -> `(2, C)`: each channel's mean and (biased) variance.
struct ChannelStats;

impl CustomOp1 for ChannelStats {
    fn name(&self) -> &'static str {
        "batch_norm-stats"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let [n, c, h, w] = dims4(OP, "input", l)?;
        let x = f32_slice(OP, "input", s, l)?;
        let planes = Planes { n, c, hw: h * w };
        let count = (n * h * w) as f32;
        let (means, vars): (Vec<f32>, Vec<f32>) = (0..c)
            .into_par_iter()
            .map(|ch| {
                let mean = planes.of(x, ch).map(|p| lane_sum(p, |v| v)).sum::<f32>() / count;
                // Two passes, like candle's, to keep the variance accurate.
                let sq = planes.of(x, ch).map(|p| lane_sum(p, |v| (v - mean) * (v - mean)));
                (mean, sq.sum::<f32>() / count)
            })
            .unzip();
        Ok((CpuStorage::F32([means, vars].concat()), Shape::from_dims(&[2, c])))
    }
}

/// `(x, gamma, beta) -> max(0?, gamma (x - mean) inv_std + beta)` per
/// channel, with the statistics fixed when the op is built.
struct Normalisation {
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    /// Whether `mean` and `inv_std` are the batch's own (so that the input
    /// gradient flows through them too) rather than constants.
    batch_stats: bool,
    relu: bool,
}

impl Normalisation {
    /// `bn`'s normalisation of the contiguous `x`: with `x`'s own statistics
    /// (updating `bn`'s running ones) when `train`, else the running ones.
    fn new(x: &Tensor, bn: &BatchNorm, train: bool, relu: bool) -> Result<Self> {
        if !train {
            return Self::running(bn, relu);
        }
        let [mean, var]: [Vec<f32>; 2] = x
            .apply_op1_no_bwd(&ChannelStats)?
            .to_vec2::<f32>()?
            .try_into()
            .expect("ChannelStats makes 2 rows");
        update_running_stats(bn, &mean, &var, x.elem_count() / mean.len())?;
        Ok(Self::with_stats(bn, mean, &var, true, relu))
    }

    /// `bn`'s normalisation by its running statistics.
    fn running(bn: &BatchNorm, relu: bool) -> Result<Self> {
        let (mean, var) = (
            bn.running_mean().to_vec1::<f32>()?,
            bn.running_var().to_vec1::<f32>()?,
        );
        Ok(Self::with_stats(bn, mean, &var, false, relu))
    }

    fn with_stats(bn: &BatchNorm, mean: Vec<f32>, var: &[f32], batch_stats: bool, relu: bool) -> Self {
        let eps = bn.eps() as f32;
        Self {
            inv_std: var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect(),
            mean,
            batch_stats,
            relu,
        }
    }

    /// The normalisation as a per-channel map, for these gamma and beta.
    fn affine(&self, gamma: &[f32], beta: &[f32]) -> ChannelAffine {
        let scale: Vec<f32> = gamma.iter().zip(&self.inv_std).map(|(g, s)| g * s).collect();
        let shift = beta
            .iter()
            .zip(&self.mean)
            .zip(&scale)
            .map(|((b, m), s)| b - m * s)
            .collect();
        ChannelAffine::new(scale, shift, self.relu)
    }

    /// The gradients of the input (when `input`), gamma and beta for the
    /// gradient `dy` of the output `y` of input `x`.
    fn gradients(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        y: &Tensor,
        dy: &Tensor,
        input: bool,
    ) -> Result<(Option<Tensor>, Tensor, Tensor)> {
        let dy = dy.contiguous()?;
        let sums = x.apply_op3_no_bwd(y, &dy, &GradSums(self))?;
        let [sum_dz, sum_dz_xhat]: [Vec<f32>; 2] =
            sums.to_vec2::<f32>()?.try_into().expect("GradSums makes 2 rows");
        let dx = input
            .then(|| {
                let grad = InputGrad {
                    norm: self,
                    gamma: gamma.to_vec1::<f32>()?,
                    sum_dz: &sum_dz,
                    sum_dz_xhat: &sum_dz_xhat,
                };
                x.apply_op3_no_bwd(y, &dy, &grad)
            })
            .transpose()?;
        Ok((dx, sums.get(1)?, sums.get(0)?))
    }

    /// Checks that `x`'s layout has the statistics' channels.
    fn planes(&self, l: &Layout) -> Result<Planes> {
        let [n, c, h, w] = dims4(OP, "input", l)?;
        if c != self.mean.len() {
            return Err(KernelError::Shape {
                op: OP,
                operand: "input",
                got: l.dims().to_vec(),
                expected: format!("{} channels", self.mean.len()),
            }
            .into());
        }
        Ok(Planes { n, c, hw: h * w })
    }

    /// The gradient before the ReLU: `dy` where the output is positive.
    fn pre_activation(&self, y: f32, dy: f32) -> f32 {
        if self.relu && y <= 0.0 {
            0.0
        } else {
            dy
        }
    }
}

impl CustomOp3 for Normalisation {
    fn name(&self) -> &'static str {
        OP
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let planes = self.planes(l1)?;
        let x = f32_slice(OP, "input", s1, l1)?;
        let gamma = channel_slice(OP, "gamma", s2, l2, planes.c)?;
        let beta = channel_slice(OP, "beta", s3, l3, planes.c)?;
        let map = self.affine(gamma, beta);
        let mut y = vec![0.0; x.len()];
        y.par_chunks_mut(planes.hw)
            .zip(x.par_chunks(planes.hw))
            .enumerate()
            .for_each(|(i, (y, x))| map.map(i % planes.c, x, y));
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dx, dgamma, dbeta) = self.gradients(x, gamma, y, dy, x.track_op())?;
        Ok((dx, Some(dgamma), Some(dbeta)))
    }
}

/// `(x, y, dy) -> (2, C)`: per channel, the sums of `dz` (the gradient
/// before the ReLU, which is beta's) and of `dz * x_hat` (gamma's).
struct GradSums<'a>(&'a Normalisation);

impl CustomOp3 for GradSums<'_> {
    fn name(&self) -> &'static str {
        "batch_norm-grad-sums"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let norm = self.0;
        let planes = norm.planes(l1)?;
        let x = f32_slice(OP, "input", s1, l1)?;
        let y = f32_slice(OP, "output", s2, l2)?;
        let dy = f32_slice(OP, "output gradient", s3, l3)?;
        let (sum_dz, sum_dz_xhat): (Vec<f32>, Vec<f32>) = (0..planes.c)
            .into_par_iter()
            .map(|ch| {
                let mean = norm.mean[ch];
                let (mut dz, mut dz_xc) = (0.0, 0.0);
                for ((x, y), dy) in planes.of(x, ch).zip(planes.of(y, ch)).zip(planes.of(dy, ch)) {
                    let [a, b] = lane_sums_indexed(x.len(), |i| {
                        let dz = norm.pre_activation(y[i], dy[i]);
                        [dz, dz * (x[i] - mean)]
                    });
                    (dz, dz_xc) = (dz + a, dz_xc + b);
                }
                (dz, dz_xc * norm.inv_std[ch])
            })
            .unzip();
        let c = planes.c;
        Ok((
            CpuStorage::F32([sum_dz, sum_dz_xhat].concat()),
            Shape::from_dims(&[2, c]),
        ))
    }
}

/// `(x, y, dy) -> dx`: `gamma inv_std (dz - (sum dz + x_hat sum dz x_hat) / M)`
/// over the M values per channel with batch statistics, `gamma inv_std dz`
/// with fixed ones.
struct InputGrad<'a> {
    norm: &'a Normalisation,
    gamma: Vec<f32>,
    sum_dz: &'a [f32],
    sum_dz_xhat: &'a [f32],
}

impl CustomOp3 for InputGrad<'_> {
    fn name(&self) -> &'static str {
        "batch_norm-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let norm = self.norm;
        let planes = norm.planes(l1)?;
        let x = f32_slice(OP, "input", s1, l1)?;
        let y = f32_slice(OP, "output", s2, l2)?;
        let dy = f32_slice(OP, "output gradient", s3, l3)?;
        let count = (planes.n * planes.hw) as f32;
        let mut dx = vec![0.0; x.len()];
        dx.par_chunks_mut(planes.hw)
            .zip(x.par_chunks(planes.hw).zip(y.par_chunks(planes.hw)))
            .zip(dy.par_chunks(planes.hw))
            .enumerate()
            .for_each(|(i, ((dx, (x, y)), dy))| {
                let ch = i % planes.c;
                let (mean, inv_std) = (norm.mean[ch], norm.inv_std[ch]);
                let scale = self.gamma[ch] * inv_std;
                // With batch statistics: dz minus its mean and its projection on x_hat.
                let (offset, slope) = if norm.batch_stats {
                    (self.sum_dz[ch] / count, self.sum_dz_xhat[ch] / count * inv_std)
                } else {
                    (0.0, 0.0)
                };
                for (((dx, x), y), dy) in dx.iter_mut().zip(x).zip(y).zip(dy) {
                    let dz = norm.pre_activation(*y, *dy);
                    *dx = scale * (dz - offset - (x - mean) * slope);
                }
            });
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// The planes of an NCHW buffer.
#[derive(Clone, Copy)]
struct Planes {
    n: usize,
    c: usize,
    hw: usize,
}

impl Planes {
    /// Channel `ch`'s planes, one per image.
    fn of(self, data: &[f32], ch: usize) -> impl Iterator<Item = &[f32]> {
        (0..self.n).map(move |i| &data[(i * self.c + ch) * self.hw..][..self.hw])
    }
}

/// A per-channel operand of `c` elements.
fn channel_slice<'a>(
    op: &'static str,
    operand: &'static str,
    storage: &'a CpuStorage,
    layout: &Layout,
    c: usize,
) -> Result<&'a [f32]> {
    let data = f32_slice(op, operand, storage, layout)?;
    if data.len() != c {
        return Err(KernelError::Shape {
            op,
            operand,
            got: layout.dims().to_vec(),
            expected: format!("[{c}]"),
        }
        .into());
    }
    Ok(data)
}

/// The sum of `f` over `xs`.
fn lane_sum(xs: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let [sum] = lane_sums_indexed(xs.len(), |i| [f(xs[i])]);
    sum
}

/// The sums of the `K` components of `f(i)` for `i` in `0..n`, in one pass
/// (so that the inputs `f` reads stream through the cache once), each in 16
/// partial sums: a single running sum is a chain of dependent additions the
/// compiler may not reorder, 16 independent ones vectorise.
fn lane_sums_indexed<const K: usize>(n: usize, f: impl Fn(usize) -> [f32; K]) -> [f32; K] {
    let mut lanes = [[0.0f32; 16]; K];
    let full = n / 16 * 16;
    for base in (0..full).step_by(16) {
        for k in 0..16 {
            let v = f(base + k);
            for (lane, v) in lanes.iter_mut().zip(v) {
                lane[k] += v;
            }
        }
    }
    let mut sums = lanes.map(|lane| lane.iter().sum::<f32>());
    for i in full..n {
        for (sum, v) in sums.iter_mut().zip(f(i)) {
            *sum += v;
        }
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::super::testing::{assert_close, check_against_finite_differences, gradients, uniform};
    use super::*;
    use candle_core::{DType, Device, ModuleT};
    use candle_nn::{VarBuilder, VarMap};

    /// A BatchNorm layer with random gamma, beta and running statistics.
    fn layer(c: usize) -> Result<BatchNorm> {
        let (mean, var) = (uniform(&[c], 3)?, (uniform(&[c], 4)? + 1.5)?);
        let (gamma, beta) = (uniform(&[c], 5)?, uniform(&[c], 6)?);
        BatchNorm::new(c, mean, var, gamma, beta, 1e-5)
    }

    /// candle_nn's BatchNorm then, with `relu`, candle's ReLU.
    fn reference(x: &Tensor, bn: &BatchNorm, train: bool, relu: bool) -> Result<Tensor> {
        let y = bn.forward_t(x, train)?;
        if relu {
            y.relu()
        } else {
            Ok(y)
        }
    }

    #[test]
    fn matches_candle_forward_backward_and_running_stats() -> Result<()> {
        for (dims, train, relu) in [
            ([4, 3, 5, 7], true, true),
            ([1, 5, 3, 3], true, false),
            ([2, 3, 4, 5], false, true),
            ([3, 2, 1, 17], false, false),
        ] {
            let x = uniform(&dims, 1)?.affine(3.0, 0.5)?;
            let (ours_bn, reference_bn) = (layer(dims[1])?, layer(dims[1])?);
            let params = |bn: &BatchNorm| {
                let (g, b) = bn.weight_and_bias().expect("affine");
                vec![x.clone(), g.clone(), b.clone()]
            };
            // The layer's statistics with the scale and shift being differentiated.
            let with = |bn: &BatchNorm, t: &[Tensor]| {
                BatchNorm::new(
                    dims[1],
                    bn.running_mean().clone(),
                    bn.running_var().clone(),
                    t[1].clone(),
                    t[2].clone(),
                    1e-5,
                )
            };
            let (y, g) = gradients(&params(&ours_bn), &|t| {
                batch_norm(&t[0], &with(&ours_bn, t)?, train, relu)
            })?;
            let (y_ref, g_ref) = gradients(&params(&reference_bn), &|t| {
                reference(&t[0], &with(&reference_bn, t)?, train, relu)
            })?;
            let what = format!("{dims:?} train {train} relu {relu}");
            assert_close(&y, &y_ref, 1e-4, &format!("{what}: output"))?;
            for (k, (a, b)) in g.iter().zip(&g_ref).enumerate() {
                assert_close(a, b, 1e-3, &format!("{what}: gradient {k}"))?;
            }
            assert_close(ours_bn.running_mean(), reference_bn.running_mean(), 1e-5, &what)?;
            assert_close(ours_bn.running_var(), reference_bn.running_var(), 1e-5, &what)?;
        }
        Ok(())
    }

    #[test]
    fn gradients_match_finite_differences() -> Result<()> {
        let bn = layer(3)?;
        let (g, b) = bn.weight_and_bias().expect("affine");
        let inputs = [uniform(&[2, 3, 4, 3], 7)?, g.clone(), b.clone()];
        for train in [true, false] {
            // Without the ReLU, whose kink finite differences cannot cross.
            check_against_finite_differences(&inputs, 1e-2, &|t| {
                let bn = BatchNorm::new(
                    3,
                    bn.running_mean().clone(),
                    bn.running_var().clone(),
                    t[1].clone(),
                    t[2].clone(),
                    1e-5,
                )?;
                batch_norm(&t[0], &bn, train, false)
            })?;
        }
        Ok(())
    }

    #[test]
    fn updates_the_running_stats_in_a_var_map() -> Result<()> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let bn = candle_nn::batch_norm(3, 1e-5, vb.pp("bn"))?;
        let x = (uniform(&[2, 3, 4, 4], 8)? + 2.0)?;
        batch_norm(&x, &bn, true, true)?;
        let stored = varmap.data().lock().expect("VarMap lock")["bn.running_mean"]
            .as_tensor()
            .clone();
        let fresh = candle_nn::batch_norm(3, 1e-5, VarBuilder::zeros(DType::F32, &Device::Cpu))?;
        fresh.forward_t(&x, true)?;
        assert_close(&stored, fresh.running_mean(), 1e-5, "running mean")?;
        assert!(
            stored.sum_all()?.to_scalar::<f32>()? > 0.1,
            "the mean moved towards the batch's"
        );
        Ok(())
    }
}

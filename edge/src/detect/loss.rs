//! SSD's MultiBox loss: smooth L1 on the matched priors' offsets plus softmax
//! cross-entropy on the matched priors and the hardest negatives (3 per
//! positive), the sum divided by the number of matched priors.
//!
//! Two forms with the same mining: [`multibox_loss`] on candle's graph, for
//! any device, and [`multibox_gradients`], the loss and its gradients
//! written out on the host, for the CPU training step
//! ([`super::Ssd::loss_and_gradients`]), where candle's graph of some twenty
//! elementwise ops over every prior cost more than the convolutions of the
//! heads that feed it.

use super::encoding::Targets;
use candle_core::{Result, Tensor, D};

/// Hard negatives kept per positive prior.
pub const NEGATIVES_PER_POSITIVE: usize = 3;

/// The loss of a batch: `loc` (N, P, 4) predicted offsets, `conf` (N, P, C)
/// class logits, one [`Targets`] per image. A scalar tensor; zero when the
/// batch matches no prior (SSD then has nothing to normalise by).
pub fn multibox_loss(loc: &Tensor, conf: &Tensor, targets: &[Targets]) -> Result<Tensor> {
    let (n, p, _) = conf.dims3()?;
    let device = conf.device();
    let labels_host = flat_labels(targets, n, p)?;
    let offsets: Vec<f32> = targets
        .iter()
        .flat_map(|t| t.offsets.iter().flatten().copied())
        .collect();
    let positive: Vec<f32> = labels_host.iter().map(|&l| f32::from(u8::from(l > 0))).collect();
    let positives = positive.iter().sum::<f32>();
    let labels = Tensor::from_slice(&labels_host, (n, p, 1), device)?;
    let offsets = Tensor::from_vec(offsets, (n, p, 4), device)?;

    // Per-prior cross-entropy (N, P): log-sum-exp minus the true class logit.
    let ce = (conf.log_sum_exp(D::Minus1)? - conf.gather(&labels, D::Minus1)?.squeeze(D::Minus1)?)?;
    // Mining needs a sort per image: on the host, from a detached copy.
    let ce_host: Vec<f32> = ce.detach().flatten_all()?.to_vec1()?;
    let selected: Vec<f32> = mine(&labels_host, targets, &ce_host, p)
        .into_iter()
        .map(|s| f32::from(u8::from(s)))
        .collect();
    let selected = Tensor::from_vec(selected, (n, p), device)?.to_dtype(ce.dtype())?;
    let conf_loss = (ce * selected)?.sum_all()?;

    let positive = Tensor::from_vec(positive, (n, p, 1), device)?.to_dtype(loc.dtype())?;
    let loc_loss = smooth_l1(&(loc - offsets)?)?
        .broadcast_mul(&positive)?
        .sum_all()?;
    (loc_loss + conf_loss)? / f64::from(positives.max(1.0))
}

/// The MultiBox loss of a batch and its gradients, from [`multibox_gradients`].
#[derive(Clone, Debug, PartialEq)]
pub struct LossGradients {
    /// The loss, as [`multibox_loss`] gives it.
    pub loss: f32,
    /// Its gradient by the offsets, (N, P, 4) row-major.
    pub loc: Vec<f32>,
    /// Its gradient by the class logits, (N, P, C) row-major.
    pub conf: Vec<f32>,
}

/// [`multibox_loss`] and its gradients, computed on the host: `loc` holds the
/// (N, P, 4) offsets and `conf` the (N, P, `classes`) logits, row-major, of
/// the N images of `targets`.
pub fn multibox_gradients(
    loc: &[f32],
    conf: &[f32],
    classes: usize,
    targets: &[Targets],
) -> Result<LossGradients> {
    let n = targets.len();
    let p = conf.len() / (n * classes).max(1);
    let labels = flat_labels(targets, n, p)?;
    if conf.len() != n * p * classes || loc.len() != n * p * 4 {
        candle_core::bail!(
            "multibox_gradients: {} offsets and {} logits for {n} images of {p} priors and {classes} classes",
            loc.len(),
            conf.len()
        );
    }
    if let Some(&label) = labels.iter().find(|&&l| l as usize >= classes) {
        candle_core::bail!("multibox_gradients: label {label} for {classes} classes");
    }
    // Per prior: the cross-entropy, and in `dconf` first the softmax, then
    // its gradient `softmax - one_hot(label)`.
    let mut dconf = vec![0f32; conf.len()];
    let mut ce = vec![0f32; n * p];
    for (((logits, grad), &label), ce) in conf
        .chunks_exact(classes)
        .zip(dconf.chunks_exact_mut(classes))
        .zip(&labels)
        .zip(&mut ce)
    {
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0f32;
        for (g, &z) in grad.iter_mut().zip(logits) {
            *g = (z - max).exp();
            sum += *g;
        }
        *ce = sum.ln() + max - logits[label as usize];
        grad.iter_mut().for_each(|g| *g /= sum);
        grad[label as usize] -= 1.0;
    }
    let selected = mine(&labels, targets, &ce, p);
    let positives = labels.iter().filter(|&&l| l > 0).count();
    let norm = 1.0 / positives.max(1) as f32;
    let mut total = 0f64;
    for ((grad, &ce), &selected) in dconf.chunks_exact_mut(classes).zip(&ce).zip(&selected) {
        if selected {
            total += f64::from(ce);
            grad.iter_mut().for_each(|g| *g *= norm);
        } else {
            grad.fill(0.0);
        }
    }
    let mut dloc = vec![0f32; loc.len()];
    let offsets = targets.iter().flat_map(|t| &t.offsets);
    for (((grad, predicted), target), &label) in dloc
        .chunks_exact_mut(4)
        .zip(loc.chunks_exact(4))
        .zip(offsets)
        .zip(&labels)
    {
        if label == 0 {
            continue;
        }
        for ((g, &x), &t) in grad.iter_mut().zip(predicted).zip(target) {
            let d = x - t;
            let a = d.abs();
            total += f64::from(if a < 1.0 { 0.5 * d * d } else { a - 0.5 });
            *g = d.clamp(-1.0, 1.0) * norm;
        }
    }
    Ok(LossGradients {
        loss: (total * f64::from(norm)) as f32,
        loc: dloc,
        conf: dconf,
    })
}

/// The labels of `targets`, image after image, checked to be `n` images of `p` priors.
fn flat_labels(targets: &[Targets], n: usize, p: usize) -> Result<Vec<u32>> {
    let labels: Vec<u32> = targets.iter().flat_map(|t| t.labels.iter().copied()).collect();
    if targets.len() != n || labels.len() != n * p {
        candle_core::bail!(
            "multibox loss: {} targets of {} priors for {n} x {p} predictions",
            targets.len(),
            labels.len()
        );
    }
    Ok(labels)
}

/// Which priors the confidence loss counts, for images of `p` priors: the
/// positives (`labels` > 0) and, per image, the [`NEGATIVES_PER_POSITIVE`]
/// negatives per positive with the highest cross-entropy `ce` (ties to the
/// earlier prior), and each image's forced negatives ([`Targets::forced`]).
fn mine(labels: &[u32], targets: &[Targets], ce: &[f32], p: usize) -> Vec<bool> {
    let mut selected: Vec<bool> = labels.iter().map(|&l| l > 0).collect();
    for ((mask, ce_image), t) in selected.chunks_mut(p).zip(ce.chunks(p)).zip(targets) {
        let pos = mask.iter().filter(|&&m| m).count();
        for &i in t.forced.iter().filter(|&&i| i < p) {
            mask[i] = true;
        }
        let mut negatives: Vec<usize> = (0..p).filter(|&i| !mask[i]).collect();
        negatives.sort_by(|&a, &b| ce_image[b].total_cmp(&ce_image[a]));
        for &i in negatives.iter().take(NEGATIVES_PER_POSITIVE * pos) {
            mask[i] = true;
        }
    }
    selected
}

/// Elementwise smooth L1 (Huber with delta 1): `0.5 d^2` for `|d| < 1`, else
/// `|d| - 0.5`, written as `0.5 min(|d|, 1)^2 + |d| - min(|d|, 1)`.
fn smooth_l1(d: &Tensor) -> Result<Tensor> {
    let a = d.abs()?;
    let m = a.minimum(1.0)?;
    (m.sqr()? * 0.5)? + (a - m)?
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::encoding::{match_priors, MATCH_IOU};
    use crate::detect::priors::{PriorConfig, PriorLayer};
    use crate::geometry::BBox;
    use candle_core::{DType, Device, Module};
    use candle_nn::{AdamW, Conv2dConfig, Optimizer, ParamsAdamW, VarBuilder, VarMap};

    #[test]
    fn smooth_l1_values() -> Result<()> {
        let d = Tensor::new(&[0.0f32, 0.5, -0.5, 1.0, -3.0], &Device::Cpu)?;
        assert_eq!(smooth_l1(&d)?.to_vec1::<f32>()?, [0.0, 0.125, 0.125, 0.5, 2.5]);
        Ok(())
    }

    #[test]
    fn hand_computed_loss_with_mining() -> Result<()> {
        let dev = Device::Cpu;
        // One image, 5 priors, prior 0 positive: 3 hardest of the 4 negatives count.
        let targets = Targets {
            labels: vec![1, 0, 0, 0, 0],
            offsets: vec![[0.5, 0.0, 0.0, 2.0], [0.0; 4], [0.0; 4], [0.0; 4], [0.0; 4]],
            forced: Vec::new(),
        };
        let loc = Tensor::zeros((1, 5, 4), DType::F32, &dev)?;
        // Logits (background, object): negatives' object logits 0, 1, 2, 3.
        let conf = Tensor::new(
            &[[[0f32, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 2.0], [0.0, 3.0]]],
            &dev,
        )?;
        let targets = [targets];
        let loss = multibox_loss(&loc, &conf, &targets)?.to_scalar::<f32>()?;
        let ce = |z: f32| (1.0 + z.exp()).ln(); // -log softmax of a logit 0 vs z
        let want = (0.125 + 1.5) + ce(0.0) + ce(1.0) + ce(2.0) + ce(3.0);
        assert!((loss - want).abs() < 1e-5, "{loss} vs {want}");
        let host = multibox_gradients(
            &loc.flatten_all()?.to_vec1()?,
            &conf.flatten_all()?.to_vec1()?,
            2,
            &targets,
        )?;
        assert!((host.loss - want).abs() < 1e-5, "{} vs {want}", host.loss);
        // The easiest negative (logits 0, 0) is not mined: no gradient reaches it.
        assert_eq!(host.conf[2..4], [0.0, 0.0]);
        // Offsets: d = -0.5 inside the quadratic zone, d = -2 clipped to -1.
        assert_eq!(host.loc[..4], [-0.5, 0.0, 0.0, -1.0]);
        Ok(())
    }

    #[test]
    fn host_gradients_match_candle_s_backward_pass() -> Result<()> {
        let dev = Device::Cpu;
        let (n, p) = (3, 40);
        // Image 0 has no positive, image 1 one, image 2 several: mining keeps 0, 3 and 15 negatives.
        let targets: Vec<Targets> = [vec![], vec![7], vec![0, 1, 2, 20, 39]]
            .into_iter()
            .enumerate()
            .map(|(image, positives)| {
                let mut t = Targets {
                    labels: vec![0; p],
                    offsets: vec![[0.0; 4]; p],
                    forced: Vec::new(),
                };
                for (k, &i) in positives.iter().enumerate() {
                    t.labels[i] = 1;
                    let v = (image + k) as f32;
                    t.offsets[i] = [0.3 * v, -1.5, 0.2, 2.0 - v];
                }
                t
            })
            .collect();
        let loc = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.5, (n, p, 4), &dev)?)?;
        let conf = candle_core::Var::from_tensor(&Tensor::randn(0f32, 2.0, (n, p, 2), &dev)?)?;
        let reference = multibox_loss(&loc, &conf, &targets)?;
        let grads = reference.backward()?;
        let host = multibox_gradients(
            &loc.flatten_all()?.to_vec1()?,
            &conf.flatten_all()?.to_vec1()?,
            2,
            &targets,
        )?;
        let want = reference.to_scalar::<f32>()?;
        assert!(
            (host.loss - want).abs() < 1e-5 * want.max(1.0),
            "{} vs {want}",
            host.loss
        );
        for (got, var, what) in [(&host.loc, &loc, "loc"), (&host.conf, &conf, "conf")] {
            let want: Vec<f32> = grads.get(var).expect("a gradient").flatten_all()?.to_vec1()?;
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!((g - w).abs() < 1e-5, "{what}[{i}]: {g} vs {w}");
            }
        }
        Ok(())
    }

    #[test]
    fn host_gradients_refuse_mismatched_shapes() {
        let targets = vec![Targets {
            labels: vec![0, 1],
            offsets: vec![[0.0; 4]; 2],
            forced: Vec::new(),
        }];
        assert!(multibox_gradients(&[0.0; 8], &[0.0; 4], 2, &targets).is_ok());
        assert!(multibox_gradients(&[0.0; 4], &[0.0; 4], 2, &targets).is_err());
        assert!(multibox_gradients(&[0.0; 8], &[0.0; 6], 2, &targets).is_err());
        assert!(multibox_gradients(&[0.0; 8], &[0.0; 2], 1, &targets).is_err());
    }

    /// A two-layer stand-in for SSD on a 32 x 32 input: one 8 x 8 map, 4 boxes per cell.
    struct Tiny {
        body: candle_nn::Conv2d,
        loc: candle_nn::Conv2d,
        conf: candle_nn::Conv2d,
    }

    impl Tiny {
        fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
            let f = self.body.forward(x)?.relu()?;
            let n = x.dim(0)?;
            let flat = |y: Tensor, last: usize| y.permute((0, 2, 3, 1))?.reshape((n, (), last));
            Ok((flat(self.loc.forward(&f)?, 4)?, flat(self.conf.forward(&f)?, 2)?))
        }
    }

    #[test]
    fn loss_decreases_over_adam_steps() -> Result<()> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let stride4 = Conv2dConfig {
            stride: 4,
            padding: 1,
            ..Default::default()
        };
        let same = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        let tiny = Tiny {
            body: candle_nn::conv2d(3, 8, 3, stride4, vb.pp("body"))?,
            loc: candle_nn::conv2d(8, 16, 3, same, vb.pp("loc"))?,
            conf: candle_nn::conv2d(8, 8, 3, same, vb.pp("conf"))?,
        };
        let priors = PriorConfig {
            layers: vec![PriorLayer {
                size: 8,
                scale: 0.3,
                next_scale: 0.5,
                ratios: vec![2.0],
            }],
        }
        .generate();
        let boxes = [BBox::new(0.1, 0.2, 0.3, 0.25), BBox::new(0.5, 0.5, 0.4, 0.3)];
        let targets: Vec<Targets> = boxes
            .iter()
            .map(|b| match_priors(&priors, &[*b], MATCH_IOU))
            .collect();
        let x = Tensor::randn(0f32, 1.0, (2, 3, 32, 32), &dev)?;
        let params = ParamsAdamW {
            lr: 1e-2,
            weight_decay: 0.0,
            ..Default::default()
        };
        let mut adam = AdamW::new(varmap.all_vars(), params)?;
        let mut losses = Vec::new();
        for _ in 0..15 {
            let (loc, conf) = tiny.forward(&x)?;
            let loss = multibox_loss(&loc, &conf, &targets)?;
            losses.push(loss.to_scalar::<f32>()?);
            adam.backward_step(&loss)?;
        }
        assert!(losses[14] < 0.5 * losses[0], "{losses:?}");
        Ok(())
    }
}

//! SSD's MultiBox loss: smooth L1 on the matched priors' offsets plus softmax
//! cross-entropy on the matched priors and the hardest negatives (3 per
//! positive), the sum divided by the number of matched priors.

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
    let labels: Vec<u32> = targets.iter().flat_map(|t| t.labels.iter().copied()).collect();
    let offsets: Vec<f32> = targets
        .iter()
        .flat_map(|t| t.offsets.iter().flatten().copied())
        .collect();
    if labels.len() != n * p {
        candle_core::bail!(
            "multibox_loss: {} targets for {n} x {p} predictions",
            labels.len()
        );
    }
    let positive: Vec<f32> = labels.iter().map(|&l| f32::from(u8::from(l > 0))).collect();
    let positives = positive.iter().sum::<f32>();
    let labels = Tensor::from_vec(labels, (n, p, 1), device)?;
    let offsets = Tensor::from_vec(offsets, (n, p, 4), device)?;

    // Per-prior cross-entropy (N, P): log-sum-exp minus the true class logit.
    let ce = (conf.log_sum_exp(D::Minus1)? - conf.gather(&labels, D::Minus1)?.squeeze(D::Minus1)?)?;
    // Mining needs a sort per image: on the host, from a detached copy.
    let ce_host: Vec<f32> = ce.detach().flatten_all()?.to_vec1()?;
    let mut selected = positive.clone();
    for (image, ce_image) in ce_host.chunks(p).enumerate() {
        let mask = &mut selected[image * p..(image + 1) * p];
        let pos = mask.iter().filter(|&&m| m > 0.0).count();
        let mut negatives: Vec<usize> = (0..p).filter(|&i| mask[i] == 0.0).collect();
        negatives.sort_by(|&a, &b| ce_image[b].total_cmp(&ce_image[a]));
        for &i in negatives.iter().take(NEGATIVES_PER_POSITIVE * pos) {
            mask[i] = 1.0;
        }
    }
    let selected = Tensor::from_vec(selected, (n, p), device)?.to_dtype(ce.dtype())?;
    let conf_loss = (ce * selected)?.sum_all()?;

    let positive = Tensor::from_vec(positive, (n, p, 1), device)?.to_dtype(loc.dtype())?;
    let loc_loss = smooth_l1(&(loc - offsets)?)?
        .broadcast_mul(&positive)?
        .sum_all()?;
    (loc_loss + conf_loss)? / f64::from(positives.max(1.0))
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
        };
        let loc = Tensor::zeros((1, 5, 4), DType::F32, &dev)?;
        // Logits (background, object): negatives' object logits 0, 1, 2, 3.
        let conf = Tensor::new(
            &[[[0f32, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 2.0], [0.0, 3.0]]],
            &dev,
        )?;
        let loss = multibox_loss(&loc, &conf, &[targets])?.to_scalar::<f32>()?;
        let ce = |z: f32| (1.0 + z.exp()).ln(); // -log softmax of a logit 0 vs z
        let want = (0.125 + 1.5) + ce(0.0) + ce(1.0) + ce(2.0) + ce(3.0);
        assert!((loss - want).abs() < 1e-5, "{loss} vs {want}");
        Ok(())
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

//! A training step's gradients with the backbone's backward pass written by
//! hand (issue 5). Candle's backward pass sums every gradient that reaches a
//! tensor into a fresh zero-filled one, a fill, an addition and two
//! allocations per activation of a plain chain of layers, where exactly one
//! gradient arrives. Here the backbone runs off candle's graph and keeps each
//! layer's input, output and BatchNorm statistics; candle differentiates only
//! the heads and the loss, from the feature maps as leaves, and the backbone's
//! gradients then flow back layer by layer, each computed once.

use super::{Block, Conv, Pass, Ssd};
use crate::kernels::{
    self,
    batch_norm::{batch_norm_untracked, BatchNormGradients},
    conv2d::{conv2d, conv2d_gradients},
};
use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::BatchNorm;

/// What one convolution + BatchNorm + ReLU step kept for its backward pass.
struct Recorded<'a> {
    conv: &'a Conv,
    bn: &'a BatchNorm,
    input: Tensor,
    /// The convolution's output, BatchNorm's input.
    normalised_from: Tensor,
    output: Tensor,
    statistics: BatchNormGradients,
}

/// A backbone step, as the backward pass revisits it.
enum Step<'a> {
    Layer(Recorded<'a>),
    /// A feature map the heads read, as the leaf candle differentiates.
    Source(Var),
}

impl Ssd {
    /// The loss `loss(loc, conf)` of a forward pass (BatchNorm on batch
    /// statistics when `train`, as [`Ssd::forward_t`]) and the gradients of
    /// the learned parameters. On the CPU kernels and for a backbone of
    /// convolution + BatchNorm + ReLU steps the backbone's backward pass is
    /// written by hand (candle differentiates the heads and the loss);
    /// otherwise it is all candle's.
    pub fn loss_and_gradients(
        &self,
        x: &Tensor,
        train: bool,
        loss: impl FnOnce(&Tensor, &Tensor) -> Result<Tensor>,
    ) -> Result<(Tensor, GradStore)> {
        if !(kernels::serve(x.device()) && self.backbone_is_a_plain_chain()) {
            let (loc, conf) = self.forward_t(x, train)?;
            let loss = loss(&loc, &conf)?;
            let grads = loss.backward()?;
            return Ok((loss, grads));
        }
        let steps = self.record_backbone(x, train)?;
        let sources = steps.iter().filter_map(|step| match step {
            Step::Source(map) => Some(map.as_tensor()),
            Step::Layer(_) => None,
        });
        let (mut locs, mut confs) = (Vec::new(), Vec::new());
        for (head, map) in self.heads.iter().zip(sources) {
            let (loc, conf) = head.forward(map, Pass::Graph { train })?;
            locs.push(loc);
            confs.push(conf);
        }
        let loss = loss(&Tensor::cat(&locs, 1)?, &Tensor::cat(&confs, 1)?)?;
        let mut grads = loss.backward()?;
        backbone_backward(&steps, &mut grads)?;
        Ok((loss, grads))
    }

    /// Whether every backbone step is a convolution with affine BatchNorm
    /// (and no bias) or an unscaled source: what [`Ssd::record_backbone`] handles.
    fn backbone_is_a_plain_chain(&self) -> bool {
        self.blocks.iter().all(|block| match block {
            Block::Conv { conv, bn } => {
                bn.as_ref().is_some_and(|bn| bn.weight_and_bias().is_some()) && conv.bias.is_none()
            }
            Block::Source { scale } => scale.is_none(),
            Block::Pool { .. } => false,
        })
    }

    /// The backbone's forward pass on `x`, off candle's graph, with what its
    /// backward pass needs. Only for [`Ssd::backbone_is_a_plain_chain`].
    fn record_backbone(&self, x: &Tensor, train: bool) -> Result<Vec<Step<'_>>> {
        let mut x = x.detach().contiguous()?;
        let mut steps = Vec::with_capacity(self.blocks.len());
        for block in &self.blocks {
            match block {
                Block::Conv { conv, bn: Some(bn) } => {
                    let normalised_from = conv2d(&x, &conv.weight.detach(), conv.geometry)?;
                    let (output, statistics) = batch_norm_untracked(&normalised_from, bn, train, true)?;
                    let input = std::mem::replace(&mut x, output.clone());
                    steps.push(Step::Layer(Recorded {
                        conv,
                        bn,
                        input,
                        normalised_from,
                        output,
                        statistics,
                    }));
                }
                Block::Source { scale: None } => steps.push(Step::Source(Var::from_tensor(&x)?)),
                _ => unreachable!("checked by backbone_is_a_plain_chain"),
            }
        }
        Ok(steps)
    }
}

/// Adds to `grads` the gradients of the backbone's weights, BatchNorm scales
/// and shifts, from the gradients `grads` holds for the sources.
fn backbone_backward(steps: &[Step], grads: &mut GradStore) -> Result<()> {
    // The gradient of the current step's output; none above the last source.
    let mut flowing: Option<Tensor> = None;
    for (i, step) in steps.iter().enumerate().rev() {
        match step {
            Step::Source(map) => {
                if let Some(from_heads) = grads.remove(map.as_tensor()) {
                    flowing = Some(match flowing {
                        Some(from_above) => (from_above + from_heads)?,
                        None => from_heads,
                    });
                }
            }
            Step::Layer(r) => {
                let Some(dy) = flowing.take() else { continue };
                let (gamma, beta) =
                    r.bn.weight_and_bias()
                        .expect("checked by backbone_is_a_plain_chain");
                let [dz, dgamma, dbeta] = r.statistics.of(&r.normalised_from, gamma, &r.output, &dy)?;
                grads.insert(gamma, dgamma);
                grads.insert(beta, dbeta);
                // The network's input image needs no gradient.
                let (dx, dw) = conv2d_gradients(&r.input, &r.conv.weight, &dz, r.conv.geometry, i > 0)?;
                grads.insert(&r.conv.weight, dw);
                flowing = dx;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::ssd::SsdConfig;
    use crate::kernels::testing::assert_close;
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};

    /// A loss that weighs every output differently, so that each gradient
    /// path is exercised.
    fn weighted(loc: &Tensor, conf: &Tensor) -> Result<Tensor> {
        let w = |t: &Tensor| {
            Tensor::arange(0f32, t.elem_count() as f32, t.device())?
                .reshape(t.shape())?
                .sin()
        };
        (loc * w(loc)?)?.sum_all()? + (conf.sqr()? * w(conf)?)?.sum_all()?
    }

    #[test]
    fn matches_candle_s_backward_pass() -> Result<()> {
        for train in [true, false] {
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
            let ssd = Ssd::new(vb, SsdConfig::Tiny)?;
            let x = Tensor::randn(0f32, 1.0, (2, 3, 96, 96), &Device::Cpu)?;
            // candle's backward on the same kernels, for the same weights.
            let (loc, conf) = ssd.forward_t(&x, train)?;
            let reference_loss = weighted(&loc, &conf)?;
            let reference = reference_loss.backward()?;
            let (loss, grads) = ssd.loss_and_gradients(&x, train, weighted)?;
            assert_close(&loss, &reference_loss, 1e-4, "loss")?;
            for (name, var) in varmap.data().lock().expect("VarMap lock").iter() {
                let expected = reference.get(var.as_tensor());
                let got = grads.get(var.as_tensor());
                match (expected, got) {
                    (Some(e), Some(g)) => assert_close(g, e, 1e-3, &format!("train {train}: {name}"))?,
                    (None, None) => assert!(name.contains("running_"), "{name} has no gradient"),
                    _ => panic!("train {train}: {name}: gradient only on one side"),
                }
            }
        }
        Ok(())
    }

    #[test]
    fn reference_ops_keep_candle_s_backward_pass() -> Result<()> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let ssd = Ssd::new(vb, SsdConfig::Tiny)?;
        assert!(ssd.backbone_is_a_plain_chain());
        let x = Tensor::randn(0f32, 1.0, (1, 3, 96, 96), &Device::Cpu)?;
        let (loss, grads) = kernels::with_reference_ops(|| ssd.loss_and_gradients(&x, true, weighted))?;
        let (ours, _) = ssd.loss_and_gradients(&x, true, weighted)?;
        assert_close(&loss, &ours, 1e-3, "loss")?;
        let weight = &ssd.heads[0].loc.weight;
        assert!(grads.get(weight).is_some());
        Ok(())
    }
}

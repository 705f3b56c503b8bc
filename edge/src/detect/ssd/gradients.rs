//! A training step's gradients written by hand (issue 5). Candle's backward
//! pass sums every gradient that reaches a tensor into a fresh zero-filled
//! one, a fill, an addition and two allocations per activation of a plain
//! chain of layers, where exactly one gradient arrives; and the MultiBox
//! loss over every prior is some twenty elementwise ops on its graph, with
//! the heads' reshapes and concatenations, which for the finer map's 31 232
//! priors cost more than the heads' convolutions. Here the whole step runs
//! off candle's graph: the backbone keeps each layer's input, output and
//! BatchNorm statistics, the heads' outputs are gathered into the loss's
//! prior-major order on the host, the loss and its gradients are computed
//! there ([`multibox_gradients`]), and the gradients flow back through the
//! heads and then layer by layer through the backbone, each computed once.

use super::{Block, Conv, Head, Ssd, NUM_CLASSES};
use crate::detect::encoding::Targets;
use crate::detect::loss::{multibox_gradients, multibox_loss};
use crate::detect::ops;
use crate::kernels::{
    self,
    batch_norm::{batch_norm_untracked, BatchNormGradients},
    conv2d::{conv2d, conv2d_gradients},
};
use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor};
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
    /// A feature map the heads read.
    Source(Tensor),
}

/// One pair of heads' output (N, A (4 + classes), H, W) on the host, and the
/// stacked weights that made it.
struct HeadOutput {
    values: Vec<f32>,
    dims: [usize; 4],
    weight: Tensor,
    /// Boxes per cell.
    anchors: usize,
}

impl HeadOutput {
    /// The priors this head scores in each image.
    fn priors(&self) -> usize {
        self.dims[2] * self.dims[3] * self.anchors
    }

    /// Calls `f(output, prior_major)` on every value of the head's output
    /// and its place in the loss's `loc` (N, P, 4) and `conf` (N, P,
    /// classes), where this head's priors start at `first`: priors in order
    /// of row, column and box, as [`Head::forward`] flattens them.
    fn pair_with(
        &mut self,
        loc: &mut [f32],
        conf: &mut [f32],
        first: usize,
        mut f: impl FnMut(&mut f32, &mut f32),
    ) {
        let [_, channels, h, w] = self.dims;
        let (plane, anchors) = (h * w, self.anchors);
        let priors = loc.len() / 4 / self.dims[0];
        let loc_channels = 4 * anchors;
        for (image, maps) in self.values.chunks_exact_mut(channels * plane).enumerate() {
            let base = image * priors + first;
            for (channel, map) in maps.chunks_exact_mut(plane).enumerate() {
                let (target, width, anchor, k) = if channel < loc_channels {
                    (&mut *loc, 4, channel / 4, channel % 4)
                } else {
                    let c = channel - loc_channels;
                    (&mut *conf, NUM_CLASSES, c / NUM_CLASSES, c % NUM_CLASSES)
                };
                for (cell, value) in map.iter_mut().enumerate() {
                    f(value, &mut target[(base + cell * anchors + anchor) * width + k]);
                }
            }
        }
    }
}

impl Ssd {
    /// The MultiBox loss of a forward pass on `x` against `targets` (one per
    /// image; BatchNorm on batch statistics when `train`, as
    /// [`Ssd::forward_t`]) and the gradients of the learned parameters. On
    /// the CPU kernels and for a backbone of convolution + BatchNorm + ReLU
    /// steps they are written by hand; otherwise candle differentiates
    /// [`multibox_loss`].
    pub fn loss_and_gradients(
        &self,
        x: &Tensor,
        train: bool,
        targets: &[Targets],
    ) -> Result<(Tensor, GradStore)> {
        if !(kernels::serve(x.device()) && self.backbone_is_a_plain_chain()) {
            let (loc, conf) = self.forward_t(x, train)?;
            let loss = multibox_loss(&loc, &conf, targets)?;
            let grads = loss.backward()?;
            return Ok((loss, grads));
        }
        let steps = self.record_backbone(x, train)?;
        let sources: Vec<&Tensor> = steps
            .iter()
            .filter_map(|step| match step {
                Step::Source(map) => Some(map),
                Step::Layer(_) => None,
            })
            .collect();
        let mut outputs = self
            .heads
            .iter()
            .zip(&sources)
            .map(|(head, map)| head.output(map))
            .collect::<Result<Vec<_>>>()?;
        let images = x.dim(0)?;
        let priors: usize = outputs.iter().map(HeadOutput::priors).sum();
        let (mut loc, mut conf) = (
            vec![0f32; images * priors * 4],
            vec![0f32; images * priors * NUM_CLASSES],
        );
        let mut first = 0;
        for output in &mut outputs {
            output.pair_with(&mut loc, &mut conf, first, |value, prior| *prior = *value);
            first += output.priors();
        }
        let mut gradients = multibox_gradients(&loc, &conf, NUM_CLASSES, targets)?;
        let loss = Tensor::new(gradients.loss, x.device())?;
        // GradStore has no public constructor: a constant's backward pass
        // gives one holding only the constant's own gradient.
        let mut grads = loss.backward()?;
        grads.remove(&loss);
        let mut first = 0;
        let mut from_heads = Vec::with_capacity(outputs.len());
        for ((head, map), mut output) in self.heads.iter().zip(&sources).zip(outputs) {
            output.pair_with(&mut gradients.loc, &mut gradients.conf, first, |value, prior| {
                *value = *prior
            });
            first += output.priors();
            from_heads.push(head.backward(map, output, &mut grads)?);
        }
        backbone_backward(&steps, from_heads, &mut grads)?;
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
                Block::Source { scale: None } => steps.push(Step::Source(x.clone())),
                _ => unreachable!("checked by backbone_is_a_plain_chain"),
            }
        }
        Ok(steps)
    }
}

impl Head {
    /// The heads on the feature map `x`, off candle's graph.
    fn output(&self, x: &Tensor) -> Result<HeadOutput> {
        let (weight, bias) = self.stacked()?;
        let y = ops::conv2d_inference(x, &weight, bias.as_ref(), None, false, self.loc.geometry)?;
        Ok(HeadOutput {
            dims: y.dims4()?.into(),
            values: y.flatten_all()?.to_vec1()?,
            anchors: self.loc.weight.dim(0)? / 4,
            weight,
        })
    }

    /// Adds to `grads` the gradients of the heads' weights and biases for the
    /// output gradient `dy` (in place of the output's values), and returns
    /// the gradient of their input `x`.
    fn backward(&self, x: &Tensor, dy: HeadOutput, grads: &mut GradStore) -> Result<Tensor> {
        let [_, channels, h, w] = dy.dims;
        let mut dbias = vec![0f32; channels];
        for (i, map) in dy.values.chunks_exact(h * w).enumerate() {
            dbias[i % channels] += map.iter().sum::<f32>();
        }
        let values = Tensor::from_vec(dy.values, dy.dims.as_slice(), x.device())?;
        let (dx, dweight) = conv2d_gradients(x, &dy.weight, &values, self.loc.geometry, true)?;
        let loc_channels = self.loc.weight.dim(0)?;
        for (conv, range) in [(&self.loc, 0..loc_channels), (&self.conf, loc_channels..channels)] {
            grads.insert(&conv.weight, dweight.narrow(0, range.start, range.len())?);
            if let Some(bias) = &conv.bias {
                grads.insert(bias, Tensor::new(&dbias[range], x.device())?);
            }
        }
        Ok(dx.expect("the input gradient was asked for"))
    }
}

/// Adds to `grads` the gradients of the backbone's weights, BatchNorm scales
/// and shifts, from `from_heads`, the gradients of the sources in order.
fn backbone_backward(steps: &[Step], mut from_heads: Vec<Tensor>, grads: &mut GradStore) -> Result<()> {
    // The gradient of the current step's output; none above the last source.
    let mut flowing: Option<Tensor> = None;
    for (i, step) in steps.iter().enumerate().rev() {
        match step {
            Step::Source(_) => {
                let from_heads = from_heads.pop().expect("a gradient per source");
                flowing = Some(match flowing {
                    Some(from_above) => (from_above + from_heads)?,
                    None => from_heads,
                });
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
    use crate::detect::encoding::{match_priors, MATCH_IOU};
    use crate::detect::ssd::SsdConfig;
    use crate::geometry::BBox;
    use crate::kernels::testing::assert_close;
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};

    /// Targets for a batch of `Tiny` inputs: a large box, a small one, two
    /// boxes and none, so that every head and the mining see positives.
    fn targets() -> Vec<Targets> {
        let priors = SsdConfig::Tiny.priors().generate();
        let boxes = [
            vec![BBox::new(0.2, 0.1, 0.6, 0.7)],
            vec![BBox::new(0.5, 0.5, 0.12, 0.1)],
            vec![BBox::new(0.05, 0.6, 0.3, 0.2), BBox::new(0.6, 0.1, 0.35, 0.3)],
            vec![],
        ];
        boxes
            .iter()
            .map(|b| match_priors(&priors, b, MATCH_IOU))
            .collect()
    }

    #[test]
    fn matches_candle_s_backward_pass() -> Result<()> {
        let targets = targets();
        for train in [true, false] {
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
            let ssd = Ssd::new(vb, SsdConfig::Tiny)?;
            let x = Tensor::randn(0f32, 1.0, (targets.len(), 3, 96, 96), &Device::Cpu)?;
            // candle's backward on the same kernels, for the same weights.
            let (loc, conf) = ssd.forward_t(&x, train)?;
            let reference_loss = multibox_loss(&loc, &conf, &targets)?;
            let reference = reference_loss.backward()?;
            let (loss, grads) = ssd.loss_and_gradients(&x, train, &targets)?;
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
        let targets = targets();
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let ssd = Ssd::new(vb, SsdConfig::Tiny)?;
        assert!(ssd.backbone_is_a_plain_chain());
        let x = Tensor::randn(0f32, 1.0, (targets.len(), 3, 96, 96), &Device::Cpu)?;
        let (loss, grads) = kernels::with_reference_ops(|| ssd.loss_and_gradients(&x, true, &targets))?;
        let (ours, _) = ssd.loss_and_gradients(&x, true, &targets)?;
        assert_close(&loss, &ours, 1e-3, "loss")?;
        let weight = &ssd.heads[0].loc.weight;
        assert!(grads.get(weight).is_some());
        Ok(())
    }
}

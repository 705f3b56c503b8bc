//! The segmentation network: an FCN-8s-like encoder-decoder (Long et al.
//! 2015, as Xu et al. 2016 used it) sized for a CPU.
//!
//! Five encoder stages (a stride-2 3x3 convolution, then a 3x3 convolution,
//! each with BatchNorm and ReLU) take the 4-plane input (RGB + click
//! distance) from 1/2 to 1/32 of the input side. The decoder goes back up
//! like FCN's skip architecture: at each scale the deeper map is projected
//! (1x1) to the skip's width, upsampled 2x, added to the encoder's map of
//! that scale and refined by a 3x3 convolution, down to 1/2 of the input,
//! where a 1x1 convolution gives the mask logits. Dense convolutions only:
//! candle runs grouped ones a group at a time.

use crate::detect::ops::{self, ConvGeometry};
use candle_core::{Module, Result, Tensor};
use candle_nn::{BatchNorm, VarBuilder};

/// Side of the square network input.
pub const INPUT: usize = 96;

/// The logits' side is the input's divided by this.
pub const OUTPUT_STRIDE: usize = 2;

/// Side of the square logits map.
pub const OUTPUT: usize = INPUT / OUTPUT_STRIDE;

/// Channels of the encoder stages, 1/2 to 1/32 of the input side.
pub const WIDTHS: [usize; 5] = [8, 16, 32, 64, 128];

/// Input planes: R, G, B and the click distance.
pub const IN_CHANNELS: usize = 4;

/// Convolution (no bias), BatchNorm, ReLU.
#[derive(Clone, Debug)]
struct ConvBn {
    weight: Tensor,
    geometry: ConvGeometry,
    bn: BatchNorm,
}

impl ConvBn {
    /// A `k x k` convolution `cin -> cout` at `stride`, padded to keep the side.
    fn new(vb: VarBuilder, cin: usize, cout: usize, k: usize, stride: usize) -> Result<Self> {
        // Kaiming-uniform for ReLU.
        let bound = (6.0 / (cin * k * k) as f64).sqrt();
        let init = candle_nn::Init::Uniform {
            lo: -bound,
            up: bound,
        };
        Ok(Self {
            weight: vb.pp("conv").get_with_hints((cout, cin, k, k), "weight", init)?,
            geometry: ConvGeometry {
                kernel: k,
                stride,
                padding: k / 2,
                dilation: 1,
            },
            bn: candle_nn::batch_norm(cout, 1e-5, vb.pp("bn"))?,
        })
    }

    /// Multiply-adds per output pixel.
    fn macs_per_pixel(&self) -> u64 {
        self.weight.elem_count() as u64
    }

    /// (N, cin, H, W) -> (N, cout, H / stride, W / stride).
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = ops::conv2d(x, &self.weight, None, self.geometry)?;
        ops::batch_norm(&y, &self.bn, train, true)
    }
}

/// An encoder stage: halve the side, then refine.
#[derive(Clone, Debug)]
struct Down {
    reduce: ConvBn,
    conv: ConvBn,
}

impl Down {
    fn new(vb: VarBuilder, cin: usize, cout: usize) -> Result<Self> {
        Ok(Self {
            reduce: ConvBn::new(vb.pp("reduce"), cin, cout, 3, 2)?,
            conv: ConvBn::new(vb.pp("conv"), cout, cout, 3, 1)?,
        })
    }

    /// (N, cin, H, W) -> (N, cout, H/2, W/2).
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.conv.forward_t(&self.reduce.forward_t(x, train)?, train)
    }
}

/// A decoder stage: project the deeper map to the skip's width, upsample,
/// add the skip, refine.
#[derive(Clone, Debug)]
struct Up {
    project: ConvBn,
    conv: ConvBn,
}

impl Up {
    fn new(vb: VarBuilder, deep: usize, skip: usize) -> Result<Self> {
        Ok(Self {
            project: ConvBn::new(vb.pp("project"), deep, skip, 1, 1)?,
            conv: ConvBn::new(vb.pp("conv"), skip, skip, 3, 1)?,
        })
    }

    /// `x` (N, deep, H, W) and `skip` (N, skip, 2H, 2W) -> (N, skip, 2H, 2W).
    fn forward_t(&self, x: &Tensor, skip: &Tensor, train: bool) -> Result<Tensor> {
        let up = upsample2(&self.project.forward_t(x, train)?)?;
        self.conv.forward_t(&(up + skip)?, train)
    }
}

/// Nearest-neighbour 2x upsampling as a broadcast, whose backward is a sum
/// (candle's `upsample_nearest2d` backward is a grouped convolution).
fn upsample2(x: &Tensor) -> Result<Tensor> {
    let (n, c, h, w) = x.dims4()?;
    x.reshape((n, c, h, 1, w, 1))?
        .broadcast_as((n, c, h, 2, w, 2))?
        .reshape((n, c, 2 * h, 2 * w))
}

/// The click segmentation network.
#[derive(Clone, Debug)]
pub struct SegNet {
    downs: Vec<Down>,
    ups: Vec<Up>,
    head: (Tensor, Tensor),
}

impl SegNet {
    /// Builds the network with weights from `vb`: `down.{i}.{reduce,conv}`
    /// for encoder stage `i`, `up.{i}.{project,conv}` for the decoder stage
    /// that ends at stage `i`'s scale, each with `.conv.weight` and `.bn.*`;
    /// `head.{weight,bias}`.
    pub fn new(vb: VarBuilder) -> Result<Self> {
        let mut cin = IN_CHANNELS;
        let mut downs = Vec::with_capacity(WIDTHS.len());
        for (i, &w) in WIDTHS.iter().enumerate() {
            downs.push(Down::new(vb.pp("down").pp(i), cin, w)?);
            cin = w;
        }
        let ups = (0..WIDTHS.len() - 1)
            .map(|i| Up::new(vb.pp("up").pp(i), WIDTHS[i + 1], WIDTHS[i]))
            .collect::<Result<_>>()?;
        let bound = (1.0 / WIDTHS[0] as f64).sqrt();
        let head = (
            vb.pp("head").get_with_hints(
                (1, WIDTHS[0], 1, 1),
                "weight",
                candle_nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )?,
            vb.pp("head")
                .get_with_hints(1, "bias", candle_nn::Init::Const(0.0))?,
        );
        Ok(Self { downs, ups, head })
    }

    /// `x` (N, 4, S, S), S a multiple of 32, planes as
    /// [`super::click_map::encode`] -> mask logits (N, 1, S/2, S/2). `train`
    /// selects BatchNorm's batch statistics (and updates its running ones).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut skips = Vec::with_capacity(self.downs.len());
        let mut x = x.clone();
        for down in &self.downs {
            x = down.forward_t(&x, train)?;
            skips.push(x.clone());
        }
        skips.pop();
        for (up, skip) in self.ups.iter().zip(skips).rev() {
            x = up.forward_t(&x, &skip, train)?;
        }
        let g = ConvGeometry {
            kernel: 1,
            stride: 1,
            padding: 0,
            dilation: 1,
        };
        ops::conv2d(&x, &self.head.0, Some(&self.head.1), g)
    }

    /// Multiply-adds of one forward pass at the [`INPUT`] size
    /// (convolutions only).
    pub fn macs(&self) -> u64 {
        let side = |stage: usize| (INPUT >> (stage + 1)) as u64;
        let area = |stage: usize| side(stage) * side(stage);
        let encoder: u64 = (self.downs.iter().enumerate())
            .map(|(i, d)| area(i) * (d.reduce.macs_per_pixel() + d.conv.macs_per_pixel()))
            .sum();
        let decoder: u64 = (self.ups.iter().enumerate())
            .map(|(i, u)| area(i + 1) * u.project.macs_per_pixel() + area(i) * u.conv.macs_per_pixel())
            .sum();
        encoder + decoder + area(0) * self.head.0.elem_count() as u64
    }
}

impl Module for SegNet {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
}

/// The training loss for `logits` and `target` (both (N, 1, H, W), target
/// in `[0, 1]`, soft at edges): mean binary cross-entropy plus the soft IoU
/// loss, which keeps small objects from drowning in background pixels.
pub fn loss(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    // max(x, 0) - x t + log(1 + exp(-|x|)): BCE without overflow.
    let bce = (logits.relu()? - (logits * target)?)?
        .add(&(logits.abs()?.neg()?.exp()? + 1.0)?.log()?)?
        .mean_all()?;
    let p = candle_nn::ops::sigmoid(logits)?;
    let inter = (&p * target)?.sum((1, 2, 3))?;
    let union = ((p + target)?.sum((1, 2, 3))? - &inter)?;
    let iou = ((inter + 1.0)? / (union + 1.0)?)?.mean_all()?;
    bce + (1.0 - iou)?
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{Adam, AdamParams};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn shapes_and_size() -> Result<()> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let net = SegNet::new(VarBuilder::from_varmap(&varmap, DType::F32, &dev))?;
        let y = net.forward_t(&Tensor::zeros((2, 4, 64, 64), DType::F32, &dev)?, false)?;
        assert_eq!(y.dims(), [2, 1, 32, 32]);
        let params: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
        assert!((200_000..600_000).contains(&params), "{params}");
        let mmacs = net.macs() as f64 / 1e6;
        assert!((10.0..20.0).contains(&mmacs), "{mmacs}");
        Ok(())
    }

    #[test]
    fn upsampling_repeats_each_value() -> Result<()> {
        let x = Tensor::new(&[[[[1f32, 2.0], [3.0, 4.0]]]], &Device::Cpu)?;
        let y: Vec<Vec<f32>> = upsample2(&x)?.squeeze(0)?.squeeze(0)?.to_vec2()?;
        assert_eq!(y[0], [1.0, 1.0, 2.0, 2.0]);
        assert_eq!(y[3], [3.0, 3.0, 4.0, 4.0]);
        Ok(())
    }

    #[test]
    fn loss_is_small_for_confident_right_answers_and_decreases_in_training() -> Result<()> {
        let dev = Device::Cpu;
        let target = Tensor::new(&[[[[1f32, 0.0], [0.0, 0.0]]]], &dev)?;
        let right = Tensor::new(&[[[[12f32, -12.0], [-12.0, -12.0]]]], &dev)?;
        let wrong = right.neg()?;
        let (r, w) = (
            loss(&right, &target)?.to_scalar::<f32>()?,
            loss(&wrong, &target)?.to_scalar::<f32>()?,
        );
        assert!(r < 0.01 && w > 5.0, "{r} {w}");

        // A tiny batch: a square object, a click at its centre.
        let varmap = VarMap::new();
        let net = SegNet::new(VarBuilder::from_varmap(&varmap, DType::F32, &dev))?;
        let side = 32;
        let mut planes = vec![0f32; 4 * side * side];
        let mut mask = vec![0f32; side * side / 4];
        for y in 0..side {
            for x in 0..side {
                let inside = (8..20).contains(&x) && (10..22).contains(&y);
                planes[y * side + x] = if inside { 1.0 } else { -1.0 };
                planes[3 * side * side + y * side + x] =
                    ((x as f32 - 14.0).hypot(y as f32 - 16.0) / 8.0).min(2.0) - 1.0;
                if inside {
                    mask[(y / 2) * (side / 2) + x / 2] += 0.25;
                }
            }
        }
        let x = Tensor::from_vec(planes, (1, 4, side, side), &dev)?.repeat((2, 1, 1, 1))?;
        let t = Tensor::from_vec(mask, (1, 1, side / 2, side / 2), &dev)?.repeat((2, 1, 1, 1))?;
        let mut adam = Adam::new(
            &varmap,
            AdamParams {
                lr: 1e-2,
                ..Default::default()
            },
        )?;
        let mut losses = Vec::new();
        for _ in 0..10 {
            let l = loss(&net.forward_t(&x, true)?, &t)?;
            losses.push(l.to_scalar::<f32>()?);
            adam.backward_step(&l)?;
        }
        assert!(losses[9] < 0.85 * losses[0], "{losses:?}");
        Ok(())
    }
}

//! SSD (Liu et al. 2016): a convolutional backbone whose feature maps at six
//! scales each feed a box head (4 offsets per default box) and a class head
//! (background + objects per default box).
//!
//! One type, [`Ssd`], built from a layer list; the configurations
//! ([`SsdConfig`]) differ only in that list:
//! - `ssd300-vgg16`: the paper's SSD300 with VGG-16 (pool5 3x3 stride 1,
//!   dilated fc6, L2-normalised conv4_3), 30.4 G multiply-adds per image;
//! - `ssd-light`: a dense, narrow VGG-style stack with BatchNorm and
//!   stride-2 convolutions instead of pools, for CPU real time (see
//!   [`SsdConfig::Light`]);
//! - `ssd-light-600`: the same stack on a 600 px input, with one more
//!   stride-2 convolution in front, for targets too small at 300 px;
//! - `ssd-light-fine` (the shipped default detector): the same stack with a
//!   seventh, finer map (75 x 75, boxes from 6 px) for targets smaller than
//!   its smallest boxes;
//! - `ssd-light-fine-600`: `ssd-light-fine`'s layers on a 600 px input, the
//!   same weights at twice the resolution;
//! - `ssd-tiny`: some 40 thousand parameters on a 96 px input, for tests and
//!   smoke runs of the training loop, never for results.

mod gradients;

use super::ops::{self, ConvGeometry};
use super::priors::PriorConfig;
use crate::kernels::max_pool::PoolGeometry;
use candle_core::{Module, Result, Tensor};
use candle_nn::{BatchNorm, VarBuilder};

/// Classes the heads score: background and one class-agnostic object.
pub const NUM_CLASSES: usize = 2;

/// One step of a backbone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layer {
    /// Convolution, then BatchNorm when `bn`, then ReLU.
    Conv {
        /// Output channels.
        out: usize,
        /// Kernel, stride, padding, dilation.
        geometry: ConvGeometry,
        /// BatchNorm after the convolution (which then has no bias).
        bn: bool,
    },
    /// Max pooling (see [`ops::max_pool2d`]).
    Pool {
        /// Window side.
        kernel: usize,
        /// Stride.
        stride: usize,
        /// `-inf` padding on each side.
        padding: usize,
        /// Caffe's ceil mode.
        ceil: bool,
    },
    /// The activation here feeds the next pair of heads; with `l2norm`
    /// through a channel-wise L2 normalisation with a learned scale (SSD's
    /// conv4_3, whose activations are much larger than the later maps').
    Source {
        /// Normalise before the heads.
        l2norm: bool,
    },
}

impl Layer {
    /// Side of this step's output for an input of side `n`.
    fn output_side(&self, n: usize) -> usize {
        match *self {
            Layer::Conv { geometry, .. } => geometry.output_size(n),
            Layer::Pool {
                kernel,
                stride,
                padding,
                ceil,
            } => PoolGeometry {
                kernel,
                stride,
                padding,
                ceil,
            }
            .output_size(n)
            .expect("every configuration's pooling windows fit its maps"),
            Layer::Source { .. } => n,
        }
    }
}

/// A `k x k` convolution with ReLU, stride `s`, padding `p`.
const fn conv(out: usize, k: usize, s: usize, p: usize, bn: bool) -> Layer {
    Layer::Conv {
        out,
        geometry: ConvGeometry {
            kernel: k,
            stride: s,
            padding: p,
            dilation: 1,
        },
        bn,
    }
}

/// The feature-map sides of [`SsdConfig::Tiny`].
const TINY_MAPS: [usize; 3] = [12, 6, 3];

const SOURCE: Layer = Layer::Source { l2norm: false };
const POOL: Layer = Layer::Pool {
    kernel: 2,
    stride: 2,
    padding: 0,
    ceil: false,
};

/// The detector configurations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SsdConfig {
    /// The paper's SSD300 with VGG-16, for a GPU.
    Ssd300Vgg16,
    /// The light SSD for the CPU: 300 x 300 input, a dense VGG-style stack of 3x3
    /// convolutions with BatchNorm, 16 to 256 channels, stride-2
    /// convolutions to the same six maps as SSD300 (38, 19, 10, 5, 3, 1) with
    /// SSD300's ratios and smaller boxes, from 12 px
    /// ([`PriorConfig::small_targets`]). Dense rather than depthwise because candle
    /// runs grouped convolutions one group at a time; 1.84 M
    /// parameters and 0.44 G multiply-adds per image ([`Ssd::macs`]).
    Light,
    /// [`SsdConfig::Light`] on a 600 x 600 input: a stride-2 convolution of
    /// 16 channels in front brings it to the same 300 x 300 grid, where the
    /// rest of the stack is Light's with 16 input channels instead of 3.
    /// Same maps, the same relative default boxes (so 24 px of the input at
    /// the smallest) and the same heads; twice the pixels on each side for
    /// targets that are a few pixels at 300 px. 18 % more multiply-adds.
    Light600,
    /// [`SsdConfig::Light`] with a seventh map in front, 75 x 75 cells after
    /// one more 3x3 convolution of 32 channels at stride 4, whose boxes start
    /// at 6 px ([`PriorConfig::fine_targets`]): it can match targets of
    /// 5-10 px at the 300 px input, which Light's smallest, 12 px boxes fit
    /// at an IoU of 0.25 at best. 3.6 times the default boxes.
    LightFine,
    /// [`SsdConfig::LightFine`]'s layers, unchanged, on a 600 x 600 input:
    /// every map has twice the side (150 x 150 the finest, at stride 4) and
    /// every default box the same size in input pixels
    /// ([`PriorConfig::on_larger_input`]), so LightFine's weights keep their
    /// meaning and see each target twice as large: a 10-15 px target of a
    /// 720 px frame is 8-12 px here, 4-6 px at 300. Four times the
    /// multiply-adds and the default boxes.
    LightFine600,
    /// A toy for tests and `--quick` smoke runs: 96 x 96 input, five
    /// stride-2 convolutions of 8 to 32 channels with BatchNorm, three maps
    /// (12, 6, 3) with the SSD paper's regular default boxes. It exercises
    /// every code path of training and inference in milliseconds; it does not
    /// learn anything worth measuring.
    Tiny,
}

impl SsdConfig {
    /// Every configuration.
    pub const ALL: [SsdConfig; 6] = [
        SsdConfig::Ssd300Vgg16,
        SsdConfig::Light,
        SsdConfig::Light600,
        SsdConfig::LightFine,
        SsdConfig::LightFine600,
        SsdConfig::Tiny,
    ];

    /// The name used on the command line and in checkpoints.
    pub fn name(&self) -> &'static str {
        match self {
            SsdConfig::Ssd300Vgg16 => "ssd300-vgg16",
            SsdConfig::Light => "ssd-light",
            SsdConfig::Light600 => "ssd-light-600",
            SsdConfig::LightFine => "ssd-light-fine",
            SsdConfig::LightFine600 => "ssd-light-fine-600",
            SsdConfig::Tiny => "ssd-tiny",
        }
    }

    /// The configuration called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Side of the square input, in pixels.
    pub fn input_size(&self) -> usize {
        match self {
            SsdConfig::Ssd300Vgg16 | SsdConfig::Light | SsdConfig::LightFine => 300,
            SsdConfig::Light600 | SsdConfig::LightFine600 => 600,
            SsdConfig::Tiny => 96,
        }
    }

    /// The default boxes, one layer per [`Layer::Source`].
    pub fn priors(&self) -> PriorConfig {
        match self {
            SsdConfig::Ssd300Vgg16 => PriorConfig::ssd300(),
            SsdConfig::Light | SsdConfig::Light600 => PriorConfig::small_targets(),
            SsdConfig::LightFine => PriorConfig::fine_targets(),
            SsdConfig::LightFine600 => {
                let factor = self.input_size() as f64 / SsdConfig::LightFine.input_size() as f64;
                PriorConfig::fine_targets().on_larger_input(factor, &self.source_sides())
            }
            SsdConfig::Tiny => PriorConfig::regular(&TINY_MAPS, 0.2, 0.9),
        }
    }

    /// Side of each source's feature map, in source order, as the layers
    /// give it for [`SsdConfig::input_size`].
    pub fn source_sides(&self) -> Vec<usize> {
        let mut side = self.input_size();
        let mut sides = Vec::new();
        for layer in self.layers() {
            side = layer.output_side(side);
            if matches!(layer, Layer::Source { .. }) {
                sides.push(side);
            }
        }
        sides
    }

    /// The backbone, input to last source.
    pub fn layers(&self) -> Vec<Layer> {
        match self {
            SsdConfig::Ssd300Vgg16 => {
                let c = |out| conv(out, 3, 1, 1, false);
                let mut l = vec![c(64), c(64), POOL, c(128), c(128), POOL, c(256), c(256), c(256)];
                l.push(Layer::Pool {
                    kernel: 2,
                    stride: 2,
                    padding: 0,
                    ceil: true,
                }); // 75 -> 38
                l.extend([c(512), c(512), c(512), Layer::Source { l2norm: true }, POOL]);
                l.extend([
                    c(512),
                    c(512),
                    c(512),
                    Layer::Pool {
                        kernel: 3,
                        stride: 1,
                        padding: 1,
                        ceil: false,
                    },
                ]);
                // fc6 as a 3x3 convolution dilated 6, fc7 as 1x1.
                let fc6 = ConvGeometry {
                    kernel: 3,
                    stride: 1,
                    padding: 6,
                    dilation: 6,
                };
                l.extend([
                    Layer::Conv {
                        out: 1024,
                        geometry: fc6,
                        bn: false,
                    },
                    conv(1024, 1, 1, 0, false),
                    SOURCE,
                ]);
                l.extend([conv(256, 1, 1, 0, false), conv(512, 3, 2, 1, false), SOURCE]);
                l.extend([conv(128, 1, 1, 0, false), conv(256, 3, 2, 1, false), SOURCE]);
                l.extend([conv(128, 1, 1, 0, false), conv(256, 3, 1, 0, false), SOURCE]);
                l.extend([conv(128, 1, 1, 0, false), conv(256, 3, 1, 0, false), SOURCE]);
                l
            }
            SsdConfig::Light | SsdConfig::Light600 | SsdConfig::LightFine | SsdConfig::LightFine600 => {
                let c = |out, s| conv(out, 3, s, 1, true);
                let mut l = match self {
                    SsdConfig::Light600 => vec![c(16, 2)], // 600 -> 300
                    _ => vec![],
                };
                l.extend([c(16, 2), c(32, 2)]); // 300 -> 150 -> 75
                if matches!(self, SsdConfig::LightFine | SsdConfig::LightFine600) {
                    l.extend([c(32, 1), SOURCE]); // 75
                }
                l.extend([c(64, 2), c(64, 1), c(64, 1), SOURCE]); // 38
                l.extend([c(128, 2), c(128, 1), c(128, 1), SOURCE]); // 19
                l.extend([c(256, 2), c(256, 1), SOURCE]); // 10
                l.extend([conv(64, 1, 1, 0, true), c(128, 2), SOURCE]); // 5
                l.extend([conv(64, 1, 1, 0, true), conv(128, 3, 1, 0, true), SOURCE]); // 3
                l.extend([conv(64, 1, 1, 0, true), conv(128, 3, 1, 0, true), SOURCE]); // 1
                l
            }
            SsdConfig::Tiny => {
                let c = |out| conv(out, 3, 2, 1, true);
                vec![c(8), c(16), c(16), SOURCE, c(32), SOURCE, c(32), SOURCE] // 96 -> 12, 6, 3
            }
        }
    }
}

/// A name that is no [`SsdConfig`]'s.
#[derive(Debug, thiserror::Error)]
#[error("unknown model {0:?} (one of {names})", names = SsdConfig::ALL.map(|c| c.name()).join(", "))]
pub struct UnknownModel(pub String);

impl std::str::FromStr for SsdConfig {
    type Err = UnknownModel;

    fn from_str(name: &str) -> std::result::Result<Self, UnknownModel> {
        Self::from_name(name).ok_or_else(|| UnknownModel(name.to_string()))
    }
}

impl std::fmt::Display for SsdConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A convolution's weights and geometry.
#[derive(Clone, Debug)]
struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    geometry: ConvGeometry,
}

impl Conv {
    fn new(vb: VarBuilder, cin: usize, cout: usize, geometry: ConvGeometry, bias: bool) -> Result<Self> {
        let k = geometry.kernel;
        // Weights as candle_nn::conv2d draws them; biases start at zero.
        let init = candle_nn::init::DEFAULT_KAIMING_NORMAL;
        let weight = vb.get_with_hints((cout, cin, k, k), "weight", init)?;
        let bias = bias
            .then(|| vb.get_with_hints(cout, "bias", candle_nn::Init::Const(0.0)))
            .transpose()?;
        Ok(Self {
            weight,
            bias,
            geometry,
        })
    }
}

impl Module for Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::conv2d(x, &self.weight, self.bias.as_ref(), self.geometry)
    }
}

impl Conv {
    /// The convolution, then `bn` (or the bias) and ReLU, in `pass`.
    fn with_activation(&self, x: &Tensor, bn: Option<&BatchNorm>, pass: Pass) -> Result<Tensor> {
        match pass {
            Pass::Inference => {
                ops::conv2d_inference(x, &self.weight, self.bias.as_ref(), bn, true, self.geometry)
            }
            Pass::Graph { train } => {
                let y = self.forward(x)?;
                match bn {
                    Some(bn) => ops::batch_norm(&y, bn, train, true),
                    None => y.relu(),
                }
            }
        }
    }
}

/// How a forward pass runs.
#[derive(Clone, Copy, Debug)]
enum Pass {
    /// On candle's graph, differentiable; `train` selects BatchNorm's batch
    /// statistics.
    Graph { train: bool },
    /// At inference, each convolution fused with what follows it
    /// ([`ops::conv2d_inference`]); not differentiable.
    Inference,
}

/// A built backbone step.
#[derive(Clone, Debug)]
enum Block {
    Conv {
        conv: Conv,
        bn: Option<BatchNorm>,
    },
    Pool {
        kernel: usize,
        stride: usize,
        padding: usize,
        ceil: bool,
    },
    Source {
        scale: Option<Tensor>,
    },
}

/// One feature map's box and class heads (3x3 convolutions).
#[derive(Clone, Debug)]
struct Head {
    loc: Conv,
    conf: Conv,
}

impl Head {
    /// The box filters above the class filters, as one convolution's weights
    /// (A (4 + classes), C, 3, 3) and biases.
    fn stacked(&self) -> Result<(Tensor, Option<Tensor>)> {
        let weight = Tensor::cat(&[&self.loc.weight, &self.conf.weight], 0)?;
        let bias = match (&self.loc.bias, &self.conf.bias) {
            (Some(loc), Some(conf)) => Some(Tensor::cat(&[loc, conf], 0)?),
            _ => None,
        };
        Ok((weight, bias))
    }

    /// `x` (N, C, H, W) -> offsets (N, H W A, 4) and logits (N, H W A, classes),
    /// in the priors' order: row, column, box.
    ///
    /// Both heads run as one convolution with their filters stacked: their
    /// input is unfolded once, and the product is wider (A (4 + classes)
    /// output channels rather than 4 A and A classes).
    fn forward(&self, x: &Tensor, pass: Pass) -> Result<(Tensor, Tensor)> {
        let n = x.dim(0)?;
        let (weight, bias) = self.stacked()?;
        let g = self.loc.geometry;
        let y = match pass {
            Pass::Graph { .. } => ops::conv2d(x, &weight, bias.as_ref(), g)?,
            Pass::Inference => ops::conv2d_inference(x, &weight, bias.as_ref(), None, false, g)?,
        }; // (N, A (4 + classes), H, W)
        let loc_channels = self.loc.weight.dim(0)?;
        let conf_channels = self.conf.weight.dim(0)?;
        let flat = |start: usize, len: usize, last: usize| {
            y.narrow(1, start, len)?
                .permute((0, 2, 3, 1))?
                .reshape((n, (), last))
        };
        Ok((
            flat(0, loc_channels, 4)?,
            flat(loc_channels, conf_channels, NUM_CLASSES)?,
        ))
    }
}

/// The SSD network.
#[derive(Clone, Debug)]
pub struct Ssd {
    config: SsdConfig,
    blocks: Vec<Block>,
    heads: Vec<Head>,
}

impl Ssd {
    /// Builds `config`'s network with weights from `vb`: `layers.{i}.conv`,
    /// `layers.{i}.bn`, `layers.{i}.scale` (L2 norm) for backbone step `i`, and
    /// `loc.{k}`, `conf.{k}` for the heads of source `k`.
    pub fn new(vb: VarBuilder, config: SsdConfig) -> Result<Self> {
        let priors = config.priors();
        let (mut blocks, mut heads) = (Vec::new(), Vec::new());
        let mut channels = 3;
        for (i, layer) in config.layers().into_iter().enumerate() {
            let vb = vb.pp("layers").pp(i);
            blocks.push(match layer {
                Layer::Conv { out, geometry, bn } => {
                    let conv = Conv::new(vb.pp("conv"), channels, out, geometry, !bn)?;
                    let bn = bn
                        .then(|| candle_nn::batch_norm(out, 1e-5, vb.pp("bn")))
                        .transpose()?;
                    channels = out;
                    Block::Conv { conv, bn }
                }
                Layer::Pool {
                    kernel,
                    stride,
                    padding,
                    ceil,
                } => Block::Pool {
                    kernel,
                    stride,
                    padding,
                    ceil,
                },
                Layer::Source { l2norm } => {
                    let k = heads.len();
                    let Some(prior_layer) = priors.layers.get(k) else {
                        candle_core::bail!("{config}: more sources than prior layers");
                    };
                    let boxes = prior_layer.boxes_per_cell();
                    let g = ConvGeometry {
                        kernel: 3,
                        stride: 1,
                        padding: 1,
                        dilation: 1,
                    };
                    heads.push(Head {
                        loc: Conv::new(vb.root().pp("loc").pp(k), channels, boxes * 4, g, true)?,
                        conf: Conv::new(vb.root().pp("conf").pp(k), channels, boxes * NUM_CLASSES, g, true)?,
                    });
                    let scale = l2norm
                        .then(|| vb.get_with_hints(channels, "scale", candle_nn::Init::Const(20.0)))
                        .transpose()?;
                    Block::Source { scale }
                }
            });
        }
        if heads.len() != priors.layers.len() {
            candle_core::bail!(
                "{config}: {} sources for {} prior layers",
                heads.len(),
                priors.layers.len()
            );
        }
        Ok(Self {
            config,
            blocks,
            heads,
        })
    }

    /// The configuration this network was built from.
    pub fn config(&self) -> SsdConfig {
        self.config
    }

    /// `x` (N, 3, S, S), normalised ([`super::detector::input_tensor`]) ->
    /// box offsets (N, P, 4) and class logits (N, P, [`NUM_CLASSES`]) for
    /// the P priors. `train` selects BatchNorm's batch statistics (and
    /// updates its running ones).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<(Tensor, Tensor)> {
        self.run(x, Pass::Graph { train })
    }

    /// [`Ssd::forward_t`] at inference (BatchNorm on its running
    /// statistics), the same values with each convolution fused with its
    /// BatchNorm or bias and ReLU on the CPU kernels. Not differentiable.
    pub fn infer(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        self.run(x, Pass::Inference)
    }

    fn run(&self, x: &Tensor, pass: Pass) -> Result<(Tensor, Tensor)> {
        let (mut locs, mut confs) = (Vec::new(), Vec::new());
        let mut x = x.clone();
        let mut heads = self.heads.iter();
        for block in &self.blocks {
            match block {
                Block::Conv { conv, bn } => x = conv.with_activation(&x, bn.as_ref(), pass)?,
                Block::Pool {
                    kernel,
                    stride,
                    padding,
                    ceil,
                } => {
                    x = ops::max_pool2d(&x, *kernel, *stride, *padding, *ceil)?;
                }
                Block::Source { scale } => {
                    let head = heads.next().expect("one head per source, checked in new");
                    let (loc, conf) = match scale {
                        Some(s) => head.forward(&l2_normalise(&x, s)?, pass)?,
                        None => head.forward(&x, pass)?,
                    };
                    locs.push(loc);
                    confs.push(conf);
                }
            }
        }
        Ok((Tensor::cat(&locs, 1)?, Tensor::cat(&confs, 1)?))
    }

    /// Multiply-adds of one forward pass of one image (convolutions only;
    /// BatchNorm, ReLU and pooling are a few percent more).
    pub fn macs(config: SsdConfig) -> u64 {
        let priors = config.priors();
        let (mut c, mut n) = (3usize, config.input_size());
        let mut sources = 0;
        let mut total = 0u64;
        let conv_macs =
            |cin: usize, cout: usize, k: usize, side: usize| (side * side * cout * cin * k * k) as u64;
        for layer in config.layers() {
            let side = layer.output_side(n);
            match layer {
                Layer::Conv { out, geometry, .. } => {
                    total += conv_macs(c, out, geometry.kernel, side);
                    c = out;
                }
                Layer::Pool { .. } => {}
                Layer::Source { .. } => {
                    let boxes = priors.layers[sources].boxes_per_cell();
                    total += conv_macs(c, boxes * (4 + NUM_CLASSES), 3, side);
                    sources += 1;
                }
            }
            n = side;
        }
        total
    }
}

/// Channel-wise L2 normalisation with a learned per-channel `scale` (C).
fn l2_normalise(x: &Tensor, scale: &Tensor) -> Result<Tensor> {
    let norm = (x.sqr()?.sum_keepdim(1)?.sqrt()? + 1e-10)?;
    x.broadcast_div(&norm)?
        .broadcast_mul(&scale.reshape((1, (), 1, 1))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn vgg16_cost_matches_the_published_figure() {
        // SSD300-VGG16 for VOC's 21 classes: 31.4 G multiply-adds (62.8 GFLOP)
        // per image; 19 fewer classes save 0.95 G in the class heads.
        let gmacs = Ssd::macs(SsdConfig::Ssd300Vgg16) as f64 / 1e9;
        assert!((30.3..30.6).contains(&gmacs), "{gmacs}");
        let light = Ssd::macs(SsdConfig::Light) as f64 / 1e9;
        assert!(light < 1.0, "{light}");
        let light600 = Ssd::macs(SsdConfig::Light600) as f64 / 1e9;
        assert!((1.1..1.3).contains(&(light600 / light)), "{light600} / {light}");
    }

    #[test]
    fn names_round_trip() {
        for c in SsdConfig::ALL {
            assert_eq!(SsdConfig::from_name(c.name()), Some(c));
        }
        assert_eq!(SsdConfig::from_name("yolo"), None);
        let refused = "yolo".parse::<SsdConfig>().unwrap_err().to_string();
        assert!(
            refused.contains("\"yolo\"") && refused.contains("ssd-light-600"),
            "{refused}"
        );
    }

    #[test]
    fn light_outputs_one_row_per_prior() -> Result<()> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let ssd = Ssd::new(
            VarBuilder::from_varmap(&varmap, DType::F32, &dev),
            SsdConfig::Light,
        )?;
        let x = Tensor::randn(0f32, 1.0, (1, 3, 300, 300), &dev)?;
        let (loc, conf) = ssd.forward_t(&x, false)?;
        assert_eq!(loc.dims(), [1, 8732, 4]);
        assert_eq!(conf.dims(), [1, 8732, NUM_CLASSES]);
        let params: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
        assert!((1_000_000..2_000_000).contains(&params), "{params}");
        Ok(())
    }

    #[test]
    fn light_variants_output_one_row_per_prior() -> Result<()> {
        let dev = Device::Cpu;
        // Light600: Light's maps on twice the side; LightFine: a 75 x 75 map more.
        for (config, priors) in [(SsdConfig::Light600, 8732), (SsdConfig::LightFine, 31_232)] {
            let ssd = Ssd::new(VarBuilder::from_varmap(&VarMap::new(), DType::F32, &dev), config)?;
            let side = config.input_size();
            let (loc, conf) = ssd.forward_t(&Tensor::randn(0f32, 1.0, (1, 3, side, side), &dev)?, false)?;
            assert_eq!(config.priors().count(), priors);
            assert_eq!(loc.dims(), [1, priors, 4]);
            assert_eq!(conf.dims(), [1, priors, NUM_CLASSES]);
        }
        assert_eq!(SsdConfig::Light600.priors(), SsdConfig::Light.priors());
        Ok(())
    }

    #[test]
    fn light_fine_600_is_light_fine_at_twice_the_resolution() -> Result<()> {
        let (fine, big) = (SsdConfig::LightFine, SsdConfig::LightFine600);
        assert_eq!(big.layers(), fine.layers());
        assert_eq!(fine.source_sides(), [75, 38, 19, 10, 5, 3, 1]);
        assert_eq!(big.source_sides(), [150, 75, 38, 19, 10, 8, 6]);
        // Each map's boxes keep their size in input pixels.
        for (a, b) in fine.priors().layers.iter().zip(&big.priors().layers) {
            assert!((a.scale * 300.0 - b.scale * 600.0).abs() < 1e-9);
            assert!((a.next_scale * 300.0 - b.next_scale * 600.0).abs() < 1e-9);
            assert_eq!(a.ratios, b.ratios);
        }
        let dev = Device::Cpu;
        let ssd = Ssd::new(VarBuilder::from_varmap(&VarMap::new(), DType::F32, &dev), big)?;
        let (loc, conf) = ssd.infer(&Tensor::randn(0f32, 1.0, (1, 3, 600, 600), &dev)?)?;
        let priors = big.priors().count();
        assert_eq!(loc.dims(), [1, priors, 4]);
        assert_eq!(conf.dims(), [1, priors, NUM_CLASSES]);
        Ok(())
    }

    #[test]
    fn inference_gives_the_graph_pass_values_to_the_bit() -> Result<()> {
        use crate::kernels::testing::assert_close;
        let dev = Device::Cpu;
        for config in [SsdConfig::Tiny, SsdConfig::Light] {
            let varmap = VarMap::new();
            let ssd = Ssd::new(VarBuilder::from_varmap(&varmap, DType::F32, &dev), config)?;
            // Biases and BatchNorm parameters off their zero and one starts.
            for var in varmap.all_vars() {
                var.set(&(var.as_tensor() + Tensor::randn(0f32, 0.1, var.shape(), &dev)?)?)?;
            }
            let side = config.input_size();
            let x = Tensor::randn(0f32, 1.0, (2, 3, side, side), &dev)?;
            ssd.forward_t(&x, true)?; // running statistics off theirs
            let (loc, conf) = ssd.forward_t(&x, false)?;
            let (fused_loc, fused_conf) = ssd.infer(&x)?;
            assert_close(&fused_loc, &loc, 0.0, &format!("{config} offsets"))?;
            assert_close(&fused_conf, &conf, 0.0, &format!("{config} logits"))?;
        }
        Ok(())
    }

    #[test]
    fn tiny_is_tiny_and_outputs_one_row_per_prior() -> Result<()> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let ssd = Ssd::new(
            VarBuilder::from_varmap(&varmap, DType::F32, &dev),
            SsdConfig::Tiny,
        )?;
        let x = Tensor::randn(0f32, 1.0, (2, 3, 96, 96), &dev)?;
        let (loc, conf) = ssd.forward_t(&x, false)?;
        let priors = (12 * 12 + 6 * 6 + 3 * 3) * 6;
        assert_eq!(SsdConfig::Tiny.priors().count(), priors);
        assert_eq!(loc.dims(), [2, priors, 4]);
        assert_eq!(conf.dims(), [2, priors, NUM_CLASSES]);
        let params: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
        assert!(params < 50_000, "{params}");
        Ok(())
    }
}

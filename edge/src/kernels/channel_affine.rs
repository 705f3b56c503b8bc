//! A per-channel affine map with an optional ReLU, `y = max(floor, s_c y +
//! t_c)`, over NCHW planes: BatchNorm's normalisation once its statistics
//! are fixed, and the epilogue a convolution applies at inference as it
//! writes each band of its output (a bias, or a BatchNorm on its running
//! statistics, folds into it), instead of one more pass over the whole map.

use super::KernelError;
use candle_core::{Result, Tensor};

/// `y = max(floor, scale[c] y + shift[c])` on the planes of channel `c`.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelAffine {
    scale: Vec<f32>,
    shift: Vec<f32>,
    /// 0 with a ReLU, `-inf` without.
    floor: f32,
}

impl ChannelAffine {
    /// Scale and shift per channel (of the same length), then ReLU when `relu`.
    pub(super) fn new(scale: Vec<f32>, shift: Vec<f32>, relu: bool) -> Self {
        debug_assert_eq!(scale.len(), shift.len());
        Self {
            scale,
            shift,
            floor: if relu { 0.0 } else { f32::NEG_INFINITY },
        }
    }

    /// `y + bias` for `channels` channels (`y` itself without a bias), then
    /// ReLU when `relu`.
    pub fn bias(bias: Option<&Tensor>, channels: usize, relu: bool) -> Result<Self> {
        let shift = match bias {
            Some(b) => b.to_vec1::<f32>()?,
            None => vec![0.0; channels],
        };
        if shift.len() != channels {
            return Err(KernelError::Shape {
                op: "channel_affine",
                operand: "bias",
                got: vec![shift.len()],
                expected: format!("({channels})"),
            }
            .into());
        }
        // `y * 1 + b` is `y + b` exactly.
        Ok(Self::new(vec![1.0; channels], shift, relu))
    }

    /// The channels it maps.
    pub fn channels(&self) -> usize {
        self.scale.len()
    }

    /// Channel `c`'s map of `x` into `y`.
    pub(super) fn map(&self, c: usize, x: &[f32], y: &mut [f32]) {
        let (scale, shift) = (self.scale[c], self.shift[c]);
        y.iter_mut()
            .zip(x)
            .for_each(|(y, x)| *y = (x * scale + shift).max(self.floor));
    }

    /// Channel `c`'s map of `y`, in place.
    pub(super) fn apply(&self, c: usize, y: &mut [f32]) {
        let (scale, shift) = (self.scale[c], self.shift[c]);
        y.iter_mut()
            .for_each(|y| *y = (*y * scale + shift).max(self.floor));
    }
}

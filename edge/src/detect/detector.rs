//! Inference: frames in, scored boxes in the frame's pixels out.

use super::encoding::decode;
use super::nms::{nms, ScoredBox, NMS_IOU};
use super::priors::Prior;
use super::ssd::{Ssd, SsdConfig};
use crate::geometry::BBox;
use candle_core::{DType, Device, Result, Tensor, D};
use candle_nn::VarBuilder;
use image::RgbImage;
use std::collections::HashMap;

/// Mean colour of PASCAL VOC's training images (RGB, 0..255): the input
/// normalisation's centre and the colour of the shrink augmentation's canvas.
pub const MEAN_RGB: [f32; 3] = [123.0, 117.0, 104.0];

/// Per-channel spread the input is divided by (ImageNet's, in 0..255).
const STD_RGB: [f32; 3] = [58.4, 57.1, 57.4];

/// Detections below this score are dropped (the contract's `detect` floor).
pub const MIN_SCORE: f64 = 0.01;

/// Highest-scoring candidates that enter NMS, and most boxes kept after it
/// (SSD's evaluation settings).
const PRE_NMS: usize = 400;
const TOP_K: usize = 200;

/// Images -> the network's input (N, 3, S, S): each resized to `size` x
/// `size` (unless already so) and normalised by [`MEAN_RGB`] and the spread.
pub fn input_tensor(images: &[&RgbImage], size: usize, device: &Device) -> Result<Tensor> {
    let side = size as u32;
    let mut data = Vec::with_capacity(images.len() * 3 * size * size);
    for image in images {
        let resized;
        let image = if image.dimensions() == (side, side) {
            *image
        } else {
            resized = crate::resize::rgb(image, side, side);
            &resized
        };
        for c in 0..3 {
            data.extend(image.pixels().map(|p| (p.0[c] as f32 - MEAN_RGB[c]) / STD_RGB[c]));
        }
    }
    Tensor::from_vec(data, (images.len(), 3, size, size), device)
}

/// An SSD ready for inference, with its default boxes. Immutable: training
/// publishes a new one after each round.
#[derive(Debug)]
pub struct Detector {
    ssd: Ssd,
    priors: Vec<Prior>,
    device: Device,
}

impl Detector {
    /// A detector over an already built network.
    pub fn new(ssd: Ssd, device: Device) -> Self {
        let priors = ssd.config().priors().generate();
        Self { ssd, priors, device }
    }

    /// Builds `config`'s network from named weights (see [`Ssd::new`]).
    pub fn from_tensors(
        config: SsdConfig,
        tensors: HashMap<String, Tensor>,
        device: &Device,
    ) -> Result<Self> {
        let vb = VarBuilder::from_tensors(tensors, DType::F32, device);
        Ok(Self::new(Ssd::new(vb, config)?, device.clone()))
    }

    /// The network's configuration.
    pub fn config(&self) -> SsdConfig {
        self.ssd.config()
    }

    /// The device it runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Object boxes in `image`, in its pixels, clipped to it, after NMS
    /// (IoU [`NMS_IOU`]), score >= [`MIN_SCORE`], best first.
    pub fn detect(&self, image: &RgbImage) -> Result<Vec<ScoredBox>> {
        Ok(self.detect_batch(&[image])?.pop().expect("one result per image"))
    }

    /// [`Detector::detect`] on each of `images` (any sizes) in one forward
    /// pass: the way to evaluate many frames, since a batch amortises the
    /// per-call cost of every layer.
    pub fn detect_batch(&self, images: &[&RgbImage]) -> Result<Vec<Vec<ScoredBox>>> {
        let x = input_tensor(images, self.config().input_size(), &self.device)?;
        let (loc, conf) = crate::kernels::on_pool(|| self.ssd.infer(&x))?;
        let priors = self.priors.len();
        let scores: Vec<f32> = candle_nn::ops::softmax_last_dim(&conf)?
            .narrow(D::Minus1, 1, 1)?
            .flatten_all()?
            .to_vec1()?;
        let offsets: Vec<f32> = loc.flatten_all()?.to_vec1()?;
        Ok(images
            .iter()
            .enumerate()
            .map(|(n, image)| {
                let range = n * priors..(n + 1) * priors;
                self.boxes(
                    image,
                    &scores[range.clone()],
                    &offsets[4 * range.start..4 * range.end],
                )
            })
            .collect())
    }

    /// One image's scored boxes from its per-prior object scores and
    /// offsets (four per prior).
    fn boxes(&self, image: &RgbImage, scores: &[f32], offsets: &[f32]) -> Vec<ScoredBox> {
        let mut candidates: Vec<(usize, f32)> = scores
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, s)| s as f64 >= MIN_SCORE)
            .collect();
        candidates.sort_by(|a, b| b.1.total_cmp(&a.1));
        candidates.truncate(PRE_NMS);
        let (w, h) = (image.width() as f64, image.height() as f64);
        let boxes = candidates
            .into_iter()
            .filter_map(|(i, score)| {
                let o = [
                    offsets[4 * i],
                    offsets[4 * i + 1],
                    offsets[4 * i + 2],
                    offsets[4 * i + 3],
                ];
                let b = decode(&self.priors[i], &o);
                let pixels = BBox::new(b.x * w, b.y * h, b.w * w, b.h * h).clip(w, h)?;
                Some(ScoredBox {
                    score: score as f64,
                    bbox: pixels,
                })
            })
            .collect();
        nms(boxes, NMS_IOU, TOP_K)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;

    #[test]
    fn a_batch_detects_as_each_image_alone_in_its_own_pixels() -> Result<()> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let ssd = Ssd::new(
            VarBuilder::from_varmap(&varmap, DType::F32, &dev),
            SsdConfig::Tiny,
        )?;
        let detector = Detector::new(ssd, dev);
        let a = RgbImage::from_fn(200, 100, |x, y| image::Rgb([(x % 256) as u8, (y * 2) as u8, 40]));
        let b = RgbImage::from_fn(96, 96, |x, y| image::Rgb([90, (x * y % 256) as u8, 200]));
        let batch = detector.detect_batch(&[&a, &b])?;
        assert_eq!(batch.len(), 2);
        assert_eq!(batch[0], detector.detect(&a)?);
        assert_eq!(batch[1], detector.detect(&b)?);
        assert!(!batch[0].is_empty());
        for d in &batch[0] {
            assert!(d.bbox.right() <= 200.0 && d.bbox.bottom() <= 100.0, "{d:?}");
        }
        Ok(())
    }
}

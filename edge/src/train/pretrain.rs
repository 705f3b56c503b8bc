//! Pretraining data: the renderer's objectness scenes (every object kind as
//! the one object class) and, where given, a PASCAL VOC folder ([`VocSet`]),
//! augmented as Section III-A's pretraining.
//!
//! Batches are a pure function of the seed and the step number, so a run
//! resumed from a checkpoint sees exactly the data an uninterrupted run would.

use super::augment::{self, Sample};
use super::voc::{VocError, VocSet};
use crate::scenario::objects::render_object_scene;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// What a pretraining run draws its batches from.
#[derive(Clone, Debug)]
pub struct PretrainData {
    /// Seed of the scenes and of the augmentation.
    pub seed: u64,
    /// Images per step.
    pub batch: usize,
    /// Side of the rendered (square) scenes, in pixels.
    pub scene_size: u32,
    /// VOC images, which then fill the second half of every batch.
    pub voc: Option<VocSet>,
    /// Largest relative change of the light's red and blue gains in the
    /// jitter ([`augment::photometric`]); 0 is the paper's jitter.
    pub light: f32,
}

impl PretrainData {
    /// Scene `index`, unaugmented, with its object boxes.
    pub fn scene(&self, index: u64) -> Sample {
        let scene = render_object_scene(self.seed, index, self.scene_size, self.scene_size);
        Sample {
            image: scene.image,
            boxes: scene.objects.iter().map(|o| o.bbox).collect(),
        }
    }

    /// The augmented batch of optimizer step `step` (0-based): scenes
    /// `step * batch ..` (the first half of the batch when VOC images fill the
    /// rest), rendered or read in parallel.
    pub fn batch(&self, step: u64) -> Result<Vec<Sample>, VocError> {
        let rendered = if self.voc.is_some() {
            self.batch / 2
        } else {
            self.batch
        } as u64;
        (0..self.batch as u64)
            .into_par_iter()
            .map(|i| {
                let index = step * self.batch as u64 + i;
                let mut rng =
                    ChaCha8Rng::seed_from_u64(self.seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
                let sample = match &self.voc {
                    Some(voc) if i >= rendered => voc.sample(index as usize)?,
                    _ => self.scene(index),
                };
                Ok(augment::pretraining(&sample, self.light, &mut rng))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_are_reproducible_and_hold_boxes_with_or_without_the_light() {
        let data = PretrainData {
            seed: 3,
            batch: 2,
            scene_size: 64,
            voc: None,
            light: 0.0,
        };
        let (a, b) = (data.batch(5).unwrap(), data.batch(5).unwrap());
        assert_eq!(a, b);
        assert_ne!(a, data.batch(6).unwrap());
        let lit = PretrainData {
            light: 0.3,
            ..data.clone()
        };
        let tinted = lit.batch(5).unwrap();
        assert_eq!(tinted, lit.batch(5).unwrap());
        assert_ne!(a, tinted);
        for s in a.iter().chain(&tinted) {
            let (w, h) = s.image.dimensions();
            for bx in &s.boxes {
                assert!(bx.is_valid() && bx.right() <= w as f64 + 1e-9 && bx.bottom() <= h as f64 + 1e-9);
            }
        }
    }
}

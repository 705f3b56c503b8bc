//! The test phase, held in memory at the detector's input size, and the
//! performance `P` of a detector on it: VOC2007 AP with batched inference.
//!
//! Evaluation is a large share of a benchmark's cost, so the frames are
//! decoded and resized once, and each evaluation runs whole batches through
//! the network. Resizing ahead changes nothing: the detector would resize
//! each frame with the same filter, and its boxes are scaled back to the
//! frame's own pixels before scoring.

use crate::detect::encoding::coverage;
use crate::detect::priors::PriorConfig;
use crate::detect::Detector;
use crate::geometry::BBox;
use crate::metrics::{voc07_ap, Detection};
use crate::resize;
use crate::sequence::{Sequence, SequenceError};
use image::RgbImage;

/// Frames per forward pass when evaluating.
pub const EVAL_BATCH: usize = 8;

/// Test frames resized to a detector's input, with their ground truth.
pub struct TestSet {
    inputs: Vec<RgbImage>,
    truth: Vec<Option<BBox>>,
    /// Frame pixels per input pixel, horizontally and vertically.
    scale: (f64, f64),
}

impl TestSet {
    /// Frames `indices` of `seq`, resized to `side` x `side`.
    pub fn load(
        seq: &Sequence,
        indices: impl IntoIterator<Item = usize>,
        side: usize,
    ) -> Result<Self, SequenceError> {
        let side = side as u32;
        let (mut inputs, mut truth) = (Vec::new(), Vec::new());
        for index in indices {
            let frame = seq.frame(index)?;
            inputs.push(resize::rgb(&frame, side, side));
            truth.push(seq.truth(index));
        }
        let (w, h) = seq.size();
        Ok(Self {
            inputs,
            truth,
            scale: (w as f64 / side as f64, h as f64 / side as f64),
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    /// True when it holds no frame.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// Frames with the target.
    pub fn positives(&self) -> usize {
        self.truth.iter().flatten().count()
    }

    /// The share of the targets that one of `priors`' default boxes fits at
    /// the matching IoU (see [`coverage`]); `None` without a target.
    pub fn coverage(&self, priors: &PriorConfig) -> Option<f64> {
        let (sx, sy) = self.scale;
        let side = self.inputs.first().map_or(1, RgbImage::width) as f64;
        let (w, h) = (sx * side, sy * side);
        let truths: Vec<BBox> = self.truth.iter().flatten().map(|b| b.relative_to(w, h)).collect();
        coverage(&priors.generate(), &truths)
    }

    /// VOC2007 AP of `detector` over the frames, in batches of
    /// [`EVAL_BATCH`].
    pub fn average_precision(&self, detector: &Detector) -> candle_core::Result<f64> {
        let (sx, sy) = self.scale;
        let mut detections = Vec::new();
        for (chunk, inputs) in self.inputs.chunks(EVAL_BATCH).enumerate() {
            let images: Vec<&RgbImage> = inputs.iter().collect();
            for (k, boxes) in detector.detect_batch(&images)?.into_iter().enumerate() {
                detections.extend(boxes.into_iter().map(|b| Detection {
                    index: chunk * EVAL_BATCH + k,
                    score: b.score,
                    bbox: b.bbox.scaled(sx, sy),
                }));
            }
        }
        Ok(voc07_ap(&self.truth, &detections).ap)
    }
}

//! What the engine drives: a click segmenter and a round runner, as small
//! traits so that the engine's tests run on fakes, with their
//! implementations for the real [`Segmenter`] and [`Trainer`].

use crate::detect::ScoredBox;
use crate::geometry::BBox;
use crate::segment::{SegmentError, Segmenter};
use crate::train::Trainer;
use image::RgbImage;
use std::sync::Arc;

/// Turns a click into the box of the object under it.
pub trait ClickSegmenter {
    /// The box for a click at `click` (frame pixels) on `frame`.
    fn click_box(&self, frame: &RgbImage, click: (f64, f64)) -> Result<BBox, SegmentError>;
}

impl<S: ClickSegmenter + ?Sized> ClickSegmenter for &S {
    fn click_box(&self, frame: &RgbImage, click: (f64, f64)) -> Result<BBox, SegmentError> {
        (**self).click_box(frame, click)
    }
}

impl ClickSegmenter for Segmenter {
    fn click_box(&self, frame: &RgbImage, click: (f64, f64)) -> Result<BBox, SegmentError> {
        Ok(self.box_for_click(frame, click)?.bbox)
    }
}

/// Runs training rounds for the engine, one at a time.
pub trait RoundRunner {
    /// True when a round can start now. While it is false the engine drops
    /// its training events (see the [engine's policy](super)).
    fn is_idle(&self) -> bool;

    /// Starts one online round on `frame` with the target at `target`
    /// (frame pixels). A synchronous runner trains before it returns; a
    /// background one hands the round over and returns at once.
    fn start_round(&mut self, frame: &Arc<RgbImage>, target: BBox) -> candle_core::Result<()>;

    /// The current model's detections on `frame`, best first (for the
    /// engine's [extensions](super::Extensions)).
    fn detect(&self, frame: &RgbImage) -> candle_core::Result<Vec<ScoredBox>>;
}

/// The trainer itself is a synchronous runner: always idle when asked,
/// since each round finishes inside [`RoundRunner::start_round`]. This is
/// the benchmark's clock (the paper's one round per frame).
impl RoundRunner for Trainer {
    fn is_idle(&self) -> bool {
        true
    }

    fn start_round(&mut self, frame: &Arc<RgbImage>, target: BBox) -> candle_core::Result<()> {
        self.round(frame, target).map(drop)
    }

    fn detect(&self, frame: &RgbImage) -> candle_core::Result<Vec<ScoredBox>> {
        self.live_detector().detect(frame)
    }
}

//! What the engine drives: a click segmenter and a round runner, as small
//! traits so that the engine's tests run on fakes, with their
//! implementations for the real [`Segmenter`] and [`Trainer`].

use crate::detect::ScoredBox;
use crate::geometry::BBox;
use crate::segment::{SegmentError, Segmenter};
use crate::train::Trainer;
use image::RgbImage;
use std::sync::Arc;

/// What a click makes of the object under it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClickBoxes {
    /// The box that trains the detector (the paper's post-processing).
    pub train: BBox,
    /// The box a tracker starts from (see
    /// [`crate::segment::postprocess::track_box`]).
    pub track: BBox,
}

/// Turns a click into the boxes of the object under it.
pub trait ClickSegmenter {
    /// The boxes for a click at `click` (frame pixels) on `frame`.
    fn click_boxes(&self, frame: &RgbImage, click: (f64, f64)) -> Result<ClickBoxes, SegmentError>;
}

impl<S: ClickSegmenter + ?Sized> ClickSegmenter for &S {
    fn click_boxes(&self, frame: &RgbImage, click: (f64, f64)) -> Result<ClickBoxes, SegmentError> {
        (**self).click_boxes(frame, click)
    }
}

impl ClickSegmenter for Segmenter {
    fn click_boxes(&self, frame: &RgbImage, click: (f64, f64)) -> Result<ClickBoxes, SegmentError> {
        let result = self.box_for_click(frame, click)?;
        Ok(ClickBoxes {
            train: result.bbox,
            track: result.track_box(frame.dimensions()),
        })
    }
}

/// Runs training rounds for the engine, one at a time.
pub trait RoundRunner {
    /// True when a round can start now. While it is false the engine drops
    /// its training events (see the [engine's policy](super)).
    fn is_idle(&self) -> bool;

    /// Starts one online round on `frame` with the target at `target`
    /// (frame pixels), which belongs to user click `click` (see the
    /// [engine's docs](super)). A synchronous runner trains before it
    /// returns; a background one hands the round over and returns at once.
    fn start_round(&mut self, frame: &Arc<RgbImage>, target: BBox, click: u64) -> candle_core::Result<()>;

    /// Keeps a user's round on `frame` (of click `click`) for when the
    /// running one ends, in a slot of one (a newer one replaces it).
    /// Returns false when the runner keeps no rounds (the engine then drops
    /// the event); a synchronous runner, never busy, never needs to.
    fn hold_round(&mut self, frame: &Arc<RgbImage>, target: BBox, click: u64) -> candle_core::Result<bool> {
        let _ = (frame, target, click);
        Ok(false)
    }

    /// A round for negative click `click`: what the detector finds in
    /// `region` of `frame` is wrong and trains as background. It runs in
    /// the user's slot like a click's.
    fn unlearn(&mut self, frame: &Arc<RgbImage>, region: BBox, click: u64) -> candle_core::Result<()>;

    /// Forgets click `click` and every later one (the engine undoes them):
    /// their rounds still waiting are dropped, and a runner that keeps
    /// earlier states of the model goes back to the one before them.
    fn forget(&mut self, click: u64);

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

    fn start_round(&mut self, frame: &Arc<RgbImage>, target: BBox, _: u64) -> candle_core::Result<()> {
        self.round(frame, target).map(drop)
    }

    fn unlearn(&mut self, frame: &Arc<RgbImage>, region: BBox, _: u64) -> candle_core::Result<()> {
        self.negative_round(frame, region, None).map(drop)
    }

    /// Nothing waits in a synchronous trainer, and it keeps no earlier
    /// states: its rounds stay in the weights (the benchmark never undoes).
    fn forget(&mut self, _: u64) {}

    fn detect(&self, frame: &RgbImage) -> candle_core::Result<Vec<ScoredBox>> {
        self.live_detector().detect(frame)
    }
}

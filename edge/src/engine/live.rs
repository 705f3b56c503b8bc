//! The engine on a live stream: frames arrive with ids and go into a
//! [`FrameRing`]; a click names the frame the operator saw, which may be a
//! few frames old by the time it arrives. The click is annotated on that
//! frame, and the tracker then catches up through the ring's later frames
//! to the newest one, so it follows the target from where it was clicked.
//! Catching up feeds those later frames to the engine a second time (their
//! training events go to the runner like any other, so a busy runner drops
//! them).

use super::ring::{FrameRing, RingMiss, Seen};
use super::{
    Annotation, ClickSegmenter, Engine, EngineError, NothingToUndo, RoundRunner, Step, Undone, UserClick,
};
use crate::geometry::BBox;
use crate::track::Tracker;

/// Why a click could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum ClickError {
    /// The frame is not in the ring.
    #[error(transparent)]
    Frame(#[from] RingMiss),
    /// The engine refused it (the segmenter, or the round runner).
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// A click outside the frames.
    #[error("({x}, {y}) is outside the {width}x{height} frame")]
    OutsideFrame {
        /// Column.
        x: f64,
        /// Row.
        y: f64,
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// A negative click where the detector found nothing.
    #[error("no detection under ({x:.1}, {y:.1}) on frame {frame}")]
    NoDetection {
        /// The frame's id.
        frame: u64,
        /// Column.
        x: f64,
        /// Row.
        y: f64,
    },
}

/// What a click did.
#[derive(Debug)]
pub struct Clicked {
    /// The engine's step on the clicked frame.
    pub step: Step,
    /// The target's box the segmenter made of the click (the one the round
    /// trains on).
    pub target: BBox,
    /// Later frames fed to catch the tracker up to the newest.
    pub caught_up: usize,
    /// The click's number ([`UserClick::number`]).
    pub click: u64,
}

/// An [`Engine`] fed by a live stream (see the [module docs](self)).
pub struct LiveEngine<S, T, R> {
    engine: Engine<S, T, R>,
    ring: FrameRing,
}

impl<S: ClickSegmenter, T: Tracker, R: RoundRunner> LiveEngine<S, T, R> {
    /// `engine` keeping the last `ring` frames.
    pub fn new(engine: Engine<S, T, R>, ring: usize) -> Self {
        Self {
            engine,
            ring: FrameRing::new(ring),
        }
    }

    /// The engine.
    pub fn engine(&self) -> &Engine<S, T, R> {
        &self.engine
    }

    /// The ring of recent frames.
    pub fn ring(&self) -> &FrameRing {
        &self.ring
    }

    /// Feeds `seen`, the newest frame (its id above every earlier one's),
    /// without user input, and keeps it in the ring.
    pub fn push(&mut self, seen: Seen) -> Step {
        let step = self.engine.advance(&seen.frame.image);
        self.ring.push(seen);
        step
    }

    /// A click at (`x`, `y`) on frame `id`, then the tracker caught up to
    /// the newest frame. A catch-up frame that fails ends the catch-up (the
    /// tracker then waits for the next frame, as after any failure).
    pub fn click(&mut self, id: u64, x: f64, y: f64) -> Result<Clicked, ClickError> {
        self.check_inside(x, y)?;
        let seen = self.ring.get(id)?;
        let step = self
            .engine
            .annotate(&seen.frame.image, Annotation::Click { x, y })?;
        let click = self.engine.clicks();
        let target = match step.round {
            super::RoundOutcome::Started(b) | super::RoundOutcome::Held(b) => b,
            _ => {
                self.engine
                    .segmenter()
                    .click_boxes(&seen.frame.image, (x, y))
                    .map_err(|source| EngineError::Segment { x, y, source })?
                    .train
            }
        };
        let mut caught_up = 0;
        for later in self.ring.after(id)? {
            if self.engine.advance(&later.frame.image).error.is_some() {
                break;
            }
            caught_up += 1;
        }
        Ok(Clicked {
            step,
            target,
            caught_up,
            click,
        })
    }

    /// A negative click at (`x`, `y`) on frame `id`: the detection under
    /// it ([`LiveEngine::detection_at`]) trains as background. Returns the
    /// click and the detection's box.
    pub fn negative_click(&mut self, id: u64, x: f64, y: f64) -> Result<(UserClick, BBox), ClickError> {
        let (seen, region) = self.detection_at(id, x, y)?;
        let frame = seen.frame.image.clone();
        Ok((self.engine.reject(&frame, region)?, region))
    }

    /// Takes back the newest click ([`Engine::undo`]).
    pub fn undo(&mut self) -> Result<Undone, NothingToUndo> {
        self.engine.undo()
    }

    /// The detection a negative click at (`x`, `y`) on frame `id` names:
    /// the best-scored box containing the point, with the frame.
    pub fn detection_at(&self, id: u64, x: f64, y: f64) -> Result<(&Seen, BBox), ClickError> {
        self.check_inside(x, y)?;
        let seen = self.ring.get(id)?;
        let inside = |b: &BBox| (b.x..b.right()).contains(&x) && (b.y..b.bottom()).contains(&y);
        let found = seen.detections.iter().map(|d| d.bbox).find(inside);
        found
            .map(|b| (seen, b))
            .ok_or(ClickError::NoDetection { frame: id, x, y })
    }

    /// Refuses a point outside the stream's frames (all of one size) before
    /// the frame is looked up, so that bad input is named as such even when
    /// its frame has left the ring.
    fn check_inside(&self, x: f64, y: f64) -> Result<(), ClickError> {
        let Some(newest) = self.ring.newest_seen() else {
            return Ok(());
        };
        let (width, height) = newest.frame.image.dimensions();
        if (0.0..width as f64).contains(&x) && (0.0..height as f64).contains(&y) {
            Ok(())
        } else {
            Err(ClickError::OutsideFrame { x, y, width, height })
        }
    }

    /// The user says the tracker has lost the target.
    pub fn stop_tracking(&mut self) {
        self.engine.stop_tracking();
    }
}

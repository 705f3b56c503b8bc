//! The scripted user of the paper's Section V-B (and the contract's `track`
//! paragraph), driving the [`Engine`] frame by frame from the ground truth.
//!
//! One rule serves every strategy: when the engine waits and the target is
//! on the frame, the user annotates it (the ground-truth box for `bbox`, a
//! click at its centre otherwise). Without a tracker the engine always
//! waits, so `bbox` and `click` annotate every target frame. With one, the
//! user watches the tracker: a tracked box with IoU below
//! [`LOST_BELOW_IOU`] with the ground truth, or any tracked box on a frame
//! without the target, makes the user stop it, and the next target frame
//! gets a click. That frame's round has already run on the wrong box, as it
//! would in flight, where the user sees the error only after the frame went
//! by.

use super::Strategy;
use crate::engine::{Annotation, ClickSegmenter, Engine, EngineError, RoundRunner, State, Step};
use crate::geometry::BBox;
use crate::track::scripted_user::LOST_BELOW_IOU;
use crate::track::Tracker;
use image::RgbImage;
use std::sync::Arc;

/// What the user did on a frame, and what the engine made of it.
#[derive(Debug)]
pub struct UserStep {
    /// The user annotated the frame (the paper's `u_i = 1`).
    pub annotated: bool,
    /// The engine's answer.
    pub step: Step,
}

/// Feeds `frame`, whose ground truth is `truth`, to `engine` as the
/// scripted user of `strategy` would.
pub fn feed<S: ClickSegmenter, T: Tracker, R: RoundRunner>(
    strategy: Strategy,
    engine: &mut Engine<S, T, R>,
    frame: &Arc<RgbImage>,
    truth: Option<BBox>,
) -> Result<UserStep, EngineError> {
    match (engine.state(), truth) {
        (State::Waiting, Some(target)) => {
            let annotation = match strategy {
                Strategy::Bbox => Annotation::Box(target),
                Strategy::Click | Strategy::Track | Strategy::TrackReacquire | Strategy::TrackSelect => {
                    let (x, y) = target.center();
                    Annotation::Click { x, y }
                }
            };
            Ok(UserStep {
                annotated: true,
                step: fatal(engine.annotate(frame, annotation)?)?,
            })
        }
        _ => {
            let step = fatal(engine.advance(frame))?;
            if let Some(Ok(tracked)) = step.tracker {
                if truth.is_none_or(|target| tracked.iou(&target) < LOST_BELOW_IOU) {
                    engine.stop_tracking();
                }
            }
            Ok(UserStep {
                annotated: false,
                step,
            })
        }
    }
}

/// `step`, or the failure in it: in the benchmark a part that fails ends
/// the run, since its figures would no longer compare.
fn fatal(mut step: Step) -> Result<Step, EngineError> {
    match step.error.take() {
        Some(e) => Err(e),
        None => Ok(step),
    }
}

//! The ToOT engine: the training-event state machine of the paper's
//! Figure 4, as pure logic over frames and user input fed from outside (a
//! replayed sequence folder in `toot` and the tests, later a live source
//! and a network client in the edge server).
//!
//! ```text
//!             annotate: click -> segmenter box (or a drawn box)
//!                       -> tracker init -> training round
//!   +---------+  init ok   +----------+  advance: update ok -> click at the
//!   | Waiting | ---------> | Tracking |  tracked box's centre -> segmenter
//!   +---------+ <--------- +----------+  box -> training round
//!        advance: update fails, or the user stops tracking
//! ```
//!
//! Each frame is fed exactly once, either with the user's input on it
//! ([`Engine::annotate`]) or without ([`Engine::advance`]). Without a
//! tracker the engine stays `Waiting` and every training event comes from
//! the user (the paper's `bbox` and `click` strategies).
//!
//! Frame intake never waits for training. At most one round runs at a time;
//! a training event that finds the [`RoundRunner`] busy is dropped (and
//! counted in [`Counters::dropped`]) rather than queued, because a queued
//! frame would train late on a stale view while newer frames keep coming.
//! The tracker still sees every frame, so it keeps the target across the
//! dropped rounds; a tracked frame whose round would be dropped is not even
//! segmented. A user's annotation that arrives while a round runs still
//! starts the tracker, and its round waits in the runner's one slot for the
//! user's rounds when the runner has one ([`RoundRunner::hold_round`]: a
//! newer annotation replaces it), else it is dropped too.
//!
//! For a live stream, [`live::LiveEngine`] keeps a [`ring::FrameRing`] of
//! recent frames so that a click lands on the frame it was made on, and
//! [`background::Background`] trains on its own thread.
//!
//! Every user click, on the target ([`Engine::annotate`]) or on a wrong
//! detection ([`Engine::reject`]), gets a number from one sequence (1, 2,
//! ...), and every round belongs to one click: the click's own, or the
//! click that started the track it comes from. [`Engine::undo`] takes back
//! the newest of the last [`UNDO_DEPTH`] clicks: the engine stops that
//! click's track if it still runs, and the runner is told which click's
//! rounds to forget (the background runner also restores the weights from
//! before it, see [`background`]).
//!
//! Three [`Extensions`] beyond the paper can be switched on: re-acquiring a
//! lost target from the detector under training, skipping the rounds of
//! tracked frames the detector already gets right, and starting the tracker
//! from a click's tight box rather than from the enlarged box that trains.

pub mod background;
mod extensions;
pub mod live;
mod parts;
pub mod ring;

pub use extensions::{Extensions, Reacquire, SkipKnown};
pub use parts::{ClickBoxes, ClickSegmenter, RoundRunner};

use crate::geometry::BBox;
use crate::segment::SegmentError;
use crate::track::{TrackFailure, Tracker};
use image::RgbImage;
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::Arc;

/// How many of the newest user clicks [`Engine::undo`] can take back.
pub const UNDO_DEPTH: usize = 4;

/// What the user gave on a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Annotation {
    /// A click on the target, in frame pixels: the segmenter makes its box.
    Click {
        /// Column.
        x: f64,
        /// Row.
        y: f64,
    },
    /// A box drawn around the target (the paper's manual-box baseline).
    Box(BBox),
}

/// Whether the engine follows a target on its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// No target: training waits for the user.
    Waiting,
    /// The tracker holds the target: every frame it follows it on is a
    /// training event.
    Tracking,
}

/// What happened to the training event of a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RoundOutcome {
    /// The frame made no training event.
    NoEvent,
    /// A round started on the frame with this target box.
    Started(BBox),
    /// A user's round waits for the running one to end (see the module
    /// docs), with this target box.
    Held(BBox),
    /// A round was due but the runner was busy (see the module docs).
    Dropped,
    /// A round was due but the detector already finds the target
    /// ([`SkipKnown`]).
    Skipped,
}

/// The engine's answer for one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The tracker on this frame: on an annotation the box it was started
    /// from (or why it refused it), otherwise its update (or the box it
    /// was restarted on, see `reacquired`); `None` when no tracker ran.
    pub tracker: Option<Result<BBox, TrackFailure>>,
    /// The tracker failed on this frame and was restarted on the
    /// detector's box ([`Reacquire`]).
    pub reacquired: bool,
    /// The frame's training event.
    pub round: RoundOutcome,
}

impl Step {
    /// True when a round started on this frame.
    pub fn trained(&self) -> bool {
        matches!(self.round, RoundOutcome::Started(_))
    }
}

/// A user's click as the engine numbers it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UserClick {
    /// Its number: 1 for the first click of either kind, one more per click.
    pub number: u64,
    /// A negative click (a wrong detection), not a click on the target.
    pub negative: bool,
}

/// What [`Engine::undo`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Undone {
    /// The click taken back.
    pub click: UserClick,
    /// Whether its track was still running and has been stopped.
    pub stopped: bool,
}

/// [`Engine::undo`] found no click to take back: none was made, the last
/// [`UNDO_DEPTH`] are undone already, or only older ones are left.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("no click to undo")]
pub struct NothingToUndo;

/// Running totals, for status reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Frames fed, annotated or not.
    pub frames: u64,
    /// User annotations (the paper's `u_i = 1`).
    pub annotations: u64,
    /// Rounds started.
    pub rounds: u64,
    /// Training events dropped because a round was running.
    pub dropped: u64,
    /// User annotations whose round waits for the running one
    /// ([`RoundOutcome::Held`]).
    pub held: u64,
    /// Training events skipped because the detector already found the
    /// target ([`SkipKnown`]).
    pub skipped: u64,
    /// Tracker failures recovered from the detector ([`Reacquire`]).
    pub reacquired: u64,
    /// Negative clicks ([`Engine::reject`]).
    pub negatives: u64,
    /// Clicks taken back ([`Engine::undo`]).
    pub undone: u64,
}

/// Why the engine could not handle a frame. A click the segmenter refuses
/// changes nothing; when a round (or a tracked frame's segmentation) fails,
/// the frame still counts and the tracker keeps, or has just taken, the
/// target.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The segmenter refused a click.
    #[error("segmenting the click at ({x:.1}, {y:.1}): {source}")]
    Segment {
        /// Click column.
        x: f64,
        /// Click row.
        y: f64,
        /// The segmenter's error.
        #[source]
        source: SegmentError,
    },
    /// The round runner failed.
    #[error("training round: {0}")]
    Round(#[source] candle_core::Error),
    /// The detector under training failed on the frame.
    #[error("detecting on the frame: {0}")]
    Detect(#[source] candle_core::Error),
}

/// The state machine over a segmenter `S`, an optional tracker `T` and a
/// round runner `R` (see the [module docs](self)).
pub struct Engine<S, T, R> {
    segmenter: S,
    tracker: Option<T>,
    runner: R,
    extensions: Extensions,
    state: State,
    /// The target's last box, annotated or tracked: where re-acquisition
    /// looks.
    last: Option<BBox>,
    /// The click whose track the tracked rounds belong to.
    track_of: u64,
    /// The newest clicks that can be undone, oldest first.
    undoable: VecDeque<UserClick>,
    counters: Counters,
}

impl<S: ClickSegmenter, T: Tracker, R: RoundRunner> Engine<S, T, R> {
    /// An engine, `Waiting`; without `tracker` it never leaves that state.
    pub fn new(segmenter: S, tracker: Option<T>, runner: R) -> Self {
        Self::with_extensions(segmenter, tracker, runner, Extensions::default())
    }

    /// [`Engine::new`] with `extensions` switched on.
    pub fn with_extensions(segmenter: S, tracker: Option<T>, runner: R, extensions: Extensions) -> Self {
        Self {
            segmenter,
            tracker,
            runner,
            extensions,
            state: State::Waiting,
            last: None,
            track_of: 0,
            undoable: VecDeque::with_capacity(UNDO_DEPTH),
            counters: Counters::default(),
        }
    }

    /// Whether a target is being followed.
    pub fn state(&self) -> State {
        self.state
    }

    /// The running totals.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// User clicks so far, of either kind: the newest one's number.
    pub fn clicks(&self) -> u64 {
        self.counters.annotations + self.counters.negatives
    }

    /// The round runner (the trainer, to evaluate or save it).
    pub fn runner(&self) -> &R {
        &self.runner
    }

    /// The segmenter.
    pub fn segmenter(&self) -> &S {
        &self.segmenter
    }

    /// Gives the round runner back (the trainer, when the engine is done).
    pub fn into_runner(self) -> R {
        self.runner
    }

    /// `frame` with the user's `annotation` on it: the target's box (from
    /// the segmenter for a click), the tracker started on it (on the
    /// click's tight box with [`Extensions::tight_start`]), and a round on
    /// it.
    pub fn annotate(&mut self, frame: &Arc<RgbImage>, annotation: Annotation) -> Result<Step, EngineError> {
        let (target, start) = match annotation {
            Annotation::Click { x, y } => {
                let boxes = self.segment(frame, (x, y))?;
                let start = if self.extensions.tight_start {
                    boxes.track
                } else {
                    boxes.train
                };
                (boxes.train, start)
            }
            Annotation::Box(target) => (target, target),
        };
        self.counters.frames += 1;
        self.counters.annotations += 1;
        let click = self.new_click(false);
        self.track_of = click;
        self.last = Some(start);
        let tracker = self
            .tracker
            .as_mut()
            .map(|t| t.init(frame, start).map(|()| start));
        self.state = match tracker {
            Some(Ok(_)) => State::Tracking,
            _ => State::Waiting,
        };
        let idle = self.runner.is_idle();
        let round = if self
            .runner
            .hold_round(frame, target, click)
            .map_err(EngineError::Round)?
        {
            if idle {
                self.counters.rounds += 1;
                RoundOutcome::Started(target)
            } else {
                self.counters.held += 1;
                RoundOutcome::Held(target)
            }
        } else if idle {
            self.start_round(frame, target, click)?
        } else {
            self.drop_event()
        };
        Ok(Step {
            tracker,
            reacquired: false,
            round,
        })
    }

    /// `frame` without user input: while tracking, the tracker follows the
    /// target and, where it holds it, the centre of its box (of the part in
    /// the frame) is a new click, segmented and trained on.
    pub fn advance(&mut self, frame: &Arc<RgbImage>) -> Result<Step, EngineError> {
        self.counters.frames += 1;
        let idle = Step {
            tracker: None,
            reacquired: false,
            round: RoundOutcome::NoEvent,
        };
        let (State::Tracking, Some(tracker)) = (self.state, self.tracker.as_mut()) else {
            return Ok(idle);
        };
        let (w, h) = (frame.width() as f64, frame.height() as f64);
        let update = tracker.update(frame);
        let visible = update.and_then(|b| b.clip(w, h).ok_or(TrackFailure::LeftFrame));
        let (tracked, visible, reacquired) = match visible {
            Ok(visible) => (update, visible, false),
            Err(failure) => match self.reacquire(frame)? {
                Some(found) => (Ok(found), found, true),
                None => {
                    self.state = State::Waiting;
                    return Ok(Step {
                        tracker: Some(Err(failure)),
                        ..idle
                    });
                }
            },
        };
        self.last = Some(visible);
        let round = if self.runner.is_idle() {
            let target = self.segment(frame, visible.center())?.train;
            if self.known(frame, target)? {
                self.counters.skipped += 1;
                RoundOutcome::Skipped
            } else {
                self.start_round(frame, target, self.track_of)?
            }
        } else {
            self.drop_event()
        };
        Ok(Step {
            tracker: Some(tracked),
            reacquired,
            round,
        })
    }

    /// With [`Reacquire`] on: the detector's box for the target lost on
    /// `frame`, with the tracker restarted on it.
    fn reacquire(&mut self, frame: &RgbImage) -> Result<Option<BBox>, EngineError> {
        let (Some(rule), Some(last), Some(tracker)) =
            (self.extensions.reacquire, self.last, self.tracker.as_mut())
        else {
            return Ok(None);
        };
        let detections = self.runner.detect(frame).map_err(EngineError::Detect)?;
        let Some(found) = rule.pick(&detections, last) else {
            return Ok(None);
        };
        if tracker.init(frame, found).is_err() {
            return Ok(None);
        }
        self.counters.reacquired += 1;
        Ok(Some(found))
    }

    /// With [`SkipKnown`] on: whether the detector already finds `target`.
    fn known(&self, frame: &RgbImage, target: BBox) -> Result<bool, EngineError> {
        let Some(rule) = self.extensions.skip_known else {
            return Ok(false);
        };
        let detections = self.runner.detect(frame).map_err(EngineError::Detect)?;
        Ok(rule.known(&detections, target))
    }

    /// The user says the tracker has lost the target: back to `Waiting`
    /// until the next annotation.
    pub fn stop_tracking(&mut self) {
        self.state = State::Waiting;
    }

    /// A negative click: what the detector finds in `region` of `frame` is
    /// wrong, and a round trains it as background. Returns the click.
    pub fn reject(&mut self, frame: &Arc<RgbImage>, region: BBox) -> Result<UserClick, EngineError> {
        let number = self.clicks() + 1;
        self.runner
            .unlearn(frame, region, number)
            .map_err(EngineError::Round)?;
        self.counters.negatives += 1;
        self.new_click(true);
        Ok(UserClick {
            number,
            negative: true,
        })
    }

    /// Takes back the newest user click not yet undone (of the last
    /// [`UNDO_DEPTH`]): its track stops if it still runs, and the runner
    /// forgets the click's rounds ([`RoundRunner::forget`]).
    pub fn undo(&mut self) -> Result<Undone, NothingToUndo> {
        let click = self.undoable.pop_back().ok_or(NothingToUndo)?;
        let stopped = !click.negative && self.track_of == click.number && self.state == State::Tracking;
        if stopped {
            self.state = State::Waiting;
        }
        self.runner.forget(click.number);
        self.counters.undone += 1;
        Ok(Undone { click, stopped })
    }

    /// Numbers a click just counted and keeps it for [`Engine::undo`].
    fn new_click(&mut self, negative: bool) -> u64 {
        let number = self.clicks();
        if self.undoable.len() == UNDO_DEPTH {
            self.undoable.pop_front();
        }
        self.undoable.push_back(UserClick { number, negative });
        number
    }

    fn segment(&self, frame: &RgbImage, (x, y): (f64, f64)) -> Result<ClickBoxes, EngineError> {
        self.segmenter
            .click_boxes(frame, (x, y))
            .map_err(|source| EngineError::Segment { x, y, source })
    }

    fn start_round(
        &mut self,
        frame: &Arc<RgbImage>,
        target: BBox,
        click: u64,
    ) -> Result<RoundOutcome, EngineError> {
        self.runner
            .start_round(frame, target, click)
            .map_err(EngineError::Round)?;
        self.counters.rounds += 1;
        Ok(RoundOutcome::Started(target))
    }

    fn drop_event(&mut self) -> RoundOutcome {
        self.counters.dropped += 1;
        RoundOutcome::Dropped
    }
}

#[cfg(test)]
mod tests;

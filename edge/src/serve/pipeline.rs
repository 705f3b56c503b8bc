//! The live pipeline's threads:
//!
//! ```text
//! capture --[1 frame, drop oldest]--> detector (latest published weights)
//!   --[a few frames, drop oldest; clicks: bounded, refused when full]-->
//!   engine (segmenter, tracker, ring) --broadcast of Arc<Update>--> subscribers
//!                 |             \--frame + overlay--> VideoHub (WebRTC viewers)
//!                 \--rounds--> training worker (own pool) --weights--> detector
//! ```
//!
//! Each stage is a std thread; none runs on the async executor. Every queue
//! is bounded and every drop is counted ([`PipelineCounters`]); a
//! subscriber that falls behind the broadcast skips the oldest updates
//! (counted by the service as `lagged`). The engine thread hands each frame
//! to the [`VideoHub`] where it sends its update, so a WebRTC viewer and a
//! subscriber see the same frame under the same id; the hub never blocks
//! (its queue drops the oldest frame and counts it).

use super::inbox::{Inbox, Item, Refused};
use crate::detect::ScoredBox;
use crate::engine::background::{Background, TrainingHandle};
use crate::engine::live::{ClickError, Clicked, LiveEngine};
use crate::engine::ring::Seen;
use crate::engine::{Counters, Engine, NothingToUndo, State, Undone, UserClick};
use crate::geometry::BBox;
use crate::segment::Segmenter;
use crate::source::{Frame, FrameSource};
use crate::stream::{Overlay, OverlayDetection, OverlayTracker, PixelBox, VideoHub};
use crate::track::{MedianFlow, TrackFailure};
use crate::train::Published;
use std::convert::Infallible;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::SystemTime;
use tokio::sync::{broadcast, oneshot, watch};

/// Detections kept per frame (best first): what a viewer draws.
pub const MAX_DETECTIONS: usize = 20;
/// Detections scored below this are left out of the video overlay (the
/// gRPC updates keep them all).
pub const DISPLAY_SCORE: f64 = 0.3;

/// Detected frames queued for the engine before the oldest is dropped.
const ENGINE_FRAMES: usize = 4;
/// Commands queued for the engine before new ones are refused.
const ENGINE_COMMANDS: usize = 16;
/// Updates a subscriber may fall behind before it skips the oldest.
pub const BROADCAST_UPDATES: usize = 16;

/// One frame as the engine handled it: what a subscriber receives.
#[derive(Clone, Debug)]
pub struct Update {
    /// The frame and the detector's boxes on it.
    pub seen: Seen,
    /// The model version that detected them.
    pub version: u64,
    /// The tracker on the frame (`None` when it did not run).
    pub tracker: Option<Result<BBox, TrackFailure>>,
    /// The engine after the frame.
    pub state: State,
    /// Whether the frame started a round.
    pub trained: bool,
    /// The engine's totals after the frame.
    pub engine: Counters,
}

/// The engine's state between frames, for status requests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Snapshot {
    /// The engine's totals.
    pub engine: Counters,
    /// Whether it tracks.
    pub state: Option<State>,
    /// The oldest and newest frame ids in the ring.
    pub ring: Option<(u64, u64)>,
}

/// Counters of the pipeline's own drops and failures.
#[derive(Debug, Default)]
pub struct PipelineCounters {
    /// Frames captured.
    pub captured: AtomicU64,
    /// Frames the detector failed on (they go on without boxes).
    pub detect_errors: AtomicU64,
    /// Frames the engine failed on.
    pub engine_errors: AtomicU64,
    /// Tracker failures.
    pub tracker_failures: AtomicU64,
}

/// What the engine thread is asked to do.
pub enum Command {
    /// A click on a frame.
    Click {
        /// The frame's id.
        frame: u64,
        /// Column.
        x: f64,
        /// Row.
        y: f64,
        /// Where the answer goes.
        reply: oneshot::Sender<Result<Clicked, ClickError>>,
    },
    /// "This detection is wrong": the detection under the point trains as
    /// background in a round on its frame; answers with the click and the
    /// detection's box.
    NegativeClick {
        /// The frame's id.
        frame: u64,
        /// Column.
        x: f64,
        /// Row.
        y: f64,
        /// Where the answer goes.
        reply: oneshot::Sender<Result<(UserClick, BBox), ClickError>>,
    },
    /// The user says the tracker lost the target.
    StopTracking(oneshot::Sender<State>),
    /// Take back the newest click ([`crate::engine::Engine::undo`]);
    /// answers with it and the engine's state after.
    Undo(oneshot::Sender<Result<(Undone, State), NothingToUndo>>),
}

/// A frame with the detector's boxes, for the engine.
struct Detected {
    seen: Seen,
    version: u64,
}

/// The running pipeline. Dropping it stops every thread (after the
/// current frame and round).
pub struct Pipeline {
    stop: Arc<AtomicBool>,
    to_detector: Arc<Inbox<Frame, Infallible>>,
    to_engine: Arc<Inbox<Detected, Command>>,
    training: TrainingHandle,
    updates: broadcast::Sender<Arc<Update>>,
    snapshot: watch::Receiver<Snapshot>,
    counters: Arc<PipelineCounters>,
    video: VideoHub,
    threads: Vec<JoinHandle<()>>,
}

/// The pipeline's parts, as loaded by the caller.
pub struct Parts {
    /// Where frames come from.
    pub source: Box<dyn FrameSource>,
    /// The click segmenter.
    pub segmenter: Segmenter,
    /// The training runner (its worker already started).
    pub runner: Background,
    /// Frames kept for clicks on past frames.
    pub ring: usize,
    /// The WebRTC stream every frame goes to with its overlay.
    pub video: VideoHub,
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new().name(name.into()).spawn(f)
}

impl Pipeline {
    /// Starts the threads on `parts`.
    pub fn start(parts: Parts) -> std::io::Result<Self> {
        let Parts {
            mut source,
            segmenter,
            runner,
            ring,
            video,
        } = parts;
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(PipelineCounters::default());
        let to_detector = Arc::new(Inbox::<Frame, Infallible>::new(1, 1));
        let to_engine = Arc::new(Inbox::new(ENGINE_FRAMES, ENGINE_COMMANDS));
        let training = runner.handle();
        let (updates, _) = broadcast::channel(BROADCAST_UPDATES);
        let (snapshot_tx, snapshot) = watch::channel(Snapshot::default());
        let mut threads = Vec::new();

        let (stop_c, out, count) = (stop.clone(), to_detector.clone(), counters.clone());
        threads.push(spawn("capture", move || {
            let mut id = 0;
            while !stop_c.load(Ordering::Relaxed) {
                match source.next_image() {
                    Ok(Some(image)) => {
                        let timestamp = SystemTime::now();
                        out.push_frame(Frame { id, timestamp, image });
                        count.captured.fetch_add(1, Ordering::Relaxed);
                        id += 1;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("serve: the source failed, no more frames: {e}");
                        break;
                    }
                }
            }
        })?);

        let (input, out, count) = (to_detector.clone(), to_engine.clone(), counters.clone());
        let published: Arc<Published> = training.published().clone();
        threads.push(spawn("detector", move || {
            while let Some(Item::Frame(frame)) = input.pop() {
                let (version, detector) = published.latest_versioned();
                let detections = detector.detect(&frame.image).unwrap_or_else(|e| {
                    if count.detect_errors.fetch_add(1, Ordering::Relaxed) == 0 {
                        eprintln!("serve: detection failed (reported once): {e}");
                    }
                    Vec::new()
                });
                let detections: Vec<ScoredBox> = detections.into_iter().take(MAX_DETECTIONS).collect();
                let seen = Seen {
                    frame,
                    detections: Arc::new(detections),
                };
                out.push_frame(Detected { seen, version });
            }
        })?);

        let engine = Engine::new(segmenter, Some(MedianFlow::new(Default::default())), runner);
        let mut live = LiveEngine::new(engine, ring);
        let (input, sender, count) = (to_engine.clone(), updates.clone(), counters.clone());
        let hub = video.clone();
        threads.push(spawn("engine", move || {
            while let Some(item) = input.pop() {
                match item {
                    Item::Frame(Detected { seen, version }) => {
                        let update = step(&mut live, seen, version, &count);
                        let frame = &update.seen.frame;
                        hub.publish(frame.id, frame.timestamp, frame.image.clone(), overlay(&update));
                        // No subscriber is not an error.
                        let _ = sender.send(Arc::new(update));
                    }
                    Item::Command(Command::Click { frame, x, y, reply }) => {
                        let _ = reply.send(live.click(frame, x, y));
                    }
                    Item::Command(Command::NegativeClick { frame, x, y, reply }) => {
                        let _ = reply.send(live.negative_click(frame, x, y));
                    }
                    Item::Command(Command::Undo(reply)) => {
                        let _ = reply.send(live.undo().map(|undone| (undone, live.engine().state())));
                    }
                    Item::Command(Command::StopTracking(reply)) => {
                        live.stop_tracking();
                        let _ = reply.send(live.engine().state());
                    }
                }
                let ring = live.ring();
                snapshot_tx.send_replace(Snapshot {
                    engine: live.engine().counters(),
                    state: Some(live.engine().state()),
                    ring: ring.oldest().zip(ring.newest()),
                });
            }
            // Dropping `live` here stops the training worker.
        })?);

        Ok(Self {
            stop,
            to_detector,
            to_engine,
            training,
            updates,
            snapshot,
            counters,
            video,
            threads,
        })
    }

    /// The WebRTC stream of the frames.
    pub fn video(&self) -> &VideoHub {
        &self.video
    }

    /// Asks the engine thread to do `command`.
    pub fn command(&self, command: Command) -> Result<(), Refused> {
        self.to_engine.push_command(command)
    }

    /// A new subscription to every update from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<Update>> {
        self.updates.subscribe()
    }

    /// The engine's state after its last frame or command.
    pub fn snapshot(&self) -> Snapshot {
        *self.snapshot.borrow()
    }

    /// The training worker.
    pub fn training(&self) -> &TrainingHandle {
        &self.training
    }

    /// The pipeline's counters.
    pub fn counters(&self) -> &PipelineCounters {
        &self.counters
    }

    /// Frames dropped before the detector and before the engine.
    pub fn dropped(&self) -> (u64, u64) {
        (self.to_detector.dropped(), self.to_engine.dropped())
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.to_detector.close();
        self.to_engine.close();
        for thread in self.threads.drain(..) {
            // A stage that panicked has already reported it on stderr.
            let _ = thread.join();
        }
    }
}

/// The engine on the newest frame, as an update.
fn step(
    live: &mut LiveEngine<Segmenter, MedianFlow, Background>,
    seen: Seen,
    version: u64,
    count: &PipelineCounters,
) -> Update {
    let result = live.push(seen.clone());
    let step = result.unwrap_or_else(|e| {
        if count.engine_errors.fetch_add(1, Ordering::Relaxed) == 0 {
            eprintln!(
                "serve: the engine failed on frame {} (reported once): {e}",
                seen.frame.id
            );
        }
        crate::engine::Step {
            tracker: None,
            reacquired: false,
            round: crate::engine::RoundOutcome::NoEvent,
        }
    });
    if matches!(step.tracker, Some(Err(_))) {
        count.tracker_failures.fetch_add(1, Ordering::Relaxed);
    }
    Update {
        seen,
        version,
        tracker: step.tracker,
        state: live.engine().state(),
        trained: step.trained(),
        engine: live.engine().counters(),
    }
}

/// What a viewer draws on the update's frame: the detections scored at
/// least [`DISPLAY_SCORE`], the tracker's box and the engine's state.
fn overlay(update: &Update) -> Overlay {
    let pixels = |b: BBox| PixelBox {
        x: b.x as f32,
        y: b.y as f32,
        w: b.w as f32,
        h: b.h as f32,
    };
    let state = match update.state {
        State::Waiting => "waiting",
        State::Tracking => "tracking",
    };
    Overlay {
        detections: update
            .seen
            .detections
            .iter()
            .filter(|d| d.score >= DISPLAY_SCORE)
            .map(|d| OverlayDetection {
                bbox: pixels(d.bbox),
                score: d.score as f32,
            })
            .collect(),
        tracker: Some(OverlayTracker {
            state: state.into(),
            bbox: update
                .tracker
                .as_ref()
                .and_then(|t| t.as_ref().ok())
                .map(|&b| pixels(b)),
        }),
    }
}

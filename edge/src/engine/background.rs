//! Training off the frame path: a [`Background`] runner hands each round to
//! a worker thread that owns the [`Trainer`] and its own rayon pool, and
//! returns at once. After each round the worker publishes the new weights
//! ([`Published`]), which the detector takes at its next frame, and reports
//! the round ([`RoundReport`]).
//!
//! The worker holds two slots: one for a tracked frame's round (the engine
//! only offers one while the runner is idle, so a tracked event that finds
//! it busy is dropped and counted by the engine) and one for the user's
//! rounds, which waits for the running round (a newer user round replaces
//! the waiting one, counted in [`TrainingCounters::replaced`]). The user's
//! slot goes first; a negative click ([`RoundRunner::unlearn`]) takes it
//! too. Pausing stops new rounds; the user's slot still fills.
//!
//! Undo: before the first round of each new user click the worker keeps a
//! copy of the trainer's state ([`Rewind`], the last
//! [`UNDO_DEPTH`](super::UNDO_DEPTH)), so that forgetting a click
//! ([`RoundRunner::forget`]) drops its waiting rounds at once and, next
//! thing on the worker, goes back to the state before it and publishes it
//! as a new model version ([`TrainingHandle::settled`] answers with it).
//! A reset or a load starts that history afresh.

use super::RoundRunner;
use crate::detect::ScoredBox;
use crate::geometry::BBox;
use crate::train::{Published, Rewind, Trainer};
use image::RgbImage;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A finished round.
#[derive(Clone, Debug, PartialEq)]
pub struct RoundReport {
    /// Rounds the trainer has run, this one included.
    pub round: u64,
    /// The loss before the round's step; `None` when it failed.
    pub loss: Option<f32>,
    /// The model version it published (the previous one when it failed).
    pub version: u64,
    /// How long the round and its publication took.
    pub duration: Duration,
    /// Why it failed, if it did.
    pub error: Option<String>,
    /// Whether a user's action made the round.
    pub clicked: bool,
}

/// The worker's running totals.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrainingCounters {
    /// Rounds handed to the worker.
    pub started: u64,
    /// Rounds finished, failed ones included.
    pub finished: u64,
    /// Rounds that failed.
    pub failed: u64,
    /// Waiting user rounds replaced by a newer one.
    pub replaced: u64,
}

/// Why a command to the worker failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainingError {
    /// The worker has stopped (the server is shutting down).
    #[error("the training worker has stopped")]
    Stopped,
    /// A tensor operation failed (building the trainer, copying weights).
    #[error(transparent)]
    Tensor(#[from] candle_core::Error),
}

/// Makes a fresh trainer on the starting weights (for [`TrainingHandle::reset`]).
pub type FreshTrainer = Box<dyn Fn() -> candle_core::Result<Trainer> + Send>;

/// What a round trains.
#[derive(Clone, Copy)]
enum Lesson {
    /// The target is at this box ([`Trainer::round`]).
    Object(BBox),
    /// What the detector finds in this region is wrong
    /// ([`Trainer::negative_round`]).
    Background(BBox),
}

/// A round to run.
struct Job {
    frame: Arc<RgbImage>,
    lesson: Lesson,
    clicked: bool,
    /// The user click it belongs to.
    click: u64,
}

type Reply<T> = tokio::sync::oneshot::Sender<Result<T, TrainingError>>;

/// What the worker does between rounds.
enum Command {
    /// Back to the starting weights with a fresh optimizer.
    Reset(Reply<u64>),
    /// Replace the weights (already checked to fit) with a fresh optimizer.
    Load(HashMap<String, candle_core::Tensor>, Reply<u64>),
    /// A copy of the published weights and the rounds behind them.
    Weights(Reply<(HashMap<String, candle_core::Tensor>, u64)>),
    /// Back to the state before this click, if one is kept.
    Rewind(u64),
    /// The version published once every earlier command is done (or why
    /// the last rewind failed).
    Settled(Reply<u64>),
}

#[derive(Default)]
struct Queue {
    user: Option<Job>,
    tracked: Option<Job>,
    commands: VecDeque<Command>,
    running: bool,
    paused: bool,
    closed: bool,
    counters: TrainingCounters,
}

struct Shared {
    queue: Mutex<Queue>,
    wake: Condvar,
    published: Arc<Published>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Queue> {
        // The queue's fields stay consistent at every await point of a panic.
        self.queue.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The engine's round runner for a live stream (see the [module docs](self)).
/// Dropping it stops the worker after its current round.
pub struct Background {
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
}

/// Controls the worker from other threads: pause, reset, weights in and out.
#[derive(Clone)]
pub struct TrainingHandle {
    shared: Arc<Shared>,
}

impl Background {
    /// Starts the worker on `trainer` with a pool of `threads` threads; it
    /// publishes into `published` and calls `on_round` after every round.
    pub fn spawn(
        trainer: Trainer,
        fresh: FreshTrainer,
        threads: usize,
        published: Arc<Published>,
        on_round: impl Fn(RoundReport) + Send + 'static,
    ) -> std::io::Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(|i| format!("train-{i}"))
            .build()
            .map_err(std::io::Error::other)?;
        let shared = Arc::new(Shared {
            queue: Mutex::default(),
            wake: Condvar::new(),
            published,
        });
        let worker = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("trainer".into())
                .spawn(move || work(&shared, trainer, &fresh, &pool, &on_round))?
        };
        Ok(Self {
            shared,
            worker: Some(worker),
        })
    }

    /// A handle for other threads.
    pub fn handle(&self) -> TrainingHandle {
        TrainingHandle {
            shared: self.shared.clone(),
        }
    }

    fn submit(&self, job: Job) {
        let mut queue = self.shared.lock();
        let slot = if job.clicked {
            &mut queue.user
        } else {
            &mut queue.tracked
        };
        let replaced = slot.replace(job).is_some();
        queue.counters.started += u64::from(!replaced);
        queue.counters.replaced += u64::from(replaced);
        self.shared.wake.notify_all();
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.wake.notify_all();
        if let Some(worker) = self.worker.take() {
            // A worker that panicked has nothing left to clean up.
            let _ = worker.join();
        }
    }
}

impl RoundRunner for Background {
    fn is_idle(&self) -> bool {
        let q = self.shared.lock();
        !q.running && !q.paused && q.user.is_none() && q.tracked.is_none() && q.commands.is_empty()
    }

    fn start_round(&mut self, frame: &Arc<RgbImage>, target: BBox, click: u64) -> candle_core::Result<()> {
        self.submit(Job {
            frame: frame.clone(),
            lesson: Lesson::Object(target),
            clicked: false,
            click,
        });
        Ok(())
    }

    fn hold_round(&mut self, frame: &Arc<RgbImage>, target: BBox, click: u64) -> candle_core::Result<bool> {
        self.submit(Job {
            frame: frame.clone(),
            lesson: Lesson::Object(target),
            clicked: true,
            click,
        });
        Ok(true)
    }

    fn unlearn(&mut self, frame: &Arc<RgbImage>, region: BBox, click: u64) -> candle_core::Result<()> {
        self.submit(Job {
            frame: frame.clone(),
            lesson: Lesson::Background(region),
            clicked: true,
            click,
        });
        Ok(())
    }

    fn forget(&mut self, click: u64) {
        let mut queue = self.shared.lock();
        let q = &mut *queue;
        for slot in [&mut q.user, &mut q.tracked] {
            if slot.as_ref().is_some_and(|job| job.click >= click) {
                *slot = None;
                q.counters.started -= 1;
            }
        }
        if !q.closed {
            q.commands.push_back(Command::Rewind(click));
        }
        self.shared.wake.notify_all();
    }

    fn detect(&self, frame: &RgbImage) -> candle_core::Result<Vec<ScoredBox>> {
        self.shared.published.latest().detect(frame)
    }
}

impl TrainingHandle {
    /// The worker's totals.
    pub fn counters(&self) -> TrainingCounters {
        self.shared.lock().counters
    }

    /// Whether rounds are paused.
    pub fn paused(&self) -> bool {
        self.shared.lock().paused
    }

    /// Pauses (`true`) or resumes rounds; a round running finishes.
    pub fn set_paused(&self, paused: bool) {
        self.shared.lock().paused = paused;
        self.shared.wake.notify_all();
    }

    /// The slot the worker publishes into.
    pub fn published(&self) -> &Arc<Published> {
        &self.shared.published
    }

    fn command<T>(
        &self,
        make: impl FnOnce(Reply<T>) -> Command,
    ) -> tokio::sync::oneshot::Receiver<Result<T, TrainingError>> {
        let (reply, answer) = tokio::sync::oneshot::channel();
        let mut queue = self.shared.lock();
        if !queue.closed {
            queue.commands.push_back(make(reply));
            self.shared.wake.notify_all();
        }
        // When closed, the reply is dropped: the receiver reports it.
        answer
    }

    /// Goes back to the starting weights with a fresh optimizer, after the
    /// running round; answers with the version published.
    pub async fn reset(&self) -> Result<u64, TrainingError> {
        answer(self.command(Command::Reset)).await
    }

    /// Trains on from `weights` (which must fit the trainer: check them
    /// first) with a fresh optimizer; answers with the version published.
    pub async fn load(&self, weights: HashMap<String, candle_core::Tensor>) -> Result<u64, TrainingError> {
        answer(self.command(|reply| Command::Load(weights, reply))).await
    }

    /// The version published once the worker has done every command given
    /// before this one (a rewind after [`RoundRunner::forget`] included);
    /// an error when that rewind failed.
    pub async fn settled(&self) -> Result<u64, TrainingError> {
        answer(self.command(Command::Settled)).await
    }

    /// A copy of the published weights and the rounds behind them.
    pub async fn weights(&self) -> Result<(HashMap<String, candle_core::Tensor>, u64), TrainingError> {
        answer(self.command(Command::Weights)).await
    }
}

async fn answer<T>(rx: tokio::sync::oneshot::Receiver<Result<T, TrainingError>>) -> Result<T, TrainingError> {
    rx.await.unwrap_or(Err(TrainingError::Stopped))
}

/// What the worker takes next.
enum Next {
    Command(Command),
    Round(Job),
}

/// The next thing to do, waiting for it; `None` once closed.
fn next(shared: &Shared) -> Option<Next> {
    let mut q = shared.lock();
    loop {
        if q.closed {
            return None;
        }
        if let Some(command) = q.commands.pop_front() {
            return Some(Next::Command(command));
        }
        if !q.paused {
            if let Some(job) = q.user.take().or_else(|| q.tracked.take()) {
                q.running = true;
                return Some(Next::Round(job));
            }
        }
        q = shared.wake.wait(q).unwrap_or_else(|e| e.into_inner());
    }
}

fn work(
    shared: &Shared,
    mut trainer: Trainer,
    fresh: &FreshTrainer,
    pool: &rayon::ThreadPool,
    on_round: &dyn Fn(RoundReport),
) {
    // The states before the last user clicks' first rounds, oldest first.
    let mut points: VecDeque<(u64, Rewind)> = VecDeque::with_capacity(super::UNDO_DEPTH);
    let mut failed_rewind = None;
    while let Some(next) = next(shared) {
        match next {
            Next::Round(job) => {
                let began = Instant::now();
                let round = pool.install(|| -> candle_core::Result<(f32, u64)> {
                    if job.click > points.back().map_or(0, |p| p.0) {
                        if points.len() == super::UNDO_DEPTH {
                            points.pop_front();
                        }
                        points.push_back((job.click, trainer.rewind_point()?));
                    }
                    let loss = match job.lesson {
                        Lesson::Object(target) => trainer.round(&job.frame, target)?,
                        Lesson::Background(region) => trainer.negative_round(&job.frame, region, None)?,
                    };
                    Ok((loss, shared.published.publish(trainer.snapshot()?)))
                });
                let report = RoundReport {
                    round: trainer.rounds(),
                    loss: round.as_ref().ok().map(|r| r.0),
                    version: round
                        .as_ref()
                        .map_or_else(|_| shared.published.version(), |r| r.1),
                    duration: began.elapsed(),
                    error: round.err().map(|e| e.to_string()),
                    clicked: job.clicked,
                };
                {
                    let mut q = shared.lock();
                    q.running = false;
                    q.counters.finished += 1;
                    q.counters.failed += u64::from(report.error.is_some());
                }
                on_round(report);
            }
            Next::Command(Command::Reset(reply)) => {
                points.clear();
                let _ = reply.send(replace(shared, &mut trainer, pool, fresh()));
            }
            Next::Command(Command::Load(weights, reply)) => {
                let loaded = fresh().and_then(|mut t| {
                    t.set_weights(&weights)
                        .map(|()| t)
                        .map_err(candle_core::Error::wrap)
                });
                if loaded.is_ok() {
                    points.clear();
                }
                let _ = reply.send(replace(shared, &mut trainer, pool, loaded));
            }
            Next::Command(Command::Rewind(click)) => {
                // The first state kept from `click` on is the one before it.
                let first = points.iter().position(|p| p.0 >= click);
                if let Some((_, point)) = first.and_then(|i| {
                    let point = points.remove(i);
                    points.truncate(i);
                    point
                }) {
                    let rewound = pool.install(|| -> candle_core::Result<u64> {
                        trainer.rewind(&point)?;
                        Ok(shared.published.publish(trainer.snapshot()?))
                    });
                    failed_rewind = rewound.err().map(TrainingError::from);
                }
            }
            Next::Command(Command::Settled(reply)) => {
                let _ = reply.send(
                    failed_rewind
                        .take()
                        .map_or_else(|| Ok(shared.published.version()), Err),
                );
            }
            Next::Command(Command::Weights(reply)) => {
                let weights = trainer.published_weights().map(|w| (w, trainer.rounds()));
                let _ = reply.send(weights.map_err(TrainingError::from));
            }
        }
    }
}

/// Makes `next` the trainer and publishes it, unless it could not be built.
fn replace(
    shared: &Shared,
    trainer: &mut Trainer,
    pool: &rayon::ThreadPool,
    next: candle_core::Result<Trainer>,
) -> Result<u64, TrainingError> {
    let next = next?;
    let snapshot = pool.install(|| next.snapshot())?;
    *trainer = next;
    Ok(shared.published.publish(snapshot))
}

//! The live edge server: the [pipeline] from a frame source through the
//! detector and the engine to subscribers, training on its own worker, and
//! the gRPC [service] (`clickbait.v1.Edge`, with reflection) in front of it.
//!
//! - [`pipeline`]: the capture, detector and engine threads and their queues;
//! - [`inbox`]: the bounded two-lane queue in front of a thread;
//! - [`service`]: the tonic service, one handler per RPC;
//! - [`auth`]: the bearer token and the loopback-only rule without one;
//! - [`transfer`]: the checkpoint file clients download and upload;
//! - [`evaluate`]: AP on a test folder of each new model (`serve --test`);
//! - [`error`]: [`ServeError`] and its mapping onto gRPC status codes.
//!
//! One shutdown signal ([`Shutdown`]) ends the server, every stream and then
//! the threads (dropping the [`EdgeState`] stops the pipeline).

pub mod auth;
pub mod error;
pub mod evaluate;
pub mod inbox;
pub mod pipeline;
pub mod service;
pub mod transfer;

pub use error::ServeError;

use crate::detect::SsdConfig;
use crate::engine::background::RoundReport;
use pipeline::Pipeline;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use tokio::sync::{broadcast, watch, Semaphore};

/// Streams (subscriptions, frames, reports) served at once; more are
/// refused with `RESOURCE_EXHAUSTED`.
pub const MAX_STREAMS: usize = 32;

/// Reports a report stream may fall behind before it skips the oldest.
const BROADCAST_REPORTS: usize = 64;

/// Negative clicks whose regions the live trainer keeps as hard negatives,
/// one added to every later round's batch (a fifth image: about a quarter
/// more time per round once there is one).
pub const HARD_NEGATIVES: usize = 8;

/// What the training side reports.
#[derive(Clone, Debug, PartialEq)]
pub enum Report {
    /// A finished round.
    Round(RoundReport),
    /// The AP of a model version on the test folder.
    Evaluated {
        /// The model version.
        version: u64,
        /// Its VOC07 AP.
        ap: f64,
    },
}

/// Who an edge is, for a fleet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    /// The operator-given name (`--name`).
    pub name: String,
    /// Stable across restarts of the same name on the same machine.
    pub id: String,
}

impl Identity {
    /// The identity of an edge named `name` on this machine: its id hashes
    /// the name with the machine's id (`/etc/machine-id`, else the host name).
    pub fn of(name: &str) -> Self {
        let machine = ["/etc/machine-id", "/var/lib/dbus/machine-id", "/etc/hostname"]
            .iter()
            .find_map(|p| std::fs::read_to_string(p).ok())
            .unwrap_or_default();
        let hash = [machine.trim().as_bytes(), b"\0", name.as_bytes()]
            .concat()
            .iter()
            .fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
                (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
            });
        Self {
            name: name.to_string(),
            id: format!("{hash:016x}"),
        }
    }
}

/// The one shutdown signal: set once, seen by every task.
#[derive(Clone)]
pub struct Shutdown(watch::Receiver<bool>);

/// Sets the [`Shutdown`] signal.
pub struct ShutdownTrigger(watch::Sender<bool>);

impl Shutdown {
    /// A signal and its trigger.
    pub fn pair() -> (ShutdownTrigger, Shutdown) {
        let (tx, rx) = watch::channel(false);
        (ShutdownTrigger(tx), Shutdown(rx))
    }

    /// Resolves once the trigger fired (or was dropped).
    pub async fn wait(&mut self) {
        // An error means the trigger is gone: shut down too.
        let _ = self.0.wait_for(|stop| *stop).await;
    }
}

impl ShutdownTrigger {
    /// Fires the signal.
    pub fn fire(&self) {
        self.0.send_replace(true);
    }
}

/// Everything the service's handlers share.
pub struct EdgeState {
    /// Who this edge is.
    pub identity: Identity,
    /// The detector's configuration.
    pub model: SsdConfig,
    /// Names and shapes of the detector's tensors (what an upload must hold).
    pub shapes: Vec<(String, Vec<usize>)>,
    /// The device it runs on, in words.
    pub device: String,
    /// The source's frame size.
    pub frame_size: (u32, u32),
    /// The source, as given.
    pub source: String,
    /// The running pipeline.
    pub pipeline: Pipeline,
    /// Training reports.
    pub reports: broadcast::Sender<Report>,
    /// Updates subscribers skipped because they fell behind.
    pub lagged: AtomicU64,
    /// Permits for streams.
    pub streams: Arc<Semaphore>,
    /// The server's shutdown.
    pub shutdown: Shutdown,
}

/// A channel for [`Report`]s, to hand to the training worker before the
/// [`EdgeState`] exists.
pub fn report_channel() -> broadcast::Sender<Report> {
    broadcast::channel(BROADCAST_REPORTS).0
}

/// What `serve` runs on.
#[derive(Clone, Debug)]
pub struct Options {
    /// The frame source.
    pub source: crate::source::SourceSpec,
    /// Replay rate of folders and scenarios.
    pub fps: f64,
    /// The edge's name.
    pub name: String,
    /// A folder with the weights files, instead of those next to the
    /// executable or built in ([`crate::models::WeightsSource::find`]).
    pub models: Option<std::path::PathBuf>,
    /// Threads of the training pool.
    pub train_threads: usize,
    /// Seconds of frames kept for clicks on past frames.
    pub ring_seconds: f64,
    /// A test folder whose AP each new model is evaluated on, and how often.
    pub test: Option<(std::path::PathBuf, std::time::Duration)>,
    /// Seed of the rounds' augmentation.
    pub seed: u64,
    /// WebRTC viewers served at once.
    pub max_viewers: usize,
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The source could not be opened.
    #[error("source: {0}")]
    Source(#[from] crate::source::SourceError),
    /// Weights could not be loaded.
    #[error("weights: {0}")]
    Weights(#[from] crate::file_error::FileError),
    /// The test folder could not be read.
    #[error("test folder: {0}")]
    Test(#[from] crate::sequence::SequenceError),
    /// A tensor operation failed while setting up.
    #[error(transparent)]
    Tensor(#[from] candle_core::Error),
    /// A thread could not be started.
    #[error("starting a thread: {0}")]
    Thread(#[from] std::io::Error),
    /// The WebRTC stream could not be set up.
    #[error("video stream: {0}")]
    Stream(#[from] crate::stream::StreamError),
}

/// A started edge: its shared state and the evaluator, if any. Dropping it
/// (once the service has stopped) stops every thread.
pub struct Started {
    /// What the service shares.
    pub state: Arc<EdgeState>,
    /// The test-folder evaluator.
    pub evaluator: Option<evaluate::Evaluator>,
}

/// Loads the models, opens the source and starts the pipeline, the
/// training worker and the evaluator, all stopping with `shutdown`'s
/// service.
pub fn start(options: &Options, shutdown: Shutdown) -> Result<Started, StartError> {
    use crate::models::{self, WeightsSource, DETECTOR_FILE, SEGMENTER_FILE};
    // The source first: a bad one fails before the models load.
    let source = crate::source::open(&options.source, options.fps)?;
    let device = candle_core::Device::Cpu;
    let adam = crate::train::AdamParams::default();
    let dir = options.models.as_deref();
    let detector = WeightsSource::find(dir, DETECTOR_FILE);
    let trainer =
        models::load_trainer(&detector, &device, adam, options.seed)?.with_hard_negatives(HARD_NEGATIVES);
    let segmenter = models::load_segmenter(&WeightsSource::find(dir, SEGMENTER_FILE), &device)?;
    let frame_size = source.size();
    let (model, shapes) = (trainer.config(), trainer.shapes());
    let start = crate::toot::StartingWeights::of(&trainer, adam)?;
    let seed = options.seed;
    let fresh: crate::engine::background::FreshTrainer =
        Box::new(move || Ok(start.trainer(seed)?.with_hard_negatives(HARD_NEGATIVES)));
    let published = Arc::new(crate::train::Published::new(trainer.snapshot()?));
    let reports = report_channel();
    let on_round = {
        let reports = reports.clone();
        // No report stream is not an error.
        move |report| drop(reports.send(Report::Round(report)))
    };
    let runner = crate::engine::background::Background::spawn(
        trainer,
        fresh,
        options.train_threads,
        published.clone(),
        on_round,
    )?;
    let ring = (options.ring_seconds * options.fps).ceil().max(1.0) as usize;
    let video = crate::stream::VideoHub::new(crate::stream::StreamConfig {
        max_viewers: options.max_viewers,
        // The RTP clock counts whole frames per second.
        ..crate::stream::StreamConfig::new(frame_size.0, frame_size.1, options.fps.round().max(1.0) as u32)
    })?;
    let pipeline = Pipeline::start(pipeline::Parts {
        source,
        segmenter,
        runner,
        ring,
        video,
    })?;
    let evaluator = match &options.test {
        Some((dir, period)) => {
            let seq = crate::sequence::Sequence::open(dir)?;
            let test = crate::toot::TestSet::load(&seq, 0..seq.len(), model.input_size())?;
            Some(evaluate::Evaluator::spawn(
                test,
                published,
                *period,
                reports.clone(),
            )?)
        }
        None => None,
    };
    let state = Arc::new(EdgeState {
        identity: Identity::of(&options.name),
        model,
        shapes,
        device: "cpu".into(),
        frame_size,
        source: options.source.to_string(),
        pipeline,
        reports,
        lagged: AtomicU64::new(0),
        streams: Arc::new(Semaphore::new(MAX_STREAMS)),
        shutdown,
    });
    Ok(Started { state, evaluator })
}

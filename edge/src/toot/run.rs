//! The benchmark's runs: each starts from the same weights with its own seed
//! (the augmentation's), feeds every train frame through the scripted user
//! and the engine, one round per training event (the paper's clock: a frame
//! a second, a round per frame, so nothing is dropped), and evaluates `P` on
//! the test phase before the first frame, after every `eval_every`-th train
//! frame and after the last. The grid is over frames, not rounds, so that
//! every run and strategy is evaluated on the same frames and runs whose
//! rounds differ still average ([`rounds::mean`]). The summary is read from
//! the runs' mean timeline.

use super::labels::LabelRow;
use super::rounds::{self, Row, Timeline};
use super::user::feed;
use super::{Strategy, TestSet, TootError};
use crate::detect::{Detector, SsdConfig};
use crate::engine::{ClickSegmenter, Counters, Engine, Extensions, LabelCheck, RoundOutcome};
use crate::sequence::Sequence;
use crate::track::{MedianFlow, MedianFlowParams};
use crate::train::augment::BatchAugment;
use crate::train::reservoir::ReplayMode;
use crate::train::{AdamParams, RoundNorm, Trainer};
use candle_core::{Device, Tensor};
use serde::Serialize;
use std::collections::HashMap;
use std::ops::Range;

/// The weights every run starts from, and the settings of the runs' rounds
/// (each run gets a fresh optimizer and an empty replay reservoir).
pub struct StartingWeights {
    config: SsdConfig,
    weights: HashMap<String, Tensor>,
    device: Device,
    adam: AdamParams,
    replay: usize,
    replay_mode: ReplayMode,
    round_norm: RoundNorm,
    batch_augment: BatchAugment,
    average: Option<f64>,
}

impl StartingWeights {
    /// `trainer`'s current weights (a loaded checkpoint, or a fresh network in
    /// tests), trained on by rounds with `adam`.
    pub fn of(trainer: &Trainer, adam: AdamParams) -> candle_core::Result<Self> {
        Ok(Self {
            config: trainer.config(),
            weights: trainer.weights()?,
            device: trainer.device().clone(),
            adam,
            replay: 0,
            replay_mode: ReplayMode::default(),
            round_norm: RoundNorm::default(),
            batch_augment: BatchAugment::default(),
            average: None,
        })
    }

    /// The same, with rounds whose BatchNorm normalises as `norm` says
    /// ([`Trainer::with_round_norm`]).
    pub fn with_round_norm(self, norm: RoundNorm) -> Self {
        Self {
            round_norm: norm,
            ..self
        }
    }

    /// The same, with online batches augmented beyond the raw frame as
    /// `augment` says ([`Trainer::with_batch_augment`]).
    pub fn with_batch_augment(self, augment: BatchAugment) -> Self {
        Self {
            batch_augment: augment,
            ..self
        }
    }

    /// The same, with rounds that replay past events from a reservoir of
    /// `capacity` into the views `mode` says ([`Trainer::with_replay`]).
    pub fn with_replay(self, capacity: usize, mode: ReplayMode) -> Self {
        Self {
            replay: capacity,
            replay_mode: mode,
            ..self
        }
    }

    /// The same, with runs that publish an average of their rounds' weights
    /// keeping `decay` per round ([`Trainer::with_weight_average`]).
    pub fn with_weight_average(self, decay: Option<f64>) -> Self {
        Self {
            average: decay,
            ..self
        }
    }

    /// The network's configuration.
    pub fn config(&self) -> SsdConfig {
        self.config
    }

    /// A trainer on these weights whose augmentation follows `seed`.
    pub fn trainer(&self, seed: u64) -> candle_core::Result<Trainer> {
        let mut trainer = Trainer::new(self.config, &self.device, self.adam, seed)?
            .with_replay(self.replay, self.replay_mode)
            .with_round_norm(self.round_norm)
            .with_batch_augment(self.batch_augment);
        // The weights were read for this configuration, so they fit.
        trainer
            .set_weights(&self.weights)
            .map_err(candle_core::Error::wrap)?;
        trainer.with_weight_average(self.average)
    }

    /// The untrained detector.
    fn detector(&self) -> candle_core::Result<Detector> {
        Detector::from_tensors(self.config, self.weights.clone(), &self.device)
    }
}

/// The train phase: frames `frames` of `seq`, in time order.
pub struct TrainPhase<'a> {
    /// The sequence folder.
    pub seq: &'a Sequence,
    /// The frames used, 0-based.
    pub frames: Range<usize>,
}

/// What to run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Benchmark {
    /// The strategy.
    pub strategy: Strategy,
    /// Runs to average; run `r` (1-based) uses seed `seed + r - 1`.
    pub runs: usize,
    /// Seed of the first run.
    pub seed: u64,
    /// `P` is evaluated after every this many train frames (and before the
    /// first and after the last).
    pub eval_every: usize,
    /// The final performance `P_f` the clicks are counted to, if any.
    pub p_f: Option<f64>,
    /// Start the tracker from a click's tight box (beyond the paper; see
    /// [`Extensions::tight_start`]).
    pub tight_start: bool,
    /// Check tracked frames' labels against the tracked box (beyond the
    /// paper; see [`LabelCheck`]).
    pub label_check: Option<LabelCheck>,
    /// Keep run 1's weights of its best evaluated round ([`Outcome::best`]).
    pub keep_best: bool,
}

/// The contract's figures of a benchmark, over the runs' mean timeline.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The strategy.
    pub strategy: Strategy,
    /// Runs averaged.
    pub runs: usize,
    /// AP before training.
    pub p0: f64,
    /// The highest evaluated mean AP.
    pub p_max: f64,
    /// The `P_f` asked for.
    pub p_f: Option<f64>,
    /// Rounds trained per run.
    pub rounds: usize,
    /// User interactions per run.
    pub clicks_total: usize,
    /// Interactions up to the round where the mean AP first reaches `P_f`
    /// (null without `P_f` or when it is never reached).
    pub clicks_to_p_f: Option<usize>,
    /// Mean ITB over rounds `1..=f` (the whole run without `P_f`; null when
    /// `P_f` is never reached or no interaction precedes it).
    pub mean_itb: Option<f64>,
    /// What our strategies' extensions did, per run on average (zero for
    /// the paper's strategies).
    pub engine: EngineTotals,
}

/// The engine's extension counters of a benchmark, means over its runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EngineTotals {
    /// Tracker failures recovered from the detector without a click.
    pub reacquired: f64,
    /// Rounds skipped because the detector already found the target, or
    /// because the label disagreed with the tracked box.
    pub skipped: f64,
    /// Tracked frames trained on the tracked box because the segmenter's
    /// box disagreed with it.
    pub relabelled: f64,
}

impl EngineTotals {
    /// The means of `runs`' counters.
    pub fn of(runs: &[Counters]) -> Self {
        let mean =
            |f: fn(&Counters) -> u64| runs.iter().map(f).sum::<u64>() as f64 / runs.len().max(1) as f64;
        Self {
            reacquired: mean(|c| c.reacquired),
            skipped: mean(|c| c.skipped),
            relabelled: mean(|c| c.relabelled),
        }
    }
}

impl Summary {
    /// The figures of `mean`, the mean timeline of `runs` runs of
    /// `strategy`, with clicks counted to `p_f` when given.
    pub fn of(strategy: Strategy, runs: usize, p_f: Option<f64>, mean: &[Row]) -> Result<Self, TootError> {
        let curve = rounds::curve(mean)?;
        let f = p_f.map(|p_f| curve.round_reaching(p_f));
        let window_end = match f {
            None => Some(curve.rounds()),
            Some(reached) => reached,
        };
        Ok(Self {
            strategy,
            runs,
            p0: curve.performance(0).expect("a curve has P_0"),
            p_max: curve.p_max(),
            p_f,
            rounds: curve.rounds(),
            clicks_total: mean.iter().filter(|r| r.u).count(),
            clicks_to_p_f: f.flatten().map(|f| curve.clicks_until(f)),
            mean_itb: window_end.and_then(|end| curve.mean_itb(1, end)),
            engine: EngineTotals::default(),
        })
    }
}

/// A finished benchmark.
pub struct Outcome {
    /// Each run's timeline.
    pub runs: Vec<Timeline>,
    /// Their mean.
    pub mean: Timeline,
    /// Each run's engine counters.
    pub counters: Vec<Counters>,
    /// The figures.
    pub summary: Summary,
    /// Each run's rounds' labels against the ground truth.
    pub labels: Vec<Vec<LabelRow>>,
    /// Run 1's trainer after its last round.
    pub first_model: Trainer,
    /// With [`Benchmark::keep_best`]: run 1's published weights after the
    /// round with the highest test AP (the earliest of equals; `P_0`'s
    /// weights when no round beat them), chosen on the test phase.
    pub best: Option<BestRound>,
}

/// The weights of a run's best evaluated round.
pub struct BestRound {
    /// Rounds trained when they were evaluated (0: the starting weights).
    pub round: usize,
    /// The train frame after which they were evaluated (0: before any).
    pub frame: usize,
    /// Their AP on the test phase.
    pub p: f64,
    /// The published weights, by name.
    pub weights: HashMap<String, Tensor>,
}

/// One run's results.
struct RunResult<'a, S> {
    timeline: Timeline,
    labels: Vec<LabelRow>,
    engine: Engine<&'a S, MedianFlow, Trainer>,
    best: Option<BestRound>,
}

/// What every run of a benchmark shares.
struct Phases<'a, S> {
    segmenter: &'a S,
    train: &'a TrainPhase<'a>,
    test: &'a TestSet,
    /// `P_0`, the same for every run.
    p0: f64,
}

impl Benchmark {
    /// Runs the benchmark from `start` on `train`, scoring on `test`.
    /// `on_row` sees every row as it is made, with its run (1-based), for
    /// progress reports.
    pub fn run<S: ClickSegmenter>(
        &self,
        start: &StartingWeights,
        segmenter: &S,
        train: &TrainPhase,
        test: &TestSet,
        mut on_row: impl FnMut(usize, &Row),
    ) -> Result<Outcome, TootError> {
        self.validate(train, test)?;
        let detector_error = |run, round| move |source| TootError::Detector { run, round, source };
        let detector = start.detector().map_err(detector_error(0, 0))?;
        let p0 = test.average_precision(&detector).map_err(detector_error(0, 0))?;
        let phases = Phases {
            segmenter,
            train,
            test,
            p0,
        };
        let mut runs: Vec<rounds::Timeline> = Vec::with_capacity(self.runs);
        let mut counters = Vec::with_capacity(self.runs);
        let mut labels = Vec::with_capacity(self.runs);
        let mut first = None;
        for run in 1..=self.runs {
            let seed = self.seed + run as u64 - 1;
            let trainer = start.trainer(seed).map_err(detector_error(run, 0))?;
            let keep_best = self.keep_best && run == 1;
            let result = self.one_run(run, trainer, &phases, keep_best, &mut on_row)?;
            runs.push(result.timeline);
            labels.push(result.labels);
            counters.push(result.engine.counters());
            first.get_or_insert((result.engine.into_runner(), result.best));
        }
        let (first_model, best) = first.expect("at least one run");
        let mean = rounds::mean(&runs)?;
        let summary = Summary {
            engine: EngineTotals::of(&counters),
            ..Summary::of(self.strategy, self.runs, self.p_f, &mean)?
        };
        Ok(Outcome {
            summary,
            runs,
            mean,
            counters,
            labels,
            first_model,
            best,
        })
    }

    fn validate(&self, train: &TrainPhase, test: &TestSet) -> Result<(), TootError> {
        let problem = if self.runs == 0 {
            "no runs"
        } else if self.eval_every == 0 {
            "an evaluation grid of 0 rounds"
        } else if train.frames.is_empty() || train.frames.end > train.seq.len() {
            "train frames outside the sequence or none"
        } else if test.positives() == 0 {
            "no target in the test frames"
        } else {
            return Ok(());
        };
        Err(TootError::Invalid(problem.into()))
    }

    /// One run from `trainer`: its timeline, labels and the engine after it,
    /// with its best round's weights when `keep_best`.
    fn one_run<'a, S: ClickSegmenter>(
        &self,
        run: usize,
        trainer: Trainer,
        phases: &Phases<'a, S>,
        keep_best: bool,
        on_row: &mut impl FnMut(usize, &Row),
    ) -> Result<RunResult<'a, S>, TootError> {
        let Phases {
            segmenter,
            train,
            test,
            p0,
        } = *phases;
        let tracker = self
            .strategy
            .tracks()
            .then(|| MedianFlow::new(MedianFlowParams::default()));
        let extensions = Extensions {
            tight_start: self.tight_start,
            label_check: self.label_check,
            ..self.strategy.extensions()
        };
        let mut engine = Engine::with_extensions(segmenter, tracker, trainer, extensions);
        let mut rows = Vec::with_capacity(train.frames.len() + 1);
        let mut labels = Vec::new();
        let published = |engine: &Engine<&S, MedianFlow, Trainer>, round| {
            engine
                .runner()
                .published_weights()
                .map_err(|source| TootError::Detector { run, round, source })
        };
        let mut best = if keep_best {
            Some(BestRound {
                round: 0,
                frame: 0,
                p: p0,
                weights: published(&engine, 0)?,
            })
        } else {
            None
        };
        let before = Row {
            round: 0,
            frame: 0,
            u: false,
            trained: false,
            p: Some(p0),
        };
        on_row(run, &before);
        rows.push(before);
        // (round, P) of the last evaluation: a model no round changed since
        // keeps its P, so a grid frame after no round costs no evaluation.
        let mut last_evaluated = (0, p0);
        for (fed, index) in train.frames.clone().enumerate() {
            let frame = train.seq.frame(index)?;
            let truth = train.seq.truth(index);
            let user =
                feed(self.strategy, &mut engine, &frame, truth).map_err(|source| TootError::Engine {
                    frame: index + 1,
                    source,
                })?;
            let round = engine.counters().rounds as usize;
            if let RoundOutcome::Started(label) = user.step.round {
                let tracked = match user.step.tracker {
                    Some(Ok(b)) => Some(b),
                    _ => None,
                };
                labels.push(LabelRow {
                    round,
                    frame: index + 1,
                    u: user.annotated,
                    label_iou: truth.map(|t| label.iou(&t)),
                    tracker_iou: tracked.zip(truth).map(|(b, t)| b.iou(&t)),
                    loss: engine.runner().last_loss(),
                });
            }
            let due = (fed + 1) % self.eval_every == 0 || index + 1 == train.frames.end;
            let p = if !due {
                None
            } else if round == last_evaluated.0 {
                Some(last_evaluated.1)
            } else {
                let evaluate = || test.average_precision(&engine.runner().snapshot()?);
                let p = evaluate().map_err(|source| TootError::Detector { run, round, source })?;
                last_evaluated = (round, p);
                if let Some(best) = best.as_mut().filter(|b| p > b.p) {
                    *best = BestRound {
                        round,
                        frame: index + 1,
                        p,
                        weights: published(&engine, round)?,
                    };
                }
                Some(p)
            };
            let row = Row {
                round,
                frame: index + 1,
                u: user.annotated,
                trained: user.step.trained(),
                p,
            };
            on_row(run, &row);
            rows.push(row);
        }
        Ok(RunResult {
            timeline: rows,
            labels,
            engine,
            best,
        })
    }
}

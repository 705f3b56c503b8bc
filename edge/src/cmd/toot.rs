//! `clickbait-edge toot --train DIR --test DIR --strategy bbox|click|track|...
//! [--runs N] [--seed N] [--eval-every K] [--p-f P] --out OUT [--json]` (or
//! `--seq DIR --split F`; `--train-frames`, `--test-frames` and `--frames`
//! take part of a folder): the ToOT benchmark of one strategy, writing
//! `OUT/rounds.csv` and `OUT/model.safetensors` (run 1's final weights).
//! The pieces `toot-compare` shares live here too.

use anyhow::{bail, Context};
use clap::builder::TypedValueParser as _;
use clickbait_edge::detect;
use clickbait_edge::engine::{Disagreement, LabelCheck};
use clickbait_edge::segment::{self, Segmenter};
use clickbait_edge::sequence::{FrameRange, Sequence};
use clickbait_edge::toot::{
    labels, rounds, Benchmark, Outcome, StartingWeights, Strategy, TestSet, TrainPhase,
};
use clickbait_edge::train::augment::{BatchAugment, DuplicateView};
use clickbait_edge::train::reservoir::ReplayMode;
use clickbait_edge::train::{checkpoint, AdamParams, RoundNorm};
use indicatif::ProgressBar;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// `--quick`: train frames used (the first ones).
const QUICK_TRAIN_FRAMES: usize = 24;
/// `--quick`: test frames used, evenly spaced over the test phase.
const QUICK_TEST_FRAMES: usize = 8;
/// `--quick`: the evaluation grid.
const QUICK_EVAL_EVERY: usize = 4;
/// The evaluation grid by default, in train frames.
const EVAL_EVERY: usize = 25;
/// Runs averaged by default: the paper's five (one with `--quick`).
const RUNS: usize = 5;

/// Parses a strategy by its name ([`Strategy::name`]), listing every name
/// in the help and in the error for an unknown one.
pub fn strategy_parser() -> impl clap::builder::TypedValueParser<Value = Strategy> {
    clap::builder::PossibleValuesParser::new(Strategy::ALL.map(Strategy::name))
        .map(|name| Strategy::from_name(&name).expect("a listed name"))
}

/// Arguments of `toot`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    phases: PhaseArgs,
    /// The training strategy: the paper's bbox, click or track, or ours:
    /// track+reacquire (the detector restarts a failed tracker), track+select
    /// (no rounds on tracked frames the detector already gets right).
    #[arg(long, value_parser = strategy_parser())]
    strategy: Strategy,
    /// The final performance P_f to count clicks to.
    #[arg(long)]
    p_f: Option<f64>,
    #[command(flatten)]
    run: RunArgs,
    /// Output folder (rounds.csv, model.safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Where the train and test phases come from: two folders, or one split in
/// time.
#[derive(clap::Args)]
pub struct PhaseArgs {
    /// The train phase's sequence folder.
    #[arg(long, requires = "test", conflicts_with = "seq")]
    train: Option<PathBuf>,
    /// With `--train`: only its frames A..B train (1-based, inclusive; `A..`
    /// to its last frame).
    #[arg(long, value_name = "A..B", requires = "train")]
    train_frames: Option<FrameRange>,
    /// The test phase's sequence folder.
    #[arg(long, requires = "train")]
    test: Option<PathBuf>,
    /// With `--test`: only its frames A..B test.
    #[arg(long, value_name = "A..B", requires = "test")]
    test_frames: Option<FrameRange>,
    /// One sequence folder split in time by `--split`.
    #[arg(long, requires = "split")]
    seq: Option<PathBuf>,
    /// With `--seq`: only its frames A..B are split (1-based, inclusive;
    /// `A..` to its last frame).
    #[arg(long, value_name = "A..B", requires = "seq")]
    frames: Option<FrameRange>,
    /// With `--seq`: the share of its frames (first ones) that train; the
    /// rest test.
    #[arg(long, requires = "seq")]
    split: Option<f64>,
}

impl PhaseArgs {
    /// True when no phase was given.
    pub fn is_empty(&self) -> bool {
        self.train.is_none() && self.seq.is_none()
    }

    /// A name for the phases: the train (or split) folder's.
    pub fn name(&self) -> String {
        let dir = self.train.as_ref().or(self.seq.as_ref());
        dir.and_then(|d| d.file_name())
            .map_or("sequence".into(), |n| n.to_string_lossy().into_owned())
    }

    /// Opens the folders.
    pub fn open(&self) -> anyhow::Result<Phases> {
        match (&self.train, &self.test, &self.seq, self.split) {
            (Some(train), Some(test), _, _) => {
                Phases::two((train, self.train_frames), (test, self.test_frames))
            }
            (_, _, Some(seq), Some(share)) => Phases::split(seq, self.frames, share),
            _ => bail!("give --train DIR --test DIR, or --seq DIR --split F"),
        }
    }
}

/// The options of the runs, shared by `toot` and `toot-compare`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Runs averaged, seeds `seed`, `seed + 1`, ...; 5 (the paper's) by
    /// default, 1 with `--quick`.
    #[arg(long)]
    runs: Option<usize>,
    /// Seed of the first run's augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Evaluate the AP on the test phase after every K-th train frame (and
    /// before the first and after the last), the same frames in every run;
    /// default 25, or 4 with `--quick`.
    #[arg(long)]
    eval_every: Option<usize>,
    /// Detector checkpoint every run starts from; the shipped default weights
    /// (`models/ssd-light-fine.safetensors`) by default.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Segmenter weights; the shipped ones by default.
    #[arg(long)]
    segmenter: Option<PathBuf>,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Beyond the paper: the online batch's two augmented duplicates come
    /// from past events instead, drawn from a reservoir of this many frames
    /// (a uniform sample of every event so far); 0 is the paper's batch.
    #[arg(long, default_value_t = 0)]
    replay: usize,
    /// Beyond the paper, with `--replay N`: the whole batch, the paper's
    /// four views, is of one event drawn from the reservoir (the new event
    /// offered first) rather than of the new frame, so the rounds see the
    /// past in a shuffled order instead of in time order.
    #[arg(long)]
    replay_batch: bool,
    /// Beyond the paper: the detector evaluated (and published) is an
    /// exponential moving average of the rounds' weights that keeps this
    /// share of itself per round (e.g. 0.98: about the last 50 rounds);
    /// without it, the raw weights of the last round.
    #[arg(long, value_parser = super::parse::average_decay)]
    average: Option<f64>,
    /// BatchNorm on each round's batch statistics (training mode, updating
    /// the running ones) instead of the pretrained statistics, fixed.
    #[arg(long)]
    batch_stats: bool,
    /// Beyond the paper: the online batch's two augmented duplicates are
    /// the whole frames (jittered and mirrored) rather than the paper's
    /// random crops, which zoom in by up to 3.2x and may keep a quarter of
    /// the target.
    #[arg(long)]
    no_crop: bool,
    /// Beyond the paper: the duplicates' jitter also changes the colour of
    /// the light (half the time), scaling red and blue by gains drawn from
    /// 1 +- this each; 0 is the paper's jitter.
    #[arg(long, default_value_t = 0.0, value_parser = super::parse::light_jitter)]
    light_jitter: f32,
    /// Beyond the paper: this many decoys on the batch's shrunk copy, each
    /// a copy of the target in another colour (its hue turned by 90 to 180
    /// degrees) where nothing is labelled, so the rounds learn the target's
    /// colour along with its shape; 0 is the paper's batch.
    #[arg(long, default_value_t = 0)]
    decoys: usize,
    /// Beyond the paper: the tracking strategies start the tracker from a
    /// click's tight box (the segmented region grown 5 %) rather than from
    /// the box that trains, which the paper's post-processing enlarges by
    /// 20 %; training boxes are unchanged.
    #[arg(long)]
    tight_start: bool,
    /// Beyond the paper: a tracked frame whose segmenter box has IoU under
    /// 0.5 with the tracked box trains on the tracked box (`tracked`) or
    /// not at all (`skip`) instead of on the segmenter's box.
    #[arg(long, value_parser = super::parse::disagreement)]
    label_check: Option<Disagreement>,
    /// Also save run 1's weights of its round with the highest test AP as
    /// OUT/best.safetensors (chosen on the test phase, so its AP is an
    /// optimistic figure; the sidecar says so).
    #[arg(long)]
    save_best: bool,
    /// A smoke run: the first 24 train frames, 8 test frames, AP every 4 rounds.
    #[arg(long)]
    quick: bool,
}

/// The networks a benchmark uses.
pub struct Models {
    start: StartingWeights,
    segmenter: Segmenter,
    weights: PathBuf,
}

impl Models {
    /// The share of `test`'s targets a default box of the detector fits.
    pub fn coverage(&self, test: &TestSet) -> Option<f64> {
        test.coverage(&self.start.config().priors())
    }
}

impl RunArgs {
    /// Runs averaged.
    pub fn runs(&self) -> usize {
        self.runs.unwrap_or(if self.quick { 1 } else { RUNS })
    }

    /// Which views replay past events; `--replay-batch` needs a reservoir.
    fn replay_mode(&self) -> anyhow::Result<ReplayMode> {
        match (self.replay_batch, self.replay) {
            (false, _) => Ok(ReplayMode::Duplicates),
            (true, 0) => bail!("--replay-batch needs a reservoir: add --replay N with N > 0"),
            (true, _) => Ok(ReplayMode::Batch),
        }
    }

    /// Loads the detector every run starts from and the segmenter.
    pub fn models(&self) -> anyhow::Result<Models> {
        let device = detect::device(&self.device)?;
        let weights = super::detector_weights(self.weights.clone())?;
        let adam = AdamParams::default();
        let pretrained = checkpoint::load_trainer(&weights, &device, adam, self.seed)
            .with_context(|| format!("loading weights {}", weights.display()))?;
        let segmenter_path = self
            .segmenter
            .clone()
            .unwrap_or_else(|| segment::DEFAULT_WEIGHTS.into());
        let segmenter = Segmenter::load(&segmenter_path, &device)
            .with_context(|| format!("loading segmenter weights {}", segmenter_path.display()))?;
        Ok(Models {
            start: StartingWeights::of(&pretrained, adam)?
                .with_replay(self.replay, self.replay_mode()?)
                .with_weight_average(self.average)
                .with_batch_augment(BatchAugment {
                    view: if self.no_crop {
                        DuplicateView::Whole
                    } else {
                        DuplicateView::Cropped
                    },
                    light: self.light_jitter,
                    decoys: self.decoys,
                })
                .with_round_norm(if self.batch_stats {
                    RoundNorm::Batch
                } else {
                    RoundNorm::Frozen
                }),
            segmenter,
            weights,
        })
    }

    /// The test phase at the detector's input size and the train phase,
    /// cut down by `--quick`.
    pub fn prepare<'a>(
        &self,
        phases: &'a Phases,
        models: &Models,
    ) -> anyhow::Result<(TrainPhase<'a>, TestSet)> {
        let (mut train, mut test) = (phases.train_frames.clone(), phases.test_frames.clone().collect());
        if self.quick {
            train.end = train.end.min(train.start + QUICK_TRAIN_FRAMES);
            test = evenly_spaced(phases.test_frames.clone(), QUICK_TEST_FRAMES);
        }
        let seq = phases.test_seq();
        let test = TestSet::load(seq, test, models.start.config().input_size())
            .with_context(|| format!("reading the test phase {}", seq.dir().display()))?;
        let train = TrainPhase {
            seq: &phases.train,
            frames: train,
        };
        Ok((train, test))
    }

    /// The evaluation grid.
    pub fn eval_every(&self) -> usize {
        let default = if self.quick { QUICK_EVAL_EVERY } else { EVAL_EVERY };
        self.eval_every.unwrap_or(default)
    }

    /// Runs `strategy` on the prepared phases, one tick of `bar` per row.
    pub fn benchmark(
        &self,
        models: &Models,
        (train, test): &(TrainPhase, TestSet),
        strategy: Strategy,
        p_f: Option<f64>,
        bar: &ProgressBar,
    ) -> anyhow::Result<Outcome> {
        let bench = Benchmark {
            strategy,
            runs: self.runs(),
            seed: self.seed,
            eval_every: self.eval_every(),
            p_f,
            tight_start: self.tight_start,
            label_check: self.label_check.map(LabelCheck::new),
            keep_best: self.save_best,
        };
        let report = |run, row: &clickbait_edge::toot::Row| {
            if let Some(p) = row.p {
                bar.set_message(format!(
                    "{} run {run}/{}: AP {p:.3} after {} rounds",
                    strategy.name(),
                    self.runs(),
                    row.round
                ));
            }
            bar.inc(1);
        };
        bench
            .run(&models.start, &models.segmenter, train, test, report)
            .with_context(|| format!("running the {} benchmark", strategy.name()))
    }

    /// Writes `out/rounds.csv`, `out/labels.csv` and `out/model.safetensors`
    /// of `outcome` (and `out/best.safetensors` with `--save-best`).
    pub fn write(&self, out: &Path, models: &Models, outcome: &Outcome) -> anyhow::Result<()> {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        rounds::write_csv(&out.join("rounds.csv"), &outcome.runs)?;
        labels::write_csv(&out.join("labels.csv"), &outcome.labels)?;
        let model = out.join("model.safetensors");
        // Say which round the weights are: the last, not the best, which a
        // run that collapses late is far from.
        let last = outcome.runs[0].last().copied();
        let (round, frame) = last.map_or((0, 0), |r| (r.round, r.frame));
        let p = outcome.runs[0].iter().rev().find_map(|r| r.p);
        let which = format!(
            "run 1's weights after its last round (round {round}, train frame {frame}, last test AP {})",
            p.map_or("-".into(), |p| format!("{p:.3}"))
        );
        let source = format!(
            "clickbait-edge toot --strategy {} (seed {}) from {}: {which}",
            outcome.summary.strategy.name(),
            self.seed,
            models.weights.display()
        );
        checkpoint::save(&outcome.first_model, &model, &source, false)
            .with_context(|| format!("saving {}", model.display()))?;
        eprintln!("{}: {which}", model.display());
        if let Some(best) = &outcome.best {
            let path = out.join("best.safetensors");
            let which = format!(
                "run 1's weights after round {} (train frame {}), the highest test AP of the run, {:.3}: \
                 chosen on the test phase, so that AP is not an independent figure",
                best.round, best.frame, best.p
            );
            let source = format!(
                "clickbait-edge toot --strategy {} (seed {}) --save-best from {}: {which}",
                outcome.summary.strategy.name(),
                self.seed,
                models.weights.display()
            );
            let config = outcome.first_model.config();
            checkpoint::save_weights(config, best.round as u64, best.weights.clone(), &path, &source)
                .with_context(|| format!("saving {}", path.display()))?;
            eprintln!("{}: {which}", path.display());
        }
        Ok(())
    }
}

/// A progress bar over `rows` timeline rows.
pub fn progress_bar(rows: usize) -> anyhow::Result<ProgressBar> {
    super::progress::bar(rows as u64, "toot {bar:40} {pos}/{len} frames {msg}, eta {eta}")
}

/// `count` indices evenly spaced over `range` (all of it when shorter).
fn evenly_spaced(range: Range<usize>, count: usize) -> Vec<usize> {
    let len = range.len();
    if len <= count {
        return range.collect();
    }
    (0..count).map(|k| range.start + k * len / count).collect()
}

/// The 0-based frames of `seq` that `range` names (all of them without one).
fn span(seq: &Sequence, range: Option<FrameRange>) -> anyhow::Result<Range<usize>> {
    let len = seq.len();
    let Some(range) = range else {
        return Ok(0..len);
    };
    let last = range.last.unwrap_or(len);
    if last > len {
        bail!(
            "{}: frames {range} asked for, the folder has frames 1..{len}",
            seq.dir().display()
        );
    }
    Ok(range.first - 1..last)
}

/// The train and test phases: two folders, or one split in time.
pub struct Phases {
    train: Sequence,
    /// The test folder; `None` when the test frames follow the train
    /// frames in `train`.
    test: Option<Sequence>,
    train_frames: Range<usize>,
    test_frames: Range<usize>,
}

impl Phases {
    /// The train phase in `train`, the test phase in `test`, each the
    /// folder's frames in its range (all without one).
    pub fn two(
        train: (&Path, Option<FrameRange>),
        test: (&Path, Option<FrameRange>),
    ) -> anyhow::Result<Self> {
        let (train_seq, test_seq) = (
            super::open_sequence(train.0, None)?,
            super::open_sequence(test.0, None)?,
        );
        Ok(Self {
            train_frames: span(&train_seq, train.1)?,
            test_frames: span(&test_seq, test.1)?,
            train: train_seq,
            test: Some(test_seq),
        })
    }

    /// The first `share` of `seq`'s frames in `frames` (all without it)
    /// train, the rest test.
    fn split(seq: &Path, frames: Option<FrameRange>, share: f64) -> anyhow::Result<Self> {
        let seq = super::open_sequence(seq, None)?;
        let frames = span(&seq, frames)?;
        let len = frames.len();
        let cut = (share * len as f64).round() as usize;
        if !(share > 0.0 && share < 1.0) || cut == 0 || cut == len {
            bail!("--split {share}: need a share in (0, 1) that leaves frames on both sides");
        }
        Ok(Self {
            train: seq,
            test: None,
            train_frames: frames.start..frames.start + cut,
            test_frames: frames.start + cut..frames.end,
        })
    }

    fn test_seq(&self) -> &Sequence {
        self.test.as_ref().unwrap_or(&self.train)
    }
}

/// Runs the benchmark, writes its files and prints the summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let strategy = args.strategy;
    let phases = args.phases.open()?;
    let models = args.run.models()?;
    let prepared = args.run.prepare(&phases, &models)?;
    let bar = progress_bar(args.run.runs() * (prepared.0.frames.len() + 1))?;
    let began = std::time::Instant::now();
    let outcome = args.run.benchmark(&models, &prepared, strategy, args.p_f, &bar)?;
    bar.finish_and_clear();
    args.run.write(&args.out, &models, &outcome)?;
    eprintln!(
        "{} runs of {} train frames, {} test frames, AP every {} frames: {:.0} s -> {}",
        args.run.runs(),
        prepared.0.frames.len(),
        prepared.1.len(),
        args.run.eval_every(),
        began.elapsed().as_secs_f64(),
        args.out.display()
    );
    let s = &outcome.summary;
    let coverage = models.coverage(&prepared.1);
    if args.json {
        let mut json = serde_json::to_value(s)?;
        json["test_coverage"] = serde_json::json!(coverage);
        super::print_json(&json)
    } else {
        println!(
            "{}: P_0 {:.3}, P_max {:.3}, {} rounds, {} clicks, clicks to P_f {}, mean ITB {}, test targets a default box fits {}",
            strategy.name(),
            s.p0,
            s.p_max,
            s.rounds,
            s.clicks_total,
            s.clicks_to_p_f.map_or("-".into(), |c| c.to_string()),
            s.mean_itb.map_or("-".into(), |m| format!("{m:.2e}")),
            coverage.map_or("-".into(), |c| format!("{:.0} %", 100.0 * c)),
        );
        Ok(())
    }
}

//! `clickbait-edge toot --train DIR --test DIR --strategy bbox|click|track
//! [--runs N] [--seed N] [--eval-every K] [--p-f P] --out OUT [--json]` (or
//! `--seq DIR --split F`): the ToOT benchmark of one strategy, writing
//! `OUT/rounds.csv` and `OUT/model.safetensors` (run 1's final weights).

use anyhow::{bail, Context};
use clickbait_edge::detect;
use clickbait_edge::segment::{self, Segmenter};
use clickbait_edge::sequence::Sequence;
use clickbait_edge::toot::{rounds, Benchmark, StartingWeights, Strategy, TestSet, TrainPhase};
use clickbait_edge::train::{checkpoint, AdamParams};
use indicatif::{ProgressBar, ProgressStyle};
use std::ops::Range;
use std::path::PathBuf;
use std::time::Instant;

/// `--quick`: train frames used (the first ones).
const QUICK_TRAIN_FRAMES: usize = 24;
/// `--quick`: test frames used, evenly spaced over the test phase.
const QUICK_TEST_FRAMES: usize = 8;
/// `--quick`: the evaluation grid.
const QUICK_EVAL_EVERY: usize = 4;
/// The evaluation grid by default, in rounds.
const EVAL_EVERY: usize = 25;

/// What `--strategy` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum StrategyArg {
    /// Ground-truth boxes on every target frame.
    Bbox,
    /// The segmenter's box for a click on every target frame.
    Click,
    /// Clicks only when the tracker has no target.
    Track,
}

impl From<StrategyArg> for Strategy {
    fn from(arg: StrategyArg) -> Self {
        match arg {
            StrategyArg::Bbox => Strategy::Bbox,
            StrategyArg::Click => Strategy::Click,
            StrategyArg::Track => Strategy::Track,
        }
    }
}

/// Arguments of `toot`.
#[derive(clap::Args)]
pub struct Args {
    /// The train phase's sequence folder.
    #[arg(long, requires = "test", conflicts_with = "seq")]
    train: Option<PathBuf>,
    /// The test phase's sequence folder.
    #[arg(long, requires = "train")]
    test: Option<PathBuf>,
    /// One sequence folder split in time by `--split`.
    #[arg(long, requires = "split", required_unless_present = "train")]
    seq: Option<PathBuf>,
    /// With `--seq`: the share of its frames (first ones) that train; the
    /// rest test.
    #[arg(long, requires = "seq")]
    split: Option<f64>,
    /// The training strategy.
    #[arg(long, value_enum)]
    strategy: StrategyArg,
    /// Runs averaged, seeds `seed`, `seed + 1`, ...
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Seed of the first run's augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Evaluate the AP on the test phase every K rounds (and at round 0 and
    /// the end); default 25, or 4 with `--quick`.
    #[arg(long)]
    eval_every: Option<usize>,
    /// The final performance P_f to count clicks to.
    #[arg(long)]
    p_f: Option<f64>,
    /// Output folder (rounds.csv, model.safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Detector checkpoint every run starts from; the shipped light weights
    /// by default.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Segmenter weights; the shipped ones by default.
    #[arg(long)]
    segmenter: Option<PathBuf>,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// A smoke run: the first 24 train frames, 8 test frames, AP every 4 rounds.
    #[arg(long)]
    quick: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// `count` indices evenly spaced over `range` (all of it when shorter).
fn evenly_spaced(range: Range<usize>, count: usize) -> Vec<usize> {
    let len = range.len();
    if len <= count {
        return range.collect();
    }
    (0..count).map(|k| range.start + k * len / count).collect()
}

fn open(dir: &PathBuf) -> anyhow::Result<Sequence> {
    Sequence::open(dir).with_context(|| format!("reading sequence folder {}", dir.display()))
}

/// The train and test phases: two folders, or one split in time.
struct Phases {
    train: Sequence,
    /// The test folder; `None` when the test frames follow the train
    /// frames in `train`.
    test: Option<Sequence>,
    train_frames: Range<usize>,
    test_frames: Range<usize>,
}

impl Phases {
    fn open(args: &Args) -> anyhow::Result<Self> {
        if let (Some(dir), Some(share)) = (&args.seq, args.split) {
            let seq = open(dir)?;
            let cut = (share * seq.len() as f64).round() as usize;
            if !(share > 0.0 && share < 1.0) || cut == 0 || cut == seq.len() {
                bail!("--split {share}: need a share in (0, 1) that leaves frames on both sides");
            }
            let len = seq.len();
            return Ok(Self {
                train: seq,
                test: None,
                train_frames: 0..cut,
                test_frames: cut..len,
            });
        }
        let (Some(train), Some(test)) = (&args.train, &args.test) else {
            bail!("give --train DIR --test DIR, or --seq DIR --split F");
        };
        let (train, test) = (open(train)?, open(test)?);
        Ok(Self {
            train_frames: 0..train.len(),
            test_frames: 0..test.len(),
            train,
            test: Some(test),
        })
    }

    fn test_seq(&self) -> &Sequence {
        self.test.as_ref().unwrap_or(&self.train)
    }
}

/// Runs the benchmark, writes its files and prints the summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let strategy = Strategy::from(args.strategy);
    let phases = Phases::open(&args)?;
    let device = detect::device(&args.device)?;
    let weights = super::detector_weights(args.weights)?;
    let adam = AdamParams::default();
    let pretrained = checkpoint::load_trainer(&weights, &device, adam, args.seed)
        .with_context(|| format!("loading weights {}", weights.display()))?;
    let start = StartingWeights::of(&pretrained, adam)?;
    let segmenter_path = args.segmenter.unwrap_or_else(|| segment::DEFAULT_WEIGHTS.into());
    let segmenter = Segmenter::load(&segmenter_path, &device)
        .with_context(|| format!("loading segmenter weights {}", segmenter_path.display()))?;

    let test_seq = phases.test_seq();
    let (train_frames, test_frames) = (phases.train_frames.clone(), phases.test_frames.clone());
    let (train_frames, test_indices, eval_every) = if args.quick {
        let train = train_frames.start..train_frames.end.min(train_frames.start + QUICK_TRAIN_FRAMES);
        let eval = args.eval_every.unwrap_or(QUICK_EVAL_EVERY);
        (train, evenly_spaced(test_frames, QUICK_TEST_FRAMES), eval)
    } else {
        (
            train_frames,
            test_frames.collect(),
            args.eval_every.unwrap_or(EVAL_EVERY),
        )
    };
    let test = TestSet::load(test_seq, test_indices, start.config().input_size())
        .with_context(|| format!("reading the test phase {}", test_seq.dir().display()))?;
    let train = TrainPhase {
        seq: &phases.train,
        frames: train_frames,
    };
    let bench = Benchmark {
        strategy,
        runs: args.runs,
        seed: args.seed,
        eval_every,
        p_f: args.p_f,
    };

    let rows = args.runs * (train.frames.len() + 1);
    let bar = ProgressBar::new(rows as u64).with_style(ProgressStyle::with_template(
        "toot {prefix} {bar:40} {pos}/{len} frames {msg}, eta {eta}",
    )?);
    bar.set_prefix(strategy.name());
    let began = Instant::now();
    let outcome = bench
        .run(&start, &segmenter, &train, &test, |run, row| {
            if let Some(p) = row.p {
                bar.set_message(format!(
                    "run {run}/{}: AP {p:.3} after {} rounds",
                    args.runs, row.round
                ));
            }
            bar.inc(1);
        })
        .with_context(|| format!("running the {} benchmark", strategy.name()))?;
    bar.finish_and_clear();

    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let csv = args.out.join("rounds.csv");
    rounds::write_csv(&csv, &outcome.runs)?;
    let model = args.out.join("model.safetensors");
    let source = format!(
        "clickbait-edge toot --strategy {} (run 1, seed {}) from {}",
        strategy.name(),
        args.seed,
        weights.display()
    );
    checkpoint::save(&outcome.first_model, &model, &source, false)
        .with_context(|| format!("saving {}", model.display()))?;
    let s = &outcome.summary;
    eprintln!(
        "{} runs of {} train frames, {} test frames, AP every {eval_every} rounds: {:.0} s -> {}, {}",
        args.runs,
        train.frames.len(),
        test.len(),
        began.elapsed().as_secs_f64(),
        csv.display(),
        model.display()
    );
    if args.json {
        super::print_json(&serde_json::to_value(s)?)
    } else {
        println!(
            "{}: P_0 {:.3}, P_max {:.3}, {} rounds, {} clicks, clicks to P_f {}, mean ITB {}",
            strategy.name(),
            s.p0,
            s.p_max,
            s.rounds,
            s.clicks_total,
            s.clicks_to_p_f.map_or("-".into(), |c| c.to_string()),
            s.mean_itb.map_or("-".into(), |m| format!("{m:.2e}")),
        );
        Ok(())
    }
}

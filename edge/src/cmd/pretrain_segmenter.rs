//! `clickbait-edge pretrain segmenter --out FILE [--steps N] [--resume |
//! --init WEIGHTS] [--real LIST]`: trains the click segmenter on the
//! renderer's object scenes and, with `--real`, on real sequence folders,
//! with a progress bar and atomic checkpoints (`FILE` and its
//! `.adam.safetensors` optimizer state) every `--checkpoint-every` steps and
//! at the end.

use anyhow::Context;
use clickbait_edge::detect;
use clickbait_edge::segment::boxed::BoxedFrames;
use clickbait_edge::segment::pretrain::{Pretrainer, LEARNING_RATE};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `pretrain segmenter`.
#[derive(clap::Args)]
pub struct Args {
    /// Weights file to write (the optimizer state goes next to it).
    #[arg(long)]
    out: PathBuf,
    /// Total training steps (with `--resume`, counting the steps already done).
    #[arg(long, default_value_t = 20_000)]
    steps: u64,
    /// Examples per step.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Continue from the checkpoint at `--out`.
    #[arg(long, conflicts_with = "init")]
    resume: bool,
    /// Start from these weights with a fresh optimizer (fine-tuning).
    #[arg(long)]
    init: Option<PathBuf>,
    /// A file listing real sequence folders (one a line, as
    /// `scripts/real-data` writes data/real/train.txt) to draw examples
    /// from, their boxes as targets.
    #[arg(long)]
    real: Option<PathBuf>,
    /// Share of the examples drawn from `--real`'s folders.
    #[arg(long, default_value_t = 0.5)]
    real_share: f64,
    /// Adam's learning rate.
    #[arg(long, default_value_t = LEARNING_RATE)]
    lr: f64,
    /// Write a checkpoint every this many steps.
    #[arg(long, default_value_t = 100)]
    checkpoint_every: u64,
    /// Seed of the scenes and examples.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// The folders listed in `list`, one a line (blank lines and `#` comments
/// skipped; relative paths are read from the working directory).
fn read_list(list: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let text = std::fs::read_to_string(list).with_context(|| format!("reading {}", list.display()))?;
    let dirs: Vec<PathBuf> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(PathBuf::from)
        .collect();
    if dirs.is_empty() {
        anyhow::bail!("{} lists no sequence folder", list.display());
    }
    Ok(dirs)
}

/// Trains to `--steps` and prints where the weights went.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = detect::device(&args.device)?;
    super::create_parent(&args.out)?;
    let mut source = format!(
        "clickbait-edge pretrain segmenter --steps {} --batch {} --seed {} --lr {}",
        args.steps, args.batch, args.seed, args.lr
    );
    let mut trainer = if args.resume {
        Pretrainer::resume(&args.out, &device, args.seed, args.lr)
            .with_context(|| format!("resuming from {}", args.out.display()))?
    } else if let Some(init) = &args.init {
        source += &format!(" --init {}", init.display());
        Pretrainer::from_weights(init, &device, args.seed, args.lr)
            .with_context(|| format!("starting from {}", init.display()))?
    } else {
        Pretrainer::new(&device, args.seed, args.lr)?
    };
    if let Some(list) = &args.real {
        let dirs = read_list(list)?;
        let names: Vec<String> = dirs
            .iter()
            .map(|d| {
                d.file_name()
                    .unwrap_or(d.as_os_str())
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        source += &format!(
            " --real-share {} --real {} ({})",
            args.real_share,
            list.display(),
            names.join(" ")
        );
        let frames =
            BoxedFrames::open(&dirs).with_context(|| format!("reading the folders of {}", list.display()))?;
        trainer = trainer.with_real(frames, args.real_share)?;
    }
    let bar = super::progress::resumed_bar(
        args.steps,
        trainer.steps(),
        "segmenter [{bar:40}] {pos}/{len} steps, loss {msg}, {per_sec}, eta {eta}",
    )?;
    // Mean loss since the last checkpoint: single batches are noisy.
    let (mut sum, mut count, mut last) = (0f64, 0u64, None);
    while trainer.steps() < args.steps {
        sum += trainer
            .step(args.batch)
            .with_context(|| format!("step {}", trainer.steps() + 1))? as f64;
        count += 1;
        bar.set_position(trainer.steps());
        bar.set_message(format!("{:.3}", sum / count as f64));
        if trainer.steps() % args.checkpoint_every == 0 || trainer.steps() == args.steps {
            trainer
                .save(&args.out, &source)
                .with_context(|| format!("writing {}", args.out.display()))?;
            last = Some(sum / count as f64);
            (sum, count) = (0.0, 0);
        }
    }
    bar.finish_and_clear();
    let summary = json!({"out": args.out, "steps": trainer.steps(), "loss": last});
    if args.json {
        super::print_json(&summary)
    } else {
        println!(
            "{} after {} steps, recent loss {last:.3?}",
            args.out.display(),
            trainer.steps()
        );
        Ok(())
    }
}

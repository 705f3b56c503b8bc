//! `clickbait-edge pretrain segmenter --out FILE [--steps N] [--resume]`:
//! trains the click segmenter on the renderer's object scenes, with a
//! progress bar and atomic checkpoints (`FILE` and its `.adam.safetensors`
//! optimizer state) every `--checkpoint-every` steps and at the end.

use anyhow::Context;
use clickbait_edge::detect;
use clickbait_edge::segment::pretrain::Pretrainer;
use serde_json::json;
use std::path::PathBuf;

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
    #[arg(long)]
    resume: bool,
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

/// Trains to `--steps` and prints where the weights went.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = detect::device(&args.device)?;
    super::create_parent(&args.out)?;
    let source = format!(
        "clickbait-edge pretrain segmenter --steps {} --batch {} --seed {}",
        args.steps, args.batch, args.seed
    );
    let mut trainer = if args.resume {
        Pretrainer::resume(&args.out, &device, args.seed)
            .with_context(|| format!("resuming from {}", args.out.display()))?
    } else {
        Pretrainer::new(&device, args.seed)?
    };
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

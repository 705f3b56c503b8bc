//! `clickbait-edge pretrain detector|segmenter ...`. `pretrain detector --out
//! FILE.safetensors [--steps N] [--resume] [--ship FILE]` pretrains the detector on the
//! renderer's objectness scenes, with a progress bar and periodic
//! checkpoints (optimizer state included, so that `--resume` continues where
//! a run stopped); `pretrain segmenter` is in [`super::pretrain_segmenter`].

use anyhow::Context;
use clickbait_edge::detect::{self, SsdConfig};
use clickbait_edge::train::pretrain::PretrainData;
use clickbait_edge::train::voc::VocSet;
use clickbait_edge::train::{checkpoint, AdamParams, Trainer};
use std::path::PathBuf;

/// Arguments of `pretrain`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

/// What to pretrain.
#[derive(clap::Subcommand)]
enum What {
    /// The SSD detector, class-agnostic, on rendered scenes.
    Detector(DetectorArgs),
    /// The click segmenter, on rendered object scenes.
    Segmenter(super::pretrain_segmenter::Args),
}

/// Arguments of `pretrain detector`.
#[derive(clap::Args)]
struct DetectorArgs {
    /// Checkpoint to write (`NAME.safetensors`, with `NAME.json` and
    /// `NAME.adam.safetensors`).
    #[arg(long)]
    out: PathBuf,
    /// Detector configuration: ssd-light, ssd-light-600, ssd-light-fine, ssd-light-fine-600, ssd300-vgg16 or ssd-tiny.
    #[arg(long, default_value = "ssd-light")]
    model: SsdConfig,
    /// Total optimizer steps (a resumed run counts the steps already done).
    #[arg(long, default_value_t = 20_000)]
    steps: u64,
    /// Images per step.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Side of the rendered scenes, in pixels.
    #[arg(long, default_value_t = 300)]
    scene_size: u32,
    /// Seed of the scenes and the augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also jitter the colour of the light: half the time red and blue are
    /// scaled by gains drawn from 1 +- this (0: SSD's jitter alone).
    #[arg(long, default_value_t = 0.0, value_parser = super::parse::light_jitter)]
    light_jitter: f32,
    /// Write a checkpoint every this many steps (and at the end).
    #[arg(long, default_value_t = 250)]
    checkpoint_every: u64,
    /// A PASCAL VOC folder (e.g. VOC2007/, all classes as one) to fill half
    /// of every batch.
    #[arg(long)]
    voc: Option<PathBuf>,
    /// Continue from `--out` (weights, optimizer state, step count).
    #[arg(long)]
    resume: bool,
    /// Start from another detector's checkpoint, of this configuration or
    /// another: every tensor that plays the same part with the same shape is
    /// copied (backbone layers and maps paired in order, so `ssd-light-600`
    /// takes all of `ssd-light` but its second layer, `ssd-light-fine` all
    /// but its new layer and map); the rest keep their fresh
    /// initialisation. Not with `--resume`.
    #[arg(long, conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Also write the final weights here in half precision without the
    /// optimizer state: the file the repository ships.
    #[arg(long)]
    ship: Option<PathBuf>,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Runs the chosen pretraining.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Detector(args) => detector(args),
        What::Segmenter(args) => super::pretrain_segmenter::run(args),
    }
}

fn detector(args: DetectorArgs) -> anyhow::Result<()> {
    let config = args.model;
    let device = detect::device(&args.device)?;
    super::create_parent(&args.out)?;
    let params = AdamParams {
        lr: args.lr,
        ..AdamParams::default()
    };
    // A resumed run's weights come from the earlier command too, whose
    // settings (the learning rate) may differ: its source is kept.
    let (mut trainer, earlier) = if args.resume {
        let resuming = || format!("resuming from {}", args.out.display());
        let earlier = checkpoint::read_metadata(&args.out)
            .with_context(resuming)?
            .source;
        let trainer =
            checkpoint::load_trainer(&args.out, &device, params, args.seed).with_context(resuming)?;
        anyhow::ensure!(
            trainer.config() == config,
            "{} holds {}, not {config}",
            args.out.display(),
            trainer.config()
        );
        (trainer, Some(earlier))
    } else {
        let mut trainer = Trainer::new(config, &device, params, args.seed)?;
        if let Some(init) = &args.init {
            warm_start(&mut trainer, init, &device)?;
        }
        (trainer, None)
    };
    let voc = args
        .voc
        .as_ref()
        .map(|dir| VocSet::open(dir).with_context(|| format!("reading VOC folder {}", dir.display())))
        .transpose()?;
    let voc_note = args
        .voc
        .as_ref()
        .map_or(String::new(), |d| format!(" --voc {}", d.display()));
    let light_note = if args.light_jitter > 0.0 {
        format!(" --light-jitter {}", args.light_jitter)
    } else {
        String::new()
    };
    let init_note = args
        .init
        .as_ref()
        .map_or(String::new(), |f| format!(" --init {}", f.display()));
    let data = PretrainData {
        seed: args.seed,
        batch: args.batch,
        scene_size: args.scene_size,
        voc,
        light: args.light_jitter,
    };
    let start = trainer.adam().steps();
    let command = format!(
        "clickbait-edge pretrain detector --model {config} --steps {} --batch {} --lr {} --scene-size {} --seed {}{light_note}{voc_note}{init_note}",
        args.steps, args.batch, args.lr, args.scene_size, args.seed
    );
    let source = match earlier {
        Some(earlier) if start >= args.steps => earlier,
        Some(earlier) => format!("{earlier}, then {command} --resume"),
        None => command,
    };
    let bar = super::progress::resumed_bar(
        args.steps,
        start,
        "pretrain {bar:40} {pos}/{len} steps, loss {msg}, {per_sec}, eta {eta}",
    )?;
    // Loss averaged over recent steps: single batches are noisy.
    let mut smoothed = None;
    for step in start..args.steps {
        let batch = data.batch(step)?;
        let loss = trainer
            .step(&batch)
            .with_context(|| format!("step {}", step + 1))?;
        let s = smoothed.map_or(loss, |s: f32| 0.98 * s + 0.02 * loss);
        smoothed = Some(s);
        bar.set_message(format!("{s:.3}"));
        bar.inc(1);
        if (step + 1) % args.checkpoint_every == 0 || step + 1 == args.steps {
            checkpoint::save(&trainer, &args.out, &source, true)
                .with_context(|| format!("writing checkpoint {}", args.out.display()))?;
        }
    }
    bar.finish();
    if let Some(ship) = &args.ship {
        checkpoint::ship(&trainer, ship, &source).with_context(|| format!("writing {}", ship.display()))?;
    }
    eprintln!(
        "{} steps of {config} -> {}",
        trainer.adam().steps(),
        args.out.display()
    );
    Ok(())
}

/// Copies into `trainer` what fits of the checkpoint at `init`
/// ([`checkpoint::transplant`]) and says how much that was.
fn warm_start(
    trainer: &mut Trainer,
    init: &std::path::Path,
    device: &candle_core::Device,
) -> anyhow::Result<()> {
    let reading = || format!("reading --init {}", init.display());
    let from = checkpoint::load_trainer(init, device, AdamParams::default(), 0).with_context(reading)?;
    let mut weights = trainer.weights()?;
    let copied = checkpoint::transplant(&from.weights()?, &mut weights);
    anyhow::ensure!(
        !copied.is_empty(),
        "{} ({}) has no tensor that fits {}",
        init.display(),
        from.config(),
        trainer.config()
    );
    trainer.set_weights(&weights)?;
    eprintln!(
        "{} of {} tensors from {} ({}); the rest start fresh",
        copied.len(),
        weights.len(),
        init.display(),
        from.config()
    );
    Ok(())
}

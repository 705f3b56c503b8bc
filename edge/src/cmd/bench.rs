//! `clickbait-edge bench [--json] [--reference-ops]`: median times of the edge's per-frame and
//! per-round work on synthetic frames.

use clickbait_edge::detect::{self, Ssd, SsdConfig};
use clickbait_edge::geometry::BBox;
use clickbait_edge::kernels;
use clickbait_edge::segment::DEFAULT_WEIGHTS;
use clickbait_edge::track::{MedianFlow, MedianFlowParams, Tracker};
use clickbait_edge::train::augment::BatchAugment;
use clickbait_edge::train::online::online_batch;
use clickbait_edge::train::{AdamParams, RoundNorm, Trainer};
use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::time::Instant;

/// Arguments of `bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Detector configuration: ssd-light, ssd-light-600, ssd-light-fine, ssd-light-fine-600, ssd300-vgg16 or ssd-tiny.
    #[arg(long, default_value_t = super::DEFAULT_MODEL)]
    model: SsdConfig,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Timed repetitions of each measurement (after two untimed ones).
    #[arg(long, default_value_t = 10)]
    iters: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Run candle's own ops instead of the CPU kernels, to compare the two
    /// in one build.
    #[arg(long)]
    reference_ops: bool,
    /// Time inference only (train_step_ms, round_frozen_ms and snapshot_ms
    /// are null): for the forward speed of networks too slow to train here.
    #[arg(long)]
    infer_only: bool,
    /// Time each operation alone instead (conv2d, depthwise, max-pool,
    /// BatchNorm, Adam at the light SSD's shapes), with the CPU kernels and
    /// with candle's own ops; `bench/ssd_torch.py --ops` adds PyTorch's.
    #[arg(long)]
    ops: bool,
}

/// A textured frame: random grey-level blocks smoothed into blobs, so that
/// both the detector and the tracker see structure.
fn texture(side: u32, rng: &mut impl Rng) -> RgbImage {
    let cells = side / 8 + 2;
    let grid: Vec<[f32; 3]> = (0..cells * cells)
        .map(|_| [rng.random_range(0.0..255.0), rng.random_range(0.0..255.0), 90.0])
        .collect();
    RgbImage::from_fn(side, side, |x, y| {
        let (fx, fy) = (x as f32 / 8.0, y as f32 / 8.0);
        let (cx, cy) = (fx as u32, fy as u32);
        let (tx, ty) = (fx.fract(), fy.fract());
        let at = |i: u32, j: u32| grid[(j * cells + i) as usize];
        let mix = |c: usize| {
            let top = at(cx, cy)[c] * (1.0 - tx) + at(cx + 1, cy)[c] * tx;
            let bottom = at(cx, cy + 1)[c] * (1.0 - tx) + at(cx + 1, cy + 1)[c] * tx;
            (top * (1.0 - ty) + bottom * ty) as u8
        };
        Rgb([mix(0), mix(1), mix(2)])
    })
}

/// The median and the fastest of `iters` (at least one) timings of `f` in
/// milliseconds, after two warm-up calls. On a shared machine the fastest
/// is the least disturbed run.
pub(super) fn timings_ms(
    iters: usize,
    mut f: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<(f64, f64)> {
    for _ in 0..2 {
        f()?;
    }
    let mut ms = Vec::with_capacity(iters);
    for _ in 0..iters.max(1) {
        let start = Instant::now();
        f()?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok((ms[ms.len() / 2], ms[0]))
}

/// The median of [`timings_ms`].
pub(super) fn median_ms(iters: usize, f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    Ok(timings_ms(iters, f)?.0)
}

/// Times an online round (batch of 4 at the input size, BatchNorm in
/// training mode as issue 5's comparison with PyTorch; `round_frozen_ms`
/// the product's round, with BatchNorm's statistics fixed; `batch_ms` of it
/// builds and augments the batch, `batch_720_ms` the same from a 720 x 720
/// frame), inference on one frame, taking a weight snapshot to publish, a
/// click on a 720 x 720 frame through the shipped segmenter (null without
/// it), and a tracker update on a 720 x 720 frame. Medians, with the fastest
/// training step and inference also as `train_step_min_ms` and
/// `infer_min_ms`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.ops {
        return super::bench_ops::run(args.iters, args.json);
    }
    if args.reference_ops {
        kernels::with_reference_ops(|| measure(args))
    } else {
        measure(args)
    }
}

/// [`run`] with the ops already chosen.
fn measure(args: Args) -> anyhow::Result<()> {
    let config = args.model;
    let device = detect::device(&args.device)?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let side = config.input_size() as u32;
    let frame = texture(side, &mut rng);
    let target = BBox::new(
        side as f64 * 0.4,
        side as f64 * 0.3,
        side as f64 * 0.15,
        side as f64 * 0.1,
    );

    // Issue 5 compares this step with PyTorch's in BatchNorm's training mode.
    let mut trainer =
        Trainer::new(config, &device, AdamParams::default(), 1)?.with_round_norm(RoundNorm::Batch);
    // Learned parameters only, not BatchNorm's running statistics.
    let params: usize = trainer
        .shapes()
        .iter()
        .filter(|(name, _)| !name.contains("running_"))
        .map(|(_, dims)| dims.iter().product::<usize>())
        .sum();
    let batch_ms = median_ms(args.iters, || {
        online_batch(&frame, target, side, BatchAugment::default(), None, &mut rng);
        Ok(())
    })?;
    // The same from a 720-line frame, as rounds on the scenarios' frames.
    let big = texture(720, &mut rng);
    let big_target = BBox::new(288.0, 216.0, 108.0, 72.0);
    let batch_720_ms = median_ms(args.iters, || {
        online_batch(&big, big_target, side, BatchAugment::default(), None, &mut rng);
        Ok(())
    })?;
    let train_step = (!args.infer_only)
        .then(|| timings_ms(args.iters, || Ok(trainer.round(&frame, target).map(drop)?)))
        .transpose()?;
    // The product's round: BatchNorm's statistics fixed (`RoundNorm::Frozen`).
    let round_frozen_ms = (!args.infer_only)
        .then(|| {
            let mut frozen =
                Trainer::new(config, &device, AdamParams::default(), 1)?.with_round_norm(RoundNorm::Frozen);
            median_ms(args.iters, || Ok(frozen.round(&frame, target).map(drop)?))
        })
        .transpose()?;
    let detector = trainer.snapshot()?;
    let (infer_ms, infer_min_ms) = timings_ms(args.iters, || Ok(detector.detect(&frame).map(drop)?))?;
    let snapshot_ms = (!args.infer_only)
        .then(|| median_ms(args.iters, || Ok(trainer.snapshot().map(drop)?)))
        .transpose()?;
    let gmacs = Ssd::macs(config) as f64 / 1e9;

    // A click on the 720-line frame, when the shipped segmenter is there.
    let weights = std::path::Path::new(DEFAULT_WEIGHTS);
    let segment_ms = weights
        .exists()
        .then(|| {
            let segmenter = super::segment::load(weights, &device)?;
            median_ms(args.iters, || {
                Ok(segmenter.box_for_click(&big, big_target.center()).map(drop)?)
            })
        })
        .transpose()?;

    let mut tracker = MedianFlow::new(MedianFlowParams::default());
    tracker.init(&big, BBox::new(300.0, 300.0, 60.0, 60.0))?;
    let shifted: Vec<RgbImage> = (1..=2)
        .map(|s| RgbImage::from_fn(720, 720, |x, y| *big.get_pixel(x.saturating_sub(s), y)))
        .collect();
    let mut next = 0;
    let track_ms = median_ms(args.iters, || {
        // Alternating between two shifted frames keeps the target in view.
        next = 1 - next;
        tracker
            .update(&shifted[next])
            .map(drop)
            .or_else(|_| tracker.init(&big, BBox::new(300.0, 300.0, 60.0, 60.0)))?;
        Ok(())
    })?;

    let summary = json!({
        "model": config.name(),
        "device": args.device,
        "train_step_ms": train_step.map(|(median, _)| median),
        "train_step_min_ms": train_step.map(|(_, min)| min),
        "round_frozen_ms": round_frozen_ms,
        "infer_ms": infer_ms,
        "infer_min_ms": infer_min_ms,
        "segment_ms": segment_ms,
        "track_ms": track_ms,
        "snapshot_ms": snapshot_ms,
        "batch_ms": batch_ms,
        "batch_720_ms": batch_720_ms,
        "input_size": config.input_size(),
        "gmacs_per_image": gmacs,
        // Two FLOPs per multiply-add, over the whole detect() call.
        "infer_gflops": 2.0 * gmacs / infer_ms * 1e3,
        "params": params,
        "threads": candle_core::utils::get_num_threads(),
        "ops": if kernels::serve(&device) { "kernels" } else { "candle" },
    });
    if args.json {
        super::print_json(&summary)
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        Ok(())
    }
}

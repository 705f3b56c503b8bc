//! `clickbait-edge inspect --seq DIR [--model NAME] [--json]`.

use clickbait_edge::detect::encoding::coverage;
use clickbait_edge::detect::SsdConfig;
use clickbait_edge::geometry::BBox;
use clickbait_edge::sequence::FrameRange;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (img/ + groundtruth.txt).
    #[arg(long)]
    seq: PathBuf,
    /// Only frames A..B of the folder (1-based, inclusive; `A..` to its
    /// last frame).
    #[arg(long, value_name = "A..B")]
    frames: Option<FrameRange>,
    /// Detector whose default boxes the targets are held against
    /// (`prior_coverage`: the share of targets one of its boxes fits at
    /// SSD's matching IoU 0.5, frames resized to its input).
    #[arg(long, default_value_t = super::DEFAULT_MODEL)]
    model: SsdConfig,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Validates the folder and prints its summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = super::open_sequence(&args.seq, args.frames)?;
    let (width, height) = seq.size();
    let target_frames = seq.groundtruth().iter().filter(|b| b.is_some()).count();
    let sizes: Vec<f64> = seq.groundtruth().iter().flatten().map(|b| b.w.max(b.h)).collect();
    let min_size = sizes.iter().copied().fold(f64::INFINITY, f64::min);
    let max_size = sizes.iter().copied().fold(0.0, f64::max);
    let config = args.model;
    let (w, h) = (f64::from(width), f64::from(height));
    let relative: Vec<BBox> = seq
        .groundtruth()
        .iter()
        .flatten()
        .map(|b| b.relative_to(w, h))
        .collect();
    let prior_coverage = coverage(&config.priors().generate(), &relative);
    // Frames with a look-alike in view, where the folder marks them.
    let lookalike_frames = seq
        .lookalikes()
        .map(|frames| frames.iter().filter(|boxes| !boxes.is_empty()).count());
    let summary = json!({
        "frames": seq.len(),
        "width": width,
        "height": height,
        "target_frames": target_frames,
        "min_target_size": if sizes.is_empty() { None } else { Some(min_size) },
        "max_target_size": if sizes.is_empty() { None } else { Some(max_size) },
        "prior_coverage": prior_coverage,
        "lookalike_frames": lookalike_frames,
        "metadata": seq.metadata(),
    });
    if args.json {
        super::print_json(&summary)
    } else {
        println!(
            "{}: {} frames of {width}x{height}, target in {target_frames}, target size {min_size:.0}..{max_size:.0} px, {} fitted by a default box of {}",
            args.seq.display(),
            seq.len(),
            prior_coverage.map_or("none".into(), |c| format!("{:.0} %", 100.0 * c)),
            config.name(),
        );
        if let Some(n) = lookalike_frames {
            println!("look-alikes of the target in view in {n} frames");
        }
        Ok(())
    }
}

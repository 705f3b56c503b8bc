//! `clickbait-edge inspect --seq DIR [--json]`.

use anyhow::Context;
use clickbait_edge::sequence::Sequence;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (img/ + groundtruth.txt).
    #[arg(long)]
    seq: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Validates the folder and prints its summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = Sequence::open(&args.seq)
        .with_context(|| format!("reading sequence folder {}", args.seq.display()))?;
    let (width, height) = seq.size();
    let target_frames = seq.groundtruth().iter().filter(|b| b.is_some()).count();
    let sizes: Vec<f64> = seq.groundtruth().iter().flatten().map(|b| b.w.max(b.h)).collect();
    let min_size = sizes.iter().copied().fold(f64::INFINITY, f64::min);
    let max_size = sizes.iter().copied().fold(0.0, f64::max);
    let summary = json!({
        "frames": seq.len(),
        "width": width,
        "height": height,
        "target_frames": target_frames,
        "min_target_size": if sizes.is_empty() { None } else { Some(min_size) },
        "max_target_size": if sizes.is_empty() { None } else { Some(max_size) },
        "metadata": seq.metadata(),
    });
    if args.json {
        super::print_json(&summary)
    } else {
        println!(
            "{}: {} frames of {width}x{height}, target in {target_frames}, target size {min_size:.0}..{max_size:.0} px",
            args.seq.display(),
            seq.len()
        );
        Ok(())
    }
}

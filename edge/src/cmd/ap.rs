//! `clickbait-edge ap --detections FILE.csv --seq DIR [--json]`.

use anyhow::Context;
use clickbait_edge::metrics::{read_detections, voc07_ap};
use clickbait_edge::sequence::Sequence;
use std::path::PathBuf;

/// Arguments of `ap`.
#[derive(clap::Args)]
pub struct Args {
    /// Detections CSV (`frame,score,x,y,w,h`, frame 1-based), as `detect` writes it.
    #[arg(long)]
    detections: PathBuf,
    /// Sequence folder whose ground truth the detections are scored against.
    #[arg(long)]
    seq: PathBuf,
    /// Print one JSON object `{"ap", "positives", "detections"}` instead of text.
    #[arg(long)]
    json: bool,
}

/// Scores the detections with VOC2007 11-point AP and prints the result.
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = Sequence::open(&args.seq)
        .with_context(|| format!("reading sequence folder {}", args.seq.display()))?;
    let detections = read_detections(&args.detections, seq.len()).context("reading detections")?;
    let result = voc07_ap(seq.groundtruth(), &detections);
    if args.json {
        super::print_json(&serde_json::to_value(result)?)
    } else {
        println!(
            "AP {:.4} ({} detections, {} target frames)",
            result.ap, result.detections, result.positives
        );
        Ok(())
    }
}

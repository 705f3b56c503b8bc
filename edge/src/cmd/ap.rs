//! `clickbait-edge ap --detections FILE.csv --seq DIR [--json]`.

use anyhow::Context;
use clickbait_edge::metrics::{lookalike_confusion, read_detections, voc07_ap};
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
    /// Print one JSON object `{"ap", "positives", "detections"}` instead of
    /// text; with a folder that marks its look-alikes (`lookalikes.txt`), also
    /// `"lookalikes": {"ap_without_lookalikes", "on_lookalikes", "top_true",
    /// "top_lookalikes", "top_other"}`.
    #[arg(long)]
    json: bool,
}

/// Scores the detections with VOC2007 11-point AP and prints the result.
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = Sequence::open(&args.seq)
        .with_context(|| format!("reading sequence folder {}", args.seq.display()))?;
    let detections = read_detections(&args.detections, seq.len()).context("reading detections")?;
    let result = voc07_ap(seq.groundtruth(), &detections);
    let confusion = seq
        .lookalikes()
        .map(|lookalikes| lookalike_confusion(seq.groundtruth(), lookalikes, &detections));
    if args.json {
        let mut json = serde_json::to_value(result)?;
        if let Some(c) = confusion {
            json["lookalikes"] = serde_json::to_value(c)?;
        }
        return super::print_json(&json);
    }
    println!(
        "AP {:.4} ({} detections, {} target frames)",
        result.ap, result.detections, result.positives
    );
    if let Some(c) = confusion {
        println!(
            "look-alikes: AP {:.4} without the {} detections on them; of the {} best-scored detections, {} hit the target, {} a look-alike, {} elsewhere",
            c.ap_without_lookalikes, c.on_lookalikes, result.positives, c.top_true, c.top_lookalikes, c.top_other
        );
    }
    Ok(())
}

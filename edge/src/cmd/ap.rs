//! `clickbait-edge ap --detections FILE.csv --seq DIR [--json]`.

use anyhow::Context;
use clickbait_edge::metrics::{lookalike_confusion, read_detections, voc07_ap, Detection};
use clickbait_edge::sequence::FrameRange;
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
    /// Score only frames A..B of the folder (1-based, inclusive; `A..` to
    /// its last frame): the detections on other frames are left out.
    #[arg(long, value_name = "A..B")]
    frames: Option<FrameRange>,
    /// Print one JSON object `{"ap", "positives", "detections"}` instead of
    /// text; with a folder that marks its look-alikes (`lookalikes.txt`), also
    /// `"lookalikes": {"ap_without_lookalikes", "on_lookalikes", "top_true",
    /// "top_lookalikes", "top_other"}`.
    #[arg(long)]
    json: bool,
}

/// Scores the detections with VOC2007 11-point AP and prints the result.
pub fn run(args: Args) -> anyhow::Result<()> {
    // The CSV numbers frames in the whole folder, whatever part is scored.
    let folder = super::open_sequence(&args.seq, None)?;
    let detections = read_detections(&args.detections, folder.len()).context("reading detections")?;
    let seq = match args.frames {
        Some(range) => super::open_sequence(&args.seq, Some(range))?,
        None => folder,
    };
    let (first, len) = (seq.first_frame(), seq.len());
    let detections: Vec<Detection> = detections
        .into_iter()
        .filter(|d| (first..first + len).contains(&d.index))
        .map(|d| Detection {
            index: d.index - first,
            ..d
        })
        .collect();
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

//! `clickbait-edge track --seq DIR [--init gt|click] [--json]`: the scripted
//! user replays a sequence folder through Median Flow.

use anyhow::{bail, Context};
use clickbait_edge::sequence::Sequence;
use clickbait_edge::track::{replay, MedianFlow, MedianFlowParams};
use serde_json::json;
use std::path::PathBuf;

/// Where the box a click restarts the tracker from comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Init {
    /// The ground-truth box.
    Gt,
    /// The segmenter's box for a click at the ground-truth centre.
    Click,
}

/// Arguments of `track`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (img/ + groundtruth.txt).
    #[arg(long)]
    seq: PathBuf,
    /// Box each click starts the tracker from.
    #[arg(long, value_enum, default_value_t = Init::Gt)]
    init: Init,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Run OpenCV's Median Flow settings without this project's additions
    /// (for measuring what each addition brings).
    #[arg(long, hide = true)]
    opencv_params: bool,
}

/// Replays the folder and prints the contract's figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.init == Init::Click {
        bail!("--init click needs the click segmenter, which is not built yet (issue 6); use --init gt");
    }
    let seq = Sequence::open(&args.seq)
        .with_context(|| format!("reading sequence folder {}", args.seq.display()))?;
    let params = if args.opencv_params {
        MedianFlowParams::opencv()
    } else {
        MedianFlowParams::default()
    };
    let mut tracker = MedianFlow::new(params);
    let run = replay(&seq, &mut tracker, |_, truth| truth)
        .with_context(|| format!("replaying {}", args.seq.display()))?;
    let summary = json!({
        "frames": seq.len(),
        "target_frames": run.target_frames,
        "scored_frames": run.scored_frames(),
        "clicks": run.clicks(),
        "mean_iou": run.mean_iou(),
        "success_050": run.success(0.5),
        "fps": run.calls_per_second(),
    });
    if args.json {
        super::print_json(&summary)
    } else {
        println!(
            "{}: {} clicks over {} target frames, {} scored, mean IoU {:.3}, success@0.5 {:.3}, {:.0} fps",
            args.seq.display(),
            run.clicks(),
            run.target_frames,
            run.scored_frames(),
            run.mean_iou().unwrap_or(0.0),
            run.success(0.5).unwrap_or(0.0),
            run.calls_per_second(),
        );
        Ok(())
    }
}

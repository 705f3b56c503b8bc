//! `clickbait-edge detect --seq DIR [--weights FILE] --out FILE.csv`: the
//! detector on every frame of a sequence folder, as a detections CSV.

use anyhow::Context;
use clickbait_edge::detect;
use clickbait_edge::metrics::detections::{write_detections, Detection};
use clickbait_edge::sequence::Sequence;
use clickbait_edge::train::checkpoint;
use std::path::PathBuf;

/// Arguments of `detect`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (img/ + groundtruth.txt).
    #[arg(long)]
    seq: PathBuf,
    /// Checkpoint (`NAME.safetensors` with its `NAME.json` sidecar); the
    /// shipped default weights (`models/ssd-light-fine.safetensors`) by default.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Detections CSV to write (`frame,score,x,y,w,h`).
    #[arg(long)]
    out: PathBuf,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Detects objects in every frame and writes the boxes after NMS with score
/// at least 0.01 ([`detect::detector::MIN_SCORE`]).
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = Sequence::open(&args.seq)
        .with_context(|| format!("reading sequence folder {}", args.seq.display()))?;
    let device = detect::device(&args.device)?;
    let weights = super::detector_weights(args.weights)?;
    let detector = checkpoint::load_detector(&weights, &device)
        .with_context(|| format!("loading weights {}", weights.display()))?;
    let bar = super::progress::bar(
        seq.len() as u64,
        "detect {bar:40} {pos}/{len} frames, {per_sec}, eta {eta}",
    )?;
    let mut detections = Vec::new();
    for index in 0..seq.len() {
        let frame = seq.frame(index)?;
        let boxes = detector
            .detect(&frame)
            .with_context(|| format!("detecting in frame {}", index + 1))?;
        detections.extend(boxes.into_iter().map(|b| Detection {
            index,
            score: b.score,
            bbox: b.bbox,
        }));
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_detections(&args.out, &detections)?;
    eprintln!(
        "{} detections in {} frames -> {}",
        detections.len(),
        seq.len(),
        args.out.display()
    );
    Ok(())
}

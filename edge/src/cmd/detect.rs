//! `clickbait-edge detect --seq DIR [--weights FILE] --out FILE.csv`: the
//! detector on every frame of a sequence folder, as a detections CSV.

use anyhow::Context;
use clickbait_edge::detect::{self, detector::MIN_SCORE};
use clickbait_edge::metrics::detections::{write_detections, Detection};
use clickbait_edge::sequence::FrameRange;
use clickbait_edge::train::checkpoint;
use std::path::PathBuf;

/// Arguments of `detect`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (the folder holding img/); its ground truth, if any,
    /// is not read, so unlabelled footage works.
    #[arg(long)]
    seq: PathBuf,
    /// Only frames A..B of the folder (1-based, inclusive; `A..` to its
    /// last frame). The CSV keeps the folder's frame numbers.
    #[arg(long, value_name = "A..B")]
    frames: Option<FrameRange>,
    /// Checkpoint (`NAME.safetensors` with its `NAME.json` sidecar); the
    /// shipped default weights (`models/ssd-light-fine.safetensors`) by default.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Detections CSV to write (`frame,score,x,y,w,h`, frame 1-based).
    #[arg(long)]
    out: PathBuf,
    /// Least score of a box written. The default keeps every box after NMS
    /// (up to 200 a frame, most of them near 0.01), which is what `ap`
    /// needs: low-scored boxes still add recall at the end of the ranking.
    /// To look at the detections, 0.3 or more keeps a few boxes a frame.
    #[arg(long, default_value_t = MIN_SCORE, value_parser = super::parse::score)]
    min_score: f64,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Detects objects in every frame and writes the boxes after NMS with score
/// at least `--min-score`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = super::open_unlabelled(&args.seq, args.frames)?;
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
        let in_folder = seq.first_frame() + index;
        let boxes = detector
            .detect(&frame)
            .with_context(|| format!("detecting in frame {}", in_folder + 1))?;
        detections.extend(
            boxes
                .into_iter()
                .filter(|b| b.score >= args.min_score)
                .map(|b| Detection {
                    index: in_folder,
                    score: b.score,
                    bbox: b.bbox,
                }),
        );
        bar.inc(1);
    }
    bar.finish_and_clear();
    super::create_parent(&args.out)?;
    write_detections(&args.out, &detections)?;
    eprintln!(
        "{} detections with score >= {} in {} frames -> {}",
        detections.len(),
        args.min_score,
        seq.len(),
        args.out.display()
    );
    Ok(())
}

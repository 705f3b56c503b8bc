//! `clickbait-edge segment`: the click segmenter on a sequence folder
//! (`--seq DIR`: a click at each target frame's ground-truth centre, the box
//! scored against the ground truth) or on one image (`--image FILE --click X,Y`).

use anyhow::{bail, Context};
use clickbait_edge::detect;
use clickbait_edge::segment::{Segmenter, DEFAULT_WEIGHTS};
use clickbait_edge::sequence::Sequence;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `segment`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (img/ + groundtruth.txt) to score.
    #[arg(long, required_unless_present = "image", conflicts_with = "image")]
    seq: Option<PathBuf>,
    /// One image to segment a click on.
    #[arg(long, requires = "click")]
    image: Option<PathBuf>,
    /// The click on `--image`, `X,Y` in pixels.
    #[arg(long, value_parser = parse_click)]
    click: Option<(f64, f64)>,
    /// Segmenter weights; the shipped models/segmenter.safetensors by default.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Device: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// `X,Y` -> (x, y).
fn parse_click(s: &str) -> Result<(f64, f64), String> {
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .map_err(|_| format!("{v:?} is not a number"))
    };
    match s.split_once(',') {
        Some((x, y)) => Ok((parse(x)?, parse(y)?)),
        None => Err(format!("{s:?} is not X,Y")),
    }
}

/// Loads the weights, saying how to make them when they are missing (also
/// for `track --init click`).
pub(super) fn load(path: &Path, device: &candle_core::Device) -> anyhow::Result<Segmenter> {
    if !path.exists() {
        bail!(
            "no segmenter weights at {}: make them with `clickbait-edge pretrain segmenter --out {}`",
            path.display(),
            path.display()
        );
    }
    Segmenter::load(path, device).with_context(|| format!("loading segmenter weights {}", path.display()))
}

/// Median of a non-empty list.
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// Segments and prints the contract's figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = detect::device(&args.device)?;
    let weights = args.weights.unwrap_or_else(|| PathBuf::from(DEFAULT_WEIGHTS));
    let segmenter = load(&weights, &device)?;
    let summary = match (&args.seq, &args.image, args.click) {
        (Some(dir), _, _) => score_sequence(&segmenter, dir)?,
        (None, Some(file), Some(click)) => {
            let image = image::open(file)
                .with_context(|| format!("reading {}", file.display()))?
                .to_rgb8();
            let r = segmenter.box_for_click(&image, click)?;
            json!({"box": [r.bbox.x, r.bbox.y, r.bbox.w, r.bbox.h], "ms": r.ms, "windows": r.windows})
        }
        _ => bail!("give --seq DIR, or --image FILE with --click X,Y"),
    };
    if args.json {
        super::print_json(&summary)
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        Ok(())
    }
}

/// A click at every target frame's ground-truth centre; IoU of the final box
/// (and, as `mean_region_iou`, of the region's box before the fallback and
/// enlargement rules) with the truth. `ms_per_click` is the mean over clicks
/// of [`Segmenter::box_for_click`]'s own time (frame decoding excluded),
/// after one untimed warm-up click.
fn score_sequence(segmenter: &Segmenter, dir: &Path) -> anyhow::Result<serde_json::Value> {
    let seq = Sequence::open(dir).with_context(|| format!("reading sequence folder {}", dir.display()))?;
    let (mut ious, mut region_ious, mut ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut windows = 0;
    for (i, truth) in seq.groundtruth().iter().enumerate() {
        let Some(truth) = truth else { continue };
        let frame = seq
            .frame(i)
            .with_context(|| format!("reading frame {} of {}", i + 1, dir.display()))?;
        let (w, h) = frame.dimensions();
        let (cx, cy) = truth.center();
        let click = (cx.clamp(0.0, w as f64 - 1e-6), cy.clamp(0.0, h as f64 - 1e-6));
        if ms.is_empty() {
            segmenter.box_for_click(&frame, click)?;
        }
        let r = segmenter
            .box_for_click(&frame, click)
            .with_context(|| format!("frame {}", i + 1))?;
        ious.push(r.bbox.iou(truth));
        region_ious.push(r.region.map_or(0.0, |b| b.iou(truth)));
        ms.push(r.ms);
        windows += r.windows;
    }
    if ious.is_empty() {
        bail!("{}: no frame has the target", dir.display());
    }
    let n = ious.len() as f64;
    Ok(json!({
        "frames": ious.len(),
        "mean_box_iou": ious.iter().sum::<f64>() / n,
        "median_box_iou": median(ious),
        "ms_per_click": ms.iter().sum::<f64>() / n,
        "mean_region_iou": region_ious.iter().sum::<f64>() / n,
        "windows_per_click": windows as f64 / n,
        "max_ms": ms.iter().copied().fold(0.0, f64::max),
    }))
}

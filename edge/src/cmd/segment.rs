//! `clickbait-edge segment`: the click segmenter on a sequence folder
//! (`--seq DIR`: a click at each target frame's ground-truth centre, the box
//! scored against the ground truth) or on one image (`--image FILE --click X,Y`,
//! with `--out FILE.png` to see the mask and boxes drawn on it).

use anyhow::{bail, Context};
use clickbait_edge::detect;
use clickbait_edge::geometry::BBox;
use clickbait_edge::segment::{overlay, Segmenter, DEFAULT_WEIGHTS};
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
    /// With `--image`: write the image with the click, the mask, the window,
    /// the tight box (green) and the training box (yellow) drawn on it.
    #[arg(long, requires = "image")]
    out: Option<PathBuf>,
    /// With `--seq`: write one CSV line per click (`frame,truth_w,truth_h,
    /// tight_x,tight_y,tight_w,tight_h,tight_iou,box_iou,windows`; frame
    /// 1-based), to see where by target size the boxes go wrong.
    #[arg(long, requires = "seq")]
    csv: Option<PathBuf>,
    /// With `--seq`: click on every Nth target frame only.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// Windows each click looks at, each twice the last's side (the region
    /// the network is surest of wins).
    #[arg(long, default_value_t = clickbait_edge::segment::SCALES)]
    scales: usize,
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
    let segmenter = load(&weights, &device)?.with_scales(args.scales);
    let summary = match (&args.seq, &args.image, args.click) {
        (Some(dir), _, _) => score_sequence(&segmenter, dir, args.every as usize, args.csv.as_deref())?,
        (None, Some(file), Some(click)) => one_click(&segmenter, file, click, args.out.as_deref())?,
        _ => bail!("give --seq DIR, or --image FILE with --click X,Y"),
    };
    if args.json {
        super::print_json(&summary)
    } else {
        println!("{}", describe(&summary));
        Ok(())
    }
}

/// One click on one image, drawn to `out` when given.
fn one_click(
    segmenter: &Segmenter,
    file: &Path,
    click: (f64, f64),
    out: Option<&Path>,
) -> anyhow::Result<serde_json::Value> {
    let image = image::open(file)
        .with_context(|| format!("reading {}", file.display()))?
        .to_rgb8();
    let r = segmenter.box_for_click(&image, click)?;
    if let Some(out) = out {
        super::create_parent(out)?;
        overlay::draw(&image, click, &r)
            .save(out)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    let b = |b: BBox| json!([b.x, b.y, b.w, b.h]);
    Ok(json!({"box": b(r.bbox), "tight_box": b(r.tight), "ms": r.ms, "windows": r.windows}))
}

/// The summary as lines for a person.
fn describe(summary: &serde_json::Value) -> String {
    let f = |key: &str| summary[key].as_f64().unwrap_or(f64::NAN);
    let b = |key: &str| {
        let v: Vec<String> = (0..4)
            .map(|i| format!("{:.0}", summary[key][i].as_f64().unwrap_or(f64::NAN)))
            .collect();
        v.join(",")
    };
    if summary.get("box").is_some() {
        format!(
            "training box {} (x,y,w,h), tight box {}\n{} window(s), {:.1} ms",
            b("box"),
            b("tight_box"),
            summary["windows"],
            f("ms")
        )
    } else {
        format!(
            "{} clicks: tight-box IoU mean {:.3}; training-box IoU mean {:.3}, median {:.3}\n{:.2} windows and {:.1} ms per click (slowest {:.1} ms)",
            summary["frames"],
            f("mean_tight_iou"),
            f("mean_box_iou"),
            f("median_box_iou"),
            f("windows_per_click"),
            f("ms_per_click"),
            f("max_ms")
        )
    }
}

/// A click at every `every`th target frame's ground-truth centre; IoU of the
/// final box, of the tight box before the +20 % rule (`mean_tight_iou`) and,
/// as `mean_region_iou`, of the region's box (0 where the mask was empty)
/// with the truth. `ms_per_click` is the mean over clicks
/// of [`Segmenter::box_for_click`]'s own time (frame decoding excluded),
/// after one untimed warm-up click.
fn score_sequence(
    segmenter: &Segmenter,
    dir: &Path,
    every: usize,
    csv: Option<&Path>,
) -> anyhow::Result<serde_json::Value> {
    let seq = Sequence::open(dir).with_context(|| format!("reading sequence folder {}", dir.display()))?;
    let mut lines =
        String::from("frame,truth_w,truth_h,tight_x,tight_y,tight_w,tight_h,tight_iou,box_iou,windows\n");
    let (mut ious, mut tight_ious, mut region_ious, mut ms) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut windows = 0;
    let targets = seq
        .groundtruth()
        .iter()
        .enumerate()
        .filter_map(|(i, t)| Some((i, (*t)?)));
    for (i, truth) in targets.step_by(every) {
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
        ious.push(r.bbox.iou(&truth));
        tight_ious.push(r.tight.iou(&truth));
        region_ious.push(r.region.map_or(0.0, |b| b.iou(&truth)));
        ms.push(r.ms);
        windows += r.windows;
        let t = r.tight;
        lines += &format!(
            "{},{},{},{},{},{},{},{:.4},{:.4},{}\n",
            i + 1,
            truth.w,
            truth.h,
            t.x,
            t.y,
            t.w,
            t.h,
            t.iou(&truth),
            r.bbox.iou(&truth),
            r.windows
        );
    }
    if let Some(csv) = csv {
        super::create_parent(csv)?;
        std::fs::write(csv, lines).with_context(|| format!("writing {}", csv.display()))?;
    }
    if ious.is_empty() {
        bail!("{}: no frame has the target", dir.display());
    }
    let n = ious.len() as f64;
    Ok(json!({
        "frames": ious.len(),
        "mean_box_iou": ious.iter().sum::<f64>() / n,
        "median_box_iou": median(ious),
        "mean_tight_iou": tight_ious.iter().sum::<f64>() / n,
        "ms_per_click": ms.iter().sum::<f64>() / n,
        "mean_region_iou": region_ious.iter().sum::<f64>() / n,
        "windows_per_click": windows as f64 / n,
        "max_ms": ms.iter().copied().fold(0.0, f64::max),
    }))
}

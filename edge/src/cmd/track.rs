//! `clickbait-edge track --seq DIR [--init gt|click|region] [--restart-every N] [--json]`:
//! the scripted user replays a sequence folder through Median Flow; with
//! `--init-box X,Y,W,H` the tracker follows one box instead, on footage with
//! or without ground truth.

use anyhow::Context;
use clickbait_edge::detect;
use clickbait_edge::geometry::BBox;
use clickbait_edge::segment::{SegmentError, DEFAULT_WEIGHTS};
use clickbait_edge::sequence::{FrameRange, Sequence};
use clickbait_edge::track::{follow, replay_with, MedianFlow, MedianFlowParams, Replay, Restart};
use serde_json::json;
use std::convert::Infallible;
use std::path::PathBuf;

/// Where the box a click restarts the tracker from comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Init {
    /// The ground-truth box.
    Gt,
    /// The segmenter's box for a click at the ground-truth centre.
    Click,
    /// The segmenter's tight box for that click (the clicked region grown
    /// 5 %, as `toot --tight-start` starts the tracker from).
    Region,
}

/// Arguments of `track`.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder (img/ + groundtruth.txt; with --init-box the ground
    /// truth is not needed).
    #[arg(long)]
    seq: PathBuf,
    /// Only frames A..B of the folder (1-based, inclusive; `A..` to its
    /// last frame); --records keeps the folder's frame numbers.
    #[arg(long, value_name = "A..B")]
    frames: Option<FrameRange>,
    /// Box each click starts the tracker from.
    #[arg(long, value_enum, default_value_t = Init::Gt)]
    init: Init,
    /// No scripted user: start the tracker on the first frame from this box
    /// (pixels) and follow it until it fails. Nothing is scored, so
    /// unlabelled footage works; prints the frames tracked and where the
    /// target was lost.
    #[arg(long, value_name = "X,Y,W,H", value_parser = super::parse::bbox,
          conflicts_with_all = ["init", "restart_every"])]
    init_box: Option<BBox>,
    /// Segmenter weights for `--init click|region`; the shipped
    /// models/segmenter.safetensors by default.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Device of the segmenter: cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Also write one CSV line per frame (`frame,clicked,x,y,w,h,failure,iou`;
    /// frame 1-based; the box is the tracker's, empty when it failed or did
    /// not run; iou on scored frames) to this file.
    #[arg(long)]
    records: Option<PathBuf>,
    /// Threads each tracker update shares its points over (the result is
    /// the same for any number); by default the cores, at most 4.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
    /// Instead of the scripted user's restarts after each loss, restart the
    /// tracker every N frames (at the next target frame), and only then;
    /// frames after a failure score 0. Every tracker is scored on the same
    /// frames at the same track ages, so their accuracy compares without
    /// the restarts' fresh boxes.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    restart_every: Option<u32>,
    /// Print one JSON object instead of text: `frames`, `target_frames`,
    /// `scored_frames` (target frames that are not click frames),
    /// `clicks`, `mean_iou` and `success_050` (the share of scored frames at
    /// IoU >= 0.5), `fps` (tracker inits and updates per second of their own
    /// time), `threads`. With --init-box: `frames`, `tracked_frames`,
    /// `lost_at` (the 1-based frame of the first failure, or null), `fps`,
    /// `threads`.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    tuning: Tuning,
}

/// Hidden switches over the tracker's settings, for measuring what each of
/// this project's additions to Median Flow brings.
#[derive(clap::Args)]
struct Tuning {
    /// Start from OpenCV's settings instead of this project's defaults.
    #[arg(long, hide = true)]
    opencv_params: bool,
    /// Half side of the flow window.
    #[arg(long, hide = true)]
    window_radius: Option<usize>,
    /// Half side of the flow window on the finest level; 0 for the same as
    /// on the others.
    #[arg(long, hide = true)]
    finest_window_radius: Option<usize>,
    /// Side of the cells sharing the coarse levels' searches, in samples;
    /// 0 for none.
    #[arg(long, hide = true)]
    coarse_cell: Option<f32>,
    /// Pyramid levels.
    #[arg(long, hide = true)]
    levels: Option<usize>,
    /// Search area margin in box sides; 0 or less for the whole frame.
    #[arg(long, hide = true)]
    search_margin: Option<f64>,
    /// Fit the NCC patches to the box.
    #[arg(long, hide = true)]
    ncc_fits_box: Option<bool>,
    /// Fit the flow window to the box.
    #[arg(long, hide = true)]
    window_fits_box: Option<bool>,
    /// Fail when the median forward-backward error exceeds this (pixels).
    #[arg(long, hide = true)]
    max_fb_median: Option<f32>,
    /// Measure the scale between the flows' anchors.
    #[arg(long, hide = true)]
    anchored_scale: Option<bool>,
    /// Fail when the box's size changes by more than this factor in one
    /// frame; 0 for never.
    #[arg(long, hide = true)]
    max_zoom: Option<f32>,
    /// Compare NCC patches on the coarsest level where they keep this many
    /// samples across; 0 for the frame itself.
    #[arg(long, hide = true)]
    ncc_min_samples: Option<usize>,
    /// Drift correction's reach against the start frame's template, in box
    /// sides; 0 for none.
    #[arg(long, hide = true)]
    reanchor: Option<f64>,
    /// Share of each step's box content the drift correction's template
    /// takes; 0 for the start frame's content throughout.
    #[arg(long, hide = true)]
    template_update: Option<f32>,
    /// Pyramid levels of the second search after a failed step; 0 for none.
    #[arg(long, hide = true)]
    fallback_levels: Option<usize>,
    /// Half side of the flow windows of the last search after a failed
    /// step; 0 for none.
    #[arg(long, hide = true)]
    fallback_window_radius: Option<usize>,
    /// Least NCC with the template at which a failed step is re-detected;
    /// 0 for never.
    #[arg(long, hide = true)]
    redetect: Option<f32>,
    /// Least share of the points the flow must find; 0 for any number.
    #[arg(long, hide = true)]
    min_found: Option<f32>,
}

impl Tuning {
    fn params(&self) -> MedianFlowParams {
        let mut p = if self.opencv_params {
            MedianFlowParams::opencv()
        } else {
            MedianFlowParams::default()
        };
        p.flow.window_radius = self.window_radius.unwrap_or(p.flow.window_radius);
        p.flow.levels = self.levels.unwrap_or(p.flow.levels);
        if let Some(radius) = self.finest_window_radius {
            p.flow.finest_window_radius = (radius > 0).then_some(radius);
        }
        if let Some(side) = self.coarse_cell {
            p.flow.coarse_cell = (side > 0.0).then_some(side);
        }
        if let Some(margin) = self.search_margin {
            p.search_margin = (margin > 0.0).then_some(margin);
        }
        p.ncc_fits_box = self.ncc_fits_box.unwrap_or(p.ncc_fits_box);
        p.window_fits_box = self.window_fits_box.unwrap_or(p.window_fits_box);
        p.max_fb_median = self.max_fb_median.or(p.max_fb_median);
        p.anchored_scale = self.anchored_scale.unwrap_or(p.anchored_scale);
        if let Some(zoom) = self.max_zoom {
            p.max_zoom = (zoom > 0.0).then_some(zoom);
        }
        if let Some(samples) = self.ncc_min_samples {
            p.ncc_min_samples = (samples > 0).then_some(samples);
        }
        if let Some(reach) = self.reanchor {
            p.reanchor = (reach > 0.0).then_some(reach);
        }
        if let Some(share) = self.template_update {
            p.template_update = (share > 0.0).then_some(share);
        }
        if let Some(levels) = self.fallback_levels {
            p.fallback_levels = (levels > 0).then_some(levels);
        }
        if let Some(radius) = self.fallback_window_radius {
            p.fallback_window_radius = (radius > 0).then_some(radius);
        }
        if let Some(least) = self.redetect {
            p.redetect = (least > 0.0).then_some(least);
        }
        if let Some(share) = self.min_found {
            p.min_found = (share > 0.0).then_some(share);
        }
        p
    }
}

/// Replays `seq` with the clicks' boxes from the ground truth or the
/// segmenter, as `args.init` says.
fn replay_with_clicks(args: &Args, seq: &Sequence, tracker: &mut MedianFlow) -> anyhow::Result<Replay> {
    let context = || format!("replaying {}", args.seq.display());
    let restart = args
        .restart_every
        .map_or(Restart::WhenLost, |n| Restart::Every(n as usize));
    match args.init {
        Init::Gt => {
            replay_with(seq, tracker, restart, |_, truth| Ok::<_, Infallible>(truth)).with_context(context)
        }
        Init::Click | Init::Region => {
            let weights = args
                .weights
                .clone()
                .unwrap_or_else(|| PathBuf::from(DEFAULT_WEIGHTS));
            let segmenter = super::segment::load(&weights, &detect::device(&args.device)?)?;
            let tight = args.init == Init::Region;
            replay_with(seq, tracker, restart, |image, truth| {
                let s = segmenter.box_for_click(image, truth.center())?;
                Ok::<_, SegmentError>(if tight {
                    s.track_box(image.dimensions())
                } else {
                    s.bbox
                })
            })
            .with_context(context)
        }
    }
}

/// The replay's per-frame records as CSV (see `--records`), frames numbered
/// 1-based in the folder, `first` its index of the run's frame 0.
fn records_csv(run: &Replay, first: usize) -> String {
    let mut csv = String::from("frame,clicked,x,y,w,h,failure,iou\n");
    for r in &run.records {
        let (bbox, failure) = match &r.tracker {
            Some(Ok(b)) => (
                format!("{:.2},{:.2},{:.2},{:.2}", b.x, b.y, b.w, b.h),
                String::new(),
            ),
            Some(Err(f)) => (",,,".into(), format!("\"{f}\"")),
            None => (",,,".into(), String::new()),
        };
        let iou = r.iou.map_or(String::new(), |v| format!("{v:.4}"));
        csv += &format!(
            "{},{},{bbox},{failure},{iou}\n",
            first + r.frame + 1,
            u8::from(r.clicked)
        );
    }
    csv
}

/// Replays the folder and prints the contract's figures (or, with
/// `--init-box`, follows the box and prints how far it got).
pub fn run(args: Args) -> anyhow::Result<()> {
    let seq = match args.init_box {
        Some(_) => super::open_unlabelled(&args.seq, args.frames)?,
        None => super::open_sequence(&args.seq, args.frames).context(
            "the scripted user clicks on the ground truth; to track unlabelled footage give --init-box X,Y,W,H",
        )?,
    };
    let params = args.tuning.params();
    let mut tracker = match args.threads {
        Some(threads) => MedianFlow::with_threads(params, threads.into()),
        None => MedianFlow::new(params),
    };
    let run = match args.init_box {
        Some(start) => {
            follow(&seq, &mut tracker, start).with_context(|| format!("tracking {}", args.seq.display()))?
        }
        None => replay_with_clicks(&args, &seq, &mut tracker)?,
    };
    if let Some(path) = &args.records {
        super::create_parent(path)?;
        std::fs::write(path, records_csv(&run, seq.first_frame()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    match args.init_box {
        Some(_) => print_followed(&args, &seq, &run, tracker.threads()),
        None => print_replayed(&args, &seq, &run, tracker.threads()),
    }
}

/// The contract's figures of a scripted-user replay.
fn print_replayed(args: &Args, seq: &Sequence, run: &Replay, threads: usize) -> anyhow::Result<()> {
    let summary = json!({
        "frames": seq.len(),
        "target_frames": run.target_frames,
        "scored_frames": run.scored_frames(),
        "clicks": run.clicks(),
        "mean_iou": run.mean_iou(),
        "success_050": run.success(0.5),
        "fps": run.calls_per_second(),
        "threads": threads,
    });
    if args.json {
        return super::print_json(&summary);
    }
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

/// How far a box was followed: the frames with a box and the first failure.
fn print_followed(args: &Args, seq: &Sequence, run: &Replay, threads: usize) -> anyhow::Result<()> {
    let tracked = run
        .records
        .iter()
        .filter(|r| matches!(r.tracker, Some(Ok(_))))
        .count();
    let lost = run.records.iter().find_map(|r| match r.tracker {
        Some(Err(why)) => Some((seq.first_frame() + r.frame + 1, why)),
        _ => None,
    });
    if args.json {
        return super::print_json(&json!({
            "frames": seq.len(),
            "tracked_frames": tracked,
            "lost_at": lost.map(|(frame, _)| frame),
            "fps": run.calls_per_second(),
            "threads": threads,
        }));
    }
    let ending = match lost {
        Some((frame, why)) => format!("lost at frame {frame} ({why})"),
        None => "held to the end".into(),
    };
    println!(
        "{}: tracked {tracked} of {} frames, {ending}, {:.0} fps",
        args.seq.display(),
        seq.len(),
        run.calls_per_second(),
    );
    Ok(())
}

//! `clickbait-edge scenario`: renders the built-in ToOT scenarios into
//! sequence folders, optionally with a contact sheet (`preview.png`), and
//! previews the pretraining object scenes.
//!
//! `--name car-chaser|person-finder --phase train|test --out DIR [--seed N] [--frames N] [--preview]`
//! renders one folder; `--all --out DIR` renders all four into
//! `DIR/<name>-<phase>` with previews (only the previews with
//! `--preview-only`); `--name objects --out DIR` writes a
//! contact sheet of pretraining scenes with their boxes.

use anyhow::{bail, Context};
use clickbait_edge::scenario::objects::{render_object_scene, ObjectKind};
use clickbait_edge::scenario::preview::{contact_sheet, evenly_spaced, Tile, TRUTH};
use clickbait_edge::scenario::{Phase, RenderedFrame, Scenario, ScenarioName, ScenarioSpec, DEFAULT_SEED};
use image::Rgb;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// What `--name` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Name {
    /// Follow one car through traffic.
    CarChaser,
    /// Find one person in a crowd.
    PersonFinder,
    /// Pretraining scenes with many object kinds (contact sheet only).
    Objects,
}

/// What `--phase` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PhaseArg {
    /// The training video.
    Train,
    /// The test video.
    Test,
}

/// Arguments of `scenario`.
#[derive(clap::Args)]
pub struct Args {
    /// Which scenario (or `objects` for pretraining scenes).
    #[arg(long, value_enum, required_unless_present = "all")]
    name: Option<Name>,
    /// Which phase.
    #[arg(long, value_enum)]
    phase: Option<PhaseArg>,
    /// Output folder (with `--all`: the parent of the four sequence folders).
    #[arg(long)]
    out: PathBuf,
    /// Seed of everything random.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Number of frames (default: the paper's length; for `objects`, scenes, default 16).
    #[arg(long)]
    frames: Option<usize>,
    /// Also write `preview.png`, a 4x4 contact sheet of evenly spaced frames.
    #[arg(long)]
    preview: bool,
    /// Render only the contact sheet's 16 frames of the full timeline and
    /// write `preview.png` (no sequence folder): a quick look at a scenario
    /// (with `--all`, at all four).
    #[arg(long)]
    preview_only: bool,
    /// Render both scenarios in both phases, with previews.
    #[arg(long, conflicts_with_all = ["name", "phase", "frames"])]
    all: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Side of a contact-sheet tile, pixels.
const TILE: u32 = 150;

/// Renders what the arguments ask for and prints the summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let summary = if args.all {
        let mut sequences = Vec::new();
        for name in ScenarioName::ALL {
            for phase in Phase::ALL {
                let dir = args.out.join(format!("{}-{}", name.as_str(), phase.as_str()));
                let spec = ScenarioSpec::new(name, phase, args.seed);
                sequences.push(if args.preview_only {
                    preview_only(spec, &dir)?
                } else {
                    render(spec, &dir, true, args.json)?
                });
            }
        }
        json!({ "sequences": sequences })
    } else {
        match (args.name, args.phase) {
            (Some(Name::Objects), _) => objects(&args)?,
            (Some(name), Some(phase)) => {
                let name = if name == Name::CarChaser {
                    ScenarioName::CarChaser
                } else {
                    ScenarioName::PersonFinder
                };
                let phase = if phase == PhaseArg::Train {
                    Phase::Train
                } else {
                    Phase::Test
                };
                let mut spec = ScenarioSpec::new(name, phase, args.seed);
                if let Some(frames) = args.frames {
                    spec.frames = frames;
                }
                if args.preview_only {
                    preview_only(spec, &args.out)?
                } else {
                    render(spec, &args.out, args.preview, args.json)?
                }
            }
            (Some(_), None) => bail!("--phase train|test is required with a scenario --name"),
            (None, _) => bail!("give --name or --all"),
        }
    };
    if args.json {
        super::print_json(&summary)?;
    }
    Ok(())
}

/// Renders into `data` those of the four built-in sequence folders (the
/// default seed, as `scenario --all --out DATA` writes them) that are missing or
/// unreadable (an interrupted render has no ground truth), so a benchmark
/// can start from nothing.
pub fn ensure_builtin(data: &Path) -> anyhow::Result<()> {
    for name in ScenarioName::ALL {
        for phase in Phase::ALL {
            let dir = data.join(format!("{}-{}", name.as_str(), phase.as_str()));
            if clickbait_edge::sequence::Sequence::open(&dir).is_err() {
                render(ScenarioSpec::new(name, phase, DEFAULT_SEED), &dir, true, false)?;
            }
        }
    }
    Ok(())
}

/// Renders one sequence folder and returns its summary (printed as a line
/// unless `quiet_text`).
fn render(spec: ScenarioSpec, dir: &Path, preview: bool, quiet_text: bool) -> anyhow::Result<Value> {
    let start = Instant::now();
    let label = format!("{}-{}", spec.name.as_str(), spec.phase.as_str());
    let scenario = Scenario::new(spec).with_context(|| format!("preparing {label}"))?;
    let world_seconds = start.elapsed().as_secs_f64();
    let bar = super::progress::bar(
        spec.frames as u64,
        "{msg:>20} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
    )?;
    bar.set_message(label.clone());
    let picks = if preview {
        evenly_spaced(spec.frames, 16)
    } else {
        Vec::new()
    };
    let tiles = Mutex::new(vec![None; picks.len()]);
    let render_start = Instant::now();
    let truth = scenario
        .write(dir, |i, frame| {
            if let Some(k) = picks.iter().position(|&p| p == i) {
                tiles.lock().expect("no panics while holding the lock")[k] = Some(preview_tile(i, frame));
            }
            bar.inc(1);
        })
        .with_context(|| format!("writing {}", dir.display()))?;
    bar.finish_and_clear();
    let render_seconds = render_start.elapsed().as_secs_f64();
    if preview {
        let tiles: Vec<Tile> = tiles
            .into_inner()
            .expect("no panics while holding the lock")
            .into_iter()
            .flatten()
            .collect();
        let path = dir.join("preview.png");
        contact_sheet(&tiles, 4)
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let sizes: Vec<f64> = truth.iter().flatten().map(|b| b.w.max(b.h)).collect();
    let min = sizes.iter().copied().fold(f64::INFINITY, f64::min);
    let max = sizes.iter().copied().fold(0.0, f64::max);
    let fps = spec.frames as f64 / render_seconds.max(1e-9);
    if sizes.is_empty() {
        eprintln!("warning: {label}: the target is in none of its frames (no AP can be measured on it, no click placed)");
    }
    if !quiet_text {
        let size = if sizes.is_empty() {
            "-".to_string()
        } else {
            format!("{min:.0}..{max:.0} px")
        };
        println!(
            "{label}: {} frames, target in {} ({} absent), target size {size}, {fps:.1} frames/s (+{world_seconds:.1} s world) -> {}",
            spec.frames,
            sizes.len(),
            spec.frames - sizes.len(),
            dir.display()
        );
    }
    Ok(json!({
        "name": spec.name.as_str(),
        "phase": spec.phase.as_str(),
        "seed": spec.seed,
        "dir": dir.display().to_string(),
        "frames": spec.frames,
        "target_frames": sizes.len(),
        "absent_frames": spec.frames - sizes.len(),
        "min_target_size": (!sizes.is_empty()).then_some(min),
        "max_target_size": (!sizes.is_empty()).then_some(max),
        "world_seconds": world_seconds,
        "render_seconds": render_seconds,
        "fps": fps,
    }))
}

/// Renders the 16 contact-sheet frames of `spec` and writes `dir/preview.png`.
fn preview_only(spec: ScenarioSpec, dir: &Path) -> anyhow::Result<Value> {
    use rayon::prelude::*;
    let label = format!("{}-{}", spec.name.as_str(), spec.phase.as_str());
    let scenario = Scenario::new(spec).with_context(|| format!("preparing {label}"))?;
    let tiles: Vec<Tile> = evenly_spaced(spec.frames, 16)
        .into_par_iter()
        .map(|i| preview_tile(i, &scenario.render(i)))
        .collect();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("preview.png");
    contact_sheet(&tiles, 4)
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("{label}: preview of {} frames -> {}", spec.frames, path.display());
    Ok(
        json!({ "name": spec.name.as_str(), "phase": spec.phase.as_str(), "preview": path.display().to_string() }),
    )
}

/// The contact-sheet tile of frame `i`: its ground truth drawn, flagged when absent.
fn preview_tile(i: usize, frame: &RenderedFrame) -> Tile {
    let boxes: Vec<_> = frame.truth.iter().map(|b| (*b, TRUTH)).collect();
    let mut tile = Tile::new(&frame.image, &boxes, format!("#{}", i + 1), TILE);
    tile.flagged = frame.truth.is_none();
    tile
}

/// Writes `DIR/preview.png`: a contact sheet of pretraining scenes with
/// their boxes coloured by kind.
fn objects(args: &Args) -> anyhow::Result<Value> {
    let scenes = args.frames.unwrap_or(16);
    if scenes == 0 {
        bail!("--frames must be at least 1");
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let start = Instant::now();
    let bar = super::progress::bar(scenes as u64, "objects [{bar:40}] {pos}/{len} scenes, eta {eta}")?;
    let results: Vec<(Tile, usize)> = {
        use rayon::prelude::*;
        (0..scenes)
            .into_par_iter()
            .map(|i| {
                let scene = render_object_scene(args.seed, i as u64, 360, 360);
                let boxes: Vec<_> = scene
                    .objects
                    .iter()
                    .map(|o| (o.bbox, kind_colour(o.kind)))
                    .collect();
                bar.inc(1);
                (
                    Tile::new(&scene.image, &boxes, format!("#{}", i + 1), TILE),
                    scene.objects.len(),
                )
            })
            .collect()
    };
    bar.finish_and_clear();
    let objects: usize = results.iter().map(|r| r.1).sum();
    let tiles: Vec<Tile> = results.into_iter().map(|r| r.0).collect();
    let path = args.out.join("preview.png");
    contact_sheet(&tiles, 4)
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    if !args.json {
        println!(
            "objects: {scenes} scenes, {objects} objects, {:.1} scenes/s -> {}",
            scenes as f64 / seconds,
            path.display()
        );
    }
    Ok(
        json!({ "name": "objects", "scenes": scenes, "objects": objects, "seconds": seconds, "dir": args.out.display().to_string() }),
    )
}

fn kind_colour(kind: ObjectKind) -> Rgb<u8> {
    match kind {
        ObjectKind::Vehicle => Rgb([255, 60, 60]),
        ObjectKind::Person => Rgb([60, 255, 60]),
        ObjectKind::Boat => Rgb([60, 200, 255]),
        ObjectKind::Animal => Rgb([255, 200, 40]),
        ObjectKind::Container => Rgb([255, 80, 255]),
        ObjectKind::Building => Rgb([255, 255, 255]),
    }
}

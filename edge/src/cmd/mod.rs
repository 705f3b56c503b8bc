//! One module per subcommand: its clap arguments and its `run`.

pub mod ap;
pub mod bench;
mod bench_ops;
pub mod bench_serve;
pub mod bench_stream;
pub mod detect;
pub mod inspect;
mod parse;
pub mod pretrain;
pub mod pretrain_segmenter;
pub mod progress;
pub mod scenario;
pub mod segment;
pub mod serve;
pub mod toot;
pub mod toot_compare;
pub mod track;

use anyhow::Context;
use clickbait_edge::detect::SsdConfig;
use clickbait_edge::sequence::{FrameRange, Sequence};
use std::path::Path;

/// Prints `value` as the single JSON object a `--json` command writes to stdout.
pub fn print_json(value: &serde_json::Value) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(value)?);
    Ok(())
}

/// Creates the folder `file` is to be written in, if missing.
pub fn create_parent(file: &std::path::Path) -> anyhow::Result<()> {
    match file.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => {
            std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))
        }
        _ => Ok(()),
    }
}

/// Opens the sequence folder `dir`, which must have its ground truth, and
/// keeps only `frames` of it when given.
pub fn open_sequence(dir: &Path, frames: Option<FrameRange>) -> anyhow::Result<Sequence> {
    select(Sequence::open(dir), dir, frames)
}

/// Opens the sequence folder `dir` with or without a ground truth
/// (unlabelled footage), keeping only `frames` of it when given.
pub fn open_unlabelled(dir: &Path, frames: Option<FrameRange>) -> anyhow::Result<Sequence> {
    select(Sequence::open_unlabelled(dir), dir, frames)
}

fn select(
    opened: Result<Sequence, clickbait_edge::sequence::SequenceError>,
    dir: &Path,
    frames: Option<FrameRange>,
) -> anyhow::Result<Sequence> {
    let context = || format!("reading sequence folder {}", dir.display());
    let seq = opened.with_context(context)?;
    match frames {
        Some(range) => seq.select(range).with_context(context),
        None => Ok(seq),
    }
}

/// The detector configuration the shipped default weights are of: the light
/// SSD with a finer map, whose default boxes reach the small targets.
pub const DEFAULT_MODEL: SsdConfig = SsdConfig::LightFine;

/// The default detector's weights shipped with the repository.
pub const DEFAULT_DETECTOR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/ssd-light-fine.safetensors"
);

/// The detector checkpoint to use: `weights`, or the shipped one, which must
/// exist (it is made by pretraining, and the error says so).
pub fn detector_weights(weights: Option<std::path::PathBuf>) -> anyhow::Result<std::path::PathBuf> {
    let path = weights.unwrap_or_else(|| DEFAULT_DETECTOR.into());
    if !path.exists() && path == std::path::Path::new(DEFAULT_DETECTOR) {
        anyhow::bail!(
            "no shipped detector weights at {} (made by `clickbait-edge pretrain detector --model {DEFAULT_MODEL} \
             --init models/ssd-light.safetensors --out CKPT --ship {}`); pass --weights FILE",
            path.display(),
            path.display()
        );
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::{DEFAULT_DETECTOR, DEFAULT_MODEL};
    use clickbait_edge::train::checkpoint;

    /// `bench` and `inspect` take [`DEFAULT_MODEL`] without loading weights,
    /// so it must name the configuration the shipped default weights are of.
    #[test]
    fn the_default_model_is_the_default_weights_configuration() {
        let metadata = checkpoint::read_metadata(DEFAULT_DETECTOR.as_ref()).expect("shipped sidecar");
        assert_eq!(metadata.config, DEFAULT_MODEL.name());
    }
}

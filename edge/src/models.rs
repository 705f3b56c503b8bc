//! Where the networks' weights come from: a folder given on the command
//! line, else files next to the executable, else the shipped weights built
//! into the binary, so that the binary copied alone to another machine still
//! runs (no path fixed at compile time is needed).

use crate::file_error::FileError;
use crate::segment::Segmenter;
use crate::train::{checkpoint, AdamParams, Trainer};
use candle_core::Device;
use std::path::{Path, PathBuf};

/// The default detector's weights file name (with its `.json` sidecar).
pub const DETECTOR_FILE: &str = "ssd-light-fine.safetensors";
/// The segmenter's weights file name.
pub const SEGMENTER_FILE: &str = "segmenter.safetensors";

const EMBEDDED_DETECTOR: &[u8] = include_bytes!("../../models/ssd-light-fine.safetensors");
const EMBEDDED_DETECTOR_SIDECAR: &str = include_str!("../../models/ssd-light-fine.json");
const EMBEDDED_SEGMENTER: &[u8] = include_bytes!("../../models/segmenter.safetensors");

/// One network's weights: a file, or the copy built into the binary.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum WeightsSource {
    /// A weights file (a detector's with its sidecar next to it).
    File(PathBuf),
    /// The shipped `models/` file of this name, built into the binary.
    Embedded(&'static str),
}

impl std::fmt::Display for WeightsSource {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            WeightsSource::File(path) => write!(f, "{}", path.display()),
            WeightsSource::Embedded(name) => write!(f, "built-in {name}"),
        }
    }
}

impl WeightsSource {
    /// Where the weights file `name` ([`DETECTOR_FILE`], [`SEGMENTER_FILE`])
    /// is taken from: `dir/name` when a folder is given (it must hold it);
    /// else `name` or `models/name` next to the running executable, if
    /// there; else the built-in copy.
    pub fn find(dir: Option<&Path>, name: &'static str) -> Self {
        if let Some(dir) = dir {
            return WeightsSource::File(dir.join(name));
        }
        let beside = std::env::current_exe()
            .ok()
            .and_then(|exe| exe.parent().map(Path::to_path_buf))
            .into_iter()
            .flat_map(|dir| [dir.join(name), dir.join("models").join(name)])
            .find(|path| path.is_file());
        beside.map_or(WeightsSource::Embedded(name), WeightsSource::File)
    }

    /// The name errors give the weights.
    fn path(&self) -> PathBuf {
        match self {
            WeightsSource::File(path) => path.clone(),
            WeightsSource::Embedded(name) => Path::new("<built-in>").join(name),
        }
    }
}

/// The detector under training from `source` on `device`, with Adam as
/// `adam` says and augmentation seeded by `seed`; refused whole when the
/// weights are corrupt or of another network.
pub fn load_trainer(
    source: &WeightsSource,
    device: &Device,
    adam: AdamParams,
    seed: u64,
) -> Result<Trainer, FileError> {
    match source {
        WeightsSource::File(path) => checkpoint::load_trainer(path, device, adam, seed),
        WeightsSource::Embedded(DETECTOR_FILE) => checkpoint::load_trainer_from_memory(
            EMBEDDED_DETECTOR_SIDECAR,
            EMBEDDED_DETECTOR,
            &source.path(),
            device,
            adam,
            seed,
        ),
        WeightsSource::Embedded(_) => Err(not_built_in(source)),
    }
}

/// The click segmenter from `source` on `device`.
pub fn load_segmenter(source: &WeightsSource, device: &Device) -> Result<Segmenter, FileError> {
    match source {
        WeightsSource::File(path) => Segmenter::load(path, device),
        WeightsSource::Embedded(SEGMENTER_FILE) => {
            Segmenter::load_from_memory(EMBEDDED_SEGMENTER, &source.path(), device)
        }
        WeightsSource::Embedded(_) => Err(not_built_in(source)),
    }
}

fn not_built_in(source: &WeightsSource) -> FileError {
    FileError::invalid(&source.path(), "no such weights are built into this binary")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_weights_load() {
        let dev = Device::Cpu;
        let detector = WeightsSource::Embedded(DETECTOR_FILE);
        let trainer = load_trainer(&detector, &dev, AdamParams::default(), 1).unwrap();
        assert_eq!(trainer.config(), crate::detect::SsdConfig::LightFine);
        load_segmenter(&WeightsSource::Embedded(SEGMENTER_FILE), &dev).unwrap();
        // Swapped names are refused, not misread.
        assert!(load_trainer(
            &WeightsSource::Embedded(SEGMENTER_FILE),
            &dev,
            AdamParams::default(),
            1
        )
        .is_err());
    }

    #[test]
    fn a_given_folder_is_used_even_when_it_lacks_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let source = WeightsSource::find(Some(dir.path()), DETECTOR_FILE);
        assert_eq!(source, WeightsSource::File(dir.path().join(DETECTOR_FILE)));
        let Err(err) = load_trainer(&source, &Device::Cpu, AdamParams::default(), 1) else {
            panic!("a folder without the weights loaded");
        };
        assert!(err.to_string().contains(dir.path().to_str().unwrap()), "{err}");
    }
}

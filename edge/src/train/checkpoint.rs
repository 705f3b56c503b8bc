//! Checkpoints: `NAME.safetensors` (the weights, BatchNorm statistics
//! included), `NAME.json` (the sidecar: configuration, rounds trained,
//! source, and a hash of each tensor file) and, when the optimizer state is
//! kept, `NAME.adam.safetensors` (Adam's moments).
//!
//! Every file is written to a temporary name and renamed into place, the
//! sidecar last; loading checks the sidecar's hashes and every tensor's name
//! and shape against the configuration before anything is used, so a torn,
//! corrupt or mismatched checkpoint is refused and never half-loaded.

use super::adam::AdamParams;
use super::online::Trainer;
use crate::detect::{Detector, SsdConfig};
use crate::file_error::{temp_path, FileError};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

/// Version of the sidecar's layout (2 added [`Metadata::priors_fnv1a`]).
pub const FORMAT: u32 = 2;

/// The sidecar.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// [`FORMAT`].
    pub format: u32,
    /// The network's configuration name ([`SsdConfig::name`]).
    pub config: String,
    /// FNV-1a hash of the configuration's default boxes, hex: the box offsets
    /// the weights predict are relative to them, so weights trained for
    /// another layout of the same configuration name must not load.
    pub priors_fnv1a: String,
    /// Online rounds trained.
    pub rounds: u64,
    /// Where the weights come from (free text: a command, a checkpoint).
    pub source: String,
    /// FNV-1a hash of the weights file, hex.
    pub weights_fnv1a: String,
    /// The optimizer state, when saved.
    pub optimizer: Option<OptimizerState>,
}

/// The saved optimizer's step count and moments file hash.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimizerState {
    /// Adam steps taken.
    pub steps: u64,
    /// FNV-1a hash of the moments file, hex.
    pub fnv1a: String,
}

/// Why a checkpoint could not be written or read.
pub type CheckpointError = FileError;

/// The sidecar of weights file `weights` (`NAME.safetensors` -> `NAME.json`).
pub fn sidecar_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// The optimizer file of weights file `weights` (`NAME.adam.safetensors`).
pub fn optimizer_path(weights: &Path) -> PathBuf {
    weights.with_extension("adam.safetensors")
}

/// 64-bit FNV-1a, hex: detects a torn or swapped file, not an adversary.
fn fnv1a(bytes: &[u8]) -> String {
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{hash:016x}")
}

/// [`Metadata::priors_fnv1a`] of `config` in this build.
pub fn priors_fnv1a(config: SsdConfig) -> String {
    let bytes: Vec<u8> = config
        .priors()
        .generate()
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    fnv1a(&bytes)
}

/// Writes `tensors` to a temporary file next to `path`; returns it and the hash.
fn write_tensors(
    tensors: &HashMap<String, Tensor>,
    path: &Path,
) -> Result<(PathBuf, String), CheckpointError> {
    let tmp = temp_path(path);
    candle_core::safetensors::save(tensors, &tmp).map_err(FileError::tensor(path))?;
    let hash = fnv1a(&fs::read(&tmp).map_err(FileError::io(&tmp))?);
    Ok((tmp, hash))
}

/// Saves `trainer`'s weights to `path` (`NAME.safetensors`), its sidecar
/// and, with `optimizer`, Adam's state. `source` says where the weights come
/// from. With `optimizer` the file resumes training, so it holds the raw
/// weights; without, it is the model the trainer publishes (the average of
/// its rounds' weights where it keeps one, [`Trainer::with_weight_average`]).
pub fn save(
    trainer: &Trainer,
    path: &Path,
    source: &str,
    optimizer: bool,
) -> Result<Metadata, CheckpointError> {
    let weights = if optimizer {
        trainer.weights()
    } else {
        trainer.published_weights()
    }
    .map_err(FileError::tensor(path))?;
    write(trainer, weights, path, source, optimizer)
}

/// Saves `trainer`'s weights in half precision and without optimizer state:
/// the file the repository ships (half the size; loading converts back to
/// the model's precision, and f16's 3 significant digits are far below
/// what one online round changes).
pub fn ship(trainer: &Trainer, path: &Path, source: &str) -> Result<Metadata, CheckpointError> {
    let weights = trainer
        .weights()
        .and_then(|w| {
            w.into_iter()
                .map(|(name, t)| Ok((name, t.to_dtype(candle_core::DType::F16)?)))
                .collect()
        })
        .map_err(FileError::tensor(path))?;
    write(trainer, weights, path, source, false)
}

fn write(
    trainer: &Trainer,
    weights: HashMap<String, Tensor>,
    path: &Path,
    source: &str,
    optimizer: bool,
) -> Result<Metadata, CheckpointError> {
    let mut renames = Vec::new();
    let (tmp, weights_fnv1a) = write_tensors(&weights, path)?;
    renames.push((tmp, path.to_path_buf()));
    let optimizer = if optimizer {
        let opt_path = optimizer_path(path);
        let (tmp, fnv1a) = write_tensors(&trainer.adam().moments(), &opt_path)?;
        renames.push((tmp, opt_path));
        Some(OptimizerState {
            steps: trainer.adam().steps(),
            fnv1a,
        })
    } else {
        None
    };
    let meta = Metadata {
        format: FORMAT,
        config: trainer.config().name().to_string(),
        priors_fnv1a: priors_fnv1a(trainer.config()),
        rounds: trainer.rounds(),
        source: source.to_string(),
        weights_fnv1a,
        optimizer,
    };
    let side = sidecar_path(path);
    let tmp = temp_path(&side);
    let json = serde_json::to_string_pretty(&meta).expect("metadata serialises");
    fs::write(&tmp, json + "\n").map_err(FileError::io(&tmp))?;
    renames.push((tmp, side));
    for (from, to) in renames {
        fs::rename(&from, &to).map_err(FileError::io(&to))?;
    }
    Ok(meta)
}

/// Reads the sidecar of `path`.
pub fn read_metadata(path: &Path) -> Result<Metadata, CheckpointError> {
    let side = sidecar_path(path);
    let text = fs::read_to_string(&side).map_err(FileError::io(&side))?;
    let not_sidecar =
        |e: serde_json::Error| FileError::invalid(&side, format!("not a checkpoint sidecar: {e}"));
    // The format first: an older sidecar lacks fields, which is not corruption.
    let value: serde_json::Value = serde_json::from_str(&text).map_err(not_sidecar)?;
    let format = value.get("format").and_then(serde_json::Value::as_u64);
    if format == Some(1) {
        return Err(FileError::invalid(
            &side,
            "format 1, from before sidecars recorded the default boxes (ssd-light's changed since): \
             pretrain again, or start from the shipped models/ssd-light.safetensors",
        ));
    }
    if let Some(other) = format.filter(|&f| f != u64::from(FORMAT)) {
        return Err(FileError::invalid(
            &side,
            format!("format {other} (this build reads {FORMAT})"),
        ));
    }
    serde_json::from_value(value).map_err(not_sidecar)
}

/// Reads a tensor file whose hash must be `hash`.
fn read_tensors(
    path: &Path,
    hash: &str,
    device: &Device,
) -> Result<HashMap<String, Tensor>, CheckpointError> {
    let bytes = fs::read(path).map_err(FileError::io(path))?;
    if fnv1a(&bytes) != hash {
        return Err(FileError::invalid(
            path,
            "contents differ from its sidecar (corrupt, or from another checkpoint)",
        ));
    }
    candle_core::safetensors::load_buffer(&bytes, device)
        .map_err(|e| FileError::invalid(path, format!("not safetensors: {e}")))
}

/// Loads the checkpoint at `path` into a trainer on `device` (weights, round
/// count and, when saved, the optimizer state), refusing it whole on any
/// mismatch. `seed` drives the augmentation.
pub fn load_trainer(
    path: &Path,
    device: &Device,
    params: AdamParams,
    seed: u64,
) -> Result<Trainer, CheckpointError> {
    let meta = read_metadata(path)?;
    let side = sidecar_path(path);
    let config = SsdConfig::from_name(&meta.config)
        .ok_or_else(|| FileError::invalid(&side, format!("unknown configuration {:?}", meta.config)))?;
    if meta.priors_fnv1a != priors_fnv1a(config) {
        return Err(FileError::invalid(
            &side,
            format!("trained for other default boxes than this build's {config}"),
        ));
    }
    let weights = read_tensors(path, &meta.weights_fnv1a, device)?;
    let moments = match &meta.optimizer {
        Some(opt) => Some((
            opt.steps,
            read_tensors(&optimizer_path(path), &opt.fnv1a, device)?,
        )),
        None => None,
    };
    let mut trainer = Trainer::new(config, device, params, seed).map_err(FileError::tensor(path))?;
    trainer
        .set_weights(&weights)
        .map_err(|e| FileError::invalid(path, format!("does not fit {config}: {e}")))?;
    if let Some((steps, moments)) = moments {
        let opt = optimizer_path(path);
        trainer
            .adam_mut()
            .restore(steps, &moments)
            .map_err(|e| FileError::invalid(&opt, e.to_string()))?;
    }
    trainer.set_rounds(meta.rounds);
    Ok(trainer)
}

/// Copies into `to`, the weights of a `to_config` network, every tensor of
/// `from`, a `from_config` network's, that plays the same part and has the
/// same shape: heads by name, backbone layers counted from the last. So a
/// configuration with extra layers in front ([`SsdConfig::Light600`]
/// against [`SsdConfig::Light`]) takes over the other's whole stack but
/// the layers whose input changed. Returns the names copied, sorted.
pub fn transplant(
    from: &HashMap<String, Tensor>,
    from_config: SsdConfig,
    to: &mut HashMap<String, Tensor>,
    to_config: SsdConfig,
) -> Vec<String> {
    let shift = to_config.layers().len() as isize - from_config.layers().len() as isize;
    let source_name = |name: &str| -> Option<String> {
        let Some(rest) = name.strip_prefix("layers.") else {
            return Some(name.to_string());
        };
        let (index, tail) = rest.split_once('.')?;
        let index = index.parse::<isize>().ok()? - shift;
        (index >= 0).then(|| format!("layers.{index}.{tail}"))
    };
    let mut copied = Vec::new();
    for (name, tensor) in to.iter_mut() {
        let source = source_name(name).and_then(|n| from.get(&n));
        if let Some(source) = source.filter(|s| s.dims() == tensor.dims()) {
            *tensor = source.clone();
            copied.push(name.clone());
        }
    }
    copied.sort();
    copied
}

/// Loads the checkpoint at `path` for inference on `device`.
pub fn load_detector(path: &Path, device: &Device) -> Result<Detector, CheckpointError> {
    let trainer = load_trainer(path, device, AdamParams::default(), 0)?;
    trainer.snapshot().map_err(FileError::tensor(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::BBox;
    use image::RgbImage;

    fn trained(dev: &Device) -> Trainer {
        let mut trainer = Trainer::new(SsdConfig::Light, dev, AdamParams::default(), 2).unwrap();
        let frame = RgbImage::from_fn(300, 300, |x, y| {
            image::Rgb([(x % 200) as u8, (y % 150) as u8, 40])
        });
        trainer.round(&frame, BBox::new(50.0, 60.0, 80.0, 50.0)).unwrap();
        trainer
    }

    /// The sum of `|a - b|`.
    fn abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .and_then(|d| d.abs()?.sum_all()?.to_scalar::<f32>())
            .unwrap()
    }

    #[test]
    fn light_600_takes_over_light_but_its_first_two_layers() {
        let dev = Device::Cpu;
        let light = trained(&dev).weights().unwrap();
        let fresh = Trainer::new(SsdConfig::Light600, &dev, AdamParams::default(), 2).unwrap();
        let mut weights = fresh.weights().unwrap();
        let copied = transplant(&light, SsdConfig::Light, &mut weights, SsdConfig::Light600);
        // Layer 0 is new; layer 1 is Light's layer 0 on 16 channels instead
        // of 3, so only its BatchNorm fits.
        let kept: Vec<_> = weights.keys().filter(|n| !copied.contains(n)).collect();
        assert!(
            kept.iter()
                .all(|n| n.starts_with("layers.0.") || *n == "layers.1.conv.weight"),
            "{kept:?}"
        );
        assert!(kept.iter().any(|n| *n == "layers.1.conv.weight"));
        assert_eq!(copied.len(), light.len() - 1);
        let moved = [
            ("layers.3.conv.weight", "layers.2.conv.weight"),
            ("conf.0.weight", "conf.0.weight"),
        ];
        for (to, from) in moved {
            assert_eq!(abs_diff(&weights[to], &light[from]), 0.0, "{to}");
        }
    }

    #[test]
    fn round_trip_restores_weights_and_optimizer() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.safetensors");
        let dev = Device::Cpu;
        let trainer = trained(&dev);
        let meta = save(&trainer, &path, "test", true).unwrap();
        assert_eq!((meta.config.as_str(), meta.rounds), ("ssd-light", 1));
        assert_eq!(read_metadata(&path).unwrap(), meta);
        let loaded = load_trainer(&path, &dev, AdamParams::default(), 2).unwrap();
        assert_eq!(loaded.rounds(), 1);
        assert_eq!(loaded.adam().steps(), 1);
        let (a, b) = (trainer.weights().unwrap(), loaded.weights().unwrap());
        assert_eq!(a.len(), b.len());
        for (name, t) in &a {
            assert_eq!(abs_diff(t, &b[name]), 0.0, "{name}");
        }
        let moments = loaded.adam().moments();
        let v = &moments["v.layers.0.conv.weight"];
        assert!(v.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 3, "no temporary file left: {names:?}");
    }

    #[test]
    fn shipped_weights_are_half_precision_and_load_close_to_the_original() {
        let dir = tempfile::tempdir().unwrap();
        let (full, half) = (
            dir.path().join("full.safetensors"),
            dir.path().join("half.safetensors"),
        );
        let dev = Device::Cpu;
        let trainer = trained(&dev);
        save(&trainer, &full, "test", false).unwrap();
        let meta = ship(&trainer, &half, "test").unwrap();
        assert!(meta.optimizer.is_none());
        let size = |p: &Path| fs::metadata(p).unwrap().len() as f64;
        assert!(
            size(&half) < 0.55 * size(&full),
            "{} vs {}",
            size(&half),
            size(&full)
        );
        let loaded = load_trainer(&half, &dev, AdamParams::default(), 2).unwrap();
        for (name, t) in &trainer.weights().unwrap() {
            let got = &loaded.weights().unwrap()[name];
            assert_eq!(got.dtype(), t.dtype(), "{name}");
            let err = (t - got)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            let scale = t.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(
                err <= 1e-3 * scale.max(1e-3),
                "{name}: error {err} at scale {scale}"
            );
        }
    }

    #[test]
    fn corrupt_or_mismatched_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.safetensors");
        let dev = Device::Cpu;
        let trainer = trained(&dev);
        save(&trainer, &path, "test", false).unwrap();
        let good = fs::read(&path).unwrap();

        let mut bytes = good.clone();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x55;
        fs::write(&path, &bytes).unwrap();
        let err = load_detector(&path, &dev).unwrap_err().to_string();
        assert!(err.contains("differ from its sidecar"), "{err}");

        fs::write(&path, &good[..good.len() / 2]).unwrap();
        assert!(load_detector(&path, &dev).is_err());

        // Weights of another configuration, with a consistent sidecar.
        fs::write(&path, &good).unwrap();
        let side = sidecar_path(&path);
        let text = fs::read_to_string(&side).unwrap();
        let light = priors_fnv1a(SsdConfig::Light);
        let vgg = priors_fnv1a(SsdConfig::Ssd300Vgg16);
        fs::write(
            &side,
            text.replace("ssd-light", "ssd300-vgg16").replace(&light, &vgg),
        )
        .unwrap();
        let err = load_detector(&path, &dev).unwrap_err().to_string();
        assert!(err.contains("does not fit ssd300-vgg16"), "{err}");

        // The right configuration name, trained for another box layout.
        fs::write(&side, text.replace(&light, &vgg)).unwrap();
        let err = load_detector(&path, &dev).unwrap_err().to_string();
        assert!(err.contains("other default boxes"), "{err}");

        // A sidecar from before the layout was recorded.
        let old = text.replace("\"format\": 2", "\"format\": 1");
        assert_ne!(old, text);
        fs::write(&side, old).unwrap();
        let err = load_detector(&path, &dev).unwrap_err().to_string();
        assert!(err.contains("format 1"), "{err}");

        fs::write(&side, "{\"format\": 2}").unwrap();
        assert!(load_detector(&path, &dev)
            .unwrap_err()
            .to_string()
            .contains("not a checkpoint sidecar"));
        fs::remove_file(&side).unwrap();
        assert!(matches!(
            load_detector(&path, &dev),
            Err(CheckpointError::Io { .. })
        ));
    }
}

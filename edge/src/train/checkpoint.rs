//! Checkpoints: `NAME.safetensors` (the weights, BatchNorm statistics
//! included), `NAME.json` (the sidecar: configuration, rounds trained,
//! source, and a hash of each tensor file) and, when the optimizer state is
//! kept, `NAME.adam.safetensors` (Adam's moments).
//!
//! Every file is written to a temporary name and renamed into place, the
//! sidecar last; loading checks the sidecar's hashes and every tensor's name
//! and shape against the configuration before anything is used, so a torn,
//! corrupt or mismatched checkpoint is refused and never half-loaded.

use super::adam::{Adam, AdamParams};
use super::online::Trainer;
use crate::detect::{Detector, SsdConfig};
use crate::file_error::{readable_by_all, temp_path, FileError};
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
    readable_by_all(&tmp)?;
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
    let adam = optimizer.then(|| trainer.adam());
    write((trainer.config(), trainer.rounds()), weights, path, source, adam)
}

/// Saves `weights`, a `config` network's variables after `rounds` online
/// rounds (a copy kept from earlier in a run), to `path` with its sidecar,
/// without optimizer state.
pub fn save_weights(
    config: SsdConfig,
    rounds: u64,
    weights: HashMap<String, Tensor>,
    path: &Path,
    source: &str,
) -> Result<Metadata, CheckpointError> {
    write((config, rounds), weights, path, source, None)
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
    write((trainer.config(), trainer.rounds()), weights, path, source, None)
}

/// Writes `weights` of a `config` network after `rounds` rounds, Adam's
/// state when given, and the sidecar, each through a temporary file.
fn write(
    (config, rounds): (SsdConfig, u64),
    weights: HashMap<String, Tensor>,
    path: &Path,
    source: &str,
    adam: Option<&Adam>,
) -> Result<Metadata, CheckpointError> {
    let mut renames = Vec::new();
    let (tmp, weights_fnv1a) = write_tensors(&weights, path)?;
    renames.push((tmp, path.to_path_buf()));
    let optimizer = match adam {
        Some(adam) => {
            let opt_path = optimizer_path(path);
            let (tmp, fnv1a) = write_tensors(&adam.moments(), &opt_path)?;
            renames.push((tmp, opt_path));
            Some(OptimizerState {
                steps: adam.steps(),
                fnv1a,
            })
        }
        None => None,
    };
    let meta = Metadata {
        format: FORMAT,
        config: config.name().to_string(),
        priors_fnv1a: priors_fnv1a(config),
        rounds,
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
    parse_metadata(&text, &side)
}

/// Parses `text`, the sidecar `side` (named in errors).
fn parse_metadata(text: &str, side: &Path) -> Result<Metadata, CheckpointError> {
    let not_sidecar =
        |e: serde_json::Error| FileError::invalid(side, format!("not a checkpoint sidecar: {e}"));
    // The format first: an older sidecar lacks fields, which is not corruption.
    let value: serde_json::Value = serde_json::from_str(text).map_err(not_sidecar)?;
    let format = value.get("format").and_then(serde_json::Value::as_u64);
    if format == Some(1) {
        return Err(FileError::invalid(
            side,
            "format 1, from before sidecars recorded the default boxes (ssd-light's changed since): \
             pretrain again, or start from the shipped models/ssd-light.safetensors",
        ));
    }
    if let Some(other) = format.filter(|&f| f != u64::from(FORMAT)) {
        return Err(FileError::invalid(
            side,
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
    parse_tensors(&bytes, path, hash, device)
}

/// The tensors of `bytes`, the contents of `path`, whose hash must be `hash`.
fn parse_tensors(
    bytes: &[u8],
    path: &Path,
    hash: &str,
    device: &Device,
) -> Result<HashMap<String, Tensor>, CheckpointError> {
    if fnv1a(bytes) != hash {
        return Err(FileError::invalid(
            path,
            "contents differ from its sidecar (corrupt, or from another checkpoint)",
        ));
    }
    candle_core::safetensors::load_buffer(bytes, device)
        .map_err(|e| FileError::invalid(path, format!("not safetensors: {e}")))
}

/// The configuration `meta` names, if this build has it with the same
/// default boxes.
fn config_of(meta: &Metadata, side: &Path) -> Result<SsdConfig, CheckpointError> {
    let config = SsdConfig::from_name(&meta.config)
        .ok_or_else(|| FileError::invalid(side, format!("unknown configuration {:?}", meta.config)))?;
    if meta.priors_fnv1a != priors_fnv1a(config) {
        return Err(FileError::invalid(
            side,
            format!("trained for other default boxes than this build's {config}"),
        ));
    }
    Ok(config)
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
    let config = config_of(&meta, &sidecar_path(path))?;
    let weights = read_tensors(path, &meta.weights_fnv1a, device)?;
    let moments = match &meta.optimizer {
        Some(opt) => Some((
            opt.steps,
            read_tensors(&optimizer_path(path), &opt.fnv1a, device)?,
        )),
        None => None,
    };
    let mut trainer = trainer_on(config, &weights, path, device, params, seed)?;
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

/// [`load_trainer`] on a checkpoint held in memory (one without optimizer
/// state, such as the shipped weights built into the binary): `sidecar` is
/// the text of its `NAME.json`, `weights` the bytes of its
/// `NAME.safetensors`, and `path` the name errors give it.
pub fn load_trainer_from_memory(
    sidecar: &str,
    weights: &[u8],
    path: &Path,
    device: &Device,
    params: AdamParams,
    seed: u64,
) -> Result<Trainer, CheckpointError> {
    let side = sidecar_path(path);
    let meta = parse_metadata(sidecar, &side)?;
    if meta.optimizer.is_some() {
        return Err(FileError::invalid(
            &side,
            "names an optimizer file, which an in-memory checkpoint does not have",
        ));
    }
    let config = config_of(&meta, &side)?;
    let tensors = parse_tensors(weights, path, &meta.weights_fnv1a, device)?;
    let mut trainer = trainer_on(config, &tensors, path, device, params, seed)?;
    trainer.set_rounds(meta.rounds);
    Ok(trainer)
}

/// A fresh `config` trainer holding `weights` (read from `path`).
fn trainer_on(
    config: SsdConfig,
    weights: &HashMap<String, Tensor>,
    path: &Path,
    device: &Device,
    params: AdamParams,
    seed: u64,
) -> Result<Trainer, CheckpointError> {
    let mut trainer = Trainer::new(config, device, params, seed).map_err(FileError::tensor(path))?;
    trainer
        .set_weights(weights)
        .map_err(|e| FileError::invalid(path, format!("does not fit {config}: {e}")))?;
    Ok(trainer)
}

/// Copies into `to`, a network's weights, every tensor of `from`, another
/// network's, that plays the same part: the backbone layers
/// (`layers.{i}.*`) and the head pairs of each map (`loc.{k}.*` with
/// `conf.{k}.*`) are paired in order, as many as can be (the longest common
/// subsequence), where a pair must hold the same tensors with the same
/// shapes; other tensors go by name and shape. So a configuration with layers
/// or maps added in front ([`SsdConfig::Light600`]) or in the middle
/// ([`SsdConfig::LightFine`]) takes over the rest of the other's stack.
/// Returns the names copied, sorted.
pub fn transplant(from: &HashMap<String, Tensor>, to: &mut HashMap<String, Tensor>) -> Vec<String> {
    let mut source: HashMap<String, String> = HashMap::new();
    for group in [Part::Layer, Part::Head] {
        let (to_parts, from_parts) = (parts(to, group), parts(from, group));
        for (t, f) in aligned(&to_parts, &from_parts) {
            for (tail, _) in &to_parts[t].1 {
                source.insert(group.name(to_parts[t].0, tail), group.name(from_parts[f].0, tail));
            }
        }
    }
    let mut copied = Vec::new();
    for (name, tensor) in to.iter_mut() {
        let from_name = match split_part(name) {
            Some(_) => source.get(name),
            None => Some(name),
        };
        if let Some(from_tensor) = from_name
            .and_then(|n| from.get(n))
            .filter(|s| s.dims() == tensor.dims())
        {
            *tensor = from_tensor.clone();
            copied.push(name.clone());
        }
    }
    copied.sort();
    copied
}

/// The numbered parts of a network that [`transplant`] pairs.
#[derive(Clone, Copy, PartialEq)]
enum Part {
    /// Backbone layer `i`: `layers.{i}.{tail}`.
    Layer,
    /// The heads of map `k`: `loc.{k}.{tail}` and `conf.{k}.{tail}`, with
    /// `loc.` or `conf.` kept at the front of the tail.
    Head,
}

impl Part {
    /// The tensor name of `tail` in part `index`.
    fn name(self, index: usize, tail: &str) -> String {
        match self {
            Part::Layer => format!("layers.{index}.{tail}"),
            Part::Head => {
                let (head, rest) = tail.split_once('.').unwrap_or((tail, ""));
                format!("{head}.{index}.{rest}")
            }
        }
    }
}

/// The part, index and tail of a numbered tensor name.
fn split_part(name: &str) -> Option<(Part, usize, String)> {
    let (prefix, rest) = name.split_once('.')?;
    let (index, tail) = rest.split_once('.')?;
    let index = index.parse().ok()?;
    match prefix {
        "layers" => Some((Part::Layer, index, tail.to_string())),
        "loc" | "conf" => Some((Part::Head, index, format!("{prefix}.{tail}"))),
        _ => None,
    }
}

/// A part's index and its tensors' tails and shapes, sorted by tail.
type Signature = (usize, Vec<(String, Vec<usize>)>);

/// The parts of kind `part` in `weights`, in index order.
fn parts(weights: &HashMap<String, Tensor>, part: Part) -> Vec<Signature> {
    let mut by_index: std::collections::BTreeMap<usize, Vec<(String, Vec<usize>)>> = Default::default();
    for (name, tensor) in weights {
        if let Some((_, index, tail)) = split_part(name).filter(|(p, ..)| *p == part) {
            by_index
                .entry(index)
                .or_default()
                .push((tail, tensor.dims().to_vec()));
        }
    }
    by_index
        .into_iter()
        .map(|(index, mut tensors)| {
            tensors.sort();
            (index, tensors)
        })
        .collect()
}

/// Positions `(i, j)` pairing `a[i]` with `b[j]` in order, as many pairs of
/// equal tensor lists as can be (the longest common subsequence, earliest
/// pairs first).
fn aligned(a: &[Signature], b: &[Signature]) -> Vec<(usize, usize)> {
    let same = |i: usize, j: usize| a[i].1 == b[j].1;
    // longest[i][j]: the most pairs between a[i..] and b[j..].
    let mut longest = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for i in (0..a.len()).rev() {
        for j in (0..b.len()).rev() {
            longest[i][j] = if same(i, j) {
                longest[i + 1][j + 1] + 1
            } else {
                longest[i + 1][j].max(longest[i][j + 1])
            };
        }
    }
    let (mut i, mut j, mut pairs) = (0, 0, Vec::new());
    while i < a.len() && j < b.len() {
        if same(i, j) && longest[i][j] == longest[i + 1][j + 1] + 1 {
            pairs.push((i, j));
            (i, j) = (i + 1, j + 1);
        } else if longest[i + 1][j] >= longest[i][j + 1] {
            i += 1;
        } else {
            j += 1;
        }
    }
    pairs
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

    /// Transplants a trained Light network into a fresh `config` one;
    /// returns the weights and the names left as they were.
    fn transplanted(config: SsdConfig) -> (HashMap<String, Tensor>, HashMap<String, Tensor>, Vec<String>) {
        let dev = Device::Cpu;
        let light = trained(&dev).weights().unwrap();
        let fresh = Trainer::new(config, &dev, AdamParams::default(), 2).unwrap();
        let mut weights = fresh.weights().unwrap();
        let copied = transplant(&light, &mut weights);
        let mut kept: Vec<String> = weights.keys().filter(|n| !copied.contains(n)).cloned().collect();
        kept.sort();
        (light, weights, kept)
    }

    fn assert_moved(
        weights: &HashMap<String, Tensor>,
        light: &HashMap<String, Tensor>,
        moved: &[(&str, &str)],
    ) {
        for (to, from) in moved {
            assert_eq!(abs_diff(&weights[*to], &light[*from]), 0.0, "{to}");
        }
    }

    #[test]
    fn light_600_takes_over_light_but_its_second_layer() {
        // Light600's layer 0 (3 -> 16 at stride 2) has Light's layer 0's
        // shapes; its layer 1 (16 -> 16) has none of Light's.
        let (light, weights, kept) = transplanted(SsdConfig::Light600);
        assert!(kept.iter().all(|n| n.starts_with("layers.1.")), "{kept:?}");
        assert!(kept.iter().any(|n| n == "layers.1.conv.weight"));
        assert_eq!(weights.len() - kept.len(), light.len());
        let moved = [
            ("layers.0.conv.weight", "layers.0.conv.weight"),
            ("layers.3.conv.weight", "layers.2.conv.weight"),
            ("conf.0.weight", "conf.0.weight"),
        ];
        assert_moved(&weights, &light, &moved);
    }

    #[test]
    fn light_fine_takes_over_light_but_its_new_layer_and_map() {
        let (light, weights, kept) = transplanted(SsdConfig::LightFine);
        assert!(
            kept.iter()
                .all(|n| n.starts_with("layers.2.") || n.starts_with("loc.0.") || n.starts_with("conf.0.")),
            "{kept:?}"
        );
        assert_eq!(weights.len() - kept.len(), light.len());
        let moved = [
            ("layers.1.conv.weight", "layers.1.conv.weight"),
            ("layers.4.conv.weight", "layers.2.conv.weight"),
            ("loc.1.weight", "loc.0.weight"),
            ("conf.6.bias", "conf.5.bias"),
        ];
        assert_moved(&weights, &light, &moved);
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
        #[cfg(unix)]
        for name in &names {
            use std::os::unix::fs::PermissionsExt;
            let mode = fs::metadata(dir.path().join(name)).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o644, "{name:?} readable by others");
        }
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

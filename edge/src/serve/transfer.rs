//! The checkpoint a client downloads from one edge and uploads to another:
//! one safetensors file of the detector's weights whose metadata names the
//! format, the configuration and its default boxes, and the rounds behind
//! the weights. An upload is checked whole (its size and CRC-32 as its first
//! chunk announced them, then the header, the configuration and every
//! tensor's name and shape) before the running model is touched.

use crate::detect::SsdConfig;
use crate::train::checkpoint::priors_fnv1a;
use candle_core::{Device, Tensor};
use std::collections::HashMap;

/// The `format` metadata value.
pub const FORMAT: &str = "clickbait-edge-weights/1";

/// Why an upload was refused.
#[derive(Debug, thiserror::Error)]
pub enum TransferError {
    /// Fewer or more bytes arrived than announced.
    #[error("{got} bytes arrived, {expected} were announced: truncated or padded")]
    Size {
        /// Bytes received.
        got: u64,
        /// Bytes announced in the first chunk.
        expected: u64,
    },
    /// The bytes do not match the announced CRC-32.
    #[error("CRC-32 {got:08x}, {expected:08x} was announced: corrupt")]
    Crc {
        /// Of the bytes received.
        got: u32,
        /// Announced.
        expected: u32,
    },
    /// The first chunk did not announce the size.
    #[error("the first chunk must announce the checkpoint's total_size and crc32")]
    Unannounced,
    /// Not a weights file of this format.
    #[error("not an edge checkpoint: {0}")]
    NotCheckpoint(String),
    /// Weights of another network.
    #[error("weights for {got}, this edge runs {expected}")]
    OtherModel {
        /// What the file says.
        got: String,
        /// The running model's.
        expected: String,
    },
    /// A tensor is missing, extra or of another shape.
    #[error("the weights do not fit the running model: {0}")]
    Mismatch(String),
    /// Writing the file failed.
    #[error("serialising the weights: {0}")]
    Serialise(String),
}

/// The checkpoint file of `weights`, `rounds` rounds into training `config`.
pub fn encode(
    weights: &HashMap<String, Tensor>,
    config: SsdConfig,
    rounds: u64,
) -> Result<Vec<u8>, TransferError> {
    let metadata = HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("config".to_string(), config.name().to_string()),
        ("priors_fnv1a".to_string(), priors_fnv1a(config)),
        ("rounds".to_string(), rounds.to_string()),
    ]);
    safetensors::serialize(weights.iter(), Some(metadata))
        .map_err(|e| TransferError::Serialise(e.to_string()))
}

/// Checks the received `bytes` against what the first chunk announced.
pub fn check_received(bytes: &[u8], size: u64, crc: u32) -> Result<(), TransferError> {
    if bytes.len() as u64 != size {
        return Err(TransferError::Size {
            got: bytes.len() as u64,
            expected: size,
        });
    }
    let got = crc32fast::hash(bytes);
    if got != crc {
        return Err(TransferError::Crc { got, expected: crc });
    }
    Ok(())
}

/// The weights and rounds of checkpoint `bytes`, which must be for `config`
/// with exactly the tensors `shapes` (names and dimensions) names.
pub fn decode(
    bytes: &[u8],
    config: SsdConfig,
    shapes: &[(String, Vec<usize>)],
    device: &Device,
) -> Result<(HashMap<String, Tensor>, u64), TransferError> {
    let not = |m: String| TransferError::NotCheckpoint(m);
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| not(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let get = |key: &str| {
        meta.get(key)
            .ok_or_else(|| not(format!("no {key:?} in its metadata")))
    };
    if get("format")? != FORMAT {
        return Err(not(format!(
            "format {:?}, this edge reads {FORMAT:?}",
            meta["format"]
        )));
    }
    let expected = config.name().to_string();
    if get("config")? != &expected || get("priors_fnv1a")? != &priors_fnv1a(config) {
        return Err(TransferError::OtherModel {
            got: format!("{} (default boxes {})", meta["config"], meta["priors_fnv1a"]),
            expected,
        });
    }
    let rounds = get("rounds")?
        .parse()
        .map_err(|_| not("rounds is not a number".into()))?;
    let tensors = candle_core::safetensors::load_buffer(bytes, device).map_err(|e| not(e.to_string()))?;
    if tensors.len() != shapes.len() {
        return Err(TransferError::Mismatch(format!(
            "{} tensors, the model has {}",
            tensors.len(),
            shapes.len()
        )));
    }
    for (name, dims) in shapes {
        match tensors.get(name) {
            Some(t) if t.dims() == dims.as_slice() => {}
            Some(t) => {
                return Err(TransferError::Mismatch(format!(
                    "{name} has shape {:?}, the model's is {dims:?}",
                    t.dims()
                )))
            }
            None => return Err(TransferError::Mismatch(format!("no tensor {name}"))),
        }
    }
    Ok((tensors, rounds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{AdamParams, Trainer};

    #[test]
    fn a_checkpoint_round_trips_and_bad_ones_are_refused() {
        let dev = Device::Cpu;
        let trainer = Trainer::new(SsdConfig::Tiny, &dev, AdamParams::default(), 1).unwrap();
        let (weights, shapes) = (trainer.weights().unwrap(), trainer.shapes());
        let bytes = encode(&weights, SsdConfig::Tiny, 7).unwrap();
        let crc = crc32fast::hash(&bytes);
        check_received(&bytes, bytes.len() as u64, crc).unwrap();
        let (back, rounds) = decode(&bytes, SsdConfig::Tiny, &shapes, &dev).unwrap();
        assert_eq!((back.len(), rounds), (weights.len(), 7));

        let cut = &bytes[..bytes.len() / 2];
        assert!(matches!(
            check_received(cut, bytes.len() as u64, crc),
            Err(TransferError::Size { .. })
        ));
        assert!(matches!(
            decode(cut, SsdConfig::Tiny, &shapes, &dev),
            Err(TransferError::NotCheckpoint(_))
        ));
        let mut flipped = bytes.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 0xff;
        assert!(matches!(
            check_received(&flipped, bytes.len() as u64, crc),
            Err(TransferError::Crc { .. })
        ));
        assert!(matches!(
            decode(&bytes, SsdConfig::Light, &shapes, &dev),
            Err(TransferError::OtherModel { .. })
        ));
        assert!(matches!(
            decode(&bytes, SsdConfig::Tiny, &shapes[1..], &dev),
            Err(TransferError::Mismatch(_))
        ));
    }
}

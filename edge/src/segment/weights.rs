//! The segmenter's weights file: one safetensors file whose header metadata
//! names the format and the network's shape, the training steps behind it,
//! the command that made it, and a CRC-32 of the tensors' values.
//!
//! Files are written under a temporary name and renamed into place; loading
//! checks the format, the CRC and every tensor's name and shape before
//! anything is used, so a torn, corrupt or mismatched file is refused whole.

use super::net::{INPUT, WIDTHS};
use crate::file_error::{temp_path, FileError};
use candle_core::{DType, Device, Tensor};
use std::collections::HashMap;
use std::fs;
use std::path::Path;

/// The `format` metadata value of this build's files.
pub const FORMAT: &str = "clickbait-segmenter/1";

/// What a weights file says about itself.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WeightsInfo {
    /// Training steps behind the weights.
    pub steps: u64,
    /// Where they come from (free text: the command that made them).
    pub source: String,
}

/// Why a weights file could not be written or read.
pub type WeightsError = FileError;

fn invalid(path: &Path, message: impl Into<String>) -> WeightsError {
    FileError::invalid(path, message)
}

/// The network shape the metadata records, so weights of another shape are
/// refused by name rather than by a tensor's dimensions.
fn shape_tag() -> String {
    let widths: Vec<String> = WIDTHS.iter().map(|w| w.to_string()).collect();
    format!("input {INPUT}, widths {}", widths.join(","))
}

/// CRC-32 of the tensors' f32 values, in name order.
fn crc32(tensors: &HashMap<String, Tensor>) -> candle_core::Result<String> {
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    let mut hasher = crc32fast::Hasher::new();
    for name in names {
        let values: Vec<f32> = tensors[name].to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
        hasher.update(name.as_bytes());
        for v in values {
            hasher.update(&v.to_le_bytes());
        }
    }
    Ok(format!("{:08x}", hasher.finalize()))
}

/// Writes `tensors` with `info` to `path` atomically (temporary file, then
/// rename).
pub fn save(tensors: &HashMap<String, Tensor>, info: &WeightsInfo, path: &Path) -> Result<(), WeightsError> {
    let metadata = HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("shape".to_string(), shape_tag()),
        (
            "crc32".to_string(),
            crc32(tensors).map_err(FileError::tensor(path))?,
        ),
        ("steps".to_string(), info.steps.to_string()),
        ("source".to_string(), info.source.clone()),
    ]);
    let bytes = safetensors::serialize(tensors.iter(), Some(metadata))
        .map_err(|e| invalid(path, format!("cannot serialise: {e}")))?;
    let tmp = temp_path(path);
    fs::write(&tmp, bytes).map_err(FileError::io(&tmp))?;
    fs::rename(&tmp, path).map_err(FileError::io(path))
}

/// Reads the weights at `path` onto `device`, checking format, shape tag and
/// CRC. The caller checks the tensor names and shapes against the network.
pub fn load(path: &Path, device: &Device) -> Result<(HashMap<String, Tensor>, WeightsInfo), WeightsError> {
    let bytes = fs::read(path).map_err(FileError::io(path))?;
    load_from_memory(&bytes, path, device)
}

/// [`load`] on the bytes of a weights file held in memory (the shipped
/// weights built into the binary); `path` is the name errors give it.
pub fn load_from_memory(
    bytes: &[u8],
    path: &Path,
    device: &Device,
) -> Result<(HashMap<String, Tensor>, WeightsInfo), WeightsError> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| {
        invalid(
            path,
            format!("not a safetensors file (truncated or corrupt?): {e}"),
        )
    })?;
    let meta = header.metadata().clone().unwrap_or_default();
    let get = |key: &str| {
        meta.get(key)
            .ok_or_else(|| invalid(path, format!("no {key:?} in its metadata: not segmenter weights")))
    };
    if get("format")? != FORMAT {
        return Err(invalid(
            path,
            format!("format {:?}, this build reads {FORMAT:?}", meta["format"]),
        ));
    }
    if get("shape")? != &shape_tag() {
        return Err(invalid(
            path,
            format!(
                "made for a network of {}, this build has {}",
                meta["shape"],
                shape_tag()
            ),
        ));
    }
    let steps = get("steps")?
        .parse()
        .map_err(|_| invalid(path, "steps is not a number"))?;
    let info = WeightsInfo {
        steps,
        source: get("source")?.clone(),
    };
    let tensors = candle_core::safetensors::load_buffer(bytes, device)
        .map_err(|e| invalid(path, format!("unreadable tensors: {e}")))?;
    let crc = crc32(&tensors).map_err(FileError::tensor(path))?;
    if &crc != get("crc32")? {
        return Err(invalid(
            path,
            "tensor values do not match their CRC-32: the file is corrupt",
        ));
    }
    Ok((tensors, info))
}

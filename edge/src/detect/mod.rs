//! The SSD detector (paper Section III-A): default boxes, matching and box
//! encoding, the MultiBox loss, NMS, the network in two configurations and
//! inference on frames.
//!
//! The heavy tensor operations go through [`ops`], the one place where faster
//! kernels plug in.

pub mod detector;
pub mod encoding;
pub mod loss;
pub mod nms;
pub mod ops;
pub mod priors;
pub mod ssd;

pub use detector::Detector;
pub use nms::ScoredBox;
pub use ssd::{Ssd, SsdConfig};

/// Why a device could not be had.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// A name other than `cpu` or `cuda`.
    #[error("unknown device {0:?} (expected cpu or cuda)")]
    Unknown(String),
    /// The GPU could not be opened (or the build lacks the `cuda` feature).
    #[error("cuda: {0}")]
    Cuda(#[source] candle_core::Error),
}

/// The device called `name`: `cpu`, or `cuda` (GPU 0; needs the `cuda`
/// feature, else candle refuses with an error saying so).
pub fn device(name: &str) -> Result<candle_core::Device, DeviceError> {
    match name {
        "cpu" => Ok(candle_core::Device::Cpu),
        "cuda" => candle_core::Device::new_cuda(0).map_err(DeviceError::Cuda),
        other => Err(DeviceError::Unknown(other.to_string())),
    }
}

//! Training the detector: augmentation, the online batch and round, the
//! optimizer, checkpoints, pretraining data.

pub mod adam;
pub mod augment;
pub mod average;
pub mod checkpoint;
#[cfg(test)]
mod cuda_agreement;
pub mod online;
pub mod pretrain;
pub mod reservoir;
mod state_error;
pub mod voc;

pub use adam::{Adam, AdamParams};
pub use online::{Published, Rewind, RoundNorm, Trainer};
pub use state_error::StateError;

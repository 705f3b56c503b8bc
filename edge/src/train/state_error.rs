//! The error of loading tensors into a network's variables or its optimizer
//! state: what does not fit, by name, before anything is changed.

/// Why a set of named tensors does not fit the variables (or the optimizer
/// moments) it is loaded into. Every variant but the last is found before
/// anything changes.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// A different number of tensors than there are variables.
    #[error("{got} tensors for the {expected} {what}")]
    Count {
        /// What the tensors are for, e.g. "variables of ssd-light".
        what: String,
        /// Tensors given.
        got: usize,
        /// Tensors expected.
        expected: usize,
    },
    /// A tensor whose shape differs from its variable's.
    #[error("{name}: shape {got:?}, expected {expected:?}")]
    Shape {
        /// The tensor's name.
        name: String,
        /// Its shape.
        got: Vec<usize>,
        /// The variable's shape.
        expected: Vec<usize>,
    },
    /// A variable without a tensor.
    #[error("no tensor {name} for the {what}")]
    Missing {
        /// The variable's name.
        name: String,
        /// What the tensors are for.
        what: String,
    },
    /// Copying a tensor into its variable failed.
    #[error(transparent)]
    Tensor(#[from] candle_core::Error),
}

//! Errors of the models crate, and the shape check every method runs on its inputs.

use burn::tensor::Tensor;

/// Everything that can go wrong when building, feeding or (de)serialising a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The configuration is inconsistent (the message names the fields).
    #[error("invalid model config: {0}")]
    InvalidConfig(String),
    /// A tensor could not be read back to the host.
    #[error("reading tensor {0}")]
    Tensor(String),
    /// An input tensor has the wrong shape for the config.
    #[error("tensor `{name}` has shape {got:?}, expected {expected:?}")]
    Shape {
        /// Field name of the batch.
        name: &'static str,
        /// Shape found.
        got: Vec<usize>,
        /// Shape expected by the config.
        expected: Vec<usize>,
    },
    /// A checkpoint could not be written or read, or does not match the model.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The output lacks a field the loss needs (e.g. `aux` was off in `forward`).
    #[error("output is missing `{0}` (run forward with aux = true for training)")]
    MissingOutput(&'static str),
    /// The model needs an input the batch does not carry.
    #[error("the model needs the input `{0}`, which the batch does not carry")]
    MissingInput(&'static str),
}

/// `Ok` when `t` has shape `expected`, else [`ModelError::Shape`] naming the batch field `name`.
pub fn check_shape<const D: usize>(
    name: &'static str,
    t: &Tensor<D>,
    expected: [usize; D],
) -> Result<(), ModelError> {
    let got = t.dims();
    if got != expected {
        return Err(ModelError::Shape { name, got: got.to_vec(), expected: expected.to_vec() });
    }
    Ok(())
}

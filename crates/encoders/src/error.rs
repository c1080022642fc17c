//! Errors of the encoders crate: checkpoint reading and checking, configs, preprocessing and the
//! feature cache. Every variant names the file and, for tensors, the tensor and its shapes.

use std::path::PathBuf;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    /// A file could not be read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The checkpoint file could not be parsed (not a safetensors / PyTorch file, truncated, ...).
    #[error("checkpoint {path}: cannot read it: {message}")]
    CheckpointFormat {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        message: String,
    },
    /// A tensor the model needs is not in the checkpoint.
    #[error("checkpoint {source_name}: missing tensor `{name}` (the model expects shape {expected:?})")]
    MissingTensor {
        /// The checkpoint (file name or `random(seed)`).
        source_name: String,
        /// The tensor, in the Hugging Face naming.
        name: String,
        /// The shape the model expects.
        expected: Vec<usize>,
    },
    /// A tensor of the checkpoint has the wrong shape.
    #[error("checkpoint {source_name}: tensor `{name}` has shape {found:?}, the model expects {expected:?}")]
    ShapeMismatch {
        /// The checkpoint.
        source_name: String,
        /// The tensor, in the Hugging Face naming.
        name: String,
        /// The shape the model expects.
        expected: Vec<usize>,
        /// The shape found in the file.
        found: Vec<usize>,
    },
    /// The checkpoint holds a tensor that belongs to no part of the model and is not on the list
    /// of known, ignorable extras (decoder, vision tower, `position_ids` buffers, ...).
    #[error("checkpoint {source_name}: unexpected tensor `{name}` with shape {shape:?}")]
    UnexpectedTensor {
        /// The checkpoint.
        source_name: String,
        /// The tensor, after the remap to the Hugging Face naming.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
    },
    /// A fused tensor (qkv) could not be split.
    #[error("checkpoint {source_name}: tensor `{name}` with shape {shape:?} cannot be split in {parts}")]
    BadFusedTensor {
        /// The checkpoint.
        source_name: String,
        /// The fused tensor, original naming.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// How many parts were wanted.
        parts: usize,
    },
    /// A config is inconsistent (width not divisible by heads, image not a multiple of the patch...).
    #[error("invalid config: {0}")]
    Config(String),
    /// An input tensor or token sequence does not fit the model.
    #[error("invalid input: {0}")]
    Input(String),
    /// An image could not be preprocessed.
    #[error("image {path}: {message}")]
    Image {
        /// The frame file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The feature cache on disk was written with other encoders, checkpoints, preprocessing or
    /// data than the ones asked for.
    #[error("feature cache {dir} is stale: {reasons}; delete it or extract into another directory")]
    StaleCache {
        /// The cache directory.
        dir: PathBuf,
        /// Every field that differs, `field: cache has X, expected Y`, joined by `; `.
        reasons: String,
    },
    /// The feature cache is damaged or not a feature cache.
    #[error("feature cache {path}: {message}")]
    Cache {
        /// The file of the cache.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A benchmark file (manifest, frame) could not be read; the error names the file. Boxed:
    /// it is the largest variant by far.
    #[error(transparent)]
    Dataset(Box<datasets::DatasetError>),
}

impl From<datasets::DatasetError> for EncoderError {
    fn from(e: datasets::DatasetError) -> Self {
        EncoderError::Dataset(Box::new(e))
    }
}

impl EncoderError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EncoderError::Io { path: path.into(), source }
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, EncoderError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn causes_are_sources_and_shown_once() {
        let e = EncoderError::io("ckpt/model.safetensors", std::io::Error::other("disk on fire"));
        assert_eq!(e.to_string(), "ckpt/model.safetensors");
        assert_eq!(util::error_chain(&e), "ckpt/model.safetensors: disk on fire");
        let d = EncoderError::from(datasets::DatasetError::new("frames/000000.png", "cannot decode image"));
        assert_eq!(util::error_chain(&d), "frames/000000.png: cannot decode image");
    }
}

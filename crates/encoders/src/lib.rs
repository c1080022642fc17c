//! Frozen pretrained encoders of Exo2EgoPose (paper §3.2, §4.1.3): the CLIP ViT-B/32 text tower,
//! the MAE ViT-B/16 encoder and DINOv2 ViT-B/14, natively in burn, loading the official
//! checkpoints (Hugging Face safetensors by default, the original releases through one remap
//! table per model), with `paper` and `tiny` presets, per-encoder image preprocessing and the
//! on-disk feature cache that `exo2egopose extract` writes and training reads.
//!
//! See `docs/encoders.md` for the checkpoint names, the cache layout and the parity figures.

pub mod cache;
pub mod clip_text;
pub mod dinov2;
pub mod error;
pub mod extract;
pub mod frozen;
pub mod loader;
pub mod mae;
pub mod preprocess;
pub mod pretrain;
pub mod tokenizer;
pub mod vit;

pub use cache::{
    CacheSpec, CacheWriter, CheckpointId, DatasetId, EncoderSpec, EpisodeFeatures, FeatureArray, FeatureCache,
};
pub use clip_text::{ClipTextConfig, ClipTextModel, ClipTextOutput, l2_normalize};
pub use dinov2::{Dinov2Config, Dinov2Model, PosInterpolation};
pub use error::{EncoderError, Result};
pub use extract::{EncoderSet, EncoderSettings, EpisodeFrames, Frame, Preset, dataset_id, extract_episode};
pub use frozen::FrozenEncoder;
pub use loader::{ModelKind, Naming, RawTensor, TensorSpec, Weights};
pub use mae::{MaeConfig, MaeEncoder};
pub use preprocess::{PreprocessConfig, Resample, RgbView};
pub use tokenizer::ClipTokenizer;

/// The progress-bar crate, re-exported for the `extract` command.
pub use indicatif;

/// burn's run-time device type, re-exported so callers need no direct burn dependency
/// (`Device::flex()` is the CPU backend).
pub use burn::tensor::Device;

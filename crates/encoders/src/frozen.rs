//! What the three frozen encoders (CLIP text, MAE, DINOv2) share: a config checks itself, lists
//! the tensors of its checkpoint and assembles its model from checked weights; the random
//! stand-in, checkpoint loading, building from canonical weights and the parameter count follow
//! from those three ([`FrozenEncoder`]).

use std::path::Path;

use burn::tensor::Device;

use crate::error::Result;
use crate::loader::{self, ModelKind, Naming, TensorSpec, Weights};

/// A frozen encoder, implemented by its config (`MaeConfig`, `Dinov2Config`, `ClipTextConfig`).
///
/// Each config also has `num_params`, `init`, `load` and `build` as inherent methods, which
/// forward to the ones here, so callers need not import the trait.
pub trait FrozenEncoder {
    /// The burn module the config builds.
    type Model;

    /// Which remap table its checkpoints go through.
    const KIND: ModelKind;

    /// Checks the hyper-parameters (sizes, divisibility); the error names the fields.
    fn validate(&self) -> Result<()>;

    /// The tensors of a checkpoint: Hugging Face names, PyTorch shapes, random initialisation.
    fn tensor_specs(&self) -> Vec<TensorSpec>;

    /// Builds the model from weights already checked against [`FrozenEncoder::tensor_specs`],
    /// consuming every tensor.
    fn assemble(&self, w: Weights, device: &Device) -> Result<Self::Model>;

    /// Parameters of the model: the values of the checkpoint's tensors.
    fn num_params(&self) -> usize {
        loader::count_params(&self.tensor_specs())
    }

    /// Random stand-in weights from `seed` (each tensor its own stream, see [`Weights::random`]).
    fn init(&self, seed: u64, device: &Device) -> Result<Self::Model> {
        self.validate()?;
        self.build(Weights::random(&self.tensor_specs(), seed), device)
    }

    /// Loads a checkpoint file (safetensors or PyTorch), remapped from `naming`, which is
    /// detected from the keys when `None`, and checked tensor by tensor.
    fn load(&self, path: &Path, naming: Option<Naming>, device: &Device) -> Result<Self::Model> {
        self.validate()?;
        let w = loader::load_weights(Self::KIND, path, naming, &self.tensor_specs())?;
        self.build(w, device)
    }

    /// Builds from canonical weights (validated and checked here too).
    fn build(&self, w: Weights, device: &Device) -> Result<Self::Model> {
        self.validate()?;
        w.check(&self.tensor_specs())?;
        self.assemble(w, device)
    }
}

/// Gives a config the provided methods of [`FrozenEncoder`] as inherent methods (forwarding, with
/// the config's own documentation), so `cfg.load(..)` works without importing the trait.
macro_rules! inherent_frozen_encoder_api {
    ($config:ty, num_params: $num_params:literal, init: $init:literal, load: $load:literal $(,)?) => {
        impl $config {
            #[doc = $num_params]
            pub fn num_params(&self) -> usize {
                <Self as $crate::FrozenEncoder>::num_params(self)
            }

            #[doc = $init]
            pub fn init(
                &self,
                seed: u64,
                device: &burn::tensor::Device,
            ) -> $crate::Result<<Self as $crate::FrozenEncoder>::Model> {
                <Self as $crate::FrozenEncoder>::init(self, seed, device)
            }

            #[doc = $load]
            pub fn load(
                &self,
                path: &std::path::Path,
                naming: Option<$crate::Naming>,
                device: &burn::tensor::Device,
            ) -> $crate::Result<<Self as $crate::FrozenEncoder>::Model> {
                <Self as $crate::FrozenEncoder>::load(self, path, naming, device)
            }

            /// Builds from canonical weights (checked here too).
            pub fn build(
                &self,
                w: $crate::Weights,
                device: &burn::tensor::Device,
            ) -> $crate::Result<<Self as $crate::FrozenEncoder>::Model> {
                <Self as $crate::FrozenEncoder>::build(self, w, device)
            }
        }
    };
}

pub(crate) use inherent_frozen_encoder_api;

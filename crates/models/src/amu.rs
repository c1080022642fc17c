//! Adaptive Modulation Unit (§3.4, eqs. 16 and 21): `MLP(SiLU(c))` split into modulation vectors.
//!
//! docs/design.md §4: the "MLP" is one Linear(C → k·C) (k = 6 for the global AMU, 3 for the local),
//! zero-initialised (DiT adaLN-Zero) so that every α starts at 0 and GLMM starts as the identity.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::silu;
use burn::tensor::{Device, Tensor};

use crate::layers::linear_zero;

/// The AMU.
#[derive(Module, Debug)]
pub struct Amu {
    /// `C → chunks·C`, zero-initialised.
    pub linear: Linear,
    /// Number of modulation vectors.
    pub chunks: usize,
}

impl Amu {
    /// Builds an AMU producing `chunks` vectors of width `dim` from a `dim`-wide condition.
    pub fn new(dim: usize, chunks: usize, device: &Device) -> Self {
        Self { linear: linear_zero(dim, chunks * dim, device), chunks }
    }

    /// # Shapes
    /// - cond: `[n, s, C]` → `chunks` tensors `[n, s, C]`
    pub fn forward(&self, cond: Tensor<3>) -> Vec<Tensor<3>> {
        self.linear.forward(silu(cond)).chunk(self.chunks, 2)
    }
}

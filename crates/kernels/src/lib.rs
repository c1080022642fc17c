//! exo2egopose's CPU kernels on burn-flex, reached through burn's backend-extension API.
//!
//! burn 0.22's autodiff records attention and LayerNorm as their backend-generic
//! decompositions (eleven and nine ops, each a pass on one thread on flex, and as many in the
//! backward), burn-flex runs GELU and its gradient on one thread, draws dropout masks one
//! sampler call at a time, and copies every head split of a projection. On flex (and autodiff
//! over flex) the functions of this crate replace those with:
//!
//! - [`attention`]: one operation, and one autodiff node with its own backward
//!   ([`cpu::attention`]); the forward reads head splits in place and takes the softmax's exp
//!   vectorised;
//! - [`layer_norm`]: one autodiff node, burn-flex's fused forward and a backward kernel
//!   ([`cpu::layer_norm`]);
//! - [`gelu`]: GELU and its gradient split over rayon's threads ([`cpu::gelu`]);
//! - [`dropout`]: masks from a counter-based stream keyed by the seeded generator, filled in
//!   parallel ([`cpu::dropout`]);
//! - [`split_heads`]: the `[b, s, heads, d]` head split of a strided projection as a view.
//!
//! On every other backend each function is burn's own op. The values are those of burn's ops to
//! rounding (the tests compare outputs and gradients), except the dropout masks, which are
//! other draws of the same distribution. Everything here uses burn-flex's public API only, so the
//! crate builds against the registry's burn-flex.
//!
//! What each kernel gained when it went in, measured A/B on the `paper` and `tiny` training
//! steps, is in docs/performance-log.md (*What was tried, and what it gained*: the attention and
//! LayerNorm nodes, GELU in parallel, dropout masks in parallel, attention reading its operands in
//! place with a vectorised exp); docs/performance.md has the step before and after the move.

pub mod cpu {
    //! The kernels on flex tensors, for callers that hold flex primitives.
    /// Attention's forward and backward ([`NAIVE_SCORE_BUDGET`](attention::NAIVE_SCORE_BUDGET), what they cover).
    pub mod attention {
        pub use crate::attention::{NAIVE_SCORE_BUDGET, attention, attention_backward, covers};
    }
    /// LayerNorm's backward.
    pub mod layer_norm {
        pub use crate::layer_norm::{LayerNormGrads, layer_norm_backward};
    }
    /// GELU and its gradient in parallel.
    pub mod gelu {
        pub use crate::gelu::{gelu, gelu_backward};
    }
    /// Dropout masks from a counter-based stream.
    pub mod dropout {
        pub use crate::dropout::bernoulli_f32;
    }
}

#[allow(unsafe_code)]
mod attention;
mod dropout;
mod gelu;
mod layer_norm;
mod ops;
mod shared;

pub use ops::{
    applies, applies_autodiff, attention, dropout, gelu, layer_norm, layer_norm_plain, split_heads,
};

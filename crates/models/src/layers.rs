//! Small building blocks shared by several paper blocks: initialisers, multi-head
//! (cross-)attention with PyTorch `nn.MultiheadAttention` shapes, LayerNorm, AdaLN. The tensor
//! helpers the encoders share too (head split/merge, sin-cos table, L2 normalisation) are in the
//! `nn` crate.

use burn::module::{Module, Param};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::{Bool, Device, Tensor};
use nn::{merge_heads, split_heads};

/// Linear layer with weights ~ N(0, std) and zero bias (GPT-2 `_init_weights`,
/// docs/design.md §4 Backbone).
pub fn linear_normal(d_in: usize, d_out: usize, bias: bool, std: f64, device: &Device) -> Linear {
    let lin = LinearConfig::new(d_in, d_out)
        .with_bias(false)
        .with_initializer(Initializer::Normal { mean: 0.0, std })
        .init(device);
    Linear { weight: lin.weight, bias: bias.then(|| Initializer::Zeros.init([d_out], device)) }
}

/// Linear layer with PyTorch's default initialisation (Kaiming-uniform, as burn's default).
pub fn linear_default(d_in: usize, d_out: usize, bias: bool, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out).with_bias(bias).init(device)
}

/// Linear layer with zero weight and zero bias (adaLN-Zero, DiT).
pub fn linear_zero(d_in: usize, d_out: usize, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out).with_initializer(Initializer::Zeros).init(device)
}

/// Scaled dot-product attention (1/√d scale): the project's kernel on the CPU backend (one
/// autodiff node in training, [`kernels::attention`]), burn's op elsewhere.
///
/// # Shapes
/// - q: `[n, heads, sq, d]`, k/v: `[n, heads, sk, d]`, mask: `[n, heads, sq, sk]` (true = masked)
/// - output: `[n, heads, sq, d]`
pub fn sdpa(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, mask: Option<Tensor<4, Bool>>) -> Tensor<4> {
    kernels::attention(q, k, v, mask, false)
}

/// The LayerNorm epsilon of the blocks that do not configure one (PyTorch's and burn's
/// default).
pub const LN_EPS: f64 = 1e-5;

/// LayerNorm over the last axis with a learned scale and shift (PyTorch `nn.LayerNorm(c, eps)`,
/// burn's `nn::LayerNorm` with the same parameter names, `gamma` and `beta`, so checkpoints
/// read and write as before).
///
/// The model's own type rather than burn's because burn's keeps its epsilon private: in
/// training on the CPU backend the forward and backward run as one autodiff node
/// ([`kernels::layer_norm`]), which needs it. Everywhere else it is burn's `layer_norm` op.
#[derive(Module, Debug)]
pub struct LayerNorm {
    /// Scale `[c]`, initialised to ones (PyTorch `weight`).
    pub gamma: Param<Tensor<1>>,
    /// Shift `[c]`, initialised to zeros (PyTorch `bias`).
    pub beta: Param<Tensor<1>>,
    /// Added to the variance.
    pub epsilon: f64,
}

impl LayerNorm {
    /// A LayerNorm of width `c` (ones and zeros, as PyTorch).
    pub fn new(c: usize, epsilon: f64, device: &Device) -> Self {
        Self {
            gamma: Initializer::Ones.init([c], device),
            beta: Initializer::Zeros.init([c], device),
            epsilon,
        }
    }

    /// `(x − mean) / √(var + ε) · gamma + beta`, biased variance over the last axis.
    ///
    /// # Shapes
    /// - x: `[..., c]` → `[..., c]`
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let [c] = self.gamma.dims();
        assert_eq!(x.dims()[D - 1], c, "LayerNorm of width {c} applied to width {}", x.dims()[D - 1]);
        layer_norm(x, self.gamma.val(), self.beta.val(), self.epsilon)
    }
}

/// `(x − mean) / √(var + ε) · gamma + beta` over the last axis: one autodiff node in training
/// on the CPU backend, burn's `layer_norm` op elsewhere ([`kernels::layer_norm`]).
fn layer_norm<const D: usize>(x: Tensor<D>, gamma: Tensor<1>, beta: Tensor<1>, eps: f64) -> Tensor<D> {
    kernels::layer_norm(x, gamma, beta, eps)
}

/// LayerNorm over the last axis without affine parameters (biased variance).
pub use kernels::layer_norm_plain;

/// AdaLN (DiT, eqs. 17, 19, 22): `(1 + γ) ⊙ LN(x) + β`, LN without affine.
///
/// # Shapes
/// - x: `[n, s, c]`; gamma, beta: `[n, 1 or s, c]` → `[n, s, c]`
pub fn adaln(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, eps: f64) -> Tensor<3> {
    layer_norm_plain(x, eps).mul(gamma.add_scalar(1.0)).add(beta)
}

/// Multi-head attention with the parameter shapes of PyTorch
/// `nn.MultiheadAttention(embed_dim, heads, kdim, vdim)`: separate q/k/v projections with bias
/// (PyTorch stores them as `q_proj_weight`, `k_proj_weight`, `v_proj_weight`, `in_proj_bias`
/// when `kdim != embed_dim`), and `out_proj`.
#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    /// Query projection `C → C`.
    pub q_proj: Linear,
    /// Key projection `C_kv → C`.
    pub k_proj: Linear,
    /// Value projection `C_kv → C`.
    pub v_proj: Linear,
    /// Output projection `C → C`.
    pub out_proj: Linear,
    /// Number of heads.
    pub heads: usize,
}

impl MultiHeadAttention {
    /// Builds the layer (PyTorch default initialisation).
    pub fn new(dim: usize, kv_dim: usize, heads: usize, device: &Device) -> Self {
        assert!(dim.is_multiple_of(heads), "attention width {dim} not divisible by {heads} heads");
        Self {
            q_proj: linear_default(dim, dim, true, device),
            k_proj: linear_default(kv_dim, dim, true, device),
            v_proj: linear_default(kv_dim, dim, true, device),
            out_proj: linear_default(dim, dim, true, device),
            heads,
        }
    }

    /// Attention of `x` to `kv` (no mask).
    ///
    /// # Shapes
    /// - x: `[n, sq, C]`, kv: `[n, sk, C_kv]` → `[n, sq, C]`
    pub fn forward(&self, x: Tensor<3>, kv: Tensor<3>) -> Tensor<3> {
        let q = split_heads(self.q_proj.forward(x), self.heads);
        let k = split_heads(self.k_proj.forward(kv.clone()), self.heads);
        let v = split_heads(self.v_proj.forward(kv), self.heads);
        self.out_proj.forward(merge_heads(sdpa(q, k, v, None)))
    }
}

//! Small building blocks shared by several paper blocks: initialisers, multi-head
//! (cross-)attention with PyTorch `nn.MultiheadAttention` shapes, head split/merge, AdaLN.

use burn::module::Module;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Bool, Device, Tensor};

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

/// `[n, s, heads·d]` → `[n, heads, s, d]`.
pub fn split_heads(x: Tensor<3>, heads: usize) -> Tensor<4> {
    let [n, s, c] = x.dims();
    x.reshape([n, s, heads, c / heads]).swap_dims(1, 2)
}

/// `[n, heads, s, d]` → `[n, s, heads·d]`.
pub fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [n, h, s, d] = x.dims();
    x.swap_dims(1, 2).reshape([n, s, h * d])
}

/// Scaled dot-product attention through burn's fused op (1/√d scale).
///
/// # Shapes
/// - q: `[n, heads, sq, d]`, k/v: `[n, heads, sk, d]`, mask: `[n, heads, sq, sk]` (true = masked)
/// - output: `[n, heads, sq, d]`
pub fn sdpa(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, mask: Option<Tensor<4, Bool>>) -> Tensor<4> {
    if crate::fused::applies(&q) {
        return crate::fused::attention(q, k, v, mask);
    }
    attention(q, k, v, mask, None, AttentionModuleOptions::default())
}

/// LayerNorm over the last axis without affine parameters (biased variance).
///
/// # Shapes
/// - x: `[..., c]` → `[..., c]`
pub fn layer_norm_plain<const D: usize>(x: Tensor<D>, eps: f64) -> Tensor<D> {
    let (var, mean) = x.clone().var_mean_bias(D - 1);
    (x - mean).div(var.add_scalar(eps).sqrt())
}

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

/// 2-D sin-cos position table of MAE / GR-1 (`get_2d_sincos_pos_embed(dim, grid)`), row-major
/// patches (index = row·grid + col); the first `dim/2` values encode the column, the rest the row.
/// Returns `grid·grid·dim` values.
pub fn sincos_2d(dim: usize, grid: usize) -> Vec<f32> {
    assert!(dim.is_multiple_of(4), "sin-cos position width {dim} must be a multiple of 4");
    let half = dim / 2;
    let quarter = half / 2;
    let mut out = Vec::with_capacity(grid * grid * dim);
    let enc = |pos: f64, buf: &mut Vec<f32>| {
        let omega = |k: usize| 1.0 / 10000f64.powf(k as f64 / quarter as f64);
        for k in 0..quarter {
            buf.push((pos * omega(k)).sin() as f32);
        }
        for k in 0..quarter {
            buf.push((pos * omega(k)).cos() as f32);
        }
    };
    for row in 0..grid {
        for col in 0..grid {
            enc(col as f64, &mut out);
            enc(row as f64, &mut out);
        }
    }
    out
}

/// `x / (‖x‖₂ + 1e-6)` along the last axis (zero rows stay zero).
pub fn l2_normalise<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let norm = x.clone().powi_scalar(2).sum_dim(D - 1).sqrt().add_scalar(1e-6);
    x.div(norm)
}

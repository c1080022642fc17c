//! Perceiver resampler (§3.2 "PR"; GR-1's, from lucidrains/flamingo-pytorch, docs/design.md §4 Tokens per timestep).
//!
//! Learned latents cross-attend to `[LN(media); LN(latents)]` (keys include the latents), with a
//! residual FeedForward (LN → Linear → GELU → Linear, no biases) per layer and a final LN. The CLS
//! token bypasses the resampler (handled by the caller). One instance per visual encoder.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Distribution, Tensor};
use kernels::gelu;

use crate::layers::{LN_EPS, LayerNorm, linear_default, sdpa};
use nn::{merge_heads, split_heads};

/// Config of [`Perceiver`].
#[derive(Config, Debug)]
pub struct PerceiverConfig {
    /// Width of the media tokens and latents (C_v = 768, §4.1.3).
    pub dim: usize,
    /// Number of layers (GR-1 `depth = 3`).
    #[config(default = 3)]
    pub depth: usize,
    /// Width per head (GR-1 `dim_head = 128`).
    #[config(default = 128)]
    pub dim_head: usize,
    /// Number of heads (GR-1 `heads = 4`).
    #[config(default = 4)]
    pub heads: usize,
    /// Number of output latents N (§4.1.3: N = 9).
    #[config(default = 9)]
    pub num_latents: usize,
    /// FeedForward expansion (flamingo default 4).
    #[config(default = 4)]
    pub ff_mult: usize,
}

/// Cross-attention of latents to media and latents.
#[derive(Module, Debug)]
pub struct PerceiverAttention {
    /// LN of the media tokens.
    pub norm_media: LayerNorm,
    /// LN of the latents.
    pub norm_latents: LayerNorm,
    /// `dim → heads·dim_head`, no bias.
    pub to_q: Linear,
    /// `dim → 2·heads·dim_head`, no bias.
    pub to_kv: Linear,
    /// `heads·dim_head → dim`, no bias.
    pub to_out: Linear,
    /// Number of heads.
    pub heads: usize,
}

/// LN → Linear → GELU → Linear.
#[derive(Module, Debug)]
pub struct FeedForward {
    /// Input LN.
    pub norm: LayerNorm,
    /// `dim → mult·dim`, no bias.
    pub fc1: Linear,
    /// `mult·dim → dim`, no bias.
    pub fc2: Linear,
}

/// One resampler layer.
#[derive(Module, Debug)]
pub struct PerceiverLayer {
    /// Attention sub-block.
    pub attn: PerceiverAttention,
    /// FeedForward sub-block.
    pub ff: FeedForward,
}

/// The perceiver resampler.
#[derive(Module, Debug)]
pub struct Perceiver {
    /// Learned latents `[N, dim]` (randn init).
    pub latents: Param<Tensor<2>>,
    /// One learned vector added to every media token (`media_pos_emb`, randn init).
    pub media_pos_emb: Param<Tensor<1>>,
    /// Layers.
    pub layers: Vec<PerceiverLayer>,
    /// Final LN.
    pub norm: LayerNorm,
}

impl PerceiverConfig {
    /// Builds the resampler.
    pub fn init(&self, device: &Device) -> Perceiver {
        let inner = self.dim_head * self.heads;
        let ln = || LayerNorm::new(self.dim, LN_EPS, device);
        let layers = (0..self.depth)
            .map(|_| PerceiverLayer {
                attn: PerceiverAttention {
                    norm_media: ln(),
                    norm_latents: ln(),
                    to_q: linear_default(self.dim, inner, false, device),
                    to_kv: linear_default(self.dim, 2 * inner, false, device),
                    to_out: linear_default(inner, self.dim, false, device),
                    heads: self.heads,
                },
                ff: FeedForward {
                    norm: ln(),
                    fc1: linear_default(self.dim, self.ff_mult * self.dim, false, device),
                    fc2: linear_default(self.ff_mult * self.dim, self.dim, false, device),
                },
            })
            .collect();
        let normal = Distribution::Normal(0.0, 1.0);
        Perceiver {
            latents: Param::from_tensor(Tensor::random([self.num_latents, self.dim], normal, device)),
            media_pos_emb: Param::from_tensor(Tensor::random([self.dim], normal, device)),
            layers,
            norm: ln(),
        }
    }
}

impl PerceiverAttention {
    /// # Shapes
    /// - x: `[n, P, dim]`, latents: `[n, N, dim]` → `[n, N, dim]`
    pub fn forward(&self, x: Tensor<3>, latents: Tensor<3>) -> Tensor<3> {
        let xn = self.norm_media.forward(x);
        let ln = self.norm_latents.forward(latents);
        let q = split_heads(self.to_q.forward(ln.clone()), self.heads);
        let kv = self.to_kv.forward(Tensor::cat(vec![xn, ln], 1)); // [n, P+N, 2·inner]
        let mut parts = kv.chunk(2, 2).into_iter();
        let (k, v) = match (parts.next(), parts.next()) {
            (Some(k), Some(v)) => (k, v),
            _ => unreachable!("chunk(2) yields two parts"),
        };
        let ctx = sdpa(q, split_heads(k, self.heads), split_heads(v, self.heads), None);
        self.to_out.forward(merge_heads(ctx))
    }
}

impl Perceiver {
    /// Resamples media tokens to `N` latents.
    ///
    /// # Shapes
    /// - x: `[n, P, dim]` (patch tokens, no CLS) → `[n, N, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [n, _p, dim] = x.dims();
        let x = x + self.media_pos_emb.val().reshape([1, 1, dim]);
        let [nl, _] = self.latents.dims();
        let mut lat = self.latents.val().reshape([1, nl, dim]).expand([n, nl, dim]);
        for layer in &self.layers {
            lat = layer.attn.forward(x.clone(), lat.clone()) + lat;
            let ff = &layer.ff;
            lat = ff.fc2.forward(gelu(ff.fc1.forward(ff.norm.forward(lat.clone())))) + lat;
        }
        self.norm.forward(lat)
    }
}

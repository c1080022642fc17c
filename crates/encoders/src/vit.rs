//! Blocks shared by the MAE ViT-B/16 and DINOv2 ViT-B/14 encoders (paper §3.2, §4.1.3): the
//! patch embedding, the Hugging Face `ViTAttention` (separate query/key/value projections and an
//! output dense layer, no mask) and the bicubic resampling of a
//! learned position grid (PyTorch `interpolate(mode="bicubic", align_corners=False)`).

use burn::module::Module;
use burn::nn::Linear;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor};
use nn::{merge_heads, sdpa, split_heads};

use crate::error::Result;
use crate::loader::{Init, Specs, Weights};

/// Hugging Face `ViTSelfAttention`: query, key and value projections.
#[derive(Module, Debug)]
pub struct ViTSelfAttention {
    /// `attention.attention.query`.
    pub query: Linear,
    /// `attention.attention.key`.
    pub key: Linear,
    /// `attention.attention.value`.
    pub value: Linear,
    /// Number of heads.
    pub num_heads: usize,
}

/// Hugging Face `ViTSelfOutput`: the output projection.
#[derive(Module, Debug)]
pub struct ViTSelfOutput {
    /// `attention.output.dense`.
    pub dense: Linear,
}

/// Hugging Face `ViTAttention` (also DINOv2's): un-masked multi-head self-attention.
#[derive(Module, Debug)]
pub struct ViTAttention {
    /// Projections to q, k, v.
    pub attention: ViTSelfAttention,
    /// Output projection.
    pub output: ViTSelfOutput,
}

impl ViTAttention {
    /// Tensor list under `{p}.attention.attention.{query,key,value}` and `{p}.attention.output.dense`.
    pub(crate) fn specs(s: &mut Specs, p: &str, d: usize) {
        for n in ["query", "key", "value"] {
            s.linear(&format!("{p}.attention.attention.{n}"), d, d, true);
        }
        s.linear(&format!("{p}.attention.output.dense"), d, d, true);
    }

    /// Builds from `{p}.attention.*`.
    pub(crate) fn from_weights(
        w: &mut Weights,
        p: &str,
        d: usize,
        heads: usize,
        device: &Device,
    ) -> Result<Self> {
        Ok(ViTAttention {
            attention: ViTSelfAttention {
                query: w.linear(&format!("{p}.attention.attention.query"), d, d, true, device)?,
                key: w.linear(&format!("{p}.attention.attention.key"), d, d, true, device)?,
                value: w.linear(&format!("{p}.attention.attention.value"), d, d, true, device)?,
                num_heads: heads,
            },
            output: ViTSelfOutput {
                dense: w.linear(&format!("{p}.attention.output.dense"), d, d, true, device)?,
            },
        })
    }

    /// Self-attention over all tokens.
    ///
    /// # Shapes
    /// - x: `[batch, tokens, dim]`
    /// - output: `[batch, tokens, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.attention.num_heads;
        let q = split_heads(self.attention.query.forward(x.clone()), h);
        let k = split_heads(self.attention.key.forward(x.clone()), h);
        let v = split_heads(self.attention.value.forward(x), h);
        self.output.dense.forward(merge_heads(sdpa(q, k, v, None, false)))
    }
}

/// Hugging Face `ViTPatchEmbeddings`: a `patch × patch` convolution with stride `patch`.
#[derive(Module, Debug)]
pub struct PatchEmbeddings {
    /// `embeddings.patch_embeddings.projection`.
    pub projection: Conv2d,
}

impl PatchEmbeddings {
    /// Tensor list of `embeddings.patch_embeddings.projection`: weight `[d, c_in, patch, patch]`
    /// (normal, std 0.02) and bias `[d]`.
    pub(crate) fn specs(s: &mut Specs, c_in: usize, d: usize, patch: usize) {
        s.push("embeddings.patch_embeddings.projection.weight", &[d, c_in, patch, patch], Init::Normal(0.02));
        s.push("embeddings.patch_embeddings.projection.bias", &[d], Init::Zeros);
    }

    /// Builds from `embeddings.patch_embeddings.projection`.
    pub(crate) fn from_weights(
        w: &mut Weights,
        c_in: usize,
        d: usize,
        patch: usize,
        device: &Device,
    ) -> Result<Self> {
        Ok(PatchEmbeddings {
            projection: w.patch_conv("embeddings.patch_embeddings.projection", c_in, d, patch, device)?,
        })
    }

    /// Image to patch tokens, row-major over the patch grid.
    ///
    /// # Shapes
    /// - pixels: `[batch, channels, height, width]`
    /// - output: `[batch, (height/patch)·(width/patch), dim]`
    pub fn forward(&self, pixels: Tensor<4>) -> Tensor<3> {
        let y = self.projection.forward(pixels); // [b, d, gh, gw]
        let [b, d, gh, gw] = y.dims();
        y.reshape([b, d, gh * gw]).swap_dims(1, 2) // [b, gh·gw, d]
    }
}

/// Cubic-convolution weights for fraction `t` (PyTorch's `get_cubic_upsample_coefficients`, A = −0.75).
fn cubic_weights(t: f64) -> [f64; 4] {
    const A: f64 = -0.75;
    let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

/// One axis of a separable bicubic resampling: for each output index, four (input index, weight)
/// pairs. `scale` is input/output in PyTorch's source-index formula
/// `src = scale·(dst + 0.5) − 0.5`; borders are clamped.
fn cubic_taps(n_in: usize, n_out: usize, scale: f64) -> Vec<[(usize, f64); 4]> {
    (0..n_out)
        .map(|o| {
            let src = scale * (o as f64 + 0.5) - 0.5;
            let base = src.floor();
            let w = cubic_weights(src - base);
            let mut taps = [(0usize, 0.0f64); 4];
            for (k, tap) in taps.iter_mut().enumerate() {
                let idx = (base as i64 - 1 + k as i64).clamp(0, n_in as i64 - 1) as usize;
                *tap = (idx, w[k]);
            }
            taps
        })
        .collect()
}

/// Bicubic resampling of a `[h_in, w_in, dim]` grid (channel-last, row-major) to
/// `[h_out, w_out, dim]`, as PyTorch `F.interpolate(mode="bicubic", align_corners=False)`.
/// `offset` is 0 for the size-based call (Hugging Face DINOv2) and 0.1 for torch-hub DINOv2's
/// `scale_factor = (n + 0.1) / N` call (source coordinates use the ratio N/(n + 0.1)).
/// Computed in f64.
pub fn bicubic_resize_grid(
    grid: &[f32],
    h_in: usize,
    w_in: usize,
    dim: usize,
    h_out: usize,
    w_out: usize,
    offset: f64,
) -> Vec<f32> {
    let ty = cubic_taps(h_in, h_out, h_in as f64 / (h_out as f64 + offset));
    let tx = cubic_taps(w_in, w_out, w_in as f64 / (w_out as f64 + offset));
    let mut out = vec![0.0f32; h_out * w_out * dim];
    let mut acc = vec![0.0f64; dim];
    for (oy, ytaps) in ty.iter().enumerate() {
        for (ox, xtaps) in tx.iter().enumerate() {
            acc.iter_mut().for_each(|a| *a = 0.0);
            for &(iy, wy) in ytaps {
                for &(ix, wx) in xtaps {
                    let w = wy * wx;
                    let src = &grid[(iy * w_in + ix) * dim..(iy * w_in + ix + 1) * dim];
                    for (a, s) in acc.iter_mut().zip(src) {
                        *a += w * f64::from(*s);
                    }
                }
            }
            let dst = &mut out[(oy * w_out + ox) * dim..(oy * w_out + ox + 1) * dim];
            for (d, a) in dst.iter_mut().zip(&acc) {
                *d = *a as f32;
            }
        }
    }
    out
}

/// Exact (erf) GELU, as `hidden_act: "gelu"` in the MAE and DINOv2 configs.
pub(crate) fn gelu(x: Tensor<3>) -> Tensor<3> {
    kernels::gelu(x)
}

/// Panics unless `pixels` is `[batch, 3, size, size]`, the input an encoder was built for (the
/// extractor resizes every frame first, so another size is a broken internal invariant).
pub(crate) fn check_square_input(encoder: &str, pixels: &Tensor<4>, size: usize) {
    let [_, _, h, w] = pixels.dims();
    assert!(h == size && w == size, "{encoder} built for {size}×{size} input, got {h}×{w}");
}

//! Dual-level Exocentric Reconstruction Module (§3.3, eqs. 9–15).
//!
//! - VER: `q''_v = Linear(C → C_v)(q'_v)` (eq. 12 "MLP"; docs/design.md §4 pins it to one Linear,
//!   295,680 parameters = Table 4), loss L_V (eq. 13, [`crate::losses::video_loss`]);
//! - CFER: `q''_f = Linear(C → C_v)(q'_f)`, loss L_F (eq. 14, [`crate::losses::frame_loss`]);
//!   both projections and the GLMM guidance they make are [`Exo2EgoPose::guidance`] below (the
//!   projection layers are the model's fields `ver_proj` and `cfer_proj`);
//! - Ego frame reconstruction: GR-1's MAE-style decoder (docs/design.md §4 DERM) on the
//!   decoded ego queries q'_e, predicting the frame 3 steps ahead (loss L_E in [`crate::losses`]).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{Initializer, Linear};
use burn::tensor::{Device, Tensor, TensorData};
use kernels::gelu;

use crate::exo2egopose::Exo2EgoPose;
use crate::glmm::Guidance;
use crate::layers::{LayerNorm, linear_default, sdpa};
use nn::{merge_heads, sincos_2d, split_heads};

/// Config of [`EgoDecoder`] (GR-1 forward-prediction head).
#[derive(Config, Debug)]
pub struct EgoDecoderConfig {
    /// Width of the decoded queries (C = 384).
    #[config(default = 384)]
    pub d_input: usize,
    /// Decoder width (GR-1: 384).
    #[config(default = 384)]
    pub dim: usize,
    /// ViT blocks (GR-1 `decoder_depth = 2`).
    #[config(default = 2)]
    pub depth: usize,
    /// Heads (GR-1: 16).
    #[config(default = 16)]
    pub heads: usize,
    /// MLP ratio (GR-1: 4).
    #[config(default = 4)]
    pub mlp_ratio: usize,
    /// Patches per image side (224 / 16 = 14).
    #[config(default = 14)]
    pub grid: usize,
    /// Pixel patch size (16).
    #[config(default = 16)]
    pub patch_size: usize,
    /// Image channels (3).
    #[config(default = 3)]
    pub channels: usize,
    /// LayerNorm epsilon (1e-5).
    #[config(default = 1e-5)]
    pub layer_norm_eps: f64,
}

/// Bidirectional pre-LN ViT block (MAE `Block`, qkv bias, exact GELU).
#[derive(Module, Debug)]
pub struct VitBlock {
    /// LN before attention.
    pub norm1: LayerNorm,
    /// `dim → 3·dim`.
    pub qkv: Linear,
    /// `dim → dim`.
    pub proj: Linear,
    /// LN before the MLP.
    pub norm2: LayerNorm,
    /// `dim → ratio·dim`.
    pub fc1: Linear,
    /// `ratio·dim → dim`.
    pub fc2: Linear,
    /// Heads.
    pub heads: usize,
}

impl VitBlock {
    /// # Shapes
    /// - x: `[n, s, dim]` → `[n, s, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let qkv = self.qkv.forward(self.norm1.forward(x.clone()));
        let mut p = qkv.chunk(3, 2).into_iter();
        let (q, k, v) = match (p.next(), p.next(), p.next()) {
            (Some(q), Some(k), Some(v)) => (q, k, v),
            _ => unreachable!("chunk(3) yields three parts"),
        };
        let h = self.heads;
        let ctx = sdpa(split_heads(q, h), split_heads(k, h), split_heads(v, h), None);
        let x = x + self.proj.forward(merge_heads(ctx));
        let m = self.fc2.forward(gelu(self.fc1.forward(self.norm2.forward(x.clone()))));
        x + m
    }
}

/// The MAE-style ego frame decoder.
#[derive(Module, Debug)]
pub struct EgoDecoder {
    /// `C → dim` (GR-1 `decoder_embed`).
    pub decoder_embed: Linear,
    /// Shared mask token `[dim]` (zero init).
    pub mask_token: Param<Tensor<1>>,
    /// ViT blocks.
    pub decoder_blocks: Vec<VitBlock>,
    /// Final LN.
    pub decoder_norm: LayerNorm,
    /// `dim → patch²·channels`.
    pub decoder_pred: Linear,
    /// Fixed 2-D sin-cos positions of the mask tokens (not trained, not saved).
    #[module(skip)]
    pub pos: Vec<f32>,
    /// Number of patches (grid²).
    pub num_patches: usize,
}

impl EgoDecoderConfig {
    /// Builds the decoder.
    pub fn init(&self, device: &Device) -> EgoDecoder {
        let d = self.dim;
        let ln = || LayerNorm::new(d, self.layer_norm_eps, device);
        let blocks = (0..self.depth)
            .map(|_| VitBlock {
                norm1: ln(),
                qkv: linear_default(d, 3 * d, true, device),
                proj: linear_default(d, d, true, device),
                norm2: ln(),
                fc1: linear_default(d, self.mlp_ratio * d, true, device),
                fc2: linear_default(self.mlp_ratio * d, d, true, device),
                heads: self.heads,
            })
            .collect();
        EgoDecoder {
            decoder_embed: linear_default(self.d_input, d, true, device),
            mask_token: Initializer::Zeros.init([d], device),
            decoder_blocks: blocks,
            decoder_norm: ln(),
            decoder_pred: linear_default(d, self.patch_size * self.patch_size * self.channels, true, device),
            pos: sincos_2d(d, self.grid, false),
            num_patches: self.grid * self.grid,
        }
    }
}

impl EgoDecoder {
    /// Predicts the patches of a frame from decoded ego queries.
    ///
    /// # Shapes
    /// - queries: `[n, ego_queries, C]`
    /// - output: `[n, patches, patch·patch·channels]` (pixel order row, col, channel; MAE)
    pub fn forward(&self, queries: Tensor<3>) -> Tensor<3> {
        let [n, ne, _] = queries.dims();
        let p = self.num_patches;
        let device = queries.device();
        let x = self.decoder_embed.forward(queries); // [n, ne, d]
        let d = x.dims()[2];
        let pos = Tensor::<2>::from_data(TensorData::new(self.pos.clone(), [p, d]), &device);
        let masks = (pos + self.mask_token.val().reshape([1, d])).reshape([1, p, d]).expand([n, p, d]);
        let mut x = Tensor::cat(vec![x, masks], 1); // [n, ne + p, d]
        for block in &self.decoder_blocks {
            x = block.forward(x);
        }
        let x = self.decoder_norm.forward(x).narrow(1, ne, p);
        self.decoder_pred.forward(x)
    }
}

impl Exo2EgoPose {
    /// DERM projections (eq. 12) of the decoded Exo queries and the GLMM guidance made of them
    /// (`n` = batch·time query groups).
    ///
    /// # Shapes
    /// - output: (q''_v `[batch, time, 1, C_v]`, q''_f `[batch, time, T̄, C_v]`, guidance)
    pub fn guidance(
        &self,
        qv: Option<Tensor<4>>,
        qf: Option<Tensor<4>>,
        n: usize,
    ) -> (Option<Tensor<4>>, Option<Tensor<4>>, Guidance) {
        let cfg = self.config();
        let (h, c, cv) = (cfg.horizon, cfg.hidden, cfg.exo_dim());
        let exo_video = match (&self.ver_proj, &qv) {
            (Some(p), Some(v)) => Some(p.forward(v.clone())),
            _ => None,
        };
        let exo_frames = match (&self.cfer_proj, &qf) {
            (Some(p), Some(f)) => Some(p.forward(f.clone())),
            _ => None,
        };
        let guide = Guidance {
            video_query: qv.map(|v| v.reshape([n, 1, c])),
            video: exo_video.clone().map(|v| v.reshape([n, 1, cv])),
            frames: exo_frames.clone().map(|f| f.reshape([n, h, cv])),
        };
        (exo_video, exo_frames, guide)
    }
}

//! DINOv2 ViT-B/14 (Oquab et al. 2024), the second frozen frame encoder of the paper (§3.2,
//! §4.1.3). Hugging Face `Dinov2Model` layout: patch 14, learned position embedding for a
//! 37×37 grid resampled to the input grid, pre-LN blocks with LayerScale after attention and
//! after the MLP, final LayerNorm. No register tokens (facebook/dinov2-base has none).
//!
//! Position interpolation convention (`docs/encoders.md`): Hugging Face's
//! size-based bicubic (`F.interpolate(size=(h/14, w/14), mode="bicubic", align_corners=False)`),
//! computed once when the model is built, because the input size is a config value. torch-hub's
//! `+0.1` offset is available as [`PosInterpolation::TorchHub`].

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::EncoderError;
use crate::frozen::{FrozenEncoder, inherent_frozen_encoder_api};
use crate::loader::{Init, ModelKind, Specs, TensorSpec, Weights};
use crate::vit::{PatchEmbeddings, ViTAttention, bicubic_resize_grid, check_square_input, gelu};

/// How the stored position grid is resampled to the input grid.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum PosInterpolation {
    /// Hugging Face `Dinov2Embeddings.interpolate_pos_encoding` (size-based bicubic). Default.
    HuggingFace,
    /// torch-hub `DinoVisionTransformer.interpolate_pos_encoding` (`scale_factor = (n+0.1)/N`).
    TorchHub,
}

/// DINOv2 hyper-parameters (Hugging Face `Dinov2Config` names, plus the input size).
#[derive(Config, Debug, PartialEq)]
pub struct Dinov2Config {
    /// Side of the checkpoint's position grid in pixels (518 → 37×37 for the released models).
    #[config(default = 518)]
    pub image_size: usize,
    /// Side of the input images (224 → 256 patches; 196 → 196 patches). A multiple of the patch.
    #[config(default = 224)]
    pub input_size: usize,
    /// Patch side (14).
    #[config(default = 14)]
    pub patch_size: usize,
    /// Input channels (RGB).
    #[config(default = 3)]
    pub num_channels: usize,
    /// Width (768).
    #[config(default = 768)]
    pub hidden_size: usize,
    /// Blocks (12).
    #[config(default = 12)]
    pub num_hidden_layers: usize,
    /// Heads (12).
    #[config(default = 12)]
    pub num_attention_heads: usize,
    /// MLP width = `mlp_ratio` · width (3072).
    #[config(default = 3072)]
    pub intermediate_size: usize,
    /// LayerNorm epsilon (1e-6, both namings).
    #[config(default = 1e-6)]
    pub layer_norm_eps: f64,
    /// LayerScale initial value for random stand-ins (`layerscale_value`, 1.0).
    #[config(default = 1.0)]
    pub layerscale_value: f64,
    /// Position-grid resampling convention.
    #[config(default = "PosInterpolation::HuggingFace")]
    pub interpolation: PosInterpolation,
}

impl Dinov2Config {
    /// facebook/dinov2-base at 224×224 input (86.6 M parameters).
    pub fn paper() -> Self {
        Dinov2Config::new()
    }

    /// Same architecture, small: 56 px input and grid (4×4 = 16 patches), width 64, 2 blocks,
    /// 4 heads. Random weights only: an untrained stand-in.
    pub fn tiny() -> Self {
        Dinov2Config::new()
            .with_image_size(56)
            .with_input_size(56)
            .with_hidden_size(64)
            .with_num_hidden_layers(2)
            .with_num_attention_heads(4)
            .with_intermediate_size(256)
    }

    /// Side of the stored position grid.
    pub fn stored_grid(&self) -> usize {
        self.image_size / self.patch_size
    }

    /// Side of the input patch grid.
    pub fn input_grid(&self) -> usize {
        self.input_size / self.patch_size
    }

    /// Output tokens: CLS + input_grid².
    pub fn num_tokens(&self) -> usize {
        1 + self.input_grid() * self.input_grid()
    }

    /// The stored position table `[1, 1 + N², d]` resampled to the input grid `[1, 1 + n², d]`
    /// (identity when the grids are equal, as in Hugging Face).
    pub fn resample_positions(&self, stored: &[f32]) -> Vec<f32> {
        let (d, g_in, g_out) = (self.hidden_size, self.stored_grid(), self.input_grid());
        if g_in == g_out {
            return stored.to_vec();
        }
        let offset = match self.interpolation {
            PosInterpolation::HuggingFace => 0.0,
            PosInterpolation::TorchHub => 0.1,
        };
        let mut out = stored[..d].to_vec();
        out.extend(bicubic_resize_grid(&stored[d..], g_in, g_in, d, g_out, g_out, offset));
        out
    }
}

impl FrozenEncoder for Dinov2Config {
    type Model = Dinov2Model;
    const KIND: ModelKind = ModelKind::Dinov2;

    fn validate(&self) -> crate::error::Result<()> {
        if self.patch_size == 0
            || !self.input_size.is_multiple_of(self.patch_size)
            || self.input_size == 0
            || !self.image_size.is_multiple_of(self.patch_size)
        {
            return Err(EncoderError::Config(format!(
                "DINOv2 input_size {} and image_size {} must be multiples of patch_size {}",
                self.input_size, self.image_size, self.patch_size
            )));
        }
        if self.num_attention_heads == 0 || !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err(EncoderError::Config(format!(
                "DINOv2 hidden_size {} is not divisible by num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            )));
        }
        Ok(())
    }

    /// The tensors of a checkpoint (Hugging Face names, PyTorch shapes; `mask_token`, unused for
    /// inference, is tolerated but not listed).
    fn tensor_specs(&self) -> Vec<TensorSpec> {
        let (d, f) = (self.hidden_size, self.intermediate_size);
        let g = self.stored_grid();
        let mut s = Specs(Vec::new());
        s.push("embeddings.cls_token", &[1, 1, d], Init::Normal(0.02));
        s.push("embeddings.position_embeddings", &[1, 1 + g * g, d], Init::Normal(0.02));
        PatchEmbeddings::specs(&mut s, self.num_channels, d, self.patch_size);
        for i in 0..self.num_hidden_layers {
            let p = format!("encoder.layer.{i}");
            s.layer_norm(&format!("{p}.norm1"), d);
            ViTAttention::specs(&mut s, &p, d);
            s.push(format!("{p}.layer_scale1.lambda1"), &[d], Init::Constant(self.layerscale_value as f32));
            s.layer_norm(&format!("{p}.norm2"), d);
            s.linear(&format!("{p}.mlp.fc1"), d, f, true);
            s.linear(&format!("{p}.mlp.fc2"), f, d, true);
            s.push(format!("{p}.layer_scale2.lambda1"), &[d], Init::Constant(self.layerscale_value as f32));
        }
        s.layer_norm("layernorm", d);
        s.0
    }

    fn assemble(&self, mut w: Weights, device: &Device) -> crate::error::Result<Dinov2Model> {
        let (d, f, eps) = (self.hidden_size, self.intermediate_size, self.layer_norm_eps);
        let g = self.stored_grid();
        let stored = w.take("embeddings.position_embeddings", &[1, 1 + g * g, d])?;
        let pos = self.resample_positions(&stored.data);
        let embeddings = Dinov2Embeddings {
            cls_token: Param::from_tensor(w.tensor("embeddings.cls_token", [1, 1, d], device)?),
            position_embeddings: Param::from_tensor(Tensor::from_data(
                TensorData::new(pos, [1, self.num_tokens(), d]),
                device,
            )),
            patch_embeddings: PatchEmbeddings::from_weights(
                &mut w,
                self.num_channels,
                d,
                self.patch_size,
                device,
            )?,
        };
        let mut layer = Vec::with_capacity(self.num_hidden_layers);
        for i in 0..self.num_hidden_layers {
            let p = format!("encoder.layer.{i}");
            layer.push(Dinov2Layer {
                norm1: w.layer_norm(&format!("{p}.norm1"), d, eps, device)?,
                attention: ViTAttention::from_weights(&mut w, &p, d, self.num_attention_heads, device)?,
                layer_scale1: LayerScale {
                    lambda1: Param::from_tensor(w.tensor(
                        &format!("{p}.layer_scale1.lambda1"),
                        [d],
                        device,
                    )?),
                },
                norm2: w.layer_norm(&format!("{p}.norm2"), d, eps, device)?,
                mlp: Dinov2Mlp {
                    fc1: w.linear(&format!("{p}.mlp.fc1"), d, f, true, device)?,
                    fc2: w.linear(&format!("{p}.mlp.fc2"), f, d, true, device)?,
                },
                layer_scale2: LayerScale {
                    lambda1: Param::from_tensor(w.tensor(
                        &format!("{p}.layer_scale2.lambda1"),
                        [d],
                        device,
                    )?),
                },
            });
        }
        let layernorm = w.layer_norm("layernorm", d, eps, device)?;
        w.finish()?;
        Ok(Dinov2Model { embeddings, encoder: Dinov2Stack { layer }, layernorm, input_size: self.input_size })
    }
}

inherent_frozen_encoder_api!(
    Dinov2Config,
    num_params: "Parameters of the model as stored (the 37×37 position grid, without the unused \
                 `mask_token`, which adds `hidden_size` more to the checkpoint).",
    init: "Random stand-in weights from `seed`.",
    load: "Loads a Hugging Face safetensors file or a torch-hub `dinov2_vitb14_pretrain.pth` \
           (fused qkv split, `ls*.gamma` → `layer_scale*.lambda1`); `naming` detected when `None`.",
);

/// `embeddings`: CLS, position table (already resampled to the input grid), patch projection.
#[derive(Module, Debug)]
pub struct Dinov2Embeddings {
    /// `[1, 1, dim]`.
    pub cls_token: Param<Tensor<3>>,
    /// `[1, 1 + input_grid², dim]`.
    pub position_embeddings: Param<Tensor<3>>,
    /// Patch projection (14×14).
    pub patch_embeddings: PatchEmbeddings,
}

/// LayerScale: a per-channel scale.
#[derive(Module, Debug)]
pub struct LayerScale {
    /// `[dim]`.
    pub lambda1: Param<Tensor<1>>,
}

impl LayerScale {
    /// # Shapes
    /// - x: `[batch, tokens, dim]` → `[batch, tokens, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [d] = self.lambda1.dims();
        x * self.lambda1.val().reshape([1, 1, d])
    }
}

/// `mlp`: fc1 → GELU → fc2.
#[derive(Module, Debug)]
pub struct Dinov2Mlp {
    /// Up.
    pub fc1: Linear,
    /// Down.
    pub fc2: Linear,
}

/// One block (`encoder.layer.{i}`).
#[derive(Module, Debug)]
pub struct Dinov2Layer {
    /// LN before attention.
    pub norm1: LayerNorm,
    /// Self-attention.
    pub attention: ViTAttention,
    /// Scale after attention.
    pub layer_scale1: LayerScale,
    /// LN before the MLP.
    pub norm2: LayerNorm,
    /// MLP.
    pub mlp: Dinov2Mlp,
    /// Scale after the MLP.
    pub layer_scale2: LayerScale,
}

impl Dinov2Layer {
    /// `x + λ1 ⊙ attn(norm1(x))`, then `x + λ2 ⊙ mlp(norm2(x))`.
    ///
    /// # Shapes
    /// - x: `[batch, tokens, dim]` → `[batch, tokens, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.layer_scale1.forward(self.attention.forward(self.norm1.forward(x)));
        let h = self.mlp.fc2.forward(gelu(self.mlp.fc1.forward(self.norm2.forward(x.clone()))));
        x + self.layer_scale2.forward(h)
    }
}

/// `encoder`: the blocks.
#[derive(Module, Debug)]
pub struct Dinov2Stack {
    /// `encoder.layer.{i}`.
    pub layer: Vec<Dinov2Layer>,
}

/// DINOv2 ViT backbone.
#[derive(Module, Debug)]
pub struct Dinov2Model {
    /// Patch + position embedding.
    pub embeddings: Dinov2Embeddings,
    /// Blocks.
    pub encoder: Dinov2Stack,
    /// Final LN.
    pub layernorm: LayerNorm,
    /// Input side in pixels.
    pub input_size: usize,
}

impl Dinov2Model {
    /// Normalised pixels to CLS + patch tokens (`last_hidden_state`).
    ///
    /// # Shapes
    /// - pixels: `[batch, 3, input_size, input_size]` (ImageNet-normalised)
    /// - output: `[batch, 1 + (input_size/14)², dim]`, row 0 = CLS (`pooler_output`)
    pub fn forward(&self, pixels: Tensor<4>) -> Tensor<3> {
        let [b, _, _, _] = pixels.dims();
        check_square_input("DINOv2", &pixels, self.input_size);
        let patches = self.embeddings.patch_embeddings.forward(pixels); // [b, n, d]
        let [_, _, d] = patches.dims();
        let cls = self.embeddings.cls_token.val().expand([b, 1, d]); // [b, 1, d]
        let mut x = Tensor::cat(vec![cls, patches], 1) + self.embeddings.position_embeddings.val(); // [b, 1+n, d]
        for layer in &self.encoder.layer {
            x = layer.forward(x);
        }
        self.layernorm.forward(x)
    }
}

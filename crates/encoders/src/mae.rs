//! MAE ViT-B/16 encoder (He et al. 2022), the frozen ego/exo frame encoder of the paper (§3.2,
//! §4.1.3: CLS + 196 patch tokens of 768 at 224×224). Hugging Face `ViTMAEModel` layout:
//! patch embedding, the stored fixed sin-cos position table, pre-LN blocks with exact GELU, final
//! LayerNorm. **No random masking**: every patch, in order (HF shuffles tokens even at
//! `mask_ratio = 0`; see `docs/encoders.md`).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Tensor};

use crate::error::EncoderError;
use crate::frozen::{FrozenEncoder, inherent_frozen_encoder_api};
use crate::loader::{Init, ModelKind, Naming, Specs, TensorSpec, Weights};
use crate::vit::{PatchEmbeddings, ViTAttention, check_square_input, gelu};

/// MAE encoder hyper-parameters (Hugging Face `ViTMAEConfig` names).
#[derive(Config, Debug, PartialEq)]
pub struct MaeConfig {
    /// Input side in pixels (224 for ViT-B/16).
    #[config(default = 224)]
    pub image_size: usize,
    /// Patch side (16).
    #[config(default = 16)]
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
    /// MLP width (3072).
    #[config(default = 3072)]
    pub intermediate_size: usize,
    /// LayerNorm epsilon: 1e-12 in the Hugging Face config, 1e-6 in the original MAE code.
    /// [`MaeConfig::for_naming`] picks the one that goes with the checkpoint.
    #[config(default = 1e-12)]
    pub layer_norm_eps: f64,
}

impl MaeConfig {
    /// facebook/vit-mae-base (85.8 M encoder parameters).
    pub fn paper() -> Self {
        MaeConfig::new()
    }

    /// Same architecture, small: 64 px, patch 16 (16 patches), width 64, 2 blocks, 4 heads.
    /// Random weights only: an untrained stand-in for fast CPU runs.
    pub fn tiny() -> Self {
        MaeConfig::new()
            .with_image_size(64)
            .with_hidden_size(64)
            .with_num_hidden_layers(2)
            .with_num_attention_heads(4)
            .with_intermediate_size(256)
    }

    /// The epsilon of the checkpoint family: the original MAE code uses 1e-6, Hugging Face 1e-12.
    pub fn for_naming(self, naming: Naming) -> Self {
        match naming {
            Naming::Original => self.with_layer_norm_eps(1e-6),
            Naming::HuggingFace => self.with_layer_norm_eps(1e-12),
        }
    }

    /// Patches per side.
    pub fn grid(&self) -> usize {
        self.image_size / self.patch_size
    }

    /// Output tokens: CLS + grid².
    pub fn num_tokens(&self) -> usize {
        1 + self.grid() * self.grid()
    }
}

impl FrozenEncoder for MaeConfig {
    type Model = MaeEncoder;
    const KIND: ModelKind = ModelKind::Mae;

    fn validate(&self) -> crate::error::Result<()> {
        if !self.image_size.is_multiple_of(self.patch_size) || self.image_size == 0 {
            return Err(EncoderError::Config(format!(
                "MAE image_size {} is not a multiple of patch_size {}",
                self.image_size, self.patch_size
            )));
        }
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
            || !self.hidden_size.is_multiple_of(4)
        {
            return Err(EncoderError::Config(format!(
                "MAE hidden_size {} must be divisible by num_attention_heads {} and by 4",
                self.hidden_size, self.num_attention_heads
            )));
        }
        Ok(())
    }

    /// The tensors of a checkpoint (Hugging Face names without `vit.`, PyTorch shapes).
    fn tensor_specs(&self) -> Vec<TensorSpec> {
        let (d, f) = (self.hidden_size, self.intermediate_size);
        let mut s = Specs(Vec::new());
        s.push("embeddings.cls_token", &[1, 1, d], Init::Normal(0.02));
        s.push(
            "embeddings.position_embeddings",
            &[1, self.num_tokens(), d],
            Init::SinCos2d { grid: self.grid() },
        );
        PatchEmbeddings::specs(&mut s, self.num_channels, d, self.patch_size);
        for i in 0..self.num_hidden_layers {
            let p = format!("encoder.layer.{i}");
            ViTAttention::specs(&mut s, &p, d);
            s.linear(&format!("{p}.intermediate.dense"), d, f, true);
            s.linear(&format!("{p}.output.dense"), f, d, true);
            s.layer_norm(&format!("{p}.layernorm_before"), d);
            s.layer_norm(&format!("{p}.layernorm_after"), d);
        }
        s.layer_norm("layernorm", d);
        s.0
    }

    fn assemble(&self, mut w: Weights, device: &Device) -> crate::error::Result<MaeEncoder> {
        let (d, f, eps) = (self.hidden_size, self.intermediate_size, self.layer_norm_eps);
        let embeddings = MaeEmbeddings {
            cls_token: Param::from_tensor(w.tensor("embeddings.cls_token", [1, 1, d], device)?),
            position_embeddings: Param::from_tensor(w.tensor(
                "embeddings.position_embeddings",
                [1, self.num_tokens(), d],
                device,
            )?),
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
            layer.push(MaeLayer {
                attention: ViTAttention::from_weights(&mut w, &p, d, self.num_attention_heads, device)?,
                intermediate: MaeIntermediate {
                    dense: w.linear(&format!("{p}.intermediate.dense"), d, f, true, device)?,
                },
                output: MaeOutput { dense: w.linear(&format!("{p}.output.dense"), f, d, true, device)? },
                layernorm_before: w.layer_norm(&format!("{p}.layernorm_before"), d, eps, device)?,
                layernorm_after: w.layer_norm(&format!("{p}.layernorm_after"), d, eps, device)?,
            });
        }
        let layernorm = w.layer_norm("layernorm", d, eps, device)?;
        w.finish()?;
        Ok(MaeEncoder { embeddings, encoder: MaeStack { layer }, layernorm, image_size: self.image_size })
    }
}

inherent_frozen_encoder_api!(
    MaeConfig,
    num_params: "Parameters of the encoder (checkpoint tensors, position table included).",
    init: "Random stand-in weights from `seed` (sin-cos position table as in MAE).",
    load: "Loads a checkpoint: Hugging Face safetensors (`vit.` prefix optional, decoder ignored) or \
           the original `mae_pretrain_vit_base.pth` (`{\"model\": timm state dict}`, fused qkv split). \
           `naming` is detected from the keys when `None`. The epsilon stays as configured.",
);

/// `embeddings`: CLS token, stored position table, patch projection.
#[derive(Module, Debug)]
pub struct MaeEmbeddings {
    /// `[1, 1, dim]`.
    pub cls_token: Param<Tensor<3>>,
    /// `[1, 1 + grid², dim]`, row 0 for CLS.
    pub position_embeddings: Param<Tensor<3>>,
    /// Patch projection.
    pub patch_embeddings: PatchEmbeddings,
}

/// `intermediate` (MLP up-projection).
#[derive(Module, Debug)]
pub struct MaeIntermediate {
    /// `intermediate.dense`.
    pub dense: Linear,
}

/// `output` (MLP down-projection).
#[derive(Module, Debug)]
pub struct MaeOutput {
    /// `output.dense`.
    pub dense: Linear,
}

/// One pre-LN block (`encoder.layer.{i}`).
#[derive(Module, Debug)]
pub struct MaeLayer {
    /// Self-attention.
    pub attention: ViTAttention,
    /// MLP up.
    pub intermediate: MaeIntermediate,
    /// MLP down.
    pub output: MaeOutput,
    /// LN before attention.
    pub layernorm_before: LayerNorm,
    /// LN before the MLP.
    pub layernorm_after: LayerNorm,
}

impl MaeLayer {
    /// `x + attn(LN(x))`, then `x + down(gelu(up(LN(x))))`.
    ///
    /// # Shapes
    /// - x: `[batch, tokens, dim]` → `[batch, tokens, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.attention.forward(self.layernorm_before.forward(x));
        let h = gelu(self.intermediate.dense.forward(self.layernorm_after.forward(x.clone())));
        x + self.output.dense.forward(h)
    }
}

/// `encoder`: the blocks.
#[derive(Module, Debug)]
pub struct MaeStack {
    /// `encoder.layer.{i}`.
    pub layer: Vec<MaeLayer>,
}

/// The MAE ViT encoder without masking.
#[derive(Module, Debug)]
pub struct MaeEncoder {
    /// Patch + position embedding.
    pub embeddings: MaeEmbeddings,
    /// Blocks.
    pub encoder: MaeStack,
    /// Final LN (`vit.layernorm`).
    pub layernorm: LayerNorm,
    /// Input side in pixels.
    pub image_size: usize,
}

impl MaeEncoder {
    /// Normalised pixels to CLS + patch tokens (`last_hidden_state` with identity token order).
    ///
    /// # Shapes
    /// - pixels: `[batch, 3, image_size, image_size]` (ImageNet-normalised)
    /// - output: `[batch, 1 + grid², dim]`, row 0 = CLS
    pub fn forward(&self, pixels: Tensor<4>) -> Tensor<3> {
        let [b, _, _, _] = pixels.dims();
        check_square_input("MAE", &pixels, self.image_size);
        let pos = self.embeddings.position_embeddings.val(); // [1, 1+n, d]
        let [_, n1, d] = pos.dims();
        let patches =
            self.embeddings.patch_embeddings.forward(pixels) + pos.clone().slice([0..1, 1..n1, 0..d]); // [b, n, d]
        let cls = (self.embeddings.cls_token.val() + pos.slice([0..1, 0..1, 0..d])).expand([b, 1, d]); // [b, 1, d]
        let mut x = Tensor::cat(vec![cls, patches], 1); // [b, 1+n, d]
        for layer in &self.encoder.layer {
            x = layer.forward(x);
        }
        self.layernorm.forward(x)
    }
}

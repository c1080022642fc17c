//! CLIP ViT-B/32 text tower (Radford et al. 2021), the frozen language encoder of the paper
//! (§3.2, §4.1.3: a 512-d instruction embedding). Hugging Face `CLIPTextModelWithProjection`
//! layout: token + learned position embedding, pre-LN causal blocks with QuickGELU, final LN,
//! the row of the end-of-text token (the largest id, `argmax`), text projection without bias.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Embedding, LayerNorm, Linear};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Int, Tensor, TensorData};
use nn::{merge_heads, sdpa, split_heads};

use crate::error::EncoderError;
use crate::frozen::{FrozenEncoder, inherent_frozen_encoder_api};
use crate::loader::{Init, ModelKind, Specs, TensorSpec, Weights};

/// CLIP text hyper-parameters (Hugging Face `CLIPTextConfig` names).
#[derive(Config, Debug, PartialEq)]
pub struct ClipTextConfig {
    /// Vocabulary (49408: 256 bytes, 256 `</w>` bytes, 48894 merges, SOT, EOT).
    #[config(default = 49408)]
    pub vocab_size: usize,
    /// Width (512).
    #[config(default = 512)]
    pub hidden_size: usize,
    /// MLP width (2048).
    #[config(default = 2048)]
    pub intermediate_size: usize,
    /// Blocks (12).
    #[config(default = 12)]
    pub num_hidden_layers: usize,
    /// Heads (8).
    #[config(default = 8)]
    pub num_attention_heads: usize,
    /// Context length (77).
    #[config(default = 77)]
    pub max_position_embeddings: usize,
    /// Output of the text projection (512).
    #[config(default = 512)]
    pub projection_dim: usize,
    /// LayerNorm epsilon (1e-5).
    #[config(default = 1e-5)]
    pub layer_norm_eps: f64,
}

impl ClipTextConfig {
    /// openai/clip-vit-base-patch32, text tower (63.4 M parameters).
    pub fn paper() -> Self {
        ClipTextConfig::new()
    }

    /// Same architecture and tokenizer (full vocabulary, context 77), small: width 64, 2 blocks,
    /// 4 heads, projection 64. Pretrained weights: `pretrain::pretrain_clip_text`
    /// (`crates/encoders/weights/clip_text_tiny.safetensors`); `init` gives a random stand-in.
    pub fn tiny() -> Self {
        ClipTextConfig::new()
            .with_hidden_size(64)
            .with_intermediate_size(256)
            .with_num_hidden_layers(2)
            .with_num_attention_heads(4)
            .with_projection_dim(64)
    }
}

impl FrozenEncoder for ClipTextConfig {
    type Model = ClipTextModel;
    const KIND: ModelKind = ModelKind::ClipText;

    fn validate(&self) -> crate::error::Result<()> {
        if self.num_attention_heads == 0 || !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err(EncoderError::Config(format!(
                "CLIP hidden_size {} is not divisible by num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            )));
        }
        Ok(())
    }

    /// The tensors of a checkpoint (Hugging Face names, PyTorch shapes).
    fn tensor_specs(&self) -> Vec<TensorSpec> {
        let (d, f) = (self.hidden_size, self.intermediate_size);
        let mut s = Specs(Vec::new());
        s.push("text_model.embeddings.token_embedding.weight", &[self.vocab_size, d], Init::Normal(0.02));
        s.push(
            "text_model.embeddings.position_embedding.weight",
            &[self.max_position_embeddings, d],
            Init::Normal(0.01),
        );
        for i in 0..self.num_hidden_layers {
            let p = format!("text_model.encoder.layers.{i}");
            for n in ["q_proj", "k_proj", "v_proj", "out_proj"] {
                s.linear(&format!("{p}.self_attn.{n}"), d, d, true);
            }
            s.layer_norm(&format!("{p}.layer_norm1"), d);
            s.linear(&format!("{p}.mlp.fc1"), d, f, true);
            s.linear(&format!("{p}.mlp.fc2"), f, d, true);
            s.layer_norm(&format!("{p}.layer_norm2"), d);
        }
        s.layer_norm("text_model.final_layer_norm", d);
        s.linear("text_projection", d, self.projection_dim, false);
        s.0
    }

    fn assemble(&self, mut w: Weights, device: &Device) -> crate::error::Result<ClipTextModel> {
        let (d, f, eps) = (self.hidden_size, self.intermediate_size, self.layer_norm_eps);
        let embeddings = ClipTextEmbeddings {
            token_embedding: w.embedding(
                "text_model.embeddings.token_embedding.weight",
                self.vocab_size,
                d,
                device,
            )?,
            position_embedding: w.embedding(
                "text_model.embeddings.position_embedding.weight",
                self.max_position_embeddings,
                d,
                device,
            )?,
        };
        let mut layers = Vec::with_capacity(self.num_hidden_layers);
        for i in 0..self.num_hidden_layers {
            let p = format!("text_model.encoder.layers.{i}");
            let lin = |w: &mut Weights, n: &str, a: usize, b: usize| {
                w.linear(&format!("{p}.{n}"), a, b, true, device)
            };
            layers.push(ClipEncoderLayer {
                self_attn: ClipAttention {
                    q_proj: lin(&mut w, "self_attn.q_proj", d, d)?,
                    k_proj: lin(&mut w, "self_attn.k_proj", d, d)?,
                    v_proj: lin(&mut w, "self_attn.v_proj", d, d)?,
                    out_proj: lin(&mut w, "self_attn.out_proj", d, d)?,
                    num_heads: self.num_attention_heads,
                },
                layer_norm1: w.layer_norm(&format!("{p}.layer_norm1"), d, eps, device)?,
                mlp: ClipMlp { fc1: lin(&mut w, "mlp.fc1", d, f)?, fc2: lin(&mut w, "mlp.fc2", f, d)? },
                layer_norm2: w.layer_norm(&format!("{p}.layer_norm2"), d, eps, device)?,
            });
        }
        let final_layer_norm = w.layer_norm("text_model.final_layer_norm", d, eps, device)?;
        let text_projection = w.linear("text_projection", d, self.projection_dim, false, device)?;
        w.finish()?;
        Ok(ClipTextModel {
            text_model: ClipTextTransformer { embeddings, encoder: ClipEncoder { layers }, final_layer_norm },
            text_projection,
            vocab_size: self.vocab_size,
            max_position_embeddings: self.max_position_embeddings,
        })
    }
}

inherent_frozen_encoder_api!(
    ClipTextConfig,
    num_params: "Parameters of the text tower with its projection.",
    init: "Random stand-in weights from `seed`.",
    load: "Loads a Hugging Face `CLIPModel` / `CLIPTextModelWithProjection` safetensors file (vision \
           tower, `logit_scale` and `position_ids` ignored) or an OpenAI state dict (`in_proj` \
           split, `text_projection` transposed); `naming` detected when `None`.",
);

/// `text_model.embeddings`.
#[derive(Module, Debug)]
pub struct ClipTextEmbeddings {
    /// `[vocab, dim]`.
    pub token_embedding: Embedding,
    /// `[77, dim]`.
    pub position_embedding: Embedding,
}

/// Causal multi-head self-attention (`self_attn`).
#[derive(Module, Debug)]
pub struct ClipAttention {
    /// Query.
    pub q_proj: Linear,
    /// Key.
    pub k_proj: Linear,
    /// Value.
    pub v_proj: Linear,
    /// Output.
    pub out_proj: Linear,
    /// Heads.
    pub num_heads: usize,
}

impl ClipAttention {
    /// # Shapes
    /// - x: `[batch, tokens, dim]` → `[batch, tokens, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.num_heads;
        let q = split_heads(self.q_proj.forward(x.clone()), h);
        let k = split_heads(self.k_proj.forward(x.clone()), h);
        let v = split_heads(self.v_proj.forward(x), h);
        self.out_proj.forward(merge_heads(sdpa(q, k, v, None, true)))
    }
}

/// `mlp`: fc1 → QuickGELU → fc2.
#[derive(Module, Debug)]
pub struct ClipMlp {
    /// Up.
    pub fc1: Linear,
    /// Down.
    pub fc2: Linear,
}

/// QuickGELU `x · σ(1.702 x)`.
fn quick_gelu(x: Tensor<3>) -> Tensor<3> {
    x.clone() * sigmoid(x.mul_scalar(1.702))
}

/// One block (`text_model.encoder.layers.{i}`).
#[derive(Module, Debug)]
pub struct ClipEncoderLayer {
    /// Attention.
    pub self_attn: ClipAttention,
    /// LN before attention.
    pub layer_norm1: LayerNorm,
    /// MLP.
    pub mlp: ClipMlp,
    /// LN before the MLP.
    pub layer_norm2: LayerNorm,
}

impl ClipEncoderLayer {
    /// # Shapes
    /// - x: `[batch, tokens, dim]` → `[batch, tokens, dim]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.self_attn.forward(self.layer_norm1.forward(x));
        let h = self.mlp.fc2.forward(quick_gelu(self.mlp.fc1.forward(self.layer_norm2.forward(x.clone()))));
        x + h
    }
}

/// `text_model.encoder`.
#[derive(Module, Debug)]
pub struct ClipEncoder {
    /// Blocks.
    pub layers: Vec<ClipEncoderLayer>,
}

/// `text_model`.
#[derive(Module, Debug)]
pub struct ClipTextTransformer {
    /// Embeddings.
    pub embeddings: ClipTextEmbeddings,
    /// Blocks.
    pub encoder: ClipEncoder,
    /// Final LN.
    pub final_layer_norm: LayerNorm,
}

/// Outputs of [`ClipTextModel::forward`].
#[derive(Debug, Clone)]
pub struct ClipTextOutput {
    /// Final-LN hidden states `[batch, tokens, dim]`.
    pub last_hidden_state: Tensor<3>,
    /// The EOT row `[batch, dim]` (`pooler_output`).
    pub pooled: Tensor<2>,
    /// `pooled · Wᵀ` `[batch, projection_dim]` (`text_embeds`, CLIP's `encode_text`).
    pub text_embeds: Tensor<2>,
}

/// The CLIP text tower with its projection.
#[derive(Module, Debug)]
pub struct ClipTextModel {
    /// Transformer.
    pub text_model: ClipTextTransformer,
    /// `text_projection` (no bias).
    pub text_projection: Linear,
    /// Vocabulary size (ids are checked against it).
    pub vocab_size: usize,
    /// Context length.
    pub max_position_embeddings: usize,
}

impl ClipTextModel {
    /// Runs token ids (each row one sequence, all the same length ≤ 77; SOT … EOT, padded).
    /// The pooled row of each sequence is the position of its largest id (EOT = 49407).
    ///
    /// # Shapes
    /// - ids: `batch` rows of `tokens` ids
    /// - output: see [`ClipTextOutput`]
    pub fn forward(&self, ids: &[Vec<u32>], device: &Device) -> crate::error::Result<ClipTextOutput> {
        let b = ids.len();
        let l = ids.first().map(Vec::len).unwrap_or(0);
        if b == 0 || l == 0 || l > self.max_position_embeddings {
            return Err(EncoderError::Input(format!(
                "CLIP: need 1..={} tokens per row and at least one row",
                self.max_position_embeddings
            )));
        }
        let mut flat = Vec::with_capacity(b * l);
        let mut pooled_rows = Vec::with_capacity(b);
        for (r, row) in ids.iter().enumerate() {
            if row.len() != l {
                return Err(EncoderError::Input(format!(
                    "CLIP: row {r} has {} tokens, row 0 has {l}",
                    row.len()
                )));
            }
            if let Some(bad) = row.iter().find(|&&t| t as usize >= self.vocab_size) {
                return Err(EncoderError::Input(format!(
                    "CLIP: token id {bad} in row {r} is outside the vocabulary ({})",
                    self.vocab_size
                )));
            }
            // argmax, first occurrence (as torch.argmax).
            let pos =
                row.iter().enumerate().fold(0usize, |best, (i, &t)| if t > row[best] { i } else { best });
            pooled_rows.push((r * l + pos) as i64);
            flat.extend(row.iter().map(|&t| t as i64));
        }
        let tok = Tensor::<2, Int>::from_data(TensorData::new(flat, [b, l]), device);
        let pos_ids = Tensor::<1, Int>::arange(0..l as i64, device).reshape([1, l]);
        let e = &self.text_model.embeddings;
        let mut x = e.token_embedding.forward(tok) + e.position_embedding.forward(pos_ids); // [b, l, d]
        for layer in &self.text_model.encoder.layers {
            x = layer.forward(x);
        }
        let last_hidden_state = self.text_model.final_layer_norm.forward(x); // [b, l, d]
        let [_, _, d] = last_hidden_state.dims();
        let rows = Tensor::<1, Int>::from_data(TensorData::new(pooled_rows, [b]), device);
        let pooled = last_hidden_state.clone().reshape([b * l, d]).select(0, rows); // [b, d]
        let text_embeds = self.text_projection.forward(pooled.clone()); // [b, p]
        Ok(ClipTextOutput { last_hidden_state, pooled, text_embeds })
    }
}

/// L2-normalises each row (the form the model consumes, as CLIP's cosine similarity).
///
/// # Shapes
/// - x: `[batch, dim]` → `[batch, dim]`
pub fn l2_normalize(x: Tensor<2>) -> Tensor<2> {
    let norm = x.clone().powi_scalar(2).sum_dim(1).sqrt().clamp_min(1e-12); // [b, 1]
    x / norm
}

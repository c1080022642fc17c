//! The Exo2EgoPose model (§3, Fig. 2): multimodal tokenisation (§3.2), the GR-1 backbone, DERM
//! (§3.3), GLMM (§3.4), pose head and losses (eq. 23); its config with the paper's defaults
//! (§4.1.3, docs/design.md §4), the `tiny` preset and one preset per Table 2 row.
//!
//! Token layout per timestep (docs/design.md §4, GR-1 / AR-VRM order): language (1), pose state (1),
//! MAE resampled patches (N), MAE CLS (1), DINOv2 CLS (1), DINOv2 resampled patches (N) — 2N + 4 =
//! 22 observation tokens — then the queries: pose q_p (T̄; shared base + per-step offset as GR-1
//! chunking), video-level Exo q_v (1, when VER), frame-level Exo q_f (T̄, when CFER), ego frame
//! q_e (N + 1) — 31 queries. The timestep embedding is added to observation tokens only.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Distribution, Tensor};

use crate::anchor::LastValid;
use crate::backbone::{Backbone, BackboneConfig};
use crate::derm::{EgoDecoder, EgoDecoderConfig};
use crate::error::ModelError;
pub use crate::glmm::GlmmKind;
use crate::glmm::{Glmm, GlmmConfig, Guidance};
use crate::layers::{l2_normalise, linear_default};
use crate::losses::{LossReport, LossWeights, bce_with_logits, masked_mean, normalise_patches, smooth_l1};
use crate::perceiver::{Perceiver, PerceiverConfig};
use crate::pose_encoder::{PoseEncoder, PoseEncoderConfig};
use crate::pose_head::{PoseHead, PoseHeadConfig};
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, JOINTS};

/// Every knob of the model. Defaults are the paper's (§4.1.3) and docs/design.md §4.
#[derive(Config, Debug, PartialEq)]
pub struct Exo2EgoPoseConfig {
    /// Window length L = T'_max (§4.1.3: 10).
    #[config(default = 10)]
    pub seq_len: usize,
    /// Forecast horizon T̄ (§4.1.3: 10).
    #[config(default = 10)]
    pub horizon: usize,
    /// Hidden size C (§4.1.3: 384).
    #[config(default = 384)]
    pub hidden: usize,
    /// Backbone layers (§4.1.3: 12).
    #[config(default = 12)]
    pub layers: usize,
    /// Backbone heads (GR-1: 12).
    #[config(default = 12)]
    pub heads: usize,
    /// Backbone MLP width (GR-1: 1536).
    #[config(default = 1536)]
    pub mlp_hidden: usize,
    /// Dropout (§4.1.3: 0.1).
    #[config(default = 0.1)]
    pub dropout: f64,
    /// Text embedding width C_l (§4.1.3: 512, CLIP ViT-B/32).
    #[config(default = 512)]
    pub text_dim: usize,
    /// Visual feature width C_v (§4.1.3: 768, MAE / DINOv2 ViT-B).
    #[config(default = 768)]
    pub vision_dim: usize,
    /// MAE patch tokens per frame N_M (§4.1.3: 196 = 14² at 224 px).
    #[config(default = 196)]
    pub mae_patches: usize,
    /// DINOv2 patch tokens per frame (docs/design.md §4: 256 = 16² at 224 px; the paper says 196).
    #[config(default = 256)]
    pub dino_patches: usize,
    /// Resampled tokens N per encoder (§4.1.3: 9).
    #[config(default = 9)]
    pub num_latents: usize,
    /// Perceiver layers (GR-1: 3).
    #[config(default = 3)]
    pub perceiver_depth: usize,
    /// Perceiver heads (GR-1: 4).
    #[config(default = 4)]
    pub perceiver_heads: usize,
    /// Perceiver width per head (GR-1: 128).
    #[config(default = 128)]
    pub perceiver_dim_head: usize,
    /// Perceiver FeedForward expansion (flamingo: 4).
    #[config(default = 4)]
    pub perceiver_ff_mult: usize,
    /// Pose states per pose-encoder window (docs/design.md §4: 5).
    #[config(default = 5)]
    pub pose_window: usize,
    /// Pose-encoder output C_p (§4.1.3: 384).
    #[config(default = 384)]
    pub pose_dim: usize,
    /// Pose-encoder joint-token width.
    #[config(default = 384)]
    pub pose_joint_dim: usize,
    /// Pose-encoder layers (HandFormer `tf_layers`: 2).
    #[config(default = 2)]
    pub pose_layers: usize,
    /// Pose-encoder heads (HandFormer `tf_heads`: 8).
    #[config(default = 8)]
    pub pose_heads: usize,
    /// Ego frame patches per side (224 / 16 = 14).
    #[config(default = 14)]
    pub ego_grid: usize,
    /// Ego frame patch size in pixels (16).
    #[config(default = 16)]
    pub ego_patch_size: usize,
    /// Ego decoder width (GR-1: 384).
    #[config(default = 384)]
    pub ego_decoder_dim: usize,
    /// Ego decoder ViT blocks (GR-1: 2).
    #[config(default = 2)]
    pub ego_decoder_depth: usize,
    /// Ego decoder heads (GR-1: 16).
    #[config(default = 16)]
    pub ego_decoder_heads: usize,
    /// Ego target offset (GR-1 `fwd_pred_next_n`: 3).
    #[config(default = 3)]
    pub ego_target_shift: usize,
    /// Ego frame reconstruction (q_e, decoder, L_E; GR-1's, on in every Table 2 row).
    #[config(default = true)]
    pub ego_recon: bool,
    /// Video-level Exo reconstruction (Table 2 "VER": q_v, projection, L_V).
    #[config(default = true)]
    pub ver: bool,
    /// Chunked frame-level Exo reconstruction (Table 2 "CFER": q_f, projection, L_F).
    #[config(default = true)]
    pub cfer: bool,
    /// Global Modulation Module (Table 2 "GMM"; needs `ver`).
    #[config(default = true)]
    pub gmm: bool,
    /// Local Modulation Module (Table 2 "LMM"; needs `cfer`).
    #[config(default = true)]
    pub lmm: bool,
    /// GLMM variant (`modulation`, or `transformer` = Table 2 row "T").
    #[config(default = "GlmmKind::Modulation")]
    pub glmm: GlmmKind,
    /// GLMM cross-attention heads (docs/design.md §4: 12).
    #[config(default = 12)]
    pub glmm_heads: usize,
    /// DiT residual around the GMM/LMM MLP sub-blocks (eq. 19/22 omit it; see `glmm.rs`).
    #[config(default = true)]
    pub glmm_mlp_residual: bool,
    /// Pose head hidden width (GR-1: 192).
    #[config(default = 192)]
    pub head_hidden: usize,
    /// What the pose head predicts: `anchored` (default) = displacements Δ̂_k added to each
    /// joint's last valid value s̃_t (`anchor.rs`), with the head's coordinate Linear
    /// zero-initialised so training starts at the last-valid baseline; `absolute` = camera-frame
    /// coordinates (the paper's head taken literally). docs/model.md.
    #[config(default = "PoseOutput::Anchored")]
    pub pose_output: PoseOutput,
    /// Loss weights (§4.1.3).
    #[config(default = "LossWeights::new()")]
    pub loss: LossWeights,
}

impl PartialEq for LossWeights {
    fn eq(&self, o: &Self) -> bool {
        (self.pose, self.validity, self.video, self.frame, self.ego, self.smooth_l1_beta)
            == (o.pose, o.validity, o.video, o.frame, o.ego, o.smooth_l1_beta)
    }
}

/// What the pose head outputs (`pose_output`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseOutput {
    /// `ŝ_{t+k} = s̃_t + Δ̂_k`: displacements from each joint's last valid value.
    Anchored,
    /// Camera-frame coordinates.
    Absolute,
}

/// Names of the presets [`Exo2EgoPoseConfig::preset`] accepts (a Table 2 suffix applies to both
/// sizes, e.g. `tiny-no-gmm`).
pub const PRESETS: &[&str] = &[
    "paper",
    "tiny",
    "paper-glmm-transformer",
    "paper-no-gmm",
    "paper-no-lmm",
    "paper-no-glmm",
    "paper-cfer-only",
    "paper-ver-only",
    "paper-no-exo",
];

impl Exo2EgoPoseConfig {
    /// The paper's model (Table 2 row 1: GMM, LMM, VER, CFER).
    pub fn paper() -> Self {
        Self::new()
    }

    /// Two-CPU-core preset (docs/design.md §7–8): width 64, 2 layers, 4 heads, 4 latents (12
    /// observation tokens per timestep), 64-wide vision features with 16 patches per encoder
    /// (64 px frames, 16 px patches), 64 px ego frames (16 patches of 16·16·3).
    pub fn tiny() -> Self {
        Self::new()
            .with_hidden(64)
            .with_layers(2)
            .with_heads(4)
            .with_mlp_hidden(256)
            .with_text_dim(64)
            .with_vision_dim(64)
            .with_mae_patches(16)
            .with_dino_patches(16)
            .with_num_latents(4)
            .with_perceiver_depth(1)
            .with_perceiver_heads(2)
            .with_perceiver_dim_head(32)
            .with_perceiver_ff_mult(2)
            .with_pose_dim(64)
            .with_pose_joint_dim(32)
            .with_pose_layers(1)
            .with_pose_heads(4)
            .with_ego_grid(4)
            .with_ego_decoder_dim(64)
            .with_ego_decoder_depth(1)
            .with_ego_decoder_heads(4)
            .with_glmm_heads(4)
            .with_head_hidden(64)
    }

    /// Table 2 row 2 ("T"): GMM and LMM replaced by vanilla transformer layers.
    pub fn glmm_transformer(self) -> Self {
        self.with_glmm(GlmmKind::Transformer).with_gmm(true).with_lmm(true).with_ver(true).with_cfer(true)
    }
    /// Table 2 row 3: no GMM.
    pub fn no_gmm(self) -> Self {
        self.with_glmm(GlmmKind::Modulation).with_gmm(false).with_lmm(true).with_ver(true).with_cfer(true)
    }
    /// Table 2 row 4: no LMM.
    pub fn no_lmm(self) -> Self {
        self.with_glmm(GlmmKind::Modulation).with_gmm(true).with_lmm(false).with_ver(true).with_cfer(true)
    }
    /// Table 2 row 5: no GLMM (VER and CFER only).
    pub fn no_glmm(self) -> Self {
        self.with_glmm(GlmmKind::Modulation).with_gmm(false).with_lmm(false).with_ver(true).with_cfer(true)
    }
    /// Table 2 row 6: CFER only.
    pub fn cfer_only(self) -> Self {
        self.no_glmm().with_ver(false)
    }
    /// Table 2 row 7: VER only.
    pub fn ver_only(self) -> Self {
        self.no_glmm().with_cfer(false)
    }
    /// Table 2 row 8: no Exo at all (the baseline of Table 4: GR-1 with pose queries).
    pub fn no_exo(self) -> Self {
        self.no_glmm().with_ver(false).with_cfer(false)
    }

    /// A preset by name (see [`PRESETS`]; `tiny-…` variants of every row exist too).
    pub fn preset(name: &str) -> Result<Self, ModelError> {
        let (size, row) = match name.split_once('-') {
            Some((s, r)) => (s, Some(r)),
            None => (name, None),
        };
        let base = match size {
            "paper" => Self::paper(),
            "tiny" => Self::tiny(),
            _ => {
                return Err(ModelError::InvalidConfig(format!(
                    "unknown preset `{name}` (known: {PRESETS:?}, also tiny-<row>)"
                )));
            }
        };
        Ok(match row {
            None | Some("full") => base,
            Some("glmm-transformer") => base.glmm_transformer(),
            Some("no-gmm") => base.no_gmm(),
            Some("no-lmm") => base.no_lmm(),
            Some("no-glmm") => base.no_glmm(),
            Some("cfer-only") => base.cfer_only(),
            Some("ver-only") => base.ver_only(),
            Some("no-exo") => base.no_exo(),
            Some(_) => {
                return Err(ModelError::InvalidConfig(format!(
                    "unknown preset `{name}` (known: {PRESETS:?})"
                )));
            }
        })
    }

    /// Observation tokens per timestep (2N + 4).
    pub fn obs_tokens(&self) -> usize {
        2 * self.num_latents + 4
    }
    /// Ego frame queries (N + 1).
    pub fn ego_queries(&self) -> usize {
        if self.ego_recon { self.num_latents + 1 } else { 0 }
    }
    /// Query tokens per timestep (T̄ + [1] + [T̄] + [N + 1]).
    pub fn query_tokens(&self) -> usize {
        self.horizon + usize::from(self.ver) + if self.cfer { self.horizon } else { 0 } + self.ego_queries()
    }
    /// All tokens per timestep (paper: 22 + 31 = 53).
    pub fn tokens_per_step(&self) -> usize {
        self.obs_tokens() + self.query_tokens()
    }
    /// Values per ego patch (patch²·3).
    pub fn ego_patch_values(&self) -> usize {
        self.ego_patch_size * self.ego_patch_size * 3
    }

    /// Checks the cross-field constraints.
    pub fn validate(&self) -> Result<(), ModelError> {
        let err = |m: String| Err(ModelError::InvalidConfig(m));
        if self.seq_len == 0 || self.horizon == 0 {
            return err("seq_len and horizon must be > 0".into());
        }
        if !self.hidden.is_multiple_of(self.heads) {
            return err(format!("hidden {} not divisible by heads {}", self.hidden, self.heads));
        }
        if !self.hidden.is_multiple_of(self.glmm_heads) {
            return err(format!("hidden {} not divisible by glmm_heads {}", self.hidden, self.glmm_heads));
        }
        if !self.pose_joint_dim.is_multiple_of(self.pose_heads) {
            return err(format!(
                "pose_joint_dim {} not divisible by pose_heads {}",
                self.pose_joint_dim, self.pose_heads
            ));
        }
        if self.ego_recon
            && (!self.ego_decoder_dim.is_multiple_of(self.ego_decoder_heads)
                || !self.ego_decoder_dim.is_multiple_of(4))
        {
            return err(format!(
                "ego_decoder_dim {} must be divisible by ego_decoder_heads {} and by 4",
                self.ego_decoder_dim, self.ego_decoder_heads
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return err(format!("dropout {} not in [0, 1)", self.dropout));
        }
        match self.glmm {
            GlmmKind::Modulation => {
                if self.gmm && !self.ver {
                    return err(
                        "gmm needs ver (its guidance is the reconstructed video-level Exo representation)"
                            .into(),
                    );
                }
                if self.lmm && !self.cfer {
                    return err(
                        "lmm needs cfer (its guidance is the reconstructed frame-level Exo representations)"
                            .into(),
                    );
                }
            }
            GlmmKind::Transformer => {
                if !(self.ver && self.cfer) {
                    return err("glmm = \"transformer\" needs ver and cfer".into());
                }
            }
        }
        Ok(())
    }

    /// Builds the model (after [`Exo2EgoPoseConfig::validate`]).
    pub fn init(&self, device: &Device) -> Result<Exo2EgoPose, ModelError> {
        self.validate()?;
        let c = self.hidden;
        let cv = self.vision_dim;
        let perceiver = PerceiverConfig::new(cv)
            .with_depth(self.perceiver_depth)
            .with_dim_head(self.perceiver_dim_head)
            .with_heads(self.perceiver_heads)
            .with_num_latents(self.num_latents)
            .with_ff_mult(self.perceiver_ff_mult);
        let query =
            |n: usize| Param::from_tensor(Tensor::random([n, c], Distribution::Normal(0.0, 0.02), device));
        Ok(Exo2EgoPose {
            text_proj: linear_default(self.text_dim, c, true, device),
            pose_encoder: PoseEncoderConfig::new()
                .with_window(self.pose_window)
                .with_joint_dim(self.pose_joint_dim)
                .with_layers(self.pose_layers)
                .with_heads(self.pose_heads)
                .with_out_dim(self.pose_dim)
                .with_dropout(self.dropout)
                .init(device),
            pose_proj: linear_default(self.pose_dim, c, true, device),
            perceiver_mae: perceiver.init(device),
            perceiver_dino: perceiver.init(device),
            mae_patch_proj: linear_default(cv, c, true, device),
            mae_cls_proj: linear_default(cv, c, true, device),
            dino_cls_proj: linear_default(cv, c, true, device),
            dino_patch_proj: linear_default(cv, c, true, device),
            timestep_embed: query(self.seq_len),
            backbone: BackboneConfig::new()
                .with_d_model(c)
                .with_n_layer(self.layers)
                .with_n_head(self.heads)
                .with_d_inner(self.mlp_hidden)
                .with_dropout(self.dropout)
                .init(device),
            pose_query: query(1),
            pose_query_offsets: Param::from_tensor(Tensor::zeros([self.horizon, c], device)),
            video_query: self.ver.then(|| query(1)),
            frame_queries: self.cfer.then(|| query(self.horizon)),
            ego_queries: self.ego_recon.then(|| query(self.ego_queries())),
            ver_proj: self.ver.then(|| linear_default(c, cv, true, device)),
            cfer_proj: self.cfer.then(|| linear_default(c, cv, true, device)),
            glmm: GlmmConfig::new()
                .with_dim(c)
                .with_exo_dim(cv)
                .with_heads(self.glmm_heads)
                .with_gmm(self.gmm)
                .with_lmm(self.lmm)
                .with_kind(self.glmm)
                .with_mlp_residual(self.glmm_mlp_residual)
                .with_dropout(self.dropout)
                .init(device),
            ego_decoder: self.ego_recon.then(|| {
                EgoDecoderConfig::new()
                    .with_d_input(c)
                    .with_dim(self.ego_decoder_dim)
                    .with_depth(self.ego_decoder_depth)
                    .with_heads(self.ego_decoder_heads)
                    .with_grid(self.ego_grid)
                    .with_patch_size(self.ego_patch_size)
                    .init(device)
            }),
            pose_head: PoseHeadConfig::new()
                .with_d_input(c)
                .with_hidden(self.head_hidden)
                .with_zero_init_pose(self.pose_output == PoseOutput::Anchored)
                .init(device),
            anchor_relative: (self.pose_output == PoseOutput::Anchored)
                .then(|| Param::from_tensor(Tensor::zeros([JOINTS, 3], device))),
            anchor_absolute: (self.pose_output == PoseOutput::Anchored)
                .then(|| Param::from_tensor(Tensor::zeros([JOINTS, 3], device))),
            config: self.clone(),
        })
    }
}

/// The Exo2EgoPose model. Field names are the checkpoint's tensor-name prefixes.
#[derive(Module, Debug)]
pub struct Exo2EgoPose {
    /// Language token `w = MLP(f_L)` (eq. 6; GR-1 `embed_lang`): `text_dim → C`.
    pub text_proj: Linear,
    /// E_P (eq. 5).
    pub pose_encoder: PoseEncoder,
    /// Pose token `p_t = MLP(f_P,t)` (eq. 6): `C_p → C`.
    pub pose_proj: Linear,
    /// PR for MAE patches (eq. 7).
    pub perceiver_mae: Perceiver,
    /// PR for DINOv2 patches (eq. 8).
    pub perceiver_dino: Perceiver,
    /// `C_v → C` for resampled MAE patches.
    pub mae_patch_proj: Linear,
    /// `C_v → C` for the MAE CLS.
    pub mae_cls_proj: Linear,
    /// `C_v → C` for the DINOv2 CLS.
    pub dino_cls_proj: Linear,
    /// `C_v → C` for resampled DINOv2 patches.
    pub dino_patch_proj: Linear,
    /// Learned timestep embedding e_t `[L, C]` (observation tokens only).
    pub timestep_embed: Param<Tensor<2>>,
    /// The GPT-2 backbone 𝒯 (eq. 9).
    pub backbone: Backbone,
    /// Shared pose query base `[1, C]`.
    pub pose_query: Param<Tensor<2>>,
    /// Per-step pose query offsets `[T̄, C]` (zero init, GR-1 chunking).
    pub pose_query_offsets: Param<Tensor<2>>,
    /// q_v `[1, C]` (VER).
    pub video_query: Option<Param<Tensor<2>>>,
    /// q_f `[T̄, C]` (CFER).
    pub frame_queries: Option<Param<Tensor<2>>>,
    /// q_e `[N+1, C]` (ego frame reconstruction).
    pub ego_queries: Option<Param<Tensor<2>>>,
    /// VER projection `C → C_v` (eq. 12).
    pub ver_proj: Option<Linear>,
    /// CFER projection `C → C_v` (eq. 12).
    pub cfer_proj: Option<Linear>,
    /// GLMM (eqs. 16–22).
    pub glmm: Glmm,
    /// MAE-style ego frame decoder ℰ_E (§3.3).
    pub ego_decoder: Option<EgoDecoder>,
    /// Pose + validity head.
    pub pose_head: PoseHead,
    /// Anchored output: learned offset `[42, 3]` (m) from the hand's reference for a joint not
    /// seen in the window (zero init: the reference itself, as the baselines).
    pub anchor_relative: Option<Param<Tensor<2>>>,
    /// Anchored output: learned position `[42, 3]` (m) of a joint whose hand was not seen in the
    /// window (zero init: the camera origin, as the baselines).
    pub anchor_absolute: Option<Param<Tensor<2>>>,
    /// The config the model was built from.
    #[module(skip)]
    pub config: Exo2EgoPoseConfig,
}

/// The decoded queries of [`Exo2EgoPose::split_queries`].
#[derive(Debug, Clone)]
pub struct Decoded {
    /// Pose queries `[batch, time, T̄, C]`.
    pub pose: Tensor<4>,
    /// q'_v `[batch, time, 1, C]` (VER).
    pub video_query: Option<Tensor<4>>,
    /// q'_f `[batch, time, T̄, C]` (CFER).
    pub frames: Option<Tensor<4>>,
    /// Ego frame queries `[batch, time, N + 1, C]`.
    pub ego: Option<Tensor<4>>,
}

/// What [`Exo2EgoPose::modulation_stages`] returns.
#[derive(Debug, Clone)]
pub struct ModulationStages {
    /// Pose queries before GLMM, after the global module, after both: `[batch, time, T̄, C]`.
    pub stages: [Tensor<4>; 3],
    /// q'_v `[batch, time, 1, C]` (VER).
    pub video_query: Option<Tensor<4>>,
    /// q'_f `[batch, time, T̄, C]` (CFER).
    pub frame_queries: Option<Tensor<4>>,
}

/// Trainable parameters per component (`model-info`). Grouping: `text_proj` = the language
/// Linear; `pose_encoder` = E_P + its token Linear; `perceivers` = both resamplers + the four
/// visual token Linears; `backbone` = GPT-2 + timestep embedding; `queries` = all query
/// embeddings; `gmm`/`lmm` = the modules (in the transformer variant, its global / local layer);
/// `ver`/`cfer` = the projection layers only (Table 4; their query embeddings are in `queries`);
/// `ego_decoder`; `heads` = the pose head (and the anchored output's two fallback templates).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ParamCounts {
    /// Language token projection.
    pub text_proj: usize,
    /// Pose encoder and pose token projection.
    pub pose_encoder: usize,
    /// Perceiver resamplers and visual token projections.
    pub perceivers: usize,
    /// Backbone and timestep embedding.
    pub backbone: usize,
    /// Query embeddings.
    pub queries: usize,
    /// GMM.
    pub gmm: usize,
    /// LMM.
    pub lmm: usize,
    /// VER projection.
    pub ver: usize,
    /// CFER projection.
    pub cfer: usize,
    /// Ego frame decoder.
    pub ego_decoder: usize,
    /// Pose head.
    pub heads: usize,
    /// Sum of all trainable parameters.
    pub total_trainable: usize,
}

fn check<const D: usize>(name: &'static str, t: &Tensor<D>, expected: [usize; D]) -> Result<(), ModelError> {
    let got = t.dims();
    if got != expected {
        return Err(ModelError::Shape { name, got: got.to_vec(), expected: expected.to_vec() });
    }
    Ok(())
}

impl Exo2EgoPose {
    /// The config.
    pub fn config(&self) -> &Exo2EgoPoseConfig {
        &self.config
    }

    /// Parameter counts per component.
    pub fn param_counts(&self) -> ParamCounts {
        let opt = |p: &Option<Param<Tensor<2>>>| p.as_ref().map_or(0, |p| p.num_params());
        let glmm = &self.glmm;
        let mut c = ParamCounts {
            text_proj: self.text_proj.num_params(),
            pose_encoder: self.pose_encoder.num_params() + self.pose_proj.num_params(),
            perceivers: self.perceiver_mae.num_params()
                + self.perceiver_dino.num_params()
                + self.mae_patch_proj.num_params()
                + self.mae_cls_proj.num_params()
                + self.dino_cls_proj.num_params()
                + self.dino_patch_proj.num_params(),
            backbone: self.backbone.num_params() + self.timestep_embed.num_params(),
            queries: self.pose_query.num_params()
                + self.pose_query_offsets.num_params()
                + opt(&self.video_query)
                + opt(&self.frame_queries)
                + opt(&self.ego_queries),
            gmm: glmm.gmm.num_params() + glmm.global_layer.num_params(),
            lmm: glmm.lmm.num_params() + glmm.local_layer.num_params(),
            ver: self.ver_proj.num_params(),
            cfer: self.cfer_proj.num_params(),
            ego_decoder: self.ego_decoder.num_params(),
            heads: self.pose_head.num_params() + opt(&self.anchor_relative) + opt(&self.anchor_absolute),
            total_trainable: 0,
        };
        c.total_trainable = c.text_proj
            + c.pose_encoder
            + c.perceivers
            + c.backbone
            + c.queries
            + c.gmm
            + c.lmm
            + c.ver
            + c.cfer
            + c.ego_decoder
            + c.heads;
        debug_assert_eq!(c.total_trainable, self.num_params());
        c
    }

    /// The anchor s̃_t of the anchored output (`None` for `pose_output = "absolute"`): each joint's
    /// last valid value in the window (`anchor::LastValid`); a joint not seen yet takes its hand's
    /// reference plus the learned `anchor_relative` offset, a joint whose hand was not seen the
    /// learned `anchor_absolute` position (both zero at init, so the untrained model forecasts
    /// exactly what the constant-pose baseline does).
    ///
    /// # Shapes
    /// - output: `[batch, time, 42, 3]`
    pub fn anchor(&self, x: &Inputs) -> Result<Option<Tensor<4>>, ModelError> {
        if self.anchor_relative.is_none() {
            return Ok(None);
        }
        Ok(self.anchor_of(&LastValid::of(x)?, &x.pose.device()))
    }

    /// [`Exo2EgoPose::anchor`] from last valid values already on the host (`None` for
    /// `pose_output = "absolute"`).
    ///
    /// # Shapes
    /// - output: `[batch, time, 42, 3]`
    pub fn anchor_of(&self, lv: &LastValid, device: &Device) -> Option<Tensor<4>> {
        let (Some(rel), Some(abs)) = (&self.anchor_relative, &self.anchor_absolute) else { return None };
        let [b, l] = lv.dims;
        let unseen = lv.seen_tensor(device).neg().add_scalar(1.0).reshape([b, l, JOINTS, 1]);
        let hand = lv.hand_seen_tensor(device).reshape([b, l, JOINTS, 1]);
        let rel = rel.val().reshape([1, 1, JOINTS, 3]);
        let abs = abs.val().reshape([1, 1, JOINTS, 3]);
        let fill = hand.clone() * rel + hand.neg().add_scalar(1.0) * abs; // [b, l, 42, 3]
        Some(lv.value_tensor(device) + unseen * fill)
    }

    /// Checks every input shape against the config.
    pub fn check_inputs(&self, x: &Inputs) -> Result<usize, ModelError> {
        let cfg = self.config();
        let b = x.text.dims()[0];
        let (l, cv) = (cfg.seq_len, cfg.vision_dim);
        check("text", &x.text, [b, l, cfg.text_dim])?;
        check("mae", &x.mae, [b, l, 1 + cfg.mae_patches, cv])?;
        check("dino", &x.dino, [b, l, 1 + cfg.dino_patches, cv])?;
        check("pose", &x.pose, [b, l, JOINTS, 3])?;
        check("pose_valid", &x.pose_valid, [b, l, JOINTS])?;
        check("step_mask", &x.step_mask, [b, l])?;
        Ok(b)
    }

    /// Tokenisation (§3.2): observation tokens (with timestep embedding) and query embeddings.
    ///
    /// # Shapes
    /// - output: (`[batch, time, obs=2N+4, C]`, `[batch, time, queries, C]`)
    pub fn tokens(&self, x: &Inputs) -> Result<(Tensor<4>, Tensor<4>), ModelError> {
        let b = self.check_inputs(x)?;
        let cfg = self.config();
        let (l, c) = (cfg.seq_len, cfg.hidden);
        let (text, visual) = self.frame_tokens(x);
        let pose = self.pose_tokens(x.pose.clone(), x.pose_valid.clone());
        let obs = Self::assemble(text, pose, visual) + self.timestep_embed.val().reshape([1, l, 1, c]);
        let q = self.query_tokens();
        let nq = q.dims()[0];
        let q = q.reshape([1, 1, nq, c]).expand([b, l, nq, c]);
        Ok((obs, q))
    }

    /// The observation tokens of each timestep that depend on that timestep's inputs alone
    /// (language, and the MAE and DINOv2 latents and CLS tokens), without the timestep embedding;
    /// any number of timesteps (streaming caches them per frame).
    ///
    /// # Shapes
    /// - output: (text `[batch, time, 1, C]`, visual `[batch, time, 2N+2, C]`: MAE latents, MAE CLS,
    ///   DINOv2 CLS, DINOv2 latents)
    pub fn frame_tokens(&self, x: &Inputs) -> (Tensor<4>, Tensor<4>) {
        let cfg = self.config();
        let [b, l, _] = x.text.dims();
        let (c, cv, n) = (cfg.hidden, cfg.vision_dim, cfg.num_latents);
        // Language: L2-normalised as GR-1 (idempotent on CLIP's normalised output; zeros stay
        // zeros), the instruction active at each timestep.
        let text = self.text_proj.forward(l2_normalise(x.text.clone())).reshape([b, l, 1, c]);
        let visual = |feats: &Tensor<4>, p: usize, pr: &Perceiver, patch: &Linear, cls: &Linear| {
            let cls_tok = cls.forward(feats.clone().narrow(2, 0, 1)); // [b, l, 1, c]
            let patches = feats.clone().narrow(2, 1, p).reshape([b * l, p, cv]);
            let lat = patch.forward(pr.forward(patches)).reshape([b, l, n, c]);
            (lat, cls_tok)
        };
        let (mae_lat, mae_cls) =
            visual(&x.mae, cfg.mae_patches, &self.perceiver_mae, &self.mae_patch_proj, &self.mae_cls_proj);
        let (dino_lat, dino_cls) = visual(
            &x.dino,
            cfg.dino_patches,
            &self.perceiver_dino,
            &self.dino_patch_proj,
            &self.dino_cls_proj,
        );
        (text, Tensor::cat(vec![mae_lat, mae_cls, dino_cls, dino_lat], 2))
    }

    /// The pose-state token of each timestep: the pose encoder reads the states of a causal
    /// window inside the model's window (left-padded with its first state), so it depends on
    /// where the window starts.
    ///
    /// # Shapes
    /// - pose: `[batch, time, 42, 3]`, valid: `[batch, time, 42]` → `[batch, time, 1, C]`
    pub fn pose_tokens(&self, pose: Tensor<4>, valid: Tensor<3>) -> Tensor<4> {
        let l = pose.dims()[1];
        self.pose_tokens_at(pose, valid, &(0..l).collect::<Vec<_>>())
    }

    /// [`Exo2EgoPose::pose_tokens`] of the timesteps `steps` only (the same rows).
    ///
    /// # Shapes
    /// - pose: `[batch, time, 42, 3]`, valid: `[batch, time, 42]` → `[batch, steps.len(), 1, C]`
    pub fn pose_tokens_at(&self, pose: Tensor<4>, valid: Tensor<3>, steps: &[usize]) -> Tensor<4> {
        let b = pose.dims()[0];
        let tokens = self.pose_encoder.forward_steps(pose, valid, steps);
        self.pose_proj.forward(tokens).reshape([b, steps.len(), 1, self.config.hidden])
    }

    /// The observation tokens in their order (language, pose state, visual), without the timestep
    /// embedding.
    ///
    /// # Shapes
    /// - text `[batch, time, 1, C]`, pose `[batch, time, 1, C]`, visual `[batch, time, 2N+2, C]` →
    ///   `[batch, time, 2N+4, C]`
    pub fn assemble(text: Tensor<4>, pose: Tensor<4>, visual: Tensor<4>) -> Tensor<4> {
        Tensor::cat(vec![text, pose, visual], 2)
    }

    /// The query embeddings of one timestep: T̄ pose queries, then (as configured) the video
    /// query, T̄ frame queries and N + 1 ego queries.
    ///
    /// # Shapes
    /// - output: `[queries, C]`
    pub fn query_tokens(&self) -> Tensor<2> {
        let mut q = vec![self.pose_query.val() + self.pose_query_offsets.val()];
        for p in [&self.video_query, &self.frame_queries, &self.ego_queries].into_iter().flatten() {
            q.push(p.val());
        }
        Tensor::cat(q, 0)
    }

    /// Heads on the decoded queries: DERM projections, GLMM, pose head and (if `aux`) the ego
    /// decoder.
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]` (backbone output)
    pub fn heads(&self, q: Tensor<4>, aux: bool, anchor: Option<Tensor<4>>) -> ForecastOutput {
        self.heads_with(q, aux, anchor, |f| f)
    }

    /// [`Exo2EgoPose::heads`] with `refine` applied to the pose-query features between GLMM and
    /// the pose head (AR-VRM's analogical-reasoning fusion; the identity for this model).
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]`; refine: `[batch, time, T̄, C]` → same
    pub fn heads_with(
        &self,
        q: Tensor<4>,
        aux: bool,
        anchor: Option<Tensor<4>>,
        refine: impl FnOnce(Tensor<4>) -> Tensor<4>,
    ) -> ForecastOutput {
        let cfg = self.config();
        let [b, l, _, c] = q.dims();
        let h = cfg.horizon;
        let Decoded { pose: qp, video_query: qv, frames: qf, ego: qe } = self.split_queries(q);
        let (exo_video, exo_frames, guide) = self.guidance(qv, qf, b * l);
        let feats = refine(self.glmm.forward(qp.reshape([b * l, h, c]), &guide).reshape([b, l, h, c]));
        let (pose, validity_logits) = self.pose_head.forward(feats.clone());
        let pose = match anchor {
            Some(a) => pose + a.unsqueeze_dim::<5>(2), // [b, l, h, 42, 3] + [b, l, 1, 42, 3]
            None => pose,
        };
        let ego_frames = match (&self.ego_decoder, qe, aux) {
            (Some(dec), Some(e), true) if l > cfg.ego_target_shift => {
                let lt = l - cfg.ego_target_shift;
                let ne = e.dims()[2];
                let out = dec.forward(e.narrow(1, 0, lt).reshape([b * lt, ne, c]));
                let [_, p, v] = out.dims();
                Some(out.reshape([b, lt, p, v]))
            }
            _ => None,
        };
        ForecastOutput {
            pose,
            validity_logits,
            aux: AuxOutput {
                exo_video: exo_video.map(|v| v.reshape([b, l, cfg.vision_dim])),
                exo_frames,
                ego_frames,
                pose_features: aux.then_some(feats),
                plan_kl: None,
            },
        }
    }

    /// The decoded queries by kind.
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]` (backbone output)
    pub fn split_queries(&self, q: Tensor<4>) -> Decoded {
        let cfg = self.config();
        let h = cfg.horizon;
        let nq = q.dims()[2];
        let mut at = 0;
        let mut take = |k: usize| {
            let t = q.clone().narrow(2, at, k);
            at += k;
            t
        };
        let pose = take(h);
        let video_query = self.video_query.as_ref().map(|_| take(1));
        let frames = self.frame_queries.as_ref().map(|_| take(h));
        // Absent after `without_ego_queries`.
        let ego = self
            .ego_queries
            .as_ref()
            .filter(|_| nq > self.non_ego_queries())
            .map(|_| take(cfg.ego_queries()));
        Decoded { pose, video_query, frames, ego }
    }

    /// Queries per timestep before the ego queries (pose, video, frame queries).
    fn non_ego_queries(&self) -> usize {
        let cfg = self.config();
        cfg.query_tokens() - cfg.ego_queries()
    }

    /// The query embeddings (`[.., queries, C]` along dim D − 2) without the ego queries, which
    /// only the ego decoder reads (the auxiliary output): inference decodes the rest alone.
    pub fn without_ego_queries<const D: usize>(&self, q: Tensor<D>) -> Tensor<D> {
        q.narrow(D - 2, 0, self.non_ego_queries())
    }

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
        let (h, c, cv) = (cfg.horizon, cfg.hidden, cfg.vision_dim);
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

    /// The pose queries before GLMM, after its global and after its local module, with the
    /// decoded video- and frame-level Exo queries q'_v, q'_f (inference, no anchor): what the
    /// paper's Fig. 5 projects (`exo2egopose tsne`).
    ///
    /// # Shapes
    /// - output: stages `[batch, time, T̄, C]` ×3, q'_v `[batch, time, 1, C]`, q'_f `[batch, time, T̄, C]`
    pub fn modulation_stages(&self, x: &Inputs) -> Result<ModulationStages, ModelError> {
        let (obs, q) = self.tokens(x)?;
        let q = self.backbone.forward(obs, q, &x.step_mask);
        let [b, l, _, c] = q.dims();
        let h = self.config.horizon;
        let d = self.split_queries(q);
        let (_, _, guide) = self.guidance(d.video_query.clone(), d.frames.clone(), b * l);
        let stages =
            self.glmm.forward_stages(d.pose.reshape([b * l, h, c]), &guide).map(|t| t.reshape([b, l, h, c]));
        Ok(ModulationStages { stages, video_query: d.video_query, frame_queries: d.frames })
    }

    /// Backbone and heads on given tokens (a method built on this model changes the tokens of
    /// [`Exo2EgoPose::tokens`] first; see [`Exo2EgoPose::with_obs_token`] and
    /// [`Exo2EgoPose::with_pose_query_bias`]).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]`, q: `[batch, time, queries, C]`
    pub fn run_tokens(
        &self,
        x: &Inputs,
        obs: Tensor<4>,
        q: Tensor<4>,
        aux: bool,
        refine: impl FnOnce(Tensor<4>) -> Tensor<4>,
    ) -> Result<ForecastOutput, ModelError> {
        // Without the auxiliary heads the ego queries feed nothing; queries do not attend to
        // one another, so leaving them out changes no other output.
        let q = if aux { q } else { self.without_ego_queries(q) };
        let q = self.backbone.forward(obs, q, &x.step_mask);
        Ok(self.heads_with(q, aux, self.anchor(x)?, refine))
    }

    /// Inserts one extra observation token per timestep right after the language token (with the
    /// timestep embedding, as every observation token).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]`, token: `[batch, time, C]` → `[batch, time, obs + 1, C]`
    pub fn with_obs_token(&self, obs: Tensor<4>, token: Tensor<3>) -> Tensor<4> {
        let [b, l, no, c] = obs.dims();
        let token = token.reshape([b, l, 1, c]) + self.timestep_embed.val().reshape([1, l, 1, c]);
        Tensor::cat(vec![obs.clone().narrow(2, 0, 1), token, obs.narrow(2, 1, no - 1)], 2)
    }

    /// Adds `bias` of each timestep to that timestep's T̄ pose queries (a per-step conditioning
    /// only the queries read: no observation token, so no later timestep, sees it).
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]`, bias: `[batch, time, C]` → same as q
    pub fn with_pose_query_bias(&self, q: Tensor<4>, bias: Tensor<3>) -> Tensor<4> {
        let [b, l, nq, c] = q.dims();
        let h = self.config.horizon;
        let pose = q.clone().narrow(2, 0, h) + bias.reshape([b, l, 1, c]);
        if nq == h { pose } else { Tensor::cat(vec![pose, q.narrow(2, h, nq - h)], 2) }
    }

    /// A per-timestep summary of the current observation: the mean of its pose-state, MAE CLS
    /// and DINOv2 CLS tokens (the "perceptual embedding" of MCIL / HULC).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]` of [`Exo2EgoPose::tokens`] → `[batch, time, C]`
    pub fn observation_summary(&self, obs: &Tensor<4>) -> Tensor<3> {
        let [b, l, _, c] = obs.dims();
        let n = self.config.num_latents;
        let pick = |i: usize| obs.clone().narrow(2, i, 1);
        let sum = pick(1) + pick(2 + n) + pick(3 + n);
        sum.div_scalar(3.0).reshape([b, l, c])
    }

    /// Forward with the plain masked backbone (tests and debugging; same result as
    /// [`Forecaster::forward`]).
    pub fn forward_reference(&self, x: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.tokens(x)?;
        let (_, q) = self.backbone.forward_reference(obs, q, &x.step_mask);
        Ok(self.heads(q, aux, self.anchor(x)?))
    }
}

impl Forecaster for Exo2EgoPose {
    fn name(&self) -> &str {
        "exo2egopose"
    }

    /// # Shapes
    /// see [`Inputs`] and [`ForecastOutput`]
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.tokens(inputs)?;
        self.run_tokens(inputs, obs, q, aux, |f| f)
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        let cfg = self.config();
        let (x, y) = (&batch.inputs, &batch.targets);
        let b = self.check_inputs(x)?;
        let (l, h, cv) = (cfg.seq_len, cfg.horizon, cfg.vision_dim);
        check("future_pose", &y.future_pose, [b, l, h, JOINTS, 3])?;
        check("future_valid", &y.future_valid, [b, l, h, JOINTS])?;
        check("future_mask", &y.future_mask, [b, l, h])?;
        let device = x.step_mask.device();
        let zero = || Tensor::<1>::zeros([1], &device);
        let step = x.step_mask.clone();
        let w = &cfg.loss;
        // L_P: SmoothL1 over valid joints of real timesteps.
        let joint_mask = y.future_valid.clone() * step.clone().reshape([b, l, 1, 1]);
        let pose = masked_mean(
            smooth_l1(out.pose.clone(), y.future_pose.clone(), w.smooth_l1_beta),
            joint_mask.reshape([b, l, h, JOINTS, 1]),
        );
        // L_va: BCE over every joint of every existing future step.
        let step_mask = (y.future_mask.clone() * step.clone().reshape([b, l, 1])).reshape([b, l, h, 1]);
        let validity =
            masked_mean(bce_with_logits(out.validity_logits.clone(), y.future_valid.clone()), step_mask);
        let video = match &out.aux.exo_video {
            Some(v) if cfg.ver => {
                check("exo_video", &y.exo_video, [b, l, cv])?;
                check("exo_video_mask", &y.exo_video_mask, [b, l])?;
                let m = (y.exo_video_mask.clone() * step.clone()).reshape([b, l, 1]);
                masked_mean((v.clone() - y.exo_video.clone()).powi_scalar(2), m)
            }
            _ if cfg.ver => return Err(ModelError::MissingOutput("aux.exo_video")),
            _ => zero(),
        };
        let frame = match &out.aux.exo_frames {
            Some(f) if cfg.cfer => {
                check("exo_frames", &y.exo_frames, [b, l, h, cv])?;
                check("exo_frames_mask", &y.exo_frames_mask, [b, l, h])?;
                let m = (y.exo_frames_mask.clone() * step.clone().reshape([b, l, 1])).reshape([b, l, h, 1]);
                masked_mean((f.clone() - y.exo_frames.clone()).powi_scalar(2), m)
            }
            _ if cfg.cfer => return Err(ModelError::MissingOutput("aux.exo_frames")),
            _ => zero(),
        };
        let ego = match &out.aux.ego_frames {
            Some(pred) if cfg.ego_recon => {
                let s = cfg.ego_target_shift;
                let p = cfg.ego_grid * cfg.ego_grid;
                check("ego_patches", &y.ego_patches, [b, l, p, cfg.ego_patch_values()])?;
                let lt = l - s;
                let target = normalise_patches(y.ego_patches.clone().narrow(1, s, lt));
                let m = step.clone().narrow(1, s, lt).reshape([b, lt, 1, 1]);
                masked_mean((pred.clone() - target).powi_scalar(2), m)
            }
            _ if cfg.ego_recon && l > cfg.ego_target_shift => {
                return Err(ModelError::MissingOutput("aux.ego_frames"));
            }
            _ => zero(),
        };
        let total = video.clone().mul_scalar(w.video)
            + frame.clone().mul_scalar(w.frame)
            + ego.clone().mul_scalar(w.ego)
            + pose.clone().mul_scalar(w.pose)
            + validity.clone().mul_scalar(w.validity);
        let method = zero();
        Ok(LossReport { total, pose, validity, video, frame, ego, method })
    }
}

impl crate::MethodConfig for Exo2EgoPoseConfig {
    type Method = Exo2EgoPose;
    const NAME: &'static str = "exo2egopose";
    fn preset(name: &str) -> Result<Self, ModelError> {
        Exo2EgoPoseConfig::preset(name)
    }
    fn validate(&self) -> Result<(), ModelError> {
        Exo2EgoPoseConfig::validate(self)
    }
    fn init(&self, device: &Device) -> Result<Exo2EgoPose, ModelError> {
        Exo2EgoPoseConfig::init(self, device)
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::DataNeeds {
            seq_len: self.seq_len,
            horizon: self.horizon,
            features: Some(crate::FeatureDims {
                text_dim: self.text_dim,
                vision_dim: self.vision_dim,
                mae_tokens: 1 + self.mae_patches,
                dino_tokens: 1 + self.dino_patches,
                ego_grid: self.ego_grid,
                ego_patch: self.ego_patch_size,
            }),
            exo_bank: None,
        }
    }
}

impl crate::Method for Exo2EgoPose {
    type Config = Exo2EgoPoseConfig;
    fn config(&self) -> &Exo2EgoPoseConfig {
        &self.config
    }
}

/// Builds `cfg` on the CPU (flex) device and counts its parameters per component.
pub fn count_params(cfg: &Exo2EgoPoseConfig) -> Result<ParamCounts, ModelError> {
    Ok(cfg.init(&Device::flex())?.param_counts())
}

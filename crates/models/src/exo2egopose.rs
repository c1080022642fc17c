//! The Exo2EgoPose model (§3, Fig. 2): its config with the paper's defaults (§4.1.3,
//! docs/design.md §4), the module with every part the paper names, its parameter count per
//! component (Table 4) and its [`Forecaster`] implementation.
//!
//! Where each block lives (one file per paper block, docs/design.md "Where each block is"):
//! tokenisation, queries, the transformer call and the heads — the GR-1-style backbone every
//! baseline shares — in [`crate::backbone`]; the pose encoder E_P in [`crate::pose_encoder`];
//! the perceiver resampler PR in [`crate::perceiver`]; the transformer 𝒯 (eq. 9) in
//! [`crate::transformer`]; DERM (VER, CFER and the ego decoder, eqs. 10–14) in [`crate::derm`];
//! GLMM (GMM + LMM, eqs. 16–22) in [`crate::glmm`]; the pose head in [`crate::pose_head`]; the
//! anchored output in [`crate::anchor`]; the losses (eqs. 13–15, 23) in [`crate::losses`]; the
//! presets (`paper`, `tiny`, Table 2's rows) in [`crate::presets`].
//!
//! Token layout per timestep (docs/design.md §4, GR-1 / AR-VRM order): language (1), pose state (1),
//! MAE resampled patches (N), MAE CLS (1), DINOv2 CLS (1), DINOv2 resampled patches (N) — 2N + 4 =
//! 22 observation tokens — then the queries: pose q_p (T̄; shared base + per-step offset as GR-1
//! chunking), video-level Exo q_v (1, when VER), frame-level Exo q_f (T̄, when CFER), ego frame
//! q_e (N + 1) — 31 queries. The timestep embedding is added to observation tokens only.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Distribution, Int, Tensor};

use crate::derm::{EgoDecoder, EgoDecoderConfig};
use crate::error::ModelError;
pub use crate::glmm::GlmmKind;
use crate::glmm::{Glmm, GlmmConfig};
use crate::layers::{linear_default, linear_zero};
use crate::losses::{LossReport, LossWeights};
use crate::perceiver::{Perceiver, PerceiverConfig};
use crate::pose_encoder::{PoseEncoder, PoseEncoderConfig};
use crate::pose_head::{PoseHead, PoseHeadConfig};
use crate::transformer::{Transformer, TransformerConfig};
use crate::{Batch, ForecastOutput, Forecaster, Inputs, JOINTS};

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
    /// What the Exo targets v_exo / f_exo (eqs. 11–12) are made of: `cls` (the paper: the frozen
    /// MAE CLS of each Exo frame, C_v values) or `patches` (every frozen MAE patch token of the
    /// frame, N_M·C_v values, which keep where in the Exo image things are). docs/model.md.
    #[config(default = "ExoTarget::Cls")]
    pub exo_target: ExoTarget,
    /// Validity output: `anchored` = logits `a_k·(2v_t − 1) + Δ_k` around each joint's
    /// validity at t, with a learned per-step confidence a_k starting at
    /// [`VALIDITY_COPY_LOGIT`] and the head's validity Linear zero-initialised, so training
    /// starts at "each joint keeps its last observed validity"; `projected` = the same plus
    /// `g(forecast joint in its camera, the joint at t, v_t, k)`, a zero-initialised MLP on where
    /// each forecast joint falls in the image (`validity.rs`; needs `pose_output = "anchored"`);
    /// `history` (default) = `anchored` plus a fixed per-key, per-step logit offset fitted on the
    /// training split from each joint's validity history in the window
    /// (`validity_history.rs`); `free` = the head's logits alone.
    #[config(default = "ValidityOutput::History")]
    pub validity_output: ValidityOutput,
    /// Capacity of the validity-history prior (`validity_output = "history"` only): at most
    /// this many history keys get an offset, those with the most training cases.
    #[config(default = 1024)]
    pub validity_prior_size: usize,
    /// The Exo upper bound (a diagnostic, not a method of the paper): the Exo targets v_exo and
    /// f_exo of each window position are also given as inputs, at training and at test time,
    /// added to the pose queries through two zero-initialised Linear maps (`exo_input_video`,
    /// `exo_input_frames`).
    /// It bounds what Exo supervision can transfer (docs/model.md).
    #[config(default = false)]
    pub exo_input: bool,
    /// How the Exo upper bound reads its privileged input (`exo_input` only): `standardised`
    /// (default: each value minus its training-split mean, over its standard deviation,
    /// `TrainStats::exo_moments`, the model's fixed `exo_mean` / `exo_inv_std`) or `raw` (the
    /// frozen MAE tokens as they are; runs written before this key read them so). docs/model.md.
    #[config(default = "ExoScale::Standardised")]
    pub exo_input_scale: ExoScale,
    /// Which Exo frames the upper bound reads (`exo_input` only): `future` (default: DERM's own
    /// targets, v_exo over the window up to t + T̄ and f_exo of t + 1 … t + T̄) or `observed` (the
    /// Exo frames up to t only: pose query k of window position t reads the Exo frame t − k,
    /// taken from the f_exo of earlier window positions, and v_exo is their mean; what a static
    /// Exo camera has shown by the time of the forecast). docs/model.md.
    #[config(default = "ExoInputWindow::Future")]
    pub exo_input_window: ExoInputWindow,
    /// How DERM's targets v_exo / f_exo enter L_V and L_F (eqs. 13–14): `raw` (default, the
    /// paper: the frozen MAE tokens as they are; q''_v / q''_f predict them) or `standardised`
    /// (as `exo_input_scale`; q''_v / q''_f then predict the standardised tokens).
    #[config(default = "ExoScale::Raw")]
    pub exo_target_scale: ExoScale,
    /// Where the backbone takes time order from: `absolute` (the paper, GR-1: a learned
    /// timestep embedding e_t per window position on every observation token, causal attention
    /// over the window's observation tokens) or `relative` (a model option: no e_t, each
    /// timestep's observation tokens attend among themselves only, and the queries' attention
    /// to them carries a learned bias per layer, head and timestep distance — a sliding window
    /// recomputes nothing; needs `pose_window = 1`). docs/model.md, `transformer.rs`.
    #[config(default = "Positions::Absolute")]
    pub positions: Positions,
    /// Loss weights (§4.1.3).
    #[config(default = "LossWeights::new()")]
    pub loss: LossWeights,
}

/// How Exo tokens are scaled where the model reads them (`exo_input_scale`, `exo_target_scale`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExoScale {
    /// The frozen MAE tokens as the cache holds them.
    Raw,
    /// Each of the `exo_dim` values minus its training-split mean, over its standard deviation.
    Standardised,
}

/// Which Exo frames the upper bound reads (`exo_input_window`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExoInputWindow {
    /// DERM's targets: the Exo frames up to t + T̄.
    Future,
    /// The Exo frames up to t.
    Observed,
}

/// Where the backbone takes time order from (`positions`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Positions {
    /// GR-1's learned timestep embedding per window position.
    Absolute,
    /// Frame-local observation tokens and a relative-distance bias on the queries' attention.
    Relative,
}

/// The initial logit of the anchored validity output's copy of the last observed validity
/// (σ(4) ≈ 0.98: a confident copy).
pub const VALIDITY_COPY_LOGIT: f32 = 4.0;

/// Hidden units of the projective validity refinement (`validity_output = "projected"`).
pub const VALIDITY_GEOMETRY_HIDDEN: usize = 32;

/// What the Exo targets are made of (`exo_target`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExoTarget {
    /// The frozen MAE CLS of each Exo frame (`[C_v]`), as the paper.
    Cls,
    /// Every frozen MAE patch token of each Exo frame, flattened (`[N_M·C_v]`).
    Patches,
}

/// What the validity head outputs (`validity_output`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ValidityOutput {
    /// A learned change from each joint's validity at t.
    Anchored,
    /// `Anchored` plus the projective refinement of the forecast joints (`validity.rs`).
    Projected,
    /// `Anchored` plus the validity-history prior fitted on the training split
    /// (`validity_history.rs`).
    History,
    /// The head's logits alone.
    Free,
}

impl ValidityOutput {
    /// Whether the logits are anchored on the validity at t (`anchored`, `projected`).
    pub fn is_anchored(self) -> bool {
        self != ValidityOutput::Free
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

impl Exo2EgoPoseConfig {
    /// Observation tokens per timestep (2N + 4).
    pub fn obs_tokens(&self) -> usize {
        2 * self.num_latents + 4
    }
    /// Ego frame queries (N + 1).
    pub fn ego_queries(&self) -> usize {
        if self.ego_recon { self.num_latents + 1 } else { 0 }
    }
    /// Query tokens per timestep (`T̄ + [1] + [T̄] + [N + 1]`).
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
    /// Whether the model standardises Exo tokens anywhere (and so holds `exo_mean` /
    /// `exo_inv_std`): the upper bound's input with `exo_input_scale = "standardised"`, or DERM's
    /// targets with `exo_target_scale = "standardised"`.
    pub fn standardises_exo(&self) -> bool {
        (self.exo_input && self.exo_input_scale == ExoScale::Standardised)
            || ((self.ver || self.cfer) && self.exo_target_scale == ExoScale::Standardised)
    }
    /// Width of one Exo target (v_exo, and each frame of f_exo): C_v for `cls`, N_M·C_v for
    /// `patches`.
    pub fn exo_dim(&self) -> usize {
        match self.exo_target {
            ExoTarget::Cls => self.vision_dim,
            ExoTarget::Patches => self.mae_patches * self.vision_dim,
        }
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
        if self.validity_output == ValidityOutput::Projected && self.pose_output != PoseOutput::Anchored {
            return err(
                "validity_output = \"projected\" needs pose_output = \"anchored\" (it reads the joints at t)"
                    .into(),
            );
        }
        if self.positions == Positions::Relative && self.pose_window != 1 {
            return err(format!(
                "positions = \"relative\" needs pose_window = 1 (got {}): a longer pose window \
                 reads states before a frame, which change with where the window starts",
                self.pose_window
            ));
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
                .with_pose_window(self.pose_window)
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
            timestep_embed: (self.positions == Positions::Absolute).then(|| query(self.seq_len)),
            backbone: TransformerConfig::new()
                .with_d_model(c)
                .with_n_layer(self.layers)
                .with_n_head(self.heads)
                .with_d_inner(self.mlp_hidden)
                .with_dropout(self.dropout)
                .with_relative_distances(if self.positions == Positions::Relative { self.seq_len } else { 0 })
                .init(device),
            pose_query: query(1),
            pose_query_offsets: Param::from_tensor(Tensor::zeros([self.horizon, c], device)),
            video_query: self.ver.then(|| query(1)),
            frame_queries: self.cfer.then(|| query(self.horizon)),
            ego_queries: self.ego_recon.then(|| query(self.ego_queries())),
            ver_proj: self.ver.then(|| linear_default(c, self.exo_dim(), true, device)),
            cfer_proj: self.cfer.then(|| linear_default(c, self.exo_dim(), true, device)),
            glmm: GlmmConfig::new()
                .with_dim(c)
                .with_exo_dim(self.exo_dim())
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
                .with_zero_init_valid(self.validity_output.is_anchored())
                .init(device),
            anchor_relative: (self.pose_output == PoseOutput::Anchored)
                .then(|| Param::from_tensor(Tensor::zeros([JOINTS, 3], device))),
            anchor_absolute: (self.pose_output == PoseOutput::Anchored)
                .then(|| Param::from_tensor(Tensor::zeros([JOINTS, 3], device))),
            // Zero-initialised: the upper bound starts as the full model and learns what to read.
            exo_input_video: self.exo_input.then(|| linear_zero(self.exo_dim(), c, device)),
            exo_input_frames: self.exo_input.then(|| linear_zero(self.exo_dim(), c, device)),
            // The identity until `fit` sets the training split's moments.
            exo_mean: self
                .standardises_exo()
                .then(|| Param::from_tensor(Tensor::zeros([self.exo_dim()], device)).set_require_grad(false)),
            exo_inv_std: self
                .standardises_exo()
                .then(|| Param::from_tensor(Tensor::ones([self.exo_dim()], device)).set_require_grad(false)),
            validity_copy: self
                .validity_output
                .is_anchored()
                .then(|| Param::from_tensor(Tensor::full([self.horizon], VALIDITY_COPY_LOGIT, device))),
            validity_geometry: (self.validity_output == ValidityOutput::Projected)
                .then(|| crate::validity::ProjectiveValidity::new(VALIDITY_GEOMETRY_HIDDEN, device)),
            // Empty until `fit`: every code −1, every offset 0 (the plain copy).
            validity_prior_codes: (self.validity_output == ValidityOutput::History).then(|| {
                Param::initialized(
                    burn::module::ParamId::new(),
                    Tensor::<1, Int>::full([self.validity_prior_size], -1, device),
                )
            }),
            validity_prior: (self.validity_output == ValidityOutput::History).then(|| {
                Param::from_tensor(Tensor::zeros([self.validity_prior_size + 1, self.horizon], device))
                    .set_require_grad(false)
            }),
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
    /// Learned timestep embedding e_t `[L, C]` (observation tokens only; absent with relative
    /// positions, whose bias is the backbone's `rel_bias`).
    pub timestep_embed: Option<Param<Tensor<2>>>,
    /// The multimodal transformer 𝒯 (eq. 9), GR-1's GPT-2 (the field keeps the checkpoint name
    /// `backbone`).
    pub backbone: Transformer,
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
    /// Exo upper bound: v_exo → a bias of every pose query (`exo_input`).
    pub exo_input_video: Option<Linear>,
    /// Exo upper bound: f_exo of step k → a bias of pose query k (`exo_input`).
    pub exo_input_frames: Option<Linear>,
    /// The training split's mean `[exo_dim]` of every Exo token value (fixed, set by `fit` from
    /// `TrainStats::exo_moments`; zeros before), when the model standardises Exo tokens
    /// ([`Exo2EgoPoseConfig::standardises_exo`]).
    pub exo_mean: Option<Param<Tensor<1>>>,
    /// The reciprocal of the training split's standard deviation `[exo_dim]` (fixed, as
    /// `exo_mean`; ones before).
    pub exo_inv_std: Option<Param<Tensor<1>>>,
    /// Anchored validity: the confidence `[T̄]` (logit) with which step k copies each joint's
    /// validity at t (init [`VALIDITY_COPY_LOGIT`]).
    pub validity_copy: Option<Param<Tensor<1>>>,
    /// Projected validity: the refinement of each forecast joint's logit (`validity.rs`).
    pub validity_geometry: Option<crate::validity::ProjectiveValidity>,
    /// Validity-history prior: the history codes that have an offset, ascending, then −1
    /// (`[validity_prior_size]`; fixed, set by `fit`).
    pub validity_prior_codes: Option<Param<Tensor<1, Int>>>,
    /// Their logit offsets `[validity_prior_size + 1, T̄]`, row i for code i of
    /// `validity_prior_codes`, the last row zeros for a code without one (fixed, set by `fit`).
    pub validity_prior: Option<Param<Tensor<2>>>,
    /// The config the model was built from.
    #[module(skip)]
    pub config: Exo2EgoPoseConfig,
}

/// Trainable parameters per component (`model-info`). Grouping: `text_proj` = the language
/// Linear; `pose_encoder` = E_P + its token Linear; `perceivers` = both resamplers + the four
/// visual token Linears; `backbone` = GPT-2 + timestep embedding; `queries` = all query
/// embeddings; `gmm`/`lmm` = the modules (in the transformer variant, its global / local layer);
/// `ver`/`cfer` = the projection layers only (Table 4; their query embeddings are in `queries`);
/// `ego_decoder`; `heads` = the pose head (and the anchored output's two fallback templates, the
/// validity copy and the projective validity refinement).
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
            backbone: self.backbone.num_params() + opt(&self.timestep_embed),
            queries: self.pose_query.num_params()
                + self.pose_query_offsets.num_params()
                + opt(&self.video_query)
                + opt(&self.frame_queries)
                + opt(&self.ego_queries)
                + self.exo_input_video.num_params()
                + self.exo_input_frames.num_params(),
            gmm: glmm.gmm.num_params() + glmm.global_layer.num_params(),
            lmm: glmm.lmm.num_params() + glmm.local_layer.num_params(),
            ver: self.ver_proj.num_params(),
            cfer: self.cfer_proj.num_params(),
            ego_decoder: self.ego_decoder.num_params(),
            heads: self.pose_head.num_params()
                + opt(&self.anchor_relative)
                + opt(&self.anchor_absolute)
                + self.validity_copy.as_ref().map_or(0, |p| p.num_params())
                + self.validity_geometry.num_params(),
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
        // Every parameter but the fixed Exo moments and validity prior.
        let fixed = self.exo_mean.as_ref().map_or(0, |p| p.num_params())
            + self.exo_inv_std.as_ref().map_or(0, |p| p.num_params())
            + self.validity_prior_codes.as_ref().map_or(0, |p| p.num_params())
            + self.validity_prior.as_ref().map_or(0, |p| p.num_params());
        debug_assert_eq!(c.total_trainable, self.num_params() - fixed);
        c
    }
}

impl Forecaster for Exo2EgoPose {
    fn name(&self) -> &str {
        <Exo2EgoPoseConfig as crate::MethodConfig>::NAME
    }

    /// # Shapes
    /// see [`Inputs`] and [`ForecastOutput`]
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.tokens(inputs)?;
        self.run_tokens(inputs, obs, q, aux, |f| f)
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        self.check_inputs(&batch.inputs)?;
        crate::losses::exo2egopose_loss(self.config(), &self.loss_targets(batch), out)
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
                exo_target: self.exo_target,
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

    /// Calibrates the anchored validity's copy on the training split: `a_k` starts at the
    /// log-odds of "the validity at t + k equals that at t" (`TrainStats::validity_kept`, clamped
    /// to [0.5, 0.999]), so training starts at the repeat-last-validity forecast with the
    /// confidence that forecast deserves k steps ahead, and learns only where to change it.
    fn fit(mut self, stats: &crate::TrainStats) -> Self {
        let h = self.config.horizon;
        if let Some(copy) = &self.validity_copy
            && stats.validity_kept.len() == h
        {
            let device = copy.val().device();
            let logits: Vec<f32> = stats
                .validity_kept
                .iter()
                .map(|&p| {
                    let p = p.clamp(0.5, 0.999);
                    (p / (1.0 - p)).ln() as f32
                })
                .collect();
            let t = Tensor::<1>::from_data(burn::tensor::TensorData::new(logits, [h]), &device);
            // A new trainable parameter (`Param::map` would keep the fresh tensor's inactive
            // state, and the copy would then not train).
            self.validity_copy = Some(Param::from_tensor(t));
        }
        if let (Some(prior), Some(hist)) = (&self.validity_prior, &stats.validity_history)
            && hist.horizon == h
        {
            let device = prior.val().device();
            let copy: Vec<f32> = self.validity_copy.as_ref().map_or_else(Vec::new, |c| {
                c.val().into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 after convert")
            });
            let n = self.config.validity_prior_size;
            let (codes, mut offsets) = hist.table(n, &copy);
            let mut codes: Vec<i64> = codes.into_iter().map(i64::from).collect();
            codes.resize(n, -1);
            offsets.resize((n + 1) * h, 0.0);
            self.validity_prior_codes = Some(Param::initialized(
                burn::module::ParamId::new(),
                Tensor::<1, Int>::from_data(burn::tensor::TensorData::new(codes, [n]), &device),
            ));
            self.validity_prior = Some(
                Param::from_tensor(Tensor::<2>::from_data(
                    burn::tensor::TensorData::new(offsets, [n + 1, h]),
                    &device,
                ))
                .set_require_grad(false),
            );
        }
        if let (Some(mean), Some(_), Some(m)) = (&self.exo_mean, &self.exo_inv_std, &stats.exo_moments)
            && m.mean.len() == self.config.exo_dim()
            && m.std.len() == m.mean.len()
        {
            let device = mean.val().device();
            let e = m.mean.len();
            let fixed = |v: Vec<f32>| {
                Param::from_tensor(Tensor::<1>::from_data(burn::tensor::TensorData::new(v, [e]), &device))
                    .set_require_grad(false)
            };
            self.exo_mean = Some(fixed(m.mean.clone()));
            self.exo_inv_std = Some(fixed(m.std.iter().map(|s| 1.0 / s).collect()));
        }
        self
    }
}

impl Exo2EgoPose {
    /// Exo tokens `[.., exo_dim]` standardised with the training split's moments (`exo_mean`,
    /// `exo_inv_std`); unchanged when the model holds none.
    pub fn standardise_exo<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        match (&self.exo_mean, &self.exo_inv_std) {
            (Some(mean), Some(inv)) => {
                let e = self.config.exo_dim();
                let mut shape = [1; D];
                shape[D - 1] = e;
                (x - mean.val().reshape(shape)) * inv.val().reshape(shape)
            }
            _ => x,
        }
    }

    /// The targets of `batch` as the losses read them: DERM's v_exo / f_exo standardised when
    /// `exo_target_scale = "standardised"`, else `batch` itself.
    fn loss_targets<'a>(&self, batch: &'a Batch) -> std::borrow::Cow<'a, Batch> {
        if self.config.exo_target_scale != ExoScale::Standardised || !(self.config.ver || self.config.cfer) {
            return std::borrow::Cow::Borrowed(batch);
        }
        let mut b = batch.clone();
        b.targets.exo_video = self.standardise_exo(b.targets.exo_video);
        b.targets.exo_frames = self.standardise_exo(b.targets.exo_frames);
        std::borrow::Cow::Owned(b)
    }
}

/// Builds `cfg` on the CPU (flex) device and counts its parameters per component.
pub fn count_params(cfg: &Exo2EgoPoseConfig) -> Result<ParamCounts, ModelError> {
    Ok(cfg.init(&Device::flex())?.param_counts())
}

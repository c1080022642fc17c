//! The model's presets (docs/design.md §7): [`Exo2EgoPoseConfig::paper`] (§4.1.3),
//! [`Exo2EgoPoseConfig::tiny`] (minutes on two CPU cores), one function per row of Table 2 (the
//! ablations), and [`Exo2EgoPoseConfig::preset`], which finds any of them by name.

use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPoseConfig, ExoTarget, Positions};
use crate::glmm::GlmmKind;
use crate::losses::LossWeights;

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
    "paper-exo-input",
    "paper-relative",
];

/// λ_va of the `tiny` preset (the paper's is 1): with λ_P = 3e3 the pose term is two orders of
/// magnitude above the validity BCE, so at λ_va = 1 the shared features carry almost nothing
/// about where joints enter or leave the annotation (docs/model.md, measured on the demo).
pub const TINY_VALIDITY_WEIGHT: f64 = 100.0;

impl Exo2EgoPoseConfig {
    /// The paper's model (Table 2 row 1: GMM, LMM, VER, CFER).
    pub fn paper() -> Self {
        Self::new()
    }

    /// Two-CPU-core preset (docs/design.md §7–8): width 64, 2 layers, 4 heads, 4 latents (12
    /// observation tokens per timestep), 64-wide vision features with 16 patches per encoder
    /// (64 px frames, 16 px patches), 64 px ego frames (16 patches of 16·16·3); the Exo targets are
    /// the exo frames' MAE patch tokens (`exo_target = "patches"`, docs/model.md).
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
            .with_exo_target(ExoTarget::Patches)
            .with_loss(LossWeights { validity: TINY_VALIDITY_WEIGHT, ..LossWeights::new() })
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

    /// The Exo upper bound (a diagnostic beside Table 2): the full model that also receives the
    /// Exo targets as inputs at training and test time (`exo_input`).
    pub fn exo_upper_bound(self) -> Self {
        self.with_exo_input(true)
    }

    /// The full model with relative positions (a model option, not the paper's): no timestep
    /// embedding, frame-local observation tokens, a relative-distance bias on the queries'
    /// attention and a one-state pose window, so a streamed window slides without recomputing
    /// (`positions = "relative"`, docs/model.md).
    pub fn relative_positions(self) -> Self {
        self.with_positions(Positions::Relative).with_pose_window(1)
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
            Some("exo-input") => base.exo_upper_bound(),
            Some("relative") => base.relative_positions(),
            Some(_) => {
                return Err(ModelError::InvalidConfig(format!(
                    "unknown preset `{name}` (known: {PRESETS:?})"
                )));
            }
        })
    }
}

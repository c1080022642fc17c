//! The Exo2EgoPose model (ACM MM 2026, §3) and the shared forecasting interface.
//!
//! - [`forecaster`]: the typed batch ([`Inputs`], [`Targets`], [`Batch`]), the typed output
//!   ([`ForecastOutput`]) and the [`Forecaster`] trait every method implements.
//! - [`exo2egopose`]: the full model and its config ([`Exo2EgoPoseConfig`]); [`presets`]:
//!   `paper()`, `tiny()` and one function per Table 2 row.
//! - Blocks, one file per paper block: [`backbone`] (the GR-1-style backbone every method shares:
//!   tokens, queries, heads), [`pose_encoder`] (E_P, HandFormer, eq. 5), [`perceiver`] (PR,
//!   eqs. 7–8), [`transformer`] (𝒯, GR-1's GPT-2, eq. 9), [`derm`] (VER, CFER and the ego
//!   decoder, §3.3), [`amu`] and [`glmm`] (GMM + LMM, §3.4), [`pose_head`], [`anchor`] (the
//!   anchored output), [`validity`] (the projective validity refinement), [`validity_history`]
//!   (the validity-history prior), [`losses`] (eqs. 13–15, 23).
//! - [`methods`]: every comparison method of Table 1, one file each, and the method registry.
//! - [`checkpoint`]: safetensors save/load with PyTorch-style names.
//!
//! `docs/model.md` documents every choice made where the paper is silent.

pub mod amu;
pub mod anchor;
pub mod backbone;
pub mod batch;
pub mod checkpoint;
pub mod derm;
pub mod error;
pub mod exo2egopose;
pub mod forecaster;
pub mod glmm;
pub mod layers;
pub mod losses;
pub mod methods;
pub mod perceiver;
pub mod pose_encoder;
pub mod pose_head;
pub mod presets;
pub mod sharded;
pub mod streaming;
pub mod transformer;
pub mod validity;
pub mod validity_history;

pub use error::ModelError;
pub use exo2egopose::{
    Exo2EgoPose, Exo2EgoPoseConfig, ExoInputWindow, ExoScale, ExoTarget, GlmmKind, ParamCounts, PoseOutput,
    Positions, VALIDITY_COPY_LOGIT, VALIDITY_GEOMETRY_HIDDEN, ValidityOutput,
};
pub use forecaster::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, Privileged, Targets};
pub use losses::{LossReport, LossValues};
pub use methods::{DataNeeds, ExoMoments, FeatureDims, Method, MethodConfig, TrainStats};

/// Number of hand joints (right 0–20, left 21–41; docs/design.md §2).
pub const JOINTS: usize = 42;
/// Joints per hand.
pub const HAND_JOINTS: usize = 21;

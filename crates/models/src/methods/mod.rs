//! Every forecasting method, one file each, behind one interface (docs/design.md §5).
//!
//! - [`Exo2EgoPose`](crate::Exo2EgoPose) (`exo2egopose.rs`): the paper's model;
//! - the comparison methods of Table 1 on the shared backbone ([`shared`]): [`usst`], [`gcbc`],
//!   [`mcil`], [`hulc`], [`gr1`], [`ar_vrm`] (docs/methods.md);
//! - [`constant_pose`], [`constant_velocity`], [`random`]: the parameterless sanity baselines and
//!   random forecasting of Table 1;
//! - [`registry`]: the one list of every method (name, config type, labels, Table 1 row) that
//!   the CLI and the tables read.
//!
//! A method is a burn [`Module`] that implements [`Forecaster`] (forward and its own loss) and
//! [`Method`] (its config type and, optionally, statistics it fits from the training split before
//! the first step). A [`MethodConfig`] builds the method and says what the data loader must
//! provide ([`DataNeeds`]). The trainer and the evaluator in `train` are generic over
//! [`MethodConfig`]: burn's optimiser step takes the module by value and returns it
//! (`ModuleOptimizer::step<M: Module>`), and `Module` is `Clone` and not object-safe, so a training
//! loop over `dyn Forecaster` is not possible; evaluation, which only calls `forward`, takes a
//! `&dyn Forecaster`.

/// Defines a parameterless baseline whose config is only a window length and a horizon: the
/// method struct (fields `horizon`, `config`), the config struct, its [`MethodConfig`] (presets
/// `paper` and `tiny`, no features), `new(horizon)`, the [`Method`] impl and its [`Forecaster`]
/// impl: validity logits ±10 from the observed validity and [`baseline_loss`]. The method's file
/// adds the forecast itself, `fn forecast_poses(&self, inputs, [batch, time, horizon, joints]) ->
/// Result<Tensor<5>, ModelError>`.
macro_rules! lengths_only_method {
    ($(#[$doc:meta])* $method:ident, $config:ident, $name:literal) => {
        $(#[$doc])*
        #[derive(burn::module::Module, Debug)]
        pub struct $method {
            /// Forecast horizon T̄.
            pub horizon: usize,
            /// The config.
            #[module(skip)]
            pub config: $config,
        }

        #[doc = concat!("Config of [`", stringify!($method), "`]: window length and horizon.")]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
        pub struct $config {
            /// Window length and horizon.
            #[serde(flatten)]
            pub lengths: $crate::methods::Lengths,
        }

        impl $crate::MethodConfig for $config {
            type Method = $method;
            const NAME: &'static str = $name;
            fn preset(name: &str) -> Result<Self, $crate::ModelError> {
                $crate::methods::baseline_preset(name, Self::NAME)?;
                Ok(Self::default())
            }
            fn validate(&self) -> Result<(), $crate::ModelError> {
                $crate::methods::check_lengths(self.lengths.seq_len, self.lengths.horizon)
            }
            fn init(&self, _device: &burn::tensor::Device) -> Result<$method, $crate::ModelError> {
                $crate::MethodConfig::validate(self)?;
                Ok($method { horizon: self.lengths.horizon, config: *self })
            }
            fn data_needs(&self) -> $crate::DataNeeds {
                $crate::DataNeeds {
                    seq_len: self.lengths.seq_len,
                    horizon: self.lengths.horizon,
                    features: None,
                    exo_bank: None,
                }
            }
        }

        impl $method {
            /// The method for horizon `horizon` (window 10).
            pub fn new(horizon: usize) -> Self {
                let lengths = $crate::methods::Lengths { horizon, ..$crate::methods::Lengths::default() };
                $method { horizon, config: $config { lengths } }
            }
        }

        impl $crate::Method for $method {
            type Config = $config;
            fn config(&self) -> &$config {
                &self.config
            }
        }

        impl $crate::Forecaster for $method {
            fn name(&self) -> &str {
                $name
            }

            /// # Shapes
            /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
            fn forward(
                &self,
                inputs: &$crate::Inputs,
                _aux: bool,
            ) -> Result<$crate::ForecastOutput, $crate::ModelError> {
                let [b, l, j, _] = $crate::methods::check_pose(inputs)?;
                let h = self.horizon;
                Ok($crate::ForecastOutput {
                    pose: self.forecast_poses(inputs, [b, l, h, j])?,
                    validity_logits: $crate::methods::observed_validity_logits(inputs, h),
                    aux: $crate::AuxOutput::default(),
                })
            }

            fn loss(
                &self,
                batch: &$crate::Batch,
                out: &$crate::ForecastOutput,
            ) -> Result<$crate::LossReport, $crate::ModelError> {
                $crate::methods::baseline_loss(batch, out)
            }
        }
    };
}

pub mod ar_vrm;
pub mod constant_pose;
pub mod constant_velocity;
pub mod gcbc;
pub mod gr1;
pub mod hulc;
pub mod mcil;
pub mod random;
pub mod registry;
pub mod shared;
pub mod usst;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::ModelError;
use crate::{Forecaster, Inputs, JOINTS};

pub use ar_vrm::{ArVrm, ArVrmConfig};
pub use constant_pose::{ConstantPose, ConstantPoseConfig};
pub use constant_velocity::{ConstantVelocity, ConstantVelocityConfig};
pub use gcbc::{Gcbc, GcbcConfig};
pub use gr1::{Gr1, Gr1Config};
pub use hulc::{Hulc, HulcConfig};
pub use mcil::{Mcil, McilConfig};
pub use random::{RandomUniform, RandomUniformConfig};
pub use registry::{METHODS, MethodInfo, REGISTRY, info, label};
pub use shared::TestPlan;
pub use usst::{Usst, UsstConfig};

/// The frozen-feature sizes a method reads (the feature cache must match them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeatureDims {
    /// CLIP text embedding width.
    pub text_dim: usize,
    /// Visual feature width (MAE and DINOv2).
    pub vision_dim: usize,
    /// MAE tokens per frame (CLS + patches).
    pub mae_tokens: usize,
    /// DINOv2 tokens per frame (CLS + patches).
    pub dino_tokens: usize,
    /// Ego-frame patches per side (the L_E target).
    pub ego_grid: usize,
    /// Ego-frame patch size, pixels.
    pub ego_patch: usize,
    /// What the Exo targets are made of.
    pub exo_target: crate::ExoTarget,
}

impl FeatureDims {
    /// Width of one Exo target: `vision_dim` for the CLS, `(mae_tokens − 1)·vision_dim` for the
    /// patch tokens.
    pub fn exo_dim(&self) -> usize {
        match self.exo_target {
            crate::ExoTarget::Cls => self.vision_dim,
            crate::ExoTarget::Patches => (self.mae_tokens - 1) * self.vision_dim,
        }
    }
}

/// What the data loader must provide for a method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DataNeeds {
    /// Window length L (docs/design.md §3).
    pub seq_len: usize,
    /// Forecast horizon T̄.
    pub horizon: usize,
    /// Frozen features and ego pixels, or `None` for methods that read poses only (the loader
    /// then needs no feature cache and fills the feature inputs with one zero per entry).
    pub features: Option<FeatureDims>,
    /// Entries of the retrieval bank of the training split the method fits ([`ExoBank`];
    /// AR-VRM), or `None`.
    pub exo_bank: Option<usize>,
}

/// Statistics of the training split a method may fit before training (`Method::fit`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrainStats {
    /// Per-axis minimum of every valid joint of the split, metres (0 when there is none).
    pub joints_min_m: [f32; 3],
    /// Per-axis maximum of every valid joint of the split, metres (0 when there is none).
    pub joints_max_m: [f32; 3],
    /// Number of valid joints the range is taken over.
    pub valid_joints: u64,
    /// The retrieval bank, when the method asks for one ([`DataNeeds::exo_bank`]).
    pub exo_bank: Option<ExoBank>,
    /// For k = 1..=T̄: the share of the split's (frame t, joint) pairs with a frame t + k in the
    /// episode whose validity at t + k equals that at t (what "each joint keeps its last observed
    /// validity" gets right k steps ahead); empty when not computed. The anchored validity
    /// output starts its copy confidence at these log-odds.
    pub validity_kept: Vec<f64>,
    /// Per-value mean and standard deviation of the split's Exo targets (every frame of the
    /// first exo view, `exo_dim` values each); `None` when the split has none. The models that
    /// standardise Exo tokens (`exo_input_scale`, `exo_target_scale`) take them from here.
    pub exo_moments: Option<ExoMoments>,
    /// Per validity-history key and step, the split's cases and how many were valid k steps
    /// later (`validity_history::ValidityHistory`); `None` when not computed. The
    /// validity-history prior (`validity_output = "history"`) is fitted from it.
    pub validity_history: Option<crate::validity_history::ValidityHistory>,
}

/// Per-value moments of Exo target rows ([`TrainStats::exo_moments`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExoMoments {
    /// Frames the moments are taken over.
    pub frames: u64,
    /// Mean of each value `[exo_dim]`.
    pub mean: Vec<f32>,
    /// Standard deviation of each value `[exo_dim]` (population), floored at 1 % of the root
    /// mean square over the values, so a value that never changes in training stays near 0 when
    /// standardised instead of being magnified.
    pub std: Vec<f32>,
}

impl ExoMoments {
    /// The moments of `rows`, each a slice of flattened `[frames, dim]` rows; `None` when there
    /// are no rows or `dim` is 0.
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a [f32]>, dim: usize) -> Option<ExoMoments> {
        if dim == 0 {
            return None;
        }
        let mut sum = vec![0f64; dim];
        let mut sq = vec![0f64; dim];
        let mut n = 0u64;
        for r in rows {
            for row in r.chunks_exact(dim) {
                n += 1;
                for ((s, q), &v) in sum.iter_mut().zip(sq.iter_mut()).zip(row) {
                    *s += f64::from(v);
                    *q += f64::from(v) * f64::from(v);
                }
            }
        }
        if n == 0 {
            return None;
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let var: Vec<f64> = sq.iter().zip(&mean).map(|(q, m)| (q / n as f64 - m * m).max(0.0)).collect();
        let rms = (var.iter().sum::<f64>() / dim as f64).sqrt();
        let floor = (0.01 * rms).max(1e-6);
        Some(ExoMoments {
            frames: n,
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var.iter().map(|v| v.sqrt().max(floor) as f32).collect(),
        })
    }
}

/// A retrieval bank of the training split (AR-VRM's memory, docs/methods.md): for evenly spaced
/// (episode, frame t) pairs, the keys a test window can compute — the mean ego MAE CLS over the
/// last L frames up to t and the CLIP embedding of the instruction active at t — and as value
/// the paired exo view's MAE CLS of the frames aligned to t+1 … t+T̄ (the frame-level exo
/// targets of DERM). Host arrays, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExoBank {
    /// Entries.
    pub entries: usize,
    /// Visual keys `[entries, vision_dim]`.
    pub vision_keys: Vec<f32>,
    /// Language keys `[entries, text_dim]` (zeros where no instruction is active).
    pub text_keys: Vec<f32>,
    /// Values `[entries, horizon, vision_dim]` (zeros where masked).
    pub values: Vec<f32>,
    /// 1 where a value exists (the future frame is in the episode): `[entries, horizon]`.
    pub value_mask: Vec<f32>,
    /// [`episode_key`] of each entry's episode.
    pub episodes: Vec<u64>,
}

/// The key of an episode in [`ExoBank::episodes`] and [`Inputs::episodes`]: the FNV-1a hash of its
/// id, shifted to 31 bits so that it is exact in every integer tensor type.
pub fn episode_key(id: &str) -> u64 {
    util::rng::fnv1a(id.as_bytes()) >> 33
}

impl TrainStats {
    /// The statistics of poses in millimetres (`(pose, validity)` per frame).
    pub fn from_poses<'a>(
        frames: impl IntoIterator<Item = (&'a [[f32; 3]; JOINTS], &'a [bool; JOINTS])>,
    ) -> Self {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut n = 0u64;
        for (p, v) in frames {
            for j in 0..JOINTS {
                if v[j] {
                    n += 1;
                    for c in 0..3 {
                        lo[c] = lo[c].min(p[j][c] / 1000.0);
                        hi[c] = hi[c].max(p[j][c] / 1000.0);
                    }
                }
            }
        }
        if n == 0 {
            (lo, hi) = ([0.0; 3], [0.0; 3]);
        }
        TrainStats {
            joints_min_m: lo,
            joints_max_m: hi,
            valid_joints: n,
            exo_bank: None,
            validity_kept: vec![],
            exo_moments: None,
            validity_history: None,
        }
    }

    /// [`TrainStats::validity_kept`] of episodes given by their per-frame validity, for
    /// k = 1..=`horizon`.
    pub fn validity_kept<'a>(
        episodes: impl IntoIterator<Item = &'a [[bool; JOINTS]]>,
        horizon: usize,
    ) -> Vec<f64> {
        let mut same = vec![0u64; horizon];
        let mut all = vec![0u64; horizon];
        for valid in episodes {
            for k in 1..=horizon {
                for t in 0..valid.len().saturating_sub(k) {
                    all[k - 1] += JOINTS as u64;
                    same[k - 1] += (0..JOINTS).filter(|&j| valid[t][j] == valid[t + k][j]).count() as u64;
                }
            }
        }
        same.iter().zip(&all).map(|(&s, &a)| if a == 0 { 0.5 } else { s as f64 / a as f64 }).collect()
    }
}

/// The config of a method: serialised as the `[model]` section of an experiment config.
pub trait MethodConfig:
    Serialize + DeserializeOwned + Clone + std::fmt::Debug + PartialEq + Send + Sync + 'static
{
    /// The method it builds.
    type Method: Method<Config = Self>;
    /// The method's name (logs, run metadata, forecast files; one of [`METHODS`]).
    const NAME: &'static str;
    /// The config of a preset (`paper`, `tiny`, and method-specific rows such as `tiny-no-gmm`).
    fn preset(name: &str) -> Result<Self, ModelError>;
    /// Checks the cross-field constraints.
    fn validate(&self) -> Result<(), ModelError>;
    /// Builds the method with fresh parameters on `device` (seed the device first for a
    /// reproducible initialisation).
    fn init(&self, device: &Device) -> Result<Self::Method, ModelError>;
    /// What the data loader must provide.
    fn data_needs(&self) -> DataNeeds;
}

/// A trainable (or fittable) forecasting method.
pub trait Method: Forecaster + Module + burn::module::ModuleDisplay + Sized + 'static {
    /// Its config.
    type Config: MethodConfig<Method = Self>;
    /// The config it was built from.
    fn config(&self) -> &Self::Config;
    /// Fits statistics of the training split, once, before the first step of a new run
    /// (default: nothing). Fitted values are part of the module, so checkpoints keep them.
    fn fit(self, _stats: &TrainStats) -> Self {
        self
    }
}

/// The dims `[batch, time, 42, 3]` of `inputs.pose`, or a shape error (shared by the
/// parameterless baselines).
pub fn check_pose(inputs: &Inputs) -> Result<[usize; 4], ModelError> {
    let [b, l, j, c] = inputs.pose.dims();
    if j != JOINTS || c != 3 {
        return Err(ModelError::Shape {
            name: "pose",
            got: vec![b, l, j, c],
            expected: vec![b, l, JOINTS, 3],
        });
    }
    Ok([b, l, j, c])
}

/// Validity logits ±10 from the observed validity, repeated over `horizon` steps.
///
/// # Shapes
/// - inputs.pose_valid `[batch, time, 42]` → `[batch, time, horizon, 42]`
pub fn observed_validity_logits(inputs: &Inputs, horizon: usize) -> Tensor<4> {
    let [b, l, j] = inputs.pose_valid.dims();
    inputs
        .pose_valid
        .clone()
        .mul_scalar(20.0)
        .sub_scalar(10.0)
        .reshape([b, l, 1, j])
        .expand([b, l, horizon, j])
}

/// The `paper` / `tiny` preset names every baseline accepts (both: window 10, horizon 10).
pub(crate) fn baseline_preset(name: &str, method: &str) -> Result<(), ModelError> {
    match name {
        "paper" | "tiny" => Ok(()),
        _ => Err(ModelError::InvalidConfig(format!(
            "{method} has the presets `paper` and `tiny`, not `{name}`"
        ))),
    }
}

/// Checks window and horizon of a baseline config.
pub(crate) fn check_lengths(seq_len: usize, horizon: usize) -> Result<(), ModelError> {
    if seq_len == 0 || horizon == 0 {
        return Err(ModelError::InvalidConfig("seq_len and horizon must be > 0".into()));
    }
    Ok(())
}

/// The loss of the parameterless baselines: L_P (SmoothL1, β = 1 m, over valid joints of real
/// timesteps) plus L_va (BCE over every existing future step), each weight 1; it has no gradient
/// and is logged so that their rows compare with the trained methods' loss curves.
pub fn baseline_loss(
    batch: &crate::Batch,
    out: &crate::ForecastOutput,
) -> Result<crate::LossReport, ModelError> {
    use crate::losses::{pose_loss, validity_loss};
    let (x, y) = (&batch.inputs, &batch.targets);
    let step = x.step_mask.clone();
    let pose = pose_loss(out.pose.clone(), y.future_pose.clone(), y.future_valid.clone(), step.clone(), 1.0);
    let validity =
        validity_loss(out.validity_logits.clone(), y.future_valid.clone(), y.future_mask.clone(), step);
    let zero = pose.zeros_like();
    Ok(crate::LossReport {
        total: pose.clone() + validity.clone(),
        pose,
        validity,
        video: zero.clone(),
        frame: zero.clone(),
        ego: zero.clone(),
        method: zero,
    })
}

/// Window length and horizon of a baseline (`[model]` of its experiment config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Lengths {
    /// Window length L.
    pub seq_len: usize,
    /// Forecast horizon T̄.
    pub horizon: usize,
}

impl Default for Lengths {
    /// The paper's L = T̄ = 10.
    fn default() -> Self {
        Lengths { seq_len: 10, horizon: 10 }
    }
}

//! The interface every forecasting method implements (docs/design.md §5): a typed batch in, a typed
//! output out, and the method's own loss. Exo2EgoPose, the Table 1 baselines and the parameterless
//! sanity baselines (constant pose / velocity) all implement [`Forecaster`]; the trainer and the
//! evaluator only see this trait.
//!
//! Units and frames (docs/design.md §2–3): poses in metres, each in the ego camera of its own frame;
//! forecasts at window position t are for frames t+1..t+T̄, each in that future frame's camera.

use burn::tensor::Tensor;

use crate::error::ModelError;
use crate::losses::LossReport;

/// Model inputs of a batch of windows (L timesteps each; right-padded, see `step_mask`).
#[derive(Debug, Clone)]
pub struct Inputs {
    /// CLIP text embedding of the instruction active at each timestep's own frame (zeros where
    /// none is): `[batch, time, text_dim]`.
    pub text: Tensor<3>,
    /// Frozen MAE tokens per frame (CLS first, then patches): `[batch, time, 1 + mae_patches, vision_dim]`.
    pub mae: Tensor<4>,
    /// Frozen DINOv2 tokens per frame (CLS first): `[batch, time, 1 + dino_patches, vision_dim]`.
    pub dino: Tensor<4>,
    /// Observed two-hand pose per timestep (metres, own ego camera): `[batch, time, joints=42, xyz=3]`.
    pub pose: Tensor<4>,
    /// Validity of each observed joint (0/1): `[batch, time, joints=42]`.
    pub pose_valid: Tensor<3>,
    /// 1 for a real timestep, 0 for right padding: `[batch, time]`.
    pub step_mask: Tensor<2>,
    /// `methods::episode_key` of each window's episode id, or empty when not known. Retrieval methods (AR-VRM) use it to leave a window's own episode out of the
    /// memory they retrieve from.
    pub episodes: Vec<u64>,
    /// The batch's Exo targets given as inputs, for the Exo upper bound (`exo_input`) only; the
    /// data loader fills it whenever it has the targets, every other model ignores it.
    pub privileged: Option<Privileged>,
}

/// Privileged Exo information: the Exo targets of [`Targets`] as inputs (the diagnostic Exo upper
/// bound, `Exo2EgoPoseConfig::exo_input`, docs/model.md).
#[derive(Debug, Clone)]
pub struct Privileged {
    /// As `Targets::exo_video`: `[batch, time, exo_dim]`.
    pub exo_video: Tensor<3>,
    /// As `Targets::exo_video_mask`: `[batch, time]`.
    pub exo_video_mask: Tensor<2>,
    /// As `Targets::exo_frames`: `[batch, time, horizon, exo_dim]`.
    pub exo_frames: Tensor<4>,
    /// As `Targets::exo_frames_mask`: `[batch, time, horizon]`.
    pub exo_frames_mask: Tensor<3>,
}

impl Privileged {
    /// The Exo targets of `t` as privileged inputs.
    pub fn of(t: &Targets) -> Self {
        Privileged {
            exo_video: t.exo_video.clone(),
            exo_video_mask: t.exo_video_mask.clone(),
            exo_frames: t.exo_frames.clone(),
            exo_frames_mask: t.exo_frames_mask.clone(),
        }
    }
}

impl Inputs {
    /// Timestep `t` of window `b` as a one-window, one-timestep input (what a stream takes per
    /// frame, `streaming::Stream::push`).
    ///
    /// # Shapes
    /// - output: every field `[1, 1, ...]`
    pub fn frame(&self, b: usize, t: usize) -> Inputs {
        Inputs {
            text: self.text.clone().narrow(0, b, 1).narrow(1, t, 1),
            mae: self.mae.clone().narrow(0, b, 1).narrow(1, t, 1),
            dino: self.dino.clone().narrow(0, b, 1).narrow(1, t, 1),
            pose: self.pose.clone().narrow(0, b, 1).narrow(1, t, 1),
            pose_valid: self.pose_valid.clone().narrow(0, b, 1).narrow(1, t, 1),
            step_mask: self.step_mask.clone().narrow(0, b, 1).narrow(1, t, 1),
            episodes: self.episodes.get(b).map(|e| vec![*e]).unwrap_or_default(),
            privileged: None,
        }
    }
}

/// Training targets of a batch.
#[derive(Debug, Clone)]
pub struct Targets {
    /// Future poses for every window position t, frames t+1..t+T̄: `[batch, time, horizon, 42, 3]`.
    pub future_pose: Tensor<5>,
    /// Validity of each future joint (0 also where the future frame is past the episode end):
    /// `[batch, time, horizon, 42]`.
    pub future_valid: Tensor<4>,
    /// 1 where future frame t+k exists in the episode: `[batch, time, horizon]`.
    pub future_mask: Tensor<3>,
    /// Video-level Exo target v_exo (mean frozen MAE CLS of the Exo clip [t−T'+1, t+T̄], eq. 11):
    /// `[batch, time, vision_dim]`.
    pub exo_video: Tensor<3>,
    /// 1 where `exo_video` exists (paired Exo video available): `[batch, time]`.
    pub exo_video_mask: Tensor<2>,
    /// Frame-level Exo targets f_exo (MAE CLS of the Exo frames aligned to t+1..t+T̄):
    /// `[batch, time, horizon, vision_dim]`.
    pub exo_frames: Tensor<4>,
    /// 1 where an Exo frame target exists: `[batch, time, horizon]`.
    pub exo_frames_mask: Tensor<3>,
    /// Raw pixels of each window frame as patches (row, col, channel within a patch, MAE order):
    /// `[batch, time, patches, patch·patch·3]`. The loss compares the prediction at t with the
    /// frame at t+3 of the same window.
    pub ego_patches: Tensor<4>,
}

/// Inputs and targets.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Inputs.
    pub inputs: Inputs,
    /// Targets.
    pub targets: Targets,
}

/// Auxiliary (training) outputs; `None` where a method has no such head or `aux` was off.
#[derive(Debug, Clone, Default)]
pub struct AuxOutput {
    /// q''_v: `[batch, time, vision_dim]`.
    pub exo_video: Option<Tensor<3>>,
    /// q''_f: `[batch, time, horizon, vision_dim]`.
    pub exo_frames: Option<Tensor<4>>,
    /// Predicted ego frame t+3 for t < L−3: `[batch, time − 3, patches, patch·patch·3]`.
    pub ego_frames: Option<Tensor<4>>,
    /// Refined pose-query features fed to the head: `[batch, time, horizon, C]`.
    pub pose_features: Option<Tensor<4>>,
    /// The latent plan's KL(q ‖ p) per window position (MCIL, HULC; training forward):
    /// `[batch, time]`.
    pub plan_kl: Option<Tensor<2>>,
}

/// What every method returns.
#[derive(Debug, Clone)]
pub struct ForecastOutput {
    /// Forecast poses (metres, camera of each future frame): `[batch, time, horizon, joints=42, xyz=3]`.
    pub pose: Tensor<5>,
    /// Validity logits: `[batch, time, horizon, joints=42]`.
    pub validity_logits: Tensor<4>,
    /// Auxiliary outputs.
    pub aux: AuxOutput,
}

/// A forecasting method.
pub trait Forecaster {
    /// Short method name (`exo2egopose`, `gr1`, `constant-pose`, …).
    fn name(&self) -> &str;

    /// Forecasts for every window position. With `aux = false` (inference) heads that only
    /// serve training losses may be skipped.
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError>;

    /// The training forward (auxiliary heads on) of `batch`. Methods whose training pass reads
    /// targets (MCIL's and HULC's plan posteriors see the ground-truth future) override it; the
    /// default is `forward(&batch.inputs, true)`.
    fn forward_train(&self, batch: &Batch) -> Result<ForecastOutput, ModelError> {
        self.forward(&batch.inputs, true)
    }

    /// The method's training loss for `output = forward_train(batch)`. Parameterless
    /// methods return a report whose `total` has no gradient.
    fn loss(&self, batch: &Batch, output: &ForecastOutput) -> Result<LossReport, ModelError>;
}

//! The losses (§3.3 eqs. 13–15, §3.4 eq. 23), each term a function of its own, their weighted
//! sum, and the loss report.
//!
//! - L_P: SmoothL1 (β = 0.01 m = 10 mm, `LossWeights::smooth_l1_beta`) mean over valid (sample,
//!   timestep, step, joint, xyz) entries;
//! - L_va: BCE with logits over every joint of every existing future step;
//! - L_V (eq. 13), L_F (eq. 14): MSE over C_v, masked means over valid timesteps / Exo frames;
//! - L_E: MAE `norm_pix_loss` MSE of the frame t+3 (per-patch mean / unbiased std + 1e-6,
//!   docs/design.md §4 DERM), on timesteps t < L−3 whose t+3 is a real timestep;
//! - L_overall = λ_V L_V + λ_F L_F + λ_E L_E + λ_P L_P + λ_va L_va (eqs. 15, 23).

use burn::config::Config;
use burn::tensor::Tensor;

use crate::error::{ModelError, check_shape};
use crate::exo2egopose::Exo2EgoPoseConfig;
use crate::{Batch, ForecastOutput, JOINTS};

/// Loss weights (§4.1.3).
#[derive(Config, Debug)]
pub struct LossWeights {
    /// λ_P (3e3).
    #[config(default = 3e3)]
    pub pose: f64,
    /// λ_va (1.0).
    #[config(default = 1.0)]
    pub validity: f64,
    /// λ_V (1.0).
    #[config(default = 1.0)]
    pub video: f64,
    /// λ_F (0.1).
    #[config(default = 0.1)]
    pub frame: f64,
    /// λ_E (1.0).
    #[config(default = 1.0)]
    pub ego: f64,
    /// SmoothL1 β of L_P, in metres (the unit of the model's coordinates): 0.01 m = 10 mm. The
    /// paper does not give β; PyTorch's default 1 (m) would make L_P a plain squared error at
    /// every error that occurs (forecast errors are 5–150 mm), so large errors (a hand entering
    /// the view far from its anchor) would dominate. With 10 mm the loss is quadratic below a
    /// centimetre per coordinate and robust (L1) above.
    #[config(default = 0.01)]
    pub smooth_l1_beta: f64,
}

impl PartialEq for LossWeights {
    fn eq(&self, o: &Self) -> bool {
        (self.pose, self.validity, self.video, self.frame, self.ego, self.smooth_l1_beta)
            == (o.pose, o.validity, o.video, o.frame, o.ego, o.smooth_l1_beta)
    }
}

/// Every loss term of one batch (unweighted terms; `total` is weighted). Terms of disabled
/// modules are zero.
#[derive(Debug, Clone)]
pub struct LossReport {
    /// L_overall, `[1]`; call `backward()` on it.
    pub total: Tensor<1>,
    /// L_P.
    pub pose: Tensor<1>,
    /// L_va.
    pub validity: Tensor<1>,
    /// L_V.
    pub video: Tensor<1>,
    /// L_F.
    pub frame: Tensor<1>,
    /// L_E.
    pub ego: Tensor<1>,
    /// The method's own term, unweighted (KL of MCIL / HULC, the uncertainty loss of USST;
    /// zero for the others; its weight is the method's).
    pub method: Tensor<1>,
}

/// Host values of a [`LossReport`] (for logs).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossValues {
    /// L_overall.
    pub total: f64,
    /// L_P.
    pub pose: f64,
    /// L_va.
    pub validity: f64,
    /// L_V.
    pub video: f64,
    /// L_F.
    pub frame: f64,
    /// L_E.
    pub ego: f64,
    /// The method's own term.
    #[serde(default)]
    pub method: f64,
}

impl std::ops::AddAssign for LossValues {
    /// Term by term (the parts of one batch computed on several devices).
    fn add_assign(&mut self, o: LossValues) {
        self.total += o.total;
        self.pose += o.pose;
        self.validity += o.validity;
        self.video += o.video;
        self.frame += o.frame;
        self.ego += o.ego;
        self.method += o.method;
    }
}

impl LossReport {
    /// Reads every term back to the host (synchronises the device).
    pub fn values(&self) -> LossValues {
        let f = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        LossValues {
            total: f(&self.total),
            pose: f(&self.pose),
            validity: f(&self.validity),
            video: f(&self.video),
            frame: f(&self.frame),
            ego: f(&self.ego),
            method: f(&self.method),
        }
    }
}

/// L_P (§3.4, eq. 23): SmoothL1 with `beta` (metres) over the valid joints of real timesteps.
///
/// # Shapes
/// - pred, target: `[batch, time, T̄, 42, 3]`; valid: `[batch, time, T̄, 42]`; step: `[batch, time]`
pub fn pose_loss(
    pred: Tensor<5>,
    target: Tensor<5>,
    valid: Tensor<4>,
    step: Tensor<2>,
    beta: f64,
) -> Tensor<1> {
    let [b, l, h, j] = valid.dims();
    let joint_mask = valid * step.reshape([b, l, 1, 1]);
    masked_mean(smooth_l1(pred, target, beta), joint_mask.reshape([b, l, h, j, 1]))
}

/// L_va (§3.4, eq. 23): BCE with logits over every joint of every future step that exists (inside
/// the episode) at a real timestep.
///
/// # Shapes
/// - logits, target: `[batch, time, T̄, 42]`; future_mask: `[batch, time, T̄]`; step: `[batch, time]`
pub fn validity_loss(
    logits: Tensor<4>,
    target: Tensor<4>,
    future_mask: Tensor<3>,
    step: Tensor<2>,
) -> Tensor<1> {
    let [b, l, h] = future_mask.dims();
    let m = (future_mask * step.reshape([b, l, 1])).reshape([b, l, h, 1]);
    masked_mean(bce_with_logits(logits, target), m)
}

/// L_V (eq. 13): the squared error of q''_v against v_exo, mean over C_v and over the real
/// timesteps that have an Exo clip.
///
/// # Shapes
/// - pred (q''_v), target (v_exo): `[batch, time, C_v]`; mask, step: `[batch, time]`
pub fn video_loss(pred: Tensor<3>, target: Tensor<3>, mask: Tensor<2>, step: Tensor<2>) -> Tensor<1> {
    let [b, l] = mask.dims();
    let m = (mask * step).reshape([b, l, 1]);
    masked_mean((pred - target).powi_scalar(2), m)
}

/// L_F (eq. 14): the squared error of q''_f against f_exo, mean over C_v and over the T̄ Exo
/// frames that exist, of real timesteps.
///
/// # Shapes
/// - pred (q''_f), target (f_exo): `[batch, time, T̄, C_v]`; mask: `[batch, time, T̄]`; step:
///   `[batch, time]`
pub fn frame_loss(pred: Tensor<4>, target: Tensor<4>, mask: Tensor<3>, step: Tensor<2>) -> Tensor<1> {
    let [b, l, h] = mask.dims();
    let m = (mask * step.reshape([b, l, 1])).reshape([b, l, h, 1]);
    masked_mean((pred - target).powi_scalar(2), m)
}

/// L_E (§3.3): MAE's `norm_pix_loss` MSE of the decoded ego frame against the frame `shift`
/// steps ahead, on the timesteps whose target is a real timestep.
///
/// # Shapes
/// - pred: `[batch, time − shift, patches, values]`; patches: `[batch, time, patches, values]`;
///   step: `[batch, time]`
pub fn ego_loss(pred: Tensor<4>, patches: Tensor<4>, step: Tensor<2>, shift: usize) -> Tensor<1> {
    let [b, l, _, _] = patches.dims();
    let lt = l - shift;
    let target = normalise_patches(patches.narrow(1, shift, lt));
    let m = step.narrow(1, shift, lt).reshape([b, lt, 1, 1]);
    masked_mean((pred - target).powi_scalar(2), m)
}

/// L_overall = L_recon + λ_P L_P + λ_va L_va (eq. 23), with L_recon = λ_V L_V + λ_F L_F + λ_E L_E
/// (eq. 15).
pub fn overall(
    w: &LossWeights,
    video: &Tensor<1>,
    frame: &Tensor<1>,
    ego: &Tensor<1>,
    pose: &Tensor<1>,
    validity: &Tensor<1>,
) -> Tensor<1> {
    let recon =
        video.clone().mul_scalar(w.video) + frame.clone().mul_scalar(w.frame) + ego.clone().mul_scalar(w.ego);
    recon + pose.clone().mul_scalar(w.pose) + validity.clone().mul_scalar(w.validity)
}

/// Every term of Exo2EgoPose's loss for `out` on `batch` (the inputs' shapes already checked
/// against `cfg`); terms of modules the config leaves out are zero.
pub fn exo2egopose_loss(
    cfg: &Exo2EgoPoseConfig,
    batch: &Batch,
    out: &ForecastOutput,
) -> Result<LossReport, ModelError> {
    let (x, y) = (&batch.inputs, &batch.targets);
    let b = x.text.dims()[0];
    let (l, h, cv) = (cfg.seq_len, cfg.horizon, cfg.exo_dim());
    check_shape("future_pose", &y.future_pose, [b, l, h, JOINTS, 3])?;
    check_shape("future_valid", &y.future_valid, [b, l, h, JOINTS])?;
    check_shape("future_mask", &y.future_mask, [b, l, h])?;
    let device = x.step_mask.device();
    let zero = || Tensor::<1>::zeros([1], &device);
    let step = x.step_mask.clone();
    let w = &cfg.loss;
    let pose = pose_loss(
        out.pose.clone(),
        y.future_pose.clone(),
        y.future_valid.clone(),
        step.clone(),
        w.smooth_l1_beta,
    );
    let validity = validity_loss(
        out.validity_logits.clone(),
        y.future_valid.clone(),
        y.future_mask.clone(),
        step.clone(),
    );
    let video = match &out.aux.exo_video {
        Some(v) if cfg.ver => {
            check_shape("exo_video", &y.exo_video, [b, l, cv])?;
            check_shape("exo_video_mask", &y.exo_video_mask, [b, l])?;
            video_loss(v.clone(), y.exo_video.clone(), y.exo_video_mask.clone(), step.clone())
        }
        _ if cfg.ver => return Err(ModelError::MissingOutput("aux.exo_video")),
        _ => zero(),
    };
    let frame = match &out.aux.exo_frames {
        Some(f) if cfg.cfer => {
            check_shape("exo_frames", &y.exo_frames, [b, l, h, cv])?;
            check_shape("exo_frames_mask", &y.exo_frames_mask, [b, l, h])?;
            frame_loss(f.clone(), y.exo_frames.clone(), y.exo_frames_mask.clone(), step.clone())
        }
        _ if cfg.cfer => return Err(ModelError::MissingOutput("aux.exo_frames")),
        _ => zero(),
    };
    let ego = match &out.aux.ego_frames {
        Some(pred) if cfg.ego_recon => {
            let p = cfg.ego_grid * cfg.ego_grid;
            check_shape("ego_patches", &y.ego_patches, [b, l, p, cfg.ego_patch_values()])?;
            ego_loss(pred.clone(), y.ego_patches.clone(), step.clone(), cfg.ego_target_shift)
        }
        _ if cfg.ego_recon && l > cfg.ego_target_shift => {
            return Err(ModelError::MissingOutput("aux.ego_frames"));
        }
        _ => zero(),
    };
    let total = overall(w, &video, &frame, &ego, &pose, &validity);
    Ok(LossReport { total, pose, validity, video, frame, ego, method: zero() })
}

/// `Σ x·m / max(Σ m, 1)`; `m` must broadcast to `x`'s shape (0/1 entries). Inside
/// [`with_sharded_means`](crate::sharded::with_sharded_means) the denominator is the whole batch's `Σ m` (a NaN loss if the other
/// shards cannot answer, which the trainer reports with their error).
pub fn masked_mean<const D: usize>(x: Tensor<D>, mask: Tensor<D>) -> Tensor<1> {
    let m = mask.expand(x.shape());
    let num = (x * m.clone()).sum();
    match crate::sharded::current() {
        None => num.div(m.sum().clamp_min(1.0)),
        Some(means) => {
            let local = f64::from(m.sum().into_scalar::<f32>());
            num.div_scalar(means.global(local).map_or(f64::NAN, |g| g.max(1.0)))
        }
    }
}

/// Elementwise SmoothL1 (Huber with β): `0.5 d²/β` if `|d| < β`, else `|d| − 0.5 β`.
pub fn smooth_l1<const D: usize>(pred: Tensor<D>, target: Tensor<D>, beta: f64) -> Tensor<D> {
    let d = (pred - target).abs();
    let quad = d.clone().powi_scalar(2).mul_scalar(0.5 / beta);
    let lin = d.clone().sub_scalar(0.5 * beta);
    quad.mask_where(d.greater_equal_elem(beta), lin)
}

/// Elementwise binary cross-entropy with logits (stable form).
pub fn bce_with_logits<const D: usize>(logits: Tensor<D>, target: Tensor<D>) -> Tensor<D> {
    let pos = logits.clone().clamp_min(0.0);
    let soft = logits.clone().abs().neg().exp().log1p();
    pos - logits * target + soft
}

/// MAE per-patch normalisation: `(x − mean) / (std_unbiased + 1e-6)` over the last axis.
pub fn normalise_patches<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let (var, mean) = x.clone().var_mean(D - 1);
    (x - mean).div(var.sqrt().add_scalar(1e-6))
}

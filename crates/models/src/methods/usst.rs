//! USST, the uncertainty-aware state-space transformer (Bao et al., ICCV 2023,
//! `Cogito2012/USST`, `src/Losses.py`, `src/models/Heads.py`) on the shared backbone
//! (docs/methods.md). Appendix: "modify head → 3D joints, keep uncertainty + uncertainty-aware
//! losses, coef 3e-3, no language".
//!
//! - **No language**: the instruction embedding is replaced by zeros, so the language token is
//!   the same constant for every window.
//! - **Uncertainty head** (USST `UncertaintyHead`): on the pose features of each future step,
//!   Linear(no bias) C → `uncertainty_hidden` (USST: 128), GELU, Linear(no bias) → 42 × 2,
//!   softplus; both weights N(0, 1e-4) so it starts at ≈ ln 2. The two channels are USST's
//!   "hybrid" log-variances: one shared by x and y (the image-plane axes of the ego camera, in
//!   which our joints are) and one for the depth z.
//! - **Loss** L = L_base + `coefficient` · L_USST (3e-3 added to, not replacing, L_base, so the
//!   validity BCE stays), with L_USST the mean over valid (timestep, step, joint) of
//!   `e^{−s_xy}(ℓ_x + ℓ_y) + 2 s_xy + w·(e^{−s_z} ℓ_z + s_z)` — the heteroscedastic NLL of USST's
//!   `CoordLoss`. ℓ is SmoothL1 **in millimetres** (β = `huber_beta_mm`, 10 mm = L_P's β): USST's
//!   own Huber(δ = 1e-5) on metre-scale values would make ∂L/∂s = 1 − e^{−s}ℓ > 0 always and push
//!   every uncertainty to 0. w are USST's robust depth weights,
//!   `w_k = T̄·softmax_k(−|z_k − z_{k−1}| / τ)` over the horizon of each joint's ground-truth
//!   depth (Δz of the first step = 0; τ = `depth_tau_m`, USST's 0.1 in metres), which
//!   down-weight steps where the depth jumps.
//! - Not kept: USST's velocity head and its warp term (optional in the reference port), the
//!   ResNet-18 / own temporal encoders (replaced by the shared backbone, as §4.2 says).

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{softmax, softplus};
use burn::tensor::{Device, Distribution, Tensor};
use kernels::gelu;

use super::shared::{check_no_exo, shared_backbone};
use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPose, Exo2EgoPoseConfig};
use crate::losses::{masked_mean, smooth_l1};
use crate::{Batch, ForecastOutput, Forecaster, Inputs, JOINTS, LossReport};

/// Config of [`Usst`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UsstConfig {
    /// The shared backbone (no Exo module, no ego reconstruction).
    pub backbone: Exo2EgoPoseConfig,
    /// Hidden width of the uncertainty head (USST: 128).
    pub uncertainty_hidden: usize,
    /// Weight of L_USST (appendix: 3e-3).
    pub coefficient: f64,
    /// SmoothL1 β of L_USST's per-axis error, millimetres.
    pub huber_beta_mm: f64,
    /// Temperature τ of the robust depth weights, metres (USST: 0.1).
    pub depth_tau_m: f64,
}

/// USST: the shared backbone without language, with an uncertainty head and loss.
#[derive(Module, Debug)]
pub struct Usst {
    /// The backbone, queries and heads.
    pub backbone: Exo2EgoPose,
    /// Uncertainty head, first layer (no bias).
    pub uncertainty_fc1: Linear,
    /// Uncertainty head, output layer `→ 42 × 2` (no bias).
    pub uncertainty_fc2: Linear,
    /// The config.
    #[module(skip)]
    pub config: UsstConfig,
}

fn small_linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    let mut l = LinearConfig::new(d_in, d_out).with_bias(false).init(device);
    l.weight = Param::from_tensor(Tensor::random([d_in, d_out], Distribution::Normal(0.0, 1e-4), device));
    l
}

impl crate::MethodConfig for UsstConfig {
    type Method = Usst;
    const NAME: &'static str = "usst";
    fn preset(name: &str) -> Result<Self, ModelError> {
        let backbone = shared_backbone(name, Self::NAME)?;
        let uncertainty_hidden = if name == "tiny" { 32 } else { 128 };
        Ok(UsstConfig {
            backbone,
            uncertainty_hidden,
            coefficient: 3e-3,
            huber_beta_mm: 10.0,
            depth_tau_m: 0.1,
        })
    }
    fn validate(&self) -> Result<(), ModelError> {
        if self.uncertainty_hidden == 0 || self.huber_beta_mm <= 0.0 || self.depth_tau_m <= 0.0 {
            return Err(ModelError::InvalidConfig(
                "usst: uncertainty_hidden, huber_beta_mm and depth_tau_m must be > 0".into(),
            ));
        }
        if self.coefficient.is_nan() || self.coefficient < 0.0 {
            return Err(ModelError::InvalidConfig("usst: coefficient must be ≥ 0".into()));
        }
        check_no_exo(&self.backbone, Self::NAME)
    }
    fn init(&self, device: &Device) -> Result<Usst, ModelError> {
        crate::MethodConfig::validate(self)?;
        let c = self.backbone.hidden;
        Ok(Usst {
            backbone: self.backbone.init(device)?,
            uncertainty_fc1: small_linear(c, self.uncertainty_hidden, device),
            uncertainty_fc2: small_linear(self.uncertainty_hidden, JOINTS * 2, device),
            config: self.clone(),
        })
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::MethodConfig::data_needs(&self.backbone)
    }
}

impl crate::Method for Usst {
    type Config = UsstConfig;
    fn config(&self) -> &UsstConfig {
        &self.config
    }
    /// Fits the shared backbone (the anchored validity's copy confidence).
    fn fit(mut self, stats: &crate::TrainStats) -> Self {
        self.backbone = crate::Method::fit(self.backbone, stats);
        self
    }
}

impl Usst {
    /// The log-variances s ≥ 0 of each future joint (`[..., 0]` = x and y, `[..., 1]` = z).
    ///
    /// # Shapes
    /// - features: `[batch, time, horizon, C]` → `[batch, time, horizon, 42, 2]`
    pub fn uncertainty(&self, features: Tensor<4>) -> Tensor<5> {
        let [b, l, h, _] = features.dims();
        let s = self.uncertainty_fc2.forward(gelu(self.uncertainty_fc1.forward(features)));
        softplus(s, 1.0).reshape([b, l, h, JOINTS, 2])
    }
}

/// USST's robust depth weights `w_k = T̄·softmax_k(−|z_k − z_{k−1}| / τ)` of each joint over the
/// horizon (Δz of the first step = 0).
///
/// # Shapes
/// - depth: `[batch, time, horizon, 42]` (metres) → same
pub fn depth_weights(depth: Tensor<4>, tau: f64) -> Tensor<4> {
    let [b, l, h, j] = depth.dims();
    let dz = if h > 1 {
        let d = (depth.clone().narrow(2, 1, h - 1) - depth.clone().narrow(2, 0, h - 1)).abs();
        Tensor::cat(vec![Tensor::zeros([b, l, 1, j], &depth.device()), d], 2)
    } else {
        depth.zeros_like()
    };
    softmax(dz.div_scalar(-tau), 2).mul_scalar(h as f64)
}

/// L_USST: the mean over `mask` of `e^{−s_xy}(ℓ_x + ℓ_y) + 2 s_xy + w·(e^{−s_z} ℓ_z + s_z)` with
/// ℓ = SmoothL1 of the error in millimetres (β `beta_mm`) and w = [`depth_weights`] of the
/// ground truth.
///
/// # Shapes
/// - pred, gt: `[batch, time, horizon, 42, 3]` (metres); s: `[batch, time, horizon, 42, 2]`;
///   mask: `[batch, time, horizon, 42]`
pub fn uncertainty_loss(
    pred: Tensor<5>,
    gt: Tensor<5>,
    s: Tensor<5>,
    mask: Tensor<4>,
    beta_mm: f64,
    tau_m: f64,
) -> Tensor<1> {
    let [b, l, h, j, _] = gt.dims();
    let w = depth_weights(gt.clone().narrow(4, 2, 1).reshape([b, l, h, j]), tau_m);
    let err = smooth_l1(pred.mul_scalar(1000.0), gt.mul_scalar(1000.0), beta_mm);
    let flat = |t: Tensor<5>| t.reshape([b, l, h, j]);
    let (ex, ey, ez) =
        (flat(err.clone().narrow(4, 0, 1)), flat(err.clone().narrow(4, 1, 1)), flat(err.narrow(4, 2, 1)));
    let (sxy, sz) = (flat(s.clone().narrow(4, 0, 1)), flat(s.narrow(4, 1, 1)));
    let plane = sxy.clone().neg().exp() * (ex + ey) + sxy.mul_scalar(2.0);
    let depth = (sz.clone().neg().exp() * ez + sz) * w;
    masked_mean(plane + depth, mask)
}

impl Forecaster for Usst {
    fn name(&self) -> &str {
        <UsstConfig as crate::MethodConfig>::NAME
    }
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let silent = Inputs { text: inputs.text.zeros_like(), ..inputs.clone() };
        self.backbone.forward(&silent, aux)
    }
    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        let mut rep = self.backbone.loss(batch, out)?;
        let feats = out.aux.pose_features.clone().ok_or(ModelError::MissingOutput("aux.pose_features"))?;
        let (x, y) = (&batch.inputs, &batch.targets);
        let [b, l, _, _] = y.future_valid.dims();
        let mask = y.future_valid.clone() * x.step_mask.clone().reshape([b, l, 1, 1]);
        let cfg = &self.config;
        let u = uncertainty_loss(
            out.pose.clone(),
            y.future_pose.clone(),
            self.uncertainty(feats),
            mask,
            cfg.huber_beta_mm,
            cfg.depth_tau_m,
        );
        rep.total = rep.total + u.clone().mul_scalar(cfg.coefficient);
        rep.method = u;
        Ok(rep)
    }
}

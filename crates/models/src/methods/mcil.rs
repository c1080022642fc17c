//! MCIL, multi-context imitation learning (Lynch & Sermanet, RSS 2021, "Language Conditioned
//! Imitation Learning over Unstructured Data"; the CALVIN re-implementation `mees/calvin`,
//! `calvin_agent/models/mcil.py`, and HULC's `conf/model/mcil.yaml`) on the shared backbone
//! (docs/methods.md): a conditional VAE over a continuous latent plan.
//!
//! - **Perceptual embedding** e_t of each timestep: the mean of its pose-state, MAE CLS and
//!   DINOv2 CLS tokens ([`Exo2EgoPose::observation_summary`]).
//! - **Latent goal** g: the instruction through GCBC's goal MLP (32-d).
//! - **Plan recognition (posterior)** q(z | τ), training only: a 2-layer bidirectional LSTM
//!   (appendix: Bi-LSTM, hidden 2048) over the window τ of each timestep t = [e_t, f_{t+1}, …,
//!   f_{t+T̄}], where f_k embeds the ground-truth future pose (`Linear(42·4 → C)` of
//!   [`future_features`]); future frames are not loaded as images, so the future enters as poses
//!   (the port's documented fallback). The output at the last step → μ_q, softplus + 1e-4 → σ_q.
//! - **Plan proposal (prior)** p(z | e_t, g): 4 × (Linear `prior_hidden` + ReLU) on [e_t; g] →
//!   μ_p, σ_p (MCIL's MLP; z ∈ R^256).
//! - **Plan token**: `Linear(z → C)(z)` added to the pose queries of timestep t
//!   ([`Exo2EgoPose::with_pose_query_bias`]): every forecast of t reads its plan, and no
//!   observation token carries it, so the posterior's future never reaches a later timestep.
//! - **Training** z ~ q by reparameterisation; **test** the prior's mean (`test_plan = "mode"`,
//!   deterministic) or one prior sample (`"sample"`, the originals' choice).
//! - **Loss** L_base + β·KL, with KL(q ‖ p) of diagonal Gaussians (analytic) balanced as in HULC's
//!   `compute_kl_loss`: α·KL(sg(q) ‖ p) + (1 − α)·KL(q ‖ sg(p)). The appendix's "KL coef 0.8" is
//!   taken as the weight β = 0.8 (`kl_weight`) and α = 0.8 (`kl_balance`, HULC's mix) is kept as
//!   well. CALVIN's MCIL uses β = 0.001 without balancing, which is `kl_balance = 0.5` with
//!   `kl_weight = 0.002` (balancing at 0.5 halves both gradient shares). The logged method term
//!   is the KL's value.

use burn::module::Module;
use burn::nn::{BiLstm, BiLstmConfig, Linear};
use burn::tensor::{Device, Distribution, Tensor};

use super::shared::{
    FUTURE_FEATURES, GoalEncoder, ReluMlp, TestPlan, check_no_exo, check_sizes, future_features, gaussian_kl,
    positive_std, shared_backbone,
};
use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPose, Exo2EgoPoseConfig};
use crate::layers::linear_default;
use crate::losses::masked_mean;
use crate::{Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`Mcil`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct McilConfig {
    /// The shared backbone (no Exo module, no ego reconstruction).
    pub backbone: Exo2EgoPoseConfig,
    /// Hidden width of the goal MLP (HULC: 2048).
    pub goal_hidden: usize,
    /// Latent goal size (32).
    pub goal_dim: usize,
    /// Bi-LSTM hidden size per direction (appendix: 2048).
    pub posterior_hidden: usize,
    /// Bi-LSTM layers (CALVIN: 2).
    pub posterior_layers: usize,
    /// Prior MLP width (MCIL: 2048).
    pub prior_hidden: usize,
    /// Prior MLP layers (MCIL: 4).
    pub prior_layers: usize,
    /// Plan size (MCIL: 256).
    pub plan_dim: usize,
    /// KL weight β (appendix: 0.8).
    pub kl_weight: f64,
    /// KL balancing α (HULC: 0.8; 0.5 is a plain KL's gradient up to a factor).
    pub kl_balance: f64,
    /// Plan at test time.
    pub test_plan: TestPlan,
}

/// MCIL: the shared backbone with a Gaussian latent plan.
#[derive(Module, Debug)]
pub struct Mcil {
    /// The backbone, queries and heads.
    pub backbone: Exo2EgoPose,
    /// g = LN(MLP(language)).
    pub goal: GoalEncoder,
    /// f_k = `Linear(42·4 → C)` of a ground-truth future pose.
    pub future_embed: Linear,
    /// Plan recognition layers.
    pub posterior: Vec<BiLstm>,
    /// μ_q.
    pub posterior_mean: Linear,
    /// σ_q (before softplus).
    pub posterior_std: Linear,
    /// Plan proposal MLP.
    pub prior: ReluMlp,
    /// μ_p.
    pub prior_mean: Linear,
    /// σ_p (before softplus).
    pub prior_std: Linear,
    /// `z → C`: the plan token.
    pub plan_proj: Linear,
    /// The config.
    #[module(skip)]
    pub config: McilConfig,
}

impl crate::MethodConfig for McilConfig {
    type Method = Mcil;
    const NAME: &'static str = "mcil";
    fn preset(name: &str) -> Result<Self, ModelError> {
        let backbone = shared_backbone(name, Self::NAME)?;
        let (wide, lstm) = if name == "tiny" { (128, 64) } else { (2048, 2048) };
        Ok(McilConfig {
            backbone,
            goal_hidden: wide,
            goal_dim: 32,
            posterior_hidden: lstm,
            posterior_layers: 2,
            prior_hidden: wide,
            prior_layers: 4,
            plan_dim: 256,
            kl_weight: 0.8,
            kl_balance: 0.8,
            test_plan: TestPlan::Mode,
        })
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_sizes(
            Self::NAME,
            &[
                ("goal_hidden", self.goal_hidden),
                ("goal_dim", self.goal_dim),
                ("posterior_hidden", self.posterior_hidden),
                ("posterior_layers", self.posterior_layers),
                ("prior_hidden", self.prior_hidden),
                ("prior_layers", self.prior_layers),
                ("plan_dim", self.plan_dim),
            ],
        )?;
        check_kl(self.kl_weight, self.kl_balance, Self::NAME)?;
        check_no_exo(&self.backbone, Self::NAME)
    }
    fn init(&self, device: &Device) -> Result<Mcil, ModelError> {
        crate::MethodConfig::validate(self)?;
        let b = &self.backbone;
        let (c, ph) = (b.hidden, self.posterior_hidden);
        let posterior = (0..self.posterior_layers)
            .map(|i| BiLstmConfig::new(if i == 0 { c } else { 2 * ph }, ph, true).init(device))
            .collect();
        Ok(Mcil {
            backbone: b.init(device)?,
            goal: GoalEncoder::new(b.text_dim, self.goal_hidden, self.goal_dim, device),
            future_embed: linear_default(FUTURE_FEATURES, c, true, device),
            posterior,
            posterior_mean: linear_default(2 * ph, self.plan_dim, true, device),
            posterior_std: linear_default(2 * ph, self.plan_dim, true, device),
            prior: ReluMlp::new(c + self.goal_dim, self.prior_hidden, self.prior_layers, device),
            prior_mean: linear_default(self.prior_hidden, self.plan_dim, true, device),
            prior_std: linear_default(self.prior_hidden, self.plan_dim, true, device),
            plan_proj: linear_default(self.plan_dim, c, true, device),
            config: self.clone(),
        })
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::MethodConfig::data_needs(&self.backbone)
    }
}

/// Checks a KL weight and balance.
pub(crate) fn check_kl(weight: f64, balance: f64, method: &str) -> Result<(), ModelError> {
    if weight.is_nan() || weight < 0.0 || !(0.0..=1.0).contains(&balance) {
        return Err(ModelError::InvalidConfig(format!(
            "{method}: kl_weight must be ≥ 0 and kl_balance in [0, 1] (got {weight}, {balance})"
        )));
    }
    Ok(())
}

impl crate::Method for Mcil {
    type Config = McilConfig;
    fn config(&self) -> &McilConfig {
        &self.config
    }
    /// Fits the shared backbone (the anchored validity's copy confidence).
    fn fit(mut self, stats: &crate::TrainStats) -> Self {
        self.backbone = crate::Method::fit(self.backbone, stats);
        self
    }
}

/// A diagonal Gaussian `(mean, std)`.
pub type Gaussian = (Tensor<3>, Tensor<3>);

impl Mcil {
    /// The prior p(z | e_t, g) of every timestep.
    ///
    /// # Shapes
    /// - summary `[batch, time, C]`, goal `[batch, time, goal_dim]` → `[batch, time, plan_dim]` ×2
    pub fn prior(&self, summary: Tensor<3>, goal: Tensor<3>) -> Gaussian {
        let h = self.prior.forward(Tensor::cat(vec![summary, goal], 2));
        (self.prior_mean.forward(h.clone()), positive_std(self.prior_std.forward(h)))
    }

    /// The posterior q(z | e_t, future) of every timestep.
    ///
    /// # Shapes
    /// - summary `[batch, time, C]`, future `[batch, time, horizon, 42·4]` → `[batch, time, plan_dim]` ×2
    pub fn posterior(&self, summary: Tensor<3>, future: Tensor<4>) -> Gaussian {
        let [b, l, h, _] = future.dims();
        let c = summary.dims()[2];
        let f = self.future_embed.forward(future);
        let mut x = Tensor::cat(vec![summary.reshape([b, l, 1, c]), f], 2).reshape([b * l, h + 1, c]);
        for layer in &self.posterior {
            x = layer.forward(x, None).0;
        }
        let d = x.dims()[2];
        let last = x.narrow(1, h, 1).reshape([b, l, d]);
        (self.posterior_mean.forward(last.clone()), positive_std(self.posterior_std.forward(last)))
    }

    /// The balanced KL of every timestep (value KL(q ‖ p)).
    ///
    /// # Shapes
    /// - output `[batch, time]`
    pub fn kl(&self, q: &Gaussian, p: &Gaussian) -> Tensor<2> {
        let a = self.config.kl_balance;
        let prior_side = gaussian_kl(q.0.clone().detach(), q.1.clone().detach(), p.0.clone(), p.1.clone());
        let post_side = gaussian_kl(q.0.clone(), q.1.clone(), p.0.clone().detach(), p.1.clone().detach());
        let v = prior_side.mul_scalar(a) + post_side.mul_scalar(1.0 - a);
        let [b, l, _] = v.dims();
        v.reshape([b, l])
    }

    /// Forecast with plan `z` (`[batch, time, plan_dim]`) on the tokens of `x`.
    fn run(
        &self,
        x: &Inputs,
        obs: Tensor<4>,
        q: Tensor<4>,
        z: Tensor<3>,
        aux: bool,
    ) -> Result<ForecastOutput, ModelError> {
        let q = self.backbone.with_pose_query_bias(q, self.plan_proj.forward(z));
        self.backbone.run_tokens(x, obs, q, aux, |f| f)
    }
}

/// A reparameterised sample `μ + σ·ε`.
pub(crate) fn sample(g: &Gaussian) -> Tensor<3> {
    let eps = Tensor::random(g.0.shape(), Distribution::Normal(0.0, 1.0), &g.0.device());
    g.0.clone() + g.1.clone() * eps
}

impl Forecaster for Mcil {
    fn name(&self) -> &str {
        <McilConfig as crate::MethodConfig>::NAME
    }
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.backbone.tokens(inputs)?;
        let e = self.backbone.observation_summary(&obs);
        let p = self.prior(e, self.goal.forward(inputs.text.clone()));
        let z = match self.config.test_plan {
            TestPlan::Mode => p.0,
            TestPlan::Sample => sample(&p),
        };
        self.run(inputs, obs, q, z, aux)
    }
    fn forward_train(&self, batch: &Batch) -> Result<ForecastOutput, ModelError> {
        let x = &batch.inputs;
        let (obs, q) = self.backbone.tokens(x)?;
        let e = self.backbone.observation_summary(&obs);
        let p = self.prior(e.clone(), self.goal.forward(x.text.clone()));
        let post = self.posterior(e, future_features(&batch.targets));
        let kl = self.kl(&post, &p);
        let mut out = self.run(x, obs, q, sample(&post), true)?;
        out.aux.plan_kl = Some(kl);
        Ok(out)
    }
    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        plan_loss(&self.backbone, self.config.kl_weight, batch, out)
    }
}

/// L_base (+ L_E where on) + β·KL, the KL averaged over real timesteps; `method` = the KL.
pub(crate) fn plan_loss(
    backbone: &Exo2EgoPose,
    weight: f64,
    batch: &Batch,
    out: &ForecastOutput,
) -> Result<LossReport, ModelError> {
    let mut rep = backbone.loss(batch, out)?;
    let kl = out.aux.plan_kl.clone().ok_or(ModelError::MissingOutput("aux.plan_kl (use forward_train)"))?;
    let kl = masked_mean(kl, batch.inputs.step_mask.clone());
    rep.total = rep.total + kl.clone().mul_scalar(weight);
    rep.method = kl;
    Ok(rep)
}

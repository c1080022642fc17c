//! HULC (Mees, Hermann & Burgard, RA-L 2022, "What Matters in Language Conditioned Robotic
//! Imitation Learning"; `lukashermann/hulc`, `hulc/models/hulc.py`,
//! `hulc/utils/distributions.py`) on the shared backbone (docs/methods.md): MCIL with a discrete
//! latent plan, transformer plan networks and KL balancing.
//!
//! - e_t and the latent goal g as in [`super::mcil`].
//! - **Plan recognition (posterior)**, training only: a 2-layer transformer encoder (post-LN as
//!   PyTorch's default, `heads` heads, FFN `plan_hidden`) over [e_t, f_{t+1}, …, f_{t+T̄}] with a
//!   learned position embedding, then `Linear(C → plan_hidden)` per token, the mean over the
//!   sequence, and `Linear(plan_hidden → vars·classes)` logits (HULC's
//!   `PlanRecognitionTransformersNetwork`; its 4096 pooled width is `plan_hidden`, appendix
//!   "hidden 2048").
//! - **Plan proposal (prior)**: a transformer as the appendix says (the original is MCIL's MLP):
//!   2 causal layers over the timesteps' `Linear(C + goal → C)([e_t; g_t])`, so the prior of t
//!   sees timesteps ≤ t, then `Linear(C → vars·classes)` logits.
//! - **Distribution**: `vars` = 32 independent categoricals of `classes` = 32. Training samples
//!   the posterior straight-through ([`straight_through_sample`]: hard one-hot forward, softmax
//!   gradient; not Gumbel-softmax); test takes each variable's most likely class of the prior
//!   (`test_plan = "mode"`) or one prior sample (`"sample"`, the original).
//! - **Plan token**: the flattened one-hots through `Linear(vars·classes → C)`–GELU–`Linear(C → C)`
//!   (appendix: "MLP tokenises the plan"), added to the pose queries of its timestep as MCIL's.
//! - **Loss** L_base + β·KL_balanced, the categorical KL from log-softmax logits, α = 0.8
//!   (`kl_balance`, HULC's `kl_balancing_mix`) and β = 0.8 (`kl_weight`, the appendix's "KL coef
//!   0.8"; HULC's own is 0.01). HULC's CLIP-style auxiliary loss is not included (the appendix
//!   does not list it).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::nn::attention::generate_autoregressive_mask;
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::tensor::{Device, Distribution, Tensor};
use kernels::gelu;

use super::mcil::{check_kl, plan_loss};
use super::shared::{
    FUTURE_FEATURES, GoalEncoder, TestPlan, categorical_kl, check_no_exo, check_sizes, future_features,
    one_hot_max, shared_backbone, straight_through_sample,
};
use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPose, Exo2EgoPoseConfig};
use crate::layers::linear_default;
use crate::{Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`Hulc`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HulcConfig {
    /// The shared backbone (no Exo module, no ego reconstruction).
    pub backbone: Exo2EgoPoseConfig,
    /// Hidden width of the goal MLP (HULC: 2048).
    pub goal_hidden: usize,
    /// Latent goal size (32).
    pub goal_dim: usize,
    /// Categorical variables of the plan (HULC: 32).
    pub plan_vars: usize,
    /// Classes per variable (HULC: 32).
    pub plan_classes: usize,
    /// FFN width of the plan transformers and pooled width of the posterior (appendix: 2048).
    pub plan_hidden: usize,
    /// Layers of each plan transformer (HULC: 2).
    pub plan_layers: usize,
    /// Heads of the plan transformers (HULC: 8).
    pub plan_heads: usize,
    /// KL weight β (appendix: 0.8).
    pub kl_weight: f64,
    /// KL balancing α (HULC: 0.8).
    pub kl_balance: f64,
    /// Plan at test time.
    pub test_plan: TestPlan,
}

/// HULC: the shared backbone with a discrete latent plan.
#[derive(Module, Debug)]
pub struct Hulc {
    /// The backbone, queries and heads.
    pub backbone: Exo2EgoPose,
    /// g = LN(MLP(language)).
    pub goal: GoalEncoder,
    /// f_k = `Linear(42·4 → C)` of a ground-truth future pose.
    pub future_embed: Linear,
    /// Learned positions of the posterior's sequence `[T̄ + 1, C]`.
    pub posterior_positions: Param<Tensor<2>>,
    /// Plan recognition transformer.
    pub posterior: TransformerEncoder,
    /// `C → plan_hidden` per token (before the mean).
    pub posterior_proj: Linear,
    /// `plan_hidden → vars·classes` logits.
    pub posterior_logits: Linear,
    /// `[e_t; g_t] → C`.
    pub prior_input: Linear,
    /// Plan proposal transformer (causal over timesteps).
    pub prior: TransformerEncoder,
    /// `C → vars·classes` logits.
    pub prior_logits: Linear,
    /// Plan tokeniser, first layer `vars·classes → C`.
    pub plan_fc1: Linear,
    /// Plan tokeniser, second layer `C → C`.
    pub plan_fc2: Linear,
    /// The config.
    #[module(skip)]
    pub config: HulcConfig,
}

impl crate::MethodConfig for HulcConfig {
    type Method = Hulc;
    const NAME: &'static str = "hulc";
    fn preset(name: &str) -> Result<Self, ModelError> {
        let backbone = shared_backbone(name, Self::NAME)?;
        let (wide, heads) = if name == "tiny" { (128, 4) } else { (2048, 8) };
        Ok(HulcConfig {
            backbone,
            goal_hidden: wide,
            goal_dim: 32,
            plan_vars: 32,
            plan_classes: 32,
            plan_hidden: wide,
            plan_layers: 2,
            plan_heads: heads,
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
                ("plan_vars", self.plan_vars),
                ("plan_classes", self.plan_classes),
                ("plan_hidden", self.plan_hidden),
                ("plan_layers", self.plan_layers),
                ("plan_heads", self.plan_heads),
            ],
        )?;
        if !self.backbone.hidden.is_multiple_of(self.plan_heads) {
            return Err(ModelError::InvalidConfig(format!(
                "hulc: backbone.hidden {} not divisible by plan_heads {}",
                self.backbone.hidden, self.plan_heads
            )));
        }
        check_kl(self.kl_weight, self.kl_balance, Self::NAME)?;
        check_no_exo(&self.backbone, Self::NAME)
    }
    fn init(&self, device: &Device) -> Result<Hulc, ModelError> {
        crate::MethodConfig::validate(self)?;
        let b = &self.backbone;
        let c = b.hidden;
        let logits = self.plan_vars * self.plan_classes;
        let tf = TransformerEncoderConfig::new(c, self.plan_hidden, self.plan_heads, self.plan_layers)
            .with_dropout(b.dropout);
        Ok(Hulc {
            backbone: b.init(device)?,
            goal: GoalEncoder::new(b.text_dim, self.goal_hidden, self.goal_dim, device),
            future_embed: linear_default(FUTURE_FEATURES, c, true, device),
            posterior_positions: Param::from_tensor(Tensor::random(
                [b.horizon + 1, c],
                Distribution::Normal(0.0, 0.02),
                device,
            )),
            posterior: tf.init(device),
            posterior_proj: linear_default(c, self.plan_hidden, true, device),
            posterior_logits: linear_default(self.plan_hidden, logits, true, device),
            prior_input: linear_default(c + self.goal_dim, c, true, device),
            prior: tf.init(device),
            prior_logits: linear_default(c, logits, true, device),
            plan_fc1: linear_default(logits, c, true, device),
            plan_fc2: linear_default(c, c, true, device),
            config: self.clone(),
        })
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::MethodConfig::data_needs(&self.backbone)
    }
}

impl crate::Method for Hulc {
    type Config = HulcConfig;
    fn config(&self) -> &HulcConfig {
        &self.config
    }
    /// Fits the shared backbone (the anchored validity's copy confidence).
    fn fit(mut self, stats: &crate::TrainStats) -> Self {
        self.backbone = crate::Method::fit(self.backbone, stats);
        self
    }
}

impl Hulc {
    /// Prior logits of every timestep.
    ///
    /// # Shapes
    /// - summary `[batch, time, C]`, goal `[batch, time, goal_dim]` → `[batch·time, vars, classes]`
    pub fn prior(&self, summary: Tensor<3>, goal: Tensor<3>) -> Tensor<3> {
        let [b, l, _] = summary.dims();
        let x = self.prior_input.forward(Tensor::cat(vec![summary, goal], 2));
        let mask = generate_autoregressive_mask(b, l, &x.device());
        let x = self.prior.forward(TransformerEncoderInput::new(x).mask_attn(mask));
        self.prior_logits.forward(x).reshape([b * l, self.config.plan_vars, self.config.plan_classes])
    }

    /// Posterior logits of every timestep.
    ///
    /// # Shapes
    /// - summary `[batch, time, C]`, future `[batch, time, horizon, 42·4]` → `[batch·time, vars, classes]`
    pub fn posterior(&self, summary: Tensor<3>, future: Tensor<4>) -> Tensor<3> {
        let [b, l, h, _] = future.dims();
        let c = summary.dims()[2];
        let f = self.future_embed.forward(future);
        let x = Tensor::cat(vec![summary.reshape([b, l, 1, c]), f], 2).reshape([b * l, h + 1, c]);
        let x = x + self.posterior_positions.val().unsqueeze_dim(0);
        let x = self.posterior.forward(TransformerEncoderInput::new(x));
        let pooled = self.posterior_proj.forward(x).mean_dim(1); // [b·l, 1, plan_hidden]
        self.posterior_logits.forward(pooled).reshape([
            b * l,
            self.config.plan_vars,
            self.config.plan_classes,
        ])
    }

    /// The balanced categorical KL of every timestep (value KL(q ‖ p)).
    ///
    /// # Shapes
    /// - logits `[batch·time, vars, classes]` → `[batch, time]`
    pub fn kl(&self, q: Tensor<3>, p: Tensor<3>, b: usize, l: usize) -> Tensor<2> {
        let a = self.config.kl_balance;
        let prior_side = categorical_kl(q.clone().detach(), p.clone());
        let post_side = categorical_kl(q, p.detach());
        (prior_side.mul_scalar(a) + post_side.mul_scalar(1.0 - a)).reshape([b, l])
    }

    /// Forecast with plan one-hots `z` (`[batch·time, vars, classes]`).
    fn run(
        &self,
        x: &Inputs,
        obs: Tensor<4>,
        q: Tensor<4>,
        z: Tensor<3>,
        aux: bool,
    ) -> Result<ForecastOutput, ModelError> {
        let [b, l, _, _] = obs.dims();
        let [_, v, k] = z.dims();
        let token = self.plan_fc2.forward(gelu(self.plan_fc1.forward(z.reshape([b, l, v * k]))));
        let q = self.backbone.with_pose_query_bias(q, token);
        self.backbone.run_tokens(x, obs, q, aux, |f| f)
    }
}

impl Forecaster for Hulc {
    fn name(&self) -> &str {
        <HulcConfig as crate::MethodConfig>::NAME
    }
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.backbone.tokens(inputs)?;
        let e = self.backbone.observation_summary(&obs);
        let p = self.prior(e, self.goal.forward(inputs.text.clone()));
        let z = match self.config.test_plan {
            TestPlan::Mode => one_hot_max(p),
            TestPlan::Sample => straight_through_sample(p),
        };
        self.run(inputs, obs, q, z, aux)
    }
    fn forward_train(&self, batch: &Batch) -> Result<ForecastOutput, ModelError> {
        let x = &batch.inputs;
        let (obs, q) = self.backbone.tokens(x)?;
        let [b, l, _, _] = obs.dims();
        let e = self.backbone.observation_summary(&obs);
        let p = self.prior(e.clone(), self.goal.forward(x.text.clone()));
        let post = self.posterior(e, future_features(&batch.targets));
        let kl = self.kl(post.clone(), p, b, l);
        let mut out = self.run(x, obs, q, straight_through_sample(post), true)?;
        out.aux.plan_kl = Some(kl);
        Ok(out)
    }
    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        plan_loss(&self.backbone, self.config.kl_weight, batch, out)
    }
}

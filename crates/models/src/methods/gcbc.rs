//! GCBC, goal-conditioned behaviour cloning (Lynch et al., CoRL 2019, "Learning Latent Plans from
//! Play"; as re-implemented in `lukashermann/hulc`, `hulc/models/gcbc.py`) on the shared backbone
//! (docs/methods.md): the policy of the latent-plan model without a plan, conditioned on a latent
//! goal. The goal g = LN(MLP(language)) (`text_dim → goal_hidden → goal_hidden → goal_dim`, paper
//! preset 2048 / 32 as HULC's language goal) is projected to C and inserted as **one extra
//! observation token per timestep**, right after the language token (appendix: "extra
//! latent-space token in the autoregressive transformer"). The future frame cannot be the goal
//! (it is not available at test time), so the goal is the instruction — strictly LCBC. Loss:
//! L_base; there is no plan and no KL. HULC's CLIP-style auxiliary loss is not part of GCBC.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::Device;

use super::shared::{GoalEncoder, check_no_exo, check_sizes, shared_backbone};
use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPose, Exo2EgoPoseConfig};
use crate::layers::linear_default;
use crate::{Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`Gcbc`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GcbcConfig {
    /// The shared backbone (no Exo module, no ego reconstruction).
    pub backbone: Exo2EgoPoseConfig,
    /// Hidden width of the goal MLP (HULC: 2048).
    pub goal_hidden: usize,
    /// Latent goal size (HULC: 32).
    pub goal_dim: usize,
}

/// GCBC: the shared backbone with a latent-goal token.
#[derive(Module, Debug)]
pub struct Gcbc {
    /// The backbone, queries and heads.
    pub backbone: Exo2EgoPose,
    /// g = LN(MLP(language)).
    pub goal: GoalEncoder,
    /// `goal_dim → C`: the goal token.
    pub goal_proj: Linear,
    /// The config.
    #[module(skip)]
    pub config: GcbcConfig,
}

impl crate::MethodConfig for GcbcConfig {
    type Method = Gcbc;
    const NAME: &'static str = "gcbc";
    fn preset(name: &str) -> Result<Self, ModelError> {
        let backbone = shared_backbone(name, Self::NAME)?;
        let goal_hidden = if name == "tiny" { 128 } else { 2048 };
        Ok(GcbcConfig { backbone, goal_hidden, goal_dim: 32 })
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_sizes(Self::NAME, &[("goal_hidden", self.goal_hidden), ("goal_dim", self.goal_dim)])?;
        check_no_exo(&self.backbone, Self::NAME)
    }
    fn init(&self, device: &Device) -> Result<Gcbc, ModelError> {
        crate::MethodConfig::validate(self)?;
        let b = &self.backbone;
        Ok(Gcbc {
            backbone: b.init(device)?,
            goal: GoalEncoder::new(b.text_dim, self.goal_hidden, self.goal_dim, device),
            goal_proj: linear_default(self.goal_dim, b.hidden, true, device),
            config: self.clone(),
        })
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::MethodConfig::data_needs(&self.backbone)
    }
}

impl crate::Method for Gcbc {
    type Config = GcbcConfig;
    fn config(&self) -> &GcbcConfig {
        &self.config
    }
    /// Fits the shared backbone (the anchored validity's copy confidence).
    fn fit(mut self, stats: &crate::TrainStats) -> Self {
        self.backbone = crate::Method::fit(self.backbone, stats);
        self
    }
}

impl Forecaster for Gcbc {
    fn name(&self) -> &str {
        <GcbcConfig as crate::MethodConfig>::NAME
    }
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.backbone.tokens(inputs)?;
        let goal = self.goal_proj.forward(self.goal.forward(inputs.text.clone()));
        let obs = self.backbone.with_obs_token(obs, goal);
        self.backbone.run_tokens(inputs, obs, q, aux, |f| f)
    }
    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        self.backbone.loss(batch, out)
    }
}

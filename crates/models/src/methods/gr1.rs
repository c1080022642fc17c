//! GR-1 (Wu et al., ICLR 2024, `bytedance/GR-1`) on the shared backbone (docs/methods.md): the
//! backbone already is GR-1's GPT-2 with its perceiver resamplers, masking and query layout, so
//! the method is the shared backbone with GR-1's forward-prediction head on: ego frame queries,
//! the MAE-style decoder (2 ViT blocks) and the per-patch-normalised MSE of the ego frame three
//! steps ahead, weight 1.0 (appendix: "SmoothL1 + BCE pose/validity losses + MAE decoder depth 2
//! reconstructing the future 3rd ego frame with MSE, coef 1.0"). Loss: λ_P L_P + λ_va L_va + L_E.
//! The decoder is a training head only; the forecast reads the pose queries. This is the same
//! network as Exo2EgoPose's Table 2 row "no Exo".

use burn::module::Module;
use burn::tensor::Device;

use super::shared::{check_no_exo, shared_backbone};
use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPose, Exo2EgoPoseConfig};
use crate::{Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`Gr1`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gr1Config {
    /// The shared backbone (no Exo module; `ego_recon` on).
    pub backbone: Exo2EgoPoseConfig,
}

/// GR-1: the shared backbone with ego frame reconstruction.
#[derive(Module, Debug)]
pub struct Gr1 {
    /// The backbone, queries, heads and ego decoder.
    pub backbone: Exo2EgoPose,
    /// The config.
    #[module(skip)]
    pub config: Gr1Config,
}

impl crate::MethodConfig for Gr1Config {
    type Method = Gr1;
    const NAME: &'static str = "gr1";
    fn preset(name: &str) -> Result<Self, ModelError> {
        Ok(Gr1Config { backbone: shared_backbone(name, Self::NAME)?.with_ego_recon(true) })
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_no_exo(&self.backbone, Self::NAME)
    }
    fn init(&self, device: &Device) -> Result<Gr1, ModelError> {
        crate::MethodConfig::validate(self)?;
        Ok(Gr1 { backbone: self.backbone.init(device)?, config: self.clone() })
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::MethodConfig::data_needs(&self.backbone)
    }
}

impl crate::Method for Gr1 {
    type Config = Gr1Config;
    fn config(&self) -> &Gr1Config {
        &self.config
    }
    /// Fits the shared backbone (the anchored validity's copy confidence).
    fn fit(mut self, stats: &crate::TrainStats) -> Self {
        self.backbone = crate::Method::fit(self.backbone, stats);
        self
    }
}

impl Forecaster for Gr1 {
    fn name(&self) -> &str {
        <Gr1Config as crate::MethodConfig>::NAME
    }
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        self.backbone.forward(inputs, aux)
    }
    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        self.backbone.loss(batch, out)
    }
}

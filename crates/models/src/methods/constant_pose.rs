//! Constant pose (docs/design.md §5): repeats the pose observed at each window position over the
//! horizon; validity logits ±10 from the observed validity. No parameters.

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::{DataNeeds, Lengths, Method, MethodConfig, baseline_loss, baseline_preset, check_lengths, check_pose,
    observed_validity_logits};
use crate::error::ModelError;
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`ConstantPose`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ConstantPoseConfig {
    /// Window length and horizon.
    #[serde(flatten)]
    pub lengths: Lengths,
}

impl ConstantPoseConfig {
    /// The config for horizon `horizon` (window 10).
    pub fn with_horizon(horizon: usize) -> Self {
        ConstantPoseConfig { lengths: Lengths { horizon, ..Lengths::default() } }
    }
}

impl MethodConfig for ConstantPoseConfig {
    type Method = ConstantPose;
    const NAME: &'static str = "constant-pose";
    fn preset(name: &str) -> Result<Self, ModelError> {
        baseline_preset(name, Self::NAME)?;
        Ok(Self::default())
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_lengths(self.lengths.seq_len, self.lengths.horizon)
    }
    fn init(&self, _device: &Device) -> Result<ConstantPose, ModelError> {
        self.validate()?;
        Ok(ConstantPose { horizon: self.lengths.horizon, config: *self })
    }
    fn data_needs(&self) -> DataNeeds {
        DataNeeds { seq_len: self.lengths.seq_len, horizon: self.lengths.horizon, features: None }
    }
}

/// Repeats the last observation.
#[derive(Module, Debug)]
pub struct ConstantPose {
    /// Forecast horizon T̄.
    pub horizon: usize,
    /// The config.
    #[module(skip)]
    pub config: ConstantPoseConfig,
}

impl ConstantPose {
    /// The method for horizon `horizon`.
    pub fn new(horizon: usize) -> Self {
        ConstantPose { horizon, config: ConstantPoseConfig::with_horizon(horizon) }
    }
}

impl Method for ConstantPose {
    type Config = ConstantPoseConfig;
    fn config(&self) -> &ConstantPoseConfig {
        &self.config
    }
}

impl Forecaster for ConstantPose {
    fn name(&self) -> &str {
        ConstantPoseConfig::NAME
    }

    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
    fn forward(&self, inputs: &Inputs, _aux: bool) -> Result<ForecastOutput, ModelError> {
        let [b, l, j, _] = check_pose(inputs)?;
        let h = self.horizon;
        let pose = inputs.pose.clone().reshape([b, l, 1, j, 3]).expand([b, l, h, j, 3]);
        Ok(ForecastOutput { pose, validity_logits: observed_validity_logits(inputs, h), aux: AuxOutput::default() })
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        baseline_loss(batch, out)
    }
}

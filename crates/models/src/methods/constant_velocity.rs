//! Constant velocity (docs/design.md §5): `pred_k = s_t + k · (s_t − s_{t−1})` per joint; where
//! either observation of a joint is invalid, or there is only one observation, that joint falls
//! back to constant pose. Validity logits ±10 from the observed validity. No parameters.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::{DataNeeds, Lengths, Method, MethodConfig, baseline_loss, baseline_preset, check_lengths, check_pose,
    observed_validity_logits};
use crate::error::ModelError;
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`ConstantVelocity`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ConstantVelocityConfig {
    /// Window length and horizon.
    #[serde(flatten)]
    pub lengths: Lengths,
}

impl MethodConfig for ConstantVelocityConfig {
    type Method = ConstantVelocity;
    const NAME: &'static str = "constant-velocity";
    fn preset(name: &str) -> Result<Self, ModelError> {
        baseline_preset(name, Self::NAME)?;
        Ok(Self::default())
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_lengths(self.lengths.seq_len, self.lengths.horizon)
    }
    fn init(&self, _device: &Device) -> Result<ConstantVelocity, ModelError> {
        self.validate()?;
        Ok(ConstantVelocity { horizon: self.lengths.horizon, config: *self })
    }
    fn data_needs(&self) -> DataNeeds {
        DataNeeds { seq_len: self.lengths.seq_len, horizon: self.lengths.horizon, features: None }
    }
}

/// Extrapolates the last displacement.
#[derive(Module, Debug)]
pub struct ConstantVelocity {
    /// Forecast horizon T̄.
    pub horizon: usize,
    /// The config.
    #[module(skip)]
    pub config: ConstantVelocityConfig,
}

impl ConstantVelocity {
    /// The method for horizon `horizon`.
    pub fn new(horizon: usize) -> Self {
        ConstantVelocity {
            horizon,
            config: ConstantVelocityConfig { lengths: Lengths { horizon, ..Lengths::default() } },
        }
    }
}

impl Method for ConstantVelocity {
    type Config = ConstantVelocityConfig;
    fn config(&self) -> &ConstantVelocityConfig {
        &self.config
    }
}

impl Forecaster for ConstantVelocity {
    fn name(&self) -> &str {
        ConstantVelocityConfig::NAME
    }

    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
    fn forward(&self, inputs: &Inputs, _aux: bool) -> Result<ForecastOutput, ModelError> {
        let [b, l, j, _] = check_pose(inputs)?;
        let h = self.horizon;
        let device = inputs.pose.device();
        let pose = inputs.pose.clone();
        let valid = inputs.pose_valid.clone(); // [b, l, j]
        let (prev, prev_valid) = if l > 1 {
            (
                Tensor::cat(vec![pose.clone().narrow(1, 0, 1), pose.clone().narrow(1, 0, l - 1)], 1),
                Tensor::cat(vec![Tensor::zeros([b, 1, j], &device), valid.clone().narrow(1, 0, l - 1)], 1),
            )
        } else {
            (pose.clone(), Tensor::zeros([b, 1, j], &device))
        };
        let both = (valid * prev_valid).reshape([b, l, j, 1]);
        let vel = (pose.clone() - prev) * both; // [b, l, j, 3]
        let ks: Vec<f32> = (1..=h).map(|k| k as f32).collect();
        let k = Tensor::<1>::from_data(TensorData::new(ks, [h]), &device).reshape([1, 1, h, 1, 1]);
        let pred = pose.reshape([b, l, 1, j, 3]) + vel.reshape([b, l, 1, j, 3]) * k;
        Ok(ForecastOutput { pose: pred, validity_logits: observed_validity_logits(inputs, h), aux: AuxOutput::default() })
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        baseline_loss(batch, out)
    }
}

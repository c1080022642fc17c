//! Constant velocity (docs/design.md §5): `pred_k = s_t + k · (s_t − s_{t−1})` per joint; where
//! either observation of a joint is invalid, or there is only one observation, that joint falls
//! back to constant pose. Validity logits ±10 from the observed validity. No parameters.

use burn::tensor::{Tensor, TensorData};

use super::{baseline_loss, check_pose, observed_validity_logits};
use crate::MethodConfig;
use crate::error::ModelError;
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, LossReport};

lengths_only_method!(
    /// Extrapolates the last displacement.
    ConstantVelocity,
    ConstantVelocityConfig,
    "constant-velocity"
);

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

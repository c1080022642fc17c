//! The non-learned baselines of Table 1 and DESIGN.md §5 on the `models::Forecaster` trait:
//! random forecasting and constant velocity (constant pose is `models::constant::ConstantPose`).
//!
//! - [`RandomUniform`]: every joint of every future step drawn uniformly in the per-axis range
//!   (x, y, z separately, over all joints) of the valid joints of the training split; seeded
//!   (SplitMix64), the draws follow the order of the forward calls.
//! - [`ConstantVelocity`]: the last displacement (between the last two observations)
//!   extrapolated linearly; where either observation of a joint is invalid, or there is only one
//!   observation, that joint falls back to constant pose.
//!
//! Both score validity as ±10 logits of the last observed validity (random: 0 logits).

use std::sync::Mutex;

use burn::tensor::{Tensor, TensorData};
use models::constant::{ConstantPose, check_pose, observed_validity_logits};
use models::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, JOINTS, LossReport, ModelError};

use crate::data::SplitData;
use datasets::rng::SplitMix64;

/// Constant velocity: `pred_k = s_t + k · (s_t − s_{t−1})` per joint, constant pose where a
/// displacement is not available.
#[derive(Debug, Clone, Copy)]
pub struct ConstantVelocity {
    /// Forecast horizon T̄.
    pub horizon: usize,
}

impl Forecaster for ConstantVelocity {
    fn name(&self) -> &str {
        "constant-velocity"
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
        Ok(ForecastOutput {
            pose: pred,
            validity_logits: observed_validity_logits(inputs, h),
            aux: AuxOutput::default(),
        })
    }

    fn loss(&self, batch: &Batch, output: &ForecastOutput) -> Result<LossReport, ModelError> {
        ConstantPose { horizon: self.horizon }.loss(batch, output)
    }
}

/// Random forecasting: uniform in the per-axis range of the valid training joints (metres).
#[derive(Debug)]
pub struct RandomUniform {
    /// Forecast horizon T̄.
    pub horizon: usize,
    /// Lower bound per axis, metres.
    pub lo: [f32; 3],
    /// Upper bound per axis, metres.
    pub hi: [f32; 3],
    rng: Mutex<SplitMix64>,
}

impl RandomUniform {
    /// A forecaster drawing in `[lo, hi]` (metres, per axis) from `seed`.
    pub fn new(horizon: usize, lo: [f32; 3], hi: [f32; 3], seed: u64) -> Self {
        RandomUniform { horizon, lo, hi, rng: Mutex::new(SplitMix64::new(seed)) }
    }

    /// The per-axis range of every valid joint of `train` (metres).
    pub fn fit(train: &SplitData, seed: u64) -> Self {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for e in &train.episodes {
            for (p, v) in e.episode.poses.iter().zip(&e.episode.valid) {
                for j in 0..JOINTS {
                    if v[j] {
                        for c in 0..3 {
                            lo[c] = lo[c].min(p[j][c] / 1000.0);
                            hi[c] = hi[c].max(p[j][c] / 1000.0);
                        }
                    }
                }
            }
        }
        if lo[0] > hi[0] {
            (lo, hi) = ([0.0; 3], [0.0; 3]);
        }
        Self::new(train.dims.spec.horizon, lo, hi, seed)
    }
}

impl Forecaster for RandomUniform {
    fn name(&self) -> &str {
        "random"
    }

    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
    fn forward(&self, inputs: &Inputs, _aux: bool) -> Result<ForecastOutput, ModelError> {
        let [b, l, j, _] = check_pose(inputs)?;
        let h = self.horizon;
        let n = b * l * h * j;
        let mut v = Vec::with_capacity(n * 3);
        {
            let mut rng = self.rng.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            for _ in 0..n {
                for c in 0..3 {
                    let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
                    v.push(self.lo[c] + u * (self.hi[c] - self.lo[c]));
                }
            }
        }
        let device = inputs.pose.device();
        let pose = Tensor::from_data(TensorData::new(v, [b, l, h, j, 3]), &device);
        let validity_logits = Tensor::zeros([b, l, h, j], &device);
        Ok(ForecastOutput { pose, validity_logits, aux: AuxOutput::default() })
    }

    fn loss(&self, batch: &Batch, output: &ForecastOutput) -> Result<LossReport, ModelError> {
        ConstantPose { horizon: self.horizon }.loss(batch, output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    fn inputs(pose: Vec<f32>, valid: Vec<f32>, l: usize) -> Inputs {
        let d = Device::flex();
        Inputs {
            text: Tensor::zeros([1, 4], &d),
            mae: Tensor::zeros([1, l, 1, 1], &d),
            dino: Tensor::zeros([1, l, 1, 1], &d),
            pose: Tensor::from_data(TensorData::new(pose, [1, l, JOINTS, 3]), &d),
            pose_valid: Tensor::from_data(TensorData::new(valid, [1, l, JOINTS]), &d),
            step_mask: Tensor::ones([1, l], &d),
        }
    }

    #[test]
    fn constant_velocity_extrapolates_and_falls_back() {
        // Two steps: joint j at x = j at t0 and x = j + 1 at t1; joint 5 invalid at t0.
        let mut pose = vec![0f32; 2 * JOINTS * 3];
        let mut valid = vec![1f32; 2 * JOINTS];
        for j in 0..JOINTS {
            pose[j * 3] = j as f32;
            pose[(JOINTS + j) * 3] = j as f32 + 1.0;
        }
        valid[5] = 0.0;
        let out = ConstantVelocity { horizon: 3 }.forward(&inputs(pose, valid, 2), false).expect("forward");
        let p: Vec<f32> = out.pose.into_data().to_vec().expect("f32");
        let at = |t: usize, k: usize, j: usize| p[((t * 3 + k) * JOINTS + j) * 3];
        // Position 1, step k (0-based): x = j + 1 + (k + 1).
        assert_eq!(at(1, 0, 0), 2.0);
        assert_eq!(at(1, 2, 7), 11.0);
        // Joint 5: invalid previous observation → constant pose.
        assert_eq!(at(1, 2, 5), 6.0);
        // Position 0 has no previous observation → constant pose.
        assert_eq!(at(0, 2, 7), 7.0);
    }

    #[test]
    fn random_stays_in_range_and_is_seeded() {
        let r = RandomUniform::new(2, [-1.0, 0.0, 0.5], [1.0, 0.1, 0.6], 3);
        let x = inputs(vec![0.0; JOINTS * 3], vec![1.0; JOINTS], 1);
        let a: Vec<f32> = r.forward(&x, false).expect("fwd").pose.into_data().to_vec().expect("f32");
        assert!(a.chunks(3).all(|p| (-1.0..=1.0).contains(&p[0])
            && (0.0..=0.1).contains(&p[1])
            && (0.5..=0.6).contains(&p[2])));
        let r2 = RandomUniform::new(2, [-1.0, 0.0, 0.5], [1.0, 0.1, 0.6], 3);
        let b: Vec<f32> = r2.forward(&x, false).expect("fwd").pose.into_data().to_vec().expect("f32");
        assert_eq!(a, b);
    }
}

//! Random forecasting (Table 1, docs/design.md §5): every joint of every future step drawn
//! uniformly in the per-axis range (x, y, z separately, over all joints) of the valid joints of
//! the training split. The range is fitted once before training ([`Method::fit`]) and kept in the
//! checkpoint as a 6-value tensor `[min xyz, max xyz]` in metres; the draws come from SplitMix64
//! seeded by the config and follow the order of the forward calls. Validity logits are 0.

use std::sync::{Arc, Mutex};

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use util::rng::SplitMix64;

use super::{
    DataNeeds, Lengths, Method, MethodConfig, TrainStats, baseline_loss, baseline_preset, check_lengths,
    check_pose,
};
use crate::error::ModelError;
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, LossReport};

/// Config of [`RandomUniform`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct RandomUniformConfig {
    /// Window length and horizon.
    #[serde(flatten)]
    pub lengths: Lengths,
    /// Seed of the draws.
    pub seed: u64,
}

impl MethodConfig for RandomUniformConfig {
    type Method = RandomUniform;
    const NAME: &'static str = "random";
    fn preset(name: &str) -> Result<Self, ModelError> {
        baseline_preset(name, Self::NAME)?;
        Ok(Self::default())
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_lengths(self.lengths.seq_len, self.lengths.horizon)
    }
    fn init(&self, device: &Device) -> Result<RandomUniform, ModelError> {
        self.validate()?;
        Ok(RandomUniform::new(*self, [0.0; 3], [0.0; 3], device))
    }
    fn data_needs(&self) -> DataNeeds {
        DataNeeds {
            seq_len: self.lengths.seq_len,
            horizon: self.lengths.horizon,
            features: None,
            exo_bank: None,
        }
    }
}

/// Uniform draws in the fitted range.
#[derive(Module, Debug)]
pub struct RandomUniform {
    /// `[min x, min y, min z, max x, max y, max z]`, metres (fitted, not trained).
    pub range: Param<Tensor<1>>,
    /// The config.
    #[module(skip)]
    pub config: RandomUniformConfig,
    #[module(skip)]
    rng: Arc<Mutex<SplitMix64>>,
}

impl RandomUniform {
    /// A forecaster drawing in `[lo, hi]` (metres, per axis) with the config's seed.
    pub fn new(config: RandomUniformConfig, lo: [f32; 3], hi: [f32; 3], device: &Device) -> Self {
        let v: Vec<f32> = lo.iter().chain(&hi).copied().collect();
        RandomUniform {
            range: Param::from_tensor(Tensor::from_data(TensorData::new(v, [6]), device)),
            config,
            rng: Arc::new(Mutex::new(SplitMix64::new(config.seed))),
        }
    }

    /// The range `(lo, hi)` per axis, metres.
    pub fn bounds(&self) -> Result<([f32; 3], [f32; 3]), ModelError> {
        let v: Vec<f32> = self
            .range
            .val()
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .map_err(|e| ModelError::Tensor(format!("range: {e:?}")))?;
        if v.len() != 6 {
            return Err(ModelError::Shape { name: "range", got: vec![v.len()], expected: vec![6] });
        }
        Ok(([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
    }
}

impl Method for RandomUniform {
    type Config = RandomUniformConfig;
    fn config(&self) -> &RandomUniformConfig {
        &self.config
    }
    fn fit(self, stats: &TrainStats) -> Self {
        let device = self.range.val().device();
        RandomUniform::new(self.config, stats.joints_min_m, stats.joints_max_m, &device)
    }
}

impl Forecaster for RandomUniform {
    fn name(&self) -> &str {
        RandomUniformConfig::NAME
    }

    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
    fn forward(&self, inputs: &Inputs, _aux: bool) -> Result<ForecastOutput, ModelError> {
        let [b, l, j, _] = check_pose(inputs)?;
        let h = self.config.lengths.horizon;
        let (lo, hi) = self.bounds()?;
        let n = b * l * h * j;
        let mut v = Vec::with_capacity(n * 3);
        {
            let mut rng = self.rng.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            for _ in 0..n {
                for c in 0..3 {
                    let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
                    v.push(lo[c] + u * (hi[c] - lo[c]));
                }
            }
        }
        let device = inputs.pose.device();
        let pose = Tensor::from_data(TensorData::new(v, [b, l, h, j, 3]), &device);
        let validity_logits = Tensor::zeros([b, l, h, j], &device);
        Ok(ForecastOutput { pose, validity_logits, aux: AuxOutput::default() })
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        baseline_loss(batch, out)
    }
}

//! Camera-stabilised figures (docs/forecast-format.md, "Camera-stabilised figures"): the
//! root-aligned MPJPE, absolute MPJPE and MPJVE of [`crate::metrics`] with the prediction and the
//! ground truth of every future step moved into the ego camera of frame t.
//!
//! Every pose of a forecast is in the ego camera of its own frame (docs/design.md §2), so the
//! per-frame MPJVE's displacement `s_k − s_{k−1}` joins two cameras: on a head-mounted camera it
//! measures the head's motion as much as the hand's. With the world→camera extrinsics
//! `E_t = [R_t | t_t]` of frame t and `E_{t+k}` of frame t+k, each joint p of step k becomes
//! `p' = R_t R_{t+k}ᵀ (p − t_{t+k}) + t_t` (mm); the last observation is in frame t already. The
//! figures are then those of [`crate::metrics`] on the moved poses, pooled the same way.
//!
//! Both poses of one step go through the same rigid transform, which keeps distances, so the
//! stabilised MPJPE and absolute MPJPE equal the per-frame ones up to rounding; only the MPJVE,
//! whose displacements join two steps, changes. The figures are `None` unless every sample carries
//! its `ego_extrinsics`.

use super::{
    Forecast, ForecastSample, Mean, MetricsError, Pose64, Step, absolute_errors, aligned_errors, p64,
    velocity_errors,
};
use crate::camera::Rigid;
use crate::joints::{Hand, NUM_JOINTS, Pose, Validity};
use serde::{Deserialize, Serialize};

/// The camera-stabilised figures of a set of forecasts; `None` when a sample has no
/// `ego_extrinsics` or nothing was counted. The field names are the keys of `score --json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StabilisedScores {
    /// Root-aligned MPJPE in the ego camera of frame t, mm (equals the per-frame MPJPE).
    pub stabilised_mpjpe_mm: Option<f64>,
    /// Absolute MPJPE in the ego camera of frame t, mm (equals the per-frame absolute MPJPE).
    pub stabilised_mpjpe_abs_mm: Option<f64>,
    /// MPJVE with every displacement in the ego camera of frame t, mm.
    pub stabilised_mpjve_mm: Option<f64>,
}

/// The transform that moves a point of the ego camera of frame t+k into the ego camera of frame
/// t: `x ↦ R_t R_{t+k}ᵀ (x − t_{t+k}) + t_t`, from the world→camera extrinsics of both frames.
pub fn camera_t_from_camera_k(ego_t: &Rigid, ego_k: &Rigid) -> Rigid {
    ego_t.compose(&ego_k.inverse())
}

fn moved(to_t: &Rigid, p: &Pose) -> Pose64 {
    std::array::from_fn(|j| to_t.apply(p64(&p[j])))
}

/// Accumulates the camera-stabilised figures over samples.
#[derive(Debug, Clone)]
pub struct StabilisedAccumulator {
    horizon: usize,
    /// Samples added without `ego_extrinsics`: the figures are `None` when there is one.
    without_extrinsics: usize,
    mpjpe: Mean,
    abs: Mean,
    mpjve: Mean,
}

impl StabilisedAccumulator {
    /// An empty accumulator for forecasts of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        StabilisedAccumulator {
            horizon,
            without_extrinsics: 0,
            mpjpe: Mean::default(),
            abs: Mean::default(),
            mpjve: Mean::default(),
        }
    }

    /// Adds one stored forecast sample; one without `ego_extrinsics` leaves every figure `None`.
    pub fn add_sample(&mut self, s: &ForecastSample) -> Result<(), MetricsError> {
        match &s.ego_extrinsics {
            Some(e) => self.add(&s.pred, &s.gt, &s.gt_valid, &s.last_obs, &s.last_obs_valid, e),
            None => {
                Forecast::new(self.horizon, &s.pred, &s.gt, &s.gt_valid, &s.last_obs, &s.last_obs_valid)?;
                self.without_extrinsics += 1;
                Ok(())
            }
        }
    }

    /// Adds one forecast (`pred`, `gt`, `gt_valid` per future step, each pose in the ego camera of
    /// its own frame) with `ego_extrinsics`, the world→ego-camera transforms of frame t and of
    /// each future step (`horizon + 1` entries).
    pub fn add(
        &mut self,
        pred: &[Pose],
        gt: &[Pose],
        gt_valid: &[Validity],
        last_obs: &Pose,
        last_obs_valid: &Validity,
        ego_extrinsics: &[Rigid],
    ) -> Result<(), MetricsError> {
        let f = Forecast::new(self.horizon, pred, gt, gt_valid, last_obs, last_obs_valid)?;
        if ego_extrinsics.len() != self.horizon + 1 {
            return Err(MetricsError::Extrinsics { got: ego_extrinsics.len(), expected: self.horizon + 1 });
        }
        let ego_t = &ego_extrinsics[0];
        let last: Pose64 = std::array::from_fn(|j| p64(&last_obs[j]));
        let mut previous: (Pose64, Pose64) = (last, last);
        for k in 0..f.horizon() {
            let to_t = camera_t_from_camera_k(ego_t, &ego_extrinsics[k + 1]);
            let (p, g, v) = f.step(k);
            let now = (moved(&to_t, p), moved(&to_t, g));
            let step: Step<'_, Pose64> = (&now.0, &now.1, v);
            for hand in Hand::BOTH {
                aligned_errors(hand, step, |_, e| self.mpjpe.push(e));
            }
            absolute_errors(step, |e| self.abs.push(e));
            let (_, _, vp) = f.previous(k);
            velocity_errors(0..NUM_JOINTS, step, (&previous.0, &previous.1, vp), |e| self.mpjve.push(e));
            previous = now;
        }
        Ok(())
    }

    /// Merges another accumulator of the same horizon.
    ///
    /// # Panics
    /// If the horizons differ (an internal invariant).
    pub fn merge(&mut self, other: &StabilisedAccumulator) {
        assert_eq!(self.horizon, other.horizon, "merging accumulators of different horizons");
        self.without_extrinsics += other.without_extrinsics;
        self.mpjpe.merge(&other.mpjpe);
        self.abs.merge(&other.abs);
        self.mpjve.merge(&other.mpjve);
    }

    /// The pooled figures; all `None` when a sample had no `ego_extrinsics`.
    pub fn finish(&self) -> StabilisedScores {
        let all = self.without_extrinsics == 0;
        StabilisedScores {
            stabilised_mpjpe_mm: self.mpjpe.get().filter(|_| all),
            stabilised_mpjpe_abs_mm: self.abs.get().filter(|_| all),
            stabilised_mpjve_mm: self.mpjve.get().filter(|_| all),
        }
    }
}

#[cfg(test)]
mod tests;

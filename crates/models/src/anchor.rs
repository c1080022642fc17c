//! The last valid value of every joint in a window: the anchor of the anchored pose output
//! (`ŝ_{t+k} = s̃_t + Δ̂_k`, docs/model.md) and the honest constant-pose / constant-velocity
//! baselines (docs/design.md §5).
//!
//! For window position t and joint j, `s̃_t[j]` is the pose of j at the latest position t' ≤ t
//! where j was valid (padding positions are never valid). A joint never seen in positions 0..t
//! falls back, in this order, to the last valid value of its hand's wrist, to the mean of the
//! last valid values of its hand's seen joints, and to the camera origin when no joint of its
//! hand was seen. [`LastValid`] also keeps, per joint, the position of that value and the one
//! before it (for a velocity from the last two valid values).

use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::error::ModelError;
use crate::exo2egopose::Exo2EgoPose;
use crate::{HAND_JOINTS, Inputs, JOINTS};

/// The wrists (right, left).
pub const WRISTS: [usize; 2] = [20, 41];

/// Last valid values of a batch on the host (metres, flattened row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct LastValid {
    /// Batch size and window length.
    pub dims: [usize; 2],
    /// s̃ with the fallback applied: `[batch, time, 42, 3]`.
    pub value: Vec<f32>,
    /// 1 where the joint itself was seen at or before the position: `[batch, time, 42]`.
    pub seen: Vec<f32>,
    /// 1 where some joint of the hand was seen (the fallback has a reference): `[batch, time, 2]`.
    pub hand_seen: Vec<f32>,
    /// Window position of the last valid value (meaningful where `seen`): `[batch, time, 42]`.
    pub last_pos: Vec<f32>,
    /// The valid value before the last one: `[batch, time, 42, 3]`.
    pub prev_value: Vec<f32>,
    /// 1 where such a previous value exists: `[batch, time, 42]`.
    pub prev_seen: Vec<f32>,
    /// Its window position: `[batch, time, 42]`.
    pub prev_pos: Vec<f32>,
    /// The validity-history code of each joint at each position
    /// (`validity_history::HistoryKey::code`): `[batch, time, 42]`.
    pub history: Vec<u32>,
}

impl LastValid {
    /// Computes the last valid values from host arrays: `pose` `[b, l, 42, 3]`, `valid`
    /// `[b, l, 42]` (0/1).
    pub fn from_host(pose: &[f32], valid: &[f32], b: usize, l: usize) -> Self {
        let n = b * l * JOINTS;
        let mut lv = LastValid {
            dims: [b, l],
            value: vec![0.0; n * 3],
            seen: vec![0.0; n],
            hand_seen: vec![0.0; b * l * 2],
            last_pos: vec![0.0; n],
            prev_value: vec![0.0; n * 3],
            prev_seen: vec![0.0; n],
            prev_pos: vec![0.0; n],
            history: Vec::with_capacity(n),
        };
        for bi in 0..b {
            let rows = &valid[bi * l * JOINTS..(bi + 1) * l * JOINTS];
            lv.history.extend(crate::validity_history::window_keys(rows, l).into_iter().flatten());
            // Running state per joint: (last value, its position), (previous value, position).
            let mut last: [Option<([f32; 3], usize)>; JOINTS] = [None; JOINTS];
            let mut prev: [Option<([f32; 3], usize)>; JOINTS] = [None; JOINTS];
            for t in 0..l {
                let row = bi * l + t;
                for j in 0..JOINTS {
                    let k = row * JOINTS + j;
                    if valid[k] > 0.5 {
                        prev[j] = last[j];
                        last[j] = Some(([pose[k * 3], pose[k * 3 + 1], pose[k * 3 + 2]], t));
                    }
                }
                for j in 0..JOINTS {
                    let k = row * JOINTS + j;
                    if let Some((p, at)) = last[j] {
                        lv.value[k * 3..k * 3 + 3].copy_from_slice(&p);
                        lv.seen[k] = 1.0;
                        lv.last_pos[k] = at as f32;
                    }
                    if let Some((p, at)) = prev[j] {
                        lv.prev_value[k * 3..k * 3 + 3].copy_from_slice(&p);
                        lv.prev_seen[k] = 1.0;
                        lv.prev_pos[k] = at as f32;
                    }
                }
                for (h, &wrist) in WRISTS.iter().enumerate() {
                    let joints = h * HAND_JOINTS..(h + 1) * HAND_JOINTS;
                    let seen: Vec<[f32; 3]> =
                        joints.clone().filter_map(|j| last[j].map(|(p, _)| p)).collect();
                    if seen.is_empty() {
                        continue;
                    }
                    lv.hand_seen[row * 2 + h] = 1.0;
                    let reference = last[wrist].map(|(p, _)| p).unwrap_or_else(|| {
                        let m = seen.len() as f32;
                        std::array::from_fn(|c| seen.iter().map(|p| p[c]).sum::<f32>() / m)
                    });
                    for j in joints.filter(|&j| last[j].is_none()) {
                        let k = row * JOINTS + j;
                        lv.value[k * 3..k * 3 + 3].copy_from_slice(&reference);
                    }
                }
            }
        }
        lv
    }

    /// The last valid values of `inputs` (read back to the host; they carry no gradient).
    pub fn of(inputs: &Inputs) -> Result<Self, ModelError> {
        let [b, l, _, _] = inputs.pose.dims();
        let read = |t: Tensor<3>| -> Result<Vec<f32>, ModelError> {
            t.into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .map_err(|e| ModelError::Tensor(format!("{e:?}")))
        };
        let pose = read(inputs.pose.clone().reshape([b, l, JOINTS * 3]))?;
        let valid = read(inputs.pose_valid.clone())?;
        Ok(Self::from_host(&pose, &valid, b, l))
    }

    /// `value` as a tensor `[batch, time, 42, 3]`.
    pub fn value_tensor(&self, device: &Device) -> Tensor<4> {
        let [b, l] = self.dims;
        Tensor::from_data(TensorData::new(self.value.clone(), [b, l, JOINTS, 3]), device)
    }

    /// `seen` as a tensor `[batch, time, 42]`.
    pub fn seen_tensor(&self, device: &Device) -> Tensor<3> {
        let [b, l] = self.dims;
        Tensor::from_data(TensorData::new(self.seen.clone(), [b, l, JOINTS]), device)
    }

    /// `hand_seen` spread to the joints of each hand, `[batch, time, 42]`.
    pub fn hand_seen_tensor(&self, device: &Device) -> Tensor<3> {
        let [b, l] = self.dims;
        let v: Vec<f32> = (0..b * l)
            .flat_map(|row| (0..JOINTS).map(move |j| (row, j / HAND_JOINTS)))
            .map(|(row, h)| self.hand_seen[row * 2 + h])
            .collect();
        Tensor::from_data(TensorData::new(v, [b, l, JOINTS]), device)
    }
}

/// What the heads add their outputs to: the pose anchor s̃_t (`None` for
/// `pose_output = "absolute"`) and each joint's validity at t (`None` for
/// `validity_output = "free"`).
#[derive(Debug, Clone, Default)]
pub struct Anchors {
    /// s̃_t: `[batch, time, 42, 3]`.
    pub pose: Option<Tensor<4>>,
    /// 1 where the joint is valid at the position itself: `[batch, time, 42]`.
    pub validity: Option<Tensor<3>>,
    /// The validity-history prior's logit offsets (`validity_output = "history"` only):
    /// `[batch, time, T̄, 42]`.
    pub validity_prior: Option<Tensor<4>>,
}

impl Anchors {
    /// The anchors of window positions `start..start + len` only.
    pub fn narrow(self, start: usize, len: usize) -> Anchors {
        Anchors {
            pose: self.pose.map(|p| p.narrow(1, start, len)),
            validity: self.validity.map(|v| v.narrow(1, start, len)),
            validity_prior: self.validity_prior.map(|v| v.narrow(1, start, len)),
        }
    }
}

impl LastValid {
    /// 1 where the joint is valid at the position itself (its last valid value is from there),
    /// `[batch, time, 42]`.
    pub fn valid_now_tensor(&self, device: &Device) -> Tensor<3> {
        let [b, l] = self.dims;
        let v: Vec<f32> = (0..b * l * JOINTS)
            .map(|k| {
                let t = (k / JOINTS) % l;
                f32::from(self.seen[k] > 0.5 && self.last_pos[k] == t as f32)
            })
            .collect();
        Tensor::from_data(TensorData::new(v, [b, l, JOINTS]), device)
    }
}

impl Exo2EgoPose {
    /// The validity-history prior's offsets of `lv`'s history codes (`validity_output =
    /// "history"`; `None` otherwise): the fitted row of each code, the zero row for a code the
    /// prior has none for.
    ///
    /// # Shapes
    /// - output: `[batch, time, T̄, 42]`
    pub fn validity_prior_of(&self, lv: &LastValid, device: &Device) -> Option<Tensor<4>> {
        let (codes, table) = (self.validity_prior_codes.as_ref()?, self.validity_prior.as_ref()?);
        let codes: Vec<i64> =
            codes.val().into_data().convert::<i64>().try_to_vec::<i64>().expect("i64 after convert");
        let filled = &codes[..codes.iter().take_while(|&&c| c >= 0).count()];
        let none = codes.len() as i64;
        let rows: Vec<i64> = lv
            .history
            .iter()
            .map(|&c| filled.binary_search(&i64::from(c)).map_or(none, |i| i as i64))
            .collect();
        let [b, l] = lv.dims;
        let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [b * l * JOINTS]), device);
        let table = table.val();
        let h = table.dims()[1];
        Some(table.select(0, rows).reshape([b, l, JOINTS, h]).swap_dims(2, 3))
    }

    /// The anchors of the outputs ([`Anchors`]): for the pose, each joint's last valid value in
    /// the window (`anchor::LastValid`), where a joint not seen yet takes its hand's reference
    /// plus the learned `anchor_relative` offset and a joint whose hand was not seen the learned
    /// `anchor_absolute` position (both zero at init, so the untrained model forecasts exactly
    /// what the constant-pose baseline does); for the validity, the validity at t.
    ///
    /// # Shapes
    /// - output: pose `[batch, time, 42, 3]`, validity `[batch, time, 42]`
    pub fn anchor(&self, x: &Inputs) -> Result<Anchors, ModelError> {
        let anchored = self.anchor_relative.is_some() || self.validity_copy.is_some();
        if !anchored {
            return Ok(Anchors::default());
        }
        Ok(self.anchor_of(&LastValid::of(x)?, &x.pose.device()))
    }

    /// [`Exo2EgoPose::anchor`] from last valid values already on the host.
    ///
    /// # Shapes
    /// - output: pose `[batch, time, 42, 3]`, validity `[batch, time, 42]`
    pub fn anchor_of(&self, lv: &LastValid, device: &Device) -> Anchors {
        let validity = self.validity_copy.as_ref().map(|_| lv.valid_now_tensor(device));
        let validity_prior = self.validity_prior_of(lv, device);
        let (Some(rel), Some(abs)) = (&self.anchor_relative, &self.anchor_absolute) else {
            return Anchors { pose: None, validity, validity_prior };
        };
        let [b, l] = lv.dims;
        let unseen = lv.seen_tensor(device).neg().add_scalar(1.0).reshape([b, l, JOINTS, 1]);
        let hand = lv.hand_seen_tensor(device).reshape([b, l, JOINTS, 1]);
        let rel = rel.val().reshape([1, 1, JOINTS, 3]);
        let abs = abs.val().reshape([1, 1, JOINTS, 3]);
        let fill = hand.clone() * rel + hand.neg().add_scalar(1.0) * abs; // [b, l, 42, 3]
        Anchors { pose: Some(lv.value_tensor(device) + unseen * fill), validity, validity_prior }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(v: &[f32], l: usize, t: usize, j: usize) -> [f32; 3] {
        let k = (t * JOINTS + j) * 3;
        let _ = l;
        [v[k], v[k + 1], v[k + 2]]
    }

    #[test]
    fn carries_the_last_valid_value_and_falls_back_to_the_wrist() {
        // One window of 3 positions. Joint 0 valid at 0 and 2; joint 5 valid at 1 only; the
        // right wrist (20) valid at 0; joint 7 never valid; the left hand never seen.
        let l = 3;
        let mut pose = vec![0f32; l * JOINTS * 3];
        let mut valid = vec![0f32; l * JOINTS];
        let mut set = |t: usize, j: usize, p: [f32; 3]| {
            pose[(t * JOINTS + j) * 3..(t * JOINTS + j) * 3 + 3].copy_from_slice(&p);
            valid[t * JOINTS + j] = 1.0;
        };
        set(0, 0, [1.0, 0.0, 0.0]);
        set(2, 0, [3.0, 0.0, 0.0]);
        set(1, 5, [0.0, 5.0, 0.0]);
        set(0, 20, [0.0, 0.0, 2.0]);
        let lv = LastValid::from_host(&pose, &valid, 1, l);
        assert_eq!(at(&lv.value, l, 1, 0), [1.0, 0.0, 0.0], "carried from position 0");
        assert_eq!(at(&lv.value, l, 2, 0), [3.0, 0.0, 0.0]);
        assert_eq!(at(&lv.prev_value, l, 2, 0), [1.0, 0.0, 0.0]);
        assert_eq!((lv.last_pos[2 * JOINTS], lv.prev_pos[2 * JOINTS]), (2.0, 0.0));
        assert_eq!(lv.prev_seen[JOINTS], 0.0, "one valid value only at position 1");
        assert_eq!(at(&lv.value, l, 0, 5), [0.0, 0.0, 2.0], "not seen yet: the wrist");
        assert_eq!(at(&lv.value, l, 2, 5), [0.0, 5.0, 0.0]);
        assert_eq!(at(&lv.value, l, 2, 7), [0.0, 0.0, 2.0], "never seen: the wrist");
        assert_eq!(lv.seen[2 * JOINTS + 7], 0.0);
        assert_eq!(at(&lv.value, l, 2, 30), [0.0; 3], "hand never seen: the origin");
        assert_eq!((lv.hand_seen[4], lv.hand_seen[5]), (1.0, 0.0));
    }

    #[test]
    fn without_the_wrist_an_unseen_joint_takes_the_mean_of_its_hand() {
        let l = 1;
        let mut pose = vec![0f32; JOINTS * 3];
        let mut valid = vec![0f32; JOINTS];
        for (j, x) in [(21usize, 1.0f32), (22, 3.0)] {
            pose[j * 3] = x;
            valid[j] = 1.0;
        }
        let lv = LastValid::from_host(&pose, &valid, 1, l);
        assert_eq!(at(&lv.value, l, 0, 41), [2.0, 0.0, 0.0]);
        assert_eq!(at(&lv.value, l, 0, 21), [1.0, 0.0, 0.0]);
    }
}

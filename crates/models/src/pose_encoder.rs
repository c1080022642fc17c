//! Trainable pose encoder E_P (§3.2, eq. 5), HandFormer-style (docs/design.md §4 Encoders).
//!
//! docs/design.md §4: a short causal window of the last `pose_window` pose states (default 5, left-padded by
//! repeating the window's first state), validity as an extra input channel, output C_p = 384.
//!
//! Input as HandFormer's ([`hand_features`]): each hand's joints relative to its wrist, scaled by
//! [`REL_SCALE`], with a validity channel (the joint's and the wrist's), plus one global wrist
//! token per hand: the wrist position scaled by [`POS_SCALE`], the unit direction wrist → middle
//! MCP, and a validity channel. The relative part does not change when both hands are
//! translated (tested).
//!
//! Simplification of HandFormer, kept in its spirit (documented in docs/model.md): each joint's
//! whole trajectory over the window is one token (HandFormer's trajectory self-attention attends
//! between whole joint trajectories), the wrist token's trajectory is a 22nd token per hand, a
//! learned token positional encoding is added, the two hands share weights and carry a learned
//! hand embedding, pre-LN transformer layers attend over the 22 tokens of a hand, tokens are
//! mean-pooled per hand, and the two hand vectors are concatenated and projected to C_p.
//! HandFormer's MS-TCN stages and its 15-frame micro-action window do not fit a 5-state window
//! and are not reproduced.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};

use crate::anchor::WRISTS;
use crate::layers::{LN_EPS, LayerNorm, MultiHeadAttention, linear_default};
use crate::{HAND_JOINTS, JOINTS};

/// Scale of wrist-relative joint coordinates (m): a hand spans about ±0.2 m around its wrist, so
/// the relative input lies in about ±2.
pub const REL_SCALE: f32 = 0.1;
/// Scale of camera-frame wrist positions (m): hands in view lie within about 0.6 m of the
/// camera, so the global input lies in about ±1.2.
pub const POS_SCALE: f32 = 0.5;
/// Middle-finger MCP of the right hand (per finger tip → base: middle 8–11); left = 21 + 11.
pub const MIDDLE_MCP: usize = 11;
/// Channels of a joint token per state (relative xyz, validity).
pub const JOINT_CHANNELS: usize = 4;
/// Channels of the wrist token per state (position xyz, direction xyz, validity).
pub const WRIST_CHANNELS: usize = 7;

/// HandFormer-style input features of every pose state.
///
/// # Shapes
/// - pose: `[batch, time, joints=42, xyz=3]` (metres; invalid joints may hold anything)
/// - valid: `[batch, time, joints=42]` (0/1)
/// - output: (joints `[batch, time, hand=2, 21, 4]` = `((p_j − p_wrist) / REL_SCALE, v_j·v_wrist)`,
///   zero where invalid; wrists `[batch, time, hand=2, 7]` = `(p_wrist / POS_SCALE,
///   unit(p_mcp − p_wrist), v_wrist)`, the direction zero unless both are valid)
pub fn hand_features(pose: Tensor<4>, valid: Tensor<3>) -> (Tensor<5>, Tensor<4>) {
    let [b, l, _, _] = pose.dims();
    let pose = pose.reshape([b, l, 2, HAND_JOINTS, 3]);
    let valid = valid.reshape([b, l, 2, HAND_JOINTS, 1]);
    let w = WRISTS[0];
    let wrist = pose.clone().narrow(3, w, 1); // [b, l, 2, 1, 3]
    let wrist_v = valid.clone().narrow(3, w, 1); // [b, l, 2, 1, 1]
    let pair = valid.clone() * wrist_v.clone();
    let rel = (pose.clone() - wrist.clone()).mul_scalar(1.0 / REL_SCALE) * pair.clone();
    let joints = Tensor::cat(vec![rel, pair], 4);
    let mcp = pose.narrow(3, MIDDLE_MCP, 1);
    let both = valid.narrow(3, MIDDLE_MCP, 1) * wrist_v.clone();
    let d = (mcp - wrist.clone()) * both.clone();
    let len = d.clone().powi_scalar(2).sum_dim(4).sqrt().add_scalar(1e-6);
    let dir = d / len;
    let glob = Tensor::cat(vec![wrist.mul_scalar(1.0 / POS_SCALE) * wrist_v.clone(), dir, wrist_v], 4);
    (joints, glob.reshape([b, l, 2, WRIST_CHANNELS]))
}

/// Config of [`PoseEncoder`].
#[derive(Config, Debug)]
pub struct PoseEncoderConfig {
    /// Pose states per window (docs/design.md §4: the last 5).
    #[config(default = 5)]
    pub pose_window: usize,
    /// Width of the joint-trajectory tokens.
    #[config(default = 384)]
    pub joint_dim: usize,
    /// Transformer layers over joint tokens (HandFormer `tf_layers` = 2).
    #[config(default = 2)]
    pub layers: usize,
    /// Heads (HandFormer `tf_heads` = 8).
    #[config(default = 8)]
    pub heads: usize,
    /// Output width C_p (§4.1.3: 384).
    #[config(default = 384)]
    pub out_dim: usize,
    /// Dropout (the model's 0.1, §4.1.3).
    #[config(default = 0.1)]
    pub dropout: f64,
}

/// Pre-LN transformer encoder layer over joint tokens.
#[derive(Module, Debug)]
pub struct JointLayer {
    /// LN before attention.
    pub norm1: LayerNorm,
    /// Self-attention.
    pub attn: MultiHeadAttention,
    /// LN before the MLP.
    pub norm2: LayerNorm,
    /// `d → 4d`.
    pub fc1: Linear,
    /// `4d → d`.
    pub fc2: Linear,
    /// Residual dropout.
    pub dropout: Dropout,
}

/// The pose encoder.
#[derive(Module, Debug)]
pub struct PoseEncoder {
    /// Joint trajectory embedding `pose_window·4 → joint_dim` (relative xyz + validity per state).
    pub joint_embed: Linear,
    /// Wrist-token trajectory embedding `pose_window·7 → joint_dim` (position, direction, validity).
    pub wrist_embed: Linear,
    /// Learned token positional encoding `[22, joint_dim]` (21 joints, then the wrist token).
    pub joint_pos: Param<Tensor<2>>,
    /// Learned hand embedding `[2, joint_dim]` (right, left).
    pub hand_embed: Param<Tensor<2>>,
    /// Layers.
    pub layers: Vec<JointLayer>,
    /// Final LN.
    pub norm: LayerNorm,
    /// `2·joint_dim → out_dim` (concatenated right and left hand).
    pub out: Linear,
    /// Window length.
    pub pose_window: usize,
}

impl PoseEncoderConfig {
    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> PoseEncoder {
        let d = self.joint_dim;
        let layers = (0..self.layers)
            .map(|_| JointLayer {
                norm1: LayerNorm::new(d, LN_EPS, device),
                attn: MultiHeadAttention::new(d, d, self.heads, device),
                norm2: LayerNorm::new(d, LN_EPS, device),
                fc1: linear_default(d, 4 * d, true, device),
                fc2: linear_default(4 * d, d, true, device),
                dropout: DropoutConfig::new(self.dropout).init(),
            })
            .collect();
        let normal = Distribution::Normal(0.0, 0.02);
        PoseEncoder {
            joint_embed: linear_default(self.pose_window * JOINT_CHANNELS, d, true, device),
            wrist_embed: linear_default(self.pose_window * WRIST_CHANNELS, d, true, device),
            joint_pos: Param::from_tensor(Tensor::random([HAND_JOINTS + 1, d], normal, device)),
            hand_embed: Param::from_tensor(Tensor::random([2, d], normal, device)),
            layers,
            norm: LayerNorm::new(d, LN_EPS, device),
            out: linear_default(2 * d, self.out_dim, true, device),
            pose_window: self.pose_window,
        }
    }
}

impl PoseEncoder {
    /// Encodes, at every timestep t, the states t−pose_window+1..t of the window (causal).
    ///
    /// # Shapes
    /// - pose: `[batch, time, joints=42, xyz=3]` (metres; invalid joints are zeroed here)
    /// - valid: `[batch, time, joints=42]` (0/1)
    /// - output: `[batch, time, out_dim]`
    pub fn forward(&self, pose: Tensor<4>, valid: Tensor<3>) -> Tensor<3> {
        let l = pose.dims()[1];
        self.forward_steps(pose, valid, &(0..l).collect::<Vec<_>>())
    }

    /// [`PoseEncoder::forward`] at the timesteps `steps` only: each output row depends on its own
    /// causal window alone, so this equals the rows `steps` of the full output (streaming
    /// recomputes only the timesteps whose window changed).
    ///
    /// # Shapes
    /// - pose: `[batch, time, joints=42, xyz=3]`, valid: `[batch, time, joints=42]`, steps: each
    ///   `< time`
    /// - output: `[batch, steps.len(), out_dim]`
    pub fn forward_steps(&self, pose: Tensor<4>, valid: Tensor<3>, steps: &[usize]) -> Tensor<3> {
        let [b, _, j, _] = pose.dims();
        let (l, w) = (steps.len(), self.pose_window); // w: the pose_window states of each timestep
        let device = pose.device();
        let (joints, wrists) = hand_features(pose, valid); // [b, time, 2, 21, 4], [b, time, 2, 7]
        // Causal window indices, left-padded by repeating state 0.
        let idx: Vec<i64> =
            steps.iter().flat_map(|&t| (0..w).map(move |k| (t + k).saturating_sub(w - 1) as i64)).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [l * w]), &device);
        let (jc, wc) = (JOINT_CHANNELS, WRIST_CHANNELS);
        let jw = joints.select(1, idx.clone()).reshape([b, l, w, 2, HAND_JOINTS, jc]);
        let jw = jw.permute([0, 1, 3, 4, 2, 5]); // [b, l, hand, joint, w, 4]
        let ww = wrists.select(1, idx).reshape([b, l, w, 2, wc]).permute([0, 1, 3, 2, 4]); // [b, l, hand, w, 7]
        let d = self.joint_pos.dims()[1];
        let jt = self.joint_embed.forward(jw.reshape([b * l, 2, HAND_JOINTS, w * jc])); // [b·l, 2, 21, d]
        let wt = self.wrist_embed.forward(ww.reshape([b * l, 2, 1, w * wc])); // [b·l, 2, 1, d]
        let n = HAND_JOINTS + 1;
        let tok = Tensor::cat(vec![jt, wt], 2)
            + self.joint_pos.val().reshape([1, 1, n, d])
            + self.hand_embed.val().reshape([1, 2, 1, d]);
        let mut x = tok.reshape([b * l * 2, n, d]);
        for layer in &self.layers {
            let h = layer.norm1.forward(x.clone());
            x = x + kernels::dropout(&layer.dropout, layer.attn.forward(h.clone(), h));
            let h = layer.fc2.forward(relu(layer.fc1.forward(layer.norm2.forward(x.clone()))));
            x = x + kernels::dropout(&layer.dropout, h);
        }
        let pooled = self.norm.forward(x).mean_dim(1); // [b·l·2, 1, d]
        debug_assert_eq!(j, JOINTS);
        self.out.forward(pooled.reshape([b, l, 2 * d]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().expect("f32")
    }

    /// Encoding chosen timesteps (in any order) gives those rows of the whole window's output,
    /// padded early timesteps included.
    #[test]
    fn forward_steps_gives_the_rows_of_forward() {
        let d = Device::flex();
        let enc = PoseEncoderConfig::new().with_joint_dim(32).with_heads(4).with_out_dim(16).init(&d);
        let pose = Tensor::<4>::random([2, 7, JOINTS, 3], Distribution::Uniform(-0.3, 0.3), &d);
        let valid = Tensor::<3>::random([2, 7, JOINTS], Distribution::Uniform(0.0, 1.0), &d)
            .greater_elem(0.3)
            .float();
        let all = enc.forward(pose.clone(), valid.clone());
        let steps = [6, 0, 3, 1];
        let some = enc.forward_steps(pose, valid, &steps);
        assert_eq!(some.dims(), [2, steps.len(), 16]);
        for (i, &t) in steps.iter().enumerate() {
            let (a, b) = (host(all.clone().narrow(1, t, 1)), host(some.clone().narrow(1, i, 1)));
            let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(diff <= 1e-6, "timestep {t}: {diff}");
        }
    }

    /// Translating both hands by the same offset leaves the wrist-relative part and the wrist
    /// directions unchanged and moves the wrist positions by offset / POS_SCALE.
    #[test]
    fn relative_features_are_translation_invariant() {
        let d = Device::flex();
        let pose = Tensor::<4>::random([2, 3, JOINTS, 3], Distribution::Uniform(-0.3, 0.3), &d);
        let valid = Tensor::<3>::random([2, 3, JOINTS], Distribution::Uniform(0.0, 1.0), &d)
            .greater_elem(0.3)
            .float();
        let shift =
            Tensor::<1>::from_data(TensorData::new(vec![0.25f32, -0.1, 0.4], [3]), &d).reshape([1, 1, 1, 3]);
        let (j0, w0) = hand_features(pose.clone(), valid.clone());
        let (j1, w1) = hand_features(pose + shift, valid);
        let (a, b) = (host(j0), host(j1));
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4), "relative joints changed");
        let (w0, w1) = (host(w0), host(w1));
        for (r0, r1) in w0.chunks(WRIST_CHANNELS).zip(w1.chunks(WRIST_CHANNELS)) {
            for c in 3..7 {
                assert!((r0[c] - r1[c]).abs() < 1e-4, "direction or validity changed");
            }
            if r0[6] > 0.5 {
                let want = [0.25f32, -0.1, 0.4].map(|s| s / POS_SCALE);
                for c in 0..3 {
                    assert!((r1[c] - r0[c] - want[c]).abs() < 1e-4, "wrist position not shifted");
                }
            }
        }
    }
}

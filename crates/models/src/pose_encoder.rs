//! Trainable pose encoder E_P (§3.2, eq. 5), HandFormer-style (docs/design.md §4 Encoders).
//!
//! docs/design.md §4: a short causal window of the last `window` pose states (default 5, left-padded by
//! repeating the window's first state), validity as an extra input channel, output C_p = 384.
//!
//! Simplification of HandFormer, kept in its spirit (documented in docs/model.md): each joint's
//! whole trajectory over the window is one token (HandFormer's trajectory self-attention attends
//! between whole joint trajectories), a learned joint positional encoding is added, the two hands
//! share weights (`separate_hands`) and carry a learned hand embedding, pre-LN transformer layers
//! attend over the 21 joint tokens of a hand, tokens are mean-pooled per hand, and the two hand
//! vectors are concatenated and projected to C_p. HandFormer's MS-TCN stages and its 15-frame
//! micro-action window do not fit a 5-state window and are not reproduced.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};

use crate::layers::{MultiHeadAttention, linear_default};
use crate::{HAND_JOINTS, JOINTS};

/// Config of [`PoseEncoder`].
#[derive(Config, Debug)]
pub struct PoseEncoderConfig {
    /// Pose states per window (docs/design.md §4: the last 5).
    #[config(default = 5)]
    pub window: usize,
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
    /// Joint trajectory embedding `window·4 → joint_dim` (xyz + validity per state).
    pub joint_embed: Linear,
    /// Learned joint positional encoding `[21, joint_dim]`.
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
    pub window: usize,
}

impl PoseEncoderConfig {
    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> PoseEncoder {
        let d = self.joint_dim;
        let layers = (0..self.layers)
            .map(|_| JointLayer {
                norm1: LayerNormConfig::new(d).init(device),
                attn: MultiHeadAttention::new(d, d, self.heads, device),
                norm2: LayerNormConfig::new(d).init(device),
                fc1: linear_default(d, 4 * d, true, device),
                fc2: linear_default(4 * d, d, true, device),
                dropout: DropoutConfig::new(self.dropout).init(),
            })
            .collect();
        let normal = Distribution::Normal(0.0, 0.02);
        PoseEncoder {
            joint_embed: linear_default(self.window * 4, d, true, device),
            joint_pos: Param::from_tensor(Tensor::random([HAND_JOINTS, d], normal, device)),
            hand_embed: Param::from_tensor(Tensor::random([2, d], normal, device)),
            layers,
            norm: LayerNormConfig::new(d).init(device),
            out: linear_default(2 * d, self.out_dim, true, device),
            window: self.window,
        }
    }
}

impl PoseEncoder {
    /// Encodes, at every timestep t, the states t−window+1..t of the window (causal).
    ///
    /// # Shapes
    /// - pose: `[batch, time, joints=42, xyz=3]` (metres; invalid joints are zeroed here)
    /// - valid: `[batch, time, joints=42]` (0/1)
    /// - output: `[batch, time, out_dim]`
    pub fn forward(&self, pose: Tensor<4>, valid: Tensor<3>) -> Tensor<3> {
        let [b, l, j, _] = pose.dims();
        let w = self.window;
        let device = pose.device();
        let valid = valid.unsqueeze_dim::<4>(3); // [b, l, 42, 1]
        let feat = Tensor::cat(vec![pose * valid.clone(), valid], 3); // [b, l, 42, 4]
        // Causal window indices, left-padded by repeating state 0.
        let idx: Vec<i64> =
            (0..l).flat_map(|t| (0..w).map(move |k| (t + k).saturating_sub(w - 1) as i64)).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [l * w]), &device);
        let win = feat.select(1, idx).reshape([b, l, w, 2, HAND_JOINTS, 4]);
        let win = win.permute([0, 1, 3, 4, 2, 5]); // [b, l, hand, joint, w, 4]
        let d = self.joint_pos.dims()[1];
        let tok = self.joint_embed.forward(win.reshape([b * l, 2, HAND_JOINTS, w * 4])); // [b·l, 2, 21, d]
        let tok = tok
            + self.joint_pos.val().reshape([1, 1, HAND_JOINTS, d])
            + self.hand_embed.val().reshape([1, 2, 1, d]);
        let mut x = tok.reshape([b * l * 2, HAND_JOINTS, d]);
        for layer in &self.layers {
            let h = layer.norm1.forward(x.clone());
            x = x + layer.dropout.forward(layer.attn.forward(h.clone(), h));
            let h = layer.fc2.forward(relu(layer.fc1.forward(layer.norm2.forward(x.clone()))));
            x = x + layer.dropout.forward(h);
        }
        let pooled = self.norm.forward(x).mean_dim(1); // [b·l·2, 1, d]
        debug_assert_eq!(j, JOINTS);
        self.out.forward(pooled.reshape([b, l, 2 * d]))
    }
}

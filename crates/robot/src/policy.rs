//! The GR-1 student policy (the paper's §4.4, Table 3; docs/robot.md "The student"): the GR-1 of
//! Table 1 — the project's shared GR-1 backbone with its MAE frame-reconstruction head — with
//! GR-1's robot-state encoder in place of the hand-pose token and GR-1's action head on the
//! action queries.
//!
//! Per timestep the observation tokens are, in GR-1's order: the instruction (CLIP text), the
//! robot state, the static camera's resampled MAE patches and MAE CLS, the gripper camera's MAE
//! CLS and resampled patches (the backbone's second visual stream, which reads DINOv2 for hands;
//! GR-1 encodes both robot cameras with the MAE). The queries are `chunk` action queries and the
//! ego-frame queries, whose decoder predicts the static camera's frame three steps ahead (GR-1's
//! `fwd_pred`). The action head is GR-1's: two affine maps (C → C/2 → C/2, no activation between
//! them, as GR-1's `pred_act_mlps`), then the arm (6 relative motion values) and the gripper
//! (one logit).
//!
//! Loss (GR-1's terms with GRMG's coefficients, `architecture.md` §4.3 of the reference sheets):
//! `L = λ_arm·SmoothL1(arm) + λ_grip·BCE(gripper) + λ_frame·L_E + λ_distill·L_distill`, each a
//! masked mean. With a teacher, L_distill = ‖n(P·s) − n(t)‖² (n = L2 normalisation, so it is
//! 2 − 2 cos): s the mean of the student's decoded action-query features at each timestep, t the
//! mean of the frozen Exo2EgoPose teacher's refined pose-query features (after GLMM, before the
//! pose head) on the same frames and instruction, P a learned projection C → C_teacher.
//!
//! The backbone is a whole `models::Exo2EgoPose` built with the `gr1` preset, so a policy can
//! start from the weights of a Table 1 GR-1 run; its hand-only parts (pose encoder, pose head,
//! GLMM) are carried but never called and get no gradient ([`Gr1Policy::param_counts`]).

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};
use models::losses::{bce_with_logits, ego_loss, masked_mean, smooth_l1};
use models::methods::gr1::Gr1Config;
use models::{Exo2EgoPose, Exo2EgoPoseConfig, Inputs, MethodConfig, ModelError};
use serde::{Deserialize, Serialize};

/// Arm values of an action and of the state (TCP position and Euler angles).
pub const ARM_DIM: usize = 6;
/// Values of a CALVIN action: the arm and the gripper.
pub const ACTION_DIM: usize = 7;

/// Loss weights of [`Gr1Policy`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolicyLossWeights {
    /// λ_arm: SmoothL1 of the six relative arm values (GRMG: 1).
    pub arm: f64,
    /// λ_grip: BCE of the gripper (GRMG: 0.01).
    pub gripper: f64,
    /// λ_frame: the static camera's frame t+3 (GRMG: 0.1).
    pub frame: f64,
    /// λ_distill: the teacher's representation (docs/robot.md; used only with a teacher).
    pub distill: f64,
    /// SmoothL1's β (PyTorch's default 1).
    pub smooth_l1_beta: f64,
}

impl Default for PolicyLossWeights {
    fn default() -> Self {
        PolicyLossWeights { arm: 1.0, gripper: 0.01, frame: 0.1, distill: 0.1, smooth_l1_beta: 1.0 }
    }
}

/// Config of [`Gr1Policy`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    /// The GR-1 backbone of Table 1 (`horizon` = the action chunk; `dino_patches` must equal
    /// `mae_patches`: the second visual stream reads the gripper camera's MAE tokens).
    pub backbone: Exo2EgoPoseConfig,
    /// Loss weights.
    pub loss: PolicyLossWeights,
    /// Width of the teacher's features (0 = no teacher; set from the teacher run).
    pub teacher_dim: usize,
}

impl PolicyConfig {
    /// The `paper` or `tiny` GR-1 of Table 1 as a policy with one action per timestep (GR-1).
    pub fn preset(name: &str) -> Result<Self, ModelError> {
        let backbone = Gr1Config::preset(name)?.backbone;
        let patches = backbone.mae_patches;
        Ok(PolicyConfig {
            backbone: backbone.with_horizon(1).with_dino_patches(patches),
            loss: PolicyLossWeights::default(),
            teacher_dim: 0,
        })
    }

    /// Actions predicted per timestep.
    pub fn chunk(&self) -> usize {
        self.backbone.horizon
    }

    /// Checks the config.
    pub fn validate(&self) -> Result<(), ModelError> {
        let b = &self.backbone;
        b.validate()?;
        models::methods::shared::check_no_exo(b, "robot policy")?;
        let bad = |m: String| Err(ModelError::InvalidConfig(m));
        if b.dino_patches != b.mae_patches {
            return bad(format!(
                "model.policy.backbone.dino_patches ({}) must equal mae_patches ({}): the second visual \
                 stream reads the gripper camera's MAE tokens",
                b.dino_patches, b.mae_patches
            ));
        }
        if !b.ego_recon {
            return bad("model.policy.backbone.ego_recon must be true (GR-1's frame prediction)".into());
        }
        if b.hidden < 2 {
            return bad("model.policy.backbone.hidden must be at least 2".into());
        }
        let w = &self.loss;
        for (k, v) in [("arm", w.arm), ("gripper", w.gripper), ("frame", w.frame), ("distill", w.distill)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("model.policy.loss.{k} = {v}: need a finite weight ≥ 0"));
            }
        }
        if !(w.smooth_l1_beta.is_finite() && w.smooth_l1_beta > 0.0) {
            return bad(format!("model.policy.loss.smooth_l1_beta = {}: need > 0", w.smooth_l1_beta));
        }
        Ok(())
    }

    /// A fresh policy.
    pub fn init(&self, device: &Device) -> Result<Gr1Policy, ModelError> {
        self.validate()?;
        let c = self.backbone.hidden;
        let h = c / 2;
        let lin = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        Ok(Gr1Policy {
            backbone: self.backbone.init(device)?,
            arm_state: lin(ARM_DIM, c),
            gripper_state: lin(2, c),
            state_proj: lin(2 * c, c),
            act_mlp: vec![lin(c, h), lin(h, h)],
            arm_head: lin(h, ARM_DIM),
            gripper_head: lin(h, 1),
            distill_proj: (self.teacher_dim > 0).then(|| lin(c, self.teacher_dim)),
            config: self.clone(),
        })
    }
}

/// The policy (see the module docs).
#[derive(Module, Debug)]
pub struct Gr1Policy {
    /// The GR-1 backbone of Table 1 (tokens, transformer, queries, frame decoder).
    pub backbone: Exo2EgoPose,
    /// GR-1 `embed_arm_state`: Linear(6 → C).
    pub arm_state: Linear,
    /// GR-1 `embed_gripper_state`: Linear(2 → C) of the one-hot gripper.
    pub gripper_state: Linear,
    /// GR-1 `embed_state`: Linear(2C → C).
    pub state_proj: Linear,
    /// GR-1 `pred_act_mlps`: Linear(C → C/2), Linear(C/2 → C/2), no activation.
    pub act_mlp: Vec<Linear>,
    /// GR-1 `pred_arm_act`: Linear(C/2 → 6).
    pub arm_head: Linear,
    /// GR-1 `pred_gripper_act`: Linear(C/2 → 1), a logit.
    pub gripper_head: Linear,
    /// P: the student's action features → the teacher's width (with a teacher).
    pub distill_proj: Option<Linear>,
    /// The config.
    #[module(skip)]
    pub config: PolicyConfig,
}

/// The policy's inputs for a batch of windows.
#[derive(Debug, Clone)]
pub struct PolicyInputs {
    /// CLIP text embedding of the instruction: `[batch, time, text_dim]`.
    pub text: Tensor<3>,
    /// Static camera MAE tokens (CLS first): `[batch, time, 1 + patches, vision_dim]`.
    pub static_tokens: Tensor<4>,
    /// Gripper camera MAE tokens: `[batch, time, 1 + patches, vision_dim]`.
    pub gripper_tokens: Tensor<4>,
    /// `robot_obs[:6]`: `[batch, time, 6]`.
    pub arm_state: Tensor<3>,
    /// The gripper action of `robot_obs[14]` one-hot ([1, 0] closed, [0, 1] open): `[batch, time, 2]`.
    pub gripper_state: Tensor<3>,
    /// 1 for a real timestep, 0 for padding: `[batch, time]`.
    pub step_mask: Tensor<2>,
}

/// Training targets.
#[derive(Debug, Clone)]
pub struct PolicyTargets {
    /// `rel_actions[:6]` of steps t..t+chunk−1: `[batch, time, chunk, 6]`.
    pub arm: Tensor<4>,
    /// The gripper action (1 open, 0 closed): `[batch, time, chunk]`.
    pub gripper: Tensor<3>,
    /// 1 where the target step exists: `[batch, time, chunk]`.
    pub action_mask: Tensor<3>,
    /// The static camera's pixels (0..1) as patches, MAE order: `[batch, time, grid², patch²·3]`.
    pub static_patches: Tensor<4>,
    /// The teacher's features per timestep, `[batch, time, teacher_dim]`, with a teacher.
    pub teacher: Option<Tensor<3>>,
}

/// What the policy returns.
#[derive(Debug, Clone)]
pub struct PolicyOutput {
    /// Relative arm motion: `[batch, time, chunk, 6]`.
    pub arm: Tensor<4>,
    /// Gripper logits (> 0: open): `[batch, time, chunk]`.
    pub gripper: Tensor<3>,
    /// Decoded action-query features: `[batch, time, chunk, C]`.
    pub features: Tensor<4>,
    /// Predicted static frame t+3 for t < L − 3 (with `aux`): `[batch, time − 3, grid², patch²·3]`.
    pub frames: Option<Tensor<4>>,
}

/// The loss terms of one batch.
#[derive(Debug, Clone)]
pub struct PolicyLoss {
    /// The weighted sum.
    pub total: Tensor<1>,
    /// SmoothL1 of the arm.
    pub arm: Tensor<1>,
    /// BCE of the gripper.
    pub gripper: Tensor<1>,
    /// The frame term L_E.
    pub frame: Tensor<1>,
    /// The distillation term (0 without a teacher).
    pub distill: Tensor<1>,
    /// Share of valid steps whose gripper (logit > 0) matches the target.
    pub gripper_accuracy: Tensor<1>,
}

/// Loss term names in log order.
pub const POLICY_TERMS: [&str; 6] =
    ["loss", "loss_arm", "loss_gripper", "loss_frame", "loss_distill", "gripper_accuracy"];

impl PolicyLoss {
    /// The terms as numbers, in [`POLICY_TERMS`] order.
    pub fn values(&self) -> Vec<(&'static str, f64)> {
        let f = |t: &Tensor<1>| f64::from(t.clone().into_scalar::<f32>());
        let v = [&self.total, &self.arm, &self.gripper, &self.frame, &self.distill, &self.gripper_accuracy];
        POLICY_TERMS.iter().copied().zip(v.into_iter().map(f)).collect()
    }
}

/// Parameters used and carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyParams {
    /// Every parameter.
    pub total: usize,
    /// Those of the backbone's hand-only parts (pose encoder and projection, pose head, GLMM),
    /// which the policy never calls.
    pub unused: usize,
}

fn check<const D: usize>(name: &'static str, t: &Tensor<D>, want: [usize; D]) -> Result<(), ModelError> {
    models::error::check_shape(name, t, want)
}

impl Gr1Policy {
    /// The config.
    pub fn config(&self) -> &PolicyConfig {
        &self.config
    }

    /// Parameter counts.
    pub fn param_counts(&self) -> PolicyParams {
        let b = &self.backbone;
        PolicyParams {
            total: self.num_params(),
            unused: b.pose_encoder.num_params()
                + b.pose_proj.num_params()
                + b.pose_head.num_params()
                + b.glmm.num_params(),
        }
    }

    fn check_inputs(&self, x: &PolicyInputs) -> Result<[usize; 2], ModelError> {
        let c = &self.config.backbone;
        let [b, l, _] = x.text.dims();
        check("text", &x.text, [b, c.seq_len, c.text_dim])?;
        check("static_tokens", &x.static_tokens, [b, l, 1 + c.mae_patches, c.vision_dim])?;
        check("gripper_tokens", &x.gripper_tokens, [b, l, 1 + c.mae_patches, c.vision_dim])?;
        check("arm_state", &x.arm_state, [b, l, ARM_DIM])?;
        check("gripper_state", &x.gripper_state, [b, l, 2])?;
        check("step_mask", &x.step_mask, [b, l])?;
        Ok([b, l])
    }

    /// Actions for every window position.
    ///
    /// # Shapes
    /// - see [`PolicyInputs`] and [`PolicyOutput`]
    pub fn forward(&self, x: &PolicyInputs, aux: bool) -> Result<PolicyOutput, ModelError> {
        let [b, l] = self.check_inputs(x)?;
        let bb = &self.backbone;
        let cfg = &self.config.backbone;
        let c = cfg.hidden;
        let device = x.text.device();
        let hands = Inputs {
            text: x.text.clone(),
            mae: x.static_tokens.clone(),
            dino: x.gripper_tokens.clone(),
            pose: Tensor::zeros([b, l, models::JOINTS, 3], &device),
            pose_valid: Tensor::zeros([b, l, models::JOINTS], &device),
            step_mask: x.step_mask.clone(),
            episodes: Vec::new(),
            privileged: None,
        };
        let (text, visual) = bb.frame_tokens(&hands);
        let state = Tensor::cat(
            vec![
                self.arm_state.forward(x.arm_state.clone()),
                self.gripper_state.forward(x.gripper_state.clone()),
            ],
            2,
        );
        let state = self.state_proj.forward(state).reshape([b, l, 1, c]);
        let obs = bb.with_timestep(Exo2EgoPose::assemble(text, state, visual), 0);
        let q = bb.query_tokens();
        let nq = q.dims()[0];
        let q = q.reshape([1, 1, nq, c]).expand([b, l, nq, c]);
        let q = if aux { q } else { bb.without_ego_queries(q) };
        let q = bb.backbone.forward(obs, q, &x.step_mask);
        let decoded = bb.split_queries(q);
        let k = self.config.chunk();
        let features = decoded.pose;
        let mut h = features.clone();
        for lin in &self.act_mlp {
            h = lin.forward(h);
        }
        let arm = self.arm_head.forward(h.clone());
        let gripper = self.gripper_head.forward(h).reshape([b, l, k]);
        let shift = cfg.ego_target_shift;
        let frames = match (&bb.ego_decoder, decoded.ego, aux) {
            (Some(dec), Some(e), true) if l > shift => {
                let lt = l - shift;
                let ne = e.dims()[2];
                let out = dec.forward(e.narrow(1, 0, lt).reshape([b * lt, ne, c]));
                let [_, p, v] = out.dims();
                Some(out.reshape([b, lt, p, v]))
            }
            _ => None,
        };
        Ok(PolicyOutput { arm, gripper, features, frames })
    }

    /// The per-timestep representation distilled from the teacher: the mean of the decoded
    /// action-query features, projected to the teacher's width.
    ///
    /// # Shapes
    /// - features `[batch, time, chunk, C]` → `[batch, time, teacher_dim]`
    pub fn distilled(&self, features: Tensor<4>) -> Option<Tensor<3>> {
        let p = self.distill_proj.as_ref()?;
        let [b, l, _, c] = features.dims();
        Some(p.forward(features.mean_dim(2).reshape([b, l, c])))
    }

    /// The training loss of `out = forward(inputs, true)` (see the module docs).
    pub fn loss(
        &self,
        x: &PolicyInputs,
        y: &PolicyTargets,
        out: &PolicyOutput,
    ) -> Result<PolicyLoss, ModelError> {
        let [b, l] = self.check_inputs(x)?;
        let cfg = &self.config;
        let bc = &cfg.backbone;
        let k = cfg.chunk();
        check("arm", &y.arm, [b, l, k, ARM_DIM])?;
        check("gripper", &y.gripper, [b, l, k])?;
        check("action_mask", &y.action_mask, [b, l, k])?;
        let step = x.step_mask.clone();
        let mask = y.action_mask.clone() * step.clone().reshape([b, l, 1]);
        let w = &cfg.loss;
        let arm = masked_mean(
            smooth_l1(out.arm.clone(), y.arm.clone(), w.smooth_l1_beta),
            mask.clone().reshape([b, l, k, 1]),
        );
        let gripper = masked_mean(bce_with_logits(out.gripper.clone(), y.gripper.clone()), mask.clone());
        let hit = out.gripper.clone().greater_elem(0.0).float().equal(y.gripper.clone()).float();
        let gripper_accuracy = masked_mean(hit, mask).detach();
        let device = step.device();
        let zero = || Tensor::<1>::zeros([1], &device);
        let frame = match &out.frames {
            Some(pred) => {
                let p = bc.ego_grid * bc.ego_grid;
                check("static_patches", &y.static_patches, [b, l, p, bc.ego_patch_values()])?;
                ego_loss(pred.clone(), y.static_patches.clone(), step.clone(), bc.ego_target_shift)
            }
            None if l > bc.ego_target_shift => return Err(ModelError::MissingOutput("frames")),
            None => zero(),
        };
        let distill = match (&y.teacher, self.distilled(out.features.clone())) {
            (Some(t), Some(s)) => {
                check("teacher", t, [b, l, cfg.teacher_dim])?;
                let d = nn::l2_normalise(s) - nn::l2_normalise(t.clone());
                masked_mean(d.powi_scalar(2).sum_dim(2), step.reshape([b, l, 1]))
            }
            (None, None) => zero(),
            (Some(_), None) => {
                return Err(ModelError::InvalidConfig(
                    "teacher features given to a policy built without a teacher (model.policy.teacher_dim = 0)"
                        .into(),
                ));
            }
            (None, Some(_)) => return Err(ModelError::MissingInput("teacher features")),
        };
        let total = arm.clone().mul_scalar(w.arm)
            + gripper.clone().mul_scalar(w.gripper)
            + frame.clone().mul_scalar(w.frame)
            + distill.clone().mul_scalar(w.distill);
        Ok(PolicyLoss { total, arm, gripper, frame, distill, gripper_accuracy })
    }
}

/// The 7 numbers sent to a simulator for window position `t` of `out` (batch 0), first chunk
/// step: the arm clamped to [−1, 1], the gripper +1 (open) where its logit is > 0, else −1 (GR-1's
/// evaluation: sigmoid > 0.5).
pub fn action_at(out: &PolicyOutput, t: usize) -> Result<[f32; ACTION_DIM], ModelError> {
    let at = |x: Tensor<4>| -> Result<Vec<f32>, ModelError> {
        x.narrow(0, 0, 1)
            .narrow(1, t, 1)
            .narrow(2, 0, 1)
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ModelError::InvalidConfig(format!("reading the action back: {e:?}")))
    };
    let arm = at(out.arm.clone())?;
    let g = at(out.gripper.clone().unsqueeze_dim::<4>(3))?;
    let mut a = [0f32; ACTION_DIM];
    for (o, v) in a.iter_mut().zip(&arm) {
        *o = v.clamp(-1.0, 1.0);
    }
    a[ARM_DIM] = if g[0] > 0.0 { 1.0 } else { -1.0 };
    Ok(a)
}

//! What the Table 1 comparison methods share (docs/methods.md): the backbone every method is built
//! on (the paper's §4.2: "the same backbones"), the latent-goal encoder of GCBC / MCIL / HULC, the
//! plan distributions of MCIL / HULC and their KL terms.
//!
//! **The shared backbone** is [`Exo2EgoPose`](crate::Exo2EgoPose) itself with everything of the paper's own removed
//! ([`shared_backbone`]): frozen-feature tokenisation (language, pose state, MAE and DINOv2
//! resampled patches and CLS), the GR-1 GPT-2 with its masking, the pose queries, the pose +
//! validity head with the anchored output, and L_base = λ_P L_P + λ_va L_va. No Exo query, no
//! GLMM, and no ego frame reconstruction (that is GR-1's own addition, on for `gr1` and `ar-vrm`).
//! A method adds its module through the hooks of [`Exo2EgoPose`](crate::Exo2EgoPose): an extra observation token
//! ([`Exo2EgoPose::with_obs_token`](crate::Exo2EgoPose::with_obs_token)), a per-timestep bias of the pose queries
//! ([`Exo2EgoPose::with_pose_query_bias`](crate::Exo2EgoPose::with_pose_query_bias)), or a refinement of the pose features before the head
//! ([`Exo2EgoPose::heads_with`](crate::Exo2EgoPose::heads_with)).

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::{log_softmax, relu, softmax};
use burn::tensor::{Device, Distribution, Tensor};

use crate::error::ModelError;
use crate::exo2egopose::Exo2EgoPoseConfig;
use crate::layers::{LN_EPS, LayerNorm, linear_default};
use crate::{JOINTS, Targets};
use nn::l2_normalise;

/// The shared backbone of preset `name` (`paper` or `tiny`): [`Exo2EgoPoseConfig`] without Exo
/// (Table 2's last row) and without ego frame reconstruction.
pub fn shared_backbone(name: &str, method: &str) -> Result<Exo2EgoPoseConfig, ModelError> {
    super::baseline_preset(name, method)?;
    Ok(Exo2EgoPoseConfig::preset(name)?.no_exo().with_ego_recon(false))
}

/// Checks that a comparison method's backbone uses no Exo module (those are the paper's own).
pub fn check_no_exo(cfg: &Exo2EgoPoseConfig, method: &str) -> Result<(), ModelError> {
    if cfg.ver || cfg.cfer || cfg.gmm || cfg.lmm {
        return Err(ModelError::InvalidConfig(format!(
            "{method}: backbone.ver, backbone.cfer, backbone.gmm and backbone.lmm must be false \
             (the Exo modules are Exo2EgoPose's own)"
        )));
    }
    cfg.validate()
}

/// Checks that every named size of a method's config is positive.
pub fn check_sizes(method: &str, sizes: &[(&str, usize)]) -> Result<(), ModelError> {
    match sizes.iter().find(|(_, v)| *v == 0) {
        Some((name, _)) => Err(ModelError::InvalidConfig(format!("{method}: {name} must be > 0"))),
        None => Ok(()),
    }
}

/// How a latent plan is chosen at test time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TestPlan {
    /// The prior's mode: the mean (Gaussian) or the most likely class of each variable
    /// (categorical); deterministic forecasts.
    Mode,
    /// One sample from the prior (the originals' `dist.sample()`).
    Sample,
}

/// The latent goal g of GCBC / MCIL / HULC (HULC `language_goal/default.yaml`): the instruction
/// embedding through Linear–ReLU–Linear–ReLU–Linear to `goal_dim`, then LayerNorm.
#[derive(Module, Debug)]
pub struct GoalEncoder {
    /// First layer `text_dim → hidden`.
    pub fc1: Linear,
    /// Second layer `hidden → hidden`.
    pub fc2: Linear,
    /// Output layer `hidden → goal_dim`.
    pub fc3: Linear,
    /// LayerNorm over the goal.
    pub norm: LayerNorm,
}

impl GoalEncoder {
    /// A goal encoder `text_dim → hidden → hidden → goal_dim`.
    pub fn new(text_dim: usize, hidden: usize, goal_dim: usize, device: &Device) -> Self {
        GoalEncoder {
            fc1: linear_default(text_dim, hidden, true, device),
            fc2: linear_default(hidden, hidden, true, device),
            fc3: linear_default(hidden, goal_dim, true, device),
            norm: LayerNorm::new(goal_dim, LN_EPS, device),
        }
    }

    /// The goal of each timestep's instruction (L2-normalised first, as the backbone's
    /// language token; a zero embedding stays zero).
    ///
    /// # Shapes
    /// - text: `[batch, time, text_dim]` → `[batch, time, goal_dim]`
    pub fn forward(&self, text: Tensor<3>) -> Tensor<3> {
        let x = relu(self.fc1.forward(l2_normalise(text)));
        let x = relu(self.fc2.forward(x));
        self.norm.forward(self.fc3.forward(x))
    }
}

/// An MLP of `layers` × (Linear + ReLU) (MCIL's plan proposal network: 4 × 2048).
#[derive(Module, Debug)]
pub struct ReluMlp {
    /// The layers.
    pub layers: Vec<Linear>,
}

impl ReluMlp {
    /// `d_in → hidden → … → hidden` with `layers` Linear layers.
    pub fn new(d_in: usize, hidden: usize, layers: usize, device: &Device) -> Self {
        let layers = (0..layers)
            .map(|i| linear_default(if i == 0 { d_in } else { hidden }, hidden, true, device))
            .collect();
        ReluMlp { layers }
    }

    /// Applies every layer with ReLU.
    pub fn forward<const D: usize>(&self, mut x: Tensor<D>) -> Tensor<D> {
        for l in &self.layers {
            x = relu(l.forward(x));
        }
        x
    }
}

/// The ground-truth future of every window position as one feature vector per future step,
/// for the plan posteriors: `(x·v, y·v, z·v)` per joint (metres) followed by the 42 validity
/// flags `v` (0 past the episode end).
///
/// # Shapes
/// - output: `[batch, time, horizon, 42·4]`
pub fn future_features(targets: &Targets) -> Tensor<4> {
    let [b, l, h, j] = targets.future_valid.dims();
    let v = targets.future_valid.clone();
    let xyz = targets.future_pose.clone() * v.clone().reshape([b, l, h, j, 1]);
    Tensor::cat(vec![xyz.reshape([b, l, h, j * 3]), v], 3)
}

/// Number of values per step of [`future_features`].
pub const FUTURE_FEATURES: usize = JOINTS * 4;

/// Softplus + 1e-4 (the standard deviations of MCIL's plan networks).
pub fn positive_std<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    burn::tensor::activation::softplus(x, 1.0).add_scalar(1e-4)
}

/// KL(q ‖ p) of diagonal Gaussians, summed over the last axis (analytic):
/// `Σ_d log(σp/σq) + (σq² + (μq − μp)²) / (2σp²) − ½`.
///
/// # Shapes
/// - every input `[..., dim]` → `[...]` with the last axis kept as 1
pub fn gaussian_kl<const D: usize>(
    mu_q: Tensor<D>,
    sd_q: Tensor<D>,
    mu_p: Tensor<D>,
    sd_p: Tensor<D>,
) -> Tensor<D> {
    let var_p = sd_p.clone().powi_scalar(2);
    let num = sd_q.clone().powi_scalar(2) + (mu_q - mu_p).powi_scalar(2);
    let kl = (sd_p.log() - sd_q.log()) + num.div(var_p.mul_scalar(2.0)).sub_scalar(0.5);
    kl.sum_dim(D - 1)
}

/// KL(q ‖ p) of independent categoricals given their logits, summed over variables and classes:
/// `Σ_i Σ_c q_ic (log q_ic − log p_ic)`, from log-softmax for stability.
///
/// # Shapes
/// - logits: `[n, vars, classes]` → `[n]`
pub fn categorical_kl(logits_q: Tensor<3>, logits_p: Tensor<3>) -> Tensor<1> {
    let [n, _, _] = logits_q.dims();
    let lq = log_softmax(logits_q, 2);
    let lp = log_softmax(logits_p, 2);
    (lq.clone().exp() * (lq - lp)).reshape([n as i32, -1]).sum_dim(1).reshape([n])
}

/// The one-hot of the largest entry along the last axis.
pub fn one_hot_max(x: Tensor<3>) -> Tensor<3> {
    let m = x.clone().max_dim(2);
    x.clone().greater_equal(m.expand(x.shape())).float()
}

/// A straight-through sample of independent categoricals (HULC's
/// `OneHotCategoricalStraightThrough.rsample`): a hard one-hot sample per variable forward
/// (drawn by the Gumbel-max trick, which is an exact categorical sample), plus
/// `probs − stopgrad(probs)`, so the gradient to the logits is the softmax Jacobian's. No
/// temperature and no Gumbel noise in the gradient path (not Gumbel-softmax).
///
/// # Shapes
/// - logits: `[n, vars, classes]` → same
pub fn straight_through_sample(logits: Tensor<3>) -> Tensor<3> {
    let probs = softmax(logits.clone(), 2);
    let u = Tensor::<3>::random(logits.shape(), Distribution::Uniform(1e-7, 1.0 - 1e-7), &logits.device());
    let gumbel = u.log().neg().log().neg();
    let hard = one_hot_max(logits.detach() + gumbel);
    hard + probs.clone() - probs.detach()
}

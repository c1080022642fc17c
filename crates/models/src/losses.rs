//! Losses (§3.3 eqs. 13–15, §3.4 eq. 23) and the loss report.
//!
//! - L_P: SmoothL1 (β = 0.01 m = 10 mm, `LossWeights::smooth_l1_beta`) mean over valid (sample,
//!   timestep, step, joint, xyz) entries;
//! - L_va: BCE with logits over every joint of every existing future step;
//! - L_V (eq. 13), L_F (eq. 14): MSE over C_v, masked means over valid timesteps / Exo frames;
//! - L_E: MAE `norm_pix_loss` MSE of the frame t+3 (per-patch mean / unbiased std + 1e-6,
//!   docs/design.md §4 DERM), on timesteps t < L−3 whose t+3 is a real timestep;
//! - L_overall = λ_V L_V + λ_F L_F + λ_E L_E + λ_P L_P + λ_va L_va (eqs. 15, 23).

use burn::config::Config;
use burn::tensor::Tensor;

/// Loss weights (§4.1.3).
#[derive(Config, Debug)]
pub struct LossWeights {
    /// λ_P (3e3).
    #[config(default = 3e3)]
    pub pose: f64,
    /// λ_va (1.0).
    #[config(default = 1.0)]
    pub validity: f64,
    /// λ_V (1.0).
    #[config(default = 1.0)]
    pub video: f64,
    /// λ_F (0.1).
    #[config(default = 0.1)]
    pub frame: f64,
    /// λ_E (1.0).
    #[config(default = 1.0)]
    pub ego: f64,
    /// SmoothL1 β of L_P, in metres (the unit of the model's coordinates): 0.01 m = 10 mm. The
    /// paper does not give β; PyTorch's default 1 (m) would make L_P a plain squared error at
    /// every error that occurs (forecast errors are 5–150 mm), so large errors (a hand entering
    /// the view far from its anchor) would dominate. With 10 mm the loss is quadratic below a
    /// centimetre per coordinate and robust (L1) above.
    #[config(default = 0.01)]
    pub smooth_l1_beta: f64,
}

/// Every loss term of one batch (unweighted terms; `total` is weighted). Terms of disabled
/// modules are zero.
#[derive(Debug, Clone)]
pub struct LossReport {
    /// L_overall, `[1]`; call `backward()` on it.
    pub total: Tensor<1>,
    /// L_P.
    pub pose: Tensor<1>,
    /// L_va.
    pub validity: Tensor<1>,
    /// L_V.
    pub video: Tensor<1>,
    /// L_F.
    pub frame: Tensor<1>,
    /// L_E.
    pub ego: Tensor<1>,
    /// The method's own term, unweighted (KL of MCIL / HULC, the uncertainty loss of USST;
    /// zero for the others; its weight is the method's).
    pub method: Tensor<1>,
}

/// Host values of a [`LossReport`] (for logs).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossValues {
    /// L_overall.
    pub total: f64,
    /// L_P.
    pub pose: f64,
    /// L_va.
    pub validity: f64,
    /// L_V.
    pub video: f64,
    /// L_F.
    pub frame: f64,
    /// L_E.
    pub ego: f64,
    /// The method's own term.
    #[serde(default)]
    pub method: f64,
}

impl std::ops::AddAssign for LossValues {
    /// Term by term (the parts of one batch computed on several devices).
    fn add_assign(&mut self, o: LossValues) {
        self.total += o.total;
        self.pose += o.pose;
        self.validity += o.validity;
        self.video += o.video;
        self.frame += o.frame;
        self.ego += o.ego;
        self.method += o.method;
    }
}

impl LossReport {
    /// Reads every term back to the host (synchronises the device).
    pub fn values(&self) -> LossValues {
        let f = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        LossValues {
            total: f(&self.total),
            pose: f(&self.pose),
            validity: f(&self.validity),
            video: f(&self.video),
            frame: f(&self.frame),
            ego: f(&self.ego),
            method: f(&self.method),
        }
    }
}

/// The denominators of the masked means of one shard of a batch split across data-parallel
/// workers: every shard's loss divides by the mask sum of the whole batch, so the shards' losses
/// (and gradients) add up to the whole batch's exactly.
pub trait ShardedMeans: Send + Sync {
    /// The whole batch's mask sum of this shard's next masked mean, whose own mask sum is
    /// `local`; an error when the other shards cannot answer (one failed, or they compute
    /// different losses).
    fn global(&self, local: f64) -> Result<f64, String>;
}

std::thread_local! {
    static SHARDED: std::cell::RefCell<Option<std::sync::Arc<dyn ShardedMeans>>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` (a method's loss) on this thread with the masked means normalised by `means`.
pub fn with_sharded_means<R>(means: std::sync::Arc<dyn ShardedMeans>, f: impl FnOnce() -> R) -> R {
    struct Reset(Option<std::sync::Arc<dyn ShardedMeans>>);
    impl Drop for Reset {
        fn drop(&mut self) {
            SHARDED.with(|s| *s.borrow_mut() = self.0.take());
        }
    }
    let _reset = Reset(SHARDED.with(|s| s.borrow_mut().replace(means)));
    f()
}

/// `Σ x·m / max(Σ m, 1)`; `m` must broadcast to `x`'s shape (0/1 entries). Inside
/// [`with_sharded_means`] the denominator is the whole batch's `Σ m` (a NaN loss if the other
/// shards cannot answer, which the trainer reports with their error).
pub fn masked_mean<const D: usize>(x: Tensor<D>, mask: Tensor<D>) -> Tensor<1> {
    let m = mask.expand(x.shape());
    let num = (x * m.clone()).sum();
    match SHARDED.with(|s| s.borrow().clone()) {
        None => num.div(m.sum().clamp_min(1.0)),
        Some(means) => {
            let local = f64::from(m.sum().into_scalar::<f32>());
            num.div_scalar(means.global(local).map_or(f64::NAN, |g| g.max(1.0)))
        }
    }
}

/// Elementwise SmoothL1 (Huber with β): `0.5 d²/β` if `|d| < β`, else `|d| − 0.5 β`.
pub fn smooth_l1<const D: usize>(pred: Tensor<D>, target: Tensor<D>, beta: f64) -> Tensor<D> {
    let d = (pred - target).abs();
    let quad = d.clone().powi_scalar(2).mul_scalar(0.5 / beta);
    let lin = d.clone().sub_scalar(0.5 * beta);
    quad.mask_where(d.greater_equal_elem(beta), lin)
}

/// Elementwise binary cross-entropy with logits (stable form).
pub fn bce_with_logits<const D: usize>(logits: Tensor<D>, target: Tensor<D>) -> Tensor<D> {
    let pos = logits.clone().clamp_min(0.0);
    let soft = logits.clone().abs().neg().exp().log1p();
    pos - logits * target + soft
}

/// MAE per-patch normalisation: `(x − mean) / (std_unbiased + 1e-6)` over the last axis.
pub fn normalise_patches<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let (var, mean) = x.clone().var_mean(D - 1);
    (x - mean).div(var.sqrt().add_scalar(1e-6))
}

//! AdamW with burn's arithmetic, one pass over each parameter on the CPU backend.
//!
//! burn-optim's `AdamW` composes its update from tensor ops: for every parameter tensor it runs
//! about a dozen element-wise passes (two moment updates, two bias corrections, a square root, an
//! addition, a division, the weight decay and the step), each a separate loop on one thread over
//! a new buffer. In a `perf` profile of a `paper` training step, clipping and AdamW took 0.27 s on
//! one thread against PyTorch's 0.17–0.19 s (docs/performance.md).
//!
//! [`AdamW`] is burn's optimiser with the same update in one loop per parameter, split over
//! rayon for large tensors, where the parameter is a contiguous float32 tensor on the flex
//! backend (burn's backend-extension API, [`AdamWStep`]); everywhere else it calls burn's
//! `AdamW`. Each element goes through the same float32 operations in the same order as burn's
//! ops apply them, so the results are the same bits (the tests below compare them), and the
//! optimiser state is burn's `AdamWState`: the checkpoints' `optimizer.bpk` keeps its format,
//! and runs resume across the change.

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension};
use burn::optim::{AdamWConfig, AdamWState, AdaptiveMomentumState, LearningRate, Optimizer};
use burn::tensor::{Bytes, DType, Device, Tensor};

/// What one step needs besides the tensors, as float32 values the way burn's ops take them.
#[derive(Clone, Copy, Debug)]
pub struct AdamWCoefficients {
    /// β₁.
    pub beta_1: f32,
    /// β₂.
    pub beta_2: f32,
    /// 1 − β₁.
    pub factor_1: f32,
    /// 1 − β₂.
    pub factor_2: f32,
    /// 1 − β₁ᵗ (bias correction of the first moment).
    pub correction_1: f32,
    /// 1 − β₂ᵗ.
    pub correction_2: f32,
    /// ε, added to the square root of the second moment.
    pub epsilon: f32,
    /// 1 − lr · weight decay.
    pub decay: f32,
    /// The learning rate.
    pub lr: f32,
}

/// One AdamW update of a parameter tensor as one operation.
#[backend_extension(Flex)]
pub trait AdamWStep: Backend {
    /// Returns the updated parameter, first moment and second moment.
    fn adamw_step(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        c: AdamWCoefficients,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

impl AdamWStep for Flex {
    fn adamw_step(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        c: AdamWCoefficients,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let (p, g) = (param.to_contiguous(), grad.to_contiguous());
        let (m, v) = (moment_1.to_contiguous(), moment_2.to_contiguous());
        let shape = p.shape();
        let (ps, gs, ms, vs) =
            (p.storage::<f32>(), g.storage::<f32>(), m.storage::<f32>(), v.storage::<f32>());
        let (p1, m1, v1) = update(ps, gs, ms, vs, c);
        let tensor = |data: Vec<f32>| {
            burn::backend::flex::FlexTensor::new(
                Bytes::from_elems(data),
                burn::backend::flex::Layout::contiguous(shape.clone()),
                DType::F32,
            )
        };
        (tensor(p1), tensor(m1), tensor(v1))
    }
}

/// The update of one element, in burn's order of operations: `m ← m·β₁ + g·(1 − β₁)`,
/// `v ← v·β₂ + g²·(1 − β₂)`, `p ← p·(1 − lr·λ) − (m / (1 − β₁ᵗ)) / (√(v / (1 − β₂ᵗ)) + ε) · lr`.
#[inline]
fn element(p: f32, g: f32, m: f32, v: f32, c: &AdamWCoefficients) -> (f32, f32, f32) {
    let m = m * c.beta_1 + g * c.factor_1;
    let v = v * c.beta_2 + (g * g) * c.factor_2;
    let delta = (m / c.correction_1) / ((v / c.correction_2).sqrt() + c.epsilon);
    (p * c.decay - delta * c.lr, m, v)
}

/// Tensors from this many elements are split over rayon's threads, in blocks of [`BLOCK`].
const PARALLEL_ELEMENTS: usize = 1 << 15;
const BLOCK: usize = 1 << 13;

/// [`element`] over whole tensors: the new parameter and moments.
fn update(
    p: &[f32],
    g: &[f32],
    m: &[f32],
    v: &[f32],
    c: AdamWCoefficients,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let n = p.len();
    assert!(
        g.len() == n && m.len() == n && v.len() == n,
        "AdamW: parameter, gradient and moments differ in size"
    );
    let (mut p1, mut m1, mut v1) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    let block = |i0: usize, po: &mut [f32], mo: &mut [f32], vo: &mut [f32]| {
        for j in 0..po.len() {
            let i = i0 + j;
            (po[j], mo[j], vo[j]) = element(p[i], g[i], m[i], v[i], &c);
        }
    };
    if n >= PARALLEL_ELEMENTS && rayon::current_num_threads() > 1 {
        use rayon::prelude::*;
        p1.par_chunks_mut(BLOCK)
            .zip(m1.par_chunks_mut(BLOCK))
            .zip(v1.par_chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(k, ((po, mo), vo))| block(k * BLOCK, po, mo, vo));
    } else {
        block(0, &mut p1, &mut m1, &mut v1);
    }
    (p1, m1, v1)
}

/// AdamW (Loshchilov & Hutter), decoupled weight decay, as burn-optim's `AdamW` without AMSGrad
/// and cautious decay (which the trainer does not use); one pass per parameter on the flex backend.
#[derive(Clone)]
pub struct AdamW {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    weight_decay: f32,
    /// burn's optimiser, for tensors the one-pass update does not cover.
    burn: burn::optim::AdamW,
}

impl AdamW {
    /// AdamW with these coefficients.
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32, weight_decay: f32) -> Self {
        let burn = AdamWConfig::new()
            .with_beta_1(beta_1)
            .with_beta_2(beta_2)
            .with_epsilon(epsilon)
            .with_weight_decay(weight_decay)
            .build();
        Self { beta_1, beta_2, epsilon, weight_decay, burn }
    }

    /// AdamW with the coefficients of a config's `[optim]`.
    pub fn from_config(o: &crate::config::OptimConfig) -> Self {
        Self::new(o.beta1 as f32, o.beta2 as f32, o.eps as f32, o.weight_decay as f32)
    }

    /// Whether the one-pass update takes this parameter.
    fn covers<const D: usize>(tensor: &Tensor<D>, grad: &Tensor<D>) -> bool {
        let on_flex = |t: &Tensor<D>| matches!(t.device().as_dispatch(), DispatchDevice::Flex(_));
        on_flex(tensor)
            && on_flex(grad)
            && tensor.dtype() == DType::F32
            && grad.dtype() == DType::F32
            && tensor.dims() == grad.dims()
    }
}

impl Optimizer for AdamW {
    type State<const D: usize> = AdamWState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let covered = Self::covers(&tensor, &grad)
            && state.as_ref().is_none_or(|s| {
                s.momentum.max_moment_2.is_none()
                    && Self::covers(&tensor, &s.momentum.moment_1)
                    && Self::covers(&tensor, &s.momentum.moment_2)
            });
        if !covered {
            return self.burn.step(lr, tensor, grad, state);
        }
        // A first step starts from zero moments: m·β₁ + g·(1 − β₁) is then exactly g·(1 − β₁),
        // burn's initial value, and likewise for v.
        let (time, m, v) = match state {
            Some(s) => (s.momentum.time + 1, s.momentum.moment_1, s.momentum.moment_2),
            None => (1, grad.zeros_like(), grad.zeros_like()),
        };
        let t = time as i32;
        let decay_rate = lr * self.weight_decay as f64;
        let c = AdamWCoefficients {
            beta_1: self.beta_1,
            beta_2: self.beta_2,
            factor_1: 1.0 - self.beta_1,
            factor_2: 1.0 - self.beta_2,
            correction_1: 1f32 - self.beta_1.powi(t),
            correction_2: 1f32 - self.beta_2.powi(t),
            epsilon: self.epsilon,
            decay: (1.0 - decay_rate) as f32,
            lr: lr as f32,
        };
        let (p, m, v) = <Dispatch as AdamWStep>::adamw_step(
            tensor.into_dispatch(),
            grad.into_dispatch(),
            m.into_dispatch(),
            v.into_dispatch(),
            c,
        );
        let momentum = AdaptiveMomentumState::new(time, Tensor::from_dispatch(m), Tensor::from_dispatch(v));
        (Tensor::from_dispatch(p), Some(AdamWState::new(momentum)))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <burn::optim::AdamW as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn data(n: usize, salt: u64) -> Vec<f32> {
        (0..n as u64)
            .map(|i| {
                let x =
                    (i + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt.wrapping_mul(0xD1B5_4A32_D192_ED03);
                ((x >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    fn bits<const D: usize>(t: &Tensor<D>) -> Vec<u32> {
        t.to_data().try_to_vec::<f32>().expect("f32").into_iter().map(f32::to_bits).collect()
    }

    /// Three steps of both optimisers from the same parameter and gradients: parameters and both
    /// moments agree to the bit, with and without weight decay, below and above the parallel size.
    #[test]
    fn matches_burns_adamw_to_the_bit() {
        let dev = Device::flex();
        for (n, wd) in [(37usize, 1e-4f32), (3 * BLOCK + 11, 0.05), (PARALLEL_ELEMENTS + 5, 0.0)] {
            let ours = AdamW::new(0.9, 0.999, 1e-8, wd);
            let burns = AdamWConfig::new().with_epsilon(1e-8).with_weight_decay(wd).build();
            let p0 = Tensor::<2>::from_data(TensorData::new(data(n, 1), [1, n]), &dev);
            let (mut pa, mut pb) = (p0.clone(), p0);
            let (mut sa, mut sb) = (None, None);
            for step in 0..3u64 {
                let g = Tensor::<2>::from_data(TensorData::new(data(n, 10 + step), [1, n]), &dev);
                let lr = 1e-3 * (step + 1) as f64;
                (pa, sa) = ours.step(lr, pa, g.clone(), sa);
                (pb, sb) = burns.step(lr, pb, g, sb);
                let (a, b) = (sa.as_ref().expect("state"), sb.as_ref().expect("state"));
                assert_eq!(a.momentum.time, b.momentum.time);
                assert_eq!(bits(&pa), bits(&pb), "parameter, n = {n}, step {step}");
                assert_eq!(bits(&a.momentum.moment_1), bits(&b.momentum.moment_1), "m, n = {n}");
                assert_eq!(bits(&a.momentum.moment_2), bits(&b.momentum.moment_2), "v, n = {n}");
            }
        }
    }

    /// A strided (transposed) parameter takes the one-pass update on its contiguous copy.
    #[test]
    fn a_transposed_parameter_is_updated_like_burns() {
        let dev = Device::flex();
        let p = Tensor::<2>::from_data(TensorData::new(data(12, 3), [3, 4]), &dev).transpose();
        let g = Tensor::<2>::from_data(TensorData::new(data(12, 4), [4, 3]), &dev);
        let ours = AdamW::new(0.9, 0.95, 1e-6, 0.01);
        let burns = AdamWConfig::new().with_beta_2(0.95).with_epsilon(1e-6).with_weight_decay(0.01).build();
        let (a, _) = ours.step(0.01, p.clone(), g.clone(), None);
        let (b, _) = burns.step(0.01, p, g, None);
        assert_eq!(bits(&a), bits(&b));
    }
}

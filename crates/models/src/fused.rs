//! Attention and LayerNorm with their own backward passes, for training on the CPU backend.
//!
//! burn 0.22's autodiff has no attention node: `Autodiff<B>::attention` runs the backend-generic
//! fallback, eleven differentiable ops (`QKᵀ`, scale, mask fill, max, subtract, exp, sum, divide,
//! `·V`, two clamps), each of them recorded, and its backward runs the backward of each. On the
//! flex backend those element-wise ops run on one thread over `[batch, heads, sq, sk]` score
//! tensors; in a `perf` profile of a `paper` training step they were the largest item of the time
//! that runs on one thread (docs/performance.md). LayerNorm is the same story on a smaller scale:
//! autodiff records the default decomposition (mean, subtract, square, mean, add, sqrt, divide,
//! multiply, add), each op a pass on one thread, and as many in the backward.
//!
//! [`attention`] is one autodiff node instead (burn's backend-extension API): the forward is
//! flex's fused attention (the one inference uses), and the backward is
//! `burn_flex::ops::attention::attention_backward`, which recomputes the probabilities per
//! (batch, head) pair and forms the three gradients with five products, pairs in parallel.
//! [`layer_norm`] is one node the same way: flex's fused `layer_norm` forward (rows in parallel)
//! and `burn_flex::ops::activation::layer_norm_backward`, which recomputes each row's mean and
//! variance and forms the input's gradient and the parameters', rows in parallel. Both kernels are
//! part of the carried burn-flex patch (`patches/burn-flex/PATCH.md`).
//!
//! The attention node covers what its kernel covers (float32 and float64, query and key/value
//! heads equal, a boolean mask, no bias or softcap); for anything else and on other backends
//! [`crate::layers::sdpa`] calls burn's `attention` as before. The LayerNorm node covers float32
//! and float64. The values are those of burn's ops: the tests below compare outputs and gradients
//! with them.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::ops::activation::layer_norm_backward;
use burn::backend::flex::ops::attention::attention_backward;
use burn::backend::ops::{AttentionModuleOptions, ModuleOps};
use burn::backend::tensor::{BoolTensor, FloatTensor};
use burn::backend::{Autodiff, Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension};
use burn::tensor::{Bool, DType, Tensor};

/// Scaled dot-product attention as one operation with its own backward (the extension macro
/// takes no optional tensors, hence a masked and an unmasked method).
#[backend_extension(Flex, Autodiff)]
pub trait FusedAttention: Backend {
    /// `softmax(q kᵀ · scale) v`, as `ModuleOps::attention` without mask or bias.
    fn fused_attention(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self>;

    /// `softmax(q kᵀ · scale, masked where mask is true) v`.
    fn fused_attention_masked(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        mask: BoolTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self>;
}

impl FusedAttention for Flex {
    fn fused_attention(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self> {
        Flex::attention(query, key, value, None, None, options)
    }

    fn fused_attention_masked(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        mask: BoolTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self> {
        Flex::attention(query, key, value, Some(mask), None, options)
    }
}

/// What the backward saves: query, key, value, mask and options.
type AttentionState = (
    FloatTensor<Flex>,
    FloatTensor<Flex>,
    FloatTensor<Flex>,
    Option<BoolTensor<Flex>>,
    AttentionModuleOptions,
);

#[derive(Debug)]
struct AttentionBackward;

impl Backward<Flex, 3> for AttentionBackward {
    type State = AttentionState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_q, node_k, node_v] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (q, k, v, mask, options) = ops.state;
        // `fused_attention` records this node only for inputs the kernel covers.
        let Some((dq, dk, dv)) = attention_backward(q, k, v, grad, mask, options) else {
            unreachable!("attention_backward covers every input fused_attention records")
        };
        for (node, g) in [(node_q, dq), (node_k, dk), (node_v, dv)] {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, g);
            }
        }
    }
}

impl<C: CheckpointStrategy> FusedAttention for Autodiff<Flex, C> {
    fn fused_attention(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self> {
        attention_node::<C>(query, key, value, None, options)
    }

    fn fused_attention_masked(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        mask: BoolTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self> {
        attention_node::<C>(query, key, value, Some(mask), options)
    }
}

/// The attention node: flex's fused forward, [`AttentionBackward`] recorded where an input is
/// tracked; burn's own op for inputs the kernel does not cover.
fn attention_node<C: CheckpointStrategy>(
    query: FloatTensor<Autodiff<Flex, C>>,
    key: FloatTensor<Autodiff<Flex, C>>,
    value: FloatTensor<Autodiff<Flex, C>>,
    mask: Option<BoolTensor<Autodiff<Flex, C>>>,
    options: AttentionModuleOptions,
) -> FloatTensor<Autodiff<Flex, C>> {
    if !covered(query.primitive(), key.primitive(), value.primitive(), &options) {
        return <Autodiff<Flex, C> as ModuleOps<Autodiff<Flex, C>>>::attention(
            query, key, value, mask, None, options,
        );
    }
    let nodes = [query.node(), key.node(), value.node()];
    let (q, k, v) = (query.into_primitive(), key.into_primitive(), value.into_primitive());
    match AttentionBackward.prepare::<C>(nodes).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let out = Flex::attention(q.clone(), k.clone(), v.clone(), mask.clone(), None, options);
            prep.finish((q, k, v, mask, options), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(Flex::attention(q, k, v, mask, None, options)),
    }
}

/// Whether `attention_backward` takes these inputs.
fn covered(
    q: &FloatTensor<Flex>,
    k: &FloatTensor<Flex>,
    v: &FloatTensor<Flex>,
    options: &AttentionModuleOptions,
) -> bool {
    let (qs, ks, vs) = (q.shape(), k.shape(), v.shape());
    matches!(q.dtype(), DType::F32 | DType::F64)
        && k.dtype() == q.dtype()
        && v.dtype() == q.dtype()
        && options.softcap.is_none()
        && qs.num_dims() == 4
        && ks.num_dims() == 4
        && vs.num_dims() == 4
        && ks[1] == qs[1]
        && vs[1] == qs[1]
}

/// Whether `x` lives on an autodiff device over flex, where [`attention`] and [`layer_norm`] run
/// as one node each.
pub fn applies<const D: usize>(x: &Tensor<D>) -> bool {
    match x.device().as_dispatch() {
        DispatchDevice::Autodiff(inner) => matches!(**inner, DispatchDevice::Flex(_)),
        _ => false,
    }
}

/// Scaled dot-product attention (1/√d scale) as one autodiff node; call it where [`applies`].
///
/// # Shapes
/// - q: `[n, heads, sq, d]`, k/v: `[n, heads, sk, d]`, mask: `[n, heads, sq, sk]` (true = masked)
/// - output: `[n, heads, sq, d]`
pub fn attention(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, mask: Option<Tensor<4, Bool>>) -> Tensor<4> {
    let (q, k, v) = (q.into_dispatch(), k.into_dispatch(), v.into_dispatch());
    let options = AttentionModuleOptions::default();
    Tensor::from_dispatch(match mask {
        Some(m) => <Dispatch as FusedAttention>::fused_attention_masked(q, k, v, m.into_dispatch(), options),
        None => <Dispatch as FusedAttention>::fused_attention(q, k, v, options),
    })
}

/// LayerNorm over the last axis as one operation with its own backward.
#[backend_extension(Flex, Autodiff)]
pub trait FusedLayerNorm: Backend {
    /// `(x − mean) / √(var + ε) · gamma + beta`, as `ModuleOps::layer_norm` with a shift.
    fn fused_layer_norm(
        input: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;
}

impl FusedLayerNorm for Flex {
    fn fused_layer_norm(
        input: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self> {
        Flex::layer_norm(input, gamma, Some(beta), epsilon)
    }
}

#[derive(Debug)]
struct LayerNormBackward;

impl Backward<Flex, 3> for LayerNormBackward {
    /// Input, gamma, epsilon.
    type State = (FloatTensor<Flex>, FloatTensor<Flex>, f64);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x, gamma, epsilon) = ops.state;
        let params = node_gamma.is_some() || node_beta.is_some();
        // `fused_layer_norm` records this node only for dtypes the kernel covers.
        let Some((dx, dparams)) = layer_norm_backward(x, Some(gamma), grad, epsilon, params) else {
            unreachable!("layer_norm_backward covers every input fused_layer_norm records")
        };
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, dx);
        }
        if let Some((dgamma, dbeta)) = dparams {
            for (node, g) in [(node_gamma, dgamma), (node_beta, dbeta)] {
                if let Some(node) = node {
                    grads.register::<Flex>(node.id, g);
                }
            }
        }
    }
}

impl<C: CheckpointStrategy> FusedLayerNorm for Autodiff<Flex, C> {
    fn fused_layer_norm(
        input: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self> {
        let dtype = input.primitive().dtype();
        if !matches!(dtype, DType::F32 | DType::F64)
            || gamma.primitive().dtype() != dtype
            || beta.primitive().dtype() != dtype
        {
            return <Self as ModuleOps<Self>>::layer_norm(input, gamma, Some(beta), epsilon);
        }
        let nodes = [input.node(), gamma.node(), beta.node()];
        let (x, g, b) = (input.into_primitive(), gamma.into_primitive(), beta.into_primitive());
        match LayerNormBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = Flex::layer_norm(x.clone(), g.clone(), Some(b), epsilon);
                prep.finish((x, g, epsilon), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::layer_norm(x, g, Some(b), epsilon)),
        }
    }
}

/// LayerNorm over the last axis as one autodiff node; call it where [`applies`].
///
/// # Shapes
/// - x: `[..., c]`, gamma, beta: `[c]` → `[..., c]`
pub fn layer_norm<const D: usize>(
    x: Tensor<D>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    epsilon: f64,
) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedLayerNorm>::fused_layer_norm(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        epsilon,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::module::{attention as burn_attention, layer_norm as burn_layer_norm};
    use burn::tensor::{Device, TensorData};

    fn max_diff(a: Tensor<4>, b: Tensor<4>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// Values in [-1.5, 1.5) from a fixed sequence (tests run in parallel and share flex's one
    /// random state, so the inputs of the two runs are not drawn from it).
    fn data<const D: usize>(shape: [usize; D], salt: u64) -> TensorData {
        let n = shape.iter().product::<usize>() as u64;
        let v = (0..n).map(|i| {
            let x = (i + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt.wrapping_mul(0xD1B5_4A32_D192_ED03);
            ((x >> 40) as f32 / (1u64 << 24) as f32) * 3.0 - 1.5
        });
        TensorData::new(v.collect::<Vec<f32>>(), shape)
    }

    /// Output and the gradients of q, k and v of `sum(attention(q, k, v) ⊙ w)`, through the fused
    /// node or through burn's op; `tracked` says which of q, k, v require gradients.
    fn run(
        fused: bool,
        shapes: [[usize; 4]; 3],
        mask: Option<&TensorData>,
        tracked: [bool; 3],
    ) -> Vec<Option<Tensor<4>>> {
        let dev = Device::flex().autodiff();
        let mut inputs = (0..3).map(|i| {
            let t = Tensor::<4>::from_data(data(shapes[i], i as u64 + 1), &dev);
            if tracked[i] { t.require_grad() } else { t }
        });
        let (q, k, v) = (inputs.next().expect("q"), inputs.next().expect("k"), inputs.next().expect("v"));
        let mask = mask.map(|m| Tensor::<4, Bool>::from_data(m.clone(), &dev));
        let out = if fused {
            assert!(applies(&q));
            attention(q.clone(), k.clone(), v.clone(), mask)
        } else {
            burn_attention(q.clone(), k.clone(), v.clone(), mask, None, AttentionModuleOptions::default())
        };
        let w = Tensor::<4>::from_data(data(out.dims(), 4), &dev);
        let grads = (out.clone() * w).sum().backward();
        let mut res = vec![Some(out.inner())];
        res.extend([q, k, v].iter().map(|t| t.grad(&grads)));
        res
    }

    fn compare(shapes: [[usize; 4]; 3], mask: Option<TensorData>, tracked: [bool; 3]) {
        let a = run(true, shapes, mask.as_ref(), tracked);
        let b = run(false, shapes, mask.as_ref(), tracked);
        for (i, (x, y)) in a.into_iter().zip(b).enumerate() {
            match (x, y) {
                (Some(x), Some(y)) => {
                    let scale = y.clone().abs().max().into_scalar::<f32>().max(1.0);
                    let d = max_diff(x, y);
                    assert!(d <= 1e-5 * scale, "output/grad {i}: max difference {d} (largest {scale})");
                }
                (None, None) => assert!(i > 0 && !tracked[i - 1], "gradient {i} missing"),
                (x, y) => panic!("gradient {i}: fused {} vs burn {}", x.is_some(), y.is_some()),
            }
        }
    }

    /// A causal mask with key padding: batch 1 pads its first two keys, so its first two query
    /// rows have every key masked (burn's op gives them zero output and zero gradient).
    fn padded_causal(b: usize, h: usize, sq: usize, sk: usize) -> TensorData {
        let mut m = Vec::with_capacity(b * h * sq * sk);
        for bi in 0..b {
            for _ in 0..h {
                for i in 0..sq {
                    for j in 0..sk {
                        m.push(j > i + (sk - sq) || (bi == 1 && j < 2 + (sk - sq)));
                    }
                }
            }
        }
        TensorData::new(m, [b, h, sq, sk])
    }

    #[test]
    fn masked_attention_matches_burns_op_with_fully_masked_rows() {
        let (b, h, sq, sk) = (2, 3, 7, 9);
        compare([[b, h, sq, 5], [b, h, sk, 5], [b, h, sk, 4]], Some(padded_causal(b, h, sq, sk)), [true; 3]);
    }

    #[test]
    fn unmasked_attention_matches_burns_op() {
        compare([[2, 4, 6, 8], [2, 4, 11, 8], [2, 4, 11, 8]], None, [true; 3]);
    }

    #[test]
    fn only_tracked_inputs_get_gradients() {
        let (b, h, sq, sk) = (2, 2, 5, 5);
        compare(
            [[b, h, sq, 3], [b, h, sk, 3], [b, h, sk, 3]],
            Some(padded_causal(b, h, sq, sk)),
            [false, true, true],
        );
        compare([[b, h, sq, 3], [b, h, sk, 3], [b, h, sk, 3]], None, [true, false, false]);
    }

    /// Enough heads and length for the kernel's parallel path (rayon over (batch, head) pairs).
    #[test]
    fn the_parallel_path_matches_burns_op() {
        let (b, h, sq, sk) = (2, 6, 40, 40);
        compare(
            [[b, h, sq, 16], [b, h, sk, 16], [b, h, sk, 16]],
            Some(padded_causal(b, h, sq, sk)),
            [true; 3],
        );
    }

    /// The model's own call: q, k and v are head splits of one `[b, s, 3c]` projection (strided
    /// views the kernels read in place), the mask is `[b, 1, s, s]` expanded over the heads, and
    /// the output is merged back; the output and the projection's gradient, fused or burn's op.
    fn run_split_heads(fused: bool, [b, s, heads, d]: [usize; 4]) -> [Tensor<3>; 2] {
        let dev = Device::flex().autodiff();
        let c = heads * d;
        let x = Tensor::<3>::from_data(data([b, s, 3 * c], 7), &dev).require_grad();
        let mut parts = x.clone().chunk(3, 2).into_iter().map(|p| nn::split_heads(p, heads));
        let (q, k, v) = (parts.next().expect("q"), parts.next().expect("k"), parts.next().expect("v"));
        let mask = Tensor::<4, Bool>::from_data(padded_causal(b, 1, s, s), &dev).expand([b, heads, s, s]);
        let ctx = if fused {
            assert!(applies(&q));
            attention(q, k, v, Some(mask))
        } else {
            burn_attention(q, k, v, Some(mask), None, AttentionModuleOptions::default())
        };
        let out = nn::merge_heads(ctx);
        let w = Tensor::<3>::from_data(data(out.dims(), 8), &dev);
        let grads = (out.clone() * w).sum().backward();
        [out.inner(), x.grad(&grads).expect("projection gradient")]
    }

    #[test]
    fn attention_of_head_split_projections_matches_burns_op() {
        for shape in [[2, 9, 3, 4], [2, 40, 6, 16]] {
            let fused = run_split_heads(true, shape);
            let reference = run_split_heads(false, shape);
            for (i, (x, y)) in fused.into_iter().zip(reference).enumerate() {
                let scale = y.clone().abs().max().into_scalar::<f32>().max(1.0);
                let d = (x - y).abs().max().into_scalar::<f32>();
                assert!(d <= 1e-5 * scale, "{shape:?} output/grad {i}: max difference {d}");
            }
        }
    }

    /// Output and the gradients of x, gamma and beta of `sum(layer_norm(x) ⊙ w)`, through the
    /// fused node or through burn's op; the parameters are tracked where `params` says so.
    fn run_layer_norm(fused: bool, shape: [usize; 3], params: bool) -> Vec<Option<Tensor<3>>> {
        let dev = Device::flex().autodiff();
        let c = shape[2];
        let x = Tensor::<3>::from_data(data(shape, 7), &dev).mul_scalar(3.0).add_scalar(0.5).require_grad();
        let gamma = Tensor::<1>::from_data(data([c], 8), &dev).add_scalar(1.0);
        let beta = Tensor::<1>::from_data(data([c], 9), &dev);
        let (gamma, beta) = if params { (gamma.require_grad(), beta.require_grad()) } else { (gamma, beta) };
        let out = if fused {
            assert!(applies(&x));
            layer_norm(x.clone(), gamma.clone(), beta.clone(), 1e-5)
        } else {
            burn_layer_norm(x.clone(), gamma.clone(), Some(beta.clone()), 1e-5)
        };
        let w = Tensor::<3>::from_data(data(shape, 10), &dev);
        let grads = (out.clone() * w).sum().backward();
        let as3 = |t: Option<Tensor<1>>| t.map(|t| t.reshape([1, 1, c]));
        vec![Some(out.inner()), x.grad(&grads), as3(gamma.grad(&grads)), as3(beta.grad(&grads))]
    }

    fn compare_layer_norm(shape: [usize; 3], params: bool) {
        let a = run_layer_norm(true, shape, params);
        let b = run_layer_norm(false, shape, params);
        for (i, (x, y)) in a.into_iter().zip(b).enumerate() {
            match (x, y) {
                (Some(x), Some(y)) => {
                    let scale = y.clone().abs().max().into_scalar::<f32>().max(1.0);
                    let d = (x - y).abs().max().into_scalar::<f32>();
                    assert!(d <= 1e-5 * scale, "output/grad {i}: max difference {d} (largest {scale})");
                }
                (None, None) => assert!(i >= 2 && !params, "gradient {i} missing"),
                (x, y) => panic!("gradient {i}: fused {} vs burn {}", x.is_some(), y.is_some()),
            }
        }
    }

    #[test]
    fn layer_norm_matches_burns_op() {
        compare_layer_norm([2, 5, 24], true);
    }

    /// More than one block of 64 rows, so rows run in parallel and the parameter gradients are
    /// summed over blocks; a width that is not a multiple of the SIMD lanes.
    #[test]
    fn layer_norm_over_several_row_blocks_matches_burns_op() {
        compare_layer_norm([3, 50, 37], true);
    }

    #[test]
    fn layer_norm_with_constant_parameters_gives_only_the_input_gradient() {
        compare_layer_norm([2, 70, 16], false);
    }

    /// The affine-free LayerNorm of AdaLN takes the node with constant ones and zeros.
    #[test]
    fn plain_layer_norm_matches_its_decomposition() {
        let dev = Device::flex().autodiff();
        let grad_of = |fused: bool| {
            let x = Tensor::<3>::from_data(data([2, 9, 20], 11), &dev).require_grad();
            let y = if fused {
                crate::layers::layer_norm_plain(x.clone(), 1e-6)
            } else {
                let (var, mean) = x.clone().var_mean_bias(2);
                (x.clone() - mean).div(var.add_scalar(1e-6).sqrt())
            };
            let w = Tensor::<3>::from_data(data([2, 9, 20], 12), &dev);
            let grads = (y.clone() * w).sum().backward();
            (y.inner(), x.grad(&grads).expect("x is tracked"))
        };
        let ((y1, g1), (y2, g2)) = (grad_of(true), grad_of(false));
        assert!((y1 - y2).abs().max().into_scalar::<f32>() <= 1e-5);
        assert!((g1 - g2).abs().max().into_scalar::<f32>() <= 1e-4);
    }

    #[test]
    fn inference_and_other_devices_keep_burns_op() {
        let x = Tensor::<4>::zeros([1, 1, 2, 2], &Device::flex());
        assert!(!applies(&x));
        assert!(applies(&Tensor::<4>::zeros([1, 1, 2, 2], &Device::flex().autodiff())));
    }
}

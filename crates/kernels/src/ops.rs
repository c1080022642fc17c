//! The kernels as burn operations: backend extensions for flex and autodiff over flex, and the
//! tensor-level functions that pick them where they apply and burn's own ops elsewhere.

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::{FlexDevice, Layout};
use burn::backend::ops::{ActivationOps, AttentionModuleOptions, FloatTensorOps, IntTensorOps, ModuleOps};
use burn::backend::tensor::{BoolTensor, FloatTensor};
use burn::backend::{Autodiff, Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension};
use burn::nn::Dropout;
use burn::tensor::{Bool, DType, Distribution, IntDType, Shape, Tensor};

use crate::attention::covers;
use crate::layer_norm::layer_norm_backward;

/// Whether `x` lives on flex or on autodiff over flex, where this crate's operations run.
pub fn applies<const D: usize>(x: &Tensor<D>) -> bool {
    // The other backends' variants exist with their cargo features only.
    #[allow(unreachable_patterns)]
    match x.device().as_dispatch() {
        DispatchDevice::Flex(_) => true,
        DispatchDevice::Autodiff(inner) => matches!(**inner, DispatchDevice::Flex(_)),
        _ => false,
    }
}

/// Whether `x` lives on autodiff over flex (where the LayerNorm node pays: on flex alone burn's
/// op already is burn-flex's fused forward).
pub fn applies_autodiff<const D: usize>(x: &Tensor<D>) -> bool {
    match x.device().as_dispatch() {
        DispatchDevice::Autodiff(inner) => matches!(**inner, DispatchDevice::Flex(_)),
        _ => false,
    }
}

/// Scaled dot-product attention as one operation with its own backward (the extension macro
/// takes no optional tensors, hence a masked and an unmasked method).
#[backend_extension(Flex, Autodiff)]
pub trait FusedAttention: Backend {
    /// `softmax(q kᵀ · scale) v` (causal where the options say so).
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
        crate::attention::attention(query, key, value, None, options)
    }

    fn fused_attention_masked(
        query: FloatTensor<Self>,
        key: FloatTensor<Self>,
        value: FloatTensor<Self>,
        mask: BoolTensor<Self>,
        options: AttentionModuleOptions,
    ) -> FloatTensor<Self> {
        crate::attention::attention(query, key, value, Some(mask), options)
    }
}

/// What the attention backward saves: query, key, value, mask and options.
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
        // `attention_node` records this node only for inputs the kernel covers.
        let Some((dq, dk, dv)) = crate::attention::attention_backward(q, k, v, grad, mask, options) else {
            unreachable!("attention_backward covers every input attention_node records")
        };
        register(grads, [(node_q.map(|n| n.id), dq), (node_k.map(|n| n.id), dk), (node_v.map(|n| n.id), dv)]);
    }
}

/// Registers each gradient for its parent, where the parent is tracked.
fn register<const N: usize>(grads: &mut Gradients, pairs: [(Option<NodeId>, FloatTensor<Flex>); N]) {
    for (id, g) in pairs {
        if let Some(id) = id {
            grads.register::<Flex>(id, g);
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

/// The attention node: the kernel's forward, [`AttentionBackward`] recorded where an input is
/// tracked; burn's own op for inputs the kernel does not cover.
fn attention_node<C: CheckpointStrategy>(
    query: FloatTensor<Autodiff<Flex, C>>,
    key: FloatTensor<Autodiff<Flex, C>>,
    value: FloatTensor<Autodiff<Flex, C>>,
    mask: Option<BoolTensor<Autodiff<Flex, C>>>,
    options: AttentionModuleOptions,
) -> FloatTensor<Autodiff<Flex, C>> {
    if !covers(query.primitive(), key.primitive(), value.primitive(), &options) {
        return <Autodiff<Flex, C> as ModuleOps<Autodiff<Flex, C>>>::attention(
            query, key, value, mask, None, options,
        );
    }
    let nodes = [query.node(), key.node(), value.node()];
    let (q, k, v) = (query.into_primitive(), key.into_primitive(), value.into_primitive());
    match AttentionBackward.prepare::<C>(nodes).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let out = crate::attention::attention(q.clone(), k.clone(), v.clone(), mask.clone(), options);
            prep.finish((q, k, v, mask, options), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(crate::attention::attention(q, k, v, mask, options)),
    }
}

/// Scaled dot-product attention (1/√d scale): this crate's kernel on flex and autodiff over
/// flex ([`crate::cpu::attention`]), burn's `attention` op elsewhere.
///
/// # Shapes
/// - q: `[n, heads, sq, d]`, k/v: `[n, heads, sk, d]`, mask: `[n, heads, sq, sk]` (true = masked)
/// - output: `[n, heads, sq, d]`
pub fn attention(
    q: Tensor<4>,
    k: Tensor<4>,
    v: Tensor<4>,
    mask: Option<Tensor<4, Bool>>,
    causal: bool,
) -> Tensor<4> {
    let options = AttentionModuleOptions { scale: None, softcap: None, is_causal: causal };
    if !applies(&q) {
        return burn::tensor::module::attention(q, k, v, mask, None, options);
    }
    let (q, k, v) = (q.into_dispatch(), k.into_dispatch(), v.into_dispatch());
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
        register(grads, [(node_x.map(|n| n.id), dx)]);
        if let Some((dgamma, dbeta)) = dparams {
            register(grads, [(node_gamma.map(|n| n.id), dgamma), (node_beta.map(|n| n.id), dbeta)]);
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

/// LayerNorm over the last axis: one autodiff node on autodiff over flex, burn's `layer_norm`
/// op elsewhere (on flex alone that is burn-flex's fused forward).
///
/// # Shapes
/// - x: `[..., c]`, gamma, beta: `[c]` → `[..., c]`
pub fn layer_norm<const D: usize>(
    x: Tensor<D>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    epsilon: f64,
) -> Tensor<D> {
    if !applies_autodiff(&x) {
        return burn::tensor::module::layer_norm(x, gamma, Some(beta), epsilon);
    }
    Tensor::from_dispatch(<Dispatch as FusedLayerNorm>::fused_layer_norm(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        epsilon,
    ))
}

/// LayerNorm over the last axis without affine parameters (biased variance): [`layer_norm`]'s
/// node with constant ones and zeros on autodiff over flex, the decomposition elsewhere.
///
/// # Shapes
/// - x: `[..., c]` → `[..., c]`
pub fn layer_norm_plain<const D: usize>(x: Tensor<D>, epsilon: f64) -> Tensor<D> {
    if applies_autodiff(&x) {
        let c = x.dims()[D - 1];
        let device = x.device();
        return layer_norm(x, Tensor::ones([c], &device), Tensor::zeros([c], &device), epsilon);
    }
    let (var, mean) = x.clone().var_mean_bias(D - 1);
    (x - mean).div(var.add_scalar(epsilon).sqrt())
}

/// GELU (exact erf form) with its gradient, in parallel.
#[backend_extension(Flex, Autodiff)]
pub trait FusedGelu: Backend {
    /// `x · Φ(x)`.
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self>;
}

impl FusedGelu for Flex {
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        crate::gelu::gelu(&x).unwrap_or_else(|| Flex::gelu(x))
    }
}

#[derive(Debug)]
struct GeluBackward;

impl Backward<Flex, 1> for GeluBackward {
    /// The input.
    type State = FloatTensor<Flex>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let x = ops.state;
        if let Some(node) = node {
            let g = crate::gelu::gelu_backward(&x, &grad).unwrap_or_else(|| Flex::gelu_backward(x, grad));
            grads.register::<Flex>(node.id, g);
        }
    }
}

impl<C: CheckpointStrategy> FusedGelu for Autodiff<Flex, C> {
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let nodes = [x.node()];
        let x = x.into_primitive();
        match GeluBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = Flex::fused_gelu(x.clone());
                prep.finish(x, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::fused_gelu(x)),
        }
    }
}

/// GELU, `x · Φ(x)` with the exact (erf) Φ: in parallel on flex and autodiff over flex (the same
/// values as burn's op), burn's `gelu` elsewhere.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !applies(&x) {
        return burn::tensor::activation::gelu(x);
    }
    Tensor::from_dispatch(<Dispatch as FusedGelu>::fused_gelu(x.into_dispatch()))
}

/// The head split of a `[b, s, heads·d]` tensor as a `[b, heads, s, d]` view.
#[backend_extension(Flex, Autodiff)]
pub trait HeadSplit: Backend {
    /// `x.reshape([b, s, heads, d]).swap_dims(1, 2)` without a copy where the channels are
    /// contiguous.
    fn head_split(x: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;
}

impl HeadSplit for Flex {
    fn head_split(x: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let [b, s, c] = x.shape().dims::<3>();
        let d = c / heads;
        let (strides, start) = (x.layout().strides().to_vec(), x.layout().start_offset());
        if strides[2] == 1 {
            let layout =
                Layout::new(Shape::new([b, heads, s, d]), vec![strides[0], d as isize, strides[1], 1], start);
            return x.with_layout(layout);
        }
        let split = Flex::float_reshape(x, Shape::new([b, s, heads, d]));
        Flex::float_swap_dims(split, 1, 2)
    }
}

#[derive(Debug)]
struct HeadSplitBackward;

impl Backward<Flex, 1> for HeadSplitBackward {
    /// The input's shape.
    type State = Shape;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node {
            // The merge: free on the `[b, s, heads, d]` buffers the attention backward writes.
            let merged = Flex::float_reshape(Flex::float_swap_dims(grad, 1, 2), ops.state);
            grads.register::<Flex>(node.id, merged);
        }
    }
}

impl<C: CheckpointStrategy> HeadSplit for Autodiff<Flex, C> {
    fn head_split(x: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let nodes = [x.node()];
        let x = x.into_primitive();
        let shape = x.shape();
        match HeadSplitBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(shape, Flex::head_split(x, heads)),
            OpsKind::UnTracked(prep) => prep.finish(Flex::head_split(x, heads)),
        }
    }
}

/// Splits the channels into heads: `[b, s, heads·d]` → `[b, heads, s, d]`, a view on flex and
/// autodiff over flex even where `x` is itself a strided view (one third of a fused q/k/v
/// projection, say), `reshape` + `swap_dims` elsewhere.
pub fn split_heads(x: Tensor<3>, heads: usize) -> Tensor<4> {
    let [b, n, c] = x.dims();
    assert!(heads > 0 && c.is_multiple_of(heads), "{c} channels do not split into {heads} heads");
    if !applies(&x) {
        return x.reshape([b, n, heads, c / heads]).swap_dims(1, 2);
    }
    Tensor::from_dispatch(<Dispatch as HeadSplit>::head_split(x.into_dispatch(), heads))
}

/// `layer.forward(x)` with the mask drawn by [`crate::cpu::dropout`] on flex (f32): the same
/// rule as burn's `Dropout::forward` (only while the layer trains, on an autodiff device, with
/// a probability above 0; kept values scaled by `1 / (1 − p)`), a mask from a counter-based
/// stream keyed by one draw of burn-flex's seeded generator in place of burn's per-element
/// sampler. Elsewhere it is `layer.forward(x)`.
pub fn dropout<const D: usize>(layer: &Dropout, x: Tensor<D>) -> Tensor<D> {
    if !layer.training.is_enabled() || !x.device().is_autodiff() || layer.prob == 0.0 {
        return x;
    }
    if !applies(&x) || x.dtype() != DType::F32 {
        return layer.forward(x);
    }
    let keep = 1.0 - layer.prob;
    // One u64 from the generator that `Device::seed` seeds (the draw of `rng.random::<u64>()`).
    let key = Flex::int_random(Shape::new([1]), Distribution::Default, &FlexDevice, IntDType::U64);
    let key = key.storage::<u64>()[0];
    let mask = Tensor::<D>::from_data(crate::dropout::bernoulli_f32(x.shape(), keep, key), &x.device());
    (x * mask) * (1.0 / keep)
}

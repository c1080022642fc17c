//! Scaled dot-product attention on flex tensors: a forward that reads its operands in place
//! through their strides and takes the softmax's exp vectorised, and its backward.
//!
//! Per (batch, head) pair the forward forms the scores with one product, masks and normalises
//! them row by row ([`head_probs`]) and multiplies by the values with a second product; the
//! backward recomputes the same probabilities and forms the three gradients with five products
//! (`dV = Pᵀ dO`, `dP = dO Vᵀ`, `dS = P ⊙ (dP − rowsum(P ⊙ dP))`, `dQ = scale · dS K`,
//! `dK = scale · dSᵀ Q`). Pairs run in parallel (rayon) above the same work threshold as
//! burn-flex's own kernel; the products of one pair run on one thread.
//!
//! Outputs and gradients are `[batch, seq, heads, dim]` buffers viewed as `[batch, heads, seq,
//! dim]` ([`HeadsInterleaved`]): the layout that merging the heads back, and a gradient's way
//! back through a head split, read without a copy.
//!
//! [`attention`] covers float32 and float64, query and key/value heads equal, an optional
//! boolean mask, a causal option, no additive bias or softcap, and a score matrix of at most
//! [`NAIVE_SCORE_BUDGET`] elements per pair; for anything else it calls burn-flex's own
//! `attention` (which tiles long sequences). [`attention_backward`] covers the same inputs
//! without the size limit and returns `None` otherwise.

use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Bytes, DType, Element, Shape};
use bytemuck::Pod;
use num_traits::Float;

use crate::shared::SharedOut;

/// The largest score matrix (elements per pair) the forward materialises: burn-flex's own
/// threshold between its naive and its tiled (flash) kernel, so that the two agree on which
/// shapes take which path.
pub const NAIVE_SCORE_BUDGET: usize = 256 * 1024;

/// Fewest multiply-adds over both products for which the pairs run in parallel (below it,
/// rayon's scheduling and the scratch allocations cost more than they save).
const PARALLEL_THRESHOLD: usize = 256 * 1024;

/// Whether [`attention`]'s own kernel and [`attention_backward`] take these inputs (else the
/// forward calls burn-flex's op and the backward gives `None`).
pub fn covers(
    query: &FlexTensor,
    key: &FlexTensor,
    value: &FlexTensor,
    options: &AttentionModuleOptions,
) -> bool {
    let (qs, ks, vs) = (query.layout().shape(), key.layout().shape(), value.layout().shape());
    matches!(query.dtype(), DType::F32 | DType::F64)
        && key.dtype() == query.dtype()
        && value.dtype() == query.dtype()
        && options.softcap.is_none()
        && qs.num_dims() == 4
        && ks.num_dims() == 4
        && vs.num_dims() == 4
        && ks[0] == qs[0]
        && vs[0] == qs[0]
        && ks[1] == qs[1]
        && vs[1] == qs[1]
        && ks[3] == qs[3]
        && vs[2] == ks[2]
        && qs[3] > 0
}

/// `softmax(q kᵀ · scale, masked where mask is true, causal where asked) v`.
///
/// # Shapes
/// - query `[b, h, sq, d]`, key `[b, h, sk, d]`, value `[b, h, sk, dv]`, mask `[b|1, h|1, sq,
///   sk]` (a leading dim expanded with stride 0 reads as one tile)
/// - output `[b, h, sq, dv]`
pub fn attention(
    query: FlexTensor,
    key: FlexTensor,
    value: FlexTensor,
    mask: Option<FlexTensor>,
    options: AttentionModuleOptions,
) -> FlexTensor {
    let fits = query.layout().shape().num_dims() == 4
        && key.layout().shape().num_dims() == 4
        && query.layout().shape()[2] * key.layout().shape()[2] <= NAIVE_SCORE_BUDGET;
    if !fits || !covers(&query, &key, &value, &options) {
        return burn::backend::flex::ops::attention::attention(query, key, value, mask, None, options);
    }
    match query.dtype() {
        DType::F64 => forward::<f64>(query, key, value, mask, options),
        _ => forward::<f32>(query, key, value, mask, options),
    }
}

/// Gradients of [`attention`] with respect to query, key and value given the gradient of its
/// output: `(d_query, d_key, d_value)`, each of its input's shape; rows with every position
/// masked get zero gradients (their output is the constant zero). `None` for what [`covers`]
/// refuses.
pub fn attention_backward(
    query: FlexTensor,
    key: FlexTensor,
    value: FlexTensor,
    grad: FlexTensor,
    mask: Option<FlexTensor>,
    options: AttentionModuleOptions,
) -> Option<(FlexTensor, FlexTensor, FlexTensor)> {
    if !covers(&query, &key, &value, &options) || grad.dtype() != query.dtype() {
        return None;
    }
    let (qs, vs) = (query.layout().shape(), value.layout().shape());
    if grad.layout().shape().dims::<4>() != [qs[0], qs[1], qs[2], vs[3]] {
        return None;
    }
    Some(match query.dtype() {
        DType::F64 => backward::<f64>(query, key, value, grad, mask, options),
        _ => backward::<f32>(query, key, value, grad, mask, options),
    })
}

/// A destination matrix: its first element and its row stride (columns are adjacent).
type Dst<T> = (*mut T, isize);

/// The element types of the kernels: a product through gemm and the softmax's exp.
pub(crate) trait Scalar: Float + Pod + Element + core::ops::AddAssign + Send + Sync {
    /// `dst[m, n] = beta · (lhs @ rhs)` (`dst` row-major with row stride `dst.1`, not read).
    ///
    /// # Safety
    /// The pointers must address valid `[m, k]`, `[k, n]` and `[m, n]` matrices under their
    /// strides, and `dst` must not overlap the operands.
    unsafe fn product(
        mnk: (usize, usize, usize),
        dst: (*mut Self, isize),
        lhs: Mat<Self>,
        rhs: Mat<Self>,
        beta: Self,
    );

    /// `row[i] = exp(row[i] − max)`, returning the sum of the new values (a softmax's
    /// numerator and denominator; `−∞` gives exactly 0).
    fn exp_shifted(row: &mut [Self], max: Self) -> Self {
        let mut sum = Self::zero();
        for s in row.iter_mut() {
            let e = (*s - max).exp();
            *s = e;
            sum += e;
        }
        sum
    }
}

macro_rules! scalar {
    ($ty:ty $(, $exp:ident)?) => {
        impl Scalar for $ty {
            unsafe fn product(
                (m, n, k): (usize, usize, usize),
                dst: (*mut Self, isize),
                lhs: Mat<Self>,
                rhs: Mat<Self>,
                beta: Self,
            ) {
                // SAFETY: forwarded from the caller; one thread, the destination not read.
                unsafe {
                    gemm::gemm(
                        m,
                        n,
                        k,
                        dst.0,
                        1,
                        dst.1,
                        false,
                        lhs.ptr,
                        lhs.cs,
                        lhs.rs,
                        rhs.ptr,
                        rhs.cs,
                        rhs.rs,
                        0.0,
                        beta,
                        false,
                        false,
                        false,
                        gemm::Parallelism::None,
                    );
                }
            }
            $(
                fn exp_shifted(row: &mut [Self], max: Self) -> Self {
                    $exp(row, max)
                }
            )?
        }
    };
}

scalar!(f32, exp_shifted_f32);
scalar!(f64);

/// `exp` of an f32 as Cephes' `expf` computes it (range reduction by `n · ln 2` with a two-part
/// `ln 2`, a degree-5 polynomial, and `2ⁿ` built in the exponent bits), without branches so that
/// loops over it vectorise: within 2 ulp of the correctly rounded value for arguments down to
/// −87.3 (where `2ⁿ` leaves the normal range), 0 below −87.9 and for `−∞`. Only used on softmax
/// numerators, whose arguments are at most 0.
#[inline(always)]
// Cephes' constants as published (each is the f32 it rounds to).
#[allow(clippy::excessive_precision)]
pub(crate) fn exp_f32_poly(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_375;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 · 2²³: adding it rounds to the nearest integer, which lands in the mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let xc = x.clamp(-87.9, 88.0);
    let t = xc * core::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = xc - n * LN2_HI - n * LN2_LO;
    let p = ((((1.987_569_2e-4 * r + 1.398_2e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 5.000_000_1e-1;
    let y = p * r * r + r + 1.0;
    // n + 127 in the exponent field: n ≥ −127 after the clamp, and −127 gives +0.
    let scale = f32::from_bits(((t.to_bits() as i32 - 0x4B40_0000 + 127) as u32) << 23);
    let e = y * scale;
    if x.is_nan() { x } else { e }
}

/// [`Scalar::exp_shifted`] for f32 through [`exp_f32_poly`], eight partial sums.
#[inline(always)]
fn exp_shifted_f32_body(row: &mut [f32], max: f32) -> f32 {
    for s in row.iter_mut() {
        *s = exp_f32_poly(*s - max);
    }
    let mut acc = [0.0f32; 8];
    let mut chunks = row.chunks_exact(8);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    let tail: f32 = chunks.remainder().iter().sum();
    acc.iter().sum::<f32>() + tail
}

// `S` selects the instruction set the macro compiles the body for.
#[allow(clippy::extra_unused_type_parameters)]
#[macerator::with_simd]
fn exp_shifted_f32_simd<S: macerator::Simd>(row: &mut [f32], max: f32) -> f32 {
    // The body is compiled with the instruction set found at run time, so its loops vectorise.
    exp_shifted_f32_body(row, max)
}

pub(crate) fn exp_shifted_f32(row: &mut [f32], max: f32) -> f32 {
    exp_shifted_f32_simd(row, max)
}

/// The sizes, scale and causal offset of one call.
#[derive(Clone, Copy)]
struct Params<T> {
    scale: T,
    causal_offset: Option<isize>,
    seq_q: usize,
    seq_kv: usize,
    head_dim: usize,
    val_dim: usize,
}

impl<T: Scalar> Params<T> {
    fn of(
        query: &FlexTensor,
        key: &FlexTensor,
        value: &FlexTensor,
        options: &AttentionModuleOptions,
    ) -> Self {
        let (qs, ks, vs) = (query.layout().shape(), key.layout().shape(), value.layout().shape());
        let (seq_q, head_dim, seq_kv, val_dim) = (qs[2], qs[3], ks[2], vs[3]);
        let scale = options.scale.unwrap_or_else(|| 1.0 / (head_dim as f64).sqrt());
        Params {
            scale: T::from(scale).unwrap_or_else(T::nan),
            causal_offset: options.is_causal.then_some(seq_kv as isize - seq_q as isize),
            seq_q,
            seq_kv,
            head_dim,
            val_dim,
        }
    }

    fn parallel(&self, pairs: usize) -> bool {
        let work = pairs
            .saturating_mul(self.seq_q)
            .saturating_mul(self.seq_kv)
            .saturating_mul(self.head_dim.saturating_add(self.val_dim));
        pairs > 1 && work >= PARALLEL_THRESHOLD && rayon::current_num_threads() > 1
    }
}

/// A mask as one contiguous buffer and the element steps from one (batch, head) tile to the
/// next (0 along a broadcast dim).
struct MaskTiles {
    tensor: FlexTensor,
    batch_step: usize,
    head_step: usize,
}

impl MaskTiles {
    /// The mask broadcast to `target` = `[b, h, sq, sk]`: a leading dim of 1, or expanded with
    /// stride 0, reads as one tile for every pair; broadcast trailing dims are materialised.
    fn new(mask: FlexTensor, target: [usize; 4]) -> Self {
        let mut mask = mask;
        for dim in 0..2 {
            if mask.layout().shape()[dim] > 1 && mask.layout().strides()[dim] == 0 {
                mask = mask.narrow(dim, 0, 1);
            }
        }
        let s = mask.layout().shape().dims::<4>();
        assert!(
            (0..4).all(|i| s[i] == target[i] || s[i] == 1),
            "attention: mask of shape {s:?} does not broadcast to {target:?}"
        );
        let tile = target[2] * target[3];
        if s[2] != target[2] || s[3] != target[3] {
            let full = burn::backend::flex::ops::expand::expand(mask, Shape::new(target));
            return MaskTiles { tensor: full.to_contiguous(), batch_step: target[1] * tile, head_step: tile };
        }
        MaskTiles {
            tensor: mask.to_contiguous(),
            batch_step: if s[0] == 1 { 0 } else { s[1] * tile },
            head_step: if s[1] == 1 { 0 } else { tile },
        }
    }

    fn tile(&self, b: usize, h: usize, len: usize) -> &[u8] {
        let off = b * self.batch_step + h * self.head_step;
        &self.tensor.bytes()[off..off + len]
    }
}

/// A `[batch, seq, heads, dim]` buffer (the layout of a projection before its head split)
/// holding a `[batch, heads, seq, dim]` tensor.
#[derive(Clone, Copy)]
struct HeadsInterleaved {
    batch: usize,
    heads: usize,
    seq: usize,
    dim: usize,
}

impl HeadsInterleaved {
    fn len(&self) -> usize {
        self.batch * self.seq * self.heads * self.dim
    }

    /// Element offset of row 0 of the (b, h) matrix.
    fn offset(&self, b: usize, h: usize) -> usize {
        b * self.seq * self.heads * self.dim + h * self.dim
    }

    /// Distance between two rows of one (b, h) matrix.
    fn row_stride(&self) -> isize {
        (self.heads * self.dim) as isize
    }

    fn tensor<T: Element + Pod>(&self, data: Vec<T>) -> FlexTensor {
        let (s, h, d) = (self.seq, self.heads, self.dim);
        let layout = Layout::new(
            Shape::from(vec![self.batch, h, s, d]),
            vec![(s * h * d) as isize, d as isize, (h * d) as isize, 1],
            0,
        );
        FlexTensor::new(Bytes::from_elems(data), layout, T::dtype())
    }
}

/// `tensor`, or a contiguous copy of it where a stride is negative (a flipped view), so that
/// [`Operand`] can address it with non-negative strides.
fn readable(tensor: FlexTensor) -> FlexTensor {
    if tensor.layout().strides().iter().all(|&s| s >= 0) { tensor } else { tensor.to_contiguous() }
}

/// A 4-D `[batch, heads, seq, dim]` operand read in place through its (non-negative) strides.
struct Operand<'a, T> {
    data: &'a [T],
    start: usize,
    strides: [usize; 4],
}

impl<'a, T: Element + Pod> Operand<'a, T> {
    fn of(tensor: &'a FlexTensor) -> Self {
        let s = tensor.layout().strides();
        Operand {
            data: tensor.storage(),
            start: tensor.layout().start_offset(),
            strides: [s[0] as usize, s[1] as usize, s[2] as usize, s[3] as usize],
        }
    }

    /// The (b, h) matrix: a pointer to its first element, its row and column strides.
    fn head(&self, b: usize, h: usize) -> Mat<T> {
        let off = self.start + b * self.strides[0] + h * self.strides[1];
        Mat {
            ptr: self.data.as_ptr().wrapping_add(off),
            rs: self.strides[2] as isize,
            cs: self.strides[3] as isize,
        }
    }
}

/// A matrix read through strides (elements).
#[derive(Clone, Copy)]
pub(crate) struct Mat<T> {
    ptr: *const T,
    rs: isize,
    cs: isize,
}

impl<T> Mat<T> {
    /// The transpose (the same elements).
    fn t(self) -> Self {
        Mat { ptr: self.ptr, rs: self.cs, cs: self.rs }
    }

    /// A row-major `[rows, cols]` buffer.
    fn dense(data: &[T], cols: usize) -> Self {
        Mat { ptr: data.as_ptr(), rs: cols as isize, cs: 1 }
    }
}

/// Runs `run(scratch, pair)` for every pair, in parallel where `parallel`.
fn for_each_pair<S: Send>(
    pairs: usize,
    parallel: bool,
    scratch: impl Fn() -> S + Sync + Send,
    run: impl Fn(&mut S, usize) + Sync + Send,
) {
    if parallel {
        use rayon::prelude::*;
        (0..pairs).into_par_iter().for_each_init(scratch, run);
    } else {
        let mut s = scratch();
        for pair in 0..pairs {
            run(&mut s, pair);
        }
    }
}

fn forward<T: Scalar>(
    query: FlexTensor,
    key: FlexTensor,
    value: FlexTensor,
    mask: Option<FlexTensor>,
    options: AttentionModuleOptions,
) -> FlexTensor {
    // Read in place: a head split of a projection is a strided view, and copying it would be a
    // pass over q, k and v on one thread.
    let (query, key, value) = (readable(query), readable(key), readable(value));
    let p = Params::<T>::of(&query, &key, &value, &options);
    let [batch, heads] = [query.layout().shape()[0], query.layout().shape()[1]];
    let out = HeadsInterleaved { batch, heads, seq: p.seq_q, dim: p.val_dim };
    let mut output = vec![T::zero(); out.len()];
    if output.is_empty() || p.seq_kv == 0 {
        return out.tensor(output);
    }
    let tile = p.seq_q * p.seq_kv;
    let mask = mask.map(|m| MaskTiles::new(m, [batch, heads, p.seq_q, p.seq_kv]));
    let (q_op, k_op, v_op) = (Operand::<T>::of(&query), Operand::<T>::of(&key), Operand::<T>::of(&value));
    let dst = SharedOut(output.as_mut_ptr());
    for_each_pair(
        batch * heads,
        p.parallel(batch * heads),
        || vec![T::zero(); tile],
        |scores, pair| {
            let (b, h) = (pair / heads, pair % heads);
            let m = mask.as_ref().map(|m| m.tile(b, h, tile));
            // SAFETY: the operands are views of their tensors under their strides, and every
            // pair writes its own `[seq_q, val_dim]` block of `output` (`HeadsInterleaved`),
            // which outlives the loop.
            unsafe {
                head_probs(q_op.head(b, h), k_op.head(b, h), scores, &p, m);
                T::product(
                    (p.seq_q, p.val_dim, p.seq_kv),
                    (dst.at(out.offset(b, h)), out.row_stride()),
                    Mat::dense(scores, p.seq_kv),
                    v_op.head(b, h),
                    T::one(),
                );
            }
        },
    );
    out.tensor(output)
}

/// The attention probabilities of one (batch, head) pair: `scores[seq_q, seq_kv] = Q @ Kᵀ` (one
/// product), then the scale, the mask and the causal rule and a softmax per row; a row with every
/// position masked is all zeros.
///
/// # Safety
/// `q` and `k` must address valid `[seq_q, head_dim]` and `[seq_kv, head_dim]` matrices.
unsafe fn head_probs<T: Scalar>(q: Mat<T>, k: Mat<T>, scores: &mut [T], p: &Params<T>, mask: Option<&[u8]>) {
    let neg_inf = T::neg_infinity();
    let Params { scale, causal_offset, seq_q, seq_kv, head_dim, .. } = *p;
    // SAFETY: forwarded; `scores` holds `seq_q · seq_kv` elements.
    unsafe {
        T::product((seq_q, seq_kv, head_dim), (scores.as_mut_ptr(), seq_kv as isize), q, k.t(), T::one())
    };
    for qi in 0..seq_q {
        let row = &mut scores[qi * seq_kv..(qi + 1) * seq_kv];
        let mut row_max = neg_inf;
        // The first and last position left unmasked: outside them (the masked tail of a causal
        // row, say) the probabilities are zeros without an exp.
        let (mut first, mut last) = (seq_kv, 0);
        for (ki, s) in row.iter_mut().enumerate() {
            let mut val = *s * scale;
            if mask.is_some_and(|m| m[qi * seq_kv + ki] != 0) {
                val = neg_inf;
            }
            if causal_offset.is_some_and(|off| (ki as isize) > (qi as isize) + off) {
                val = neg_inf;
            }
            *s = val;
            if val > row_max {
                row_max = val;
            }
            if val != neg_inf {
                first = first.min(ki);
                last = ki;
            }
        }
        if row_max == neg_inf {
            row.fill(T::zero());
            continue;
        }
        row[..first].fill(T::zero());
        row[last + 1..].fill(T::zero());
        let live = &mut row[first..=last];
        let inv_sum = T::one() / T::exp_shifted(live, row_max);
        for s in live.iter_mut() {
            *s = *s * inv_sum;
        }
    }
}

fn backward<T: Scalar>(
    query: FlexTensor,
    key: FlexTensor,
    value: FlexTensor,
    grad: FlexTensor,
    mask: Option<FlexTensor>,
    options: AttentionModuleOptions,
) -> (FlexTensor, FlexTensor, FlexTensor) {
    let (query, key, value, grad) = (readable(query), readable(key), readable(value), readable(grad));
    let p = Params::<T>::of(&query, &key, &value, &options);
    let [batch, heads] = [query.layout().shape()[0], query.layout().shape()[1]];
    let tile = p.seq_q * p.seq_kv;
    let mask = mask.map(|m| MaskTiles::new(m, [batch, heads, p.seq_q, p.seq_kv]));
    let (q_op, k_op, v_op, g_op) =
        (Operand::<T>::of(&query), Operand::<T>::of(&key), Operand::<T>::of(&value), Operand::<T>::of(&grad));
    let (dq_out, dk_out, dv_out) = (
        HeadsInterleaved { batch, heads, seq: p.seq_q, dim: p.head_dim },
        HeadsInterleaved { batch, heads, seq: p.seq_kv, dim: p.head_dim },
        HeadsInterleaved { batch, heads, seq: p.seq_kv, dim: p.val_dim },
    );
    let mut dq = vec![T::zero(); dq_out.len()];
    let mut dk = vec![T::zero(); dk_out.len()];
    let mut dv = vec![T::zero(); dv_out.len()];
    if tile > 0 && p.val_dim > 0 {
        let dst = (SharedOut(dq.as_mut_ptr()), SharedOut(dk.as_mut_ptr()), SharedOut(dv.as_mut_ptr()));
        for_each_pair(
            batch * heads,
            p.parallel(batch * heads),
            || (vec![T::zero(); tile], vec![T::zero(); tile]),
            |(probs, dprobs), pair| {
                let (b, h) = (pair / heads, pair % heads);
                let m = mask.as_ref().map(|m| m.tile(b, h, tile));
                let ops = (q_op.head(b, h), k_op.head(b, h), v_op.head(b, h), g_op.head(b, h));
                // SAFETY: the operands are views of their tensors, and every pair writes its own
                // blocks of `dq`, `dk` and `dv` (`HeadsInterleaved`), which outlive the loop.
                unsafe {
                    head_probs(ops.0, ops.1, probs, &p, m);
                    backward_head(
                        ops,
                        probs,
                        dprobs,
                        (
                            (dst.0.at(dq_out.offset(b, h)), dq_out.row_stride()),
                            (dst.1.at(dk_out.offset(b, h)), dk_out.row_stride()),
                            (dst.2.at(dv_out.offset(b, h)), dv_out.row_stride()),
                        ),
                        &p,
                    );
                }
            },
        );
    }
    (dq_out.tensor(dq), dk_out.tensor(dk), dv_out.tensor(dv))
}

/// The backward of one (batch, head) pair given its probabilities `probs`; `dprobs` is scratch
/// of the same size. Writes the pair's `dq`, `dk` and `dv` (each a pointer and a row stride).
///
/// # Safety
/// The operands must address valid matrices of their shapes, and the destinations writable
/// `[seq_q, head_dim]`, `[seq_kv, head_dim]` and `[seq_kv, val_dim]` ones.
unsafe fn backward_head<T: Scalar>(
    (q, k, v, grad): (Mat<T>, Mat<T>, Mat<T>, Mat<T>),
    probs: &[T],
    dprobs: &mut [T],
    (dq, dk, dv): (Dst<T>, Dst<T>, Dst<T>),
    p: &Params<T>,
) {
    let Params { scale, seq_q, seq_kv, head_dim, val_dim, .. } = *p;
    let pm = Mat::dense(probs, seq_kv);
    // SAFETY: forwarded from the caller.
    unsafe {
        // dV[seq_kv, val_dim] = Pᵀ @ dO
        T::product((seq_kv, val_dim, seq_q), dv, pm.t(), grad, T::one());
        // dP[seq_q, seq_kv] = dO @ Vᵀ
        T::product((seq_q, seq_kv, val_dim), (dprobs.as_mut_ptr(), seq_kv as isize), grad, v.t(), T::one());
    }
    // dS = P ⊙ (dP − rowsum(P ⊙ dP)), in place of dP
    for (p_row, d_row) in probs.chunks_exact(seq_kv).zip(dprobs.chunks_exact_mut(seq_kv)) {
        let mut dot = T::zero();
        for (&pv, &dv) in p_row.iter().zip(d_row.iter()) {
            dot += pv * dv;
        }
        for (&pv, dv) in p_row.iter().zip(d_row.iter_mut()) {
            *dv = pv * (*dv - dot);
        }
    }
    let ds = Mat::dense(dprobs, seq_kv);
    // SAFETY: forwarded from the caller.
    unsafe {
        // dQ[seq_q, head_dim] = scale · dS @ K;  dK[seq_kv, head_dim] = scale · dSᵀ @ Q
        T::product((seq_q, head_dim, seq_kv), dq, ds, k, scale);
        T::product((seq_kv, head_dim, seq_q), dk, ds.t(), q, scale);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_poly_matches_libm() {
        // Softmax numerators: exp(x − max) for x − max in [−87, 0], then the masked −∞.
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0f32 * i as f32 / 200_000.0;
            let got = exp_f32_poly(x) as f64;
            let want = (x as f64).exp();
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 3.0e-7, "largest relative error {worst:e}");
        assert_eq!(exp_f32_poly(f32::NEG_INFINITY).to_bits(), 0.0f32.to_bits());
        assert_eq!(exp_f32_poly(-1.0e4), 0.0);
        assert_eq!(exp_f32_poly(0.0), 1.0);
        assert!(exp_f32_poly(f32::NAN).is_nan());
        // The row form: values and their sum, with a masked tail.
        let mut row: Vec<f32> = (0..37).map(|i| -(i as f32) * 0.37).collect();
        row.extend([f32::NEG_INFINITY; 5]);
        let want: Vec<f64> = row.iter().map(|&x| ((x - 0.5) as f64).exp()).collect();
        let sum = exp_shifted_f32(&mut row, 0.5);
        for (g, w) in row.iter().zip(&want) {
            assert!((*g as f64 - w).abs() <= 3.0e-7 * w, "{g} vs {w}");
        }
        assert!((sum as f64 - want.iter().sum::<f64>()).abs() < 1e-6);
    }
}

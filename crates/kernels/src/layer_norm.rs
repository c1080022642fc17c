//! The backward of LayerNorm over the last axis on flex tensors.

use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::{Bytes, DType, Element};
use bytemuck::Pod;
use num_traits::Float;

/// Rows per parallel task (and per block of partial parameter gradients).
const ROWS_PER_TASK: usize = 64;

/// Input gradient, and where asked, `(d_gamma, d_beta)`.
pub type LayerNormGrads = (FlexTensor, Option<(FlexTensor, FlexTensor)>);

/// Gradients of LayerNorm along the last axis: with `x̂ = (x − mean) · rstd` and
/// `ĝ = grad ⊙ gamma`, per row `dx = rstd · (ĝ − mean(ĝ) − x̂ · mean(ĝ ⊙ x̂))`, and summed over
/// the rows `dgamma = Σ grad ⊙ x̂`, `dbeta = Σ grad`.
///
/// The mean and the centred (biased) variance are recomputed per row, in two passes as
/// burn-flex's f32 forward takes them. `gamma` absent means ones. The parameter gradients are
/// formed only when `param_grads` is set; they are summed per block of 64 rows and the blocks'
/// sums then added in order, so the values do not depend on the number of threads. `None` for
/// what it does not cover: dtypes other than f32 and f64, or shapes that do not match.
pub fn layer_norm_backward(
    input: FlexTensor,
    gamma: Option<FlexTensor>,
    grad: FlexTensor,
    epsilon: f64,
    param_grads: bool,
) -> Option<LayerNormGrads> {
    let dtype = input.dtype();
    if grad.dtype() != dtype || gamma.as_ref().is_some_and(|g| g.dtype() != dtype) {
        return None;
    }
    if input.layout().shape() != grad.layout().shape() {
        return None;
    }
    match dtype {
        DType::F32 => backward::<f32>(input, gamma, grad, epsilon as f32, param_grads),
        DType::F64 => backward::<f64>(input, gamma, grad, epsilon, param_grads),
        _ => None,
    }
}

fn backward<T>(
    input: FlexTensor,
    gamma: Option<FlexTensor>,
    grad: FlexTensor,
    epsilon: T,
    param_grads: bool,
) -> Option<LayerNormGrads>
where
    T: Float + Element + Pod + Send + Sync,
{
    use rayon::prelude::*;
    let shape = input.layout().shape().clone();
    let d_model = *shape.last()?;
    if d_model == 0 {
        return None;
    }
    let (input, grad) = (input.to_contiguous(), grad.to_contiguous());
    let gamma = gamma.map(|g| g.to_contiguous());
    let xs: &[T] = input.storage();
    let gs: &[T] = grad.storage();
    let gamma_data: Option<&[T]> = gamma.as_ref().map(|g| g.storage());
    if gamma_data.is_some_and(|g| g.len() != d_model) {
        return None;
    }
    let mut dx = vec![T::zero(); xs.len()];
    let chunk = ROWS_PER_TASK * d_model;
    let blocks = xs.len().div_ceil(chunk);
    let width = if param_grads { 2 * d_model } else { 0 };
    // Per block: dgamma then dbeta, `width` values.
    let mut partial = vec![T::zero(); blocks * width];
    let rows =
        |x: &[T], g: &[T], d: &mut [T], p: &mut [T]| backward_rows(x, g, gamma_data, d_model, epsilon, d, p);
    if width == 0 {
        xs.par_chunks(chunk)
            .zip(gs.par_chunks(chunk))
            .zip(dx.par_chunks_mut(chunk))
            .for_each(|((x, g), d)| rows(x, g, d, &mut []));
    } else {
        xs.par_chunks(chunk)
            .zip(gs.par_chunks(chunk))
            .zip(dx.par_chunks_mut(chunk))
            .zip(partial.par_chunks_mut(width))
            .for_each(|(((x, g), d), p)| rows(x, g, d, p));
    }
    let dx = FlexTensor::new(Bytes::from_elems(dx), Layout::contiguous(shape), T::dtype());
    if !param_grads {
        return Some((dx, None));
    }
    let mut sums = vec![T::zero(); width];
    for block in partial.chunks(width) {
        for (s, &p) in sums.iter_mut().zip(block) {
            *s = *s + p;
        }
    }
    let dbeta = sums.split_off(d_model);
    let param = |v: Vec<T>| {
        FlexTensor::new(Bytes::from_elems(v), Layout::contiguous(vec![d_model].into()), T::dtype())
    };
    Some((dx, Some((param(sums), param(dbeta)))))
}

/// One block of rows; `partial` (empty, or `[dgamma | dbeta]`) receives the block's parameter
/// gradients.
fn backward_rows<T: Float>(
    input: &[T],
    grad: &[T],
    gamma: Option<&[T]>,
    d_model: usize,
    epsilon: T,
    dx: &mut [T],
    partial: &mut [T],
) {
    let n = T::from(d_model).unwrap_or_else(T::nan);
    let (dgamma, dbeta) = partial.split_at_mut(partial.len() / 2);
    let scale = |i: usize| gamma.map_or(T::one(), |g| g[i]);
    for ((x, g), d) in input.chunks(d_model).zip(grad.chunks(d_model)).zip(dx.chunks_mut(d_model)) {
        let mean = x.iter().fold(T::zero(), |s, &v| s + v) / n;
        let var = x.iter().fold(T::zero(), |s, &v| s + (v - mean) * (v - mean)) / n;
        let rstd = T::one() / (var + epsilon).sqrt();
        let (mut sum_g, mut sum_gx) = (T::zero(), T::zero());
        for (i, (&xv, &gv)) in x.iter().zip(g).enumerate() {
            let gg = gv * scale(i);
            sum_g = sum_g + gg;
            sum_gx = sum_gx + gg * (xv - mean) * rstd;
        }
        let (a, b) = (sum_g / n, sum_gx / n);
        for (i, ((&xv, &gv), dv)) in x.iter().zip(g).zip(d.iter_mut()).enumerate() {
            let xhat = (xv - mean) * rstd;
            *dv = rstd * (gv * scale(i) - a - xhat * b);
        }
        if !dgamma.is_empty() {
            for (i, (&xv, &gv)) in x.iter().zip(g).enumerate() {
                dgamma[i] = dgamma[i] + gv * (xv - mean) * rstd;
                dbeta[i] = dbeta[i] + gv;
            }
        }
    }
}

//! GELU and its gradient in parallel on flex tensors.
//!
//! burn-flex runs GELU (an erf per element) and its gradient (an erf and an exp) on one thread;
//! for contiguous f32 tensors from 32 K elements these split the same per-element formula over
//! rayon's threads. Everything else returns `None`, and the caller takes burn-flex's own op,
//! which applies the same formula, so the values are the same either way.

use burn::backend::flex::ops::unary::erf_f32;
use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::{Bytes, DType};

/// Fewest elements for which the parallel split pays.
const PARALLEL_ELEMENTS: usize = 1 << 15;
/// Elements per task.
const CHUNK: usize = 1 << 13;

/// `x · Φ(x)` with the exact (erf) Φ.
pub fn gelu(x: &FlexTensor) -> Option<FlexTensor> {
    let s = core::f32::consts::SQRT_2;
    par_map(x, None, move |x, _| 0.5 * x * (1.0 + erf_f32(x / s)))
}

/// The gradient of [`gelu`] at `x` times `grad`: `grad · (Φ(x) + x φ(x))`.
pub fn gelu_backward(x: &FlexTensor, grad: &FlexTensor) -> Option<FlexTensor> {
    let s = core::f32::consts::SQRT_2;
    let inv_sqrt_2pi: f32 = 1.0 / (2.0 * core::f32::consts::PI).sqrt();
    par_map(x, Some(grad), move |x, g| {
        let cdf = 0.5 * (1.0 + erf_f32(x / s));
        let pdf = inv_sqrt_2pi * (-0.5 * x * x).exp();
        g * (cdf + x * pdf)
    })
}

/// `f(x[i], y[i])` (`y` absent: `f(x[i], 0)`) over contiguous f32 tensors of one shape, split
/// across rayon's threads; `None` where that does not apply (other dtypes, strided or broadcast
/// operands, fewer than 32 K elements, one thread).
fn par_map(x: &FlexTensor, y: Option<&FlexTensor>, f: impl Fn(f32, f32) -> f32 + Sync) -> Option<FlexTensor> {
    use rayon::prelude::*;
    let xs = x.as_slice::<f32>()?;
    let n = xs.len();
    if x.dtype() != DType::F32
        || n < PARALLEL_ELEMENTS
        || n != x.layout().num_elements()
        || rayon::current_num_threads() < 2
    {
        return None;
    }
    let ys = match y {
        Some(y) if y.layout().shape() == x.layout().shape() && y.dtype() == DType::F32 => {
            Some(y.as_slice::<f32>()?)
        }
        Some(_) => return None,
        None => None,
    };
    let mut out = vec![0.0f32; n];
    match ys {
        Some(ys) => out.par_chunks_mut(CHUNK).zip(xs.par_chunks(CHUNK).zip(ys.par_chunks(CHUNK))).for_each(
            |(o, (a, b))| {
                for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                    *o = f(a, b);
                }
            },
        ),
        None => out.par_chunks_mut(CHUNK).zip(xs.par_chunks(CHUNK)).for_each(|(o, a)| {
            for (o, &a) in o.iter_mut().zip(a) {
                *o = f(a, 0.0);
            }
        }),
    }
    Some(FlexTensor::new(Bytes::from_elems(out), Layout::contiguous(x.layout().shape().clone()), DType::F32))
}

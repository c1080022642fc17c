//! The tensor helpers that the frozen encoders (`encoders`) and the models (`models`) share, in
//! one place: the head split and merge of multi-head attention, scaled dot-product attention
//! (the project's kernels on the CPU backend, burn's op elsewhere: the `kernels` crate), MAE's
//! 2-D sin-cos position table and L2 normalisation. It depends on burn and `kernels` only, so
//! neither crate depends on the other for them.

use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Bool, Tensor};

/// Splits the channels into heads, `[batch, tokens, heads·head_dim]` → `[batch, heads, tokens,
/// head_dim]` (a view on the CPU backend).
pub use kernels::split_heads;

/// Merges the heads back into the channels (the inverse of [`split_heads`]).
///
/// # Shapes
/// - x: `[batch, heads, tokens, head_dim]` → `[batch, tokens, heads·head_dim]`
pub fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [b, h, n, d] = x.dims();
    x.swap_dims(1, 2).reshape([b, n, h * d])
}

/// Scaled dot-product attention `softmax(q kᵀ / √head_dim + mask) v`, `mask` true where a key is
/// masked, `causal` for a causal mask on top: the project's kernel on flex ([`kernels::attention`],
/// the encoders' inference), burn's attention op elsewhere, autodiff over flex included. The
/// encoders train only in `pretrain-encoders`, and the committed tiny encoders were made with
/// burn's recorded op: keeping it lets the same command reproduce their tensors. The models train
/// through [`kernels::attention`]'s node directly.
///
/// # Shapes
/// - q: `[batch, heads, sq, head_dim]`, k, v: `[batch, heads, sk, head_dim]`, mask:
///   `[batch, heads, sq, sk]`
/// - output: `[batch, heads, sq, head_dim]`
pub fn sdpa(
    q: Tensor<4>,
    k: Tensor<4>,
    v: Tensor<4>,
    mask: Option<Tensor<4, Bool>>,
    causal: bool,
) -> Tensor<4> {
    if kernels::applies_autodiff(&q) {
        let options = AttentionModuleOptions { scale: None, softcap: None, is_causal: causal };
        return burn::tensor::module::attention(q, k, v, mask, None, options);
    }
    kernels::attention(q, k, v, mask, causal)
}

/// MAE's fixed 2-D sin-cos position table (`get_2d_sincos_pos_embed(dim, grid, cls_token)` of
/// `facebookresearch/mae:util/pos_embed.py`, also GR-1's), row-major patches (index = row·grid +
/// col), `[(1 if cls) + grid², dim]` flattened. The first half of the channels encodes the column
/// index, the second half the row; each half is `[sin | cos]` with ω_k = 1/10000^(k/(dim/4)). The
/// CLS row, when asked for, is zero.
///
/// # Panics
/// If `dim` is not a multiple of 4 (a configuration the callers validate first).
pub fn sincos_2d(dim: usize, grid: usize, cls: bool) -> Vec<f32> {
    assert!(dim.is_multiple_of(4), "sin-cos position width {dim} must be a multiple of 4");
    let quarter = dim / 4;
    let mut out = Vec::with_capacity((grid * grid + usize::from(cls)) * dim);
    if cls {
        out.extend(std::iter::repeat_n(0.0, dim));
    }
    let omega: Vec<f64> = (0..quarter).map(|k| 1.0 / 10000f64.powf(k as f64 / quarter as f64)).collect();
    for row in 0..grid {
        for col in 0..grid {
            for pos in [col as f64, row as f64] {
                out.extend(omega.iter().map(|w| (pos * w).sin() as f32));
                out.extend(omega.iter().map(|w| (pos * w).cos() as f32));
            }
        }
    }
    out
}

/// `x / (‖x‖₂ + 1e-6)` along the last axis (zero rows stay zero).
pub fn l2_normalise<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let norm = x.clone().powi_scalar(2).sum_dim(D - 1).sqrt().add_scalar(1e-6);
    x.div(norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn sincos_table_matches_maes_formula() {
        // dim 8, grid 2: ω = [1, 1/100]; patch (row 1, col 0) is index 2.
        let t = sincos_2d(8, 2, true);
        assert_eq!(t.len(), (1 + 4) * 8);
        assert!(t[..8].iter().all(|&v| v == 0.0), "CLS row is zero");
        let p = &t[8 * 3..8 * 4];
        let (col, row) = (0.0f64, 1.0f64);
        let want = [
            col.sin(),
            (col / 100.0).sin(),
            col.cos(),
            (col / 100.0).cos(),
            row.sin(),
            (row / 100.0).sin(),
            row.cos(),
            (row / 100.0).cos(),
        ];
        for (a, b) in p.iter().zip(want) {
            assert!((f64::from(*a) - b).abs() < 1e-7, "{a} vs {b}");
        }
        assert_eq!(&sincos_2d(8, 2, false)[..], &t[8..]);
    }

    #[test]
    fn heads_split_and_merge_are_inverse() {
        let d = Device::flex();
        let x = Tensor::<3>::from_data(
            TensorData::new((0..24).map(|v| v as f32).collect::<Vec<_>>(), [1, 2, 12]),
            &d,
        );
        let s = split_heads(x.clone(), 3);
        assert_eq!(s.dims(), [1, 3, 2, 4]);
        // Head 1 of token 1 holds channels 4..8 of token 1.
        let h = s.clone().narrow(1, 1, 1).narrow(2, 1, 1).into_data().try_to_vec::<f32>().expect("f32");
        assert_eq!(h, vec![16.0, 17.0, 18.0, 19.0]);
        assert_eq!(merge_heads(s).into_data(), x.into_data());
    }

    #[test]
    fn l2_normalise_gives_unit_rows_and_keeps_zero_rows() {
        let d = Device::flex();
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, 4.0, 0.0, 0.0], [2, 2]), &d);
        let y = l2_normalise(x).into_data().try_to_vec::<f32>().expect("f32");
        assert!((y[0] - 0.6).abs() < 1e-6 && (y[1] - 0.8).abs() < 1e-6);
        assert_eq!(&y[2..], &[0.0, 0.0]);
    }

    /// Under autodiff (the encoders' pretraining) `sdpa` is burn's recorded op to the bit, so
    /// `pretrain-encoders` reproduces the committed encoders; at inference it is the kernels'
    /// forward, within rounding of burn's op.
    #[test]
    fn sdpa_is_burns_op_under_autodiff_and_the_kernel_at_inference() {
        let values = |salt: u32| {
            (0..2 * 3 * 7 * 4)
                .map(move |i| ((i as u32).wrapping_mul(2_654_435_761) ^ salt) as f32 / u32::MAX as f32 - 0.5)
        };
        for dev in [Device::flex().autodiff(), Device::flex()] {
            let t = |salt| {
                Tensor::<4>::from_data(
                    TensorData::new(values(salt).collect::<Vec<f32>>(), [2, 3, 7, 4]),
                    &dev,
                )
            };
            let ours = sdpa(t(1), t(2), t(3), None, true);
            let opts = AttentionModuleOptions { scale: None, softcap: None, is_causal: true };
            let theirs = burn::tensor::module::attention(t(1), t(2), t(3), None, None, opts);
            if dev.is_autodiff() {
                assert_eq!(ours.into_data(), theirs.into_data());
            } else {
                assert!((ours - theirs).abs().max().into_scalar::<f32>() < 1e-5);
            }
        }
    }
}

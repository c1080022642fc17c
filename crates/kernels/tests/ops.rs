//! The kernels' operations against burn's own ops: outputs and gradients.

use burn::tensor::module::{attention as burn_attention, layer_norm as burn_layer_norm};
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Bool, Tensor};
use burn::tensor::{Device, TensorData};
use kernels::{applies, attention, layer_norm, split_heads};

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
        attention(q.clone(), k.clone(), v.clone(), mask, false)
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
    compare([[b, h, sq, 16], [b, h, sk, 16], [b, h, sk, 16]], Some(padded_causal(b, h, sq, sk)), [true; 3]);
}

/// The model's own call: q, k and v are head splits of one `[b, s, 3c]` projection (strided
/// views the kernels read in place), the mask is `[b, 1, s, s]` expanded over the heads, and
/// the output is merged back; the output and the projection's gradient, fused or burn's op.
fn run_split_heads(fused: bool, [b, s, heads, d]: [usize; 4]) -> [Tensor<3>; 2] {
    let dev = Device::flex().autodiff();
    let c = heads * d;
    let x = Tensor::<3>::from_data(data([b, s, 3 * c], 7), &dev).require_grad();
    let mut parts = x.clone().chunk(3, 2).into_iter().map(|p| split_heads(p, heads));
    let (q, k, v) = (parts.next().expect("q"), parts.next().expect("k"), parts.next().expect("v"));
    let mask = Tensor::<4, Bool>::from_data(padded_causal(b, 1, s, s), &dev).expand([b, heads, s, s]);
    let ctx = if fused {
        assert!(applies(&q));
        attention(q, k, v, Some(mask), false)
    } else {
        burn_attention(q, k, v, Some(mask), None, AttentionModuleOptions::default())
    };
    let out = merge_heads(ctx);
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

/// The affine-free LayerNorm of AdaLN takes the node with constant ones and zeros; its output
/// and gradient are those of the decomposition.
#[test]
fn plain_layer_norm_matches_its_decomposition() {
    let dev = Device::flex().autodiff();
    let grad_of = |node: bool| {
        let x = Tensor::<3>::from_data(data([2, 9, 20], 11), &dev).require_grad();
        let y = if node {
            kernels::layer_norm_plain(x.clone(), 1e-6)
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

/// The inverse of the head split, as the models merge: `[b, h, s, d]` → `[b, s, h·d]`.
fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [b, h, n, d] = x.dims();
    x.swap_dims(1, 2).reshape([b, n, h * d])
}

#[test]
fn devices_where_the_kernels_apply() {
    assert!(applies(&Tensor::<4>::zeros([1, 1, 2, 2], &Device::flex())));
    assert!(applies(&Tensor::<4>::zeros([1, 1, 2, 2], &Device::flex().autodiff())));
    assert!(!kernels::applies_autodiff(&Tensor::<4>::zeros([1, 1, 2, 2], &Device::flex())));
}

/// Inference (flex without autodiff) takes the same forward: a causal, masked call against
/// burn's op, within rounding.
#[test]
fn inference_attention_matches_burns_op_causal_and_masked() {
    let dev = Device::flex();
    let (b, h, s, d) = (2, 3, 9, 8);
    let t = |salt| Tensor::<4>::from_data(data([b, h, s, d], salt), &dev);
    let mask = Tensor::<4, Bool>::from_data(padded_causal(b, 1, s, s), &dev).expand([b, h, s, s]);
    for (m, causal) in [(None, true), (Some(mask.clone()), false), (Some(mask), true)] {
        let ours = attention(t(1), t(2), t(3), m.clone(), causal);
        let opts = AttentionModuleOptions { scale: None, softcap: None, is_causal: causal };
        let theirs = burn_attention(t(1), t(2), t(3), m, None, opts);
        let diff = max_diff(ours, theirs);
        assert!(diff <= 1e-5, "causal {causal}: max difference {diff}");
    }
}

/// Causal attention under autodiff (CLIP's text tower trains with it in `pretrain-encoders`).
#[test]
fn causal_attention_gradients_match_burns_op() {
    let dev = Device::flex().autodiff();
    let grads_of = |ours: bool| {
        let q = Tensor::<4>::from_data(data([2, 2, 7, 4], 1), &dev).require_grad();
        let k = Tensor::<4>::from_data(data([2, 2, 7, 4], 2), &dev).require_grad();
        let v = Tensor::<4>::from_data(data([2, 2, 7, 4], 3), &dev).require_grad();
        let out = if ours {
            attention(q.clone(), k.clone(), v.clone(), None, true)
        } else {
            let opts = AttentionModuleOptions { scale: None, softcap: None, is_causal: true };
            burn_attention(q.clone(), k.clone(), v.clone(), None, None, opts)
        };
        let w = Tensor::<4>::from_data(data(out.dims(), 4), &dev);
        let g = (out * w).sum().backward();
        [q.grad(&g), k.grad(&g), v.grad(&g)].map(|t| t.expect("tracked"))
    };
    for (i, (a, b)) in grads_of(true).into_iter().zip(grads_of(false)).enumerate() {
        let d = max_diff(a, b);
        assert!(d <= 1e-5, "gradient {i}: max difference {d}");
    }
}

/// GELU and its gradient, on both sides of the parallel threshold (32 K elements), are burn's
/// to the bit (the same formula per element).
#[test]
fn gelu_and_its_gradient_equal_burns_op() {
    let dev = Device::flex().autodiff();
    for shape in [[3, 7, 11], [4, 100, 97]] {
        let run = |ours: bool| {
            let x = Tensor::<3>::from_data(data(shape, 5), &dev).mul_scalar(4.0).require_grad();
            let y = if ours { kernels::gelu(x.clone()) } else { burn::tensor::activation::gelu(x.clone()) };
            let w = Tensor::<3>::from_data(data(shape, 6), &dev);
            let g = (y.clone() * w).sum().backward();
            (y.inner().into_data(), x.grad(&g).expect("tracked").into_data())
        };
        let ((y1, g1), (y2, g2)) = (run(true), run(false));
        assert_eq!(y1, y2, "{shape:?}: output");
        assert_eq!(g1, g2, "{shape:?}: gradient");
    }
}

/// The head split of one third of a fused projection is a view with the values of reshape +
/// swap, and its gradient is the merge.
#[test]
fn head_split_of_a_strided_projection_equals_reshape_and_swap() {
    let dev = Device::flex().autodiff();
    let (b, s, heads, d) = (2, 5, 3, 4);
    let run = |ours: bool| {
        let x = Tensor::<3>::from_data(data([b, s, 3 * heads * d], 9), &dev).require_grad();
        let part = x.clone().chunk(3, 2).swap_remove(1);
        let split =
            if ours { split_heads(part, heads) } else { part.reshape([b, s, heads, d]).swap_dims(1, 2) };
        let w = Tensor::<4>::from_data(data([b, heads, s, d], 10), &dev);
        let g = (split.clone() * w).sum().backward();
        (split.inner().into_data(), x.grad(&g).expect("tracked").into_data())
    };
    let ((y1, g1), (y2, g2)) = (run(true), run(false));
    assert_eq!(y1, y2, "values");
    assert_eq!(g1, g2, "gradient");
}

/// Dropout: only while training on an autodiff device; kept values scaled by 1 / (1 − p); the
/// seed fixes the mask; inference passes the input through.
#[test]
fn dropout_follows_burns_rule_and_the_seed() {
    use burn::nn::DropoutConfig;
    let dev = Device::flex().autodiff();
    let layer = DropoutConfig::new(0.25).init();
    let x = Tensor::<2>::ones([64, 512], &dev);
    let _lock = kernels_test_lock();
    dev.seed(7);
    let a = kernels::dropout(&layer, x.clone()).into_data().try_to_vec::<f32>().expect("f32");
    dev.seed(7);
    let b = kernels::dropout(&layer, x.clone()).into_data().try_to_vec::<f32>().expect("f32");
    dev.seed(8);
    let c = kernels::dropout(&layer, x.clone()).into_data().try_to_vec::<f32>().expect("f32");
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(a.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-6));
    let kept = a.iter().filter(|&&v| v != 0.0).count() as f64 / a.len() as f64;
    assert!((kept - 0.75).abs() < 0.01, "kept share {kept}");
    let plain = Tensor::<2>::ones([4, 4], &Device::flex());
    assert_eq!(kernels::dropout(&layer, plain.clone()).into_data(), plain.into_data());
}

/// The tests that seed and draw from flex's one generator hold this lock.
fn kernels_test_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Reshapes of strided views (a narrowed projection, a head-major view) give the values of a
/// contiguous copy reshaped, whether the backend makes them views (the workspace's burn-flex,
/// patches/PATCH.md §3) or copies (the registry's).
#[test]
fn reshapes_of_strided_views_keep_their_values() {
    fn same<const D: usize, const D2: usize>(view: &Tensor<D>, shape: [usize; D2]) {
        let copy = Tensor::<D>::from_data(view.clone().into_data(), &view.device());
        assert_eq!(view.clone().reshape(shape).into_data(), copy.reshape(shape).into_data(), "to {shape:?}");
    }
    let dev = Device::flex();
    let qkv = Tensor::<3>::from_data(
        TensorData::new((0..120).map(|i| i as f32).collect::<Vec<_>>(), [2, 5, 12]),
        &dev,
    );
    let k = qkv.clone().narrow(2, 4, 4);
    same(&k, [2, 5, 2, 2]);
    same(&k, [2, 1, 5, 4, 1]);
    same(&k, [10, 4]);
    same(&k, [40]);
    same(&k, [2, 20]);
    let heads = qkv.reshape([2, 5, 3, 4]).swap_dims(1, 2);
    same(&heads, [2, 3, 20]);
    same(&heads, [6, 5, 4]);
    same(&heads.swap_dims(1, 2), [2, 5, 12]);
}

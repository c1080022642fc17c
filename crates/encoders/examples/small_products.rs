//! Times a Linear's product `x · W` (`x` `[m, k]`, `W` `[k, n]` as burn stores it) at the shapes
//! of the `paper` encoders and backbone, in four orientations: as the models compute it, the
//! transposed product `(Wᵀ xᵀ)ᵀ` from a contiguous `Wᵀ` (PyTorch's layout), `x · (Wᵀ)ᵀ` from the
//! same, and `(Wᵀ xᵀ)ᵀ` from the transposed view of `W` (no copy). GFLOP/s, two rounds each
//! (docs/performance.md, "Encoders against Hugging Face").
//! `cargo run --release -p encoders --example small_products`

use std::time::Instant;

use burn::tensor::{Device, Distribution, Tensor};

/// `[m, k, n]`: the CLIP text tower at 16 tokens (q, k, v and out, MLP in, MLP out), the MAE at
/// 197 tokens, a perceiver's 9 latents, and a streamed `paper` timestep's 22 observation tokens.
const SHAPES: [[usize; 3]; 6] =
    [[16, 512, 512], [16, 512, 2048], [16, 2048, 512], [197, 768, 2304], [9, 768, 768], [22, 384, 1152]];

fn main() {
    let dev = Device::flex();
    let reps = 200;
    let time = |f: &dyn Fn()| {
        f();
        let t0 = Instant::now();
        for _ in 0..reps {
            f();
        }
        t0.elapsed().as_secs_f64() / reps as f64
    };
    for [m, k, n] in SHAPES {
        let x = Tensor::<2>::random([m, k], Distribution::Normal(0.0, 1.0), &dev);
        let w = Tensor::<2>::random([k, n], Distribution::Normal(0.0, 1.0), &dev);
        let wt = Tensor::<2>::from_data(w.clone().transpose().into_data(), &dev); // [n, k], contiguous
        let gflops = |t: f64| 2.0 * (m * k * n) as f64 / t / 1e9;
        for round in 1..=2 {
            let direct = time(&|| {
                let _ = x.clone().matmul(w.clone()).into_data();
            });
            let swapped = time(&|| {
                let _ = wt.clone().matmul(x.clone().transpose()).transpose().into_data();
            });
            let from_t = time(&|| {
                let _ = x.clone().matmul(wt.clone().transpose()).into_data();
            });
            let swapped_view = time(&|| {
                let _ = w.clone().transpose().matmul(x.clone().transpose()).transpose().into_data();
            });
            println!(
                "[{m}×{k}]·[{k}×{n}] round {round}: x·W {:.1}, (Wᵀ·xᵀ)ᵀ {:.1}, x·(Wᵀ)ᵀ {:.1}, \
                 (view Wᵀ·xᵀ)ᵀ {:.1} GFLOP/s",
                gflops(direct),
                gflops(swapped),
                gflops(from_t),
                gflops(swapped_view)
            );
        }
    }
}

//! Dropout masks from a counter-based stream.
//!
//! burn's dropout draws its mask through `TensorData::random`, one sampler call per element on
//! one thread. Here one `u64` from burn-flex's seeded generator keys the call, and element `i`
//! takes the `i`-th output of SplitMix64 for that key (its finaliser on `key + (i + 1)·γ`,
//! Steele, Lea and Flood 2014), compared with `p · 2⁶⁴` as `rand`'s `Bernoulli` compares. An
//! element's value depends only on the key and its index, so the elements are filled in
//! parallel and the mask does not depend on the number of threads. The masks are other numbers
//! than burn's own (the seed still fixes them).

use burn::tensor::{Shape, TensorData};

/// Elements per parallel task.
const CHUNK: usize = 1 << 16;
/// SplitMix64's increment (the golden ratio in 64 bits).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// `shape` elements of 1.0 with probability `p`, else 0.0, from the stream keyed by `key`.
pub fn bernoulli_f32(shape: Shape, p: f64, key: u64) -> TensorData {
    use rayon::prelude::*;
    let n = shape.num_elements();
    let mut out = vec![0.0f32; n];
    if p >= 1.0 {
        out.fill(1.0);
        return TensorData::new(out, shape);
    }
    if p <= 0.0 || p.is_nan() {
        return TensorData::new(out, shape);
    }
    let threshold = (p * 18_446_744_073_709_551_616.0) as u64;
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
        for (j, x) in chunk.iter_mut().enumerate() {
            *x = if splitmix64(key, (c * CHUNK + j) as u64) < threshold { 1.0 } else { 0.0 };
        }
    });
    TensorData::new(out, shape)
}

/// The `i`-th output of SplitMix64 seeded with `key`.
fn splitmix64(key: u64, i: u64) -> u64 {
    let mut z = key.wrapping_add(i.wrapping_add(1).wrapping_mul(GAMMA));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_gives_the_reference_sequence() {
        // SplitMix64 seeded with 1234567 (the reference implementation's first outputs).
        let want = [6_457_827_717_110_365_317u64, 3_203_168_211_198_807_973, 9_817_491_932_198_370_423];
        for (i, w) in want.iter().enumerate() {
            assert_eq!(splitmix64(1_234_567, i as u64), *w, "output {i}");
        }
    }

    #[test]
    fn the_mask_keeps_the_asked_share_and_depends_on_the_key_only() {
        let shape = Shape::new([300, 700]);
        let a = bernoulli_f32(shape.clone(), 0.9, 42).try_to_vec::<f32>().expect("f32");
        let b = bernoulli_f32(shape.clone(), 0.9, 42).try_to_vec::<f32>().expect("f32");
        let c = bernoulli_f32(shape, 0.9, 43).try_to_vec::<f32>().expect("f32");
        assert_eq!(a, b);
        assert_ne!(a, c);
        let kept = a.iter().filter(|&&v| v == 1.0).count() as f64 / a.len() as f64;
        assert!((kept - 0.9).abs() < 0.005, "kept share {kept}");
        assert!(a.iter().all(|&v| v == 0.0 || v == 1.0));
        let all = bernoulli_f32(Shape::new([5]), 1.0, 1).try_to_vec::<f32>().expect("f32");
        assert_eq!(all, vec![1.0; 5]);
        let none = bernoulli_f32(Shape::new([5]), 0.0, 1).try_to_vec::<f32>().expect("f32");
        assert_eq!(none, vec![0.0; 5]);
    }
}

//! Exact t-SNE (van der Maaten & Hinton, "Visualizing Data using t-SNE", JMLR 9, 2008), for 2-D
//! maps of feature spaces (Fig. 5 of the Exo2EgoPose paper). O(N²) time per iteration and O(N²)
//! memory, for up to a few thousand points; single-threaded, so a seed gives the same embedding
//! bit for bit.
//!
//! The steps, as in §2–§3 of van der Maaten & Hinton:
//! 1. conditional probabilities p_{j|i} ∝ exp(−β_i ‖x_i − x_j‖²) (squared Euclidean distances),
//!    with the precision β_i = 1/(2σ_i²) found per point by bisection so that the perplexity
//!    2^{H(P_i)} matches the target (eq. 1, §2);
//! 2. the joint P = (P + Pᵀ)/(2N) (§3.1);
//! 3. a Student-t (one degree of freedom) joint Q in 2-D, q_ij ∝ (1 + ‖y_i − y_j‖²)⁻¹ (eq. 4);
//! 4. gradient descent on KL(P‖Q) with the gradient of eq. 5,
//!    ∂C/∂y_i = 4 Σ_j (p_ij − q_ij)(y_i − y_j)(1 + ‖y_i − y_j‖²)⁻¹,
//!    momentum 0.5 then 0.8 (§3.4), per-coordinate gains (the delta-bar-delta rule of Jacobs 1988,
//!    as in §3.4), early exaggeration of P (§3.4), and a Gaussian start with a small deviation.
//!
//! The defaults (perplexity 30, 1000 iterations, exaggeration 12 for 250 iterations, momentum
//! switch at 250) are those of van der Maaten's later reference implementation (bhtsne, 2014); the
//! learning rate is the "auto" rule η = max(N / 12 / 4, 50) (Belkina et al., Nat. Commun. 2019, in
//! the form scikit-learn uses). Rates here multiply the gradient of eq. 5 with its factor 4;
//! implementations that drop the 4 (bhtsne) state rates 4× larger, so bhtsne's 200 is the 50 the
//! rule gives below N = 2400. A fixed 200 (scikit-learn's old default) flings single points far out
//! of small maps at the end of the exaggeration phase and needs more iterations to pull them back.
//! The 2008 paper used exaggeration 4 for 50 iterations and a rate of 100, which [`TsneConfig`] can
//! express as well.

use util::rng::SplitMix64;

/// Bisection tolerance on the entropy H(P_i) in nats.
const ENTROPY_TOL: f64 = 1e-5;
/// Most bisection steps per point.
const MAX_BISECTION_STEPS: usize = 50;

/// Errors of [`tsne`] and [`tsne_flat`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TsneError {
    /// Fewer than two points.
    #[error("t-SNE needs at least 2 points, got {0}")]
    TooFewPoints(usize),
    /// Points of dimension 0.
    #[error("t-SNE needs points of dimension at least 1")]
    ZeroDim,
    /// A row whose length differs from the first row's.
    #[error("row {row} has {len} values, row 0 has {expected}")]
    Ragged {
        /// The row.
        row: usize,
        /// Its length.
        len: usize,
        /// The first row's length.
        expected: usize,
    },
    /// A flat input whose length is not a multiple of the dimension.
    #[error("{len} values are not a whole number of rows of {dim}")]
    FlatLength {
        /// Number of values.
        len: usize,
        /// The dimension.
        dim: usize,
    },
    /// A NaN or infinite input value.
    #[error("value {col} of row {row} is not finite")]
    NonFinite {
        /// The row.
        row: usize,
        /// The column.
        col: usize,
    },
    /// A perplexity outside (0, N − 1]: N − 1 is the largest perplexity a distribution over the
    /// other N − 1 points can have.
    #[error("perplexity {perplexity} is not in (0, N - 1] for N = {n} points")]
    Perplexity {
        /// The perplexity asked for.
        perplexity: f64,
        /// Number of points.
        n: usize,
    },
    /// Another config value out of range.
    #[error("invalid t-SNE config: {0}")]
    Config(String),
}

/// The gradient-descent step size η.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LearningRate {
    /// A fixed η.
    Fixed(f64),
    /// η = max(N / early_exaggeration / 4, 50) (Belkina et al., Nat. Commun. 2019), which grows
    /// with N; for N below 2400 at exaggeration 12 it is 50.
    Auto,
}

/// Settings of a t-SNE run; [`Default`] gives the values of the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct TsneConfig {
    /// Target perplexity of each conditional distribution P_i (§2; "typical values are between 5
    /// and 50"). Default 30.
    pub perplexity: f64,
    /// Gradient-descent iterations. Default 1000 (§3.4).
    pub iterations: usize,
    /// Step size η, for the gradient of eq. 5 (with its factor 4). Default `Auto`.
    pub learning_rate: LearningRate,
    /// Factor on P during the first `exaggeration_iterations` iterations (§3.4 "early
    /// exaggeration"). Default 12.
    pub early_exaggeration: f64,
    /// Iterations with exaggerated P. Default 250.
    pub exaggeration_iterations: usize,
    /// Momentum before `momentum_switch`. Default 0.5 (§3.4).
    pub initial_momentum: f64,
    /// Momentum from `momentum_switch` on. Default 0.8 (§3.4).
    pub final_momentum: f64,
    /// Iteration at which the momentum changes. Default 250 (§3.4).
    pub momentum_switch: usize,
    /// Lower bound of the per-coordinate gains. Default 0.01.
    pub min_gain: f64,
    /// Standard deviation of the isotropic Gaussian start. Default 1e-4, as in bhtsne and
    /// scikit-learn (Algorithm 1 of the paper samples with variance 1e-4, i.e. deviation 1e-2).
    pub init_std: f64,
    /// Seed of the start ([`SplitMix64`]).
    pub seed: u64,
    /// Record KL(P‖Q) every this many iterations in [`TsneOutput::kl_trace`] (0: never). Default 50.
    pub kl_every: usize,
}

impl Default for TsneConfig {
    fn default() -> Self {
        TsneConfig {
            perplexity: 30.0,
            iterations: 1000,
            learning_rate: LearningRate::Auto,
            early_exaggeration: 12.0,
            exaggeration_iterations: 250,
            initial_momentum: 0.5,
            final_momentum: 0.8,
            momentum_switch: 250,
            min_gain: 0.01,
            init_std: 1e-4,
            seed: 0,
            kl_every: 50,
        }
    }
}

/// The result of a t-SNE run.
#[derive(Debug, Clone, PartialEq)]
pub struct TsneOutput {
    /// The 2-D map, one point per input row, centred on the origin.
    pub embedding: Vec<[f64; 2]>,
    /// KL(P‖Q) of the final map (with the plain, not exaggerated, P).
    pub kl: f64,
    /// (iteration, KL(P‖Q)) before the update of every `kl_every`-th iteration, plain P.
    pub kl_trace: Vec<(usize, f64)>,
}

/// t-SNE of `rows` (N points, all of the same dimension) into 2-D.
pub fn tsne(rows: &[Vec<f32>], config: &TsneConfig) -> Result<TsneOutput, TsneError> {
    let dim = rows.first().map_or(0, Vec::len);
    if let Some((row, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != dim) {
        return Err(TsneError::Ragged { row, len: r.len(), expected: dim });
    }
    if rows.len() >= 2 && dim == 0 {
        return Err(TsneError::ZeroDim);
    }
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    tsne_flat(&flat, dim.max(1), config)
}

/// t-SNE of `data`, N = `data.len() / dim` points stored row-major (`[n, dim]`), into 2-D.
pub fn tsne_flat(data: &[f32], dim: usize, config: &TsneConfig) -> Result<TsneOutput, TsneError> {
    if dim == 0 {
        return Err(TsneError::ZeroDim);
    }
    if !data.len().is_multiple_of(dim) {
        return Err(TsneError::FlatLength { len: data.len(), dim });
    }
    let n = data.len() / dim;
    if n < 2 {
        return Err(TsneError::TooFewPoints(n));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(TsneError::NonFinite { row: i / dim, col: i % dim });
    }
    check_config(config, n)?;
    let dist2 = squared_distances(data, dim);
    let cond = conditional_p(&dist2, n, config.perplexity);
    drop(dist2);
    let p = symmetrise(&cond, n);
    drop(cond);
    Ok(optimise(&p, n, config))
}

fn check_config(c: &TsneConfig, n: usize) -> Result<(), TsneError> {
    if !(c.perplexity > 0.0 && c.perplexity <= (n - 1) as f64) {
        return Err(TsneError::Perplexity { perplexity: c.perplexity, n });
    }
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 { Ok(()) } else { Err(TsneError::Config(format!("{name} = {v}"))) }
    };
    if let LearningRate::Fixed(lr) = c.learning_rate {
        positive("learning_rate", lr)?;
    }
    positive("early_exaggeration", c.early_exaggeration)?;
    positive("min_gain", c.min_gain)?;
    positive("init_std", c.init_std)?;
    for (name, m) in [("initial_momentum", c.initial_momentum), ("final_momentum", c.final_momentum)] {
        if !(0.0..1.0).contains(&m) {
            return Err(TsneError::Config(format!("{name} = {m} is not in [0, 1)")));
        }
    }
    Ok(())
}

/// Squared Euclidean distances `[n, n]` of the rows of `data` (`[n, dim]`), in f64.
fn squared_distances(data: &[f32], dim: usize) -> Vec<f64> {
    let n = data.len() / dim;
    let mut d = vec![0.0; n * n];
    for i in 0..n {
        let xi = &data[i * dim..(i + 1) * dim];
        for j in i + 1..n {
            let xj = &data[j * dim..(j + 1) * dim];
            let s: f64 = xi
                .iter()
                .zip(xj)
                .map(|(a, b)| {
                    let t = f64::from(*a) - f64::from(*b);
                    t * t
                })
                .sum();
            d[i * n + j] = s;
            d[j * n + i] = s;
        }
    }
    d
}

/// The conditional probabilities p_{j|i} `[n, n]` (row i sums to 1, zero diagonal) from the
/// squared distances `[n, n]`, each row's precision β_i bisected until |H(P_i) − ln perplexity| <
/// 1e-5 nats or after 50 steps (§2).
fn conditional_p(dist2: &[f64], n: usize, perplexity: f64) -> Vec<f64> {
    let target = perplexity.ln();
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        let row = &dist2[i * n..(i + 1) * n];
        let out = &mut p[i * n..(i + 1) * n];
        // Shifting by the nearest distance changes no p_{j|i} and keeps exp() from underflowing.
        let dmin = (0..n).filter(|&j| j != i).map(|j| row[j]).fold(f64::INFINITY, f64::min);
        let mean = (0..n).filter(|&j| j != i).map(|j| row[j] - dmin).sum::<f64>() / (n - 1) as f64;
        let mut beta = if mean > 0.0 { 1.0 / mean } else { 1.0 };
        let (mut lo, mut hi) = (0.0, f64::INFINITY);
        for _ in 0..MAX_BISECTION_STEPS {
            // H(P_i) = ln S + β Σ_j p_{j|i} (d_ij − d_min) with S = Σ_j exp(−β (d_ij − d_min)).
            let (mut sum, mut dot) = (0.0, 0.0);
            for j in 0..n {
                if j == i {
                    out[j] = 0.0;
                    continue;
                }
                let dj = row[j] - dmin;
                let e = (-beta * dj).exp();
                out[j] = e;
                sum += e;
                dot += e * dj;
            }
            let h = sum.ln() + beta * dot / sum;
            for v in out.iter_mut() {
                *v /= sum;
            }
            let diff = h - target;
            if diff.abs() < ENTROPY_TOL {
                break;
            }
            if diff > 0.0 {
                // Too flat: sharpen.
                lo = beta;
                beta = if hi.is_finite() { 0.5 * (beta + hi) } else { 2.0 * beta };
            } else {
                hi = beta;
                beta = 0.5 * (beta + lo);
            }
        }
    }
    p
}

/// The joint P = (P_cond + P_condᵀ) / (2N) `[n, n]` (§3.1), summing to 1.
fn symmetrise(cond: &[f64], n: usize) -> Vec<f64> {
    let mut p = vec![0.0; n * n];
    let scale = 1.0 / (2.0 * n as f64);
    for i in 0..n {
        for j in 0..n {
            p[i * n + j] = (cond[i * n + j] + cond[j * n + i]) * scale;
        }
    }
    p
}

/// KL(P‖Q) = Σ_{i≠j} p_ij ln(p_ij / q_ij) of the map `y` for the joint `p` `[n, n]`.
fn kl_divergence(p: &[f64], y: &[[f64; 2]]) -> f64 {
    let n = y.len();
    let (mut z, mut plogp, mut plognum) = (0.0, 0.0, 0.0);
    for i in 0..n {
        for j in i + 1..n {
            let (dx, dy) = (y[i][0] - y[j][0], y[i][1] - y[j][1]);
            let num = 1.0 / (1.0 + dx * dx + dy * dy);
            z += 2.0 * num;
            let pij = p[i * n + j];
            if pij > 0.0 {
                plogp += 2.0 * pij * pij.ln();
                plognum += 2.0 * pij * num.ln();
            }
        }
    }
    // q_ij = num_ij / Z and Σ p_ij = 1, so Σ p ln q = Σ p ln num − ln Z.
    plogp - plognum + z.ln()
}

/// The sign of `x` as −1, 0 or 1 (unlike `f64::signum`, 0 for 0).
fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Gradient descent on KL(P‖Q) from a seeded Gaussian start (§3.4).
fn optimise(p: &[f64], n: usize, c: &TsneConfig) -> TsneOutput {
    let lr = match c.learning_rate {
        LearningRate::Fixed(lr) => lr,
        LearningRate::Auto => (n as f64 / c.early_exaggeration / 4.0).max(50.0),
    };
    let mut rng = SplitMix64::new(c.seed);
    let mut y: Vec<[f64; 2]> =
        (0..n).map(|_| [c.init_std * rng.normal(), c.init_std * rng.normal()]).collect();
    let mut update = vec![[0.0f64; 2]; n];
    let mut gains = vec![[1.0f64; 2]; n];
    let mut attr = vec![[0.0f64; 2]; n];
    let mut rep = vec![[0.0f64; 2]; n];
    let mut kl_trace = Vec::new();
    for t in 0..c.iterations {
        if c.kl_every > 0 && t % c.kl_every == 0 {
            kl_trace.push((t, kl_divergence(p, &y)));
        }
        let exaggeration = if t < c.exaggeration_iterations { c.early_exaggeration } else { 1.0 };
        let momentum = if t < c.momentum_switch { c.initial_momentum } else { c.final_momentum };
        // Eq. 5 split as 4 [Σ_j p_ij w_ij (y_i − y_j) − (1/Z) Σ_j w_ij² (y_i − y_j)] with
        // w_ij = (1 + ‖y_i − y_j‖²)⁻¹ and Z = Σ_{k≠l} w_kl, so one pass over the pairs i < j
        // suffices (each pair's terms go to both ends with opposite signs).
        attr.iter_mut().chain(rep.iter_mut()).for_each(|g| *g = [0.0; 2]);
        let mut z = 0.0;
        for i in 0..n {
            let yi = y[i];
            let prow = &p[i * n..(i + 1) * n];
            let (mut ai, mut ri) = ([0.0f64; 2], [0.0f64; 2]);
            for j in i + 1..n {
                let (dx, dy) = (yi[0] - y[j][0], yi[1] - y[j][1]);
                let w = 1.0 / (1.0 + dx * dx + dy * dy);
                z += 2.0 * w;
                let (a, r) = (prow[j] * w, w * w);
                ai[0] += a * dx;
                ai[1] += a * dy;
                ri[0] += r * dx;
                ri[1] += r * dy;
                attr[j][0] -= a * dx;
                attr[j][1] -= a * dy;
                rep[j][0] -= r * dx;
                rep[j][1] -= r * dy;
            }
            for k in 0..2 {
                attr[i][k] += ai[k];
                rep[i][k] += ri[k];
            }
        }
        let mut mean = [0.0f64; 2];
        for i in 0..n {
            for k in 0..2 {
                let g = 4.0 * (exaggeration * attr[i][k] - rep[i][k] / z);
                // Delta-bar-delta: grow the gain while the gradient keeps its direction (its sign
                // differs from that of the last step, which went against it), shrink it otherwise.
                let gain = &mut gains[i][k];
                *gain = if sign(g) != sign(update[i][k]) { *gain + 0.2 } else { *gain * 0.8 };
                *gain = gain.max(c.min_gain);
                update[i][k] = momentum * update[i][k] - lr * *gain * g;
                y[i][k] += update[i][k];
                mean[k] += y[i][k];
            }
        }
        for q in &mut y {
            q[0] -= mean[0] / n as f64;
            q[1] -= mean[1] / n as f64;
        }
    }
    let kl = kl_divergence(p, &y);
    TsneOutput { embedding: y, kl, kl_trace }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `k` Gaussian clusters of `per` points each in `dim`-D, centres `spread` apart on average,
    /// unit spread within a cluster; returns the rows and each row's cluster.
    fn clusters(k: usize, per: usize, dim: usize, spread: f64, seed: u64) -> (Vec<Vec<f32>>, Vec<usize>) {
        let mut rng = SplitMix64::new(seed);
        let centres: Vec<Vec<f64>> =
            (0..k).map(|_| (0..dim).map(|_| spread * rng.normal()).collect()).collect();
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        for (c, centre) in centres.iter().enumerate() {
            for _ in 0..per {
                rows.push(centre.iter().map(|m| (m + rng.normal()) as f32).collect());
                labels.push(c);
            }
        }
        (rows, labels)
    }

    fn small(iterations: usize, perplexity: f64, seed: u64) -> TsneConfig {
        TsneConfig { iterations, perplexity, seed, ..TsneConfig::default() }
    }

    #[test]
    fn conditional_p_matches_the_perplexity() {
        let mut rng = SplitMix64::new(3);
        let (n, dim) = (120, 6);
        // Uneven scales per axis, so the per-point precisions differ.
        let data: Vec<f32> = (0..n * dim).map(|i| (rng.normal() * (1 + i % dim) as f64) as f32).collect();
        for perp in [5.0, 30.0] {
            let p = conditional_p(&squared_distances(&data, dim), n, perp);
            for i in 0..n {
                let row = &p[i * n..(i + 1) * n];
                assert_eq!(row[i], 0.0);
                assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                let h_bits: f64 = -row.iter().filter(|&&v| v > 0.0).map(|v| v * v.log2()).sum::<f64>();
                assert!(
                    (h_bits - perp.log2()).abs() < 1e-3,
                    "row {i}: H = {h_bits}, log2 perp = {}",
                    perp.log2()
                );
            }
            let joint = symmetrise(&p, n);
            assert!((joint.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!((0..n).all(|i| (0..n).all(|j| joint[i * n + j] == joint[j * n + i])));
        }
    }

    #[test]
    fn separated_clusters_stay_separated() {
        let (rows, labels) = clusters(3, 40, 10, 10.0, 11);
        let out = tsne(&rows, &small(400, 20.0, 5)).expect("tsne");
        let y = &out.embedding;
        assert_eq!(y.len(), rows.len());
        for i in 0..y.len() {
            let d2 = |j: usize| (y[i][0] - y[j][0]).powi(2) + (y[i][1] - y[j][1]).powi(2);
            let mut others: Vec<usize> = (0..y.len()).filter(|&j| j != i).collect();
            others.sort_by(|&a, &b| d2(a).total_cmp(&d2(b)));
            assert!(others[..5].iter().all(|&j| labels[j] == labels[i]), "point {i}'s neighbours");
        }
        // Between-cluster gaps are wide compared with the clusters' own size.
        let centroid = |c: usize| {
            let m: Vec<&[f64; 2]> = y.iter().zip(&labels).filter(|(_, l)| **l == c).map(|(p, _)| p).collect();
            let k = m.len() as f64;
            [m.iter().map(|p| p[0]).sum::<f64>() / k, m.iter().map(|p| p[1]).sum::<f64>() / k]
        };
        let cents: Vec<[f64; 2]> = (0..3).map(centroid).collect();
        let radius = y
            .iter()
            .zip(&labels)
            .map(|(p, &l)| ((p[0] - cents[l][0]).powi(2) + (p[1] - cents[l][1]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        for a in 0..3 {
            for b in a + 1..3 {
                let d = ((cents[a][0] - cents[b][0]).powi(2) + (cents[a][1] - cents[b][1]).powi(2)).sqrt();
                assert!(d > 2.0 * radius, "centroids {a}, {b}: {d} vs radius {radius}");
            }
        }
    }

    #[test]
    fn same_seed_same_map_and_seeds_differ() {
        let (rows, _) = clusters(2, 20, 5, 5.0, 2);
        let a = tsne(&rows, &small(120, 8.0, 1)).expect("a");
        let b = tsne(&rows, &small(120, 8.0, 1)).expect("b");
        let c = tsne(&rows, &small(120, 8.0, 2)).expect("c");
        assert_eq!(a, b);
        assert_ne!(a.embedding, c.embedding);
        // The flat entry point is the same computation.
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        assert_eq!(tsne_flat(&flat, 5, &small(120, 8.0, 1)).expect("flat"), a);
    }

    #[test]
    fn kl_decreases() {
        let (rows, _) = clusters(3, 30, 8, 6.0, 4);
        let out = tsne(&rows, &small(500, 15.0, 9)).expect("tsne");
        let trace = &out.kl_trace;
        assert_eq!(trace.len(), 10);
        assert_eq!(trace[0].0, 0);
        assert!(out.kl.is_finite() && out.kl >= 0.0);
        // From the start, from the end of early exaggeration, the KL only goes down by the end.
        assert!(out.kl < trace[1].1, "{} !< {}", out.kl, trace[1].1);
        let after_exaggeration = trace.iter().find(|(t, _)| *t == 300).expect("t = 300").1;
        assert!(out.kl <= after_exaggeration, "{} > {after_exaggeration}", out.kl);
        assert!(trace[0].1 > 2.0 * out.kl);
    }

    #[test]
    fn kl_of_a_map_matches_the_definition() {
        let (rows, _) = clusters(2, 6, 3, 3.0, 7);
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let n = rows.len();
        let p = symmetrise(&conditional_p(&squared_distances(&flat, 3), n, 4.0), n);
        let mut rng = SplitMix64::new(1);
        let y: Vec<[f64; 2]> = (0..n).map(|_| [rng.normal(), rng.normal()]).collect();
        let w = |i: usize, j: usize| 1.0 / (1.0 + (y[i][0] - y[j][0]).powi(2) + (y[i][1] - y[j][1]).powi(2));
        let z: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| w(i, j))
            .sum();
        let mut kl = 0.0;
        for i in 0..n {
            for j in (0..n).filter(|&j| j != i) {
                let pij = p[i * n + j];
                kl += pij * (pij / (w(i, j) / z)).ln();
            }
        }
        assert!((kl_divergence(&p, &y) - kl).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cfg = TsneConfig::default();
        assert_eq!(tsne(&[vec![1.0, 2.0]], &cfg), Err(TsneError::TooFewPoints(1)));
        assert_eq!(tsne(&[], &cfg), Err(TsneError::TooFewPoints(0)));
        assert_eq!(
            tsne(&[vec![1.0, 2.0], vec![1.0], vec![0.0, 0.0]], &cfg),
            Err(TsneError::Ragged { row: 1, len: 1, expected: 2 })
        );
        assert_eq!(tsne(&[vec![], vec![]], &cfg), Err(TsneError::ZeroDim));
        assert_eq!(tsne_flat(&[1.0; 5], 2, &cfg), Err(TsneError::FlatLength { len: 5, dim: 2 }));
        assert_eq!(tsne_flat(&[1.0; 4], 0, &cfg), Err(TsneError::ZeroDim));
        let mut rows: Vec<Vec<f32>> = (0..40).map(|i| vec![i as f32, 0.5]).collect();
        rows[7][1] = f32::NAN;
        assert_eq!(tsne(&rows, &cfg), Err(TsneError::NonFinite { row: 7, col: 1 }));
        rows[7][1] = f32::INFINITY;
        assert_eq!(tsne(&rows, &cfg), Err(TsneError::NonFinite { row: 7, col: 1 }));
        // Perplexity ≥ N, or just above N − 1, or not positive.
        let ten: Vec<Vec<f32>> = (0..10).map(|i| vec![i as f32]).collect();
        for perplexity in [10.0, 30.0, 9.5, 0.0, -1.0, f64::NAN] {
            assert!(
                matches!(
                    tsne(&ten, &TsneConfig { perplexity, ..cfg.clone() }),
                    Err(TsneError::Perplexity { n: 10, .. })
                ),
                "{perplexity}"
            );
        }
        let bad_lr = TsneConfig { perplexity: 3.0, learning_rate: LearningRate::Fixed(0.0), ..cfg.clone() };
        assert!(matches!(tsne(&ten, &bad_lr), Err(TsneError::Config(_))));
        let bad_m = TsneConfig { perplexity: 3.0, final_momentum: 1.0, ..cfg.clone() };
        assert!(matches!(tsne(&ten, &bad_m), Err(TsneError::Config(_))));
        // The smallest valid input runs.
        let two = tsne(&[vec![0.0], vec![1.0]], &TsneConfig { perplexity: 1.0, iterations: 20, ..cfg });
        assert_eq!(two.expect("two points").embedding.len(), 2);
    }
}

//! Closed-form ridge regression in f64 for the linear probes of [`crate::probe`]: features
//! standardised on the training rows, `W = (X̃ᵀX̃ + nλI)⁻¹ X̃ᵀỹ` on the centred rows (`X̃`, `ỹ`;
//! the intercept is not penalised) solved by Cholesky, and λ chosen from a grid by k-fold
//! cross-validation over groups of rows (episodes) of the training set only.
//!
//! The penalty is `nλ` (n = rows of the fit), so λ is the penalty per sample on unit-variance
//! features and the same grid suits a split of any size. The cross-validation computes the sums
//! `Σx`, `XᵀX`, `Σy`, `Xᵀy` once per fold; a fold's training moments are the total minus its own,
//! so every (fold, λ) costs one d × d Cholesky and no pass over the rows. The features are
//! standardised once, with the statistics of all training rows (the held-out folds included; a
//! mean and a scale per feature, no target information).

use std::ops::Range;

/// A dense row-major matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// `rows × cols` values, row-major.
    pub data: Vec<f64>,
}

impl Matrix {
    /// A `rows × cols` matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Matrix { rows, cols, data: vec![0.0; rows * cols] }
    }

    /// From row-major values.
    ///
    /// # Panics
    /// If `data.len() != rows * cols` (an internal invariant of the callers).
    pub fn from_vec(rows: usize, cols: usize, data: Vec<f64>) -> Self {
        assert_eq!(data.len(), rows * cols, "matrix data of {} values for {rows} × {cols}", data.len());
        Matrix { rows, cols, data }
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// The rows `idx`, in that order.
    pub fn select_rows(&self, idx: &[usize]) -> Matrix {
        let mut data = Vec::with_capacity(idx.len() * self.cols);
        for &i in idx {
            data.extend_from_slice(self.row(i));
        }
        Matrix { rows: idx.len(), cols: self.cols, data }
    }

    /// The columns `cols` of every row.
    pub fn select_cols(&self, cols: Range<usize>) -> Matrix {
        let w = cols.len();
        let mut data = Vec::with_capacity(self.rows * w);
        for i in 0..self.rows {
            data.extend_from_slice(&self.row(i)[cols.clone()]);
        }
        Matrix { rows: self.rows, cols: w, data }
    }

    /// The mean of each column (zeros for a matrix without rows).
    pub fn column_means(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.cols];
        for i in 0..self.rows {
            for (a, v) in m.iter_mut().zip(self.row(i)) {
                *a += v;
            }
        }
        let n = self.rows.max(1) as f64;
        m.iter_mut().for_each(|a| *a /= n);
        m
    }
}

/// Per-feature standardisation `(x − mean) / scale`, fitted on training rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardizer {
    /// Mean per feature.
    pub mean: Vec<f64>,
    /// Standard deviation per feature (population), 1 for a constant feature.
    pub scale: Vec<f64>,
}

impl Standardizer {
    /// Mean and standard deviation of each column of `x`; a column whose deviation is below 1e-12
    /// keeps the scale 1 (it is constant on the training rows and gets a zero weight).
    pub fn fit(x: &Matrix) -> Self {
        let mean = x.column_means();
        let mut var = vec![0.0; x.cols];
        for i in 0..x.rows {
            for ((s, v), m) in var.iter_mut().zip(x.row(i)).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let n = x.rows.max(1) as f64;
        let scale = var.iter().map(|s| (s / n).sqrt()).map(|s| if s > 1e-12 { s } else { 1.0 }).collect();
        Standardizer { mean, scale }
    }

    /// The standardised copy of `x`.
    pub fn apply(&self, x: &Matrix) -> Matrix {
        let mut out = x.clone();
        for row in out.data.chunks_mut(x.cols.max(1)) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *v = (*v - m) / s;
            }
        }
        out
    }
}

/// In-place Cholesky factorisation `A = L Lᵀ` of a symmetric positive-definite `n × n` matrix
/// (row-major; the lower triangle is read and overwritten with `L`, the upper is zeroed).
/// `None` when `A` is not positive definite (a pivot ≤ 1e-300 or not finite).
pub fn cholesky_in_place(a: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let d = a[j * n + j] - dot(&a[j * n..j * n + j], &a[j * n..j * n + j]);
        if !(d > 1e-300 && d.is_finite()) {
            return None;
        }
        let ljj = d.sqrt();
        a[j * n + j] = ljj;
        a[j * n + j + 1..(j + 1) * n].fill(0.0);
        // Rows below j: L[i][j] = (A[i][j] − Σ_k<j L[i][k] L[j][k]) / L[j][j].
        let (upper, lower) = a.split_at_mut((j + 1) * n);
        let lj = &upper[j * n..j * n + j];
        for row_i in lower.chunks_mut(n) {
            row_i[j] = (row_i[j] - dot(&row_i[..j], lj)) / ljj;
        }
    }
    Some(())
}

/// `Σ a_i b_i` over eight running sums (so that the compiler vectorises it).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// Solves `L Lᵀ X = B` for the `m` right-hand sides of `b` (row-major `n × m`, overwritten by `X`),
/// with `l` from [`cholesky_in_place`].
pub fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64], m: usize) {
    // Forward: L Z = B.
    for i in 0..n {
        for k in 0..i {
            let f = l[i * n + k];
            if f != 0.0 {
                for c in 0..m {
                    b[i * m + c] -= f * b[k * m + c];
                }
            }
        }
        let d = l[i * n + i];
        b[i * m..(i + 1) * m].iter_mut().for_each(|v| *v /= d);
    }
    // Backward: Lᵀ X = Z.
    for i in (0..n).rev() {
        for k in i + 1..n {
            let f = l[k * n + i];
            if f != 0.0 {
                for c in 0..m {
                    b[i * m + c] -= f * b[k * m + c];
                }
            }
        }
        let d = l[i * n + i];
        b[i * m..(i + 1) * m].iter_mut().for_each(|v| *v /= d);
    }
}

/// The sums of a set of rows that a ridge fit needs: count, `Σx`, `XᵀX`, `Σy`, `Xᵀy`.
#[derive(Debug, Clone)]
struct Moments {
    n: f64,
    sx: Vec<f64>,
    /// `d × d`, full (symmetric).
    xx: Vec<f64>,
    sy: Vec<f64>,
    /// `d × m`.
    xy: Vec<f64>,
}

impl Moments {
    fn zeros(d: usize, m: usize) -> Self {
        Moments { n: 0.0, sx: vec![0.0; d], xx: vec![0.0; d * d], sy: vec![0.0; m], xy: vec![0.0; d * m] }
    }

    /// The moments of rows `idx` of `x` (features) and `y` (targets).
    fn of_rows(x: &Matrix, y: &Matrix, idx: &[usize]) -> Self {
        let (d, m) = (x.cols, y.cols);
        let mut s = Moments::zeros(d, m);
        s.n = idx.len() as f64;
        // XᵀX upper triangle over blocks of rows: a row of XᵀX stays in cache across the block.
        for block in idx.chunks(32) {
            for i in 0..d {
                let gi = &mut s.xx[i * d + i..(i + 1) * d];
                for &r in block {
                    let row = x.row(r);
                    let a = row[i];
                    if a != 0.0 {
                        for (g, v) in gi.iter_mut().zip(&row[i..]) {
                            *g += a * v;
                        }
                    }
                }
            }
        }
        for i in 0..d {
            for j in 0..i {
                s.xx[i * d + j] = s.xx[j * d + i];
            }
        }
        for &r in idx {
            let (xr, yr) = (x.row(r), y.row(r));
            for (a, v) in s.sx.iter_mut().zip(xr) {
                *a += v;
            }
            for (a, v) in s.sy.iter_mut().zip(yr) {
                *a += v;
            }
            for (i, xi) in xr.iter().enumerate() {
                if *xi != 0.0 {
                    for (a, v) in s.xy[i * m..(i + 1) * m].iter_mut().zip(yr) {
                        *a += xi * v;
                    }
                }
            }
        }
        s
    }

    fn add(&mut self, o: &Moments) {
        self.n += o.n;
        for (a, b) in
            [(&mut self.sx, &o.sx), (&mut self.xx, &o.xx), (&mut self.sy, &o.sy), (&mut self.xy, &o.xy)]
        {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
    }

    fn minus(&self, o: &Moments) -> Moments {
        let sub = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<_>>();
        Moments {
            n: self.n - o.n,
            sx: sub(&self.sx, &o.sx),
            xx: sub(&self.xx, &o.xx),
            sy: sub(&self.sy, &o.sy),
            xy: sub(&self.xy, &o.xy),
        }
    }

    /// The ridge solution on these rows: `W` (`d × m`) and the intercept (`m`); `None` when the
    /// system is not positive definite (λ = 0 with collinear features) or there are no rows.
    fn solve(&self, lambda: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        let (d, m) = (self.sx.len(), self.sy.len());
        if self.n < 1.0 {
            return None;
        }
        let n = self.n;
        let mx: Vec<f64> = self.sx.iter().map(|v| v / n).collect();
        let my: Vec<f64> = self.sy.iter().map(|v| v / n).collect();
        let mut a = self.xx.clone();
        for i in 0..d {
            for j in 0..d {
                a[i * d + j] -= n * mx[i] * mx[j];
            }
            a[i * d + i] += n * lambda;
        }
        let mut w = self.xy.clone();
        for i in 0..d {
            for c in 0..m {
                w[i * m + c] -= n * mx[i] * my[c];
            }
        }
        cholesky_in_place(&mut a, d)?;
        cholesky_solve(&a, d, &mut w, m);
        let b = (0..m).map(|c| my[c] - (0..d).map(|i| mx[i] * w[i * m + c]).sum::<f64>()).collect();
        Some((w, b))
    }
}

/// How λ is chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeConfig {
    /// The λ grid (per-sample penalty on standardised features); one value: no cross-validation.
    pub lambdas: Vec<f64>,
    /// Folds of the cross-validation (at most the number of groups).
    pub folds: usize,
}

impl Default for RidgeConfig {
    /// λ ∈ {1e-4, 1e-3, …, 1e2}, 5 folds.
    fn default() -> Self {
        RidgeConfig { lambdas: (-4..=2).map(|e| 10f64.powi(e)).collect(), folds: 5 }
    }
}

/// A fitted probe for one block of target columns.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeFit {
    /// The chosen λ.
    pub lambda: f64,
    /// Cross-validated mean squared error (pooled over the block's columns) per λ of the grid, in
    /// grid order; `None` for a λ whose system could not be solved; empty without CV.
    pub cv_mse: Vec<(f64, Option<f64>)>,
    /// The feature standardisation (training rows).
    pub standardizer: Standardizer,
    /// Weights on the standardised features, `d × m`.
    pub weights: Matrix,
    /// Intercept, `m`.
    pub intercept: Vec<f64>,
}

impl RidgeFit {
    /// Predictions for the rows of `x` (raw, unstandardised features), `rows × m`.
    pub fn predict(&self, x: &Matrix) -> Matrix {
        let xs = self.standardizer.apply(x);
        predict_std(&xs, &self.weights.data, &self.intercept)
    }
}

fn predict_std(xs: &Matrix, w: &[f64], b: &[f64]) -> Matrix {
    let m = b.len();
    let mut out = Matrix::zeros(xs.rows, m);
    for r in 0..xs.rows {
        let o = &mut out.data[r * m..(r + 1) * m];
        o.copy_from_slice(b);
        for (i, xi) in xs.row(r).iter().enumerate() {
            if *xi != 0.0 {
                for (a, v) in o.iter_mut().zip(&w[i * m..(i + 1) * m]) {
                    *a += xi * v;
                }
            }
        }
    }
    out
}

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RidgeError {
    /// Rows of features and targets or groups differ, or no rows.
    #[error("{0}")]
    Shape(String),
    /// A λ that is not a positive finite number, or an empty grid.
    #[error("{0}")]
    Lambda(String),
    /// No λ of the grid gives a solvable system.
    #[error("the ridge system is not positive definite for any λ of {0:?}")]
    Singular(Vec<f64>),
}

/// Fits one ridge probe per block of target columns (`blocks`, ranges of the columns of `y`) on
/// the rows of `x`, choosing λ per block by k-fold cross-validation over `groups` (one group id
/// per row, e.g. its episode; rows of a group stay in one fold). With fewer than two groups the
/// folds are contiguous runs of rows.
///
/// # Shapes
/// - `x`: `[rows, d]` raw features; `y`: `[rows, m]`; `groups`: `[rows]`
pub fn fit_ridge_blocks(
    x: &Matrix,
    y: &Matrix,
    blocks: &[Range<usize>],
    groups: &[usize],
    cfg: &RidgeConfig,
) -> Result<Vec<RidgeFit>, RidgeError> {
    if x.rows != y.rows || x.rows != groups.len() {
        return Err(RidgeError::Shape(format!(
            "{} feature rows, {} target rows, {} groups",
            x.rows,
            y.rows,
            groups.len()
        )));
    }
    if x.rows < 2 {
        return Err(RidgeError::Shape(format!("{} training rows, a probe needs at least 2", x.rows)));
    }
    if cfg.lambdas.is_empty() || cfg.lambdas.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(RidgeError::Lambda(format!(
            "λ must be positive finite numbers, the grid is {:?}",
            cfg.lambdas
        )));
    }
    if let Some(b) = blocks.iter().find(|b| b.is_empty() || b.end > y.cols) {
        return Err(RidgeError::Shape(format!("target block {b:?} outside the {} columns", y.cols)));
    }
    let standardizer = Standardizer::fit(x);
    let xs = standardizer.apply(x);
    let folds = fold_rows(groups, cfg.folds);
    let fold_moments: Vec<Moments> = folds.iter().map(|f| Moments::of_rows(&xs, y, f)).collect();
    let mut total = Moments::zeros(x.cols, y.cols);
    fold_moments.iter().for_each(|f| total.add(f));

    // Held-out squared error per (λ, target column), summed over the folds.
    let cv = cfg.lambdas.len() > 1 && folds.len() > 1;
    let mut sse: Vec<Option<Vec<f64>>> = vec![Some(vec![0.0; y.cols]); cfg.lambdas.len()];
    if cv {
        for (rows, own) in folds.iter().zip(&fold_moments) {
            let train = total.minus(own);
            let held_x = xs.select_rows(rows);
            for (li, lambda) in cfg.lambdas.iter().enumerate() {
                let Some(acc) = sse[li].as_mut() else { continue };
                let Some((w, b)) = train.solve(*lambda) else {
                    sse[li] = None;
                    continue;
                };
                let pred = predict_std(&held_x, &w, &b);
                for (k, &r) in rows.iter().enumerate() {
                    for (c, a) in acc.iter_mut().enumerate() {
                        let e = pred.data[k * y.cols + c] - y.data[r * y.cols + c];
                        *a += e * e;
                    }
                }
            }
        }
    }
    let mut fits = Vec::with_capacity(blocks.len());
    for block in blocks {
        let cv_mse: Vec<(f64, Option<f64>)> = if cv {
            let denom = (x.rows * block.len()) as f64;
            cfg.lambdas
                .iter()
                .zip(&sse)
                .map(|(l, s)| (*l, s.as_ref().map(|s| s[block.clone()].iter().sum::<f64>() / denom)))
                .collect()
        } else {
            Vec::new()
        };
        let mut order: Vec<(f64, f64)> = if cv {
            cv_mse.iter().filter_map(|(l, m)| m.map(|m| (*l, m))).collect()
        } else {
            cfg.lambdas.iter().map(|l| (*l, 0.0)).collect()
        };
        // Best CV error first; ties (and the no-CV case) keep the grid order.
        order.sort_by(|a, b| a.1.total_cmp(&b.1));
        let sub = Moments {
            n: total.n,
            sx: total.sx.clone(),
            xx: total.xx.clone(),
            sy: total.sy[block.clone()].to_vec(),
            xy: (0..x.cols).flat_map(|i| total.xy[i * y.cols..][block.clone()].iter().copied()).collect(),
        };
        let solved = order.iter().find_map(|(l, _)| sub.solve(*l).map(|s| (*l, s)));
        let Some((lambda, (w, b))) = solved else {
            return Err(RidgeError::Singular(cfg.lambdas.clone()));
        };
        fits.push(RidgeFit {
            lambda,
            cv_mse,
            standardizer: standardizer.clone(),
            weights: Matrix::from_vec(x.cols, block.len(), w),
            intercept: b,
        });
    }
    Ok(fits)
}

/// One ridge probe for all the columns of `y` ([`fit_ridge_blocks`] with one block).
pub fn fit_ridge(
    x: &Matrix,
    y: &Matrix,
    groups: &[usize],
    cfg: &RidgeConfig,
) -> Result<RidgeFit, RidgeError> {
    let all = 0..y.cols;
    let mut fits = fit_ridge_blocks(x, y, std::slice::from_ref(&all), groups, cfg)?;
    fits.pop().ok_or_else(|| RidgeError::Shape("no target columns".into()))
}

/// The rows of each fold: groups dealt to `k` folds in order of first appearance (group i to fold
/// i mod k), or contiguous runs of rows when there are fewer than two groups.
fn fold_rows(groups: &[usize], k: usize) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = Vec::new();
    for g in groups {
        if !order.contains(g) {
            order.push(*g);
        }
    }
    let n = groups.len();
    if order.len() < 2 {
        let k = k.clamp(1, n.max(1));
        return (0..k).map(|f| (f * n / k..(f + 1) * n / k).collect()).collect();
    }
    let k = k.clamp(1, order.len());
    let mut folds = vec![Vec::new(); k];
    for (r, g) in groups.iter().enumerate() {
        let pos = order.iter().position(|o| o == g).unwrap_or(0);
        folds[pos % k].push(r);
    }
    folds
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_small_system() {
        // A = [[4, 2], [2, 3]], b = [2, 1] → x = [0.5, 0].
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        cholesky_in_place(&mut a, 2).expect("positive definite");
        assert!((a[0] - 2.0).abs() < 1e-12 && (a[2] - 1.0).abs() < 1e-12);
        let mut b = vec![2.0, 1.0];
        cholesky_solve(&a, 2, &mut b, 1);
        assert!((b[0] - 0.5).abs() < 1e-12 && b[1].abs() < 1e-12, "{b:?}");
        let mut not_pd = vec![1.0, 2.0, 2.0, 1.0];
        assert!(cholesky_in_place(&mut not_pd, 2).is_none());
    }

    #[test]
    fn folds_keep_groups_together() {
        let groups = [0, 0, 1, 1, 2, 2, 3];
        let f = fold_rows(&groups, 2);
        assert_eq!(f, vec![vec![0, 1, 4, 5], vec![2, 3, 6]]);
        let f = fold_rows(&[7; 6], 3);
        assert_eq!(f, vec![vec![0, 1], vec![2, 3], vec![4, 5]]);
    }
}

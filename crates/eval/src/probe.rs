//! Linear probes of the frozen features (`exo2egopose probe-features`, docs/encoders.md): what each
//! token family of the feature cache (§3.2's MAE, DINOv2 and CLIP tokens, ego and exo) carries
//! about the hands, measured by how well a ridge regression from one frame's features recovers the
//! wrist positions of that frame.
//!
//! Samples are every frame of every episode of the `train` split (fit) and of `val` (score). The
//! targets, per hand, are the wrist (joints 20 and 41) in the ego camera of the frame (3D, mm) and
//! in pixels of exo view 0 (the pose taken to the world with the inverse of the frame's ego
//! extrinsic, into the exo camera with its extrinsic, projected with its intrinsics; only for
//! episodes whose exo view 0 has both), on the frames where that wrist is valid. One multi-output
//! probe is fitted per (family, target) ([`ridge`]: standardised features, closed-form ridge,
//! λ by k-fold cross-validation over the training episodes). Scores on val ([`score`]):
//!
//! - **R²** = 1 − SS_res / SS_tot, pooled over the target's dimensions, SS_tot about the val mean;
//! - **within-episode R²** = 1 − Σ((y − ȳ_e) − (ŷ − ŷ̄_e))² / Σ(y − ȳ_e)², with ȳ_e and ŷ̄_e the
//!   means over the val frames of episode e: whether the family follows the motion inside an
//!   episode rather than only telling the episodes apart (a feature constant within each episode
//!   scores 0 whatever its R²);
//! - the **mean error** ‖ŷ − y‖ (mm or px), beside that of predicting the training mean.

pub mod ridge;
pub mod samples;

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use datasets::{Benchmark, DatasetError, Episode};
use encoders::{EncoderError, FeatureCache};
use serde::Serialize;

pub use ridge::{Matrix, RidgeConfig, RidgeError, RidgeFit, fit_ridge, fit_ridge_blocks};
pub use samples::{Family, SplitSamples, Target, TargetCounts, ego_to_exo_pixels};

/// Errors of the probes.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// Reading the benchmark or a frame.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Reading the feature cache.
    #[error(transparent)]
    Encoder(#[from] EncoderError),
    /// A cache that does not fit the benchmark.
    #[error("{}", located(.path, .episode.as_deref(), .field.as_deref(), .message))]
    Cache {
        /// The cache file.
        path: PathBuf,
        /// The episode.
        episode: Option<String>,
        /// The array.
        field: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// A benchmark the probes cannot use (a split missing or empty, no frames with a target).
    #[error("{}: {message}", .path.display())]
    Data {
        /// The benchmark's manifest or directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Settings that cannot work (an empty λ grid, a negative λ, fewer than two folds).
    #[error("{0}")]
    Config(String),
    /// A fit that failed.
    #[error("probe of `{family}` for `{target}`: {source}")]
    Fit {
        /// The family key.
        family: String,
        /// The target key.
        target: String,
        /// The cause.
        #[source]
        source: RidgeError,
    },
    /// Writing the report.
    #[error("writing {}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

fn located(path: &Path, episode: Option<&str>, field: Option<&str>, message: &str) -> String {
    let mut s = path.display().to_string();
    if let Some(e) = episode {
        s += &format!(": episode `{e}`");
    }
    if let Some(f) = field {
        s += &format!(": field `{f}`");
    }
    format!("{s}: {message}")
}

/// The scores of one probe on the val frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    /// Frames scored.
    pub frames: usize,
    /// Episodes they come from.
    pub episodes: usize,
    /// 1 − SS_res / SS_tot pooled over the dimensions (`None` when SS_tot = 0).
    pub r2: Option<f64>,
    /// 1 − Σ((y − ȳ_e) − (ŷ − ŷ̄_e))² / Σ(y − ȳ_e)² (`None` when no episode varies).
    pub within_r2: Option<f64>,
    /// Mean ‖ŷ − y‖ over the frames.
    pub mean_error: f64,
    /// Mean ‖ȳ_train − y‖: the error of predicting the training mean.
    pub train_mean_error: f64,
}

/// Scores predictions `pred` of `y` (`[frames, dims]`) whose rows belong to the episodes `groups`;
/// `train_mean` is the training mean of the target (the reference predictor).
///
/// # Panics
/// If the shapes disagree (an internal invariant of the callers).
pub fn score(y: &Matrix, pred: &Matrix, groups: &[usize], train_mean: &[f64]) -> Scores {
    assert!(
        y.rows == pred.rows && y.cols == pred.cols && y.rows == groups.len() && train_mean.len() == y.cols
    );
    let (n, m) = (y.rows, y.cols);
    let mean = y.column_means();
    let mut ids: Vec<usize> = groups.to_vec();
    ids.sort_unstable();
    ids.dedup();
    let index = |g: usize| ids.binary_search(&g).unwrap_or(0);
    // Per-episode means of y and of the prediction.
    let mut cnt = vec![0f64; ids.len()];
    let (mut ey, mut ep) = (vec![0f64; ids.len() * m], vec![0f64; ids.len() * m]);
    for (r, &g) in groups.iter().enumerate() {
        let e = index(g);
        cnt[e] += 1.0;
        for c in 0..m {
            ey[e * m + c] += y.data[r * m + c];
            ep[e * m + c] += pred.data[r * m + c];
        }
    }
    for e in 0..ids.len() {
        for c in 0..m {
            ey[e * m + c] /= cnt[e];
            ep[e * m + c] /= cnt[e];
        }
    }
    let (mut ss_res, mut ss_tot, mut w_res, mut w_tot, mut err, mut err0) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (r, &g) in groups.iter().enumerate() {
        let e = index(g);
        let (mut d2, mut d02) = (0f64, 0f64);
        for c in 0..m {
            let (yv, pv) = (y.data[r * m + c], pred.data[r * m + c]);
            ss_res += (yv - pv).powi(2);
            ss_tot += (yv - mean[c]).powi(2);
            let (yc, pc) = (yv - ey[e * m + c], pv - ep[e * m + c]);
            w_res += (yc - pc).powi(2);
            w_tot += yc * yc;
            d2 += (yv - pv).powi(2);
            d02 += (yv - train_mean[c]).powi(2);
        }
        err += d2.sqrt();
        err0 += d02.sqrt();
    }
    let nf = n.max(1) as f64;
    Scores {
        frames: n,
        episodes: ids.len(),
        r2: (ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot),
        within_r2: (w_tot > 0.0).then(|| 1.0 - w_res / w_tot),
        mean_error: err / nf,
        train_mean_error: err0 / nf,
    }
}

/// Settings of the probes.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeConfig {
    /// The λ grid and folds.
    pub ridge: RidgeConfig,
    /// Families wider than this are left out (the d × d system of the closed form).
    pub max_dim: usize,
    /// Side of the box-filtered exo frames of the pixel family.
    pub pixels: u32,
    /// Worker threads (families and targets are fitted in parallel).
    pub threads: usize,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        ProbeConfig {
            ridge: RidgeConfig::default(),
            max_dim: 4096,
            pixels: 16,
            threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        }
    }
}

/// A family in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FamilyInfo {
    /// Key (`ego.mae.cls`, `exo.0.pixels`, …).
    pub key: String,
    /// Name in the table.
    pub label: String,
    /// Feature width.
    pub dim: usize,
    /// Why it was not probed, if it was not.
    pub skipped: Option<String>,
}

/// A target in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetInfo {
    /// Key (`right_wrist.ego_mm`, …).
    pub key: String,
    /// Name in the table.
    pub label: String,
    /// Unit of the errors.
    pub unit: String,
    /// Dimensions.
    pub dims: usize,
    /// Frames of train used and left out.
    pub train: TargetCounts,
    /// Frames of val used and left out.
    pub val: TargetCounts,
    /// Why it was not probed, if it was not.
    pub skipped: Option<String>,
}

/// A split in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitInfo {
    /// Split name.
    pub name: String,
    /// Episodes.
    pub episodes: usize,
    /// Frames (every frame of every episode).
    pub frames: usize,
}

/// The cross-validated error of one λ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CvPoint {
    /// λ.
    pub lambda: f64,
    /// Held-out mean squared error per dimension (`None`: not solvable).
    pub mse: Option<f64>,
}

/// One probe: a family and a target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeResult {
    /// Family key.
    pub family: String,
    /// Target key.
    pub target: String,
    /// Training frames.
    pub train_frames: usize,
    /// The chosen λ.
    pub lambda: f64,
    /// Cross-validation curve (empty with one λ).
    pub cv: Vec<CvPoint>,
    /// The val scores.
    pub val: Scores,
}

/// Everything `probe-features` measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeReport {
    /// Benchmark directory.
    pub data: String,
    /// Cache directory.
    pub cache: String,
    /// The λ grid.
    pub lambdas: Vec<f64>,
    /// Folds of the cross-validation (over training episodes).
    pub folds: usize,
    /// The fitting split.
    pub train: SplitInfo,
    /// The scoring split.
    pub val: SplitInfo,
    /// The families.
    pub families: Vec<FamilyInfo>,
    /// The targets, with their frame counts.
    pub targets: Vec<TargetInfo>,
    /// Per (target, family), in that order.
    pub results: Vec<ProbeResult>,
}

/// The families the probes read, given the cache and the episodes (`skipped` says why one is
/// left out).
pub fn families_for(
    cache: &FeatureCache,
    episodes: &[&Episode],
    cfg: &ProbeConfig,
) -> Vec<(Family, Option<String>)> {
    let spec = cache.spec();
    let views_min = episodes.iter().map(|e| e.meta.exo.len()).min().unwrap_or(0);
    let views_max = episodes.iter().map(|e| e.meta.exo.len()).max().unwrap_or(0);
    let mut out: Vec<(Family, Option<String>)> = [
        Family::EgoMaeCls,
        Family::EgoMaePatchMean,
        Family::EgoMaePatches,
        Family::EgoDinoCls,
        Family::EgoDinoPatchMean,
    ]
    .into_iter()
    .map(|f| (f, None))
    .collect();
    for v in 0..views_max {
        let missing = (v >= views_min).then(|| format!("not every train/val episode has exo view {v}"));
        out.push((Family::ExoMaeCls(v), missing.clone()));
        let patches = match &missing {
            Some(m) => Some(m.clone()),
            None if !samples::cache_has_exo_patches(spec) => Some("the cache has no exo patch tokens".into()),
            None => None,
        };
        out.push((Family::ExoMaePatchMean(v), patches.clone()));
        out.push((Family::ExoMaePatches(v), patches));
    }
    let no_text = episodes.iter().find(|e| e.meta.instructions.is_empty());
    out.push((Family::Text, no_text.map(|e| format!("episode `{}` has no instruction", e.id()))));
    for v in 0..views_max {
        let missing = (v >= views_min).then(|| format!("not every train/val episode has exo view {v}"));
        out.push((Family::ExoPixels(v), missing));
    }
    for (f, skip) in out.iter_mut() {
        let d = f.dim(spec, cfg.pixels);
        if skip.is_none() && d > cfg.max_dim {
            *skip = Some(format!("{d} features > --max-dim {}", cfg.max_dim));
        }
    }
    out
}

/// Opens the benchmark and the cache, checks that the cache was extracted from this benchmark,
/// loads train and val, fits every probe and scores it.
pub fn probe_features(data: &Path, cache_dir: &Path, cfg: &ProbeConfig) -> Result<ProbeReport, ProbeError> {
    if cfg.ridge.lambdas.is_empty() || cfg.ridge.lambdas.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(ProbeError::Config(format!("λ must be positive numbers, got {:?}", cfg.ridge.lambdas)));
    }
    if cfg.ridge.folds < 2 && cfg.ridge.lambdas.len() > 1 {
        return Err(ProbeError::Config("choosing λ needs at least 2 folds".into()));
    }
    if cfg.pixels == 0 {
        return Err(ProbeError::Config("the pixel family needs a side of at least 1".into()));
    }
    let bench = Benchmark::open(data)?;
    let manifest = data.join(datasets::format::MANIFEST_FILE);
    for split in ["train", "val"] {
        if bench.split(split).is_empty() {
            let known: Vec<&str> = bench.manifest.splits.keys().map(String::as_str).collect();
            return Err(ProbeError::Data {
                path: manifest.clone(),
                message: format!(
                    "no episodes in split `{split}` (splits: {known:?}); the probes fit on `train` and score on `val`"
                ),
            });
        }
    }
    if !cache_dir.join("manifest.json").is_file() {
        return Err(ProbeError::Data {
            path: cache_dir.to_path_buf(),
            message: format!(
                "not a feature cache (no manifest.json); make one with `exo2egopose extract --data {} --out {}`",
                data.display(),
                cache_dir.display()
            ),
        });
    }
    let cache = FeatureCache::open_unchecked(cache_dir)?;
    let now = encoders::dataset_id(data)?;
    if cache.spec().dataset != now {
        return Err(ProbeError::Cache {
            path: cache_dir.join("manifest.json"),
            episode: None,
            field: Some("spec.dataset".into()),
            message: format!(
                "extracted from benchmark `{}` with manifest sha256 {}, {} is `{}` with {}; extract this benchmark's cache",
                cache.spec().dataset.name,
                cache.spec().dataset.fingerprint,
                data.display(),
                now.name,
                now.fingerprint
            ),
        });
    }
    let train_eps = bench.load_split("train")?;
    let val_eps = bench.load_split("val")?;
    let all: Vec<&Episode> = train_eps.iter().chain(&val_eps).collect();
    let fams = families_for(&cache, &all, cfg);
    let used: Vec<Family> = fams.iter().filter(|(_, s)| s.is_none()).map(|(f, _)| *f).collect();
    let src = samples::Source { cache: &cache, cache_dir, pixels: cfg.pixels };
    let train = src.load("train", &train_eps, &used)?;
    let val = src.load("val", &val_eps, &used)?;
    let mut report = run_probes(&train, &val, &used, cfg)?;
    report.data = data.display().to_string();
    report.cache = cache_dir.display().to_string();
    let spec = cache.spec();
    report.families = fams
        .iter()
        .map(|(f, s)| FamilyInfo {
            key: f.key(),
            label: f.label(cfg.pixels),
            dim: f.dim(spec, cfg.pixels),
            skipped: s.clone(),
        })
        .collect();
    Ok(report)
}

/// What a job gives: per target index, its result.
type JobResult = Result<Vec<(usize, ProbeResult)>, ProbeError>;

/// One unit of work: a family and the targets that share its training rows.
struct Job {
    family: usize,
    targets: Vec<usize>,
}

/// Fits and scores every (family, target) on loaded samples (`families` in the order of
/// `train.features`); the report's `data`, `cache` and `families` are left for the caller
/// ([`probe_features`] fills them).
pub fn run_probes(
    train: &SplitSamples,
    val: &SplitSamples,
    families: &[Family],
    cfg: &ProbeConfig,
) -> Result<ProbeReport, ProbeError> {
    let mut targets: Vec<TargetInfo> = Vec::new();
    let mut live: Vec<usize> = Vec::new();
    for (ti, t) in Target::ALL.iter().enumerate() {
        let (tr, va) = (train.targets[ti].counts, val.targets[ti].counts);
        let skipped = if tr.used < 2 {
            Some(format!("{} train frames with this target, a probe needs at least 2", tr.used))
        } else if va.used == 0 {
            Some("no val frame with this target".to_string())
        } else {
            None
        };
        if skipped.is_none() {
            live.push(ti);
        }
        targets.push(TargetInfo {
            key: t.key(),
            label: t.label(),
            unit: t.unit().into(),
            dims: t.dims(),
            train: tr,
            val: va,
            skipped,
        });
    }
    // Targets with the same frames (both splits) share one fit: one system, several outputs.
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for &ti in &live {
        let same = |g: &Vec<usize>| {
            train.targets[g[0]].present == train.targets[ti].present
                && val.targets[g[0]].present == val.targets[ti].present
        };
        match groups.iter_mut().find(|g| same(g)) {
            Some(g) => g.push(ti),
            None => groups.push(vec![ti]),
        }
    }
    let jobs: Vec<Job> = (0..families.len())
        .flat_map(|f| groups.iter().map(move |g| Job { family: f, targets: g.clone() }))
        .collect();
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<(usize, JobResult)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..cfg.threads.clamp(1, jobs.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let r = run_job(train, val, families, job, &cfg.ridge);
                    if let Ok(mut d) = done.lock() {
                        d.push((i, r));
                    }
                }
            });
        }
    });
    let mut done = done.into_inner().unwrap_or_else(|p| p.into_inner());
    done.sort_by_key(|(i, _)| *i);
    let mut by_target: Vec<(usize, usize, ProbeResult)> = Vec::new();
    for (i, r) in done {
        for (ti, pr) in r? {
            by_target.push((ti, jobs[i].family, pr));
        }
    }
    by_target.sort_by_key(|(ti, f, _)| (*ti, *f));
    Ok(ProbeReport {
        data: String::new(),
        cache: String::new(),
        lambdas: cfg.ridge.lambdas.clone(),
        folds: cfg.ridge.folds,
        train: SplitInfo {
            name: train.split.clone(),
            episodes: train.episodes.len(),
            frames: train.episode_of.len(),
        },
        val: SplitInfo {
            name: val.split.clone(),
            episodes: val.episodes.len(),
            frames: val.episode_of.len(),
        },
        families: families
            .iter()
            .zip(&train.features)
            .map(|(f, x)| FamilyInfo { key: f.key(), label: f.label(cfg.pixels), dim: x.cols, skipped: None })
            .collect(),
        targets,
        results: by_target.into_iter().map(|(_, _, r)| r).collect(),
    })
}

/// The rows of `s` where target `ti` is present.
fn present_rows(s: &SplitSamples, ti: usize) -> Vec<usize> {
    s.targets[ti].present.iter().enumerate().filter(|(_, p)| **p).map(|(r, _)| r).collect()
}

/// The target columns of `targets` on `rows`, side by side, and each target's column range.
fn stacked_targets(s: &SplitSamples, targets: &[usize], rows: &[usize]) -> (Matrix, Vec<Range<usize>>) {
    let mut blocks = Vec::new();
    let mut cols = 0;
    for &ti in targets {
        let d = s.targets[ti].values.cols;
        blocks.push(cols..cols + d);
        cols += d;
    }
    let mut y = Matrix::zeros(rows.len(), cols);
    for (k, &r) in rows.iter().enumerate() {
        for (&ti, b) in targets.iter().zip(&blocks) {
            y.data[k * cols + b.start..k * cols + b.end].copy_from_slice(s.targets[ti].values.row(r));
        }
    }
    (y, blocks)
}

fn run_job(
    train: &SplitSamples,
    val: &SplitSamples,
    families: &[Family],
    job: &Job,
    ridge: &RidgeConfig,
) -> JobResult {
    let fam = families[job.family];
    let rows_tr = present_rows(train, job.targets[0]);
    let rows_va = present_rows(val, job.targets[0]);
    let x = train.features[job.family].select_rows(&rows_tr);
    let (y, blocks) = stacked_targets(train, &job.targets, &rows_tr);
    let groups: Vec<usize> = rows_tr.iter().map(|r| train.episode_of[*r]).collect();
    let fits = fit_ridge_blocks(&x, &y, &blocks, &groups, ridge).map_err(|source| ProbeError::Fit {
        family: fam.key(),
        target: job.targets.iter().map(|t| Target::ALL[*t].key()).collect::<Vec<_>>().join(", "),
        source,
    })?;
    let xv = val.features[job.family].select_rows(&rows_va);
    let (yv, _) = stacked_targets(val, &job.targets, &rows_va);
    let groups_va: Vec<usize> = rows_va.iter().map(|r| val.episode_of[*r]).collect();
    let mut out = Vec::new();
    for ((&ti, fit), b) in job.targets.iter().zip(&fits).zip(&blocks) {
        let pred = fit.predict(&xv);
        let truth = yv.select_cols(b.clone());
        let train_mean = y.select_cols(b.clone()).column_means();
        out.push((
            ti,
            ProbeResult {
                family: fam.key(),
                target: Target::ALL[ti].key(),
                train_frames: rows_tr.len(),
                lambda: fit.lambda,
                cv: fit.cv_mse.iter().map(|(l, m)| CvPoint { lambda: *l, mse: *m }).collect(),
                val: score(&truth, &pred, &groups_va, &train_mean),
            },
        ));
    }
    Ok(out)
}

impl ProbeReport {
    /// The report as Markdown: a line on the data, the frame counts per target, then one row per
    /// (target, family).
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let grid = self.lambdas.iter().map(|l| fmt_lambda(*l)).collect::<Vec<_>>().join(", ");
        let how = if self.lambdas.len() > 1 {
            format!("λ from {{{grid}}} by {}-fold cross-validation over the train episodes", self.folds)
        } else {
            format!("λ = {grid}")
        };
        s += &format!(
            "Linear (ridge) probes of `{}`: fit on `{}` ({} episodes, {} frames), scored on `{}` ({} episodes, {} frames); features standardised on train, {how}.\n\n",
            self.cache,
            self.train.name,
            self.train.episodes,
            self.train.frames,
            self.val.name,
            self.val.episodes,
            self.val.frames
        );
        s += "| target | train frames | val frames | left out (train / val): wrist invalid | no exo calibration | behind the exo camera |\n";
        s += "|---|---:|---:|---:|---:|---:|\n";
        for t in &self.targets {
            s += &format!(
                "| {} ({}) | {} | {} | {} / {} | {} / {} | {} / {} |\n",
                t.label,
                t.unit,
                t.train.used,
                t.val.used,
                t.train.wrist_invalid,
                t.val.wrist_invalid,
                t.train.no_calibration,
                t.val.no_calibration,
                t.train.behind_camera,
                t.val.behind_camera
            );
        }
        s += "\n| target | family | dim | λ | R² | within-episode R² | mean error | train-mean error |\n";
        s += "|---|---|---:|---:|---:|---:|---:|---:|\n";
        for r in &self.results {
            let t = self.targets.iter().find(|t| t.key == r.target);
            let f = self.families.iter().find(|f| f.key == r.family);
            let unit = t.map(|t| t.unit.as_str()).unwrap_or("");
            s += &format!(
                "| {} | {} | {} | {} | {} | {} | {:.1} {unit} | {:.1} {unit} |\n",
                t.map(|t| t.label.as_str()).unwrap_or(&r.target),
                f.map(|f| f.label.as_str()).unwrap_or(&r.family),
                f.map(|f| f.dim).unwrap_or(0),
                fmt_lambda(r.lambda),
                fmt_opt(r.val.r2),
                fmt_opt(r.val.within_r2),
                r.val.mean_error,
                r.val.train_mean_error
            );
        }
        let skipped: Vec<String> = self
            .families
            .iter()
            .filter_map(|f| f.skipped.as_ref().map(|w| format!("{} ({w})", f.label)))
            .chain(
                self.targets.iter().filter_map(|t| t.skipped.as_ref().map(|w| format!("{} ({w})", t.label))),
            )
            .collect();
        if !skipped.is_empty() {
            s += &format!("\nNot probed: {}.\n", skipped.join("; "));
        }
        s
    }

    /// Writes the report as JSON to `path`, atomically (a temporary sibling, then a rename).
    pub fn write_json(&self, path: &Path) -> Result<(), ProbeError> {
        let json = serde_json::to_vec_pretty(self)
            .map_err(|e| ProbeError::Io { path: path.to_path_buf(), source: std::io::Error::other(e) })?;
        util::fsio::write_atomic(path, &json)
            .map_err(|source| ProbeError::Io { path: path.to_path_buf(), source })
    }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "–".into())
}

fn fmt_lambda(l: f64) -> String {
    let e = l.log10();
    if (e - e.round()).abs() < 1e-9 { format!("1e{}", e.round() as i64) } else { format!("{l}") }
}

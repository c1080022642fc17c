//! Evaluation: the fixed protocol of docs/design.md §3 for any `models::Forecaster`.
//!
//! For every episode of the split and every t with `t + T̄ < num_frames`, the method runs on the
//! window of the last min(t+1, L) frames (right-padded) and its forecast at the window position of
//! t is scored against frames t+1..t+T̄ (`datasets::window::eval_samples`). The forecasts become
//! `hands::metrics::ForecastSample`s in millimetres (each pose in the ego camera of its own frame),
//! so `eval` and `score` share one metric implementation (pooled means, wrist included in the
//! root-aligned MPJPE, MPJVE's first displacement from the last observation). `eval` adds to the
//! breakdowns of `score` the split by the number of observed frames a hand was out of view
//! ([`EvalReport`]), which needs the observed window and so is not in the forecast file.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use datasets::window::{EvalSample, Window, eval_samples};
use hands::metrics::{ForecastSample, HistoryAccumulator, HistoryBucket, MetricsAccumulator, Scores};
use hands::{NUM_JOINTS, Pose};
use models::{Forecaster, ModelError};

use crate::data::{DataError, SplitData, for_each_batch};
use crate::forecast_file::{
    FileScores, ForecastFileError, format_breakdown, json_line, score_forecasts, write_forecast_file,
};

/// Errors of evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Data loading.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The method failed.
    #[error("{method}")]
    Model {
        /// Method name.
        method: String,
        /// The cause.
        #[source]
        source: ModelError,
    },
    /// A forecast came back with an unexpected size or non-finite values.
    #[error("{method}: {message}")]
    Output {
        /// Method name.
        method: String,
        /// What is wrong.
        message: String,
    },
    /// The split yields no evaluation sample (every episode shorter than T̄ + 1 frames).
    #[error("split `{split}` has no evaluation sample (every episode has at most {horizon} frames)")]
    NoSamples {
        /// The split.
        split: String,
        /// T̄.
        horizon: usize,
    },
    /// Writing the forecast file.
    #[error(transparent)]
    File(#[from] ForecastFileError),
    /// Writing the scores.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// The evaluation samples of a split, in episode order then time order.
pub fn split_samples(data: &SplitData) -> Vec<EvalSample> {
    eval_samples(&data.num_frames(), data.dims.spec)
}

/// Runs `method` on every evaluation sample of `data` (batches of `batch_size` windows built by
/// `workers` threads) and returns the forecasts with their ground truth, in mm.
pub fn forecast_split(
    method: &dyn Forecaster,
    data: &SplitData,
    device: &Device,
    batch_size: usize,
    workers: usize,
) -> Result<Vec<ForecastSample>, EvalError> {
    let spec = data.dims.spec;
    let samples = split_samples(data);
    if samples.is_empty() {
        return Err(EvalError::NoSamples { split: data.split.clone(), horizon: spec.horizon });
    }
    let chunks: Vec<&[EvalSample]> = samples.chunks(batch_size.max(1)).collect();
    let windows: Vec<Vec<Window>> = chunks
        .iter()
        .map(|c| c.iter().map(|s| s.window(data.episodes[s.episode].episode.num_frames(), spec)).collect())
        .collect();
    let mut out = Vec::with_capacity(samples.len());
    let name = method.name().to_string();
    for_each_batch(data, &windows, workers, |i, hb| -> Result<(), EvalError> {
        let batch = hb.to_batch(device);
        let fo = method
            .forward(&batch.inputs, false)
            .map_err(|source| EvalError::Model { method: name.clone(), source })?;
        let [b, l, h, j, c] = fo.pose.dims();
        if b != chunks[i].len() || l != spec.len || h != spec.horizon || j != NUM_JOINTS || c != 3 {
            return Err(EvalError::Output {
                method: name.clone(),
                message: format!(
                    "forecast of shape {:?}, expected [{}, {}, {}, 42, 3]",
                    [b, l, h, j, c],
                    chunks[i].len(),
                    spec.len,
                    spec.horizon
                ),
            });
        }
        let pose: Vec<f32> = fo.pose.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| {
            EvalError::Output { method: name.clone(), message: format!("reading the forecast: {e:?}") }
        })?;
        let prob: Vec<f32> = burn::tensor::activation::sigmoid(fo.validity_logits)
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .map_err(|e| EvalError::Output {
                method: name.clone(),
                message: format!("reading validity: {e:?}"),
            })?;
        for (bi, s) in chunks[i].iter().enumerate() {
            let ep = &data.episodes[s.episode].episode;
            let p = s.position(spec);
            let mut pred = Vec::with_capacity(h);
            let mut pred_valid = Vec::with_capacity(h);
            for k in 0..h {
                let base = ((bi * l + p) * h + k) * NUM_JOINTS;
                let pk: Pose =
                    std::array::from_fn(|jj| std::array::from_fn(|cc| pose[(base + jj) * 3 + cc] * 1000.0));
                if pk.iter().flatten().any(|x| !x.is_finite()) {
                    return Err(EvalError::Output {
                        method: name.clone(),
                        message: format!("non-finite forecast for episode {} t {}", ep.id(), s.t),
                    });
                }
                pred.push(pk);
                pred_valid.push(std::array::from_fn(|jj| prob[base + jj]));
            }
            out.push(ForecastSample {
                episode: ep.id().to_string(),
                t: s.t,
                pred,
                pred_valid: Some(pred_valid),
                gt: (1..=h).map(|k| ep.poses[s.t + k]).collect(),
                gt_valid: (1..=h).map(|k| ep.valid[s.t + k]).collect(),
                last_obs: ep.poses[s.t],
                last_obs_valid: ep.valid[s.t],
            });
        }
        Ok(())
    })?;
    Ok(out)
}

/// Scores forecasts with the fixed metrics (`hands::metrics`); a sample whose horizon is not
/// `horizon` is an error naming it.
pub fn score_samples(horizon: usize, samples: &[ForecastSample]) -> Result<Scores, EvalError> {
    let mut acc = MetricsAccumulator::new(horizon);
    for (i, s) in samples.iter().enumerate() {
        acc.add_sample(s).map_err(|e| EvalError::Output {
            method: format!("sample {i} (episode {} t {})", s.episode, s.t),
            message: e.to_string(),
        })?;
    }
    Ok(acc.finish())
}

/// What `eval` reports: the `score --json` figures of the forecasts and their split by the
/// number of observed frames in which each hand was out of view. Serialises as the `score --json`
/// object with one more key, `by_frames_out_of_view`: `{"0": {"in_view", "out_of_view"}, "1-2":
/// ..., "3-5": ..., "6+": ...}` (the buckets of `hands::metrics::OUT_OF_VIEW_BUCKETS`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// The figures `score` computes from the forecast file.
    #[serde(flatten)]
    pub file: FileScores,
    /// One entry per bucket, in bucket order.
    #[serde(serialize_with = "buckets_by_label")]
    pub by_frames_out_of_view: Vec<HistoryBucket>,
}

fn buckets_by_label<S: serde::Serializer>(b: &[HistoryBucket], s: S) -> Result<S::Ok, S::Error> {
    s.collect_map(b.iter().map(|x| (x.frames, x)))
}

/// Scores forecasts of the evaluation samples of `data` (as [`forecast_split`] returns them) for
/// [`EvalReport`]: the `score` figures, and the history split from each sample's observed window
/// (the last min(t+1, L) frames of its episode, found by episode id and t).
pub fn report_samples(data: &SplitData, samples: &[ForecastSample]) -> Result<EvalReport, EvalError> {
    let spec = data.dims.spec;
    let file = score_forecasts(spec.horizon, samples)?;
    let index: HashMap<&str, usize> =
        data.episodes.iter().enumerate().map(|(i, e)| (e.episode.id(), i)).collect();
    let mut history = HistoryAccumulator::new(spec.horizon);
    for (i, s) in samples.iter().enumerate() {
        let name = || format!("sample {i} (episode {} t {})", s.episode, s.t);
        let &e = index.get(s.episode.as_str()).ok_or_else(|| EvalError::Output {
            method: name(),
            message: format!("no episode {:?} in split `{}`", s.episode, data.split),
        })?;
        let valid = &data.episodes[e].episode.valid;
        if s.t >= valid.len() {
            return Err(EvalError::Output {
                method: name(),
                message: format!("t is past the episode's {} frames", valid.len()),
            });
        }
        let w = EvalSample { episode: e, t: s.t }.window(valid.len(), spec);
        history
            .add_sample(s, &valid[w.start..w.start + w.valid_len])
            .map_err(|e| EvalError::Output { method: name(), message: e.to_string() })?;
    }
    Ok(EvalReport { file, by_frames_out_of_view: history.finish() })
}

/// The `eval --json` line and the content of `<split>.json`: the `score --json` keys in their
/// order, then `by_frames_out_of_view`.
pub fn report_json_line(report: &EvalReport) -> String {
    json_line(report)
}

/// The breakdowns of `score` with one row per history bucket.
pub fn format_report_breakdown(report: &EvalReport) -> String {
    format_breakdown(&report.file.breakdown, &report.by_frames_out_of_view)
}

/// Writes `DIR/<split>.json` ([`report_json_line`]: the `score --json` keys, then
/// `by_frames_out_of_view`) and `DIR/<split>.forecast.json` (the forecast file, `meta` = method,
/// split, run).
pub fn write_eval_files(
    dir: &Path,
    split: &str,
    method: &str,
    horizon: usize,
    samples: &[ForecastSample],
    report: &EvalReport,
    extra_meta: serde_json::Value,
) -> Result<(PathBuf, PathBuf), EvalError> {
    std::fs::create_dir_all(dir).map_err(|source| EvalError::Io { path: dir.to_path_buf(), source })?;
    let mut meta = serde_json::json!({"method": method, "split": split});
    if let (Some(m), serde_json::Value::Object(x)) = (meta.as_object_mut(), extra_meta) {
        m.extend(x);
    }
    let forecast = dir.join(format!("{split}.forecast.json"));
    write_forecast_file(&forecast, horizon, Some(&meta), samples)?;
    let scores_path = dir.join(format!("{split}.json"));
    let text = format!("{}\n", report_json_line(report));
    datasets::fsio::write_atomic(&scores_path, text.as_bytes())
        .map_err(|source| EvalError::Io { path: scores_path.clone(), source })?;
    Ok((scores_path, forecast))
}

fn mm(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
}

/// Several methods in the paper's layout (Table 1: MPJPE ↓, MPJVE ↓ in mm) with absolute and
/// final-step MPJPE, then one per-horizon row per method.
pub fn format_comparison(rows: &[(String, Scores)]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| Method | MPJPE ↓ (mm) | MPJVE ↓ (mm) | abs. MPJPE (mm) | final-step MPJPE (mm) | samples |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|");
    for (name, sc) in rows {
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} | {} | {} |",
            mm(sc.mpjpe_mm),
            mm(sc.mpjve_mm),
            mm(sc.mpjpe_abs_mm),
            mm(sc.final_mm),
            sc.samples
        );
    }
    let h = rows.iter().map(|(_, s)| s.per_horizon_mm.len()).max().unwrap_or(0);
    let _ = writeln!(s);
    let _ = writeln!(s, "Root-aligned MPJPE per horizon step k (mm):");
    let _ = writeln!(s);
    let ks: Vec<String> = (1..=h).map(|k| k.to_string()).collect();
    let _ = writeln!(s, "| Method | {} |", ks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(h));
    for (name, sc) in rows {
        let v: Vec<String> = sc.per_horizon_mm.iter().map(|x| mm(*x)).collect();
        let _ = writeln!(s, "| {name} | {} |", v.join(" | "));
    }
    s
}

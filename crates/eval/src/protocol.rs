//! The fixed evaluation protocol of docs/design.md §3 for any `models::Forecaster`, and the files
//! `eval` writes.
//!
//! For every episode of the split and every t with `t + T̄ < num_frames`, the method runs on the
//! window of the last min(t+1, L) frames (right-padded) and its forecast at the window position of
//! t is scored against frames t+1..t+T̄ (`train::forecast::forecast_split`, the same run the
//! validation of a training run scores). [`evaluate`] runs it and scores the forecasts with
//! [`crate::report::score_split`]; [`write_eval_files`] writes the report and the forecast file.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use datasets::forecast_file::write_forecast_file;
use hands::metrics::ForecastSample;
use models::Forecaster;
use train::data::SplitData;
use train::forecast::forecast_split;

use crate::error::EvalError;
use crate::report::{Report, score_split};

/// A method evaluated on a split: its forecasts of every evaluation sample (in mm, in episode
/// then time order, the samples of the forecast file) and their [`Report`].
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The forecasts with their ground truth.
    pub samples: Vec<ForecastSample>,
    /// Their scores, breakdowns and history split.
    pub report: Report,
}

/// Runs `method` on every evaluation sample of `data` (batches of `batch_size` windows built by
/// `workers` threads) and scores the forecasts.
pub fn evaluate(
    method: &dyn Forecaster,
    data: &SplitData,
    device: &Device,
    batch_size: usize,
    workers: usize,
) -> Result<Evaluation, EvalError> {
    let samples = forecast_split(method, data, device, batch_size, workers)?;
    let report = score_split(data, &samples)?;
    Ok(Evaluation { samples, report })
}

/// Writes `DIR/<split>.json` ([`Report::json_line`]: the `score --json` keys, then
/// `by_frames_out_of_view`) and `DIR/<split>.forecast.json` (the forecast file, `meta` = method,
/// split, then the keys of `extra_meta`), and returns their paths.
pub fn write_eval_files(
    dir: &Path,
    split: &str,
    method: &str,
    horizon: usize,
    samples: &[ForecastSample],
    report: &Report,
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
    let text = format!("{}\n", report.json_line());
    util::fsio::write_atomic(&scores_path, text.as_bytes())
        .map_err(|source| EvalError::Io { path: scores_path.clone(), source })?;
    Ok((scores_path, forecast))
}

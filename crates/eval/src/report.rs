//! Scoring forecasts into a [`Report`]: the figures `score` prints for a forecast file and `eval`
//! for a method on a split (docs/design.md §3, docs/forecast-format.md "Breakdowns").
//!
//! One pass over the samples feeds the accumulators of `hands::metrics`, which define every
//! figure (pooled means, the wrist included in the root-aligned MPJPE, MPJVE's first displacement
//! from the last observation): [`score_forecasts`] for forecasts in memory, [`score_file`] for a
//! forecast file (`score`), [`score_split`] for the forecasts of a split's evaluation samples
//! (`eval`), which adds the split by the number of observed frames a hand was out of view — it
//! needs the observed window, which the forecast file does not hold. The camera-stabilised figures
//! need every sample's `ego_extrinsics` (which `eval` writes; `null` otherwise).

use std::collections::HashMap;
use std::io::Write;

use datasets::forecast_file::{ForecastFile, ForecastFileError};
use datasets::window::EvalSample;
use hands::metrics::{
    Breakdown, BreakdownAccumulator, ForecastSample, HistoryAccumulator, HistoryBucket, MetricsAccumulator,
    MetricsError, Scores, StabilisedAccumulator, StabilisedScores,
};
use serde::{Serialize, Serializer};
use train::data::SplitData;

use crate::error::EvalError;

/// What `score` and `eval` report on a set of forecasts. Each part is what one accumulator of
/// `hands::metrics` gives: the paper's figures ([`Scores`], also what training validation logs and
/// the comparison tables show), the breakdowns computed from the forecast file alone
/// ([`Breakdown`]), the camera-stabilised figures ([`StabilisedScores`]), and the split by frames
/// out of view, which needs the observed window and so only `eval` has.
///
/// Serialises as one flat object: the [`Scores`] keys, then the [`Breakdown`] keys, then the
/// [`StabilisedScores`] keys (the `score --json` object), then — for `eval` only —
/// `by_frames_out_of_view`: `{"0": {"in_view", "out_of_view"}, "1-2": ..., "3-5": ..., "6+": ...}`
/// (the buckets of `hands::metrics::OUT_OF_VIEW_BUCKETS`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The paper's figures and the per-horizon row.
    #[serde(flatten)]
    pub scores: Scores,
    /// Wrist ADE/FDE, in view / out of view, validity precision / recall / F1 (overall, per step,
    /// and of repeating the last validity), the ego visibility groups.
    #[serde(flatten)]
    pub breakdown: Breakdown,
    /// MPJPE, absolute MPJPE and MPJVE in the ego camera of frame t.
    #[serde(flatten)]
    pub stabilised: StabilisedScores,
    /// One entry per bucket of frames out of view, in bucket order; `None` for forecasts scored
    /// without their observed window (`score`).
    #[serde(skip_serializing_if = "Option::is_none", serialize_with = "buckets_by_label")]
    pub by_frames_out_of_view: Option<Vec<HistoryBucket>>,
}

fn buckets_by_label<S: Serializer>(b: &Option<Vec<HistoryBucket>>, s: S) -> Result<S::Ok, S::Error> {
    match b {
        Some(b) => s.collect_map(b.iter().map(|x| (x.frames, x))),
        None => s.serialize_none(),
    }
}

impl Report {
    /// The `score --json` line (and, with the history split, the `eval --json` line and the
    /// content of `eval/<split>.json`): `{"samples", "mpjpe_mm", "mpjve_mm", "mpjpe_abs_mm",
    /// "final_mm", "per_horizon_mm", "wrist_ade_mm", "wrist_fde_mm", "in_view", "out_of_view",
    /// "validity_precision", "validity_recall", "validity_f1", "validity_f1_per_step",
    /// "repeat_last_validity_precision", "repeat_last_validity_recall", "repeat_last_validity_f1",
    /// "repeat_last_validity_f1_per_step", "by_ego_visibility", "stabilised_mpjpe_mm",
    /// "stabilised_mpjpe_abs_mm", "stabilised_mpjve_mm"}` in that order, `{"mpjpe_mm",
    /// "mpjve_mm", "hands"}` inside `in_view` / `out_of_view`, `{"visible", "hidden_hand_in_view",
    /// "hand_out_of_view"}` (each `{"mpjpe_mm", "entries"}`) inside `by_ego_visibility`, then
    /// `by_frames_out_of_view` when present; a space after each `:` and `,`, a figure with nothing
    /// counted `null`.
    pub fn json_line(&self) -> String {
        let mut out = Vec::new();
        let mut ser = serde_json::Serializer::with_formatter(&mut out, Spaced);
        // A plain struct of numbers and strings into memory: serialising cannot fail.
        self.serialize(&mut ser).expect("serialising scores to memory");
        String::from_utf8(out).expect("serde_json writes UTF-8")
    }
}

/// serde_json's compact layout with `": "` and `", "`.
struct Spaced;

impl serde_json::ser::Formatter for Spaced {
    fn begin_array_value<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if first { Ok(()) } else { w.write_all(b", ") }
    }
    fn begin_object_key<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if first { Ok(()) } else { w.write_all(b", ") }
    }
    fn begin_object_value<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        w.write_all(b": ")
    }
}

/// Scores forecasts of `horizon` steps, without the history split: one pass over the samples
/// feeds the three accumulators. A sample of another horizon (or with `ego_extrinsics` of another
/// length) is an error naming its index.
pub fn score_forecasts(horizon: usize, samples: &[ForecastSample]) -> Result<Report, EvalError> {
    let mut acc = MetricsAccumulator::new(horizon);
    let mut breakdown = BreakdownAccumulator::new(horizon);
    let mut stabilised = StabilisedAccumulator::new(horizon);
    for (index, s) in samples.iter().enumerate() {
        let shape = |source| ForecastFileError::Shape { index, source };
        acc.add_sample(s).map_err(shape)?;
        breakdown.add_sample(s).map_err(shape)?;
        stabilised.add_sample(s).map_err(shape)?;
    }
    Ok(Report {
        scores: acc.finish(),
        breakdown: breakdown.finish(),
        stabilised: stabilised.finish(),
        by_frames_out_of_view: None,
    })
}

/// Scores a forecast file (`score`). A file without samples, or a sample whose arrays do not
/// match the horizon (which the reader rejects already), is an error naming `source_name`.
pub fn score_file(file: &ForecastFile, source_name: &str) -> Result<Report, EvalError> {
    if file.samples.is_empty() {
        return Err(EvalError::EmptyFile { source_name: source_name.to_string() });
    }
    score_forecasts(file.horizon, &file.samples).map_err(|e| match e {
        EvalError::File(ForecastFileError::Shape { index, source }) => {
            let message = match source {
                MetricsError::Horizon { got, expected, .. } => {
                    format!("has {got} steps, expected the horizon {expected}")
                }
                MetricsError::Extrinsics { got, expected } => {
                    format!("has {got} transforms, expected {expected} (frame t and the horizon's steps)")
                }
            };
            EvalError::File(ForecastFileError::Sample {
                source_name: source_name.to_string(),
                index,
                episode: file.samples.get(index).map(|s| s.episode.clone()),
                field: source.field().to_string(),
                message,
            })
        }
        other => other,
    })
}

/// Scores the forecasts of the evaluation samples of `data` (as `train::forecast::forecast_split`
/// returns them) with the history split (`eval`): the [`score_forecasts`] figures, and the split
/// by frames out of view from each sample's observed window (the last min(t+1, L) frames of its
/// episode, found by episode id and t).
pub fn score_split(data: &SplitData, samples: &[ForecastSample]) -> Result<Report, EvalError> {
    let spec = data.dims.spec;
    let mut report = score_forecasts(spec.horizon, samples)?;
    let index: HashMap<&str, usize> =
        data.episodes.iter().enumerate().map(|(i, e)| (e.episode.id(), i)).collect();
    let mut history = HistoryAccumulator::new(spec.horizon);
    for (i, s) in samples.iter().enumerate() {
        let name = || format!("sample {i} (episode {} t {})", s.episode, s.t);
        let &e = index.get(s.episode.as_str()).ok_or_else(|| EvalError::Sample {
            sample: name(),
            message: format!("no episode {:?} in split `{}`", s.episode, data.split),
        })?;
        let valid = &data.episodes[e].episode.valid;
        if s.t >= valid.len() {
            return Err(EvalError::Sample {
                sample: name(),
                message: format!("t is past the episode's {} frames", valid.len()),
            });
        }
        let w = EvalSample { episode: e, t: s.t }.window(valid.len(), spec);
        history
            .add_sample(s, &valid[w.start..w.start + w.valid_len])
            .map_err(|e| EvalError::Sample { sample: name(), message: e.to_string() })?;
    }
    report.by_frames_out_of_view = Some(history.finish());
    Ok(report)
}

#[cfg(test)]
mod tests;

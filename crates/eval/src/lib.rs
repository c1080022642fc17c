//! Evaluation of exo2egopose (docs/design.md §3): the fixed protocol, scoring, the reports and their
//! breakdowns, the comparison tables and baseline, the evaluation figures and t-SNE.
//!
//! The path of `exo2egopose eval`: the run's model and split data are loaded by `train`, then
//! [`protocol::evaluate`] runs the method on every evaluation sample
//! (`train::forecast::forecast_split`) and scores the forecasts into a [`report::Report`]
//! ([`report::score_split`], with the accumulators of `hands::metrics`, which define the figures);
//! [`protocol::write_eval_files`] writes the report and the forecast file (the format is
//! `datasets::forecast_file`); [`baseline::constant_pose`] gives the reference curve that
//! [`plot::per_horizon_plot`] draws beside the method's; [`table`] prints the tables.
//! `exo2egopose score` is the same scoring of a forecast file read back ([`report::score_file`]).
//!
//! - [`protocol`] — [`protocol::evaluate`] (forecast a split and score it) and the files of `eval`;
//! - [`report`] — [`report::Report`] and the scoring of forecasts, files and splits, its JSON line;
//! - [`table`] — the Markdown tables of `score`, `eval` and the demo;
//! - [`baseline`] — the constant-pose comparison of `eval`;
//! - [`plot`] — the per-horizon error curve;
//! - [`tsne`] — exact t-SNE for the maps of Fig. 5;
//! - [`probe`] — linear (ridge) probes of the cached features against the wrist positions
//!   (`exo2egopose probe-features`);
//! - [`error`] — [`error::EvalError`].
//!
//! The crate sits above `train` (it needs the run's data and the forecasting on evaluation
//! windows) and below the `exo2egopose` binary; `train` scores its validation with
//! `hands::metrics` directly, so nothing below points up here.

pub mod baseline;
pub mod error;
pub mod plot;
pub mod probe;
pub mod protocol;
pub mod report;
pub mod table;
pub mod tsne;

//! Training infrastructure of exo2egopose (docs/design.md §4 training recipe, §9).
//!
//! What lives here does not depend on a particular model: the experiment config and its merge
//! ([`config`]), the learning-rate schedule ([`schedule`]), seeds and data order ([`seeds`]), data
//! loading ([`data`]), the run directory and its logs ([`rundir`], [`metrics_log`],
//! [`tensorboard`], [`progress`]), checkpoints and bit-exact resume ([`checkpoint`]), the training
//! curves ([`curves`]), loss guards ([`guard`]) and device parsing ([`device`]). The training loop
//! ([`trainer`]) ties a `models::Forecaster` to these pieces; [`forecast`] runs a method on the
//! windows of the evaluation protocol (validation uses it). Scoring, reports, comparison tables,
//! evaluation figures and t-SNE are the `eval` crate, which builds on this one.

pub mod adamw;
pub mod bench;
pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod curves;
pub mod data;
pub mod device;
pub mod forecast;
pub mod guard;
pub mod metrics_log;
pub mod progress;
pub mod rundir;
pub mod schedule;
pub mod seeds;
pub mod tensorboard;
pub mod trainer;

//! Training and evaluation infrastructure of exo2egopose (docs/design.md §3, §4 training recipe, §9).
//!
//! What lives here does not depend on a particular model: the experiment config and its merge
//! ([`config`]), the learning-rate schedule ([`schedule`]), seeds and data order ([`seeds`]), the
//! run directory and its logs ([`rundir`], [`metrics_log`], [`tensorboard`], [`progress`]),
//! checkpoints and bit-exact resume ([`checkpoint`]), the forecast file and scoring
//! ([`forecast_file`]), plots ([`plot`]), t-SNE maps of features ([`tsne`]), loss guards
//! ([`guard`]) and device parsing ([`device`]). The training loop that ties a `models::Forecaster`
//! to these pieces builds on them.

pub mod adamw;
pub mod bench;
pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod data;
pub mod device;
pub mod evaluate;
pub mod forecast;
pub use datasets::forecast_file;
pub mod guard;
pub mod metrics_log;
pub mod plot;
pub mod progress;
pub mod rundir;
pub mod schedule;
pub mod seeds;
pub mod tensorboard;
pub mod trainer;
pub mod tsne;

//! Benchmark data for exo2egopose: the one on-disk episode format (`format`), frames (`image`) and
//! drawing on them (`draw`, `font`) with charts built on that drawing (`chart`), the synthetic
//! ego-exo benchmark (`synth`), the training/evaluation windowing of docs/design.md §3 (`window`)
//! and the forecast file format (`forecast_file`; scoring it is the `eval` crate). No tensor
//! library: everything here builds and tests in seconds. The helpers every crate shares (random
//! numbers, atomic writes, `error_chain`) are in the `util` crate.

pub mod chart;
pub mod draw;
pub mod error;
pub mod font;
pub mod forecast_file;
pub mod format;
pub mod image;
pub mod prepare;
pub mod synth;
pub mod window;

pub use error::{DatasetError, Result};
pub use format::{Alignment, Benchmark, EgoCamera, Episode, EpisodeMeta, ExoCamera, Instruction, Manifest};

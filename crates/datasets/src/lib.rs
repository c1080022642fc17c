//! Benchmark data for exo2egopose: the one on-disk episode format (`format`), frames (`image`) and
//! drawing on them (`draw`, `font`), the synthetic ego-exo benchmark (`synth`), and the
//! training/evaluation windowing of docs/design.md §3 (`window`). No tensor library: everything
//! here builds and tests in seconds.
//!
//! It is also the lowest crate of the workspace, so it holds the helpers every other crate
//! shares: the deterministic random numbers and hashing (`rng`), atomic file writes and SHA-256
//! digests (`fsio`), and the display of an error with its causes ([`error_chain`]).

pub mod draw;
pub mod error;
pub mod font;
pub mod forecast_file;
pub mod format;
pub mod fsio;
pub mod image;
pub mod prepare;
pub mod rng;
pub mod synth;
pub mod window;

pub use error::{DatasetError, Result, error_chain};
pub use format::{Alignment, Benchmark, EgoCamera, Episode, EpisodeMeta, ExoCamera, Instruction, Manifest};

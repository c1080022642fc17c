//! Benchmark data for exo2egopose: the one on-disk episode format (`format`), frames (`image`),
//! the synthetic ego-exo benchmark (`synth`), and the training/evaluation windowing of docs/design.md §3
//! (`window`). No tensor library: everything here builds and tests in seconds.

pub mod draw;
pub mod error;
pub mod format;
pub mod image;
pub mod rng;
pub mod synth;
pub mod window;

pub use error::{DatasetError, Result};
pub use format::{Alignment, Benchmark, EgoCamera, Episode, EpisodeMeta, ExoCamera, Instruction, Manifest};

//! Robot data for the paper's human-to-robot experiment (Table 3, docs/robot.md): CALVIN's
//! on-disk format (`calvin`), the NumPy files it is made of (`npy`), the local protocol a
//! simulator harness uses to ask a policy for actions (`protocol`), and CALVIN's long-horizon
//! score of a set of chains (`score`); the GR-1 student policy (`policy`), the frozen-encoder
//! features it reads (`features`), its training through the project's trainer with an optional
//! Exo2EgoPose teacher (`train`), and the policy served to a harness (`serve`).

pub mod calvin;
pub mod features;
pub mod npy;
pub mod policy;
pub mod protocol;
pub mod score;
pub mod serve;
pub mod train;

pub use datasets::{DatasetError, Result};

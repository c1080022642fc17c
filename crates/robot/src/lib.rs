//! Robot data for the paper's human-to-robot experiment (Table 3, docs/robot.md): CALVIN's
//! on-disk format (`calvin`), the NumPy files it is made of (`npy`), the local protocol a
//! simulator harness uses to ask a policy for actions (`protocol`), and CALVIN's long-horizon
//! score of a set of chains (`score`).

pub mod calvin;
pub mod npy;
pub mod protocol;
pub mod score;

pub use datasets::{DatasetError, Result};

//! Robot data for the paper's human-to-robot experiment (Table 3, docs/robot.md): CALVIN's
//! on-disk format (`calvin`) and the NumPy files it is made of (`npy`).

pub mod calvin;
pub mod npy;

pub use datasets::{DatasetError, Result};

//! The one error type of the data layer: every error names the file, and where it applies the
//! episode, the frame and the field (`util::error_chain` shows it with its causes).

use std::fmt;
use std::path::{Path, PathBuf};

/// An error reading or writing benchmark data.
#[derive(Debug, Clone, thiserror::Error)]
pub struct DatasetError {
    /// The file (or directory) concerned.
    pub file: PathBuf,
    /// The episode id, where known.
    pub episode: Option<String>,
    /// The frame index, where it applies.
    pub frame: Option<usize>,
    /// The field (JSON key, array name), where it applies.
    pub field: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for DatasetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(e) = &self.episode {
            write!(f, ": episode `{e}`")?;
        }
        if let Some(t) = self.frame {
            write!(f, ": frame {t}")?;
        }
        if let Some(k) = &self.field {
            write!(f, ": field `{k}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl DatasetError {
    /// An error about a file as a whole.
    pub fn new(file: impl AsRef<Path>, message: impl Into<String>) -> Self {
        DatasetError {
            file: file.as_ref().to_path_buf(),
            episode: None,
            frame: None,
            field: None,
            message: message.into(),
        }
    }

    /// An I/O error on a file.
    pub fn io(file: impl AsRef<Path>, err: std::io::Error) -> Self {
        Self::new(file, err.to_string())
    }

    /// Names the episode.
    pub fn episode(mut self, id: impl Into<String>) -> Self {
        self.episode = Some(id.into());
        self
    }

    /// Names the frame.
    pub fn frame(mut self, t: usize) -> Self {
        self.frame = Some(t);
        self
    }

    /// Names the field.
    pub fn field(mut self, name: impl Into<String>) -> Self {
        self.field = Some(name.into());
        self
    }
}

/// Result alias of the data layer.
pub type Result<T> = std::result::Result<T, DatasetError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dataset_error_has_no_cause_to_repeat() {
        let d = DatasetError::new("x.json", "bad").field("k");
        assert_eq!(util::error_chain(&d), d.to_string());
    }
}

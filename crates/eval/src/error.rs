//! The errors of evaluation: running the method (`train::forecast`), reading and writing forecast
//! files (`datasets::forecast_file`), scoring, and writing the scores.

use std::path::PathBuf;

use datasets::forecast_file::ForecastFileError;
use train::forecast::ForecastError;

/// Errors of evaluation and scoring.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Running the method on the windows of the split.
    #[error(transparent)]
    Forecast(#[from] ForecastError),
    /// Reading or writing a forecast file, or samples that do not match the horizon.
    #[error(transparent)]
    File(#[from] ForecastFileError),
    /// A forecast file without samples: there is nothing to score.
    #[error("{source_name}: no samples to score (`samples` is empty)")]
    EmptyFile {
        /// The file or input name.
        source_name: String,
    },
    /// A forecast that does not fit the split it is scored against (the history split of
    /// [`crate::report::score_split`]).
    #[error("{sample}: {message}")]
    Sample {
        /// The sample: `sample I (episode E t T)`.
        sample: String,
        /// What is wrong.
        message: String,
    },
    /// Writing the scores.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

//! `metrics.jsonl`: one JSON object per line, appended and flushed line by line, so a killed run
//! keeps every line it logged and any tool (`jq`, pandas) can read the file while training runs.
//!
//! A line is `{"step": N, "epoch": E, "split": "train"|"val", ...named figures}`. On resume the
//! file is rewritten (atomically) from the lines stored in the checkpoint, so lines logged after
//! the checkpoint by the killed run do not appear twice.

use serde_json::{Map, Value};
use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use util::fsio::write_atomic_with;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetricsRecord {
    /// Global optimiser step (number of steps done).
    pub step: u64,
    /// Epoch (0-based) the step belongs to.
    pub epoch: u64,
    /// `train` or the evaluated split.
    pub split: String,
    /// Named figures (`loss`, `loss_pose`, `lr`, `mpjpe_mm`, `samples_per_s`, ...).
    #[serde(flatten)]
    pub values: Map<String, Value>,
}

impl MetricsRecord {
    /// A record with the given figures.
    pub fn new(step: u64, epoch: u64, split: &str, values: &[(&str, f64)]) -> Self {
        let values = values.iter().map(|(k, v)| ((*k).to_string(), finite_json(*v))).collect();
        MetricsRecord { step, epoch, split: split.to_string(), values }
    }

    /// The figure `name` as a number, if present.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.get(name).and_then(Value::as_f64)
    }
}

/// A number as JSON; NaN and ±inf (which JSON cannot hold) become `null`.
fn finite_json(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

/// Appending writer of `metrics.jsonl`.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    file: File,
}

/// Errors of the metrics log.
#[derive(Debug, thiserror::Error)]
pub enum MetricsLogError {
    /// I/O.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: io::Error,
    },
    /// A line that is not a metrics record.
    #[error("{path}: line {line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The parser's message.
        message: String,
    },
}

impl MetricsLog {
    /// Opens `path` for appending (created if missing).
    pub fn open(path: &Path) -> Result<Self, MetricsLogError> {
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| MetricsLogError::Io { path: path.to_path_buf(), source })?;
        Ok(MetricsLog { path: path.to_path_buf(), file })
    }

    /// Replaces the file by exactly `records` (atomically) and opens it for appending: used on
    /// resume with the records of the checkpoint.
    pub fn restart_from(path: &Path, records: &[MetricsRecord]) -> Result<Self, MetricsLogError> {
        let io = |source| MetricsLogError::Io { path: path.to_path_buf(), source };
        write_atomic_with(path, |f| {
            let mut w = io::BufWriter::new(f);
            for r in records {
                serde_json::to_writer(&mut w, r).map_err(io::Error::other)?;
                w.write_all(b"\n")?;
            }
            w.flush()
        })
        .map_err(io)?;
        Self::open(path)
    }

    /// Appends one line and flushes it.
    pub fn append(&mut self, record: &MetricsRecord) -> Result<(), MetricsLogError> {
        let mut line = serde_json::to_vec(record)
            .map_err(|e| MetricsLogError::Io { path: self.path.clone(), source: io::Error::other(e) })?;
        line.push(b'\n');
        // One write call per line: with O_APPEND a line is never interleaved or torn by a reader.
        self.file
            .write_all(&line)
            .and_then(|()| self.file.flush())
            .map_err(|source| MetricsLogError::Io { path: self.path.clone(), source })
    }

    /// The file written to.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Reads every line of a `metrics.jsonl` (an incomplete last line, from a kill mid-write, is
/// ignored and not an error).
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRecord>, MetricsLogError> {
    let io = |source| MetricsLogError::Io { path: path.to_path_buf(), source };
    let f = File::open(path).map_err(io)?;
    let lines: Vec<String> = BufReader::new(f).lines().collect::<Result<_, _>>().map_err(io)?;
    let last = lines.len();
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(r) => out.push(r),
            Err(e) if i + 1 == last && e.is_eof() => {}
            Err(e) => {
                return Err(MetricsLogError::Parse {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message: e.to_string(),
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn append_read_and_restart() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("metrics.jsonl");
        let mut log = MetricsLog::open(&p).expect("open");
        let a = MetricsRecord::new(10, 0, "train", &[("loss", 0.5), ("lr", 1e-4)]);
        let b = MetricsRecord::new(20, 0, "train", &[("loss", f64::NAN)]);
        log.append(&a).expect("append");
        log.append(&b).expect("append");
        let text = std::fs::read_to_string(&p).expect("read");
        assert_eq!(
            text.lines().next(),
            Some(r#"{"step":10,"epoch":0,"split":"train","loss":0.5,"lr":0.0001}"#)
        );
        let back = read_metrics(&p).expect("read");
        assert_eq!(back[0], a);
        assert_eq!(back[1].values["loss"], Value::Null);
        drop(log);
        let mut log = MetricsLog::restart_from(&p, &back[..1]).expect("restart");
        log.append(&MetricsRecord::new(30, 1, "val", &[("mpjpe_mm", 25.0)])).expect("append");
        let back = read_metrics(&p).expect("read");
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].get("mpjpe_mm"), Some(25.0));
    }

    #[test]
    fn a_torn_last_line_is_ignored_but_a_bad_middle_line_is_an_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("metrics.jsonl");
        std::fs::write(&p, "{\"step\":1,\"epoch\":0,\"split\":\"train\"}\n{\"step\":2,\"ep").expect("write");
        assert_eq!(read_metrics(&p).expect("read").len(), 1);
        std::fs::write(&p, "{\"step\":1,\"epoch\":0,\"split\":\"train\"}\nnot json\n{}\n").expect("write");
        let e = read_metrics(&p).expect_err("bad");
        assert!(e.to_string().contains("line 2"), "{e}");
    }
}

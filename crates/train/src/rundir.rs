//! The run directory, the unit of reproducibility (docs/design.md §7):
//!
//! ```text
//! RUN/
//!   config.toml        resolved config (preset → files → --set)
//!   meta.json          git commit, seed, device, versions, dataset manifest hash, command line
//!   metrics.jsonl      one JSON line per logged step / evaluation
//!   tb/                TensorBoard event files
//!   checkpoints/last/  latest checkpoint;  checkpoints/best/  lowest validation MPJPE
//!   eval/              forecast files and scores
//!   plots/             PNG figures
//! ```

use serde::{Deserialize, Serialize};
use std::io;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};
use util::fsio::{sha256_file, write_atomic};

/// Version of burn this crate is built against (pinned in the workspace).
pub const BURN_VERSION: &str = "0.22.1";

/// Errors of the run directory.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// I/O on a path.
    #[error("{path}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        #[source]
        source: io::Error,
    },
    /// A new run was asked for in a directory that already holds one.
    #[error(
        "{path} already holds a run (config.toml exists); resume it with --resume or choose another --run"
    )]
    Exists {
        /// The directory.
        path: PathBuf,
    },
    /// `--resume` of a directory without a run.
    #[error("{path} holds no run to resume (no config.toml)")]
    NotARun {
        /// The directory.
        path: PathBuf,
    },
    /// `meta.json` is unreadable.
    #[error("{path}: {message}")]
    Meta {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io { path: path.to_path_buf(), source }
}

/// Paths of one run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// Opens the paths of `root` without touching the disk.
    pub fn at(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }

    /// Creates a new run directory (and its sub-directories). Refuses a directory that already
    /// holds a `config.toml`, so no run is overwritten.
    pub fn create(root: impl Into<PathBuf>) -> Result<Self, RunDirError> {
        let d = Self::at(root);
        if d.config_path().exists() {
            return Err(RunDirError::Exists { path: d.root });
        }
        d.make_subdirs()?;
        Ok(d)
    }

    /// Opens an existing run to resume it.
    pub fn open_existing(root: impl Into<PathBuf>) -> Result<Self, RunDirError> {
        let d = Self::at(root);
        if !d.config_path().is_file() {
            return Err(RunDirError::NotARun { path: d.root });
        }
        d.make_subdirs()?;
        Ok(d)
    }

    fn make_subdirs(&self) -> Result<(), RunDirError> {
        for p in [self.root.clone(), self.tb_dir(), self.checkpoints_dir(), self.eval_dir(), self.plots_dir()]
        {
            std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        Ok(())
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }
    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    /// `meta.json`.
    pub fn meta_path(&self) -> PathBuf {
        self.root.join("meta.json")
    }
    /// `metrics.jsonl`.
    pub fn metrics_path(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }
    /// `tb/`, the TensorBoard log directory.
    pub fn tb_dir(&self) -> PathBuf {
        self.root.join("tb")
    }
    /// `checkpoints/`.
    pub fn checkpoints_dir(&self) -> PathBuf {
        self.root.join("checkpoints")
    }
    /// `checkpoints/last/`.
    pub fn last_checkpoint(&self) -> PathBuf {
        self.checkpoints_dir().join("last")
    }
    /// `checkpoints/best/`.
    pub fn best_checkpoint(&self) -> PathBuf {
        self.checkpoints_dir().join("best")
    }
    /// `eval/`.
    pub fn eval_dir(&self) -> PathBuf {
        self.root.join("eval")
    }
    /// `plots/`.
    pub fn plots_dir(&self) -> PathBuf {
        self.root.join("plots")
    }

    /// Writes the resolved config (atomically).
    pub fn write_config(&self, toml_text: &str) -> Result<(), RunDirError> {
        let p = self.config_path();
        write_atomic(&p, toml_text.as_bytes()).map_err(io_err(&p))
    }

    /// Reads `config.toml`.
    pub fn read_config(&self) -> Result<String, RunDirError> {
        let p = self.config_path();
        std::fs::read_to_string(&p).map_err(io_err(&p))
    }

    /// Writes `meta.json` (atomically).
    pub fn write_meta(&self, meta: &RunMeta) -> Result<(), RunDirError> {
        let p = self.meta_path();
        let text = serde_json::to_string_pretty(meta)
            .map_err(|e| RunDirError::Meta { path: p.clone(), message: e.to_string() })?;
        write_atomic(&p, format!("{text}\n").as_bytes()).map_err(io_err(&p))
    }

    /// Reads `meta.json`.
    pub fn read_meta(&self) -> Result<RunMeta, RunDirError> {
        let p = self.meta_path();
        let text = std::fs::read_to_string(&p).map_err(io_err(&p))?;
        serde_json::from_str(&text).map_err(|e| RunDirError::Meta { path: p, message: e.to_string() })
    }
}

/// `meta.json`: what produced the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    /// Creation time, UTC, ISO 8601.
    pub created_utc: String,
    /// `git rev-parse HEAD` of the working directory, or `"unknown"`.
    pub git_commit: String,
    /// Whether `git status --porcelain` listed changes (`None` when git is unavailable).
    pub git_dirty: Option<bool>,
    /// The experiment seed.
    pub seed: u64,
    /// The device string (`cpu`, `cuda:0`, ...).
    pub device: String,
    /// Versions: `exo2egopose`, `burn`.
    pub versions: std::collections::BTreeMap<String, String>,
    /// SHA-256 (hex) of the benchmark's `manifest.json`, `None` when there is none.
    pub dataset_manifest_sha256: Option<String>,
    /// The benchmark directory.
    pub benchmark: String,
    /// The command line.
    pub command: Vec<String>,
    /// Times the run was resumed, with when (UTC) and from which step.
    #[serde(default)]
    pub resumes: Vec<ResumeEntry>,
}

/// One resume of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResumeEntry {
    /// When, UTC.
    pub at_utc: String,
    /// The global step the run continued from.
    pub from_step: u64,
    /// The git commit of the resuming binary.
    pub git_commit: String,
}

impl RunMeta {
    /// Collects the metadata of a new run now.
    pub fn collect(seed: u64, device: &str, benchmark: &Path) -> Self {
        let mut versions = std::collections::BTreeMap::new();
        versions.insert("exo2egopose".to_string(), env!("CARGO_PKG_VERSION").to_string());
        versions.insert("burn".to_string(), BURN_VERSION.to_string());
        RunMeta {
            created_utc: utc_now(),
            git_commit: git_commit(),
            git_dirty: git_dirty(),
            seed,
            device: device.to_string(),
            versions,
            dataset_manifest_sha256: sha256_file(&benchmark.join("manifest.json")).ok(),
            benchmark: benchmark.display().to_string(),
            command: std::env::args().collect(),
            resumes: Vec::new(),
        }
    }
}

fn git(args: &[&str]) -> Option<String> {
    let out =
        std::process::Command::new("git").args(args).stderr(std::process::Stdio::null()).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// `git rev-parse HEAD` in the current directory, or `"unknown"`.
pub fn git_commit() -> String {
    git(&["rev-parse", "HEAD"]).filter(|s| !s.is_empty()).unwrap_or_else(|| "unknown".to_string())
}

fn git_dirty() -> Option<bool> {
    git(&["status", "--porcelain", "--untracked-files=no"]).map(|s| !s.is_empty())
}

/// The current time as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now() -> String {
    let secs = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    utc_from_unix(secs)
}

/// Unix seconds as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian, days-from-civil inverse).
pub fn utc_from_unix(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn create_refuses_an_existing_run_and_resume_needs_one() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("run");
        assert!(matches!(RunDir::open_existing(&root), Err(RunDirError::NotARun { .. })));
        let d = RunDir::create(&root).expect("create");
        assert!(d.tb_dir().is_dir() && d.checkpoints_dir().is_dir() && d.eval_dir().is_dir());
        d.write_config("seed = 1\n").expect("config");
        assert!(matches!(RunDir::create(&root), Err(RunDirError::Exists { .. })));
        let again = RunDir::open_existing(&root).expect("open");
        assert_eq!(again.read_config().expect("read"), "seed = 1\n");
    }

    #[test]
    fn meta_round_trips_and_hashes_the_manifest() {
        let dir = tempfile::tempdir().expect("tempdir");
        let bench = dir.path().join("bench");
        std::fs::create_dir(&bench).expect("mkdir");
        std::fs::write(bench.join("manifest.json"), b"abc").expect("write");
        let d = RunDir::create(dir.path().join("run")).expect("create");
        let m = RunMeta::collect(9, "cpu", &bench);
        // SHA-256("abc"), FIPS 180-2 test vector.
        assert_eq!(
            m.dataset_manifest_sha256.as_deref(),
            Some("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
        );
        assert_eq!(m.versions["burn"], BURN_VERSION);
        assert!(!m.git_commit.is_empty());
        d.write_meta(&m).expect("write");
        assert_eq!(d.read_meta().expect("read"), m);
        let none = RunMeta::collect(9, "cpu", &dir.path().join("missing"));
        assert_eq!(none.dataset_manifest_sha256, None);
    }

    #[test]
    fn utc_formatting() {
        assert_eq!(utc_from_unix(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_from_unix(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_from_unix(1_798_761_599), "2026-12-31T23:59:59Z");
    }
}

//! `prepare`: the readers of the real benchmarks (AssemblyHands with Assembly101's actions,
//! Ego-Exo4D, EgoMe-pose) and the one writer they share.
//!
//! A reader turns a dataset's own files into [`Draft`] episodes — poses already in the ego camera
//! of each frame, millimetres, the protocol's joint order; instructions on the episode's frames;
//! frame sources for the ego camera and one exo view — and counts what its filters dropped in a
//! [`Report`]. [`write_benchmark`] (all drafts at once) or [`BenchmarkWriter`] (one draft at a
//! time, as the AssemblyHands and Ego-Exo4D readers' `read_into` hand them over, so that memory
//! holds a sequence or a take rather than the dataset) then writes the episode format
//! (docs/episode-format.md):
//!
//! - each episode is built in a temporary directory and renamed into place, with a record of its
//!   input fingerprint and output checksums (`episodes/<id>/.prepared.json`); an episode whose
//!   record matches its input is not written again, so a rerun is a no-op and an interrupted run
//!   resumes;
//! - `--shard K/N` writes only the episodes whose id hashes to shard K, plus
//!   `shards/K-of-N.json`; [`merge_shards`] checks that every shard is there and every listed
//!   file has its recorded checksum, then writes the manifest — so several machines can prepare
//!   one benchmark directory;
//! - the manifest (`manifest.json`), `prepare-report.json` (expected vs found per split, what each
//!   filter dropped and why) and `checksums.json` (SHA-256 of every file of every episode) are
//!   written last, each atomically, and only when their content changed.

pub mod assemblyhands;
pub mod csv;
pub mod egoexo4d;
pub mod egome;
pub mod frames;
pub mod json;

use crate::error::{DatasetError, Result};
use crate::format::{
    Alignment, EgoCamera, EpisodeArrays, EpisodeEntry, EpisodeMeta, ExoCamera, Instruction, make_manifest,
    projected_visibility, write_episode, write_manifest,
};
use frames::{FrameSrc, write_frames};
use hands::{Intrinsics, NUM_JOINTS, Pose, Rigid, Validity};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use util::fsio::{remove_temp_entries, replace_dir, sha256_file, sha256_hex, temp_sibling, write_atomic};
use util::rng::fnv1a;

/// One exo view of a draft episode.
#[derive(Debug, Clone)]
pub struct ExoDraft {
    /// View name (the dataset's camera id).
    pub name: String,
    /// The view's frames.
    pub frames: Vec<FrameSrc>,
    /// The view's image size (width, height), checked on every frame; `(0, 0)` when the source does
    /// not state it (every frame must then have the first frame's size).
    pub size: (u32, u32),
    /// Intrinsics, where known.
    pub intrinsics: Option<Intrinsics>,
    /// World→camera extrinsic (mm), where known and static.
    pub extrinsic: Option<[[f64; 4]; 3]>,
    /// Ego→exo time alignment.
    pub alignment: Alignment,
}

/// One episode as a reader produced it, before anything is written.
#[derive(Debug, Clone)]
pub struct Draft {
    /// Episode id (a plain directory name, unique in the benchmark).
    pub id: String,
    /// Split (`train`, `val`, `test`).
    pub split: String,
    /// Ego intrinsics; their width and height are checked on every ego frame.
    pub intrinsics: Intrinsics,
    /// Per-frame poses (mm, ego camera of the frame, protocol order); invalid joints are ignored.
    pub poses: Vec<Pose>,
    /// Per-frame validity.
    pub valid: Vec<Validity>,
    /// Per-frame world→ego-camera transforms (mm).
    pub extrinsics: Vec<Rigid>,
    /// One source per ego frame.
    pub ego_frames: Vec<FrameSrc>,
    /// Exo views.
    pub exo: Vec<ExoDraft>,
    /// Instructions on the episode's frames.
    pub instructions: Vec<Instruction>,
}

impl Draft {
    /// Number of ego frames.
    pub fn num_frames(&self) -> usize {
        self.poses.len()
    }

    fn check(&self) -> std::result::Result<(), String> {
        let n = self.poses.len();
        if n == 0 {
            return Err("no frames".into());
        }
        for (what, len) in [
            ("validity", self.valid.len()),
            ("extrinsics", self.extrinsics.len()),
            ("ego frames", self.ego_frames.len()),
        ] {
            if len != n {
                return Err(format!("{len} {what} for {n} poses"));
            }
        }
        for (t, (p, v)) in self.poses.iter().zip(&self.valid).enumerate() {
            if (0..NUM_JOINTS).any(|j| v[j] && p[j].iter().any(|x| !x.is_finite())) {
                return Err(format!("frame {t}: a valid joint has a non-finite coordinate"));
            }
        }
        Ok(())
    }

    /// A digest of everything the written episode depends on: a rerun with the same digest is
    /// skipped. Frame files enter by path, size and modification time (not content, so checking
    /// millions of frames stays cheap).
    fn fingerprint(&self) -> String {
        // Per-frame arrays as raw bytes (formatting millions of numbers would dominate a rerun).
        let mut arrays: Vec<u8> = Vec::with_capacity(self.poses.len() * NUM_JOINTS * 13);
        for (p, v) in self.poses.iter().zip(&self.valid) {
            for j in 0..NUM_JOINTS {
                arrays.push(v[j] as u8);
                let c = if v[j] { p[j] } else { [0.0; 3] };
                c.iter().for_each(|x| arrays.extend_from_slice(&x.to_le_bytes()));
            }
        }
        for e in &self.extrinsics {
            e.to_3x4().iter().flatten().for_each(|x| arrays.extend_from_slice(&x.to_le_bytes()));
        }
        let mut h: Vec<u8> = Vec::new();
        let mut put = |s: &str| {
            h.extend_from_slice(&(s.len() as u64).to_le_bytes());
            h.extend_from_slice(s.as_bytes());
        };
        put(&self.id);
        put(&self.split);
        put(&format!("{:?}", self.intrinsics));
        let stamp = |f: &FrameSrc| {
            let meta = std::fs::metadata(f.path()).ok();
            let stamp = meta.as_ref().map(|m| {
                let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok());
                (m.len(), t.map(|d| d.as_nanos()))
            });
            format!("{f:?}{stamp:?}")
        };
        for f in &self.ego_frames {
            put(&stamp(f));
        }
        for x in &self.exo {
            for f in &x.frames {
                put(&stamp(f));
            }
            put(&format!("{}{:?}{:?}{:?}{:?}", x.name, x.size, x.intrinsics, x.extrinsic, x.alignment));
        }
        for i in &self.instructions {
            put(&format!("{}:{}:{}", i.start, i.end, i.text));
        }
        h.extend_from_slice(&arrays);
        sha256_hex(&h)
    }
}

/// What a reader hands to [`write_benchmark`].
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The benchmark name written into the manifest (`assemblyhands`, `egoexo4d`, `egome`).
    pub benchmark: String,
    /// The episodes' frame rate.
    pub fps: f64,
    /// Every candidate episode that passed the filters, all splits, in a deterministic order.
    pub drafts: Vec<Draft>,
    /// Expected counts per split and what the filters dropped.
    pub report: Report,
    /// Provenance for the manifest: the reader, its options and its input files.
    pub source: serde_json::Value,
}

/// What a streaming reader returns once it has handed every draft to its sink: a [`Prepared`]
/// without the drafts.
#[derive(Debug, Clone)]
pub struct ReadSummary {
    /// The benchmark name written into the manifest.
    pub benchmark: String,
    /// The episodes' frame rate.
    pub fps: f64,
    /// Expected counts per split and what the filters dropped.
    pub report: Report,
    /// Provenance for the manifest.
    pub source: serde_json::Value,
}

impl Prepared {
    /// Runs a streaming reader (`read_into`) and keeps every draft it hands over, in the order
    /// it hands them.
    pub fn collect(
        read_into: impl FnOnce(&mut dyn FnMut(Draft) -> Result<()>) -> Result<ReadSummary>,
    ) -> Result<Prepared> {
        let mut drafts = Vec::new();
        let s = read_into(&mut |d| {
            drafts.push(d);
            Ok(())
        })?;
        Ok(Prepared { benchmark: s.benchmark, fps: s.fps, drafts, report: s.report, source: s.source })
    }
}

/// Counts of one split: candidate episodes the source lists and episodes written.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SplitCounts {
    /// Candidate episodes before the filters.
    pub expected: usize,
    /// Episodes kept.
    pub found: usize,
    /// Ego frames of the kept episodes.
    pub frames: usize,
}

/// What a `prepare` run read, kept and dropped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The benchmark name.
    pub benchmark: String,
    /// Per split: expected vs found.
    pub splits: BTreeMap<String, SplitCounts>,
    /// Why candidates were dropped (reason → episodes). Reasons are sentences.
    pub dropped: BTreeMap<String, usize>,
    /// Other counts of the readers (frames with a hand filtered out, held frames, …).
    pub counts: BTreeMap<String, u64>,
}

impl Report {
    /// A new report for `benchmark`.
    pub fn new(benchmark: &str) -> Self {
        Report { benchmark: benchmark.into(), ..Default::default() }
    }

    /// Counts a candidate episode of `split`.
    pub fn expect(&mut self, split: &str) {
        self.splits.entry(split.into()).or_default().expected += 1;
    }

    /// Counts a dropped candidate.
    pub fn drop(&mut self, reason: impl Into<String>) {
        *self.dropped.entry(reason.into()).or_default() += 1;
    }

    /// Adds `n` to a named count.
    pub fn count(&mut self, key: impl Into<String>, n: u64) {
        *self.counts.entry(key.into()).or_default() += n;
    }

    /// The report as lines for the terminal.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![format!("{:<8} {:>10} {:>10} {:>10}", "split", "expected", "found", "frames")];
        for (s, c) in &self.splits {
            out.push(format!("{s:<8} {:>10} {:>10} {:>10}", c.expected, c.found, c.frames));
        }
        for (why, n) in &self.dropped {
            out.push(format!("dropped {n:>6}: {why}"));
        }
        for (what, n) in &self.counts {
            out.push(format!("{what}: {n}"));
        }
        out
    }
}

/// `--shard K/N`: this run writes the episodes whose id hashes to shard K of N (1-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K, 1-based.
    pub index: usize,
    /// N.
    pub count: usize,
}

impl Shard {
    /// The whole dataset.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// Whether episode `id` belongs to this shard.
    pub fn owns(&self, id: &str) -> bool {
        (fnv1a(id.as_bytes()) % self.count as u64) as usize == self.index - 1
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (k, n) = s.split_once('/').ok_or_else(|| format!("`{s}` is not K/N"))?;
        let k: usize = k.trim().parse().map_err(|_| format!("`{k}` is not a number"))?;
        let n: usize = n.trim().parse().map_err(|_| format!("`{n}` is not a number"))?;
        if n == 0 || k == 0 || k > n {
            return Err(format!("shard {k}/{n}: need 1 ≤ K ≤ N"));
        }
        Ok(Shard { index: k, count: n })
    }
}

/// File names a `prepare` run writes at the top of the benchmark directory.
pub const REPORT_FILE: &str = "prepare-report.json";
/// SHA-256 of every file of every episode.
pub const CHECKSUMS_FILE: &str = "checksums.json";
/// Per-episode record of a written episode.
pub const RECORD_FILE: &str = ".prepared.json";
/// Directory of shard results.
pub const SHARDS_DIR: &str = "shards";

/// What [`write_benchmark`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// Episodes written by this run.
    pub written: usize,
    /// Episodes already up to date (skipped).
    pub unchanged: usize,
    /// Whether the manifest was written (false for a shard, or when it was already current).
    pub manifest_written: bool,
    /// The report, with the found counts (a shard's counts only its own episodes).
    pub report: Report,
}

/// The record kept next to a written episode and in shard files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct EpisodeRecord {
    fingerprint: String,
    split: String,
    num_frames: usize,
    /// Relative path (inside the episode directory) → SHA-256.
    files: BTreeMap<String, String>,
}

/// A shard's result file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ShardFile {
    benchmark: String,
    fps: f64,
    shard: usize,
    of: usize,
    source: serde_json::Value,
    report: Report,
    episodes: BTreeMap<String, EpisodeRecord>,
}

/// Options of [`write_benchmark`] and [`BenchmarkWriter`].
pub struct WriteOptions<'a> {
    /// The part of the dataset this run writes.
    pub shard: Shard,
    /// Worker threads writing episodes.
    pub workers: usize,
    /// Called after each episode with the episodes done and, where known, the total
    /// ([`write_benchmark`] knows it; a streaming reader does not).
    pub progress: &'a (dyn Fn(usize, Option<usize>) + Sync),
}

/// Writes the drafts as a benchmark directory `out` (see the module docs): a
/// [`BenchmarkWriter`] that is handed every draft at once.
pub fn write_benchmark(
    out: &Path,
    benchmark: &str,
    fps: f64,
    drafts: Vec<Draft>,
    report: Report,
    source: serde_json::Value,
    opts: &WriteOptions,
) -> Result<Written> {
    // Every draft is checked before the first is written.
    let mut seen = std::collections::BTreeSet::new();
    for d in &drafts {
        check_draft(out, d, &mut seen)?;
    }
    let mut w = BenchmarkWriter::new(out, benchmark, fps, opts)?;
    w.total = Some(drafts.iter().filter(|d| opts.shard.owns(&d.id)).count());
    for d in drafts {
        w.enqueue(d)?;
    }
    w.finish(report, source)
}

/// An episode id must be a plain directory name, unique in the benchmark, and the draft
/// consistent.
fn check_draft(out: &Path, d: &Draft, seen: &mut std::collections::BTreeSet<String>) -> Result<()> {
    if d.id.is_empty() || d.id.contains(['/', '\\']) || d.id.starts_with('.') {
        return Err(DatasetError::new(out, format!("episode id `{}` is not a plain directory name", d.id)));
    }
    if !seen.insert(d.id.clone()) {
        return Err(DatasetError::new(out, format!("two episodes have the id `{}`", d.id)).episode(&d.id));
    }
    d.check().map_err(|m| DatasetError::new(out, m).episode(&d.id))
}

/// The writer of a benchmark directory that takes the drafts one at a time, as a streaming reader
/// produces them: each is checked when it arrives, at most `2 · workers` wait to be written (by
/// `workers` threads at once), and [`finish`](Self::finish) writes the manifest, the report and
/// the checksums. Memory stays bounded by a few episodes whatever the dataset's size.
pub struct BenchmarkWriter<'a> {
    out: PathBuf,
    benchmark: String,
    fps: f64,
    opts: &'a WriteOptions<'a>,
    seen: std::collections::BTreeSet<String>,
    queue: Vec<Draft>,
    records: BTreeMap<String, EpisodeRecord>,
    written: usize,
    done: usize,
    total: Option<usize>,
}

impl<'a> BenchmarkWriter<'a> {
    /// Opens `out` (created if needed; temporary entries of an interrupted run are removed).
    pub fn new(out: &Path, benchmark: &str, fps: f64, opts: &'a WriteOptions<'a>) -> Result<Self> {
        std::fs::create_dir_all(out.join("episodes")).map_err(|e| DatasetError::io(out, e))?;
        remove_temp_entries(out).map_err(|e| DatasetError::io(out, e))?;
        Ok(BenchmarkWriter {
            out: out.to_path_buf(),
            benchmark: benchmark.into(),
            fps,
            opts,
            seen: Default::default(),
            queue: Vec::new(),
            records: BTreeMap::new(),
            written: 0,
            done: 0,
            total: None,
        })
    }

    /// Takes one draft: checks it and queues it if this run's shard owns it, writing the queue
    /// when it is full.
    pub fn put(&mut self, d: Draft) -> Result<()> {
        check_draft(&self.out, &d, &mut self.seen)?;
        self.enqueue(d)
    }

    /// Queues a checked draft if this run's shard owns it, writing the queue when it is full.
    fn enqueue(&mut self, d: Draft) -> Result<()> {
        if self.opts.shard.owns(&d.id) {
            self.queue.push(d);
            if self.queue.len() >= 2 * self.opts.workers.max(1) {
                self.flush()?;
            }
        }
        Ok(())
    }

    /// Writes the queued drafts, `workers` at a time.
    fn flush(&mut self) -> Result<()> {
        let queue = std::mem::take(&mut self.queue);
        let next = std::sync::atomic::AtomicUsize::new(0);
        let done = std::sync::atomic::AtomicUsize::new(self.done);
        let (out, fps, total, progress) = (self.out.as_path(), self.fps, self.total, self.opts.progress);
        let workers = self.opts.workers.clamp(1, queue.len().max(1));
        let results: Vec<Result<Vec<(String, EpisodeRecord, bool)>>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    s.spawn(|| {
                        let mut got = Vec::new();
                        loop {
                            let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                            let Some(d) = queue.get(i) else { return Ok(got) };
                            let (rec, wrote) = write_one(out, fps, d)?;
                            got.push((d.id.clone(), rec, wrote));
                            let k = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                            progress(k, total);
                        }
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|_| Err(DatasetError::new(out, "a writer thread panicked"))))
                .collect()
        });
        self.done = done.into_inner();
        for r in results {
            for (id, rec, wrote) in r? {
                self.written += wrote as usize;
                self.records.insert(id, rec);
            }
        }
        Ok(())
    }

    /// Writes what is queued, then the manifest, the report and the checksums (or, for a shard,
    /// its shard file); removes episodes of an earlier run that this input no longer produces.
    pub fn finish(mut self, mut report: Report, source: serde_json::Value) -> Result<Written> {
        self.flush()?;
        let (out, opts, written) = (self.out.as_path(), self.opts, self.written);
        let unchanged = self.records.len() - written;
        if opts.shard.count > 1 {
            count_found(&mut report, &self.records);
            let file = ShardFile {
                benchmark: self.benchmark.clone(),
                fps: self.fps,
                shard: opts.shard.index,
                of: opts.shard.count,
                source,
                report: report.clone(),
                episodes: std::mem::take(&mut self.records),
            };
            let dir = out.join(SHARDS_DIR);
            std::fs::create_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
            let path = dir.join(format!("{}-of-{}.json", opts.shard.index, opts.shard.count));
            write_json_if_changed(&path, &file)?;
            return Ok(Written { written, unchanged, manifest_written: false, report });
        }
        // Episodes of an earlier run that this input no longer produces are left out of the
        // manifest and removed, so the directory always matches its manifest.
        remove_stale(out, &self.records)?;
        let manifest_written = finish(out, &self.benchmark, self.fps, &self.records, &mut report, source)?;
        Ok(Written { written, unchanged, manifest_written, report })
    }
}

fn remove_stale(out: &Path, keep: &BTreeMap<String, EpisodeRecord>) -> Result<()> {
    let dir = out.join("episodes");
    for entry in std::fs::read_dir(&dir).map_err(|e| DatasetError::io(&dir, e))? {
        let entry = entry.map_err(|e| DatasetError::io(&dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        // Only directories this writer made (they carry a record) are ever removed.
        if !keep.contains_key(&name) && path.join(RECORD_FILE).is_file() {
            std::fs::remove_dir_all(&path).map_err(|e| DatasetError::io(&path, e))?;
        }
    }
    Ok(())
}

/// Writes the manifest, the report and the checksums; returns whether the manifest changed.
fn finish(
    out: &Path,
    benchmark: &str,
    fps: f64,
    records: &BTreeMap<String, EpisodeRecord>,
    report: &mut Report,
    source: serde_json::Value,
) -> Result<bool> {
    count_found(report, records);
    // Episodes in id order, as a merge of shards lists them.
    let entries = records
        .iter()
        .map(|(id, r)| EpisodeEntry { id: id.clone(), split: r.split.clone(), num_frames: r.num_frames })
        .collect();
    let manifest = make_manifest(benchmark, fps, entries, source);
    let path = out.join(crate::format::MANIFEST_FILE);
    let new = serde_json::to_vec_pretty(&manifest).map_err(|e| DatasetError::new(&path, e.to_string()))?;
    let changed = std::fs::read(&path).ok().as_deref() != Some(new.as_slice());
    if changed {
        write_manifest(out, &manifest)?;
    }
    write_json_if_changed(&out.join(REPORT_FILE), report)?;
    let sums: BTreeMap<&String, &BTreeMap<String, String>> =
        records.iter().map(|(k, r)| (k, &r.files)).collect();
    write_json_if_changed(&out.join(CHECKSUMS_FILE), &sums)?;
    Ok(changed)
}

/// Sets the found counts of `report` from the written episodes.
fn count_found(report: &mut Report, records: &BTreeMap<String, EpisodeRecord>) {
    for c in report.splits.values_mut() {
        c.found = 0;
        c.frames = 0;
    }
    for r in records.values() {
        let c = report.splits.entry(r.split.clone()).or_default();
        c.found += 1;
        c.frames += r.num_frames;
    }
}

fn write_json_if_changed<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| DatasetError::new(path, e.to_string()))?;
    bytes.push(b'\n');
    if std::fs::read(path).ok().as_deref() == Some(bytes.as_slice()) {
        return Ok(());
    }
    write_atomic(path, &bytes).map_err(|e| DatasetError::io(path, e))
}

/// Writes one episode unless its record says it is current; returns its record and whether it
/// was written.
fn write_one(out: &Path, fps: f64, d: &Draft) -> Result<(EpisodeRecord, bool)> {
    let target = out.join("episodes").join(&d.id);
    let fingerprint = d.fingerprint();
    let record_path = target.join(RECORD_FILE);
    if let Ok(bytes) = std::fs::read(&record_path)
        && let Ok(rec) = serde_json::from_slice::<EpisodeRecord>(&bytes)
        && rec.fingerprint == fingerprint
        && rec.split == d.split
    {
        return Ok((rec, false));
    }
    let staged = temp_sibling(&target);
    let result = (|| {
        std::fs::create_dir_all(&staged).map_err(|e| DatasetError::io(&staged, e))?;
        let size = (d.intrinsics.width, d.intrinsics.height);
        let (ext, _) = write_frames(&d.ego_frames, size, &staged, "ego", &d.id, "ego.frames")?;
        let mut exo = Vec::new();
        for (v, x) in d.exo.iter().enumerate() {
            let sub = format!("exo{v}");
            let (xext, _) =
                write_frames(&x.frames, x.size, &staged, &sub, &d.id, &format!("exo[{v}].frames"))?;
            exo.push(ExoCamera {
                name: x.name.clone(),
                frames: sub,
                ext: xext,
                num_frames: x.frames.len(),
                intrinsics: x.intrinsics,
                extrinsic: x.extrinsic,
                alignment: x.alignment,
            });
        }
        let meta = EpisodeMeta {
            id: d.id.clone(),
            fps,
            num_frames: d.num_frames(),
            ego: EgoCamera { frames: "ego".into(), ext, intrinsics: d.intrinsics },
            exo,
            instructions: d.instructions.clone(),
        };
        let ego_visible: Vec<Validity> =
            d.poses.iter().zip(&d.valid).map(|(p, v)| projected_visibility(p, v, &d.intrinsics)).collect();
        let arrays = EpisodeArrays {
            poses: &d.poses,
            valid: &d.valid,
            ego_visible: Some(&ego_visible),
            ego_extrinsics: &d.extrinsics,
        };
        write_episode(&staged, &meta, arrays)?;
        // The written episode must read back (the same checks `train` and `eval` make).
        crate::format::read_episode(&staged).map_err(|e| {
            let file = e.file.strip_prefix(&staged).map(|rel| target.join(rel)).unwrap_or(e.file.clone());
            DatasetError { file, ..e }
        })?;
        let files = checksums(&staged)?;
        let rec = EpisodeRecord { fingerprint, split: d.split.clone(), num_frames: d.num_frames(), files };
        let bytes = serde_json::to_vec_pretty(&rec).map_err(|e| DatasetError::new(&staged, e.to_string()))?;
        write_atomic(&staged.join(RECORD_FILE), &bytes).map_err(|e| DatasetError::io(&staged, e))?;
        replace_dir(&staged, &target).map_err(|e| DatasetError::io(&target, e))?;
        Ok(rec)
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staged);
    }
    result.map(|r| (r, true))
}

/// SHA-256 of every file below `dir` except the record, by relative path.
fn checksums(dir: &Path) -> Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        let here = dir.join(&rel);
        for entry in std::fs::read_dir(&here).map_err(|e| DatasetError::io(&here, e))? {
            let entry = entry.map_err(|e| DatasetError::io(&here, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let r = rel.join(&name);
            if entry.path().is_dir() {
                stack.push(r);
            } else if name != RECORD_FILE {
                let sum = sha256_file(&entry.path()).map_err(|e| DatasetError::io(entry.path(), e))?;
                out.insert(r.to_string_lossy().replace('\\', "/"), sum);
            }
        }
    }
    Ok(out)
}

/// Merges the shard files of `out/shards/` into one benchmark: every shard 1..N of one run must be
/// present, and every file each shard lists must be in place with its recorded checksum.
pub fn merge_shards(out: &Path) -> Result<Report> {
    let dir = out.join(SHARDS_DIR);
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&dir).map_err(|e| DatasetError::io(&dir, e))? {
        let p = entry.map_err(|e| DatasetError::io(&dir, e))?.path();
        if p.extension().is_some_and(|e| e == "json") {
            let shard: ShardFile = json::read_json(&p)?;
            files.push((p, shard));
        }
    }
    let Some((first_path, first)) = files.first() else {
        return Err(DatasetError::new(&dir, "no shard files to merge"));
    };
    let n = first.of;
    let mut have = vec![false; n];
    for (p, s) in &files {
        if s.of != n || s.benchmark != first.benchmark || s.fps != first.fps || s.source != first.source {
            return Err(DatasetError::new(
                p,
                format!(
                    "belongs to another run than {} (benchmark, fps, options or shard count differ)",
                    first_path.display()
                ),
            ));
        }
        if s.shard == 0 || s.shard > n || have[s.shard - 1] {
            return Err(DatasetError::new(
                p,
                format!("shard {} of {n} is out of range or repeated", s.shard),
            )
            .field("shard"));
        }
        have[s.shard - 1] = true;
    }
    if let Some(k) = have.iter().position(|h| !h) {
        return Err(DatasetError::new(
            &dir,
            format!("shard {}-of-{n}.json is missing; run `--shard {}/{n}` first", k + 1, k + 1),
        ));
    }
    let mut records = BTreeMap::new();
    let mut report = first.report.clone();
    report.counts.clear();
    report.dropped.clear();
    for (_, s) in &files {
        for (k, v) in &s.report.counts {
            *report.counts.entry(k.clone()).or_default() += v;
        }
        for (k, v) in &s.report.dropped {
            *report.dropped.entry(k.clone()).or_default() += v;
        }
        for (id, rec) in &s.episodes {
            let ep = out.join("episodes").join(id);
            for (rel, sum) in &rec.files {
                let p = ep.join(rel);
                let got = sha256_file(&p).map_err(|e| DatasetError::io(&p, e).episode(id))?;
                if &got != sum {
                    return Err(DatasetError::new(&p, "checksum differs from the shard's record").episode(id));
                }
            }
            records.insert(id.clone(), rec.clone());
        }
    }
    // Every shard reads the whole source, so each one's expected counts are the full ones.
    finish(out, &first.benchmark, first.fps, &records, &mut report, first.source.clone())?;
    Ok(report)
}

/// Splits `ids` (sorted for determinism) into two halves with a seeded shuffle: the paper's "a
/// random 50 % of val is the test set". Returns (kept in the first split, moved to the second).
pub fn seeded_half(ids: &[String], seed: u64) -> (Vec<String>, Vec<String>) {
    let mut v: Vec<String> = ids.to_vec();
    v.sort();
    let mut rng = util::rng::SplitMix64::substream(seed, 0x7e57);
    for i in (1..v.len()).rev() {
        let j = rng.below(i + 1);
        v.swap(i, j);
    }
    let second: Vec<String> = v.split_off(v.len() / 2);
    (v, second)
}

/// Frame indices of a `src_fps` timeline that sample `[first, last]` at `fps`: `first`,
/// `first + step`, …, with `step = src_fps / fps` (which must be a whole number ≥ 1).
pub fn resample(
    first: usize,
    last: usize,
    src_fps: f64,
    fps: f64,
) -> std::result::Result<Vec<usize>, String> {
    let step = src_fps / fps;
    if !(step.is_finite() && step >= 1.0 && (step - step.round()).abs() < 1e-9) {
        return Err(format!("--fps {fps} must divide the source rate {src_fps}"));
    }
    let step = step.round() as usize;
    Ok((first..=last).step_by(step).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_and_parse() {
        let ids: Vec<String> = (0..200).map(|i| format!("ep{i}")).collect();
        let n = 3;
        let shards: Vec<Shard> = (1..=n).map(|k| format!("{k}/{n}").parse().expect("parses")).collect();
        for id in &ids {
            assert_eq!(shards.iter().filter(|s| s.owns(id)).count(), 1, "{id}");
        }
        assert!(shards.iter().all(|s| ids.iter().filter(|i| s.owns(i)).count() > 40));
        for bad in ["0/2", "3/2", "1/0", "x/2", "2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn seeded_half_is_deterministic_and_disjoint() {
        let ids: Vec<String> = (0..11).map(|i| format!("e{i}")).collect();
        let (a, b) = seeded_half(&ids, 3);
        assert_eq!((a.len(), b.len()), (5, 6));
        assert_eq!(seeded_half(&ids, 3), (a.clone(), b.clone()));
        assert_ne!(seeded_half(&ids, 4).0, a);
        let mut all = [a, b].concat();
        all.sort();
        let mut want = ids.clone();
        want.sort();
        assert_eq!(all, want);
    }

    #[test]
    fn resampling_steps_by_the_rate_ratio() {
        assert_eq!(resample(554, 570, 60.0, 15.0).expect("4"), [554, 558, 562, 566, 570]);
        assert!(resample(0, 10, 30.0, 20.0).is_err());
        assert_eq!(resample(3, 5, 30.0, 30.0).expect("1"), [3, 4, 5]);
    }
}

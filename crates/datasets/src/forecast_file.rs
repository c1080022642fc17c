//! The forecast file (docs/design.md §3): how forecasts are exchanged and re-scored — the format
//! only: its types, the reader (parse and validate), the sample check and the writer. Scoring a
//! file (`score`) is `eval::report`.
//!
//! ```json
//! {"format": "exo2egopose-forecast", "version": 1, "units": "mm", "horizon": 10,
//!  "meta": {...optional, free-form...},
//!  "samples": [{"episode": "ep_0003", "t": 17,
//!               "pred": [T̄][42][3], "pred_valid": [T̄][42] (optional, probabilities),
//!               "gt": [T̄][42][3], "gt_valid": [T̄][42],
//!               "last_obs": [42][3], "last_obs_valid": [42],
//!               "ego_extrinsics": [T̄+1][3][4] (optional, world→ego camera of t, t+1..t+T̄),
//!               "last_obs_ego_visible": [42] (optional)}, ...]}
//! ```
//!
//! The reader validates everything at the `serde_json::Value` level so that every error names the
//! sample index and the field down to the element (`sample 3 (episode "ep_0003"), field
//! gt[2][41][1]: ...`). Validity is 0/1 or a boolean. Non-finite numbers are rejected; the
//! non-standard tokens `NaN`, `Infinity` and `-Infinity` that some JSON writers emit are
//! recognised so that the error names where they are. The writer is atomic (temporary file +
//! rename). `docs/forecast-format.md` is the user-facing description.

use hands::metrics::{ForecastSample, MetricsError};
use hands::{NUM_JOINTS, Pose, Rigid, Validity};
use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Serialize, Serializer};
use serde_json::{Map, Value};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use util::fsio::write_atomic_with;

/// The value of the `format` field.
pub const FORMAT: &str = "exo2egopose-forecast";
/// The file format version this code reads and writes.
pub const VERSION: u64 = 1;
/// The only unit allowed in the `units` field.
pub const UNITS: &str = "mm";

const SAMPLE_FIELDS: [&str; 10] = [
    "episode",
    "t",
    "pred",
    "pred_valid",
    "gt",
    "gt_valid",
    "last_obs",
    "last_obs_valid",
    "ego_extrinsics",
    "last_obs_ego_visible",
];

/// The largest deviation of an `ego_extrinsics` rotation from orthonormality (`RᵀR` from the
/// identity, `det R` from 1) the reader accepts, as the episode reader does.
pub const ROTATION_TOLERANCE: f64 = 1e-4;
const TOP_FIELDS: [&str; 6] = ["format", "version", "units", "horizon", "meta", "samples"];

/// A parsed and validated forecast file.
#[derive(Debug, Clone, PartialEq)]
pub struct ForecastFile {
    /// Forecast horizon T̄ (number of future steps per sample).
    pub horizon: usize,
    /// Free-form metadata (method, run, split); not interpreted, `None` when absent.
    pub meta: Option<Value>,
    /// The samples, in file order.
    pub samples: Vec<ForecastSample>,
}

/// Errors of reading, validating or writing a forecast file.
#[derive(Debug, thiserror::Error)]
pub enum ForecastFileError {
    /// The file could not be read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The text is not JSON.
    #[error("{source_name}: not valid JSON")]
    Syntax {
        /// The file or input name.
        source_name: String,
        /// The parser's error (with line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A top-level field is missing or wrong.
    #[error("{source_name}: field `{field}`: {message}")]
    Header {
        /// The file or input name.
        source_name: String,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A field of one sample is missing or wrong.
    #[error("{source_name}: sample {index}{episode}, field {field}: {message}", episode = episode_label(.episode))]
    Sample {
        /// The file or input name.
        source_name: String,
        /// Index of the sample in `samples` (0-based).
        index: usize,
        /// The sample's episode id, when it could be read.
        episode: Option<String>,
        /// The field, with element indices (`gt[2][41][1]`).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The samples given to the writer (or to `eval`'s scoring) do not match the horizon.
    #[error("sample {index}")]
    Shape {
        /// Index of the sample.
        index: usize,
        /// The mismatch.
        #[source]
        source: MetricsError,
    },
}

fn episode_label(e: &Option<String>) -> String {
    match e {
        Some(e) => format!(" (episode {e:?})"),
        None => String::new(),
    }
}

/// Reads and validates a forecast file.
pub fn read_forecast_file(path: &Path) -> Result<ForecastFile, ForecastFileError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ForecastFileError::Io { path: path.to_path_buf(), source })?;
    parse_forecast_str(&text, &path.display().to_string())
}

/// Parses and validates the text of a forecast file; `source_name` names it in errors.
pub fn parse_forecast_str(text: &str, source_name: &str) -> Result<ForecastFile, ForecastFileError> {
    let value: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(first) => {
            // Retry with non-standard non-finite tokens turned into marker strings, so that the
            // validation below can say which sample and field holds them.
            match mark_non_finite_tokens(text).and_then(|t| serde_json::from_str(&t).ok()) {
                Some(v) => v,
                None => {
                    return Err(ForecastFileError::Syntax {
                        source_name: source_name.to_string(),
                        source: first,
                    });
                }
            }
        }
    };
    validate(&value, source_name)
}

/// Replaces the bare tokens `NaN`, `Infinity`, `-Infinity` outside strings by the strings
/// `"NaN"`, `"Infinity"`, `"-Infinity"`. `None` when there was nothing to replace.
fn mark_non_finite_tokens(text: &str) -> Option<String> {
    let mut out = String::with_capacity(text.len() + 16);
    let (mut in_str, mut escaped, mut changed) = (false, false, false);
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_str {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_str = false;
            }
        } else if c == '"' {
            in_str = true;
        } else if let Some(tok) = ["-Infinity", "Infinity", "NaN"].into_iter().find(|t| rest.starts_with(t)) {
            out.push('"');
            out.push_str(tok);
            out.push('"');
            rest = &rest[tok.len()..];
            changed = true;
            continue;
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    changed.then_some(out)
}

fn validate(value: &Value, source_name: &str) -> Result<ForecastFile, ForecastFileError> {
    let header = |field: &str, message: String| ForecastFileError::Header {
        source_name: source_name.to_string(),
        field: field.to_string(),
        message,
    };
    let obj = value
        .as_object()
        .ok_or_else(|| header("(top level)", format!("expected an object, found {}", kind(value))))?;
    for key in obj.keys() {
        if !TOP_FIELDS.contains(&key.as_str()) {
            return Err(header(key, format!("unknown field (expected one of {})", TOP_FIELDS.join(", "))));
        }
    }
    let get = |field: &str| obj.get(field).ok_or_else(|| header(field, "missing".into()));
    match get("format")? {
        Value::String(s) if s == FORMAT => {}
        v => return Err(header("format", format!("expected \"{FORMAT}\", found {}", short(v)))),
    }
    match get("version")?.as_u64() {
        Some(VERSION) => {}
        _ => {
            return Err(header(
                "version",
                format!(
                    "unsupported version {} (this build reads version {VERSION})",
                    short(&obj["version"])
                ),
            ));
        }
    }
    match get("units")? {
        Value::String(s) if s == UNITS => {}
        v => return Err(header("units", format!("expected \"{UNITS}\", found {}", short(v)))),
    }
    let horizon = match get("horizon")?.as_u64() {
        Some(h) if h >= 1 => h as usize,
        _ => {
            return Err(header(
                "horizon",
                format!("expected a positive integer, found {}", short(&obj["horizon"])),
            ));
        }
    };
    let meta = obj.get("meta").cloned();
    let samples_v = get("samples")?
        .as_array()
        .ok_or_else(|| header("samples", format!("expected an array, found {}", kind(&obj["samples"]))))?;
    let mut samples = Vec::with_capacity(samples_v.len());
    for (index, s) in samples_v.iter().enumerate() {
        let sample = parse_sample(s, horizon).map_err(|(episode, field, message)| {
            ForecastFileError::Sample { source_name: source_name.to_string(), index, episode, field, message }
        })?;
        samples.push(sample);
    }
    Ok(ForecastFile { horizon, meta, samples })
}

/// (episode if known, field path, message)
type SampleErr = (Option<String>, String, String);

fn parse_sample(v: &Value, horizon: usize) -> Result<ForecastSample, SampleErr> {
    let obj = v
        .as_object()
        .ok_or_else(|| (None, "(sample)".to_string(), format!("expected an object, found {}", kind(v))))?;
    let episode = obj.get("episode").and_then(Value::as_str).map(str::to_string);
    let err = |field: String, message: String| (episode.clone(), field, message);
    for key in obj.keys() {
        if !SAMPLE_FIELDS.contains(&key.as_str()) {
            return Err(err(
                key.clone(),
                format!("unknown field (expected one of {})", SAMPLE_FIELDS.join(", ")),
            ));
        }
    }
    let get = |field: &str| obj.get(field).ok_or_else(|| err(field.to_string(), "missing".to_string()));
    let episode_s = match get("episode")? {
        Value::String(s) => s.clone(),
        v => return Err(err("episode".into(), format!("expected a string, found {}", kind(v)))),
    };
    let t = get("t")?.as_u64().ok_or_else(|| {
        err("t".into(), format!("expected a non-negative integer, found {}", short(&obj["t"])))
    })?;
    let with_ep = |e: (String, String)| err(e.0, e.1);
    let pred = poses(get("pred")?, "pred", horizon).map_err(with_ep)?;
    let gt = poses(get("gt")?, "gt", horizon).map_err(with_ep)?;
    let gt_valid = validities(get("gt_valid")?, "gt_valid", horizon).map_err(with_ep)?;
    let pred_valid = match obj.get("pred_valid") {
        None | Some(Value::Null) => None,
        Some(v) => Some(probabilities(v, horizon).map_err(with_ep)?),
    };
    let last_obs = pose(get("last_obs")?, "last_obs").map_err(with_ep)?;
    let last_obs_valid = validity(get("last_obs_valid")?, "last_obs_valid").map_err(with_ep)?;
    let ego_extrinsics = match obj.get("ego_extrinsics") {
        None | Some(Value::Null) => None,
        Some(v) => Some(extrinsics(v, horizon).map_err(with_ep)?),
    };
    let last_obs_ego_visible = match obj.get("last_obs_ego_visible") {
        None | Some(Value::Null) => None,
        Some(v) => Some(validity(v, "last_obs_ego_visible").map_err(with_ep)?),
    };
    Ok(ForecastSample {
        episode: episode_s,
        t: t as usize,
        pred,
        pred_valid,
        gt,
        gt_valid,
        last_obs,
        last_obs_valid,
        ego_extrinsics,
        last_obs_ego_visible,
    })
}

/// (field path, message)
type FieldErr = (String, String);

fn array<'a>(v: &'a Value, field: &str, len: usize, what: &str) -> Result<&'a [Value], FieldErr> {
    let a = v.as_array().ok_or_else(|| {
        (field.to_string(), format!("expected an array of {len} {what}, found {}", kind(v)))
    })?;
    if a.len() != len {
        return Err((field.to_string(), format!("has length {}, expected {len} {what}", a.len())));
    }
    Ok(a)
}

fn number(v: &Value, field: &str) -> Result<f32, FieldErr> {
    match v {
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN) as f32;
            if x.is_finite() {
                Ok(x)
            } else {
                Err((field.to_string(), format!("{n} is out of range (not a finite 32-bit number)")))
            }
        }
        Value::String(s) if ["NaN", "Infinity", "-Infinity"].contains(&s.as_str()) => {
            Err((field.to_string(), format!("{s} is not allowed (values must be finite)")))
        }
        v => Err((field.to_string(), format!("expected a number, found {}", short(v)))),
    }
}

fn pose(v: &Value, field: &str) -> Result<Pose, FieldErr> {
    let joints = array(v, field, NUM_JOINTS, "joints")?;
    let mut p = [[0f32; 3]; NUM_JOINTS];
    for (j, jv) in joints.iter().enumerate() {
        let f = format!("{field}[{j}]");
        let xyz = array(jv, &f, 3, "coordinates (x, y, z)")?;
        for (c, cv) in xyz.iter().enumerate() {
            p[j][c] = number(cv, &format!("{f}[{c}]"))?;
        }
    }
    Ok(p)
}

fn poses(v: &Value, field: &str, horizon: usize) -> Result<Vec<Pose>, FieldErr> {
    let steps = array(v, field, horizon, "steps (the horizon)")?;
    steps.iter().enumerate().map(|(k, s)| pose(s, &format!("{field}[{k}]"))).collect()
}

fn validity(v: &Value, field: &str) -> Result<Validity, FieldErr> {
    let joints = array(v, field, NUM_JOINTS, "joints")?;
    let mut out = [false; NUM_JOINTS];
    for (j, jv) in joints.iter().enumerate() {
        out[j] = match jv {
            Value::Bool(b) => *b,
            Value::Number(n) if n.as_f64() == Some(0.0) => false,
            Value::Number(n) if n.as_f64() == Some(1.0) => true,
            v => {
                return Err((
                    format!("{field}[{j}]"),
                    format!("expected 0/1 or a boolean, found {}", short(v)),
                ));
            }
        };
    }
    Ok(out)
}

fn validities(v: &Value, field: &str, horizon: usize) -> Result<Vec<Validity>, FieldErr> {
    let steps = array(v, field, horizon, "steps (the horizon)")?;
    steps.iter().enumerate().map(|(k, s)| validity(s, &format!("{field}[{k}]"))).collect()
}

fn probabilities(v: &Value, horizon: usize) -> Result<Vec<[f32; NUM_JOINTS]>, FieldErr> {
    let field = "pred_valid";
    let steps = array(v, field, horizon, "steps (the horizon)")?;
    let mut out = Vec::with_capacity(horizon);
    for (k, s) in steps.iter().enumerate() {
        let f = format!("{field}[{k}]");
        let joints = array(s, &f, NUM_JOINTS, "joints")?;
        let mut row = [0f32; NUM_JOINTS];
        for (j, jv) in joints.iter().enumerate() {
            let fj = format!("{f}[{j}]");
            let x = match jv {
                Value::Bool(b) => f32::from(u8::from(*b)),
                other => number(other, &fj)?,
            };
            if !(0.0..=1.0).contains(&x) {
                return Err((fj, format!("probability {x} is outside [0, 1]")));
            }
            row[j] = x;
        }
        out.push(row);
    }
    Ok(out)
}

/// `ego_extrinsics`: `horizon + 1` world→camera matrices `[R | t]` (3 rows of 4 finite numbers,
/// kept as f64), each rotation orthonormal within [`ROTATION_TOLERANCE`].
fn extrinsics(v: &Value, horizon: usize) -> Result<Vec<Rigid>, FieldErr> {
    let field = "ego_extrinsics";
    let frames = array(v, field, horizon + 1, "transforms (frame t, then one per horizon step)")?;
    let mut out = Vec::with_capacity(frames.len());
    for (k, m) in frames.iter().enumerate() {
        let f = format!("{field}[{k}]");
        let rows = array(m, &f, 3, "rows of [R | t]")?;
        let mut rt = [[0f64; 4]; 3];
        for (i, row) in rows.iter().enumerate() {
            let fi = format!("{f}[{i}]");
            let cols = array(row, &fi, 4, "numbers (3 of R, 1 of t)")?;
            for (c, x) in cols.iter().enumerate() {
                rt[i][c] = number64(x, &format!("{fi}[{c}]"))?;
            }
        }
        let rigid = Rigid::from_3x4(&rt);
        let e = rigid.orthonormality_error();
        if e >= ROTATION_TOLERANCE {
            return Err((f, format!("its 3×3 part is not a rotation (RᵀR or det R off by {e:.3e})")));
        }
        out.push(rigid);
    }
    Ok(out)
}

fn number64(v: &Value, field: &str) -> Result<f64, FieldErr> {
    match v {
        // serde_json refuses a number beyond the f64 range while parsing.
        Value::Number(n) => n.as_f64().ok_or_else(|| (field.to_string(), format!("{n} is not a number"))),
        Value::String(s) if ["NaN", "Infinity", "-Infinity"].contains(&s.as_str()) => {
            Err((field.to_string(), format!("{s} is not allowed (values must be finite)")))
        }
        v => Err((field.to_string(), format!("expected a number, found {}", short(v)))),
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn short(v: &Value) -> String {
    match v {
        Value::Array(_) | Value::Object(_) => kind(v).to_string(),
        other => other.to_string(),
    }
}

// ---------------------------------------------------------------------------------------------
// Writer

struct PoseSer<'a>(&'a Pose);
impl Serialize for PoseSer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter())
    }
}
struct ValiditySer<'a>(&'a Validity);
impl Serialize for ValiditySer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter().map(|&b| u8::from(b)))
    }
}
struct ProbSer<'a>(&'a [f32; NUM_JOINTS]);
impl Serialize for ProbSer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter())
    }
}
struct SampleSer<'a>(&'a ForecastSample);
impl Serialize for SampleSer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let x = self.0;
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("episode", &x.episode)?;
        m.serialize_entry("t", &x.t)?;
        m.serialize_entry("pred", &x.pred.iter().map(PoseSer).collect::<Vec<_>>())?;
        if let Some(pv) = &x.pred_valid {
            m.serialize_entry("pred_valid", &pv.iter().map(ProbSer).collect::<Vec<_>>())?;
        }
        m.serialize_entry("gt", &x.gt.iter().map(PoseSer).collect::<Vec<_>>())?;
        m.serialize_entry("gt_valid", &x.gt_valid.iter().map(ValiditySer).collect::<Vec<_>>())?;
        m.serialize_entry("last_obs", &PoseSer(&x.last_obs))?;
        m.serialize_entry("last_obs_valid", &ValiditySer(&x.last_obs_valid))?;
        if let Some(e) = &x.ego_extrinsics {
            m.serialize_entry("ego_extrinsics", &e.iter().map(Rigid::to_3x4).collect::<Vec<_>>())?;
        }
        if let Some(v) = &x.last_obs_ego_visible {
            m.serialize_entry("last_obs_ego_visible", &ValiditySer(v))?;
        }
        m.end()
    }
}

/// Checks that every sample has `horizon` steps in `pred`, `gt`, `gt_valid` (and `pred_valid`),
/// `horizon + 1` transforms in `ego_extrinsics` (when present), and that all coordinates and
/// transforms are finite (JSON cannot hold NaN/inf).
pub fn check_samples(horizon: usize, samples: &[ForecastSample]) -> Result<(), ForecastFileError> {
    for (index, s) in samples.iter().enumerate() {
        if let Some(e) = &s.ego_extrinsics {
            if e.len() != horizon + 1 {
                return Err(ForecastFileError::Shape {
                    index,
                    source: MetricsError::Extrinsics { got: e.len(), expected: horizon + 1 },
                });
            }
            if e.iter().flat_map(Rigid::to_3x4).flatten().any(|x| !x.is_finite()) {
                return Err(ForecastFileError::Sample {
                    source_name: "(writer)".into(),
                    index,
                    episode: Some(s.episode.clone()),
                    field: "ego_extrinsics".into(),
                    message: "a non-finite number cannot be written (values must be finite)".into(),
                });
            }
        }
        let lens = [
            ("pred", s.pred.len()),
            ("gt", s.gt.len()),
            ("gt_valid", s.gt_valid.len()),
            ("pred_valid", s.pred_valid.as_ref().map_or(horizon, Vec::len)),
        ];
        for (field, got) in lens {
            if got != horizon {
                return Err(ForecastFileError::Shape {
                    index,
                    source: MetricsError::Horizon { field, got, expected: horizon },
                });
            }
        }
        let all = s.pred.iter().chain(&s.gt).chain(std::iter::once(&s.last_obs));
        if let Some(bad) = all.flat_map(|p| p.iter().flatten()).find(|x| !x.is_finite()) {
            return Err(ForecastFileError::Sample {
                source_name: "(writer)".into(),
                index,
                episode: Some(s.episode.clone()),
                field: "pred/gt/last_obs".into(),
                message: format!("{bad} cannot be written (values must be finite)"),
            });
        }
    }
    Ok(())
}

/// Writes a forecast file atomically (temporary sibling + rename): one sample per line, so the
/// file stays greppable and diffs well.
pub fn write_forecast_file(
    path: &Path,
    horizon: usize,
    meta: Option<&Value>,
    samples: &[ForecastSample],
) -> Result<(), ForecastFileError> {
    check_samples(horizon, samples)?;
    let io = |source| ForecastFileError::Io { path: path.to_path_buf(), source };
    write_atomic_with(path, |f| {
        let mut w = BufWriter::new(f);
        let mut head = Map::new();
        head.insert("format".into(), FORMAT.into());
        head.insert("version".into(), VERSION.into());
        head.insert("units".into(), UNITS.into());
        head.insert("horizon".into(), horizon.into());
        if let Some(m) = meta {
            head.insert("meta".into(), m.clone());
        }
        let head = serde_json::to_string(&Value::Object(head)).map_err(std::io::Error::other)?;
        // `{...,"horizon":10}` → `{...,"horizon":10,"samples":[` + lines + `]}`
        w.write_all(&head.as_bytes()[..head.len() - 1])?;
        w.write_all(b",\"samples\":[\n")?;
        for (i, s) in samples.iter().enumerate() {
            if i > 0 {
                w.write_all(b",\n")?;
            }
            serde_json::to_writer(&mut w, &SampleSer(s)).map_err(std::io::Error::other)?;
        }
        w.write_all(b"\n]}\n")?;
        w.flush()
    })
    .map_err(io)
}

/// A serialisable view of a whole forecast file (for in-memory use, e.g. tests or streaming out).
pub struct ForecastFileSer<'a> {
    /// The horizon.
    pub horizon: usize,
    /// Optional metadata.
    pub meta: Option<&'a Value>,
    /// The samples.
    pub samples: &'a [ForecastSample],
}

impl Serialize for ForecastFileSer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("format", FORMAT)?;
        m.serialize_entry("version", &VERSION)?;
        m.serialize_entry("units", UNITS)?;
        m.serialize_entry("horizon", &self.horizon)?;
        if let Some(meta) = self.meta {
            m.serialize_entry("meta", meta)?;
        }
        m.serialize_entry("samples", &SamplesSer(self.samples))?;
        m.end()
    }
}

struct SamplesSer<'a>(&'a [ForecastSample]);
impl Serialize for SamplesSer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut q = s.serialize_seq(Some(self.0.len()))?;
        for x in self.0 {
            q.serialize_element(&SampleSer(x))?;
        }
        q.end()
    }
}

#[cfg(test)]
mod tests;

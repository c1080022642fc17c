//! Experiment configuration (docs/design.md §4 training recipe, §7 presets).
//!
//! One user config, merged once: **preset (code) → TOML files → `--set key=value`** → validated
//! struct. The merge works on `toml::Value` trees, generically for any serde type:
//!
//! 1. the preset is serialised to a tree;
//! 2. each file's tree is merged over it (tables recursively, everything else replaces), then each
//!    `--set a.b.c=VALUE` (VALUE parsed as a TOML literal, or taken as a string when it is not
//!    one: `--set train.device=cuda:0` works without quotes);
//! 3. every leaf a user supplied is type-checked against the preset's leaf at the same key
//!    (integers are accepted where floats are expected);
//! 4. the tree is deserialised into the struct and serialised back: a user key that does not
//!    survive the round trip was not consumed, so it is an **unknown key**, reported with its
//!    dotted name and the file (or `--set`) it came from. This needs no `deny_unknown_fields` and
//!    works for burn `#[derive(Config)]` structs, whose deserialiser does not apply field defaults
//!    (the preset supplies them) and ignores unknown fields.
//!
//! [`ExperimentConfig<M>`] holds the training sections; `M` is the `[model]` section, a type of the
//! models crate (any `Serialize + DeserializeOwned`, e.g. a burn `Config`). Until a model type is
//! plugged in, `M = toml::Value` passes the table through unchecked.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::Value;

/// The preset names [`ExperimentConfig::preset`] knows.
pub const PRESETS: [&str; 2] = ["paper", "tiny"];

fn default_method() -> String {
    <models::Exo2EgoPoseConfig as models::MethodConfig>::NAME.into()
}

/// A whole experiment: what to train on, how, and the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentConfig<M = Value> {
    /// Preset this config started from (informational; written to `config.toml`).
    pub preset: String,
    /// The method of the `[model]` section (`models::MethodConfig::NAME`: `exo2egopose`,
    /// `constant-pose`, …); a run's `config.toml` without it is an Exo2EgoPose run.
    #[serde(default = "default_method")]
    pub method: String,
    /// The one seed everything is derived from (data order per epoch, dropout, initialisation:
    /// see `seeds`). At the top level, not under `[data]`, because it drives more than data.
    pub seed: u64,
    /// Data: benchmark, windows, batches.
    pub data: DataConfig,
    /// Optimiser and learning-rate schedule (docs/design.md §4).
    pub optim: OptimConfig,
    /// Loop: epochs, evaluation, checkpoints, device, logging.
    pub train: TrainConfig,
    /// The model's own config (a type of the models crate).
    pub model: M,
}

/// `[data]`: benchmark and sampling (docs/design.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataConfig {
    /// Benchmark directory (episodes and `manifest.json`).
    pub benchmark: String,
    /// Feature-cache directory; empty = `<benchmark>/features`.
    pub features: String,
    /// Split trained on.
    pub train_split: String,
    /// Split evaluated during training (selects `best`).
    pub val_split: String,
    /// Windows per batch (paper: 48).
    pub batch_size: usize,
    /// Data-loading worker threads.
    pub workers: usize,
}

/// `[optim]`: AdamW with linear warm-up and cosine decay (docs/design.md §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    /// Peak learning rate, reached at the end of warm-up (paper: 1e-4).
    pub lr: f64,
    /// Learning rate at the last step (paper: 5e-6).
    pub final_lr: f64,
    /// AdamW decoupled weight decay (paper: 1e-4).
    pub weight_decay: f64,
    /// Linear warm-up length in epochs, may be fractional (paper: 1).
    pub warmup_epochs: f64,
    /// AdamW β1.
    pub beta1: f64,
    /// AdamW β2.
    pub beta2: f64,
    /// AdamW ε.
    pub eps: f64,
    /// Clip the global gradient norm to this value; 0 disables clipping (the paper does not
    /// clip).
    pub grad_clip_norm: f64,
}

/// `[train]`: the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Number of epochs (paper: 20). The schedule's length is `epochs × steps_per_epoch`.
    pub epochs: usize,
    /// Stop after this many optimiser steps in total; 0 = no limit (the schedule still spans
    /// `epochs`).
    pub max_steps: usize,
    /// Evaluate on the validation split every N epochs (and after the last); 0 = only after the
    /// last.
    pub eval_every: usize,
    /// Write `checkpoints/last` every N epochs (and after the last).
    pub checkpoint_every_epochs: usize,
    /// Also write `checkpoints/last` every N steps inside an epoch; 0 = only at epoch ends.
    pub checkpoint_every_steps: usize,
    /// Keep `checkpoints/best`, by the lowest validation MPJPE.
    pub keep_best: bool,
    /// Device: `cpu`, `cuda:N` or `wgpu` (see `device`).
    pub device: String,
    /// Print / log a line every N steps.
    pub log_every: usize,
}

impl<M: models::MethodConfig> ExperimentConfig<M> {
    /// The window length L = T'max the data loader cuts (the model's `seq_len`; paper: 10).
    pub fn window(&self) -> usize {
        self.model.data_needs().seq_len
    }

    /// The forecast horizon T̄ (the model's `horizon`; paper: 10).
    pub fn horizon(&self) -> usize {
        self.model.data_needs().horizon
    }
}

impl<M> ExperimentConfig<M> {
    /// The paper's recipe (docs/design.md §4): batch 48, 20 epochs, AdamW lr 1e-4 → 5e-6 cosine after 1
    /// warm-up epoch, weight decay 1e-4 (the window length and horizon are the model's:
    /// `model.seq_len`, `model.horizon`).
    pub fn paper(model: M) -> Self {
        ExperimentConfig {
            preset: "paper".into(),
            method: default_method(),
            seed: 0,
            data: DataConfig {
                benchmark: "data/synthetic".into(),
                features: String::new(),
                train_split: "train".into(),
                val_split: "val".into(),
                batch_size: 48,
                workers: 2,
            },
            optim: OptimConfig {
                lr: 1e-4,
                final_lr: 5e-6,
                weight_decay: 1e-4,
                warmup_epochs: 1.0,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                grad_clip_norm: 0.0,
            },
            train: TrainConfig {
                epochs: 20,
                max_steps: 0,
                eval_every: 1,
                checkpoint_every_epochs: 1,
                checkpoint_every_steps: 0,
                keep_best: true,
                device: "cpu".into(),
                log_every: 20,
            },
            model,
        }
    }

    /// The 10-minute demo on two CPU cores: batch 8, 3 epochs, warm-up of a quarter epoch, a
    /// higher peak rate for the small model (3e-4 → 1e-5), clipping at 1.0, checkpoints every 50
    /// steps.
    pub fn tiny(model: M) -> Self {
        let mut c = Self::paper(model);
        c.preset = "tiny".into();
        c.data.batch_size = 8;
        c.data.workers = 1;
        c.optim.lr = 3e-4;
        c.optim.final_lr = 1e-5;
        c.optim.warmup_epochs = 0.25;
        c.optim.grad_clip_norm = 1.0;
        c.train.epochs = 3;
        c.train.checkpoint_every_steps = 50;
        c.train.log_every = 5;
        c
    }

    /// The preset called `name` (one of [`PRESETS`]).
    pub fn preset(name: &str, model: M) -> Result<Self, ConfigError> {
        match name {
            "paper" => Ok(Self::paper(model)),
            "tiny" => Ok(Self::tiny(model)),
            _ => Err(ConfigError::UnknownPreset { name: name.to_string() }),
        }
    }

    /// Checks ranges that types cannot express.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad =
            |key: &str, message: &str| Err(ConfigError::Invalid { key: key.into(), message: message.into() });
        let o = &self.optim;
        if self.data.batch_size == 0 {
            return bad("data.batch_size", "must be at least 1");
        }
        if !(o.lr.is_finite() && o.lr > 0.0) {
            return bad("optim.lr", "must be a positive number");
        }
        if !(o.final_lr.is_finite() && o.final_lr >= 0.0 && o.final_lr <= o.lr) {
            return bad("optim.final_lr", "must be in [0, optim.lr]");
        }
        if !(o.warmup_epochs.is_finite() && o.warmup_epochs >= 0.0) {
            return bad("optim.warmup_epochs", "must be >= 0");
        }
        if !(o.weight_decay.is_finite() && o.weight_decay >= 0.0) {
            return bad("optim.weight_decay", "must be >= 0");
        }
        if !(0.0..1.0).contains(&o.beta1) || !(0.0..1.0).contains(&o.beta2) {
            return bad("optim.beta1", "β1 and β2 must be in [0, 1)");
        }
        if !(o.eps.is_finite() && o.eps > 0.0) {
            return bad("optim.eps", "must be positive");
        }
        if !(o.grad_clip_norm.is_finite() && o.grad_clip_norm >= 0.0) {
            return bad("optim.grad_clip_norm", "must be >= 0 (0 = off)");
        }
        if self.train.epochs == 0 {
            return bad("train.epochs", "must be at least 1");
        }
        if self.train.checkpoint_every_epochs == 0 {
            return bad("train.checkpoint_every_epochs", "must be at least 1");
        }
        Ok(())
    }
}

/// Errors of building a config.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// No such preset.
    #[error("unknown preset `{name}` (known: {})", PRESETS.join(", "))]
    UnknownPreset {
        /// The name asked for.
        name: String,
    },
    /// A file could not be read.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A file is not valid TOML.
    #[error("{path}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        #[source]
        source: toml::de::Error,
    },
    /// A `--set` argument is malformed.
    #[error("--set {arg:?}: {message}")]
    BadSet {
        /// The argument.
        arg: String,
        /// What is wrong.
        message: String,
    },
    /// A key the config does not have.
    #[error("unknown key `{key}` (from {origin})")]
    UnknownKey {
        /// The dotted key.
        key: String,
        /// Where it came from: a file path or `--set`.
        origin: String,
    },
    /// A value of the wrong type.
    #[error("key `{key}` (from {origin}): expected {expected}, found {found}")]
    Type {
        /// The dotted key.
        key: String,
        /// Where it came from.
        origin: String,
        /// The preset's type.
        expected: String,
        /// The given type.
        found: String,
    },
    /// The merged tree does not deserialise (a type error the leaf check could not see, e.g. in
    /// a field the preset leaves out).
    #[error("invalid config: {message}")]
    Deserialize {
        /// The deserialiser's message.
        message: String,
    },
    /// A value outside its range.
    #[error("key `{key}`: {message}")]
    Invalid {
        /// The dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The config could not be serialised (an internal invariant: config types serialise).
    #[error("cannot serialise the config: {0}")]
    Serialize(String),
}

/// A config after the merge, with the resolved TOML text and where each user-set key came from.
#[derive(Debug, Clone)]
pub struct Resolved<T> {
    /// The validated value.
    pub config: T,
    /// The resolved config as TOML (what `config.toml` of the run directory holds).
    pub toml: String,
    /// For every key a file or `--set` supplied: its origin (file path or `--set`).
    pub origins: BTreeMap<String, String>,
}

/// One override layer.
#[derive(Debug, Clone)]
pub enum Layer {
    /// A TOML file.
    File(PathBuf),
    /// A `--set key=value` argument.
    Set(String),
}

/// Merges `layers` (in order) over `base` and validates the result (see the module docs).
pub fn resolve<T: Serialize + DeserializeOwned>(
    base: &T,
    layers: &[Layer],
) -> Result<Resolved<T>, ConfigError> {
    let base_tree = to_tree(base)?;
    let mut tree = base_tree.clone();
    let mut origins = BTreeMap::new();
    for layer in layers {
        let (origin, over) = match layer {
            Layer::File(path) => (path.display().to_string(), read_toml_file(path)?),
            Layer::Set(arg) => ("--set".to_string(), parse_set(arg)?),
        };
        merge_layer(&base_tree, &mut tree, over, &origin, &mut origins)?;
    }
    let config: T = from_tree(&tree)?;
    // Round trip: a key that the deserialiser did not consume is unknown.
    let back = to_tree(&config)?;
    for (key, origin) in &origins {
        if lookup(&back, key).is_none() {
            return Err(ConfigError::UnknownKey { key: key.clone(), origin: origin.clone() });
        }
    }
    // Serialised from the struct, so keys keep the struct's field order.
    let toml = toml::to_string(&config).map_err(|e| ConfigError::Serialize(e.to_string()))?;
    Ok(Resolved { config, toml, origins })
}

/// Reads a TOML file into a tree.
pub fn read_toml_file(path: &Path) -> Result<toml::Table, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
    text.parse::<toml::Table>().map_err(|source| ConfigError::Parse { path: path.to_path_buf(), source })
}

/// Parses `a.b.c=VALUE` into a one-leaf tree. VALUE is a TOML literal (`3`, `1e-4`, `true`,
/// `"text"`, `[1, 2]`, `{x = 1}`); anything that does not parse as one is taken as a string.
pub fn parse_set(arg: &str) -> Result<toml::Table, ConfigError> {
    let bad = |message: &str| ConfigError::BadSet { arg: arg.to_string(), message: message.to_string() };
    let (key, raw) = arg.split_once('=').ok_or_else(|| bad("expected key=value"))?;
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts
        .iter()
        .any(|p| p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'))
    {
        return Err(bad("the key must be dotted names of letters, digits, `_` or `-`"));
    }
    let raw = raw.trim();
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| Value::String(raw.to_string())),
        Err(_) => Value::String(raw.to_string()),
    };
    Ok(leaf_table(&parts, value))
}

/// The one-leaf tree that sets the key at `path` (`["model", "loss", "video"]`) to `value`.
///
/// # Panics
/// If `path` is empty (a caller's invariant: every setting has a key).
pub fn leaf_table(path: &[&str], value: Value) -> toml::Table {
    let (last, outer) = path.split_last().expect("a setting has a key");
    let mut table = toml::Table::from_iter([(last.to_string(), value)]);
    for key in outer.iter().rev() {
        table = toml::Table::from_iter([(key.to_string(), Value::Table(table))]);
    }
    table
}

/// `b` merged into `a`, table by table (a key of `b` replaces the same key of `a`); no check
/// against a preset (that is [`resolve`]'s, when the merged tree is read as a config file).
pub fn merge_tables(mut a: toml::Table, b: toml::Table) -> toml::Table {
    for (key, value) in b {
        match (a.get_mut(&key), value) {
            (Some(Value::Table(into)), Value::Table(from)) => {
                *into = merge_tables(std::mem::take(into), from);
            }
            (_, value) => {
                a.insert(key, value);
            }
        }
    }
    a
}

fn to_tree<T: Serialize>(x: &T) -> Result<Value, ConfigError> {
    Value::try_from(x).map_err(|e| ConfigError::Serialize(e.to_string()))
}

fn from_tree<T: DeserializeOwned>(tree: &Value) -> Result<T, ConfigError> {
    tree.clone()
        .try_into()
        .map_err(|e: toml::de::Error| ConfigError::Deserialize { message: e.message().to_string() })
}

/// The value at the dotted path `dotted` of `tree`, if any.
pub(crate) fn lookup<'a>(tree: &'a Value, dotted: &str) -> Option<&'a Value> {
    dotted.split('.').try_fold(tree, |t, k| t.as_table().and_then(|t| t.get(k)))
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a datetime",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

/// Merges `over` into `tree` at `prefix`, checking user leaves against `base` (the preset tree).
fn merge_layer(
    base: &Value,
    tree: &mut Value,
    over: toml::Table,
    origin: &str,
    origins: &mut BTreeMap<String, String>,
) -> Result<(), ConfigError> {
    fn go(
        base: Option<&Value>,
        tree: &mut toml::Table,
        over: toml::Table,
        prefix: &str,
        origin: &str,
        origins: &mut BTreeMap<String, String>,
    ) -> Result<(), ConfigError> {
        for (k, v) in over {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            let base_v = base.and_then(|b| b.as_table()).and_then(|b| b.get(&k));
            match (base_v, v) {
                // A table over a table (or over a key the preset lacks): recurse.
                (Some(Value::Table(_)) | None, Value::Table(sub)) => {
                    let entry = tree.entry(k.clone()).or_insert_with(|| Value::Table(toml::Table::new()));
                    if !entry.is_table() {
                        *entry = Value::Table(toml::Table::new());
                    }
                    let Value::Table(t) = entry else { unreachable!("just made a table") };
                    if sub.is_empty() {
                        origins.insert(key.clone(), origin.to_string());
                    }
                    go(base_v, t, sub, &key, origin, origins)?;
                }
                (Some(b), v) => {
                    let v = match (b, v) {
                        (Value::Float(_), Value::Integer(i)) => Value::Float(i as f64),
                        (b, v) if std::mem::discriminant(b) == std::mem::discriminant(&v) => v,
                        (b, v) => {
                            return Err(ConfigError::Type {
                                key,
                                origin: origin.to_string(),
                                expected: type_name(b).into(),
                                found: format!("{} ({v})", type_name(&v)),
                            });
                        }
                    };
                    origins.insert(key, origin.to_string());
                    tree.insert(k, v);
                }
                (None, v) => {
                    // Not in the preset: maybe an optional field; the round trip decides.
                    origins.insert(key, origin.to_string());
                    tree.insert(k, v);
                }
            }
        }
        Ok(())
    }
    let Value::Table(t) = tree else {
        return Err(ConfigError::Serialize("the config does not serialise to a table".into()));
    };
    go(Some(base), t, over, "", origin, origins)
}

#[cfg(test)]
mod tests {
    use super::*;

    type Cfg = ExperimentConfig<Value>;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        p
    }

    fn empty_model() -> Value {
        Value::Table(toml::Table::new())
    }

    #[test]
    fn presets_round_trip_and_validate() {
        for name in PRESETS {
            let c = Cfg::preset(name, empty_model()).expect("preset");
            c.validate().expect("valid");
            let r = resolve(&c, &[]).expect("resolve");
            assert_eq!(r.config, c);
            let again: Cfg = toml::from_str(&r.toml).expect("parse resolved");
            assert_eq!(again, c);
        }
        assert!(matches!(Cfg::preset("huge", empty_model()), Err(ConfigError::UnknownPreset { .. })));
    }

    #[test]
    fn merge_order_is_preset_then_files_then_sets() {
        let dir = tempfile::tempdir().expect("tempdir");
        let a = write(dir.path(), "a.toml", "seed = 7\n[optim]\nlr = 2e-4\nweight_decay = 0.05\n");
        let b = write(dir.path(), "b.toml", "[optim]\nlr = 3e-4\n[data]\nbatch_size = 4\n");
        let base = Cfg::tiny(empty_model());
        let layers = [
            Layer::File(a.clone()),
            Layer::File(b.clone()),
            Layer::Set("optim.lr=5e-4".into()),
            Layer::Set("train.device=cuda:1".into()),
            Layer::Set("optim.warmup_epochs=2".into()), // integer for a float field
        ];
        let r = resolve(&base, &layers).expect("resolve");
        let c = &r.config;
        assert_eq!(c.seed, 7);
        assert_eq!(c.optim.lr, 5e-4);
        assert_eq!(c.optim.weight_decay, 0.05);
        assert_eq!(c.optim.warmup_epochs, 2.0);
        assert_eq!(c.data.batch_size, 4);
        assert_eq!(c.train.device, "cuda:1");
        // Untouched keys keep the preset's values.
        assert_eq!(c.train.epochs, base.train.epochs);
        assert_eq!(r.origins["optim.lr"], "--set");
        assert_eq!(r.origins["optim.weight_decay"], a.display().to_string());
        assert_eq!(r.origins["data.batch_size"], b.display().to_string());
        assert!(r.toml.contains("lr = 0.0005"), "{}", r.toml);
    }

    #[test]
    fn merged_leaves_keep_their_siblings_and_the_later_value_wins() {
        let m = merge_tables(
            merge_tables(
                leaf_table(&["model", "loss", "video"], 0.5.into()),
                leaf_table(&["model", "loss", "frame"], 0.2.into()),
            ),
            leaf_table(&["model", "loss", "video"], 2.0.into()),
        );
        assert_eq!(m, "[model.loss]\nvideo = 2.0\nframe = 0.2\n".parse::<toml::Table>().expect("toml"));
        assert_eq!(leaf_table(&["a", "b"], 1.into()), parse_set("a.b=1").expect("set"));
    }

    #[test]
    fn unknown_key_names_key_and_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let f = write(dir.path(), "x.toml", "[optim]\nlr_max = 1.0\n");
        let e = resolve(&Cfg::paper(empty_model()), &[Layer::File(f.clone())]).expect_err("unknown");
        assert_eq!(e.to_string(), format!("unknown key `optim.lr_max` (from {})", f.display()));
        let e =
            resolve(&Cfg::paper(empty_model()), &[Layer::Set("trian.epochs=3".into())]).expect_err("unknown");
        assert_eq!(e.to_string(), "unknown key `trian.epochs` (from --set)");
    }

    #[test]
    fn wrong_type_names_key_origin_and_types() {
        let e = resolve(&Cfg::paper(empty_model()), &[Layer::Set("data.batch_size=big".into())])
            .expect_err("type");
        assert_eq!(
            e.to_string(),
            "key `data.batch_size` (from --set): expected an integer, found a string (\"big\")"
        );
        let e = resolve(&Cfg::paper(empty_model()), &[Layer::Set("optim=3".into())]).expect_err("type");
        assert!(matches!(e, ConfigError::Type { ref key, .. } if key == "optim"), "{e}");
    }

    #[test]
    fn syntax_error_names_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let f = write(dir.path(), "bad.toml", "[optim\nlr = 1\n");
        let e = resolve(&Cfg::paper(empty_model()), &[Layer::File(f.clone())]).expect_err("syntax");
        assert!(e.to_string().starts_with(&f.display().to_string()), "{e}");
    }

    #[test]
    fn set_values_are_toml_literals() {
        let t = parse_set("a.b=[1, 2]").expect("set");
        assert_eq!(t["a"]["b"], Value::Array(vec![Value::Integer(1), Value::Integer(2)]));
        let t = parse_set("x=\"quoted\"").expect("set");
        assert_eq!(t["x"], Value::String("quoted".into()));
        let t = parse_set("x = true").expect("set");
        assert_eq!(t["x"], Value::Boolean(true));
        assert!(parse_set("novalue").is_err());
        assert!(parse_set("a..b=1").is_err());
    }

    /// A typed model section like the models crate will have: unknown keys inside `[model]` are
    /// caught by the round trip, optional fields can be set although the preset omits them.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct ToyModel {
        width: usize,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        dropout: Option<f64>,
    }

    #[test]
    fn typed_model_section_unknown_and_optional_keys() {
        let base = ExperimentConfig::paper(ToyModel { width: 384, dropout: None });
        let r =
            resolve(&base, &[Layer::Set("model.width=128".into()), Layer::Set("model.dropout=0.2".into())])
                .expect("resolve");
        assert_eq!(r.config.model, ToyModel { width: 128, dropout: Some(0.2) });
        let e = resolve(&base, &[Layer::Set("model.widht=128".into())]).expect_err("unknown");
        assert_eq!(e.to_string(), "unknown key `model.widht` (from --set)");
        let e = resolve(&base, &[Layer::Set("model.dropout=\"x\"".into())]).expect_err("type");
        assert!(matches!(e, ConfigError::Deserialize { .. }), "{e}");
    }

    #[test]
    fn validate_rejects_out_of_range_values() {
        let mut c = Cfg::paper(empty_model());
        c.optim.final_lr = 1.0;
        assert!(matches!(c.validate(), Err(ConfigError::Invalid { ref key, .. }) if key == "optim.final_lr"));
        let mut c = Cfg::paper(empty_model());
        c.data.batch_size = 0;
        assert!(c.validate().is_err());
    }
}

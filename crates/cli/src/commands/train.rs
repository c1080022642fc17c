//! `exo2egopose train --config FILE --data DIR --out RUN [--method M] [--device cpu|cuda:N|wgpu|libtorch|libtorch-cuda:N]
//! [--devices cuda:0,cuda:1] [--resume]`: trains a method (default Exo2EgoPose) into a run directory (`train::trainer`,
//! docs/design.md §4 recipe). The config is the method's preset (`--preset`, else the file's
//! `preset` key, else `paper`) merged with the files and `--set key=value` overrides; unknown keys
//! are errors naming the key and the file. The method is `--method`, else the first file's
//! `method` key, else `exo2egopose`; a resume takes the run's.

use std::path::PathBuf;

use anyhow::Context;
use models::MethodConfig;
use train::config::Layer;
use train::progress::ProgressMode;
use train::trainer::{TrainOptions, resolve_experiment, run_method, train};

use super::with_method;

/// Arguments of `train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Config file(s) (TOML), merged in order over the preset.
    #[arg(long)]
    pub config: Vec<PathBuf>,
    /// Benchmark directory (overrides `data.benchmark`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Feature cache directory (overrides `data.features`; `on-the-fly` runs the tiny encoders).
    #[arg(long)]
    pub features: Option<String>,
    /// Run directory (created; with `--resume` an existing run).
    #[arg(long, visible_alias = "run")]
    pub out: PathBuf,
    /// Preset: `paper`, `tiny` or `<size>-<Table 2 row>` (default: the first config file's
    /// `preset` key, else `paper`).
    #[arg(long)]
    pub preset: Option<String>,
    /// Method, one of the registry's (docs/methods.md; default: the first config file's `method`
    /// key, else `exo2egopose`).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(models::methods::METHODS))]
    pub method: Option<String>,
    /// Device (overrides `train.device`); a comma-separated list (`--devices cuda:0,cuda:1`, or
    /// `cpu,cpu` for two CPU workers) trains data-parallel, the batch split across the devices.
    #[arg(long, visible_alias = "devices")]
    pub device: Option<String>,
    /// `key=value` overrides (TOML literals), applied after the files.
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Continue the run in `--out` from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Shorthand for `--set seed=...`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the resolved config and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Stop after this many steps (writing a checkpoint); resume later with `--resume`.
    #[arg(long, hide = true)]
    pub stop_after_steps: Option<usize>,
}

impl Args {
    /// No flags set (a base for other commands that share the config flags).
    pub fn empty() -> Self {
        Args {
            config: vec![],
            data: None,
            features: None,
            out: PathBuf::new(),
            preset: None,
            method: None,
            device: None,
            set: vec![],
            resume: false,
            seed: None,
            dry_run: false,
            stop_after_steps: None,
        }
    }

    /// The override layers of these flags, in merge order.
    pub fn layers(&self) -> Vec<Layer> {
        let mut layers: Vec<Layer> = self.config.iter().cloned().map(Layer::File).collect();
        if let Some(d) = &self.data {
            layers.push(Layer::Set(format!("data.benchmark={}", toml_string(&d.display().to_string()))));
        }
        if let Some(f) = &self.features {
            layers.push(Layer::Set(format!("data.features={}", toml_string(f))));
        }
        if let Some(d) = &self.device {
            layers.push(Layer::Set(format!("train.device={}", toml_string(d))));
        }
        if let Some(s) = self.seed {
            layers.push(Layer::Set(format!("seed={s}")));
        }
        layers.extend(self.set.iter().cloned().map(Layer::Set));
        layers
    }

    /// The preset: `--preset`, else the first config file's `preset`, else `paper`.
    pub fn preset(&self) -> anyhow::Result<String> {
        self.flag_or_file_key(self.preset.as_deref(), "preset", "paper")
    }

    /// The method: `--method`, else the run's (with `--resume`), else the first config file's
    /// `method`, else `exo2egopose`.
    pub fn method(&self) -> anyhow::Result<String> {
        if self.method.is_none() && self.resume && self.out.join("config.toml").is_file() {
            return Ok(run_method(&self.out)?);
        }
        self.flag_or_file_key(self.method.as_deref(), "method", models::Exo2EgoPoseConfig::NAME)
    }

    fn flag_or_file_key(&self, flag: Option<&str>, key: &str, default: &str) -> anyhow::Result<String> {
        if let Some(p) = flag {
            return Ok(p.to_string());
        }
        if let Some(f) = self.config.first() {
            let t = train::config::read_toml_file(f)?;
            if let Some(p) = t.get(key) {
                return p
                    .as_str()
                    .map(str::to_string)
                    .with_context(|| format!("{}: `{key}` must be a string", f.display()));
            }
        }
        Ok(default.to_string())
    }
}

/// A string as a TOML literal.
pub fn toml_string(s: &str) -> String {
    toml_quote(s)
}

fn toml_quote(s: &str) -> String {
    let mut o = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

/// Runs `train` with the method of [`Args::method`].
pub fn run(args: Args) -> anyhow::Result<()> {
    let method = args.method()?;
    with_method!(method.as_str(), run_with(args))
}

fn run_with<C: MethodConfig>(args: Args) -> anyhow::Result<()> {
    let resolved = if args.resume
        && args.config.is_empty()
        && args.set.is_empty()
        && args.data.is_none()
        && args.device.is_none()
        && args.features.is_none()
        && args.seed.is_none()
        && !args.dry_run
    {
        None
    } else {
        Some(resolve_experiment::<C>(&args.preset()?, &args.layers())?)
    };
    if let Some(r) = &resolved
        && args.dry_run
    {
        println!("# resolved config (method `{}`, preset `{}`)", C::NAME, args.preset()?);
        for (key, origin) in &r.origins {
            println!("#   {key} from {origin}");
        }
        print!("{}", r.toml);
        return Ok(());
    }
    let out = train(&TrainOptions {
        run: args.out.clone(),
        config: resolved,
        resume: args.resume,
        progress: ProgressMode::auto(),
        stop_after_steps: args.stop_after_steps,
    })
    .with_context(|| format!("training run {}", args.out.display()))?;
    let best = out.best_val_mpjpe_mm.map_or_else(|| "—".into(), |b| format!("{b:.2} mm"));
    println!(
        "{} after {} steps in {:.1} s ({}); best val MPJPE {best}; run {}",
        if out.finished { "finished" } else { "stopped" },
        out.global_step,
        out.seconds,
        if out.finished { "schedule complete" } else { "resume with --resume" },
        out.run.root().display()
    );
    Ok(())
}

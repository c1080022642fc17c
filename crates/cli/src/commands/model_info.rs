//! `exo2egopose model-info`: parameter count per component and tokens per timestep of an
//! Exo2EgoPose config: a preset, optionally with experiment files (the `[model]` section of the
//! file `train --config` reads) and `--set model.key=value` merged over it — the same merge as
//! `train`.

use std::path::PathBuf;

use models::{Exo2EgoPoseConfig, ParamCounts};
use train::config::Layer;
use train::trainer::resolve_experiment;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Preset (`paper`, `tiny`, or a Table 2 row such as `paper-no-gmm`, `tiny-glmm-transformer`;
    /// default: the first config file's `preset` key, else `paper`).
    #[arg(long)]
    pub preset: Option<String>,
    /// Experiment config file(s) as `train --config` reads them; the `[model]` section counts.
    #[arg(long)]
    pub config: Vec<PathBuf>,
    /// `key=value` overrides (e.g. `model.hidden=128`), applied after the files.
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Print one JSON object with the per-component counts (integers) only.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let targs = super::train::Args {
        config: args.config.clone(),
        preset: args.preset.clone(),
        ..super::train::Args::empty()
    };
    let preset = targs.preset()?;
    let mut layers: Vec<Layer> = args.config.iter().cloned().map(Layer::File).collect();
    layers.extend(args.set.iter().cloned().map(Layer::Set));
    let cfg = resolve_experiment::<Exo2EgoPoseConfig>(&preset, &layers)?.config.model;
    let counts = models::exo2egopose::count_params(&cfg)?;
    if args.json {
        println!("{}", serde_json::to_string(&counts)?);
        return Ok(());
    }
    print_table(&preset, &cfg, &counts);
    Ok(())
}

fn print_table(preset: &str, cfg: &Exo2EgoPoseConfig, c: &ParamCounts) {
    let rows: [(&str, usize); 12] = [
        ("text_proj", c.text_proj),
        ("pose_encoder", c.pose_encoder),
        ("perceivers", c.perceivers),
        ("backbone", c.backbone),
        ("queries", c.queries),
        ("gmm", c.gmm),
        ("lmm", c.lmm),
        ("ver", c.ver),
        ("cfer", c.cfer),
        ("ego_decoder", c.ego_decoder),
        ("heads", c.heads),
        ("total_trainable", c.total_trainable),
    ];
    println!("model: exo2egopose, preset {preset}");
    for (name, n) in rows {
        println!("  {name:<16} {n:>12}  ({:.3} M)", n as f64 / 1e6);
    }
    let (qv, qf) = (usize::from(cfg.ver) * cfg.hidden, usize::from(cfg.cfer) * cfg.horizon * cfg.hidden);
    println!("  (ver + q_v query = {}, cfer + q_f queries = {})", c.ver + qv, c.cfer + qf);
    println!(
        "tokens per timestep: {} = {} observation + {} queries; sequence {} × {} = {}",
        cfg.tokens_per_step(),
        cfg.obs_tokens(),
        cfg.query_tokens(),
        cfg.seq_len,
        cfg.tokens_per_step(),
        cfg.seq_len * cfg.tokens_per_step()
    );
}

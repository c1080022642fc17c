//! `exo2egopose model-info`: parameter count per component and tokens per timestep of a model
//! config (a preset, optionally with a TOML file merged over it).

use std::path::PathBuf;

use anyhow::Context;
use models::exo2egopose::PRESETS;
use models::{Exo2EgoPoseConfig, ParamCounts};

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Preset (`paper`, `tiny`, or a Table 2 row such as `paper-no-gmm`, `tiny-glmm-transformer`).
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// TOML file with model config keys, merged over the preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print one JSON object with the per-component counts (integers) only.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = Exo2EgoPoseConfig::preset(&args.preset)
        .with_context(|| format!("--preset {} (known: {PRESETS:?})", args.preset))?;
    if let Some(path) = &args.config {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        cfg = Exo2EgoPoseConfig::merge_toml(&cfg, &text)
            .with_context(|| format!("config {}", path.display()))?;
    }
    let counts = models::exo2egopose::count_params(&cfg)?;
    if args.json {
        println!("{}", serde_json::to_string(&counts)?);
        return Ok(());
    }
    print_table(&args.preset, &cfg, &counts);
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

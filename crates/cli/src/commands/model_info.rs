//! `exo2egopose model-info [--method NAME]`: parameter count per component and tokens per
//! timestep of a method's config (default Exo2EgoPose): a preset, optionally with experiment files
//! (the `[model]` section of the file `train --config` reads) and `--set model.key=value` merged
//! over it — the same merge as `train`. For the other methods the components are the method's
//! top-level modules (`backbone` = the shared backbone); AR-VRM's retrieval bank is listed apart,
//! as it is fitted, not trained.

use std::path::PathBuf;

use models::{Exo2EgoPoseConfig, MethodConfig, ParamCounts};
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
    /// The method, one of the registry's (docs/methods.md; default `exo2egopose`).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(models::methods::METHODS))]
    pub method: Option<String>,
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
    let method = args.method.clone().unwrap_or_else(|| Exo2EgoPoseConfig::NAME.to_string());
    if method != Exo2EgoPoseConfig::NAME {
        return super::with_method!(method.as_str(), other_method(&preset, &layers, args.json));
    }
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

/// Counts of any method: parameters per top-level module, the fitted (untrained) bank apart.
fn other_method<C: MethodConfig>(preset: &str, layers: &[Layer], json: bool) -> anyhow::Result<()> {
    let cfg = resolve_experiment::<C>(preset, layers)?.config.model;
    let model = cfg.init(&train::device::DeviceSpec::Cpu.device()?)?;
    let mut groups: Vec<(String, usize)> = Vec::new();
    for (name, shape) in models::checkpoint::tensor_names(&model) {
        let top = name.split('.').next().unwrap_or(&name).to_string();
        let n: usize = shape.iter().product();
        match groups.iter_mut().find(|g| g.0 == top) {
            Some(g) => g.1 += n,
            None => groups.push((top, n)),
        }
    }
    let fitted = |g: &str| g.starts_with("bank_");
    let trainable: usize = groups.iter().filter(|g| !fitted(&g.0)).map(|g| g.1).sum();
    let bank: usize = groups.iter().filter(|g| fitted(&g.0)).map(|g| g.1).sum();
    if json {
        let mut obj = serde_json::Map::new();
        for (g, n) in &groups {
            obj.insert(g.clone(), (*n).into());
        }
        obj.insert("total_trainable".into(), trainable.into());
        obj.insert("fitted_bank".into(), bank.into());
        println!("{}", serde_json::Value::Object(obj));
        return Ok(());
    }
    println!("model: {}, preset {preset}", C::NAME);
    for (g, n) in groups.iter().filter(|g| !fitted(&g.0)) {
        println!("  {g:<16} {n:>12}  ({:.3} M)", *n as f64 / 1e6);
    }
    println!("  {:<16} {trainable:>12}  ({:.3} M)", "total_trainable", trainable as f64 / 1e6);
    if bank > 0 {
        println!(
            "  {:<16} {bank:>12}  (retrieval bank: fitted from the training split, not trained)",
            "fitted_bank"
        );
    }
    Ok(())
}

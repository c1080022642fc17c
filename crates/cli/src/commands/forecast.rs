//! `exo2egopose forecast --run RUN --episode DIR --t T [--png OUT] [--json]`: the next T̄ poses of
//! one episode from the history ending at frame T (`train::forecast::forecast_at`). Prints the
//! instruction, the last observation and the forecast (mm, ego camera of each future frame);
//! `--png` draws the forecast and the ground truth over the ego frames t+k and the exo view.

use std::path::PathBuf;

use anyhow::Context;
use models::MethodConfig;
use train::data::{Dims, FeatureSource, SplitData};
use train::forecast::{forecast_at, overlay_figure};
use train::trainer::{Which, load_run_model, run_method};

use super::with_method;

/// Arguments of `forecast`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory (from `train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Episode directory (`<benchmark>/episodes/<id>`), or an episode id of the run's benchmark;
    /// its features come from the run's feature cache.
    #[arg(long)]
    pub episode: PathBuf,
    /// The last observed frame.
    #[arg(long)]
    pub t: usize,
    /// Write the overlay figure here (PNG).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Print the forecast as JSON (`pred`, `pred_valid`, `gt`, mm) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also write the forecast as a one-sample forecast file (`docs/forecast-format.md`; needs
    /// the T̄ future frames inside the episode).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Device (`cpu`, `cuda:N`, `wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Write a rerun recording of the observed window, the forecast and the ground truth here
    /// (`.rrd`; needs a build with `--features rerun`, docs/viewer.md).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// Upscaling of the frames in the figure.
    #[arg(long, default_value_t = 4)]
    pub scale: u32,
}

fn fmt_joint(p: [f32; 3]) -> String {
    format!("({:7.1}, {:7.1}, {:7.1})", p[0], p[1], p[2])
}

/// One episode (a directory, or an id of the run's benchmark) as a one-episode split with the
/// run's feature source (`forecast`, `stream`).
pub fn episode_data<C: MethodConfig>(
    cfg: &train::trainer::Experiment<C>,
    episode: &std::path::Path,
) -> anyhow::Result<SplitData> {
    let ep_dir = if episode.is_dir() {
        episode.to_path_buf()
    } else {
        PathBuf::from(&cfg.data.benchmark).join("episodes").join(episode)
    };
    let ep = datasets::format::read_episode(&ep_dir)
        .with_context(|| format!("reading episode {}", episode.display()))?;
    // The benchmark is the episode directory's grandparent (`<bench>/episodes/<id>`), else the run's.
    let bench = ep_dir
        .parent()
        .and_then(|p| p.parent())
        .filter(|b| b.join("manifest.json").is_file())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(&cfg.data.benchmark));
    let source = FeatureSource::from_config(&cfg.data.features, &PathBuf::from(&cfg.data.benchmark));
    Ok(SplitData::from_episodes("forecast", vec![ep], &source, &bench, Dims::of(cfg.model.data_needs()))?)
}

/// Runs `forecast` with the method of the run's config.
pub fn run(args: Args) -> anyhow::Result<()> {
    let method = run_method(&args.run)?;
    with_method!(method.as_str(), run_with(args))
}

fn run_with<C: MethodConfig>(args: Args) -> anyhow::Result<()> {
    if let Some(rrd) = &args.rrd {
        super::check_recording_target(rrd)?;
    }
    let device = args.device.parse::<train::device::DeviceSpec>()?.device()?;
    let rm = load_run_model::<C>(&args.run, Which::Best, &device)
        .with_context(|| format!("loading run {}", args.run.display()))?;
    let data = episode_data(&rm.config, &args.episode)?;
    let f = forecast_at(&rm.model, &data, 0, args.t, &device)?;
    if args.json {
        let pose = |p: &hands::Pose| p.iter().map(|j| j.to_vec()).collect::<Vec<_>>();
        let v = serde_json::json!({
            "episode": f.episode, "t": f.t, "history": f.history, "instruction": f.instruction,
            "units": "mm",
            "pred": f.pred.iter().map(pose).collect::<Vec<_>>(),
            "pred_valid": f.pred_valid.iter().map(|v| v.to_vec()).collect::<Vec<_>>(),
            "gt": f.gt.iter().map(|(p, _)| pose(p)).collect::<Vec<_>>(),
            "gt_valid": f.gt.iter().map(|(_, v)| v.to_vec()).collect::<Vec<_>>(),
            "last_obs": pose(&f.last_obs.0), "last_obs_valid": f.last_obs.1.to_vec(),
        });
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "episode {} t {} (history {} frames), instruction: {}",
            f.episode,
            f.t,
            f.history,
            f.instruction.as_deref().unwrap_or("(none)")
        );
        let w = [20usize, 41];
        let obs_joint = |j: usize| {
            if f.last_obs.1[j] { fmt_joint(f.last_obs.0[j]) } else { "(not observed)".to_string() }
        };
        println!("last observation: right wrist {} left wrist {}", obs_joint(w[0]), obs_joint(w[1]));
        println!("forecast (mm, ego camera of each frame):");
        for (k, p) in f.pred.iter().enumerate() {
            let gt = f.gt.get(k).map_or_else(String::new, |(g, v)| {
                let e = |j: usize| {
                    if v[j] {
                        format!(
                            "{:.1}",
                            hands::camera::norm(std::array::from_fn(|c| f64::from(p[j][c] - g[j][c])))
                        )
                    } else {
                        "—".into()
                    }
                };
                format!("   |wrist error| R {} L {}", e(20), e(41))
            });
            println!("  t+{:<2} right wrist {} left wrist {}{gt}", k + 1, fmt_joint(p[20]), fmt_joint(p[41]));
        }
    }
    if let Some(out) = &args.out {
        anyhow::ensure!(
            f.gt.len() == f.pred.len(),
            "--out needs {} future frames after t = {} inside the episode",
            f.pred.len(),
            f.t
        );
        let ep = &data.episodes[0].episode;
        let sample = train::forecast::forecast_sample(ep, f.t, f.pred.clone(), Some(f.pred_valid.clone()));
        let meta = serde_json::json!({"method": models::methods::label(C::NAME), "run": args.run.display().to_string()});
        datasets::forecast_file::write_forecast_file(out, f.pred.len(), Some(&meta), &[sample])?;
        eprintln!("wrote {}", out.display());
    }
    if let Some(png) = &args.png {
        let h = f.pred.len();
        let img = overlay_figure(&data, 0, &f, &[1, h.div_ceil(2), h], args.scale.max(1))?;
        anyhow::ensure!(img.width > 0, "no future frame of t = {} inside the episode to draw on", args.t);
        datasets::image::write_png(png, &img)?;
        eprintln!(
            "wrote {} (rows: t+1, t+{}, t+{h}; forecast red/blue, ground truth green/yellow)",
            png.display(),
            h.div_ceil(2)
        );
    }
    if let Some(rrd) = &args.rrd {
        let ep = &data.episodes[0].episode;
        let first = f.t + 1 - f.history.max(1);
        let last = (f.t + f.pred.len()).min(ep.num_frames() - 1);
        super::write_recording(rrd, ep, first..=last, Some(&f))?;
    }
    Ok(())
}

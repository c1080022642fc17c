//! `exo2egopose tsne --run RUN --out FIG.png [--split val] [--samples N]`: the paper's Fig. 5 for
//! a trained Exo2EgoPose run — t-SNE maps of the decoded pose queries before GLMM, after its global
//! module and after both, each with the global (q'_v) and local (q'_f) Exo guidance — and, since
//! a picture alone cannot be checked, the distances behind it.
//!
//! Per evaluation sample (evenly spaced over the split) one point per group: the mean of its T̄
//! pose queries at the stage, its decoded video query q'_v, and the mean of its T̄ frame queries
//! q'_f (all C-dimensional, read at the sample's forecast position). Each column is its own t-SNE
//! (seeded, perplexity 30). The printed table gives, in the C-dimensional feature space, the
//! distance between the pose-query centroid and each guidance centroid divided by the pose
//! queries' spread (RMS distance to their centroid) at each stage: GLMM moving the pose features
//! towards the guidance, as the paper reads its figure, shows as falling ratios.

use std::path::PathBuf;

use anyhow::Context;
use datasets::chart::{ScatterPanel, ScatterPlot, save_png};
use eval::tsne::{TsneConfig, tsne_flat};
use models::{Exo2EgoPoseConfig, MethodConfig};
use train::data::{Dims, FeatureSource, SplitData, open_benchmark};
use train::forecast::split_samples;
use train::trainer::{Which, load_run_model, run_method};

/// Arguments of `tsne`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// An Exo2EgoPose run directory (with VER and CFER).
    #[arg(long)]
    pub run: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Split the samples come from.
    #[arg(long, default_value = "val")]
    pub split: String,
    /// Evaluation samples (evenly spaced over the split).
    #[arg(long, default_value_t = 400)]
    pub samples: usize,
    /// Checkpoint (`best` or `last`).
    #[arg(long, default_value = "best")]
    pub checkpoint: String,
    /// Benchmark directory (default: the run's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// t-SNE seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

const STAGES: [&str; 3] = ["before GLMM", "after GMM", "after GMM + LMM"];

/// Runs `tsne`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let method = run_method(&args.run)?;
    anyhow::ensure!(
        method == Exo2EgoPoseConfig::NAME,
        "{}: tsne needs an Exo2EgoPose run (this one trained `{method}`)",
        args.run.display()
    );
    let device = train::device::DeviceSpec::Cpu.device()?;
    let which = match args.checkpoint.as_str() {
        "best" => Which::Best,
        "last" => Which::Last,
        other => anyhow::bail!("--checkpoint must be `best` or `last`, not {other:?}"),
    };
    let rm = load_run_model::<Exo2EgoPoseConfig>(&args.run, which, &device)
        .with_context(|| format!("loading run {}", args.run.display()))?;
    let cfg = &rm.config;
    anyhow::ensure!(
        cfg.model.ver && cfg.model.cfer,
        "{}: Fig. 5 needs the video- and frame-level Exo queries (ver and cfer on)",
        args.run.display()
    );
    let bench_dir = args.data.clone().unwrap_or_else(|| PathBuf::from(&cfg.data.benchmark));
    let bench = open_benchmark(&bench_dir)?;
    let source = FeatureSource::from_config(&cfg.data.features, &bench_dir);
    let data = SplitData::load(&bench, &args.split, &source, Dims::of(cfg.model.data_needs()))?;
    let all = split_samples(&data);
    anyhow::ensure!(!all.is_empty(), "split `{}` has no evaluation sample", args.split);
    let n = args.samples.clamp(2, all.len());
    let picked: Vec<_> = (0..n).map(|i| all[i * all.len() / n]).collect();
    let spec = data.dims.spec;
    let c = cfg.model.hidden;
    // Per group, one C-vector per sample: stages 0..3, then q'_v, then mean q'_f.
    let mut feats: [Vec<f32>; 5] = Default::default();
    for chunk in picked.chunks(64) {
        let windows: Vec<_> =
            chunk.iter().map(|s| s.window(data.episodes[s.episode].episode.num_frames(), spec)).collect();
        let batch = data.host_batch(&windows).to_batch(&device);
        let st = rm.model.modulation_stages(&batch.inputs)?;
        let (Some(qv), Some(qf)) = (st.video_query, st.frame_queries) else {
            anyhow::bail!("the model returned no Exo queries");
        };
        let groups = [st.stages[0].clone(), st.stages[1].clone(), st.stages[2].clone(), qv, qf];
        for (g, t) in groups.into_iter().enumerate() {
            // [b, l, 1, c]
            let v = t
                .mean_dim(2)
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("reading the features: {e:?}"))?;
            let l = spec.len;
            for (bi, s) in chunk.iter().enumerate() {
                let p = s.position(spec);
                feats[g].extend_from_slice(&v[(bi * l + p) * c..(bi * l + p + 1) * c]);
            }
        }
    }
    println!(
        "[tsne] {} samples of `{}` ({}), C = {c}; centroid distance / pose-query spread:",
        n,
        args.split,
        rm.checkpoint.display()
    );
    println!("  {:<18} {:>14} {:>14}", "stage", "to q'_v", "to q'_f");
    let mut panels = Vec::new();
    for (k, stage) in STAGES.iter().enumerate() {
        let (dv, df) = (centroid_ratio(&feats[k], &feats[3], c), centroid_ratio(&feats[k], &feats[4], c));
        println!("  {stage:<18} {dv:>14.3} {df:>14.3}");
        let mut rows = feats[k].clone();
        rows.extend_from_slice(&feats[3]);
        rows.extend_from_slice(&feats[4]);
        let tc = TsneConfig { seed: args.seed, ..TsneConfig::default() };
        let out = tsne_flat(&rows, c, &tc).with_context(|| format!("t-SNE of the `{stage}` column"))?;
        let groups: Vec<usize> = (0..3).flat_map(|g| std::iter::repeat_n(g, n)).collect();
        panels.push(ScatterPanel { title: (*stage).to_string(), points: out.embedding, groups });
    }
    let plot = ScatterPlot {
        title: format!("t-SNE of the decoded pose queries and the Exo guidance ({} samples)", n),
        groups: vec![
            "pose queries".into(),
            "global guidance q'_v".into(),
            "local guidance q'_f (mean)".into(),
        ],
        panels,
        marker_radius: 2,
    };
    let img = plot.render(360, 360)?;
    save_png(&img, &args.out)?;
    println!("[tsne] wrote {}", args.out.display());
    Ok(())
}

/// ‖mean(a) − mean(b)‖ / RMS distance of the rows of `a` to their mean (rows of width `c`).
fn centroid_ratio(a: &[f32], b: &[f32], c: usize) -> f64 {
    let mean = |x: &[f32]| {
        let n = (x.len() / c).max(1) as f64;
        let mut m = vec![0f64; c];
        for row in x.chunks(c) {
            for (mi, v) in m.iter_mut().zip(row) {
                *mi += f64::from(*v) / n;
            }
        }
        m
    };
    let (ma, mb) = (mean(a), mean(b));
    let dist = ma.iter().zip(&mb).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let n = (a.len() / c).max(1) as f64;
    let spread = (a
        .chunks(c)
        .map(|r| r.iter().zip(&ma).map(|(v, m)| (f64::from(*v) - m).powi(2)).sum::<f64>())
        .sum::<f64>()
        / n)
        .sqrt();
    dist / spread.max(1e-12)
}

//! `exo2egopose extract`: runs the frozen encoders (CLIP text, MAE, DINOv2; paper §3.2) over a
//! benchmark directory and writes the feature cache (`encoders::cache`, `docs/encoders.md`).
//! Batched, with a progress bar and a frames/s figure; an interrupted run resumes where it
//! stopped; a cache written with other encoders, checkpoints, preprocessing or data is refused.

use std::path::PathBuf;

use anyhow::Context;
use encoders::indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use encoders::{
    CacheWriter, Device, EncoderSettings, EpisodeFrames, Frame, Preset, dataset_id, extract_episode,
};

/// Arguments of `extract`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Benchmark directory (with `manifest.json`), e.g. the output of `synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// Cache directory (created; an existing cache of the same spec is resumed).
    #[arg(long)]
    pub out: PathBuf,
    /// Encoder sizes: `paper` (CLIP B/32, MAE B/16, DINOv2 B/14) or `tiny` (MAE, DINOv2 and CLIP
    /// text pretrained on the synthetic benchmark, `crates/encoders/weights/`). Default: `paper`
    /// when a checkpoint is given, else `tiny`.
    #[arg(long)]
    pub preset: Option<String>,
    /// With `--preset tiny`: seeded random stand-ins instead of the committed pretrained tiny
    /// MAE, DINOv2 and CLIP text.
    #[arg(long)]
    pub random_encoders: bool,
    /// MAE checkpoint: HF safetensors (facebook/vit-mae-base) or `mae_pretrain_vit_base.pth`.
    #[arg(long)]
    pub mae: Option<PathBuf>,
    /// DINOv2 checkpoint: HF safetensors (facebook/dinov2-base) or torch-hub `dinov2_vitb14_pretrain.pth`.
    #[arg(long)]
    pub dinov2: Option<PathBuf>,
    /// CLIP checkpoint: HF safetensors (openai/clip-vit-base-patch32) or an OpenAI state dict.
    #[arg(long)]
    pub clip: Option<PathBuf>,
    /// DINOv2 input side in pixels (a multiple of 14; 196 gives 196 patches). Default: the preset's.
    #[arg(long)]
    pub dinov2_size: Option<usize>,
    /// Seed of the random stand-in weights (encoders without a checkpoint).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frames per forward pass.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Only the episodes of shard K of N (by episode id, as `prepare --shard`): several machines
    /// can fill one cache directory; a last `extract` without `--shard` lists every episode.
    #[arg(long, value_parser = |s: &str| s.parse::<datasets::prepare::Shard>())]
    pub shard: Option<datasets::prepare::Shard>,
    /// Only the episodes of this split (default: every episode of the manifest).
    #[arg(long)]
    pub split: Option<String>,
}

impl Args {
    /// The tiny encoders over every episode of `data` into `out` (the demo's and the tables'
    /// cache): the committed pretrained tiny MAE, DINOv2 and CLIP text, or their seeded random stand-ins.
    pub fn tiny(data: PathBuf, out: PathBuf, random_encoders: bool) -> Self {
        Args {
            data,
            out,
            preset: Some("tiny".into()),
            random_encoders,
            mae: None,
            dinov2: None,
            clip: None,
            dinov2_size: None,
            seed: 0,
            batch: 32,
            split: None,
            shard: None,
        }
    }
}

/// Runs `extract`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let any_ckpt = args.mae.is_some() || args.dinov2.is_some() || args.clip.is_some();
    let preset: Preset = match &args.preset {
        Some(p) => p.parse()?,
        None if any_ckpt => Preset::Paper,
        None => Preset::Tiny,
    };
    let bench = datasets::Benchmark::open(&args.data)
        .with_context(|| format!("opening benchmark {}", args.data.display()))?;
    let ids: Vec<String> = match &args.split {
        Some(s) => bench.split(s).to_vec(),
        None => bench.manifest.episodes.iter().map(|e| e.id.clone()).collect(),
    };
    let ids: Vec<String> = match args.shard {
        Some(shard) => ids.into_iter().filter(|id| shard.owns(id)).collect(),
        None => ids,
    };
    if ids.is_empty() {
        anyhow::bail!("{}: no episodes to extract", args.data.display());
    }
    // The tiny preset's encoders default to the committed pretrained checkpoints.
    let (mut mae, mut dinov2, mut clip) = (args.mae.clone(), args.dinov2.clone(), args.clip.clone());
    if preset == Preset::Tiny && !args.random_encoders && mae.is_none() && dinov2.is_none() && clip.is_none()
    {
        let ck = encoders::pretrain::committed_tiny_checkpoints()?;
        (mae, dinov2, clip) = (Some(ck.mae), Some(ck.dinov2), Some(ck.clip_text));
    }
    let settings =
        EncoderSettings { preset, mae, dinov2, clip, seed: args.seed, dinov2_input: args.dinov2_size };
    let device = Device::flex();
    let t_load = std::time::Instant::now();
    let set = settings.load(&device).context("loading the encoders")?;
    let spec = set.cache_spec(dataset_id(&args.data)?);
    eprintln!(
        "encoders ({preset:?}): MAE {} tokens × {}, DINOv2 {} tokens × {}, CLIP text {}; loaded in {:.1} s",
        spec.mae.tokens,
        spec.mae.dim,
        spec.dinov2.tokens,
        spec.dinov2.dim,
        spec.clip.dim,
        t_load.elapsed().as_secs_f64()
    );
    let mut writer = CacheWriter::create_or_resume(&args.out, spec)
        .with_context(|| format!("feature cache {}", args.out.display()))?;
    if !writer.removed_temporaries().is_empty() {
        let names: Vec<String> =
            writer.removed_temporaries().iter().map(|p| p.display().to_string()).collect();
        println!(
            "removed {} temporary file(s) of an interrupted extraction: {}",
            names.len(),
            names.join(", ")
        );
    }

    // Episodes still to do (resume skips complete ones).
    let mut todo = Vec::new();
    let mut skipped = 0usize;
    for id in &ids {
        if writer.has_episode(id) {
            skipped += 1;
            continue;
        }
        let ep = bench.load_episode(id).with_context(|| format!("episode {id}"))?;
        let frames = EpisodeFrames {
            id: id.clone(),
            ego: (0..ep.num_frames()).map(|t| ep.ego_frame_path(t)).collect(),
            exo: (0..ep.meta.exo.len())
                .map(|v| (0..ep.meta.exo[v].num_frames).map(|t| ep.exo_frame_path(v, t)).collect())
                .collect(),
            instructions: ep.meta.instructions.iter().map(|i| i.text.clone()).collect(),
        };
        todo.push(frames);
    }
    let total: usize = todo.iter().map(EpisodeFrames::num_frames).sum();
    let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} frames {per_sec} eta {eta} {msg}") {
        bar.set_style(style);
    }
    let t0 = std::time::Instant::now();
    let mut frames_done = 0usize;
    for ep in &todo {
        bar.set_message(ep.id.clone());
        let feats = extract_episode(&set, ep, args.batch, &Frame::read, &mut |n| {
            frames_done += n;
            bar.inc(n as u64);
        })
        .with_context(|| format!("extracting episode {}", ep.id))?;
        writer.write_episode(&feats).with_context(|| format!("writing episode {}", ep.id))?;
    }
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    let fps = if secs > 0.0 { frames_done as f64 / secs } else { 0.0 };
    println!(
        "extracted {} episodes ({} already in the cache), {} frames in {:.1} s: {:.1} frames/s -> {}",
        todo.len(),
        skipped,
        frames_done,
        secs,
        fps,
        args.out.display()
    );
    Ok(())
}

//! `exo2egopose pretrain-encoders --data DIR --out DIR`: trains the `tiny` MAE (masked-patch
//! reconstruction) and the `tiny` DINOv2 (DINO self-distillation) on the ego and exo frames of
//! a benchmark's training split, then the `tiny` CLIP text tower (CLIP's contrastive loss against
//! the frozen new MAE's features of the ego frames each instruction describes;
//! `encoders::pretrain`, `docs/encoders.md`), and writes `DIR/mae_tiny.safetensors`,
//! `DIR/dinov2_tiny.safetensors`, `DIR/clip_text_tiny.safetensors` (loadable as
//! `extract --mae/--dinov2/--clip`) and `DIR/pretrain.json` (settings and loss curves). The same
//! data and seed give the same weights.

use std::path::PathBuf;

use anyhow::Context;
use encoders::Frame;
use encoders::pretrain::{
    CaptionedFrames, ClipTextPretrainConfig, DinoPretrainConfig, MaePretrainConfig, pretrain_clip_text,
    pretrain_dinov2, pretrain_mae,
};

/// Arguments of `pretrain-encoders`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Benchmark directory (e.g. the output of `synth`).
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory (created; existing checkpoints in it are replaced atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Split whose frames are used.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Seed of both encoders' initialisation, frame order, masks and augmentations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// MAE optimiser steps.
    #[arg(long, default_value_t = MaePretrainConfig::default().steps)]
    pub mae_steps: usize,
    /// DINOv2 optimiser steps.
    #[arg(long, default_value_t = DinoPretrainConfig::default().steps)]
    pub dino_steps: usize,
    /// CLIP text optimiser steps.
    #[arg(long, default_value_t = ClipTextPretrainConfig::default().steps)]
    pub clip_steps: usize,
}

/// Runs `pretrain-encoders`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bench = datasets::Benchmark::open(&args.data)
        .with_context(|| format!("opening benchmark {}", args.data.display()))?;
    let mut paths = Vec::new();
    // Each instruction with the ego frames it is active on (indices into `paths`).
    let mut captions = Vec::new();
    for id in bench.split(&args.split) {
        let ep = bench.load_episode(id)?;
        let first = paths.len();
        paths.extend((0..ep.num_frames()).map(|t| ep.ego_frame_path(t)));
        captions.extend(ep.meta.instructions.iter().map(|ins| CaptionedFrames {
            text: ins.text.clone(),
            frames: (ins.start..=ins.end.min(ep.num_frames().saturating_sub(1))).map(|t| first + t).collect(),
        }));
        for (v, exo) in ep.meta.exo.iter().enumerate() {
            paths.extend((0..exo.num_frames).map(|t| ep.exo_frame_path(v, t)));
        }
    }
    anyhow::ensure!(!paths.is_empty(), "{}: split `{}` has no frames", args.data.display(), args.split);
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let read = |i: usize| Frame::read(&paths[i]);
    let t0 = std::time::Instant::now();
    let mae = MaePretrainConfig { steps: args.mae_steps, seed: args.seed, ..MaePretrainConfig::default() };
    let mae_path = args.out.join("mae_tiny.safetensors");
    let every = (mae.steps / 10).max(1);
    let mae_report = pretrain_mae(&mae, paths.len(), &read, &mae_path, &mut |s, l| {
        if (s + 1) % every == 0 {
            println!("MAE step {}/{}: loss {l:.4}", s + 1, mae.steps);
        }
    })?;
    let t_mae = t0.elapsed().as_secs_f64();
    let dino =
        DinoPretrainConfig { steps: args.dino_steps, seed: args.seed, ..DinoPretrainConfig::default() };
    let dino_path = args.out.join("dinov2_tiny.safetensors");
    let every = (dino.steps / 10).max(1);
    let dino_report = pretrain_dinov2(&dino, paths.len(), &read, &dino_path, &mut |s, l| {
        if (s + 1) % every == 0 {
            println!("DINO step {}/{}: loss {l:.4}", s + 1, dino.steps);
        }
    })?;
    let t_dino = t0.elapsed().as_secs_f64();
    let clip = ClipTextPretrainConfig {
        steps: args.clip_steps,
        seed: args.seed,
        ..ClipTextPretrainConfig::default()
    };
    let clip_path = args.out.join("clip_text_tiny.safetensors");
    let image_encoder = mae.encoder.load(&mae_path, None, &encoders::Device::flex())?;
    let every = (clip.steps / 10).max(1);
    let clip_report =
        pretrain_clip_text(&clip, &captions, &read, &image_encoder, &clip_path, &mut |s, l| {
            if (s + 1) % every == 0 {
                println!("CLIP text step {}/{}: loss {l:.4}", s + 1, clip.steps);
            }
        })?;
    let t_all = t0.elapsed().as_secs_f64();
    let report = serde_json::json!({
        "data": args.data.display().to_string(), "split": args.split, "frames": paths.len(), "seed": args.seed,
        "mae": {"steps": mae.steps, "batch": mae.batch, "lr": mae.lr, "mask_ratio": mae.mask_ratio,
                "decoder_dim": mae.decoder_dim, "decoder_depth": mae.decoder_depth, "loss": mae_report.losses},
        "dinov2": {"steps": dino.steps, "batch": dino.batch, "lr": dino.lr, "prototypes": dino.prototypes,
                   "teacher_temp": dino.teacher_temp, "student_temp": dino.student_temp,
                   "momentum": dino.momentum, "loss": dino_report.losses},
        "clip_text": {"steps": clip.steps, "batch": clip.batch, "lr": clip.lr, "captions": captions.len(),
                      "frames": clip_report.frames, "image_features": "frozen tiny MAE, CLS and every patch token",
                      "loss": clip_report.losses},
    });
    let json_path = args.out.join("pretrain.json");
    util::fsio::write_atomic(&json_path, format!("{}\n", serde_json::to_string_pretty(&report)?).as_bytes())
        .with_context(|| format!("writing {}", json_path.display()))?;
    println!(
        "pretrained on {} frames in {t_all:.1} s (MAE {t_mae:.1} s, DINO {:.1} s, CLIP text {:.1} s): {}, {}, {}",
        paths.len(),
        t_dino - t_mae,
        t_all - t_dino,
        mae_path.display(),
        dino_path.display(),
        clip_path.display()
    );
    Ok(())
}

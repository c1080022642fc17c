//! `exo2egopose viz`: one frame of an episode, ego and exo views side by side, with the ground-truth
//! joints (projected with the stored cameras) on top.

use anyhow::Context;
use datasets::Benchmark;
use std::path::PathBuf;

/// Arguments of `viz`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Benchmark directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Episode id (default: the first episode of the manifest).
    #[arg(long)]
    pub episode: Option<String>,
    /// Ego frame index.
    #[arg(long, default_value_t = 0)]
    pub t: usize,
    /// Upscaling factor of the frames.
    #[arg(long, default_value_t = 4)]
    pub scale: u32,
    /// Output PNG (must not exist).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `viz`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bench = Benchmark::open(&args.data)?;
    let id = match &args.episode {
        Some(id) => id.clone(),
        None => {
            bench.manifest.episodes.first().map(|e| e.id.clone()).context("the benchmark has no episodes")?
        }
    };
    let ep = bench.load_episode(&id)?;
    anyhow::ensure!(
        args.t < ep.num_frames(),
        "--t {} is past the last frame {} of episode {id}",
        args.t,
        ep.num_frames() - 1
    );
    anyhow::ensure!(!args.out.exists(), "{} exists; choose another --out", args.out.display());
    let gt = datasets::synth::JOINT_RGB.map(|c| c.map(|x| x / 2 + 127));
    let img = datasets::draw::overlay(
        &ep,
        args.t,
        args.scale.max(1),
        &[(&ep.poses[args.t], &ep.valid[args.t], gt)],
    )?;
    datasets::image::write_png(&args.out, &img)?;
    let text = ep.instruction_at(args.t).map(|s| s.text.as_str()).unwrap_or("(no instruction)");
    let valid = ep.valid[args.t].iter().filter(|v| **v).count();
    println!("{}: episode {id}, frame {}, \"{text}\", {valid}/42 joints valid", args.out.display(), args.t);
    Ok(())
}

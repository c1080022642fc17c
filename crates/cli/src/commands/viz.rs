//! `exo2egopose viz`: one frame of an episode, ego and exo views side by side, with the ground-truth
//! joints (projected with the stored cameras) on top (`--out PNG`); and/or the whole episode as a
//! rerun recording (`--rrd FILE`, cargo feature `rerun`).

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
    #[arg(long, required_unless_present = "rrd")]
    pub out: Option<PathBuf>,
    /// Write a rerun recording of the whole episode here (`.rrd`, must not exist; needs a build
    /// with `--features rerun`, docs/viewer.md).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
}

/// Runs `viz`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(rrd) = &args.rrd {
        super::check_recording_target(rrd)?;
    }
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
    let text = ep.instruction_at(args.t).map(|s| s.text.as_str()).unwrap_or("(no instruction)");
    let valid = ep.valid[args.t].iter().filter(|v| **v).count();
    if let Some(out) = &args.out {
        anyhow::ensure!(!out.exists(), "{} exists; choose another --out", out.display());
        let gt = datasets::synth::JOINT_RGB.map(|c| c.map(|x| x / 2 + 127));
        let img = datasets::draw::overlay(
            &ep,
            args.t,
            args.scale.max(1),
            &[(&ep.poses[args.t], &ep.valid[args.t], gt)],
        )?;
        datasets::image::write_png(out, &img)?;
        println!("{}: episode {id}, frame {}, \"{text}\", {valid}/42 joints valid", out.display(), args.t);
    }
    if let Some(rrd) = &args.rrd {
        super::write_recording(rrd, &ep, 0..=ep.num_frames() - 1, None)?;
    }
    Ok(())
}

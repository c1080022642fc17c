//! `exo2egopose synth`: generate the synthetic ego-exo benchmark (docs/design.md §6).

use anyhow::Context;
use datasets::synth::{SynthConfig, ValidityRule, generate};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;

/// Arguments of `synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output benchmark directory (must not exist, or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of episodes (split 70/15/15 into train/val/test).
    #[arg(long, default_value_t = SynthConfig::default().episodes)]
    pub episodes: usize,
    /// Seed: the same seed gives byte-identical output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Width = height of the rendered frames, pixels.
    #[arg(long, default_value_t = SynthConfig::default().image_size)]
    pub image_size: u32,
    /// Frames per second.
    #[arg(long, default_value_t = SynthConfig::default().fps)]
    pub fps: f64,
    /// Number of static exo cameras (1 or 2).
    #[arg(long, default_value_t = 1)]
    pub exo_views: usize,
    /// Which joints are annotated valid: `ego` (where the ego image shows them, as
    /// AssemblyHands) or `multi-view` (where any view shows them, as Ego-Exo4D).
    #[arg(long, default_value = "ego")]
    pub validity: ValidityRule,
}

impl Args {
    /// The generator config these flags select.
    pub fn config(&self) -> SynthConfig {
        SynthConfig {
            episodes: self.episodes,
            seed: self.seed,
            image_size: self.image_size,
            fps: self.fps,
            exo_views: self.exo_views,
            validity: self.validity,
            ..SynthConfig::default()
        }
    }
}

/// Runs `synth`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = args.config();
    let tty = std::io::stderr().is_terminal();
    let t0 = std::time::Instant::now();
    let progress = move |done: usize, total: usize| {
        if tty {
            eprint!("\r  generating episodes {done}/{total}");
            let _ = std::io::stderr().flush();
        } else if done == total || done.is_multiple_of(10) {
            eprintln!("  generated {done}/{total} episodes");
        }
    };
    let summary =
        generate(&args.out, &cfg, &progress).with_context(|| format!("synth into {}", args.out.display()))?;
    if tty {
        eprintln!();
    }
    println!(
        "synthetic benchmark: {} episodes, seed {}, {}×{} px, {} fps, {} exo view(s), validity {} → {} ({:.1} s)",
        cfg.episodes,
        cfg.seed,
        cfg.image_size,
        cfg.image_size,
        cfg.fps,
        cfg.exo_views,
        cfg.validity.name(),
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    println!("{summary}");
    Ok(())
}

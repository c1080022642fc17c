//! Generates a small synthetic benchmark and writes overlay previews of one episode (ego + exo
//! frames with the ground-truth joints projected on top), as used for `docs/images/`.
//!
//! `cargo run -p datasets --release --example synth_preview -- OUT_DIR [SEED] [EPISODE] [FRAMES...]`

use datasets::synth::{JOINT_RGB, SynthConfig, generate};
use datasets::{Benchmark, draw, image};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = PathBuf::from(args.first().ok_or("usage: synth_preview OUT_DIR [SEED] [EPISODE] [FRAMES...]")?);
    let seed: u64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let episode = args.get(2).cloned().unwrap_or_else(|| "ep0000".into());
    let frames: Vec<usize> = args.iter().skip(3).map(|s| s.parse()).collect::<Result<_, _>>()?;
    let data = out.join("bench");
    let cfg = SynthConfig { episodes: 8, seed, ..SynthConfig::default() };
    let summary = generate(&data, &cfg, &|_, _| {})?;
    println!("{summary}");
    let bench = Benchmark::open(&data)?;
    let ep = bench.load_episode(&episode)?;
    let frames =
        if frames.is_empty() { vec![0, ep.num_frames() / 3, 2 * ep.num_frames() / 3] } else { frames };
    for t in frames {
        let gt = JOINT_RGB.map(|c| c.map(|x| x / 2 + 127));
        let img = draw::overlay(&ep, t, 4, &[(&ep.poses[t], &ep.valid[t], gt)])?;
        let path = out.join(format!("{episode}_{t:03}.png"));
        image::write_png(&path, &img)?;
        let text = ep.instruction_at(t).map(|s| s.text.as_str()).unwrap_or("-");
        println!("{}: \"{text}\"", path.display());
    }
    Ok(())
}

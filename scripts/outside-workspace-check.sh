#!/usr/bin/env bash
# Builds and runs a program in a workspace of its own that depends on this repository's
# `models`, `train` and `datasets` crates by path, as a researcher's project would: without this
# workspace's `[patch.crates-io]`, so against the registry's burn-flex. The program generates a
# 4-episode synthetic benchmark and trains Exo2EgoPose (`tiny`) for two steps through
# `train::trainer::train`, with dropout on (the kernels crate's masks) and the attention,
# LayerNorm and GELU nodes of the `kernels` crate, then prints the logged losses.
#
#   bash scripts/outside-workspace-check.sh [DIR]     # default DIR: target/outside-workspace
#
# The first build compiles burn and its dependencies again in DIR (several minutes on 2 cores).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
dir="${1:-$repo/target/outside-workspace}"
mkdir -p "$dir/src"

cat >"$dir/Cargo.toml" <<EOF
[package]
name = "outside-workspace"
version = "0.0.0"
edition = "2024"
publish = false

[dependencies]
models = { path = "$repo/crates/models" }
train = { path = "$repo/crates/train" }
datasets = { path = "$repo/crates/datasets" }

[profile.dev.package."*"]
opt-level = 3

[workspace]
EOF

cat >"$dir/src/main.rs" <<'EOF'
//! Two training steps of Exo2EgoPose (`tiny`) from a workspace outside the project's.
use models::Exo2EgoPoseConfig;
use train::config::Layer;
use train::progress::ProgressMode;
use train::trainer::{TrainOptions, resolve_experiment, train};

fn main() {
    let dir = std::env::current_dir().expect("cwd").join("run");
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let synth = datasets::synth::SynthConfig { episodes: 4, seed: 5, image_size: 32, ..Default::default() };
    datasets::synth::generate(&data, &synth, &|_, _| {}).expect("synthetic benchmark");
    let layers = [
        format!("data.benchmark={:?}", data.display().to_string()),
        "data.features=\"on-the-fly\"".to_string(),
        "data.batch_size=4".to_string(),
        "train.max_steps=2".to_string(),
        "train.log_every=1".to_string(),
    ]
    .into_iter()
    .map(Layer::Set)
    .collect::<Vec<_>>();
    let config = resolve_experiment::<Exo2EgoPoseConfig>("tiny", &layers).expect("config");
    let out = train(&TrainOptions {
        run: dir.join("exo2egopose"),
        config: Some(config),
        resume: false,
        progress: ProgressMode::Quiet,
        stop_after_steps: None,
    })
    .expect("train");
    assert!(out.finished && out.global_step == 2, "two steps");
    let metrics = std::fs::read_to_string(dir.join("exo2egopose/metrics.jsonl")).expect("metrics");
    for line in metrics.lines().filter(|l| l.contains("\"train\"")) {
        println!("{line}");
    }
    println!("outside workspace: trained {} steps", out.global_step);
}
EOF

cd "$dir"
cargo run --quiet
# The same two steps in this workspace (`exo2egopose synth --out D --episodes 4 --seed 5
# --image-size 32`, then `exo2egopose train --preset tiny --data D --features on-the-fly --set
# data.batch_size=4 --set train.max_steps=2 --set train.log_every=1`) write the same file.
sha256sum run/exo2egopose/checkpoints/last/model.safetensors
# The registry's burn-flex, not the project's patched copy.
if grep -A2 '^name = "burn-flex"' Cargo.lock | grep -q 'source = "registry'; then
  echo "outside workspace: burn-flex from the registry"
else
  echo "error: the outside workspace did not take burn-flex from the registry" >&2
  exit 1
fi

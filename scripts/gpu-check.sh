#!/usr/bin/env bash
# Every GPU check in one run, for the day a machine with an NVIDIA GPU is at hand
# (docs/performance.md, "The GPU code paths"). Writes OUT/results.json (and one log per step) and
# is sized to finish in under 10 minutes on one GPU with a warm cargo cache.
#
#   bash scripts/gpu-check.sh [OUT]           # OUT defaults to target/gpu-check
#
# Needs cargo and a Python with a CUDA PyTorch ($PYTHON, default python3). The `libtorch` feature
# links that PyTorch's libtorch (torch-sys 0.22 is written against 2.9.0; another version is
# tried with LIBTORCH_BYPASS_VERSION_CHECK=1 and the build step records whether it worked).
# Steps, each with its own time limit; a failed step is recorded and the next one runs:
#   build        cargo build --release, features wgpu + libtorch (the CUDA route that builds offline)
#   equivalence  crates/train/tests/backends.rs on libtorch-cuda:0 and on wgpu (the GPU's Vulkan)
#   bench        `exo2egopose bench --device D` on tiny and paper against
#                `scripts/pytorch_model.py bench --train --device cuda` (the training step)
#   parallel     with two GPUs or more: a short `train --devices libtorch-cuda:0,libtorch-cuda:1`
set -uo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/gpu-check}"
mkdir -p "$out"
py="${PYTHON:-python3}"
steps="$out/steps.tsv"
: > "$steps"

# step NAME LIMIT_S CMD…: runs CMD with its output in OUT/NAME.log; records rc and seconds.
step() {
    local name="$1" limit="$2"
    shift 2
    local t0 rc
    t0=$(date +%s%N)
    echo "== $name (limit ${limit}s)"
    timeout "$limit" "$@" > "$out/$name.log" 2>&1
    rc=$?
    printf '%s\t%s\t%s\n' "$name" "$rc" "$(( $(date +%s%N) - t0 ))" >> "$steps"
    echo "   rc $rc"
    tail -n 3 "$out/$name.log" | sed 's/^/   /'
    return $rc
}

torch_lib="$("$py" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))')" || {
    echo "no PyTorch in $py" >&2
    exit 1
}
torch_version="$("$py" -c 'import torch; print(torch.__version__.split("+")[0])')"
export LIBTORCH_USE_PYTORCH=1
[ "$torch_version" = "2.9.0" ] || export LIBTORCH_BYPASS_VERSION_CHECK=1
export PATH="$(dirname "$(command -v "$py")"):$PATH"
export LD_LIBRARY_PATH="$torch_lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
gpus="$("$py" -c 'import torch; print(torch.cuda.device_count())')"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader > "$out/gpus.txt" 2>&1 || true

features=wgpu,libtorch
bin=target/release/exo2egopose
step patch 120 bash scripts/patch-burn-flex.sh \
    && step build 420 cargo build --release -p exo2egopose --features "$features" \
    && step build-tests 240 cargo test --release -p train --features "$features" --test backends --no-run

for dev in libtorch-cuda:0 wgpu; do
    name="equivalence-${dev//:/-}"
    EXO2EGOPOSE_TEST_DEVICE="$dev" step "$name" 120 \
        cargo test --release -p train --features "$features" --test backends -- --test-threads=1 --nocapture
done

for preset in tiny paper; do
    for dev in libtorch-cuda:0 wgpu; do
        step "bench-$preset-${dev//:/-}" 90 "$bin" bench --preset "$preset" --device "$dev" --skip-encoders --json
    done
    step "bench-$preset-pytorch-cuda" 90 "$py" scripts/pytorch_model.py bench --train --config "$preset" --device cuda
done

if [ "${gpus:-0}" -ge 2 ]; then
    data="$out/synth"
    step parallel-data 60 "$bin" synth --out "$data" --episodes 8 --image-size 32 --seed 0 \
        && step parallel-train 120 "$bin" train --preset tiny --data "$data" --out "$out/run-parallel" \
            --devices libtorch-cuda:0,libtorch-cuda:1 --set data.features=on-the-fly \
            --set train.max_steps=20 --set data.batch_size=16
fi

"$py" - "$out" "$torch_version" "$gpus" <<'EOF'
import json, os, sys
out, torch_version, gpus = sys.argv[1], sys.argv[2], int(sys.argv[3] or 0)
steps = {}
for line in open(os.path.join(out, "steps.tsv")):
    name, rc, ns = line.rstrip("\n").split("\t")
    log = open(os.path.join(out, name + ".log"), errors="replace").read()
    entry = {"rc": int(rc), "seconds": round(int(ns) / 1e9, 1)}
    if name.startswith("bench-"):
        start = log.find("{")
        try:
            entry["report"] = json.loads(log[start:]) if start >= 0 else None
        except json.JSONDecodeError:
            entry["report"] = None
    else:
        entry["tail"] = log.splitlines()[-12:]
    steps[name] = entry
ratios = {}
for preset in ("tiny", "paper"):
    torch_ms = (steps.get(f"bench-{preset}-pytorch-cuda", {}).get("report") or {}).get("train_step_ms", {})
    for dev in ("libtorch-cuda-0", "wgpu"):
        ours = (steps.get(f"bench-{preset}-{dev}", {}).get("report") or {}).get("train_step_ms", {})
        if ours.get("median_ms") and torch_ms.get("median_ms"):
            ratios[f"{preset} {dev}"] = round(torch_ms["median_ms"] / ours["median_ms"], 3)
gpu_names = open(os.path.join(out, "gpus.txt")).read().strip().splitlines()
res = {"gpus": gpu_names, "cuda_devices": gpus, "torch": torch_version, "steps": steps,
       "train_step_speed_vs_pytorch_cuda": ratios}
tmp = os.path.join(out, "results.json.tmp")
with open(tmp, "w") as f:
    json.dump(res, f, indent=1)
os.replace(tmp, os.path.join(out, "results.json"))
print(json.dumps({"ok": all(s["rc"] == 0 for s in steps.values()), "train_step_speed_vs_pytorch_cuda": ratios}))
EOF

#!/usr/bin/env bash
# The backend-equivalence test (crates/train/tests/backends.rs) on a backend other than the CPU
# one: Exo2EgoPose `tiny`'s forward, loss terms and gradients, two trainer steps, and checkpoints
# crossing backends, against flex. docs/performance.md ("The GPU code paths") gives the figures.
#
#   bash scripts/backends-check.sh wgpu [--software]
#       wgpu on the machine's adapter; with --software, or where there is none, on Mesa's software
#       Vulkan (lavapipe; the script installs Debian's mesa-vulkan-drivers if it is missing and
#       it may).
#   bash scripts/backends-check.sh libtorch [DEVICE]
#       burn's LibTorch backend linked against the libtorch of PyTorch 2.9.0 from PyPI, installed
#       into target/torch-venv (the CUDA route that builds offline). DEVICE is a --device string:
#       `libtorch` (LibTorch's CPU kernels, the default) or `libtorch-cuda:0` on a GPU machine.
#
# Prints the test's report and exits with its status.
set -euo pipefail
cd "$(dirname "$0")/.."

backend="${1:-}"
shift || true
case "$backend" in
wgpu)
    lvp=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
    if [ ! -f "$lvp" ] && command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
        apt-get install -y -q mesa-vulkan-drivers libvulkan1 >/dev/null
    fi
    if [ "${1:-}" = "--software" ]; then
        [ -f "$lvp" ] || { echo "no lavapipe ICD at $lvp (install mesa-vulkan-drivers)" >&2; exit 1; }
        export VK_ICD_FILENAMES="$lvp"
        echo "wgpu pinned to lavapipe ($lvp)"
    fi
    # wgpu probes for a Wayland display and complains without a runtime directory.
    export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
    export EXO2EGOPOSE_TEST_DEVICE="${EXO2EGOPOSE_TEST_DEVICE:-wgpu}"
    features=wgpu
    ;;
libtorch)
    venv=target/torch-venv
    if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
        python3 -m venv "$venv"
        "$venv/bin/pip" install -q -r scripts/requirements-libtorch.txt
    fi
    export LIBTORCH_USE_PYTORCH=1
    export PATH="$PWD/$venv/bin:$PATH"
    lib="$("$venv/bin/python" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))')"
    export LD_LIBRARY_PATH="$lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    export EXO2EGOPOSE_TEST_DEVICE="${1:-libtorch}"
    features=libtorch
    ;;
*)
    echo "usage: $0 wgpu [--software] | libtorch [libtorch|libtorch-cuda:N]" >&2
    exit 2
    ;;
esac

bash scripts/patch-burn-flex.sh
echo "device under test: $EXO2EGOPOSE_TEST_DEVICE (cargo feature $features)"
cargo test -p train --features "$features" --test backends -- --test-threads=1 --nocapture

#!/usr/bin/env bash
# Runs every fuzz target for SECONDS seconds each (default 60) and prints how many inputs each
# one executed. Needs cargo-fuzz (`cargo install cargo-fuzz`); on a stable toolchain the sanitizer
# flags need RUSTC_BOOTSTRAP=1, which this script sets. A crash stops the script with the
# target's failing input under fuzz/artifacts/<target>/.
set -euo pipefail
cd "$(dirname "$0")"
seconds="${1:-60}"
export RUSTC_BOOTSTRAP=1
cargo fuzz build -O
for target in $(cargo fuzz list); do
    mkdir -p "corpus/$target"
    log="$(mktemp)"
    cargo fuzz run -O "$target" "corpus/$target" -- -max_total_time="$seconds" -max_len=4096 -len_control=0 >"$log" 2>&1 || {
        tail -40 "$log"
        echo "fuzz target $target FAILED"
        exit 1
    }
    runs=$(grep -o 'Done [0-9]* runs' "$log" | tail -1)
    echo "$target: $runs in ${seconds} s, corpus $(ls "corpus/$target" | wc -l) inputs"
    rm -f "$log"
done

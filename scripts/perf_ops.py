#!/usr/bin/env python3
"""Per-op account of a `perf record --call-graph fp` profile of `exo2egopose bench`.

    RUSTFLAGS="-C force-frame-pointers=yes" cargo build --release -p exo2egopose
    perf record -F 499 --call-graph fp -o perf.data -- \
        target/release/exo2egopose bench --preset paper --repeats 3 --skip-encoders
    python3 scripts/perf_ops.py perf.data [--phase backward] [--top 30] [--by caller]

Every sample is given a phase from the main thread's stack (forward + loss, backward, clipping +
AdamW, streaming, other), and the rayon workers' samples the phase the main thread was in at that moment.
Within a phase it is given an op: in the forward the burn tensor op the model called (the outermost
`Dispatch::float_*` frame) and the model function that called it (`--by caller`); in the backward
the autodiff node whose backward ran (`float_mul::Mul`, …). The kernel is the innermost burn-flex or
gemm frame. Samples count CPU time (the software clock of `perf`), so the main thread's share of a
phase is the part of it that runs on one core.
"""

import argparse
import bisect
import collections
import re
import subprocess
import sys

DISPATCH = re.compile(r"burn_dispatch::backend::Dispatch>::(\w+)")
NODE = re.compile(r"::(\w+)::(\w+) as burn_autodiff::ops::backward::Backward")
KERNEL = re.compile(r"^(burn_flex::[\w:]+|gemm_\w+::[\w:]+|__\w+|libm::[\w:]+|memset|memcpy)")
MODEL = re.compile(r"^(?:<)?(models::[\w:]+)")
PHASES = [
    ("stream", re.compile(r"models::streaming::Stream::push")),
    ("backward", re.compile(r"AutodiffBackend>::backward|burn_autodiff::runtime::server")),
    ("optimiser", re.compile(r"clip_global_norm|burn_optim::|AdamW")),
    # The training forward is the one whose ops go through autodiff (the inference forward of
    # the same run does not).
    ("forward+loss", re.compile(r"burn_autodiff::|models::losses")),
]


def symbol(frame: str) -> str:
    """`  addr sym+0x1f (dso)` → `sym`."""
    parts = frame.strip().split(" ", 1)
    if len(parts) < 2:
        return ""
    sym = parts[1].rsplit(" (", 1)[0]
    return re.sub(r"\+0x[0-9a-f]+$", "", sym)


def samples(path: str):
    """Yields (tid, time, [symbols innermost first]) from `perf script`."""
    out = subprocess.run(["perf", "script", "-i", path, "-F", "tid,time,ip,sym"],
                         capture_output=True, text=True, check=True).stdout
    for block in out.split("\n\n"):
        lines = block.strip("\n").split("\n")
        if not lines or not lines[0].strip():
            continue
        head = lines[0].split()
        try:
            tid, t = int(head[0]), float(head[1].rstrip(":"))
        except (ValueError, IndexError):
            continue
        yield tid, t, [symbol(f) for f in lines[1:]]


def phase_of(stack: list[str]) -> str:
    if not any("run_bench" in s for s in stack):
        return "other"
    for name, pat in PHASES:
        if any(pat.search(s) for s in stack):
            return name
    return "other"


def op_of(stack: list[str], phase: str, by: str) -> str:
    kernel = next((m.group(1) for s in stack if (m := KERNEL.match(s))), "?")
    kernel = re.sub(r"::\{\{closure\}\}.*", "", kernel)
    if phase == "backward":
        node = next(("::".join(m.groups()) for s in stack if (m := NODE.search(s))), None)
        if node is None:
            step = next((i for i, s in enumerate(stack) if "Step>::step" in s), None)
            node = stack[step - 1] if step else "?"
            node = re.sub(r"<.*?>", "", node)
        return f"{node} [{kernel}]"
    ops = [m.group(1) for s in stack if (m := DISPATCH.search(s))]
    op = ops[-1] if ops else "?"
    if by == "caller":
        caller = next((m.group(1) for s in stack if (m := MODEL.match(s))), "?")
        return f"{caller} → {op}"
    return f"{op} [{kernel}]"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("perf_data")
    ap.add_argument("--phase", help="only this phase (forward+loss, backward, optimiser, stream, other)")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--by", choices=["op", "caller"], default="op")
    args = ap.parse_args()

    rows = list(samples(args.perf_data))
    if not rows:
        print("no samples", file=sys.stderr)
        return 1
    main_tid = collections.Counter(tid for tid, _, st in rows if any(s == "main" for s in st)).most_common(1)
    main_tid = main_tid[0][0] if main_tid else rows[0][0]
    timeline = sorted((t, phase_of(st)) for tid, t, st in rows if tid == main_tid)
    # Ops whose autodiff frames were inlined away (dropout's random draw, say) read as "other":
    # between the first training sample and the last optimiser sample everything is training.
    training = [t for t, ph in timeline if ph in ("forward+loss", "backward", "optimiser")]
    last_opt = max((t for t, ph in timeline if ph == "optimiser"), default=None)
    span = (training[0], last_opt) if training and last_opt is not None else (1.0, 0.0)

    def phase_at(t: float, ph: str) -> str:
        return "forward+loss" if ph == "other" and span[0] <= t <= span[1] else ph

    timeline = [(t, phase_at(t, ph)) for t, ph in timeline]
    times = [t for t, _ in timeline]

    count = collections.Counter()
    by_phase = collections.Counter()
    for tid, t, st in rows:
        on_main = tid == main_tid
        if on_main:
            ph = phase_at(t, phase_of(st))
            op = op_of(st, ph, args.by)
        else:
            i = bisect.bisect_right(times, t) - 1
            ph = timeline[i][1] if i >= 0 else "other"
            kernel = next((m.group(1) for s in st if (m := KERNEL.match(s))), "?")
            op = "(worker) " + re.sub(r"::\{\{closure\}\}.*", "", kernel)
        by_phase[(ph, on_main)] += 1
        if args.phase in (None, ph):
            count[(ph, op, on_main)] += 1

    total = sum(by_phase.values())
    print(f"{total} samples, main thread {main_tid}")
    print(f"{'phase':<14}{'main':>8}{'workers':>9}{'share':>8}")
    for ph in ["forward+loss", "backward", "optimiser", "stream", "other"]:
        m, w = by_phase[(ph, True)], by_phase[(ph, False)]
        print(f"{ph:<14}{m:>8}{w:>9}{(m + w) / total:>8.1%}")
    shown = sum(count.values())
    print(f"\n{'samples':>8} {'share':>6}  phase / op [kernel]  ({shown} samples)")
    for (ph, op, _), n in count.most_common(args.top):
        print(f"{n:>8} {n / shown:>6.1%}  {ph:<13} {op}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

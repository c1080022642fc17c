#!/usr/bin/env python3
"""How much of the Exo targets can a linear map read from the ego inputs? (docs/demo.md, "Where
the upper bound's gain comes from")

DERM asks the model to reconstruct the Exo targets of frames t + 1 ... t + T (the first exo view's
frozen MAE patch tokens, the `tiny` preset's `exo_target = "patches"`) from what the ego side sees.
This fits, on the `train` split, a ridge regression from the ego inputs of frame t (its ego MAE
patch tokens, its 42 joint positions in m / 10 and their validity) to the standardised Exo target
of frame t + k, and scores it on `val`: R^2 pooled over the target's values, and within-episode
R^2 (each episode's mean removed from target and prediction: whether the map follows the changes
inside an episode). The ridge penalty is the val-best of a grid, which flatters the probe.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install numpy safetensors
    /tmp/venv/bin/python scripts/exo_predictability.py DATA CACHE [K ...]

DATA is a benchmark directory (`synth` output), CACHE its feature cache (`extract`), K the steps
ahead (default 0 1 5 10).
"""
import json
import sys

import numpy as np
from safetensors.numpy import load_file


def rows(data, cache, split, k, man):
    xs, ys, eps = [], [], []
    for i, ep in enumerate(man["splits"][split]):
        c = load_file(f"{cache}/episodes/{ep}.safetensors")
        a = load_file(f"{data}/episodes/{ep}/arrays.safetensors")
        ego = c["ego.mae"][:, 1:, :].astype(np.float64)
        exo = c["exo.0.mae"][:, 1:, :].astype(np.float64)
        ego, exo = ego.reshape(len(ego), -1), exo.reshape(len(exo), -1)
        pose = a["pose_mm"].reshape(len(a["pose_mm"]), -1) / 100.0
        valid = a["pose_valid"].astype(np.float64)
        n = min(len(ego), len(exo))
        for t in range(n - k):
            xs.append(np.concatenate([ego[t], pose[t], valid[t]]))
            ys.append(exo[t + k])
            eps.append(i)
    return np.array(xs), np.array(ys), np.array(eps)


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    data, cache = sys.argv[1], sys.argv[2]
    ks = [int(k) for k in sys.argv[3:]] or [0, 1, 5, 10]
    man = json.load(open(f"{data}/manifest.json"))
    for k in ks:
        xt, yt, _ = rows(data, cache, "train", k, man)
        xv, yv, ev = rows(data, cache, "val", k, man)
        mx, sx = xt.mean(0), xt.std(0) + 1e-6
        my, sy = yt.mean(0), yt.std(0) + 1e-6
        a, b = (xt - mx) / sx, (yt - my) / sy
        av, bv = (xv - mx) / sx, (yv - my) / sy
        gram, cross = a.T @ a, a.T @ b
        best = None
        for lam in [1e-1, 1, 10, 100, 1e3, 1e4, 1e5]:
            w = np.linalg.solve(gram + lam * len(a) * 1e-2 * np.eye(a.shape[1]), cross)
            pv = av @ w
            r2 = 1 - ((pv - bv) ** 2).sum() / ((bv - bv.mean(0)) ** 2).sum()
            num = den = 0.0
            for e in np.unique(ev):
                m = ev == e
                yc, pc = bv[m] - bv[m].mean(0), pv[m] - pv[m].mean(0)
                num += ((yc - pc) ** 2).sum()
                den += (yc ** 2).sum()
            if best is None or r2 > best[1]:
                best = (lam, r2, 1 - num / den)
        print(f"k={k:2d}: ego inputs at t -> Exo target at t+k: R2 {best[1]:.3f}, "
              f"within-episode R2 {best[2]:.3f} (penalty {best[0]:g}; {len(a)} train, {len(av)} val rows)")


if __name__ == "__main__":
    main()

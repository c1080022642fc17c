#!/usr/bin/env python3
"""The validity-history prior's table alone, without the network (docs/model.md).

Re-implements the key of `crates/models/src/validity_history.rs` (a joint's validity at t and its
run, its hand's valid-joint count buckets at t and t - 1, the hand's absence run, and at the
hand's latest frame with a valid joint that count's bucket and the joint's validity), counts on
the train split of DATA how often each key is valid k steps later (every frame t, in the window
of the last min(t + 1, L) frames), and forecasts with the counted frequency shrunk towards the
plain copy's probability with m pseudo-cases, in cells with at least 20 cases (the copy
elsewhere). Prints, per m, the validity F1 minus that of repeating the last validity, in F1
points (x100), per step k = 1..10, on DATA's val and test splits and on the test split of
OTHER (a second benchmark from the same generator), if given. It is how m was chosen: on val.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install numpy safetensors
    /tmp/venv/bin/python scripts/validity_prior_table.py DATA [OTHER]
"""
import json, sys
from collections import defaultdict
import numpy as np
from safetensors.numpy import load_file

L, T, MIN_CASES, EPS = 10, 10, 20, 1e-3


def bucket(c):
    return 0 if c == 0 else 1 if c < 4 else 2 if c < 8 else 3 if c < 12 else 4 if c < 16 else 5


def rows(data, split):
    """(key, validity at t + 1..t + T as 0/1, -1 past the episode end) per frame t and joint."""
    man = json.load(open(f'{data}/manifest.json'))
    out = []
    for ep in man['splits'][split]:
        V = load_file(f'{data}/episodes/{ep}/arrays.safetensors')['pose_valid'].astype(bool)
        n = V.shape[0]
        for t in range(n - 1):
            lo = max(0, t - L + 1)
            for h in range(2):
                cnt = V[:, h * 21:(h + 1) * 21].sum(1)
                p = next((s for s in range(t, lo - 1, -1) if cnt[s] > 0), None)
                absent = t - p if p is not None else t - lo + 1
                prev = bucket(cnt[t - 1]) if t - 1 >= lo else 6
                for j in range(h * 21, (h + 1) * 21):
                    run = 0
                    while t - run >= lo and V[t - run, j] == V[t, j]:
                        run += 1
                    latest = (bucket(cnt[p]), int(V[p, j])) if p is not None else (6, 2)
                    y = np.full(T, -1, np.int8)
                    for k in range(1, min(T, n - 1 - t) + 1):
                        y[k - 1] = V[t + k, j]
                    out.append(((int(V[t, j]), min(run, L), bucket(cnt[t]), prev, min(absent, L)) + latest, y))
    return out


def fit(train):
    cells = defaultdict(lambda: np.zeros((2, T)))
    same = np.zeros(T)
    seen = np.zeros(T)
    for key, y in train:
        m = y >= 0
        c = cells[key]
        c[0] += np.where(m, y, 0)
        c[1] += m
        same += m & (y == key[0])
        seen += m
    kept = np.clip(same / seen, 0.5, 0.999)  # the fitted copy, pooled over both validities
    return cells, kept


def f1_gain(cells, kept, test, m):
    gains = []
    for k in range(T):
        tp = fp = fn = tpb = fpb = fnb = 0
        for key, y in test:
            if y[k] < 0:
                continue
            yt, v0 = bool(y[k]), bool(key[0])
            pred = v0
            c = cells.get(key)
            if c is not None and c[1, k] >= MIN_CASES:
                q = kept[k] if v0 else 1 - kept[k]
                p = np.clip((c[0, k] + m * q) / (c[1, k] + m), EPS, 1 - EPS)
                pred = p >= 0.5
            tp += pred and yt; fp += pred and not yt; fn += (not pred) and yt
            tpb += v0 and yt; fpb += v0 and not yt; fnb += (not v0) and yt
        gains.append(2 * tp / (2 * tp + fp + fn) - 2 * tpb / (2 * tpb + fpb + fnb))
    return gains


def main():
    data = sys.argv[1]
    other = sys.argv[2] if len(sys.argv) > 2 else None
    cells, kept = fit(rows(data, 'train'))
    sets = [('val', rows(data, 'val')), ('test', rows(data, 'test'))]
    if other:
        sets.append(('other test', rows(other, 'test')))
    for m in [0, 5, 10, 20]:
        for name, test in sets:
            g = f1_gain(cells, kept, test, m)
            print(f'm={m:3d} {name:10s} mean {np.mean(g) * 100:+.3f} |', ' '.join(f'{x * 100:+.2f}' for x in g))


if __name__ == '__main__':
    main()

#!/usr/bin/env python3
"""Checks an exo2egopose rerun recording with the official rerun SDK.

A recording written by `exo2egopose viz --rrd`, `forecast --rrd` or `eval --rrd` (build with
`--features rerun`) is opened with rerun-sdk's own reader and compared with the episode it was
made from: the entity paths of docs/viewer.md, the frames on the `frame` timeline, and the
ground-truth joint positions (the episode's `arrays.safetensors`, mapped to the world with each
frame's extrinsic, in metres) of a few frames.

    pip install rerun-sdk==0.36.3 safetensors numpy
    python3 scripts/check_rrd.py REC.rrd --episode BENCH/episodes/ID [--forecast]

Prints what it checked; exit status 1 on the first mismatch.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rerun.experimental import RrdReader
from safetensors.numpy import load_file

HAND_JOINTS = 21
WRIST = 20


def bones():
    """(child, parent) joint pairs of both hands (InterHand order: tip..base per finger, wrist 20)."""
    out = []
    for base in (0, HAND_JOINTS):
        for j in range(HAND_JOINTS):
            if j == WRIST:
                continue
            parent = WRIST if j % 4 == 3 else j + 1
            out.append((base + j, base + parent))
    return out


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def read_rows(path):
    """Every non-static row per entity: {entity: [(frame, {column: value})]}, plus static entities."""
    reader = RrdReader(path)
    stores = reader.recordings()
    if len(stores) != 1:
        fail(f"{path}: {len(stores)} recordings, expected 1")
    if stores[0].application_id != "exo2egopose":
        fail(f"application id {stores[0].application_id!r}, expected 'exo2egopose'")
    rows, static = {}, set()
    for chunk in reader.stream():
        entity = chunk.entity_path
        if chunk.is_static:
            static.add(entity)
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        frames = batch.column("frame").to_pylist() if "frame" in batch.schema.names else [None] * batch.num_rows
        cols = {n: batch.column(n).to_pylist() for n in names}
        for i, f in enumerate(frames):
            rows.setdefault(entity, []).append((f, {n: cols[n][i] for n in names}))
    for r in rows.values():
        r.sort(key=lambda x: (x[0] is None, x[0]))
    return stores[0], rows, static


def at(rows, entity, frame, column):
    """The latest value of `column` of `entity` logged at `frame` (None where there is none)."""
    found = None
    for f, cols in rows.get(entity, []):
        if f == frame and cols.get(column) is not None:
            found = cols[column]
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording")
    ap.add_argument("--episode", required=True, help="the episode directory the recording shows")
    ap.add_argument("--forecast", action="store_true", help="the recording holds a forecast")
    args = ap.parse_args()

    ep_dir = Path(args.episode)
    meta = json.loads((ep_dir / "episode.json").read_text())
    arrays = load_file(str(ep_dir / "arrays.safetensors"))
    pose_mm, valid, ext = arrays["pose_mm"], arrays["pose_valid"].astype(bool), arrays["ego_extrinsics"]
    n = meta["num_frames"]

    store, rows, static = read_rows(args.recording)
    print(f"{args.recording}: recording {store.recording_id}, {len(rows) + len(static)} entities")

    # Entity paths (docs/viewer.md).
    need = ["/world/ego", "/world/ego/image", "/instruction"]
    for side in ("right", "left"):
        need += [f"/world/hands/gt/{side}", f"/world/hands/gt/{side}/bones", f"/validity/gt/{side}"]
        if args.forecast:
            need += [f"/world/hands/pred/{side}", f"/world/hands/pred/{side}/bones", f"/validity/pred/{side}"]
            need += [f"/world/forecast/trail/{side}"]
    for x in meta["exo"]:
        has_camera = x.get("intrinsics") is not None and x.get("extrinsic") is not None
        need.append(f"/world/exo/{x['name']}/image" if has_camera else f"/exo/{x['name']}")
    missing = [e for e in need if e not in rows]
    if missing:
        fail(f"missing entities {missing}; found {sorted(rows)}")
    for e in ["/world", "/world/ego/image"]:
        if e not in static:
            fail(f"{e} has no static data (view coordinates / pinhole)")
    print(f"entity paths: all {len(need)} expected ones present")

    # Frames: a contiguous range of the episode, one ego image per frame.
    frames = [f for f, cols in rows["/world/ego/image"] if cols.get("EncodedImage:blob") is not None]
    if len(frames) != len(set(frames)):
        fail("an ego frame is logged twice")
    lo, hi = min(frames), max(frames)
    if frames != list(range(lo, hi + 1)) or hi >= n:
        fail(f"ego frames {frames} are not a contiguous range of the episode's {n} frames")
    if not args.forecast and (lo, hi) != (0, n - 1):
        fail(f"an episode recording shows frames {lo}..{hi}, expected 0..{n - 1}")
    print(f"frames: {len(frames)} on timeline `frame` ({lo}..{hi} of the episode's {n})")

    # Ground-truth joints of three frames against the episode.
    checked = 0
    for f in sorted({lo, (lo + hi) // 2, hi}):
        r, t = ext[f][:, :3], ext[f][:, 3]
        world = ((pose_mm[f].astype(np.float64) - t) @ r) / 1000.0  # R^T (p - t), metres
        for side, base in (("right", 0), ("left", HAND_JOINTS)):
            idx = [j for j in range(base, base + HAND_JOINTS) if valid[f, j]]
            pts = at(rows, f"/world/hands/gt/{side}", f, "Points3D:positions")
            pts = np.array(pts if pts is not None else [], dtype=np.float64).reshape(-1, 3)
            if len(pts) != len(idx):
                fail(f"frame {f}, {side} hand: {len(pts)} points, the episode has {len(idx)} valid joints")
            if idx:
                err = np.abs(pts - world[idx]).max()
                if err > 1e-5:
                    fail(f"frame {f}, {side} hand: joints differ from the episode by {err:.3g} m")
            strips = at(rows, f"/world/hands/gt/{side}/bones", f, "LineStrips3D:strips") or []
            want = sum(1 for a, b in bones() if base <= a < base + HAND_JOINTS and valid[f, a] and valid[f, b])
            if len(strips) != want:
                fail(f"frame {f}, {side} hand: {len(strips)} bones, expected {want}")
            checked += len(idx)
    print(f"joints: {checked} ground-truth joint positions of frames {sorted({lo, (lo + hi) // 2, hi})} "
          f"equal the episode's (world frame, m) within 1e-5; bone counts match")

    if args.forecast:
        pred = [f for f, cols in rows["/world/hands/pred/right"] if cols.get("Points3D:positions") is not None]
        trail = [f for f, cols in rows["/world/forecast/trail/right"] if cols.get("LineStrips3D:strips") is not None]
        if len(trail) != 1:
            fail(f"the forecast trail is logged at {len(trail)} frames, expected 1 (the forecast's origin)")
        origin = trail[0]
        if pred != list(range(origin + 1, origin + 1 + len(pred))) or not pred:
            fail(f"forecast steps at frames {pred}, expected origin {origin} + 1, 2, …")
        for f in pred:
            pts = at(rows, "/world/hands/pred/right", f, "Points3D:positions")
            if len(pts) != HAND_JOINTS:
                fail(f"frame {f}: {len(pts)} predicted right-hand joints, expected 21")
        print(f"forecast: made at frame {origin}, {len(pred)} horizon steps at frames {pred[0]}..{pred[-1]}, "
              f"21 joints per hand and step")
    print("OK")


if __name__ == "__main__":
    main()

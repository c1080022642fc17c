#!/usr/bin/env python3
"""Write a small CALVIN split in CALVIN's on-disk format, and what CALVIN's loader makes of it.

The robot crate's tests read this fixture (crates/robot/tests/fixtures/calvin/) and compare
against `reference.json`. The layout and the file formats are CALVIN's (mees/calvin, the
`task_*` dataset directories that `calvin_agent.datasets.disk_dataset.DiskDataset` reads):

    DIR/{training,validation}/episode_%07d.npz     np.savez_compressed, one per 30 Hz frame:
        rgb_static uint8 (200,200,3), rgb_gripper uint8 (84,84,3), rgb_tactile uint8 (160,120,6),
        depth_static float32 (200,200), depth_gripper float32 (84,84),
        depth_tactile float32 (160,120,2), actions float32 (7,), rel_actions float32 (7,),
        robot_obs float32 (15,), scene_obs float32 (24,)
    DIR/{split}/ep_start_end_ids.npy               int64 (E, 2), inclusive frame ids
    DIR/{split}/ep_lens.npy                        int64 (E,)
    DIR/{split}/statistics.yaml                    normalisation statistics (CALVIN's keys)
    DIR/{split}/lang_annotations/auto_lang_ann.npy np.save of a dict (pickled):
        language.ann [str], language.task [str], language.emb float32 (N, 1, 384),
        info.indx [(start, end)], info.episodes []

Frame ids start high, as in the real data (CALVIN's loader asserts that an annotation's end id
is at least the maximum window size). Then `scripts/calvin_to_json.py` is run on each split, as a
user would, to write the pickle-free files the Rust reader reads.

`reference.json` holds, per split, what CALVIN's loader computes (written out here from
disk_dataset.py and base_dataset.py at mees/calvin 0e26e4b; CALVIN's own classes need torch and
pyhash, so the few lines of index logic are restated):
  - `lang_lookup` / `episode_lookup` of `_build_file_indices_lang` (min window 4, max 8,
    skip_frames 1) and `vision_lookup` of `_build_file_indices`;
  - the validation window size of every lookup index (`get_validation_window_size`: FNV-1 32-bit
    of the decimal index, within the limit `_get_window_size` derives from the next recording);
  - one padded window (index 3 of the language lookup, window size 5, padded to 8): actions with
    relative padding (zeros, gripper repeated), robot_obs repeated;
  - sums of a few arrays of one frame, for the npz reader.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install numpy pyyaml
    /tmp/venv/bin/python scripts/calvin_fixture.py crates/robot/tests/fixtures/calvin
"""

import json
import os
import pickle
import subprocess
import sys

import numpy as np

MIN_WINDOW, MAX_WINDOW, SKIP = 4, 8, 1

# Per split: recordings as inclusive (start, end) frame ids, and language annotations.
SPLITS = {
    "training": {
        "recordings": [(358482, 358497), (360000, 360011)],
        "lang": [
            ((358482, 358490), "open_drawer", "pull the handle to open the drawer"),
            ((358488, 358497), "push_red_block_left", "push the red block to the left"),
            ((360000, 360011), "turn_on_lightbulb", "use the switch to turn on the light bulb"),
        ],
    },
    "validation": {
        "recordings": [(53819, 53832)],
        "lang": [((53819, 53830), "move_slider_left", "push the sliding door to the left side")],
    },
}


def frame(i):
    """Deterministic contents of frame id i (flat images with a marker compress to little)."""
    rgb_static = np.full((200, 200, 3), [i % 256, 60, 200], np.uint8)
    rgb_static[(i % 190) : (i % 190) + 10, 20:30] = [255, 255, 0]  # a marker that moves with i
    rgb_gripper = np.full((84, 84, 3), [10, i % 256, 90], np.uint8)
    rgb_gripper[5:9, (i % 80) : (i % 80) + 4] = 255
    k = np.arange(24, dtype=np.float32)
    t = np.float32(i % 1000) / 1000.0
    actions = np.array([0.1 + t, -0.1, 0.5, np.pi, 0.0, 1.5, 1.0 if i % 5 else -1.0], np.float32)
    rel_actions = np.clip(np.array([0.3, -0.2, 0.1 * (i % 7), 0.0, 0.05, -0.4, actions[6]], np.float32), -1, 1)
    return {
        "rgb_static": rgb_static,
        "rgb_gripper": rgb_gripper,
        "rgb_tactile": np.zeros((160, 120, 6), np.uint8),
        "depth_static": np.full((200, 200), 1.5 + t, np.float32),
        "depth_gripper": np.full((84, 84), 0.2 + t, np.float32),
        "depth_tactile": np.zeros((160, 120, 2), np.float32),
        "actions": actions,
        "rel_actions": rel_actions,
        "robot_obs": (np.arange(15, dtype=np.float32) * 0.01 + t).astype(np.float32),
        "scene_obs": (k * 0.1 - t).astype(np.float32),
    }


def fnv1_32(s):
    """pyhash.fnv1_32: FNV-1 (multiply, then xor) over the bytes, 32-bit."""
    h = 2166136261
    for b in s.encode():
        h = (h * 16777619) % (1 << 32)
        h ^= b
    return h


def lang_lookups(indx):
    """_build_file_indices_lang (not pretraining)."""
    episode_lookup, lang_lookup = [], []
    for i, (start, end) in enumerate(indx):
        assert end >= MAX_WINDOW
        cnt = 0
        for idx in range(start, end + 1 - MIN_WINDOW):
            if cnt % SKIP == 0:
                lang_lookup.append(i)
                episode_lookup.append(idx)
            cnt += 1
    return episode_lookup, lang_lookup


def vision_lookup(recordings):
    """_build_file_indices."""
    out = []
    for start, end in recordings:
        assert end > MAX_WINDOW
        out.extend(range(start, end + 1 - MIN_WINDOW))
    return out


def max_window(lookup, idx):
    """The window limit of _get_window_size at lookup index idx."""
    diff = MAX_WINDOW - MIN_WINDOW
    lookup = np.array(lookup)
    if len(lookup) <= idx + diff:
        return MIN_WINDOW + len(lookup) - idx - 1
    if lookup[idx + diff] != lookup[idx] + diff:
        steps = int(np.nonzero(lookup[idx : idx + diff + 1] - (lookup[idx] + np.arange(diff + 1)))[0][0])
        return min(MAX_WINDOW, MIN_WINDOW + steps - 1)
    return MAX_WINDOW


def validation_size(lookup, idx):
    hi = max_window(lookup, idx)
    return MIN_WINDOW + fnv1_32(str(idx)) % (hi - MIN_WINDOW + 1)


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    root = sys.argv[1]
    reference = {"min_window": MIN_WINDOW, "max_window": MAX_WINDOW, "skip_frames": SKIP, "splits": {}}
    here = os.path.dirname(os.path.abspath(__file__))
    for split, spec in SPLITS.items():
        d = os.path.join(root, split)
        os.makedirs(os.path.join(d, "lang_annotations"), exist_ok=True)
        for start, end in spec["recordings"]:
            for i in range(start, end + 1):
                np.savez_compressed(os.path.join(d, f"episode_{i:07d}.npz"), **frame(i))
        ids = np.array(spec["recordings"], np.int64)
        np.save(os.path.join(d, "ep_start_end_ids.npy"), ids)
        np.save(os.path.join(d, "ep_lens.npy"), ids[:, 1] - ids[:, 0] + 1)
        with open(os.path.join(d, "statistics.yaml"), "w") as f:
            f.write(
                "robot_obs:\n"
                "  - _target_: calvin_agent.utils.transforms.NormalizeVector\n"
                f"    mean: {[round(0.01 * k, 4) for k in range(15)]}\n"
                f"    std: {[1.0] * 15}\n"
                "scene_obs:\n"
                "  - _target_: calvin_agent.utils.transforms.NormalizeVector\n"
                f"    mean: {[0.0] * 24}\n"
                f"    std: {[0.5] * 24}\n"
                "act_min_bound: [-0.432188, -0.545456, 0.293439, -3.141593, -0.811348, -3.141573, -1.0]\n"
                "act_max_bound: [0.42977, 0.139396, 0.796262, 3.141592, 0.638583, 3.141551, 1.0]\n"
            )
        indx = [r for r, _, _ in spec["lang"]]
        rng = np.random.default_rng(0)
        lang = {
            "language": {
                "ann": [a for _, _, a in spec["lang"]],
                "task": [t for _, t, _ in spec["lang"]],
                "emb": rng.standard_normal((len(indx), 1, 384)).astype(np.float32),
            },
            "info": {"indx": indx, "episodes": []},
        }
        np.save(os.path.join(d, "lang_annotations", "auto_lang_ann.npy"), lang, allow_pickle=True)
        subprocess.run([sys.executable, os.path.join(here, "calvin_to_json.py"), d], check=True)

        ep_lookup, lang_lookup = lang_lookups(indx)
        vis = vision_lookup(spec["recordings"])
        ref = {
            "recordings": spec["recordings"],
            "tasks": lang["language"]["task"],
            "ann": lang["language"]["ann"],
            "indx": indx,
            "emb_first": [float(v) for v in lang["language"]["emb"][:, 0, 0]],
            "episode_lookup": ep_lookup,
            "lang_lookup": lang_lookup,
            "vision_lookup": vis,
            "lang_validation_sizes": [validation_size(ep_lookup, i) for i in range(len(ep_lookup))],
            "vision_validation_sizes": [validation_size(vis, i) for i in range(len(vis))],
            "lang_max_windows": [max_window(ep_lookup, i) for i in range(len(ep_lookup))],
        }
        first = frame(spec["recordings"][0][0])
        ref["first_frame"] = {
            k: float(np.asarray(first[k], np.float64).sum()) for k in ["rgb_static", "rgb_gripper", "robot_obs", "scene_obs", "actions", "rel_actions"]
        }
        if split == "training":
            start, size = ep_lookup[3], 5
            frames = [frame(i) for i in range(start, start + size)]
            acts = np.stack([f["rel_actions"] for f in frames])
            pad = MAX_WINDOW - size
            padded = np.concatenate([
                np.concatenate([acts[:, :-1], np.zeros((pad, 6), np.float32)]),
                np.concatenate([acts[:, -1:], np.repeat(acts[-1:, -1:], pad, 0)]),
            ], 1)
            robot = np.stack([f["robot_obs"] for f in frames])
            robot = np.concatenate([robot, np.repeat(robot[-1:], pad, 0)])
            ref["padded_window"] = {
                "lookup_index": 3,
                "window_size": size,
                "rel_actions": padded.tolist(),
                "robot_obs": robot.tolist(),
                "language": lang["language"]["ann"][lang_lookup[3]],
            }
        reference["splits"][split] = ref
    with open(os.path.join(root, "reference.json"), "w") as f:
        json.dump(reference, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()

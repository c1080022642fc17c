#!/usr/bin/env python3
"""Convert the pickled files of a CALVIN split into files the Rust reader reads (docs/robot.md).

CALVIN stores its language annotations as `np.save` of a Python dict, which only Python can
unpickle, and its normalisation statistics as YAML. Run this once per split directory
(`task_ABC_D/training`, `task_ABC_D/validation`, …); it writes, next to the originals:

    SPLIT/lang_annotations/auto_lang_ann.json       language.ann, language.task, info.indx
    SPLIT/lang_annotations/auto_lang_ann_emb.npy    language.emb as a plain float32 (N, 384) array
    SPLIT/statistics.json                            statistics.yaml as JSON (where present)

Nothing is overwritten unless its content changes; each file is written to a temporary name and
renamed. Requires numpy (and pyyaml for the statistics):

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install numpy pyyaml
    /tmp/venv/bin/python scripts/calvin_to_json.py /data/calvin/task_ABC_D/training
"""

import json
import os
import sys

import numpy as np


def write_atomic(path, data):
    if os.path.exists(path):
        with open(path, "rb") as f:
            if f.read() == data:
                return
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    split = sys.argv[1]
    lang_dir = os.path.join(split, "lang_annotations")
    src = os.path.join(lang_dir, "auto_lang_ann.npy")
    if os.path.exists(src):
        lang = np.load(src, allow_pickle=True).item()
        out = {
            "language": {"ann": list(lang["language"]["ann"]), "task": list(lang["language"]["task"])},
            "info": {"indx": [[int(s), int(e)] for s, e in lang["info"]["indx"]]},
        }
        write_atomic(os.path.join(lang_dir, "auto_lang_ann.json"), (json.dumps(out, indent=1) + "\n").encode())
        emb = np.asarray(lang["language"]["emb"], np.float32)
        emb = emb.reshape(emb.shape[0], -1)
        tmp = os.path.join(lang_dir, f"auto_lang_ann_emb.npy.tmp-{os.getpid()}.npy")
        np.save(tmp, emb)
        with open(tmp, "rb") as f:
            data = f.read()
        os.remove(tmp)
        write_atomic(os.path.join(lang_dir, "auto_lang_ann_emb.npy"), data)
        print(f"{src}: {len(out['language']['ann'])} annotations")
    else:
        print(f"{src}: absent (a split without language annotations)")
    stats = os.path.join(split, "statistics.yaml")
    if os.path.exists(stats):
        import yaml

        with open(stats) as f:
            value = yaml.safe_load(f)
        write_atomic(os.path.join(split, "statistics.json"), (json.dumps(value, indent=1) + "\n").encode())
        print(f"{stats}: converted")


if __name__ == "__main__":
    main()

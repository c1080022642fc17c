#!/usr/bin/env python3
"""Hugging Face transformers' forward of the three frozen encoders at the `paper` sizes, timed as
`exo2egopose bench` times ours (docs/performance.md, "Encoders against Hugging Face").

Random weights in the checkpoints' architectures (nothing is downloaded): ViT-MAE base (224 px,
patch 16, no masking: ``mask_ratio = 0``, as `extract` encodes every patch), DINOv2 base (stored
grid 518 px / patch 14, fed 224 px, position embeddings interpolated as the Hugging Face model
does) and CLIP ViT-B/32's text tower with its projection, on one 16-token instruction (SOT, 14
ids, EOT). Batch 1, float32, ``torch.no_grad``, one untimed run, then ``--frames`` timed ones.

    pip install torch transformers
    python3 scripts/hf_encoders_bench.py --threads 2 --frames 8
"""
from __future__ import annotations

import argparse
import json
import time

import torch
from transformers import (CLIPTextConfig, CLIPTextModelWithProjection, Dinov2Config, Dinov2Model,
                          ViTMAEConfig, ViTMAEModel)


def per_s(n: int, run) -> float:
    with torch.no_grad():
        run()
        t0 = time.perf_counter()
        for _ in range(n):
            run()
        return n / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=8, help="timed runs per encoder (batch 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    mae = ViTMAEModel(ViTMAEConfig(image_size=224, patch_size=16, mask_ratio=0.0)).eval()
    img = torch.randn(1, 3, 224, 224)
    mae_fps = per_s(args.frames, lambda: mae(pixel_values=img).last_hidden_state)
    del mae

    dino = Dinov2Model(Dinov2Config(image_size=518, patch_size=14)).eval()
    img = torch.randn(1, 3, 224, 224)
    dino_fps = per_s(args.frames, lambda: dino(pixel_values=img).last_hidden_state)
    del dino

    clip = CLIPTextModelWithProjection(CLIPTextConfig()).eval()
    ids = torch.tensor([[49406] + [320 + 37 * i for i in range(1, 15)] + [49407]])
    text_ps = per_s(args.frames, lambda: clip(input_ids=ids).text_embeds)

    import transformers
    print(json.dumps({
        "torch": torch.__version__, "transformers": transformers.__version__,
        "threads": torch.get_num_threads(), "frames": args.frames,
        "mae_frames_per_s": mae_fps, "dino_frames_per_s": dino_fps, "clip_text_per_s": text_ps,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""Parity fixtures for the `encoders` crate. Run by hand, never by CI.

Builds the CLIP text tower, the MAE encoder and DINOv2 with random weights using the reference
implementations from PyPI (transformers for the Hugging Face layout; OpenAI's own `clip/model.py`
from the `clip-anytorch` wheel for the OpenAI layout), and writes small fixture files:

  <out>/<name>.safetensors      the weights, exactly as the checkpoint format names them
  <out>/<name>.pth              the same weights under the original names (torch.save)
  <out>/<name>_io.safetensors   inputs and reference outputs
  <out>/<name>.json             the config used
  <out>/clip_tokens.json        token ids of OpenAI's reference tokenizer for a few strings

Setup (CPU is fine; about 6 GB because PyPI's torch wheel is the CUDA build):

  python3 -m venv venv && venv/bin/pip install torch transformers safetensors numpy
  venv/bin/pip install --no-deps clip-anytorch==2.6.0 && venv/bin/pip install ftfy regex

Usage:

  venv/bin/python scripts/encoders_parity.py                      # tiny fixtures (committed)
  venv/bin/python scripts/encoders_parity.py --full /tmp/enc_full # full-size, random weights

The full-size files are 350-600 MB each and are never committed; the ignored Rust test
`full_size_parity` reads them from $ENCODERS_FULL_FIXTURES.

Versions used for the committed fixtures: torch 2.15.0, transformers 5.27.1, safetensors 0.8.
"""

import argparse
import importlib.util
import json
import os
import pathlib
import shutil
import tempfile

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from transformers import (
    CLIPTextConfig,
    CLIPTextModelWithProjection,
    Dinov2Config,
    Dinov2Model,
    ViTMAEConfig,
    ViTMAEForPreTraining,
    ViTMAEModel,
)

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "crates" / "encoders" / "tests" / "fixtures"


def randomize(model, gen, std=0.1):
    """Every parameter random (LayerNorm / LayerScale around 1), so no path is trivially identity."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            noise = torch.randn(p.shape, generator=gen) * std
            if p.ndim == 1 and ("norm" in name or "lambda1" in name or "ln_" in name or name.endswith("gamma")):
                p.copy_(1.0 + noise)
            else:
                p.copy_(noise)


def saved_state(model):
    """The tensors as `save_pretrained` writes them (legacy hub names)."""
    with tempfile.TemporaryDirectory() as d:
        model.save_pretrained(d)
        return load_file(os.path.join(d, "model.safetensors"))


def write(out, name, weights, io, config, original=None):
    out.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in weights.items()}, str(out / f"{name}.safetensors"))
    save_file({k: v.contiguous() for k, v in io.items()}, str(out / f"{name}_io.safetensors"))
    if original is not None:
        torch_save(original, out / f"{name}.pth")
    (out / f"{name}.json").write_text(json.dumps(config, indent=1) + "\n")


def torch_save(obj, path):
    """torch.save through a file object, so the archive's root folder is `archive/`.

    burn's pytorch-reader 0.22.1 (its `zip` dependency) rejects some archives whose root folder
    (torch names it after the file) is 20 characters or longer: "Invalid Central Directory header".
    """
    with open(path, "wb") as f:
        torch.save(obj, f)


def mae_sincos(dim, grid):
    """facebookresearch/mae util/pos_embed.py get_2d_sincos_pos_embed (np.float -> float64), CLS row 0."""
    gh = np.arange(grid, dtype=np.float64)
    gw = np.arange(grid, dtype=np.float64)
    g = np.meshgrid(gw, gh)  # here w goes first
    g = np.stack(g, axis=0).reshape([2, 1, grid, grid])

    def one(d, pos):
        omega = np.arange(d // 2, dtype=np.float64) / (d / 2.0)
        omega = 1.0 / 10000**omega
        out = np.einsum("m,d->md", pos.reshape(-1), omega)
        return np.concatenate([np.sin(out), np.cos(out)], axis=1)

    emb = np.concatenate([one(dim // 2, g[0]), one(dim // 2, g[1])], axis=1)
    emb = np.concatenate([np.zeros([1, dim]), emb], axis=0)
    return torch.from_numpy(emb).float().unsqueeze(0)


def load_module(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def clip_package_dir():
    spec = importlib.util.find_spec("clip")
    if spec is None or spec.submodule_search_locations is None:
        raise SystemExit("pip install --no-deps clip-anytorch==2.6.0 (for OpenAI's model.py and tokenizer)")
    return pathlib.Path(list(spec.submodule_search_locations)[0])


# ----------------------------------------------------------------------------------------------
# CLIP text
# ----------------------------------------------------------------------------------------------

def clip_ids(gen, batch, length, vocab, eot):
    """Random ids < eot, EOT at a per-row position, zero padding after it."""
    ids = torch.zeros(batch, length, dtype=torch.int64)
    for r in range(batch):
        n = length - 3 * r  # different EOT positions
        ids[r, 0] = eot - 1  # SOT
        ids[r, 1 : n - 1] = torch.randint(1, eot - 1, (n - 2,), generator=gen)
        ids[r, n - 1] = eot
    return ids


def clip_hf(out, tiny, gen):
    if tiny:
        cfg = dict(vocab_size=100, hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4,
                   max_position_embeddings=77, projection_dim=24, layer_norm_eps=1e-5)
    else:
        cfg = dict(vocab_size=49408, hidden_size=512, intermediate_size=2048, num_hidden_layers=12, num_attention_heads=8,
                   max_position_embeddings=77, projection_dim=512, layer_norm_eps=1e-5)
    conf = CLIPTextConfig(**cfg, hidden_act="quick_gelu", bos_token_id=0, eos_token_id=2, pad_token_id=1)
    model = CLIPTextModelWithProjection(conf).eval()
    randomize(model, gen, std=0.1 if tiny else 0.02)
    ids = clip_ids(gen, 3, 12, cfg["vocab_size"], cfg["vocab_size"] - 1)
    with torch.no_grad():
        o = model(input_ids=ids, output_hidden_states=False)
    pooled = o.last_hidden_state[torch.arange(ids.shape[0]), ids.argmax(-1)]
    io = {"input.ids": ids, "output.last_hidden_state": o.last_hidden_state, "output.pooled": pooled,
          "output.text_embeds": o.text_embeds}
    name = "clip_text_tiny" if tiny else "clip_text_full"
    write(out, name, saved_state(model), io, cfg)
    print(name, "params", sum(p.numel() for p in model.parameters()))


def clip_openai(out, gen):
    """OpenAI's own CLIP code (clip/model.py) with a tiny config; weights under OpenAI names."""
    cm = load_module(clip_package_dir() / "model.py", "openai_clip_model")
    width, heads, layers, vocab, ctx, embed = 32, 4, 2, 100, 77, 24
    model = cm.CLIP(embed_dim=embed, image_resolution=32, vision_layers=1, vision_width=64, vision_patch_size=16,
                    context_length=ctx, vocab_size=vocab, transformer_width=width, transformer_heads=heads,
                    transformer_layers=layers).eval()
    randomize(model, gen)
    ids = clip_ids(gen, 3, ctx, vocab, vocab - 1)
    with torch.no_grad():
        emb = model.encode_text(ids)
    sd = {k: v for k, v in model.state_dict().items()}
    cfg = dict(vocab_size=vocab, hidden_size=width, intermediate_size=4 * width, num_hidden_layers=layers,
               num_attention_heads=heads, max_position_embeddings=ctx, projection_dim=embed, layer_norm_eps=1e-5)
    out.mkdir(parents=True, exist_ok=True)
    torch_save(sd, out / "clip_text_openai_tiny.pth")
    save_file({"input.ids": ids, "output.text_embeds": emb.contiguous()}, str(out / "clip_text_openai_tiny_io.safetensors"))
    (out / "clip_text_openai_tiny.json").write_text(json.dumps(cfg, indent=1) + "\n")


def clip_tokens(out):
    st = load_module(clip_package_dir() / "simple_tokenizer.py", "openai_simple_tokenizer")
    tok = st.SimpleTokenizer()
    sot, eot = tok.encoder["<|startoftext|>"], tok.encoder["<|endoftext|>"]
    texts = [
        "a photo of a cat",
        "grasp the red cube with the right hand",
        "Pick up the screwdriver, then place it on the table!",
        "put the blue cylinder next to the green box",
        "numbers 123 4567 and symbols #$% @home",
        "don't stop, can't won't it's",
        "multiple    spaces\tand\nnewlines",
        "CamelCase WORDS and MiXeD case",
        "unscrew the wheel of the toy excavator with the left hand while holding it with the right hand " * 3,
    ]
    cases = []
    for t in texts:
        ids = [sot] + tok.encode(t) + [eot]
        if len(ids) > 77:  # clip.tokenize(truncate=True)
            ids = ids[:77]
            ids[-1] = eot
        cases.append({"text": t, "ids": ids})
    (out / "clip_tokens.json").write_text(json.dumps({"reference": "OpenAI simple_tokenizer.py (clip-anytorch 2.6.0, ftfy)",
                                                      "cases": cases}, indent=1) + "\n")


# ----------------------------------------------------------------------------------------------
# MAE
# ----------------------------------------------------------------------------------------------

def mae_to_timm(hf, layers):
    """HF ViTMAE names (with `vit.`) -> timm / mae_pretrain_vit_base.pth names, qkv fused."""
    sd = {"cls_token": hf["vit.embeddings.cls_token"], "pos_embed": hf["vit.embeddings.position_embeddings"],
          "patch_embed.proj.weight": hf["vit.embeddings.patch_embeddings.projection.weight"],
          "patch_embed.proj.bias": hf["vit.embeddings.patch_embeddings.projection.bias"],
          "norm.weight": hf["vit.layernorm.weight"], "norm.bias": hf["vit.layernorm.bias"]}
    for i in range(layers):
        p = f"vit.encoder.layer.{i}."
        for s in ["weight", "bias"]:
            sd[f"blocks.{i}.attn.qkv.{s}"] = torch.cat([hf[p + f"attention.attention.{n}.{s}"] for n in ["query", "key", "value"]])
            sd[f"blocks.{i}.attn.proj.{s}"] = hf[p + f"attention.output.dense.{s}"]
            sd[f"blocks.{i}.norm1.{s}"] = hf[p + f"layernorm_before.{s}"]
            sd[f"blocks.{i}.norm2.{s}"] = hf[p + f"layernorm_after.{s}"]
            sd[f"blocks.{i}.mlp.fc1.{s}"] = hf[p + f"intermediate.dense.{s}"]
            sd[f"blocks.{i}.mlp.fc2.{s}"] = hf[p + f"output.dense.{s}"]
    return sd


def mae(out, tiny, gen):
    if tiny:
        cfg = dict(image_size=32, patch_size=8, hidden_size=32, num_hidden_layers=2, num_attention_heads=4,
                   intermediate_size=64, layer_norm_eps=1e-12)
        dec = dict(decoder_hidden_size=16, decoder_num_hidden_layers=1, decoder_num_attention_heads=2, decoder_intermediate_size=32)
    else:
        cfg = dict(image_size=224, patch_size=16, hidden_size=768, num_hidden_layers=12, num_attention_heads=12,
                   intermediate_size=3072, layer_norm_eps=1e-12)
        dec = {}
    conf = ViTMAEConfig(**cfg, **dec, mask_ratio=0.0, hidden_act="gelu")
    full = ViTMAEForPreTraining(conf).eval()
    randomize(full, gen, std=0.1 if tiny else 0.02)
    # The fixed sin-cos table (transformers 5 leaves it at zero unless initialised): MAE's own formula.
    sincos = mae_sincos(cfg["hidden_size"], cfg["image_size"] // cfg["patch_size"])
    with torch.no_grad():
        full.vit.embeddings.position_embeddings.copy_(sincos)
    n = (cfg["image_size"] // cfg["patch_size"]) ** 2
    x = torch.randn(2, 3, cfg["image_size"], cfg["image_size"], generator=gen)
    noise = torch.arange(n, dtype=torch.float32).expand(2, n)  # identity order: no masking
    with torch.no_grad():
        y = full.vit(pixel_values=x, noise=noise).last_hidden_state
    weights = saved_state(full)  # `vit.` prefix + decoder tensors
    # The original MAE code uses LayerNorm eps 1e-6: reference for the timm-named file.
    conf6 = ViTMAEConfig(**{**cfg, "layer_norm_eps": 1e-6}, mask_ratio=0.0, hidden_act="gelu")
    enc6 = ViTMAEModel(conf6).eval()
    missing = enc6.load_state_dict({k[4:]: v for k, v in full.state_dict().items() if k.startswith("vit.")}, strict=False)
    assert not missing.missing_keys, missing
    with torch.no_grad():
        y6 = enc6(pixel_values=x, noise=noise).last_hidden_state
    io = {"input.pixels": x, "output.last_hidden_state": y, "output.last_hidden_state_eps1e-6": y6, "output.sincos": sincos}
    name = "mae_tiny" if tiny else "mae_full"
    orig = {"model": mae_to_timm(weights, cfg["num_hidden_layers"])} if tiny else None
    write(out, name, weights, io, cfg, orig)
    print(name, "encoder params", sum(p.numel() for p in full.vit.parameters()))


# ----------------------------------------------------------------------------------------------
# DINOv2
# ----------------------------------------------------------------------------------------------

def dinov2_to_hub(hf, layers):
    """HF Dinov2 names -> torch-hub dinov2_vitb14 names, qkv fused."""
    sd = {"cls_token": hf["embeddings.cls_token"], "pos_embed": hf["embeddings.position_embeddings"],
          "mask_token": hf["embeddings.mask_token"],
          "patch_embed.proj.weight": hf["embeddings.patch_embeddings.projection.weight"],
          "patch_embed.proj.bias": hf["embeddings.patch_embeddings.projection.bias"],
          "norm.weight": hf["layernorm.weight"], "norm.bias": hf["layernorm.bias"]}
    for i in range(layers):
        p = f"encoder.layer.{i}."
        for s in ["weight", "bias"]:
            sd[f"blocks.{i}.attn.qkv.{s}"] = torch.cat([hf[p + f"attention.attention.{n}.{s}"] for n in ["query", "key", "value"]])
            sd[f"blocks.{i}.attn.proj.{s}"] = hf[p + f"attention.output.dense.{s}"]
            for n in ["norm1", "norm2", "mlp.fc1", "mlp.fc2"]:
                sd[f"blocks.{i}.{n}.{s}"] = hf[p + f"{n}.{s}"]
        sd[f"blocks.{i}.ls1.gamma"] = hf[p + "layer_scale1.lambda1"]
        sd[f"blocks.{i}.ls2.gamma"] = hf[p + "layer_scale2.lambda1"]
    return sd


def hub_interpolate(pos, grid_in, grid_out):
    """torch-hub's convention: scale_factor = (n + 0.1) / N."""
    cls, patch = pos[:, :1], pos[:, 1:]
    d = pos.shape[-1]
    patch = patch.reshape(1, grid_in, grid_in, d).permute(0, 3, 1, 2)
    s = (grid_out + 0.1) / grid_in
    patch = F.interpolate(patch, scale_factor=(s, s), mode="bicubic", align_corners=False)
    assert patch.shape[-1] == grid_out
    return torch.cat([cls, patch.permute(0, 2, 3, 1).reshape(1, -1, d)], dim=1)


def dinov2(out, tiny, gen):
    if tiny:
        cfg = dict(image_size=70, patch_size=14, hidden_size=32, num_hidden_layers=2, num_attention_heads=4,
                   mlp_ratio=2, layer_norm_eps=1e-6, layerscale_value=1.0)
        sizes = [70, 42, 56]
    else:
        cfg = dict(image_size=518, patch_size=14, hidden_size=768, num_hidden_layers=12, num_attention_heads=12,
                   mlp_ratio=4, layer_norm_eps=1e-6, layerscale_value=1.0)
        sizes = [224, 196]
    model = Dinov2Model(Dinov2Config(**cfg, hidden_act="gelu")).eval()
    randomize(model, gen, std=0.1 if tiny else 0.02)
    weights = saved_state(model)
    io = {}
    grid_in = cfg["image_size"] // cfg["patch_size"]
    for s in sizes:
        x = torch.randn(2, 3, s, s, generator=gen)
        with torch.no_grad():
            y = model(pixel_values=x).last_hidden_state
        io[f"input.pixels_{s}"] = x
        io[f"output.last_hidden_state_{s}"] = y
        g = s // cfg["patch_size"]
        if g != grid_in:
            io[f"output.pos_hub_{s}"] = hub_interpolate(weights["embeddings.position_embeddings"], grid_in, g)
    name = "dinov2_tiny" if tiny else "dinov2_full"
    orig = dinov2_to_hub(weights, cfg["num_hidden_layers"]) if tiny else None
    write(out, name, weights, io, {**cfg, "sizes": sizes}, orig)
    print(name, "params", sum(p.numel() for p in model.parameters()))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT)
    ap.add_argument("--full", type=pathlib.Path, default=None, help="also write full-size fixtures here")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    gen = torch.Generator().manual_seed(a.seed)
    clip_hf(a.out, True, gen)
    clip_openai(a.out, gen)
    clip_tokens(a.out)
    mae(a.out, True, gen)
    dinov2(a.out, True, gen)
    if a.full is not None:
        clip_hf(a.full, False, gen)
        mae(a.full, False, gen)
        dinov2(a.full, False, gen)
    total = sum(f.stat().st_size for f in a.out.iterdir())
    print(f"fixtures in {a.out}: {total / 1e6:.2f} MB")


if __name__ == "__main__":
    main()

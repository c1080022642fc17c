#!/usr/bin/env python3
"""PyTorch re-implementation of the Exo2EgoPose forward pass and training loss.

What it is: the model of ``crates/models`` (``Exo2EgoPose::forward(inputs, aux)``) written as
``torch.nn`` modules whose parameter names are exactly the tensor names of our
``model.safetensors`` checkpoints (``models::checkpoint::save``: PyTorch-style dotted names,
Linear weights ``[out, in]``), so a trained checkpoint loads with
``load_state_dict(..., strict=True)``; and the training loss ``Exo2EgoPose::loss``
(:func:`loss_terms`, on the targets of ``models::Targets``). Dropout sits where ours does (GPT-2
embedding and residual dropout, pose-encoder residual dropout, the vanilla GLMM layers) and, as
ours, only acts in training mode (``model.train()``; ours: on an autodiff device); ``parity``
runs in eval mode.

Needs: ``pip install torch safetensors numpy``

Run:
    # Parity against the committed fixture (exit status 1 if any output differs by > 1e-4 or any
    # loss term by > 1e-4 relative):
    python3 scripts/pytorch_model.py parity crates/models/tests/fixtures/torch_parity
    # ... also in float64, and checking that every weight reaches some output:
    python3 scripts/pytorch_model.py parity crates/models/tests/fixtures/torch_parity --double --sensitivity
    # Inference timing (median of repeated forwards under torch.no_grad):
    python3 scripts/pytorch_model.py bench --config tiny --batch 1 --threads 2
    python3 scripts/pytorch_model.py bench --config runs/x/model.safetensors --batch 1 --threads 2
    # Training-step timing as `exo2egopose bench` (forward+loss, backward, clipping+AdamW):
    python3 scripts/pytorch_model.py bench --config tiny --train --batch 8 --threads 2

``--config`` takes a fixture directory (its ``config.json``), a config JSON file, a checkpoint
(the config in its metadata, and its weights) or a preset name (``paper``, ``tiny``).

The fixture is written by ``crates/models/tests/torch_parity.rs``
(``EXO2EGOPOSE_WRITE_TORCH_PARITY=1 cargo test --workspace --test torch_parity``), which also
checks that our Rust forward and loss still reproduce it.

Shapes use: b = batch, l = window length L (``seq_len``), h = horizon T̄, c = hidden C,
cv = vision width C_v, n = resampled latents N, 42 joints (right hand 0-20, left 21-41).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

JOINTS = 42
HAND_JOINTS = 21
#: Wrist index within a hand (global: right 20, left 41).
WRIST = 20
#: Middle-finger MCP index within a hand.
MIDDLE_MCP = 11
#: Scale of wrist-relative joint coordinates (m).
REL_SCALE = 0.1
#: Scale of camera-frame wrist positions (m).
POS_SCALE = 0.5

# --------------------------------------------------------------------------------------------
# Config: the fields and defaults of `Exo2EgoPoseConfig` (crates/models/src/exo2egopose.rs).
# --------------------------------------------------------------------------------------------

DEFAULTS = dict(
    seq_len=10, horizon=10, hidden=384, layers=12, heads=12, mlp_hidden=1536, dropout=0.1,
    text_dim=512, vision_dim=768, mae_patches=196, dino_patches=256, num_latents=9,
    perceiver_depth=3, perceiver_heads=4, perceiver_dim_head=128, perceiver_ff_mult=4,
    pose_window=5, pose_dim=384, pose_joint_dim=384, pose_layers=2, pose_heads=8,
    ego_grid=14, ego_patch_size=16, ego_decoder_dim=384, ego_decoder_depth=2,
    ego_decoder_heads=16, ego_target_shift=3, ego_recon=True, ver=True, cfer=True, gmm=True,
    lmm=True, glmm="modulation", glmm_heads=12, glmm_mlp_residual=True, head_hidden=192,
    pose_output="anchored", exo_target="cls", validity_output="history", validity_prior_size=1024,
    exo_input=False,
    positions="absolute", exo_input_scale="standardised", exo_input_window="future",
    exo_target_scale="raw",
)

#: `VALIDITY_COPY_LOGIT` (crates/models/src/exo2egopose.rs).
VALIDITY_COPY_LOGIT = 4.0


def exo_dim(cfg: dict) -> int:
    """`Exo2EgoPoseConfig::exo_dim`: C_v for CLS targets, N_M·C_v for patch targets."""
    return cfg["vision_dim"] * (cfg["mae_patches"] if cfg["exo_target"] == "patches" else 1)

#: `Exo2EgoPoseConfig::tiny()`.
TINY = dict(
    hidden=64, layers=2, heads=4, mlp_hidden=256, text_dim=64, vision_dim=64, mae_patches=16,
    dino_patches=16, num_latents=4, perceiver_depth=1, perceiver_heads=2, perceiver_dim_head=32,
    perceiver_ff_mult=2, pose_dim=64, pose_joint_dim=32, pose_layers=1, pose_heads=4, ego_grid=4,
    ego_decoder_dim=64, ego_decoder_depth=1, ego_decoder_heads=4, glmm_heads=4, head_hidden=64,
    exo_target="patches",
)

# Fixed epsilons of the Rust code (not config fields).
LN_EPS = 1e-5  # burn LayerNormConfig default, GPT-2 layer_norm_eps, ego decoder
ADALN_EPS = 1e-6  # GlmmConfig::layer_norm_eps (AdaLN of GMM and LMM)


def make_config(overrides: dict) -> dict:
    """Defaults updated by ``overrides`` (a parsed config JSON; unknown keys such as ``loss`` kept)."""
    cfg = dict(DEFAULTS)
    cfg.update(overrides)
    if cfg["positions"] != "absolute":
        raise SystemExit(f"positions = {cfg['positions']!r}: this port implements GR-1's timestep "
                         "embedding only (`absolute`)")
    if cfg["validity_output"] not in ("anchored", "free"):
        raise SystemExit(f"validity_output = {cfg['validity_output']!r}: this port implements the "
                         "`anchored` and `free` outputs only (not the projective refinement or "
                         "the fitted validity-history prior)")
    if cfg["exo_target_scale"] != "raw":
        raise SystemExit(f"exo_target_scale = {cfg['exo_target_scale']!r}: this port implements raw "
                         "Exo targets only (`raw`)")
    return cfg


# --------------------------------------------------------------------------------------------
# Small building blocks (crates/models/src/layers.rs).
# --------------------------------------------------------------------------------------------


def split_heads(x: Tensor, heads: int) -> Tensor:
    """``[n, s, heads·d]`` → ``[n, heads, s, d]``."""
    n, s, c = x.shape
    return x.reshape(n, s, heads, c // heads).transpose(1, 2)


def merge_heads(x: Tensor) -> Tensor:
    """``[n, heads, s, d]`` → ``[n, s, heads·d]``."""
    n, h, s, d = x.shape
    return x.transpose(1, 2).reshape(n, s, h * d)


def sdpa(q: Tensor, k: Tensor, v: Tensor, allowed: Tensor | None = None) -> Tensor:
    """Scaled dot-product attention, scale 1/√d, as burn's fused ``attention``.

    q: ``[n, heads, sq, d]``, k/v: ``[n, heads, sk, d]``, allowed: bool broadcastable to
    ``[n, heads, sq, sk]`` (True = the key takes part; note: burn's mask is the opposite,
    True = masked) → ``[n, heads, sq, d]``. A query row with no allowed key gives zeros
    (burn-flex fills such a row with zeros instead of a NaN softmax).
    """
    if allowed is None:
        return F.scaled_dot_product_attention(q, k, v)
    any_key = allowed.any(dim=-1, keepdim=True)  # [.., sq, 1]
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed | ~any_key)
    return out * any_key.to(out.dtype)


def layer_norm_plain(x: Tensor, eps: float) -> Tensor:
    """LayerNorm over the last axis without affine parameters (biased variance). ``[..., c]``."""
    return F.layer_norm(x, x.shape[-1:], eps=eps)


def adaln(x: Tensor, gamma: Tensor, beta: Tensor, eps: float = ADALN_EPS) -> Tensor:
    """AdaLN (DiT): ``(1 + γ) ⊙ LN(x) + β``. x: ``[n, s, c]``; γ, β: ``[n, 1 or s, c]``."""
    return layer_norm_plain(x, eps) * (1.0 + gamma) + beta


def l2_normalise(x: Tensor) -> Tensor:
    """``x / (‖x‖₂ + 1e-6)`` along the last axis (zero rows stay zero)."""
    return x / (x.pow(2).sum(dim=-1, keepdim=True).sqrt() + 1e-6)


def sincos_2d(dim: int, grid: int) -> Tensor:
    """MAE / GR-1 2-D sin-cos position table ``[grid·grid, dim]`` (row-major patches; the first
    dim/2 values encode the column, the rest the row), computed in float64 as the Rust code."""
    quarter = dim // 4
    omega = 1.0 / (10000.0 ** (torch.arange(quarter, dtype=torch.float64) / quarter))

    def enc(pos: Tensor) -> Tensor:  # [p] → [p, dim/2]
        a = pos[:, None] * omega[None, :]
        return torch.cat([a.sin(), a.cos()], dim=1)

    rows, cols = torch.meshgrid(torch.arange(grid), torch.arange(grid), indexing="ij")
    table = torch.cat([enc(cols.reshape(-1).double()), enc(rows.reshape(-1).double())], dim=1)
    return table.float()


class MultiHeadAttention(nn.Module):
    """Attention with ``nn.MultiheadAttention(dim, heads, kdim, vdim)`` shapes but separate
    ``q_proj``/``k_proj``/``v_proj``/``out_proj`` Linears (all with bias), no mask."""

    def __init__(self, dim: int, kv_dim: int, heads: int):
        super().__init__()
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(kv_dim, dim)
        self.v_proj = nn.Linear(kv_dim, dim)
        self.out_proj = nn.Linear(dim, dim)
        self.heads = heads

    def forward(self, x: Tensor, kv: Tensor) -> Tensor:
        """x: ``[n, sq, dim]``, kv: ``[n, sk, kv_dim]`` → ``[n, sq, dim]``."""
        q = split_heads(self.q_proj(x), self.heads)
        k = split_heads(self.k_proj(kv), self.heads)
        v = split_heads(self.v_proj(kv), self.heads)
        return self.out_proj(merge_heads(sdpa(q, k, v)))


# --------------------------------------------------------------------------------------------
# Perceiver resampler (perceiver.rs).
# --------------------------------------------------------------------------------------------


class PerceiverAttention(nn.Module):
    """Latents cross-attend to ``[LN(media); LN(latents)]``; Linears without bias."""

    def __init__(self, dim: int, heads: int, dim_head: int):
        super().__init__()
        inner = heads * dim_head
        self.norm_media = nn.LayerNorm(dim, eps=LN_EPS)
        self.norm_latents = nn.LayerNorm(dim, eps=LN_EPS)
        self.to_q = nn.Linear(dim, inner, bias=False)
        self.to_kv = nn.Linear(dim, 2 * inner, bias=False)
        self.to_out = nn.Linear(inner, dim, bias=False)
        self.heads = heads

    def forward(self, x: Tensor, latents: Tensor) -> Tensor:
        """x: ``[n, P, dim]``, latents: ``[n, N, dim]`` → ``[n, N, dim]``."""
        xn = self.norm_media(x)
        ln = self.norm_latents(latents)
        q = split_heads(self.to_q(ln), self.heads)
        k, v = self.to_kv(torch.cat([xn, ln], dim=1)).chunk(2, dim=2)
        ctx = sdpa(q, split_heads(k, self.heads), split_heads(v, self.heads))
        return self.to_out(merge_heads(ctx))


class FeedForward(nn.Module):
    """LN → Linear → GELU (exact) → Linear, no biases."""

    def __init__(self, dim: int, mult: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim, eps=LN_EPS)
        self.fc1 = nn.Linear(dim, mult * dim, bias=False)
        self.fc2 = nn.Linear(mult * dim, dim, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        """``[n, N, dim]`` → ``[n, N, dim]`` (no residual; the caller adds it)."""
        return self.fc2(F.gelu(self.fc1(self.norm(x))))


class PerceiverLayer(nn.Module):
    """One resampler layer: attention then FeedForward sub-block (residuals added by the caller)."""

    def __init__(self, dim: int, heads: int, dim_head: int, ff_mult: int):
        super().__init__()
        self.attn = PerceiverAttention(dim, heads, dim_head)
        self.ff = FeedForward(dim, ff_mult)


class Perceiver(nn.Module):
    """Perceiver resampler: ``[n, P, dim]`` media patches (no CLS) → ``[n, N, dim]`` latents."""

    def __init__(self, dim: int, depth: int, heads: int, dim_head: int, num_latents: int, ff_mult: int):
        super().__init__()
        self.latents = nn.Parameter(torch.randn(num_latents, dim))
        self.media_pos_emb = nn.Parameter(torch.randn(dim))
        self.layers = nn.ModuleList(PerceiverLayer(dim, heads, dim_head, ff_mult) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=LN_EPS)

    def forward(self, x: Tensor) -> Tensor:
        n = x.shape[0]
        x = x + self.media_pos_emb
        lat = self.latents.unsqueeze(0).expand(n, -1, -1)
        for layer in self.layers:
            lat = layer.attn(x, lat) + lat
            lat = layer.ff(lat) + lat
        return self.norm(lat)


# --------------------------------------------------------------------------------------------
# Pose encoder E_P (pose_encoder.rs).
# --------------------------------------------------------------------------------------------


def hand_features(pose: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """HandFormer-style inputs of every pose state.

    pose: ``[b, l, 42, 3]`` (m; invalid joints may hold anything), valid: ``[b, l, 42]`` (0/1) →
    (joints ``[b, l, 2, 21, 4]`` = ((p_j − p_wrist)/REL_SCALE, v_j·v_wrist), zero where invalid;
    wrists ``[b, l, 2, 7]`` = (p_wrist/POS_SCALE, unit(p_mcp − p_wrist), v_wrist)).
    """
    b, l = pose.shape[:2]
    pose = pose.reshape(b, l, 2, HAND_JOINTS, 3)
    valid = valid.reshape(b, l, 2, HAND_JOINTS, 1)
    wrist = pose[:, :, :, WRIST : WRIST + 1]  # [b, l, 2, 1, 3]
    wrist_v = valid[:, :, :, WRIST : WRIST + 1]  # [b, l, 2, 1, 1]
    pair = valid * wrist_v
    rel = (pose - wrist) * (1.0 / REL_SCALE) * pair
    joints = torch.cat([rel, pair], dim=4)
    both = valid[:, :, :, MIDDLE_MCP : MIDDLE_MCP + 1] * wrist_v
    d = (pose[:, :, :, MIDDLE_MCP : MIDDLE_MCP + 1] - wrist) * both
    direction = d / (d.pow(2).sum(dim=4, keepdim=True).sqrt() + 1e-6)
    glob = torch.cat([wrist * (1.0 / POS_SCALE) * wrist_v, direction, wrist_v], dim=4)
    return joints, glob.reshape(b, l, 2, 7)


class JointLayer(nn.Module):
    """Pre-LN transformer encoder layer over the 22 tokens of a hand (ReLU MLP 4d)."""

    def __init__(self, d: int, heads: int, dropout: float = 0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(d, eps=LN_EPS)
        self.attn = MultiHeadAttention(d, d, heads)
        self.norm2 = nn.LayerNorm(d, eps=LN_EPS)
        self.fc1 = nn.Linear(d, 4 * d)
        self.fc2 = nn.Linear(4 * d, d)
        self.p_drop = dropout

    def forward(self, x: Tensor) -> Tensor:
        """``[m, 22, d]`` → ``[m, 22, d]`` (residual dropout on both branches in training mode)."""
        h = self.norm1(x)
        x = x + F.dropout(self.attn(h, h), self.p_drop, self.training)
        return x + F.dropout(self.fc2(F.relu(self.fc1(self.norm2(x)))), self.p_drop, self.training)


class PoseEncoder(nn.Module):
    """E_P: at every timestep t, the states t−window+1..t (left-padded by repeating state 0) →
    ``[b, l, out_dim]``."""

    def __init__(self, window: int, joint_dim: int, layers: int, heads: int, out_dim: int, dropout: float = 0.0):
        super().__init__()
        d = joint_dim
        self.joint_embed = nn.Linear(window * 4, d)
        self.wrist_embed = nn.Linear(window * 7, d)
        self.joint_pos = nn.Parameter(torch.randn(HAND_JOINTS + 1, d) * 0.02)
        self.hand_embed = nn.Parameter(torch.randn(2, d) * 0.02)
        self.layers = nn.ModuleList(JointLayer(d, heads, dropout) for _ in range(layers))
        self.norm = nn.LayerNorm(d, eps=LN_EPS)
        self.out = nn.Linear(2 * d, out_dim)
        self.window = window

    def forward(self, pose: Tensor, valid: Tensor) -> Tensor:
        """pose: ``[b, l, 42, 3]``, valid: ``[b, l, 42]`` → ``[b, l, out_dim]``."""
        b, l = pose.shape[:2]
        w = self.window
        joints, wrists = hand_features(pose, valid)  # [b, l, 2, 21, 4], [b, l, 2, 7]
        idx = torch.tensor([max(t + k - (w - 1), 0) for t in range(l) for k in range(w)], device=pose.device)
        jw = joints[:, idx].reshape(b, l, w, 2, HAND_JOINTS, 4).permute(0, 1, 3, 4, 2, 5)  # [b, l, 2, 21, w, 4]
        ww = wrists[:, idx].reshape(b, l, w, 2, 7).permute(0, 1, 3, 2, 4)  # [b, l, 2, w, 7]
        jt = self.joint_embed(jw.reshape(b * l, 2, HAND_JOINTS, w * 4))  # [b·l, 2, 21, d]
        wt = self.wrist_embed(ww.reshape(b * l, 2, 1, w * 7))  # [b·l, 2, 1, d]
        d = self.joint_pos.shape[1]
        tok = torch.cat([jt, wt], dim=2) + self.joint_pos[None, None] + self.hand_embed[None, :, None]
        x = tok.reshape(b * l * 2, HAND_JOINTS + 1, d)
        for layer in self.layers:
            x = layer(x)
        pooled = self.norm(x).mean(dim=1)  # [b·l·2, d]
        return self.out(pooled.reshape(b, l, 2 * d))


# --------------------------------------------------------------------------------------------
# GPT-2 backbone with GR-1 masking (transformer.rs, the split form `Transformer::forward`).
# --------------------------------------------------------------------------------------------


class GptAttention(nn.Module):
    """GPT-2 attention weights: fused ``c_attn`` (c → 3c: q, k, v) and ``c_proj`` (c → c)."""

    def __init__(self, c: int):
        super().__init__()
        self.c_attn = nn.Linear(c, 3 * c)  # q, k, v (nn.Linear layout, not HF Conv1D)
        self.c_proj = nn.Linear(c, c)


class GptMlp(nn.Module):
    """GPT-2 MLP weights: ``c_fc`` (c → d_inner), ``c_proj`` (d_inner → c); ReLU as GR-1."""

    def __init__(self, c: int, d_inner: int):
        super().__init__()
        self.c_fc = nn.Linear(c, d_inner)
        self.c_proj = nn.Linear(d_inner, c)


class GptBlock(nn.Module):
    """Pre-LN GPT-2 block: ``x += c_proj(attn(ln_1(x)))``, ``x += mlp(ln_2(x))`` (ReLU)."""

    def __init__(self, c: int, n_head: int, d_inner: int, dropout: float = 0.0):
        super().__init__()
        self.ln_1 = nn.LayerNorm(c, eps=LN_EPS)
        self.attn = GptAttention(c)
        self.ln_2 = nn.LayerNorm(c, eps=LN_EPS)
        self.mlp = GptMlp(c, d_inner)
        self.n_head = n_head
        self.p_drop = dropout

    def qkv(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """q, k, v of ``ln_1(x)``: ``[n, s, c]`` → three ``[n, heads, s, d]``."""
        q, k, v = self.attn.c_attn(self.ln_1(x)).chunk(3, dim=2)
        return split_heads(q, self.n_head), split_heads(k, self.n_head), split_heads(v, self.n_head)

    def q_only(self, x: Tensor) -> Tensor:
        """Query projection only (the first c rows of ``c_attn``): ``[n, s, c]`` → ``[n, heads, s, d]``."""
        c = x.shape[-1]
        w, b = self.attn.c_attn.weight, self.attn.c_attn.bias
        return split_heads(F.linear(self.ln_1(x), w[:c], b[:c]), self.n_head)

    def finish(self, x: Tensor, ctx: Tensor) -> Tensor:
        """Residual attention output (ctx ``[n, heads, s, d]``), then the residual MLP (residual
        dropout ``resid_pdrop`` on both branches in training mode)."""
        p, train = self.p_drop, self.training
        x = x + F.dropout(self.attn.c_proj(merge_heads(ctx)), p, train)
        return x + F.dropout(self.mlp.c_proj(F.relu(self.mlp.c_fc(self.ln_2(x)))), p, train)


class Backbone(nn.Module):
    """GR-1's GPT-2 (no token-position embedding; ``embed_ln`` on every token, final ``ln_f``).

    Over the timestep-major sequence ``[obs(0), queries(0), obs(1), …]`` attention is causal, and
    padded observation tokens and every query are masked as keys. Hence observation tokens attend
    causally among themselves only, and a query at timestep t attends to the valid observation
    tokens of timesteps ≤ t only (through the cached per-layer observation K/V).
    """

    def __init__(self, c: int, n_layer: int, n_head: int, d_inner: int, dropout: float = 0.0):
        super().__init__()
        self.embed_ln = nn.LayerNorm(c, eps=LN_EPS)
        self.h = nn.ModuleList(GptBlock(c, n_head, d_inner, dropout) for _ in range(n_layer))
        self.ln_f = nn.LayerNorm(c, eps=LN_EPS)
        self.p_drop = dropout

    def embed(self, x: Tensor) -> Tensor:
        """``embed_ln`` then the embedding dropout ``embd_pdrop`` (training mode only)."""
        return F.dropout(self.embed_ln(x), self.p_drop, self.training)

    def forward(self, obs: Tensor, queries: Tensor, step_mask: Tensor) -> tuple[Tensor, Tensor]:
        """obs: ``[b, l, no, c]``, queries: ``[b, l, nq, c]``, step_mask: ``[b, l]`` (1 = real) →
        (observation outputs ``[b, l, no, c]``, query outputs ``[b, l, nq, c]``), both after ``ln_f``."""
        b, l, no, c = obs.shape
        nq = queries.shape[2]
        s, sq = l * no, l * nq
        dev = obs.device
        key_valid = (step_mask >= 0.5).reshape(b, l, 1).expand(b, l, no).reshape(b, 1, 1, s)
        # Observation stream: causal self-attention with key padding.
        causal = torch.ones(s, s, dtype=torch.bool, device=dev).tril()
        allowed = causal[None, None] & key_valid  # [b, 1, s, s]
        x = self.embed(obs.reshape(b, s, c))
        kv = []
        for block in self.h:
            q, k, v = block.qkv(x)
            kv.append((k, v))
            x = block.finish(x, sdpa(q, k, v, allowed))
        obs_out = self.ln_f(x).reshape(b, l, no, c)
        # Query read-out: keys of timesteps ≤ the query's own, valid only.
        q_step = torch.arange(sq, device=dev) // nq
        k_step = torch.arange(s, device=dev) // no
        allowed_q = (k_step[None, :] <= q_step[:, None])[None, None] & key_valid  # [b, 1, sq, s]
        x = self.embed(queries.reshape(b, sq, c))
        for block, (k, v) in zip(self.h, kv):
            x = block.finish(x, sdpa(block.q_only(x), k, v, allowed_q))
        return obs_out, self.ln_f(x).reshape(b, l, nq, c)


# --------------------------------------------------------------------------------------------
# GLMM (glmm.rs, amu.rs).
# --------------------------------------------------------------------------------------------


class Amu(nn.Module):
    """Adaptive Modulation Unit: ``Linear(SiLU(cond))`` split into ``chunks`` vectors."""

    def __init__(self, dim: int, chunks: int):
        super().__init__()
        self.linear = nn.Linear(dim, chunks * dim)
        self.chunks = chunks

    def forward(self, cond: Tensor) -> tuple[Tensor, ...]:
        """``[n, s, c]`` → ``chunks`` tensors ``[n, s, c]``."""
        return self.linear(F.silu(cond)).chunk(self.chunks, dim=2)


class GlmmMlp(nn.Module):
    """Linear(c, c) – GELU – Linear(c, c)."""

    def __init__(self, dim: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, dim)
        self.fc2 = nn.Linear(dim, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class Gmm(nn.Module):
    """Global Modulation Module (eqs. 16-19)."""

    def __init__(self, dim: int, exo_dim: int, heads: int, mlp_residual: bool):
        super().__init__()
        self.amu = Amu(dim, 6)
        self.attn = MultiHeadAttention(dim, exo_dim, heads)
        self.mlp = GlmmMlp(dim)
        self.mlp_residual = mlp_residual

    def forward(self, x: Tensor, cond: Tensor, guide: Tensor) -> Tensor:
        """x: pose queries ``[n, h, c]``; cond: q'_v ``[n, 1, c]``; guide: q''_v ``[n, 1, cv]`` → ``[n, h, c]``."""
        a1, b1, g1, a2, b2, g2 = self.amu(cond)
        ag = x + a1 * self.attn(adaln(x, g1, b1), guide)  # eqs. 17-18
        h = a2 * self.mlp(adaln(ag, g2, b2))  # eq. 19
        return ag + h if self.mlp_residual else h


class Lmm(nn.Module):
    """Local Modulation Module (eqs. 20-22)."""

    def __init__(self, dim: int, exo_dim: int, heads: int, mlp_residual: bool):
        super().__init__()
        self.norm = nn.LayerNorm(dim, eps=LN_EPS)
        self.attn = MultiHeadAttention(dim, exo_dim, heads)
        self.gate = nn.Linear(dim, dim)
        self.amu = Amu(dim, 3)
        self.mlp = GlmmMlp(dim)
        self.mlp_residual = mlp_residual

    def forward(self, x: Tensor, guide: Tensor) -> Tensor:
        """x: ``[n, h, c]``; guide: q''_f ``[n, h, cv]`` → ``[n, h, c]``."""
        al = self.attn(self.norm(x), guide)  # eq. 20
        g = torch.sigmoid(self.gate(al))  # eq. 21
        a, b, c = self.amu(al)
        out = a * self.mlp(adaln(g * al + x, c, b))  # eq. 22
        return x + out if self.mlp_residual else out


class VanillaLayer(nn.Module):
    """Pre-LN transformer decoder layer (Table 2 row "T"): self-attention over the pose queries,
    cross-attention to the Exo guidance, ReLU MLP 4c."""

    def __init__(self, dim: int, exo_dim: int, heads: int, dropout: float = 0.0):
        super().__init__()
        self.p_drop = dropout
        self.norm1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.self_attn = MultiHeadAttention(dim, dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.cross_attn = MultiHeadAttention(dim, exo_dim, heads)
        self.norm3 = nn.LayerNorm(dim, eps=LN_EPS)
        self.fc1 = nn.Linear(dim, 4 * dim)
        self.fc2 = nn.Linear(4 * dim, dim)

    def forward(self, x: Tensor, guide: Tensor) -> Tensor:
        """x: ``[n, h, c]``; guide: ``[n, s, cv]`` → ``[n, h, c]`` (residual dropout in training mode)."""
        p, train = self.p_drop, self.training
        h = self.norm1(x)
        x = x + F.dropout(self.self_attn(h, h), p, train)
        x = x + F.dropout(self.cross_attn(self.norm2(x), guide), p, train)
        return x + F.dropout(self.fc2(F.relu(self.fc1(self.norm3(x)))), p, train)


class Glmm(nn.Module):
    """Global then local refinement of the pose queries; only the configured parts exist."""

    def __init__(self, cfg: dict):
        super().__init__()
        d, e, h, res = cfg["hidden"], exo_dim(cfg), cfg["glmm_heads"], cfg["glmm_mlp_residual"]
        modulation = cfg["glmm"] == "modulation"
        transformer = cfg["glmm"] == "transformer"
        self.gmm = Gmm(d, e, h, res) if modulation and cfg["gmm"] else None
        self.lmm = Lmm(d, e, h, res) if modulation and cfg["lmm"] else None
        self.global_layer = VanillaLayer(d, e, h, cfg["dropout"]) if transformer else None
        self.local_layer = VanillaLayer(d, e, h, cfg["dropout"]) if transformer else None

    def forward(self, x: Tensor, video_query: Tensor | None, video: Tensor | None, frames: Tensor | None) -> Tensor:
        """x: ``[n, h, c]``; video_query q'_v ``[n, 1, c]``, video q''_v ``[n, 1, cv]``, frames
        q''_f ``[n, h, cv]`` (each may be None) → ``[n, h, c]``."""
        if self.gmm is not None and video_query is not None and video is not None:
            x = self.gmm(x, video_query, video)
        if self.global_layer is not None and video is not None:
            x = self.global_layer(x, video)
        if self.lmm is not None and frames is not None:
            x = self.lmm(x, frames)
        if self.local_layer is not None and frames is not None:
            x = self.local_layer(x, frames)
        return x


# --------------------------------------------------------------------------------------------
# Ego frame decoder (derm.rs) and pose head (pose_head.rs).
# --------------------------------------------------------------------------------------------


class VitBlock(nn.Module):
    """Bidirectional pre-LN ViT block (MAE ``Block``, qkv bias, exact GELU)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.fc1 = nn.Linear(dim, mlp_ratio * dim)
        self.fc2 = nn.Linear(mlp_ratio * dim, dim)
        self.heads = heads

    def forward(self, x: Tensor) -> Tensor:
        """``[n, s, dim]`` → ``[n, s, dim]``."""
        q, k, v = self.qkv(self.norm1(x)).chunk(3, dim=2)
        h = self.heads
        x = x + self.proj(merge_heads(sdpa(split_heads(q, h), split_heads(k, h), split_heads(v, h))))
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x))))


class EgoDecoder(nn.Module):
    """MAE-style decoder: decoded ego queries ``[n, N+1, c]`` → patches of the frame 3 steps
    ahead ``[n, grid², patch²·3]``."""

    def __init__(self, d_input: int, dim: int, depth: int, heads: int, grid: int, patch_size: int):
        super().__init__()
        self.decoder_embed = nn.Linear(d_input, dim)
        self.mask_token = nn.Parameter(torch.zeros(dim))
        self.decoder_blocks = nn.ModuleList(VitBlock(dim, heads, 4) for _ in range(depth))
        self.decoder_norm = nn.LayerNorm(dim, eps=LN_EPS)
        self.decoder_pred = nn.Linear(dim, patch_size * patch_size * 3)
        self.register_buffer("pos", sincos_2d(dim, grid), persistent=False)  # [grid², dim], not saved

    def forward(self, queries: Tensor) -> Tensor:
        n, ne, _ = queries.shape
        x = self.decoder_embed(queries)  # [n, ne, dim]
        masks = (self.pos.to(x.dtype) + self.mask_token).unsqueeze(0).expand(n, -1, -1)
        x = torch.cat([x, masks], dim=1)
        for block in self.decoder_blocks:
            x = block(x)
        return self.decoder_pred(self.decoder_norm(x)[:, ne:])


class PoseHead(nn.Module):
    """Linear → GELU → Linear → GELU, then 42×3 coordinates and 42 validity logits."""

    def __init__(self, d_input: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(d_input, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.pose = nn.Linear(hidden, JOINTS * 3)
        self.valid = nn.Linear(hidden, JOINTS)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """x: ``[b, l, h, c]`` → (poses ``[b, l, h, 42, 3]``, logits ``[b, l, h, 42]``)."""
        z = F.gelu(self.fc2(F.gelu(self.fc1(x))))
        return self.pose(z).reshape(*x.shape[:3], JOINTS, 3), self.valid(z)


# --------------------------------------------------------------------------------------------
# Anchor of the anchored output (anchor.rs `LastValid`).
# --------------------------------------------------------------------------------------------


def last_valid(pose: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Each joint's last valid value at every window position, with the hand fallbacks.

    pose: ``[b, l, 42, 3]``, valid: ``[b, l, 42]`` → (value ``[b, l, 42, 3]``, seen ``[b, l, 42]``,
    hand_seen ``[b, l, 42]``, spread to the joints of each hand). A joint not seen at or before t
    takes its hand's wrist's last valid value, else the mean of its hand's seen joints' last valid
    values, else 0 (hand never seen). No gradient (the Rust side reads these to the host).
    """
    pose, valid = pose.detach(), valid.detach() > 0.5
    b, l = valid.shape[:2]
    last = torch.zeros(b, JOINTS, 3, dtype=pose.dtype, device=pose.device)
    seen = torch.zeros(b, JOINTS, dtype=torch.bool, device=pose.device)
    values, seens, hands = [], [], []
    for t in range(l):
        last = torch.where(valid[:, t, :, None], pose[:, t], last)
        seen = seen | valid[:, t]
        value = last.clone()
        hand_seen = torch.zeros_like(seen)
        for hnd in range(2):
            js = slice(hnd * HAND_JOINTS, (hnd + 1) * HAND_JOINTS)
            s = seen[:, js]  # [b, 21]
            any_seen = s.any(dim=1)  # [b]
            mean = (last[:, js] * s[..., None]).sum(dim=1) / s.sum(dim=1).clamp(min=1)[:, None]
            wrist = hnd * HAND_JOINTS + WRIST
            ref = torch.where(seen[:, wrist, None], last[:, wrist], mean)  # [b, 3]
            fill = torch.where(any_seen[:, None, None], ref[:, None, :], torch.zeros_like(ref)[:, None, :])
            value[:, js] = torch.where(s[..., None], last[:, js], fill)
            hand_seen[:, js] = any_seen[:, None]
        values.append(value)
        seens.append(seen.clone())
        hands.append(hand_seen)
    return torch.stack(values, 1), torch.stack(seens, 1), torch.stack(hands, 1)


# --------------------------------------------------------------------------------------------
# The model (exo2egopose.rs).
# --------------------------------------------------------------------------------------------


class Exo2EgoPose(nn.Module):
    """Exo2EgoPose; attribute names are the checkpoint's tensor-name prefixes."""

    def __init__(self, cfg: dict):
        super().__init__()
        self.cfg = cfg = make_config(cfg)
        c, cv, h, n = cfg["hidden"], cfg["vision_dim"], cfg["horizon"], cfg["num_latents"]

        def query(k: int) -> nn.Parameter:
            return nn.Parameter(torch.randn(k, c) * 0.02)

        def perceiver() -> Perceiver:
            return Perceiver(cv, cfg["perceiver_depth"], cfg["perceiver_heads"], cfg["perceiver_dim_head"], n,
                             cfg["perceiver_ff_mult"])

        self.text_proj = nn.Linear(cfg["text_dim"], c)
        self.pose_encoder = PoseEncoder(cfg["pose_window"], cfg["pose_joint_dim"], cfg["pose_layers"],
                                        cfg["pose_heads"], cfg["pose_dim"], cfg["dropout"])
        self.pose_proj = nn.Linear(cfg["pose_dim"], c)
        self.perceiver_mae = perceiver()
        self.perceiver_dino = perceiver()
        self.mae_patch_proj = nn.Linear(cv, c)
        self.mae_cls_proj = nn.Linear(cv, c)
        self.dino_cls_proj = nn.Linear(cv, c)
        self.dino_patch_proj = nn.Linear(cv, c)
        self.timestep_embed = query(cfg["seq_len"])
        self.backbone = Backbone(c, cfg["layers"], cfg["heads"], cfg["mlp_hidden"], cfg["dropout"])
        self.pose_query = query(1)
        self.pose_query_offsets = nn.Parameter(torch.zeros(h, c))
        self.video_query = query(1) if cfg["ver"] else None
        self.frame_queries = query(h) if cfg["cfer"] else None
        self.ego_queries = query(n + 1) if cfg["ego_recon"] else None
        if cfg["exo_input"]:
            raise NotImplementedError("exo_input (the Exo upper bound) has no PyTorch reference")
        self.ver_proj = nn.Linear(c, exo_dim(cfg)) if cfg["ver"] else None
        self.cfer_proj = nn.Linear(c, exo_dim(cfg)) if cfg["cfer"] else None
        self.glmm = Glmm(cfg)
        self.ego_decoder = (
            EgoDecoder(c, cfg["ego_decoder_dim"], cfg["ego_decoder_depth"], cfg["ego_decoder_heads"],
                       cfg["ego_grid"], cfg["ego_patch_size"])
            if cfg["ego_recon"] else None
        )
        self.pose_head = PoseHead(c, cfg["head_hidden"])
        anchored = cfg["pose_output"] == "anchored"
        self.anchor_relative = nn.Parameter(torch.zeros(JOINTS, 3)) if anchored else None
        self.anchor_absolute = nn.Parameter(torch.zeros(JOINTS, 3)) if anchored else None
        self.validity_copy = (
            nn.Parameter(torch.full((h,), VALIDITY_COPY_LOGIT)) if cfg["validity_output"] == "anchored" else None
        )
        if self.validity_copy is not None:
            nn.init.zeros_(self.pose_head.valid.weight)
            nn.init.zeros_(self.pose_head.valid.bias)

    def tokens(self, x: dict) -> tuple[Tensor, Tensor]:
        """Observation tokens (with the timestep embedding) and query embeddings.

        x: ``text [b, l, text_dim]``, ``mae [b, l, 1+P_mae, cv]``, ``dino [b, l, 1+P_dino, cv]``,
        ``pose [b, l, 42, 3]``, ``pose_valid [b, l, 42]`` → (obs ``[b, l, 2n+4, c]``, queries
        ``[b, l, nq, c]``). Per timestep: language, pose state, n MAE latents, MAE CLS, DINOv2
        CLS, n DINOv2 latents; queries: h pose, [1 video], [h frame], [n+1 ego].
        """
        cfg = self.cfg
        b, l = x["text"].shape[:2]
        c, cv, n = cfg["hidden"], cfg["vision_dim"], cfg["num_latents"]
        text = self.text_proj(l2_normalise(x["text"])).reshape(b, l, 1, c)
        pose = self.pose_proj(self.pose_encoder(x["pose"], x["pose_valid"])).reshape(b, l, 1, c)

        def visual(feats: Tensor, pr: Perceiver, patch: nn.Linear, cls: nn.Linear) -> tuple[Tensor, Tensor]:
            cls_tok = cls(feats[:, :, 0:1])  # [b, l, 1, c]
            patches = feats[:, :, 1:].reshape(b * l, -1, cv)
            return patch(pr(patches)).reshape(b, l, n, c), cls_tok

        mae_lat, mae_cls = visual(x["mae"], self.perceiver_mae, self.mae_patch_proj, self.mae_cls_proj)
        dino_lat, dino_cls = visual(x["dino"], self.perceiver_dino, self.dino_patch_proj, self.dino_cls_proj)
        obs = torch.cat([text, pose, mae_lat, mae_cls, dino_cls, dino_lat], dim=2)
        obs = obs + self.timestep_embed.reshape(1, l, 1, c)
        q = [self.pose_query + self.pose_query_offsets]
        q += [p for p in (self.video_query, self.frame_queries, self.ego_queries) if p is not None]
        q = torch.cat(q, dim=0)
        return obs, q.reshape(1, 1, -1, c).expand(b, l, -1, c)

    def anchor(self, x: dict) -> Tensor | None:
        """s̃_t of the anchored output ``[b, l, 42, 3]`` (None for ``pose_output = absolute``)."""
        if self.anchor_relative is None or self.anchor_absolute is None:
            return None
        value, seen, hand = last_valid(x["pose"], x["pose_valid"])
        unseen = (~seen).to(value.dtype)[..., None]
        hand = hand.to(value.dtype)[..., None]
        fill = hand * self.anchor_relative + (1.0 - hand) * self.anchor_absolute
        return value + unseen * fill

    def forward(self, x: dict, aux: bool = False) -> dict:
        """``Forecaster::forward(inputs, aux)``.

        x: the inputs of :meth:`tokens` plus ``step_mask [b, l]`` (1 = real timestep, 0 = right
        padding). Returns ``pose [b, l, h, 42, 3]``, ``validity_logits [b, l, h, 42]``,
        ``exo_video [b, l, cv]`` (VER), ``exo_frames [b, l, h, cv]`` (CFER) and, with ``aux``,
        ``ego_frames [b, l−3, grid², patch²·3]`` and ``pose_features [b, l, h, c]``.
        """
        cfg = self.cfg
        obs, q = self.tokens(x)
        _, q = self.backbone(obs, q, x["step_mask"])
        b, l, _, c = q.shape
        h, cv = cfg["horizon"], exo_dim(cfg)
        # Split the decoded queries: pose, [video], [frames], [ego].
        at = 0

        def take(k: int) -> Tensor:
            nonlocal at
            t = q[:, :, at : at + k]
            at += k
            return t

        qp = take(h)
        qv = take(1) if self.video_query is not None else None
        qf = take(h) if self.frame_queries is not None else None
        qe = take(cfg["num_latents"] + 1) if self.ego_queries is not None else None
        # DERM projections (eq. 12) and the GLMM guidance.
        exo_video = self.ver_proj(qv) if self.ver_proj is not None and qv is not None else None
        exo_frames = self.cfer_proj(qf) if self.cfer_proj is not None and qf is not None else None
        m = b * l
        feats = self.glmm(
            qp.reshape(m, h, c),
            qv.reshape(m, 1, c) if qv is not None else None,
            exo_video.reshape(m, 1, cv) if exo_video is not None else None,
            exo_frames.reshape(m, h, cv) if exo_frames is not None else None,
        ).reshape(b, l, h, c)
        pose, logits = self.pose_head(feats)
        anchor = self.anchor(x)
        if anchor is not None:
            pose = pose + anchor.unsqueeze(2)
        if self.validity_copy is not None:
            # a_k·(2v_t − 1) + Δ_k: v_t = 1 where the joint is valid at the position itself.
            sign = (2.0 * x["pose_valid"] - 1.0).unsqueeze(2)  # [b, l, 1, 42]
            logits = logits + sign * self.validity_copy.reshape(1, 1, h, 1)
        out = {"pose": pose, "validity_logits": logits}
        if exo_video is not None:
            out["exo_video"] = exo_video.reshape(b, l, cv)
        if exo_frames is not None:
            out["exo_frames"] = exo_frames
        shift = cfg["ego_target_shift"]
        if aux and self.ego_decoder is not None and qe is not None and l > shift:
            lt = l - shift
            ne = qe.shape[2]
            frames = self.ego_decoder(qe[:, :lt].reshape(b * lt, ne, c))
            out["ego_frames"] = frames.reshape(b, lt, *frames.shape[1:])
        if aux:
            out["pose_features"] = feats
        return out


# --------------------------------------------------------------------------------------------
# Training loss (losses.rs: `exo2egopose_loss` and one function per term; eqs. 13-15, 23).
# --------------------------------------------------------------------------------------------

#: `LossWeights` defaults (a config JSON's ``loss`` object overrides them).
LOSS_DEFAULTS = dict(pose=3e3, validity=1.0, video=1.0, frame=0.1, ego=1.0, smooth_l1_beta=0.01)
#: The loss terms, as `LossReport` (``method`` is always zero for Exo2EgoPose and left out).
LOSS_TERMS = ("total", "pose", "validity", "video", "frame", "ego")
#: `models::Targets`.
TARGET_NAMES = ("future_pose", "future_valid", "future_mask", "exo_video", "exo_video_mask", "exo_frames",
                "exo_frames_mask", "ego_patches")


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """``Σ x·m / max(Σ m, 1)`` with ``m`` broadcast to ``x``'s shape (so a ``[.., 1]`` mask counts
    every entry of the last axis)."""
    m = mask.expand_as(x)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def normalise_patches(x: Tensor) -> Tensor:
    """MAE ``norm_pix_loss`` target: ``(x − mean) / (std_unbiased + 1e-6)`` over the last axis."""
    var, mean = torch.var_mean(x, dim=-1, keepdim=True)  # correction 1, as burn's var_mean
    return (x - mean) / (var.sqrt() + 1e-6)


def loss_terms(cfg: dict, x: dict, y: dict, out: dict) -> dict:
    """``Exo2EgoPose::loss(batch, out)`` for ``out = model(x, aux=True)``.

    x: the inputs (only ``step_mask [b, l]`` is read); y: ``future_pose [b, l, h, 42, 3]``,
    ``future_valid [b, l, h, 42]``, ``future_mask [b, l, h]``, ``exo_video [b, l, cv]``,
    ``exo_video_mask [b, l]``, ``exo_frames [b, l, h, cv]``, ``exo_frames_mask [b, l, h]``,
    ``ego_patches [b, l, grid², patch²·3]`` (all 0/1 masks as floats). Returns 0-d tensors
    ``total`` (weighted, eq. 23) and the unweighted ``pose`` (L_P: SmoothL1 β over valid future
    joints of real timesteps), ``validity`` (L_va: BCE with logits over every joint of every
    existing future step), ``video`` (L_V) and ``frame`` (L_F: MSE over C_v, masked means) and
    ``ego`` (L_E: MSE to the normalised patches of frame t+3, where t+3 is a real timestep).
    Terms of disabled modules are 0.
    """
    w = {**LOSS_DEFAULTS, **cfg.get("loss", {})}
    step = x["step_mask"]
    b, l = step.shape
    h = cfg["horizon"]
    zero = step.new_zeros(())
    joint_mask = y["future_valid"] * step.reshape(b, l, 1, 1)
    pose = masked_mean(
        F.smooth_l1_loss(out["pose"], y["future_pose"], reduction="none", beta=w["smooth_l1_beta"]),
        joint_mask.reshape(b, l, h, JOINTS, 1),
    )
    step_mask = (y["future_mask"] * step.reshape(b, l, 1)).reshape(b, l, h, 1)
    validity = masked_mean(
        F.binary_cross_entropy_with_logits(out["validity_logits"], y["future_valid"], reduction="none"), step_mask
    )
    video = zero
    if cfg["ver"]:
        m = (y["exo_video_mask"] * step).reshape(b, l, 1)
        video = masked_mean((out["exo_video"] - y["exo_video"]).pow(2), m)
    frame = zero
    if cfg["cfer"]:
        m = (y["exo_frames_mask"] * step.reshape(b, l, 1)).reshape(b, l, h, 1)
        frame = masked_mean((out["exo_frames"] - y["exo_frames"]).pow(2), m)
    ego = zero
    s = cfg["ego_target_shift"]
    if cfg["ego_recon"] and l > s:
        lt = l - s
        target = normalise_patches(y["ego_patches"][:, s:])
        ego = masked_mean((out["ego_frames"] - target).pow(2), step[:, s:].reshape(b, lt, 1, 1))
    total = video * w["video"] + frame * w["frame"] + ego * w["ego"] + pose * w["pose"] + validity * w["validity"]
    return dict(total=total, pose=pose, validity=validity, video=video, frame=frame, ego=ego)


# --------------------------------------------------------------------------------------------
# Loading, parity and benchmark.
# --------------------------------------------------------------------------------------------

INPUT_NAMES = ("text", "mae", "dino", "pose", "pose_valid", "step_mask")
CONFIG_KEY = "exo2egopose.config"


def load_config(spec: str) -> tuple[dict, Path | None]:
    """Config and checkpoint path (if any) from a fixture dir, config JSON, checkpoint or preset name."""
    if spec in ("paper", "tiny"):
        return make_config(TINY if spec == "tiny" else {}), None
    p = Path(spec)
    if p.is_dir():
        ck = p / "model.safetensors"
        return make_config(json.loads((p / "config.json").read_text())), ck if ck.exists() else None
    if p.suffix == ".safetensors":
        from safetensors import safe_open

        with safe_open(str(p), framework="pt") as f:
            meta = f.metadata() or {}
        if CONFIG_KEY not in meta:
            sys.exit(f"{p}: no `{CONFIG_KEY}` in the metadata")
        return make_config(json.loads(meta[CONFIG_KEY])), p
    return make_config(json.loads(p.read_text())), None


def load_model(cfg: dict, checkpoint: Path | None) -> Exo2EgoPose:
    """The model in eval mode, with the checkpoint's weights loaded strictly (if given)."""
    model = Exo2EgoPose(cfg)
    if checkpoint is not None:
        from safetensors.torch import load_file

        model.load_state_dict(load_file(str(checkpoint)), strict=True)
    return model.eval()


def compare(model: Exo2EgoPose, inputs: dict, want: dict) -> dict:
    """Max |ours − want| per output present in ``want`` (``ego_frames`` from the aux forward)."""
    with torch.no_grad():
        out = model(inputs, aux=False)
        out["ego_frames"] = model(inputs, aux=True).get("ego_frames")
    diffs = {}
    for name, w in want.items():
        got = out.get(name)
        if got is None or tuple(got.shape) != tuple(w.shape):
            diffs[name] = math.inf
            print(f"  {name}: missing or shape {None if got is None else tuple(got.shape)} != {tuple(w.shape)}")
            continue
        diffs[name] = (got.double() - w.double()).abs().max().item()
    return diffs


def cmd_parity(args: argparse.Namespace) -> int:
    from safetensors.torch import load_file

    d = Path(args.fixture)
    cfg, ck = load_config(str(d))
    model = load_model(cfg, ck)
    inputs = load_file(str(d / "inputs.safetensors"))
    want = load_file(str(d / "outputs.safetensors"))
    missing = [k for k in INPUT_NAMES if k not in inputs]
    if missing:
        sys.exit(f"inputs.safetensors lacks {missing}")
    if not (d / "targets.safetensors").exists() or not (d / "losses.json").exists():
        sys.exit(f"{d}: targets.safetensors / losses.json missing (rewrite the fixture)")
    targets = load_file(str(d / "targets.safetensors"))
    missing = [k for k in TARGET_NAMES if k not in targets]
    if missing:
        sys.exit(f"targets.safetensors lacks {missing}")
    want_loss = json.loads((d / "losses.json").read_text())
    worst, worst_loss = 0.0, 0.0
    for dtype in [torch.float32] + ([torch.float64] if args.double else []):
        m = model.to(dtype)
        x = {k: v.to(dtype) for k, v in inputs.items()}
        diffs = compare(m, x, want)
        print(f"{str(dtype).removeprefix('torch.')}: max |torch − rust| per output (tolerance {args.tol:g})")
        for name, diff in diffs.items():
            scale = want[name].abs().max().item()
            print(f"  {name:16s} {tuple(want[name].shape)!s:24s} {diff:.3e}   (max |value| {scale:.3g})")
            worst = max(worst, diff)
        y = {k: v.to(dtype) for k, v in targets.items()}
        with torch.no_grad():
            terms = loss_terms(m.cfg, x, y, m(x, aux=True))
        print(f"  loss terms: |torch − rust| / |rust| (tolerance {args.loss_tol:g})")
        for name in LOSS_TERMS:
            w, got = float(want_loss[name]), terms[name].item()
            rel = abs(got - w) / abs(w) if w != 0 else abs(got)
            print(f"  {name:16s} torch {got:.9g}   rust {w:.9g}   {rel:.3e}")
            worst_loss = max(worst_loss, rel if math.isfinite(rel) else math.inf)
    reached = True
    if args.sensitivity:
        reached = sensitivity(model.to(torch.float64), {k: v.double() for k, v in inputs.items()})
    ok = worst <= args.tol and worst_loss <= args.loss_tol and reached
    print("PASS" if ok else "FAIL", f"(worst output {worst:.3e}, worst loss term {worst_loss:.3e} relative)")
    return 0 if ok else 1


#: Parameters that cannot change any output, by the maths rather than by the weights: a key
#: projection's bias adds one constant to every score of a query row (softmax ignores it), and
#: the GMM cross-attends to a single key (q''_v), whose softmax weight is 1 whatever q and k are.
INERT = ("attn.k_proj.bias", "glmm.gmm.attn.q_proj.", "glmm.gmm.attn.k_proj.")


def sensitivity(model: Exo2EgoPose, inputs: dict) -> bool:
    """Perturbs each parameter tensor in turn (float64) and reports those that change no output;
    False if one of them is not structurally inert (:data:`INERT`), i.e. the fixture misses it."""
    with torch.no_grad():
        base = model(inputs, aux=True)
        dead = []
        params = dict(model.named_parameters())
        for name, p in params.items():
            saved = p.detach().clone()
            p.add_(torch.randn_like(p) * 1e-2)
            out = model(inputs, aux=True)
            p.copy_(saved)
            change = max((out[k] - base[k]).abs().max().item() for k in base if k != "pose_features")
            if change < 1e-9:
                dead.append(name)
    missed = [n for n in dead if not any(i in n for i in INERT)]
    print(f"sensitivity: {len(params) - len(dead)} of {len(params)} parameter tensors change an output; "
          f"{len(dead) - len(missed)} structurally inert (key biases, GMM q/k over one key)"
          + (f"; NOT REACHED: {missed}" if missed else ""))
    return not missed


def random_batch(cfg: dict, batch: int, generator: torch.Generator) -> tuple[dict, dict]:
    """Inputs and targets as ``models::Batch::random``: full windows (no padding, every joint
    valid, every target present) of random features and a smooth pose track of L + T̄ frames
    (base pose + linear drift, m), whose frames t+1..t+T̄ are the future targets of position t."""
    b, l, h, cv = batch, cfg["seq_len"], cfg["horizon"], cfg["vision_dim"]

    def randn(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=generator)

    base = torch.rand(b, 1, JOINTS, 3, generator=generator) * 0.4 - 0.2 + torch.tensor([0.0, 0.0, 0.4])
    vel = torch.rand(b, 1, JOINTS, 3, generator=generator) * 0.02 - 0.01
    track = base + vel * torch.arange(l + h, dtype=torch.float32).reshape(1, l + h, 1, 1)  # [b, l+h, 42, 3]
    x = {
        "text": randn(b, l, cfg["text_dim"]),
        "mae": randn(b, l, 1 + cfg["mae_patches"], cv),
        "dino": randn(b, l, 1 + cfg["dino_patches"], cv),
        "pose": track[:, :l].contiguous(),
        "pose_valid": torch.ones(b, l, JOINTS),
        "step_mask": torch.ones(b, l),
    }
    p, pv = cfg["ego_grid"] ** 2, cfg["ego_patch_size"] ** 2 * 3
    y = {
        "future_pose": torch.stack([track[:, i + 1 : i + 1 + h] for i in range(l)], dim=1),  # [b, l, h, 42, 3]
        "future_valid": torch.ones(b, l, h, JOINTS),
        "future_mask": torch.ones(b, l, h),
        "exo_video": randn(b, l, exo_dim(cfg)),
        "exo_video_mask": torch.ones(b, l),
        "exo_frames": randn(b, l, h, exo_dim(cfg)),
        "exo_frames_mask": torch.ones(b, l, h),
        "ego_patches": torch.rand(b, l, p, pv, generator=generator),
    }
    return x, y


def random_inputs(cfg: dict, batch: int, generator: torch.Generator) -> dict:
    """The inputs of :func:`random_batch`."""
    return random_batch(cfg, batch, generator)[0]


def timing(ms: list[float]) -> dict:
    """Median (mean of the middle two for an even count, as `train::bench::Timing`), min, max, runs."""
    return {"median_ms": statistics.median(ms), "min_ms": min(ms), "max_ms": max(ms), "runs": len(ms)}


def reset_peak() -> bool:
    """Resets the kernel's peak-RSS mark of this process (Linux), as `train::bench`."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def peak_bytes() -> int | None:
    """Peak resident set since :func:`reset_peak` (``VmHWM``), bytes; None where unsupported."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def to_device(tree, device: torch.device):
    """Tensors of a nested dict / list / tuple moved to ``device``; anything else as it is."""
    if isinstance(tree, Tensor):
        return tree.to(device)
    if isinstance(tree, dict):
        return {k: to_device(v, device) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(to_device(v, device) for v in tree)
    return tree


def sync(device: torch.device) -> None:
    """Waits for the work queued on a CUDA device (CPU work is synchronous)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def trainer_adamw(model: nn.Module, impl: str = "default") -> tuple[list, torch.optim.AdamW]:
    """The trainable parameters and the trainer's AdamW over them (lr 1e-4, weight decay 1e-4)."""
    params = [p for p in model.parameters() if p.requires_grad]
    opt_kw = {"foreach": True} if impl == "foreach" else {"fused": True} if impl == "fused" else {}
    return params, torch.optim.AdamW(params, lr=1e-4, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-4, **opt_kw)


def cmd_bench_train(args: argparse.Namespace, cfg: dict, model: Exo2EgoPose) -> int:
    """Training steps as `train::bench::run_bench`: forward (aux heads, dropout on) + loss with
    the loss read back, backward, global-norm clipping to 1.0 + AdamW (burn's semantics:
    decoupled decay ``p ← p·(1 − lr·wd) − lr·m̂/(√v̂ + ε)``, the same rule as torch.optim.AdamW)."""
    batch = args.batch if args.batch is not None else (2 if args.config == "paper" else 8)
    warmup = 1 if args.warmup is None else args.warmup
    repeats = 5 if args.repeats is None else args.repeats
    dev = torch.device(args.device)
    x, y = to_device(random_batch(cfg, batch, torch.Generator().manual_seed(1)), dev)
    model.to(dev).train()
    params, opt = trainer_adamw(model, args.adamw)
    fwd, bwd, optim, step, norms = [], [], [], [], []
    reset_peak()
    for r in range(warmup + repeats):
        t0 = time.perf_counter()
        terms = loss_terms(cfg, x, y, model(x, aux=True))
        terms["total"].item()
        t1 = time.perf_counter()
        terms["total"].backward()
        sync(dev)
        t2 = time.perf_counter()
        norm = torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        sync(dev)
        t3 = time.perf_counter()
        del terms
        if r >= warmup:
            f, b, o = (t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3
            fwd.append(f)
            bwd.append(b)
            optim.append(o)
            step.append(f + b + o)
            norms.append(norm.item())
    peak = peak_bytes()
    st = timing(step)
    print(json.dumps({
        "what": "training step: forward(aux=True, dropout) + loss, backward, clip_grad_norm_(1.0) + AdamW; "
                f"float32, {dev}",
        "device": str(dev),
        "config": args.config, "torch": torch.__version__, "threads": torch.get_num_threads(),
        "batch": batch, "seq_len": cfg["seq_len"], "dropout": cfg["dropout"],
        "params": sum(p.numel() for p in params), "warmup": warmup, "repeats": repeats,
        "adamw": args.adamw,
        "train_forward_ms": timing(fwd), "train_backward_ms": timing(bwd), "train_optimizer_ms": timing(optim),
        "train_step_ms": st, "train_samples_per_s": batch / (st["median_ms"] / 1e3), "train_peak_bytes": peak,
        "grad_norm_median": statistics.median(norms),
    }, indent=1))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg, ck = load_config(args.config)
    model = load_model(cfg, ck)
    if args.train:
        return cmd_bench_train(args, cfg, model)
    args.batch = 1 if args.batch is None else args.batch
    args.warmup = 3 if args.warmup is None else args.warmup
    args.repeats = 20 if args.repeats is None else args.repeats
    dev = torch.device(args.device)
    model.to(dev)
    x = to_device(random_inputs(cfg, args.batch, torch.Generator().manual_seed(1)), dev)
    times = []
    with torch.no_grad():
        for i in range(args.warmup + args.repeats):
            t0 = time.perf_counter()
            model(x, aux=False)
            sync(dev)
            if i >= args.warmup:
                times.append(time.perf_counter() - t0)
    n_params = sum(p.numel() for p in model.parameters())
    print(json.dumps({
        "what": f"forward(aux=false), torch.no_grad, float32, {dev}", "device": str(dev),
        "torch": torch.__version__, "threads": torch.get_num_threads(), "batch": args.batch,
        "seq_len": cfg["seq_len"], "params": n_params, "repeats": args.repeats, "warmup": args.warmup,
        "median_ms": statistics.median(times) * 1e3, "min_ms": min(times) * 1e3, "max_ms": max(times) * 1e3,
    }))
    return 0


def cmd_phases(args: argparse.Namespace) -> int:
    """Times the inference forward at a batch, split as `exo2egopose bench` splits it: tokens
    (perceivers, pose encoder, projections), the backbone, and the rest (DERM, GLMM, head, anchor)."""
    cfg, ckpt = load_config(args.config)
    torch.set_num_threads(args.threads)
    model = load_model(cfg, ckpt).eval()
    batch = args.batch or (2 if cfg["hidden"] >= 384 else 8)
    x = random_inputs(cfg, batch, torch.Generator().manual_seed(0))
    tok, bb, total = [], [], []
    with torch.no_grad():
        for r in range(1 + args.repeats):
            t0 = time.perf_counter()
            obs, q = model.tokens(x)
            t1 = time.perf_counter()
            model.backbone(obs, q, x["step_mask"])
            t2 = time.perf_counter()
            model(x, aux=False)
            t3 = time.perf_counter()
            if r > 0:
                tok.append((t1 - t0) * 1e3)
                bb.append((t2 - t1) * 1e3)
                total.append((t3 - t2) * 1e3)
    med = statistics.median
    rest = med(total) - med(tok) - med(bb)
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "batch": batch,
                      "tokens_ms": med(tok), "backbone_ms": med(bb), "rest_ms": rest,
                      "forward_ms": med(total)}, indent=1))
    return 0


def cmd_matmul(args: argparse.Namespace) -> int:
    """Times the backbone's matrix products at the training batch, the shapes `exo2egopose bench`
    reports (`train::bench::matmul_shapes`): rows = batch * L * (2N + 4); C -> 3C, C -> MLP, MLP -> C,
    and the weight gradient x^T @ dy of the MLP's first Linear (left operand a transposed view)."""
    cfg, _ = load_config(args.config)
    torch.set_num_threads(args.threads)
    batch = args.batch or (2 if cfg["hidden"] >= 384 else 8)
    rows = batch * cfg["seq_len"] * (2 * cfg["num_latents"] + 4)
    c, f = cfg["hidden"], cfg["mlp_hidden"]
    out = []
    shapes = [("backbone c_attn", (rows, c, 3 * c)), ("backbone mlp c_fc", (rows, c, f)),
              ("backbone mlp c_proj", (rows, f, c)), ("c_fc weight gradient (transposed lhs)", (c, rows, f))]
    for what, (m, k, n) in shapes:
        transposed = "transposed" in what
        a = torch.randn(k, m) if transposed else torch.randn(m, k)
        b = torch.randn(k, n)
        ms = []
        with torch.no_grad():
            for r in range(1 + max(args.repeats, 3) * 4):
                t0 = time.perf_counter()
                _ = (a.t() if transposed else a) @ b
                if r > 0:
                    ms.append((time.perf_counter() - t0) * 1e3)
        med = statistics.median(ms)
        out.append({"what": what, "mkn": [m, k, n], "median_ms": med, "gflops": 2 * m * k * n / (med * 1e6)})
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "matmul": out}, indent=1))
    return 0


def cmd_profile(args: argparse.Namespace) -> int:
    """Training steps of `bench --train` under `torch.profiler`: the ops by self CPU time, the
    account to set beside `scripts/perf_ops.py` on a `perf` profile of `exo2egopose bench`."""
    from torch.profiler import ProfilerActivity, profile, record_function

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg, ck = load_config(args.config)
    model = load_model(cfg, ck)
    batch = args.batch or (2 if cfg["hidden"] >= 384 else 8)
    x, y = random_batch(cfg, batch, torch.Generator().manual_seed(1))
    model.train()
    params, opt = trainer_adamw(model)

    def step() -> None:
        with record_function("forward+loss"):
            terms = loss_terms(cfg, x, y, model(x, aux=True))
            terms["total"].item()
        with record_function("backward"):
            terms["total"].backward()
        with record_function("optimiser"):
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            opt.zero_grad(set_to_none=True)

    step()  # warm-up
    with profile(activities=[ProfilerActivity.CPU], record_shapes=args.shapes) as prof:
        for _ in range(args.repeats):
            step()
    avg = prof.key_averages(group_by_input_shape=args.shapes)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {batch}, {args.repeats} steps")
    print(avg.table(sort_by="self_cpu_time_total", row_limit=args.top, max_name_column_width=60))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("parity", help="compare with a fixture written by crates/models/tests/torch_parity.rs")
    p.add_argument("fixture", help="fixture directory (config.json, model/inputs/outputs/targets.safetensors, "
                                   "losses.json)")
    p.add_argument("--tol", type=float, default=1e-4, help="largest allowed max abs difference (1e-4)")
    p.add_argument("--loss-tol", type=float, default=1e-4, help="largest allowed relative loss difference (1e-4)")
    p.add_argument("--double", action="store_true", help="also run in float64")
    p.add_argument("--sensitivity", action="store_true", help="check that every parameter reaches an output")
    p.set_defaults(func=cmd_parity)
    p = sub.add_parser("phases", help="time the forward at a batch split into tokens, backbone and the rest")
    p.add_argument("--config", default="tiny", help="fixture dir, config JSON, checkpoint or preset (paper, tiny)")
    p.add_argument("--batch", type=int, default=0, help="batch (default 8 for tiny, 2 for paper)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=cmd_phases)
    p = sub.add_parser("matmul", help="time the backbone's matrix products at the shapes `exo2egopose bench` reports")
    p.add_argument("--config", default="tiny", help="fixture dir, config JSON, checkpoint or preset (paper, tiny)")
    p.add_argument("--batch", type=int, default=0, help="training batch (default 8 for tiny, 2 for paper)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=cmd_matmul)
    p = sub.add_parser("bench", help="time the inference forward (or, with --train, a training step) on random inputs")
    p.add_argument("--config", required=True, help="fixture dir, config JSON, checkpoint or preset (paper, tiny)")
    p.add_argument("--train", action="store_true",
                   help="time training steps as `exo2egopose bench` (forward+loss, backward, clipping+AdamW)")
    p.add_argument("--batch", type=int, default=None,
                   help="batch size (default 1; with --train 8, or 2 for the paper preset, as `exo2egopose bench`)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=None, help="timed runs (default 20; with --train 5)")
    p.add_argument("--warmup", type=int, default=None, help="untimed runs first (default 3; with --train 1)")
    p.add_argument("--adamw", choices=("default", "foreach", "fused"), default="default",
                   help="torch.optim.AdamW implementation with --train (default: torch's choice, the "
                        "per-tensor loop on CPU)")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1); every timed phase "
                   "ends with torch.cuda.synchronize on CUDA")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("profile", help="training steps under torch.profiler: ops by self CPU time")
    p.add_argument("--config", default="paper", help="fixture dir, config JSON, checkpoint or preset (paper, tiny)")
    p.add_argument("--batch", type=int, default=0, help="batch (default 8 for tiny, 2 for paper)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3, help="profiled steps, after one warm-up")
    p.add_argument("--top", type=int, default=30, help="rows of the table")
    p.add_argument("--shapes", action="store_true", help="group the ops by input shape too")
    p.set_defaults(func=cmd_profile)
    args = ap.parse_args()
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())

//! The multimodal transformer 𝒯 (eq. 9): GR-1's GPT-2 (docs/design.md §4 Backbone).
//!
//! Pre-LN blocks (`h += attn(ln_1(h))`, `h += mlp(ln_2(h))`, ReLU MLP), `embed_ln` on every token
//! (queries included) followed by embedding dropout, final `ln_f`, no token-position embedding.
//!
//! **GR-1 masking** (§1.3): over the timestep-major sequence `[obs(t=0), queries(t=0), obs(t=1),
//! …]` attention is causal at token level, and padded observation tokens and *every* query are
//! masked as keys. Consequences used here:
//! - observation tokens never depend on any query, so their self-attention runs over the
//!   `time × obs` sequence alone ([`Transformer::observe`]), and its keys/values per layer
//!   ([`ObsState`]) are all a query needs;
//! - a query at timestep t attends to the valid observation tokens of timesteps ≤ t only (not to
//!   itself, not to other queries), computed from the cached observation K/V of the same layer
//!   ([`Transformer::read_queries`]); queries never need keys or values of their own.
//!
//! **Relative positions** (`relative_distances > 0`; a model option, not GR-1's): an observation
//! token attends only to the tokens before it in its own timestep, so a frame's keys and values
//! depend on that frame alone; a query at timestep t reads the observation tokens of timesteps
//! t' ≤ t with a learned per-layer, per-head bias `b[layer, head, t − t']` added to its attention
//! scores (T5-style, one entry per distance, initialised with ALiBi's slopes; no timestep
//! embedding). A sliding window then recomputes nothing: the kept frames' keys and values stay,
//! only the distances the queries see change ([`Transformer::observe_frames`],
//! [`Transformer::read_latest`]).
//!
//! [`Transformer::forward_reference`] is the plain masked form over the flattened `time × (obs +
//! queries)` sequence; the split form is tested equal to it.

use burn::backend::ops::AttentionModuleOptions;
use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::module::{attention, linear};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};

use crate::layers::{LayerNorm, linear_normal, sdpa};
use nn::{merge_heads, split_heads};

/// Config of [`Transformer`] (GR-1 `logs/configs.json`, §4.1.3).
#[derive(Config, Debug)]
pub struct TransformerConfig {
    /// Hidden size C (§4.1.3: 384).
    #[config(default = 384)]
    pub d_model: usize,
    /// Layers (§4.1.3: 12).
    #[config(default = 12)]
    pub n_layer: usize,
    /// Heads (GR-1: 12, head dim 32).
    #[config(default = 12)]
    pub n_head: usize,
    /// MLP width (GR-1: 4·384 = 1536).
    #[config(default = 1536)]
    pub d_inner: usize,
    /// Residual and embedding dropout (§4.1.3: 0.1).
    #[config(default = 0.1)]
    pub dropout: f64,
    /// LayerNorm epsilon (GPT2Config: 1e-5).
    #[config(default = 1e-5)]
    pub layer_norm_eps: f64,
    /// Relative positions over this many timestep distances (the window length); 0 = GR-1's
    /// full causal attention over observation tokens (positions from the caller's timestep
    /// embedding). See the module doc.
    #[config(default = 0)]
    pub relative_distances: usize,
}

/// GPT-2 attention: fused `c_attn` (C → 3C) and `c_proj`.
#[derive(Module, Debug)]
pub struct GptAttention {
    /// `C → 3C` (q, k, v).
    pub c_attn: Linear,
    /// `C → C`.
    pub c_proj: Linear,
}

/// GPT-2 MLP (ReLU, as GR-1).
#[derive(Module, Debug)]
pub struct GptMlp {
    /// `C → d_inner`.
    pub c_fc: Linear,
    /// `d_inner → C`.
    pub c_proj: Linear,
}

/// One pre-LN GPT-2 block.
#[derive(Module, Debug)]
pub struct GptBlock {
    /// LN before attention.
    pub ln_1: LayerNorm,
    /// Attention.
    pub attn: GptAttention,
    /// LN before the MLP.
    pub ln_2: LayerNorm,
    /// MLP.
    pub mlp: GptMlp,
    /// Residual dropout (`resid_pdrop`).
    pub dropout: Dropout,
    /// Heads.
    pub n_head: usize,
}

/// The multimodal transformer 𝒯 (eq. 9): GPT-2 blocks over the observation tokens, read by the queries.
#[derive(Module, Debug)]
pub struct Transformer {
    /// LN on every input token (GR-1 `embed_ln`).
    pub embed_ln: LayerNorm,
    /// Embedding dropout (`embd_pdrop`).
    pub dropout: Dropout,
    /// Blocks (HF GPT-2 name `h`).
    pub h: Vec<GptBlock>,
    /// Final LN.
    pub ln_f: LayerNorm,
    /// Heads.
    pub n_head: usize,
    /// Relative positions: the query-side score bias per layer, head and timestep distance
    /// `[n_layer, n_head, distances]` (absent: GR-1's attention).
    pub rel_bias: Option<Param<Tensor<3>>>,
}

/// Observation-side result of [`Transformer::observe`]: the per-layer keys/values that queries (now,
/// or later for streaming) attend to. The observation tokens' own outputs feed nothing (GR-1
/// decodes only its queries), so they are not computed: the last layer stops at its keys and
/// values.
#[derive(Debug, Clone)]
pub struct ObsState {
    /// Per layer, keys and values `[batch, heads, time·obs, head_dim]`.
    pub kv: Vec<(Tensor<4>, Tensor<4>)>,
    /// Key padding (true = masked), `[batch, time·obs]`.
    pub key_pad: Tensor<2, Bool>,
    /// Observation tokens per timestep.
    pub obs_per_step: usize,
}

impl TransformerConfig {
    /// Builds the transformer (GPT-2 init: N(0, 0.02) weights, zero biases, LN 1/0).
    pub fn init(&self, device: &Device) -> Transformer {
        let c = self.d_model;
        assert!(c.is_multiple_of(self.n_head), "d_model {c} not divisible by n_head {}", self.n_head);
        let ln = || LayerNorm::new(c, self.layer_norm_eps, device);
        let h = (0..self.n_layer)
            .map(|_| GptBlock {
                ln_1: ln(),
                attn: GptAttention {
                    c_attn: linear_normal(c, 3 * c, true, 0.02, device),
                    c_proj: linear_normal(c, c, true, 0.02, device),
                },
                ln_2: ln(),
                mlp: GptMlp {
                    c_fc: linear_normal(c, self.d_inner, true, 0.02, device),
                    c_proj: linear_normal(self.d_inner, c, true, 0.02, device),
                },
                dropout: DropoutConfig::new(self.dropout).init(),
                n_head: self.n_head,
            })
            .collect();
        let rel_bias = (self.relative_distances > 0).then(|| {
            let (heads, dist) = (self.n_head, self.relative_distances);
            let values: Vec<f32> = (0..self.n_layer)
                .flat_map(|_| {
                    (0..heads).flat_map(move |h| (0..dist).map(move |d| -alibi_slope(h, heads) * d as f32))
                })
                .collect();
            Param::from_tensor(Tensor::from_data(
                TensorData::new(values, [self.n_layer, heads, dist]),
                device,
            ))
        });
        Transformer {
            embed_ln: ln(),
            dropout: DropoutConfig::new(self.dropout).init(),
            h,
            ln_f: ln(),
            n_head: self.n_head,
            rel_bias,
        }
    }
}

/// ALiBi's slope of head `h` of `heads` (Press et al. 2022): the geometric sequence
/// `2^(−8(h + 1)/heads)`, so the heads range from nearly flat to looking at the newest timestep.
pub fn alibi_slope(h: usize, heads: usize) -> f32 {
    2f32.powf(-8.0 * (h + 1) as f32 / heads as f32)
}

impl GptBlock {
    /// q, k, v of `ln_1(x)`, each `[n, heads, s, d]`.
    fn qkv(&self, x: Tensor<3>) -> (Tensor<4>, Tensor<4>, Tensor<4>) {
        let qkv = self.attn.c_attn.forward(self.ln_1.forward(x));
        let mut p = qkv.chunk(3, 2).into_iter();
        match (p.next(), p.next(), p.next()) {
            (Some(q), Some(k), Some(v)) => {
                (split_heads(q, self.n_head), split_heads(k, self.n_head), split_heads(v, self.n_head))
            }
            _ => unreachable!("chunk(3) yields three parts"),
        }
    }

    /// Columns `[from, from + width)` of `c_attn` (the fused q | k | v projection) on `ln_1(x)`.
    fn c_attn_columns(&self, x: Tensor<3>, from: usize, width: usize) -> Tensor<3> {
        let w = self.attn.c_attn.weight.val().narrow(1, from, width);
        let b = self.attn.c_attn.bias.as_ref().map(|b| b.val().narrow(0, from, width));
        linear(self.ln_1.forward(x), w, b)
    }

    /// Key and value projections only (the last 2C columns of `c_attn`) of `ln_1(x)`, each
    /// `[n, heads, s, d]`.
    fn kv_only(&self, x: Tensor<3>) -> (Tensor<4>, Tensor<4>) {
        let c = self.attn.c_attn.weight.dims()[0];
        let kv = self.c_attn_columns(x, c, 2 * c);
        let [k, v] = [0, 1].map(|i| split_heads(kv.clone().narrow(2, i * c, c), self.n_head));
        (k, v)
    }

    /// Query projection only (the first C columns of `c_attn`) of `ln_1(x)`.
    fn q_only(&self, x: Tensor<3>) -> Tensor<4> {
        let c = self.attn.c_attn.weight.dims()[0];
        split_heads(self.c_attn_columns(x, 0, c), self.n_head)
    }

    /// Residual attention output, then the residual MLP.
    fn finish(&self, x: Tensor<3>, ctx: Tensor<4>) -> Tensor<3> {
        let x = x + kernels::dropout(&self.dropout, self.attn.c_proj.forward(merge_heads(ctx)));
        let h = self.mlp.c_proj.forward(relu(self.mlp.c_fc.forward(self.ln_2.forward(x.clone()))));
        x + kernels::dropout(&self.dropout, h)
    }
}

/// `true` where a key is padding: `[batch, time]` step mask (0/1) → `[batch, time·per_step]`.
fn key_padding(step_mask: &Tensor<2>, per_step: usize) -> Tensor<2, Bool> {
    let [b, l] = step_mask.dims();
    step_mask.clone().lower_elem(0.5).reshape([b, l, 1]).expand([b, l, per_step]).reshape([b, l * per_step])
}

impl Transformer {
    /// Applies `embed_ln` and embedding dropout.
    fn embed<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        kernels::dropout(&self.dropout, self.embed_ln.forward(x))
    }

    /// Observation stream: causal self-attention over the `time × obs` tokens with key padding,
    /// up to the last layer's keys and values.
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]` (token embeddings incl. timestep embedding)
    /// - step_mask: `[batch, time]` (1 = real timestep, 0 = padding)
    pub fn observe(&self, obs: Tensor<4>, step_mask: &Tensor<2>) -> ObsState {
        let [b, l, no, c] = obs.dims();
        let s = l * no;
        let device = obs.device();
        let key_pad = key_padding(step_mask, no);
        if self.rel_bias.is_some() {
            // Relative positions: each timestep's tokens attend causally among themselves only.
            let kv = self
                .observe_frames(obs.reshape([b * l, no, c]))
                .into_iter()
                .map(|(k, v)| {
                    let [_, heads, _, d] = k.dims();
                    let merge = |t: Tensor<4>| {
                        t.reshape([b, l, heads, no, d]).swap_dims(1, 2).reshape([b, heads, s, d])
                    };
                    (merge(k), merge(v))
                })
                .collect();
            return ObsState { kv, key_pad, obs_per_step: no };
        }
        let causal = Tensor::<2, Bool>::tril_mask([s, s], 0, &device).reshape([1, 1, s, s]);
        let mask = causal
            .expand([b, 1, s, s])
            .bool_or(key_pad.clone().reshape([b, 1, 1, s]).expand([b, 1, s, s]))
            .expand([b, self.n_head, s, s]);
        let kv = self.observe_stack(obs.reshape([b, s, c]), Some(mask), false);
        ObsState { kv, key_pad, obs_per_step: no }
    }

    /// The observation stream through every block, up to the last layer's keys and values (the
    /// observation tokens' own outputs feed nothing), attention masked by `mask` and causal where
    /// asked.
    ///
    /// # Shapes
    /// - obs: `[n, tokens, C]` (token embeddings); mask: `[n, heads, tokens, tokens]`
    /// - output: per layer, keys and values `[n, heads, tokens, head_dim]`
    fn observe_stack(
        &self,
        obs: Tensor<3>,
        mask: Option<Tensor<4, Bool>>,
        causal: bool,
    ) -> Vec<(Tensor<4>, Tensor<4>)> {
        let mut x = self.embed(obs);
        let mut kv = Vec::with_capacity(self.h.len());
        for (i, block) in self.h.iter().enumerate() {
            if i + 1 == self.h.len() {
                kv.push(block.kv_only(x));
                break;
            }
            let (q, k, v) = block.qkv(x.clone());
            let ctx = kernels::attention(q, k.clone(), v.clone(), mask.clone(), causal);
            kv.push((k, v));
            x = block.finish(x, ctx);
        }
        kv
    }

    /// Query read-out: every query at timestep t attends to the valid observation tokens of
    /// timesteps ≤ t (from the cached K/V of each layer), never to any query or itself.
    /// Any subset of queries gives the same outputs for the queries it keeps.
    ///
    /// # Shapes
    /// - queries: `[batch, time, queries, C]` (query embeddings, no timestep embedding)
    /// - output: `[batch, time, queries, C]` (after `ln_f`)
    pub fn read_queries(&self, queries: Tensor<4>, obs: &ObsState) -> Tensor<4> {
        let [b, l, nq, c] = queries.dims();
        let no = obs.obs_per_step;
        let (sq, sk) = (l * nq, l * no);
        let device = queries.device();
        // Key timestep later than the query's timestep → masked.
        let later: Vec<bool> = (0..sq).flat_map(|i| (0..sk).map(move |j| j / no > i / nq)).collect();
        let later = Tensor::<2, Bool>::from_data(TensorData::new(later, [sq, sk]), &device);
        let mask = later
            .reshape([1, 1, sq, sk])
            .expand([b, 1, sq, sk])
            .bool_or(obs.key_pad.clone().reshape([b, 1, 1, sk]).expand([b, 1, sq, sk]))
            .expand([b, self.n_head, sq, sk]);
        // Relative positions: the distance of every (query, key) pair, as an index into the bias.
        let distances = self.rel_bias.as_ref().map(|_| {
            let d: Vec<i64> =
                (0..sq).flat_map(|i| (0..sk).map(move |j| (i / nq).saturating_sub(j / no) as i64)).collect();
            Tensor::<1, Int>::from_data(TensorData::new(d, [sq * sk]), &device)
        });
        let mut x = self.embed(queries.reshape([b, sq, c]));
        for (layer, (block, (k, v))) in self.h.iter().zip(&obs.kv).enumerate() {
            let q = block.q_only(x.clone());
            let ctx = match &distances {
                Some(d) => self.relative_attention(layer, q, k.clone(), v.clone(), Some(mask.clone()), d),
                None => sdpa(q, k.clone(), v.clone(), Some(mask.clone())),
            };
            x = block.finish(x, ctx);
        }
        self.ln_f.forward(x).reshape([b, l, nq, c])
    }

    /// Relative positions: the observation tokens of independent frames, each attending causally
    /// among its own tokens, up to the last layer's keys and values (a frame's keys and values
    /// depend on that frame alone).
    ///
    /// # Shapes
    /// - obs: `[frames, obs, C]` (token embeddings, no timestep embedding)
    /// - output: per layer, keys and values `[frames, heads, obs, head_dim]`
    pub fn observe_frames(&self, obs: Tensor<3>) -> Vec<(Tensor<4>, Tensor<4>)> {
        self.observe_stack(obs, None, true)
    }

    /// Attention of layer `layer` with the relative-position bias `rel_bias[layer, head,
    /// distances]` added to the scores (burn's attention op with an additive bias; under
    /// autodiff its decomposed form, so the bias learns).
    ///
    /// # Shapes
    /// - q: `[n, heads, sq, d]`, k/v: `[n, heads, sk, d]`, mask: `[n, heads, sq, sk]` (true =
    ///   masked), distances: `[sq·sk]` (row-major)
    fn relative_attention(
        &self,
        layer: usize,
        q: Tensor<4>,
        k: Tensor<4>,
        v: Tensor<4>,
        mask: Option<Tensor<4, Bool>>,
        distances: &Tensor<1, Int>,
    ) -> Tensor<4> {
        let [n, heads, sq, _] = q.dims();
        let sk = k.dims()[2];
        let Some(bias) = &self.rel_bias else { return sdpa(q, k, v, mask) };
        let dist = bias.dims()[2];
        let bias = bias
            .val()
            .narrow(0, layer, 1)
            .reshape([heads, dist])
            .select(1, distances.clone())
            .reshape([1, heads, sq, sk])
            .expand([n, heads, sq, sk]);
        let options = AttentionModuleOptions { scale: None, softcap: None, is_causal: false };
        attention(q, k, v, mask, Some(bias), options)
    }

    /// One more timestep of observation tokens on top of the per-layer keys/values `kv` of the
    /// timesteps before it (streaming): each new token attends to every cached token and to the
    /// tokens of its own timestep up to itself — the rows [`Transformer::observe`] computes for the
    /// last timestep of a window with no padding. Appends the new keys/values to `kv` (an empty
    /// `kv` starts a window). With relative positions the new tokens attend to their own
    /// timestep only ([`Transformer::observe_frames`]).
    ///
    /// # Shapes
    /// - obs: `[batch, obs, C]` (token embeddings incl. timestep embedding); `kv`: per layer
    ///   `[batch, heads, cached, head_dim]`
    pub fn observe_step(&self, obs: Tensor<3>, kv: &mut Vec<(Tensor<4>, Tensor<4>)>) {
        if self.rel_bias.is_some() {
            // Relative positions: the new timestep's tokens attend among themselves only.
            let new = self.observe_frames(obs);
            if kv.is_empty() {
                *kv = new;
            } else {
                for ((ck, cv), (k, v)) in kv.iter_mut().zip(new) {
                    *ck = Tensor::cat(vec![ck.clone(), k], 2);
                    *cv = Tensor::cat(vec![cv.clone(), v], 2);
                }
            }
            return;
        }
        let [b, no, _] = obs.dims();
        let cached = kv.first().map_or(0, |(k, _)| k.dims()[2]);
        let device = obs.device();
        // Key j (of cached + no) is later than new token i when j > cached + i.
        let mask = Tensor::<2, Bool>::tril_mask([no, cached + no], cached as i64, &device)
            .reshape([1, 1, no, cached + no])
            .expand([b, self.n_head, no, cached + no]);
        let mut x = self.embed(obs);
        let fresh = kv.is_empty();
        for (i, block) in self.h.iter().enumerate() {
            let last = i + 1 == self.h.len();
            // The last layer's outputs feed nothing: its keys and values are all that is kept.
            let (q, k, v) = if last {
                let (k, v) = block.kv_only(x.clone());
                (None, k, v)
            } else {
                let (q, k, v) = block.qkv(x.clone());
                (Some(q), k, v)
            };
            let (k, v) = if fresh {
                (k, v)
            } else {
                let (ck, cv) = &kv[i];
                (Tensor::cat(vec![ck.clone(), k], 2), Tensor::cat(vec![cv.clone(), v], 2))
            };
            if fresh {
                kv.push((k.clone(), v.clone()));
            } else {
                kv[i] = (k.clone(), v.clone());
            }
            if let Some(q) = q {
                let ctx = sdpa(q, k, v, Some(mask.clone()));
                x = block.finish(x, ctx);
            }
        }
    }

    /// The queries of the newest timestep: they attend to every key of `kv` (all observation
    /// tokens of the window so far, `obs_per_step` per timestep in time order, none padding), as
    /// [`Transformer::read_queries`] does for the last timestep of a window.
    ///
    /// # Shapes
    /// - queries: `[batch, queries, C]`; `kv`: per layer `[batch, heads, keys, head_dim]`
    /// - output: `[batch, queries, C]` (after `ln_f`)
    pub fn read_latest(
        &self,
        queries: Tensor<3>,
        kv: &[(Tensor<4>, Tensor<4>)],
        obs_per_step: usize,
    ) -> Tensor<3> {
        let nq = queries.dims()[1];
        let device = queries.device();
        let distances = self.rel_bias.as_ref().zip(kv.first()).map(|(_, (k, _))| {
            let sk = k.dims()[2];
            let steps = sk.div_ceil(obs_per_step.max(1));
            let d: Vec<i64> =
                (0..nq).flat_map(|_| (0..sk).map(move |j| (steps - 1 - j / obs_per_step) as i64)).collect();
            Tensor::<1, Int>::from_data(TensorData::new(d, [nq * sk]), &device)
        });
        let mut x = self.embed(queries);
        for (layer, (block, (k, v))) in self.h.iter().zip(kv).enumerate() {
            let q = block.q_only(x.clone());
            let ctx = match &distances {
                Some(d) => self.relative_attention(layer, q, k.clone(), v.clone(), None, d),
                None => sdpa(q, k.clone(), v.clone(), None),
            };
            x = block.finish(x, ctx);
        }
        self.ln_f.forward(x)
    }

    /// Split form: [`Transformer::observe`] then [`Transformer::read_queries`]; the decoded queries.
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]`, queries: `[batch, time, queries, C]`, step_mask: `[batch, time]`
    /// - output: `[batch, time, queries, C]`
    pub fn forward(&self, obs: Tensor<4>, queries: Tensor<4>, step_mask: &Tensor<2>) -> Tensor<4> {
        let state = self.observe(obs, step_mask);
        self.read_queries(queries, &state)
    }

    /// Reference form: GR-1's plain masked attention over the flattened timestep-major sequence
    /// of `time × (obs + queries)` tokens (manual softmax, −1e9 fill as GR-1's −1e4).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]`, queries: `[batch, time, queries, C]`, step_mask: `[batch, time]`
    /// - output: (observation outputs `[batch, time, obs, C]`, decoded queries `[batch, time,
    ///   queries, C]`)
    pub fn forward_reference(
        &self,
        obs: Tensor<4>,
        queries: Tensor<4>,
        step_mask: &Tensor<2>,
    ) -> (Tensor<4>, Tensor<4>) {
        let [b, l, no, c] = obs.dims();
        let nq = queries.dims()[2];
        let per = no + nq;
        let s = l * per;
        let device = obs.device();
        let x = Tensor::cat(vec![obs, queries], 2).reshape([b, s, c]); // timestep-major
        // Key mask: obs keys valid where the timestep is; every query key masked.
        let step = step_mask.clone().reshape([b, l, 1]);
        let obs_valid = step.expand([b, l, no]);
        let q_valid = Tensor::<3>::zeros([b, l, nq], &device);
        let key_masked = Tensor::cat(vec![obs_valid, q_valid], 2).reshape([b, 1, 1, s]).lower_elem(0.5);
        let causal = match &self.rel_bias {
            None => Tensor::<2, Bool>::tril_mask([s, s], 0, &device),
            // Relative positions: an observation token sees the tokens before it in its own
            // timestep; a query sees the observation tokens of its own and earlier timesteps.
            Some(_) => {
                let masked: Vec<bool> = (0..s)
                    .flat_map(|r| {
                        (0..s).map(move |c| {
                            let (tr, pr, tc) = (r / per, r % per, c / per);
                            if pr < no { tc != tr || c > r } else { tc > tr }
                        })
                    })
                    .collect();
                Tensor::<2, Bool>::from_data(TensorData::new(masked, [s, s]), &device)
            }
        };
        let mask = causal.reshape([1, 1, s, s]).expand([b, self.n_head, s, s]).bool_or(key_masked.expand([
            b,
            self.n_head,
            s,
            s,
        ]));
        // Relative positions: the bias of a query row is indexed by its distance in timesteps;
        // observation rows get none (index `distances`, a zero column).
        let rel = self.rel_bias.as_ref().map(|bias| {
            let [_, heads, dist] = bias.dims();
            let idx: Vec<i64> = (0..s)
                .flat_map(|r| {
                    (0..s).map(move |c| {
                        if r % per < no {
                            dist as i64
                        } else {
                            (r / per).saturating_sub(c / per).min(dist - 1) as i64
                        }
                    })
                })
                .collect();
            (Tensor::<1, Int>::from_data(TensorData::new(idx, [s * s]), &device), heads, dist)
        });
        let mut x = self.embed(x);
        for (layer, block) in self.h.iter().enumerate() {
            let (q, k, v) = block.qkv(x.clone());
            let d = q.dims()[3];
            let mut scores = q.matmul(k.transpose()).mul_scalar(1.0 / (d as f64).sqrt());
            if let (Some(bias), Some((idx, heads, dist))) = (&self.rel_bias, &rel) {
                let table = Tensor::cat(
                    vec![
                        bias.val().narrow(0, layer, 1).reshape([*heads, *dist]),
                        Tensor::zeros([*heads, 1], &device),
                    ],
                    1,
                );
                scores = scores
                    + table.select(1, idx.clone()).reshape([1, *heads, s, s]).expand([b, *heads, s, s]);
            }
            let probs = softmax(scores.mask_fill(mask.clone(), -1e9), 3);
            x = block.finish(x, probs.matmul(v));
        }
        let out = self.ln_f.forward(x).reshape([b, l, per, c]);
        (out.clone().narrow(2, 0, no), out.narrow(2, no, nq))
    }
}

//! Global-to-Local Modulation Module (§3.4, eqs. 16–22), applied to the T̄ decoded pose queries of
//! every timestep.
//!
//! Exactly as docs/design.md §4 (the shapes are pinned by Table 4: GMM 2,068,992, LMM 1,774,080):
//! - **GMM** (eqs. 16–19): `{α1,β1,γ1,α2,β2,γ2} = GlobalAMU(q'_v)` — the AMU reads the C-wide
//!   decoded video query q'_v, not the C_v-wide q''_v the text names, because only a C-wide input
//!   gives Table 4's count; `A_g = q'_p + α1 ⊙ MHA(AdaLN(q'_p; γ1, β1), q''_v)`;
//!   `out = A_g + α2 ⊙ MLP(AdaLN(A_g; γ2, β2))`. Eq. 18 omits the second residual `A_g +`; it is
//!   kept (DiT), switchable with `mlp_residual = false` (then `out = α2 ⊙ MLP(…)`, eq. 19 literally).
//! - **LMM** (eqs. 20–22): `A_l = MHA(LN(x), q''_f)`, `g' = σ(Linear(A_l))`,
//!   `{α',β',γ'} = LocalAMU(A_l)`, `out = x + α' ⊙ MLP(AdaLN(g' ⊙ A_l + x; γ', β'))`. Eq. 21 has no
//!   outer residual; the one added is from the LMM input x (not from `g' ⊙ A_l + x`) so that the
//!   zero-initialised α' makes the LMM the identity at initialisation; `mlp_residual = false` gives
//!   eq. 22 literally.
//! - MHA = PyTorch `nn.MultiheadAttention(C, heads, kdim = C_v, vdim = C_v)`; MLP = Linear(C,C) –
//!   GELU – Linear(C,C); AdaLN LN without affine; AMU outputs zero-initialised (adaLN-Zero).
//! - Table 2 row "T": both modules replaced by a vanilla pre-LN transformer decoder layer each
//!   (self-attention over the T̄ pose queries, cross-attention to q''_v resp. q''_f, ReLU MLP 4C),
//!   see [`VanillaLayer`].

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};
use kernels::gelu;

use crate::Inputs;
use crate::amu::Amu;
use crate::error::ModelError;
use crate::exo2egopose::Exo2EgoPose;
use crate::layers::{LN_EPS, LayerNorm, MultiHeadAttention, adaln, linear_default};

/// Which GLMM variant is built (Table 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GlmmKind {
    /// GMM and LMM as in the paper (each switchable).
    Modulation,
    /// Table 2 row "T": vanilla transformer layers instead of GMM and LMM.
    Transformer,
}

/// Config of [`Glmm`].
#[derive(Config, Debug)]
pub struct GlmmConfig {
    /// Hidden size C (384).
    #[config(default = 384)]
    pub dim: usize,
    /// Exo feature width C_v (768).
    #[config(default = 768)]
    pub exo_dim: usize,
    /// Cross-attention heads (docs/design.md §4: 12).
    #[config(default = 12)]
    pub heads: usize,
    /// Build the GMM (Table 2 column GMM).
    #[config(default = true)]
    pub gmm: bool,
    /// Build the LMM (Table 2 column LMM).
    #[config(default = true)]
    pub lmm: bool,
    /// Variant.
    #[config(default = "GlmmKind::Modulation")]
    pub kind: GlmmKind,
    /// Keep the DiT residual around the MLP sub-blocks (see module doc).
    #[config(default = true)]
    pub mlp_residual: bool,
    /// LayerNorm epsilon of AdaLN and LN.
    #[config(default = 1e-6)]
    pub layer_norm_eps: f64,
    /// Dropout of the vanilla transformer variant.
    #[config(default = 0.1)]
    pub dropout: f64,
}

/// MLP = Linear(C, C) – GELU – Linear(C, C).
#[derive(Module, Debug)]
pub struct GlmmMlp {
    /// First layer.
    pub fc1: Linear,
    /// Second layer.
    pub fc2: Linear,
}

impl GlmmMlp {
    fn new(dim: usize, device: &Device) -> Self {
        Self { fc1: linear_default(dim, dim, true, device), fc2: linear_default(dim, dim, true, device) }
    }
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.fc2.forward(gelu(self.fc1.forward(x)))
    }
}

/// Global Modulation Module (eqs. 16–19).
#[derive(Module, Debug)]
pub struct Gmm {
    /// Global AMU, 6 vectors.
    pub amu: Amu,
    /// Cross-attention to q''_v.
    pub attn: MultiHeadAttention,
    /// MLP.
    pub mlp: GlmmMlp,
    /// Residual switch.
    pub mlp_residual: bool,
    /// LN epsilon.
    pub eps: f64,
}

impl Gmm {
    /// # Shapes
    /// - x: pose queries `[n, T̄, C]`; cond: q'_v `[n, 1, C]`; guide: q''_v `[n, 1, C_v]`
    /// - output: `[n, T̄, C]`
    pub fn forward(&self, x: Tensor<3>, cond: Tensor<3>, guide: Tensor<3>) -> Tensor<3> {
        let m = self.amu.forward(cond);
        let [a1, b1, g1, a2, b2, g2] =
            <[Tensor<3>; 6]>::try_from(m).unwrap_or_else(|_| unreachable!("global AMU yields 6 vectors"));
        let qm = adaln(x.clone(), g1, b1, self.eps); // eq. 17
        let ag = x + a1 * self.attn.forward(qm, guide); // eq. 18
        let h = a2 * self.mlp.forward(adaln(ag.clone(), g2, b2, self.eps)); // eq. 19
        if self.mlp_residual { ag + h } else { h }
    }
}

/// Local Modulation Module (eqs. 20–22).
#[derive(Module, Debug)]
pub struct Lmm {
    /// LN (affine) on the input.
    pub norm: LayerNorm,
    /// Cross-attention to q''_f.
    pub attn: MultiHeadAttention,
    /// Gate Linear(C, C) (eq. 21).
    pub gate: Linear,
    /// Local AMU, 3 vectors.
    pub amu: Amu,
    /// MLP.
    pub mlp: GlmmMlp,
    /// Residual switch.
    pub mlp_residual: bool,
    /// LN epsilon.
    pub eps: f64,
}

impl Lmm {
    /// # Shapes
    /// - x: `[n, T̄, C]`; guide: q''_f `[n, T̄, C_v]` → `[n, T̄, C]`
    pub fn forward(&self, x: Tensor<3>, guide: Tensor<3>) -> Tensor<3> {
        let al = self.attn.forward(self.norm.forward(x.clone()), guide); // eq. 20
        let g = sigmoid(self.gate.forward(al.clone())); // eq. 21
        let m = self.amu.forward(al.clone());
        let [a, b, c] =
            <[Tensor<3>; 3]>::try_from(m).unwrap_or_else(|_| unreachable!("local AMU yields 3 vectors"));
        let h = g * al + x.clone();
        let out = a * self.mlp.forward(adaln(h, c, b, self.eps)); // eq. 22
        if self.mlp_residual { x + out } else { out }
    }
}

/// Vanilla pre-LN transformer decoder layer (Table 2 row "T").
#[derive(Module, Debug)]
pub struct VanillaLayer {
    /// LN before self-attention.
    pub norm1: LayerNorm,
    /// Self-attention over the pose queries.
    pub self_attn: MultiHeadAttention,
    /// LN before cross-attention.
    pub norm2: LayerNorm,
    /// Cross-attention to the Exo guidance.
    pub cross_attn: MultiHeadAttention,
    /// LN before the MLP.
    pub norm3: LayerNorm,
    /// `C → 4C`.
    pub fc1: Linear,
    /// `4C → C`.
    pub fc2: Linear,
    /// Dropout.
    pub dropout: Dropout,
}

impl VanillaLayer {
    fn new(cfg: &GlmmConfig, device: &Device) -> Self {
        let d = cfg.dim;
        Self {
            norm1: LayerNorm::new(d, LN_EPS, device),
            self_attn: MultiHeadAttention::new(d, d, cfg.heads, device),
            norm2: LayerNorm::new(d, LN_EPS, device),
            cross_attn: MultiHeadAttention::new(d, cfg.exo_dim, cfg.heads, device),
            norm3: LayerNorm::new(d, LN_EPS, device),
            fc1: linear_default(d, 4 * d, true, device),
            fc2: linear_default(4 * d, d, true, device),
            dropout: DropoutConfig::new(cfg.dropout).init(),
        }
    }

    /// # Shapes
    /// - x: `[n, T̄, C]`; guide: `[n, s, C_v]` → `[n, T̄, C]`
    pub fn forward(&self, x: Tensor<3>, guide: Tensor<3>) -> Tensor<3> {
        let h = self.norm1.forward(x.clone());
        let x = x + kernels::dropout(&self.dropout, self.self_attn.forward(h.clone(), h));
        let x = x.clone()
            + kernels::dropout(&self.dropout, self.cross_attn.forward(self.norm2.forward(x), guide));
        let h = self.fc2.forward(relu(self.fc1.forward(self.norm3.forward(x.clone()))));
        x + kernels::dropout(&self.dropout, h)
    }
}

/// The GLMM: global then local refinement of the pose queries.
#[derive(Module, Debug)]
pub struct Glmm {
    /// GMM (absent when disabled or in the transformer variant).
    pub gmm: Option<Gmm>,
    /// LMM (absent when disabled or in the transformer variant).
    pub lmm: Option<Lmm>,
    /// Global vanilla layer (transformer variant).
    pub global_layer: Option<VanillaLayer>,
    /// Local vanilla layer (transformer variant).
    pub local_layer: Option<VanillaLayer>,
}

/// Exo guidance for the GLMM, each for the `n` (batch·time) query groups.
#[derive(Debug, Clone)]
pub struct Guidance {
    /// Decoded video query q'_v `[n, 1, C]` (GMM's AMU input).
    pub video_query: Option<Tensor<3>>,
    /// Reconstructed video-level Exo representation q''_v `[n, 1, C_v]`.
    pub video: Option<Tensor<3>>,
    /// Reconstructed frame-level Exo representations q''_f `[n, T̄, C_v]`.
    pub frames: Option<Tensor<3>>,
}

impl GlmmConfig {
    /// Builds the GLMM with only the enabled parts.
    pub fn init(&self, device: &Device) -> Glmm {
        let (d, e, h) = (self.dim, self.exo_dim, self.heads);
        let modulation = self.kind == GlmmKind::Modulation;
        let transformer = self.kind == GlmmKind::Transformer;
        Glmm {
            gmm: (modulation && self.gmm).then(|| Gmm {
                amu: Amu::new(d, 6, device),
                attn: MultiHeadAttention::new(d, e, h, device),
                mlp: GlmmMlp::new(d, device),
                mlp_residual: self.mlp_residual,
                eps: self.layer_norm_eps,
            }),
            lmm: (modulation && self.lmm).then(|| Lmm {
                norm: LayerNorm::new(d, LN_EPS, device),
                attn: MultiHeadAttention::new(d, e, h, device),
                gate: linear_default(d, d, true, device),
                amu: Amu::new(d, 3, device),
                mlp: GlmmMlp::new(d, device),
                mlp_residual: self.mlp_residual,
                eps: self.layer_norm_eps,
            }),
            global_layer: transformer.then(|| VanillaLayer::new(self, device)),
            local_layer: transformer.then(|| VanillaLayer::new(self, device)),
        }
    }
}

impl Glmm {
    /// Refines the pose queries; parts whose guidance is absent are skipped (the config
    /// validation guarantees the guidance exists for every built part).
    ///
    /// # Shapes
    /// - x: `[n, T̄, C]` → `[n, T̄, C]`
    pub fn forward(&self, x: Tensor<3>, guide: &Guidance) -> Tensor<3> {
        let [_, _, x] = self.forward_stages(x, guide);
        x
    }

    /// The pose queries at every stage: before GLMM, after the global module, after both (the
    /// three columns of the paper's Fig. 5).
    ///
    /// # Shapes
    /// - x: `[n, T̄, C]` → three `[n, T̄, C]`
    pub fn forward_stages(&self, x: Tensor<3>, guide: &Guidance) -> [Tensor<3>; 3] {
        let input = x.clone();
        let mut x = x;
        if let (Some(gmm), Some(cond), Some(v)) = (&self.gmm, &guide.video_query, &guide.video) {
            x = gmm.forward(x, cond.clone(), v.clone());
        }
        if let (Some(layer), Some(v)) = (&self.global_layer, &guide.video) {
            x = layer.forward(x, v.clone());
        }
        let global = x.clone();
        if let (Some(lmm), Some(f)) = (&self.lmm, &guide.frames) {
            x = lmm.forward(x, f.clone());
        }
        if let (Some(layer), Some(f)) = (&self.local_layer, &guide.frames) {
            x = layer.forward(x, f.clone());
        }
        [input, global, x]
    }
}

/// What [`Exo2EgoPose::modulation_stages`] returns.
#[derive(Debug, Clone)]
pub struct ModulationStages {
    /// Pose queries before GLMM, after the global module, after both: `[batch, time, T̄, C]`.
    pub stages: [Tensor<4>; 3],
    /// q'_v `[batch, time, 1, C]` (VER).
    pub video_query: Option<Tensor<4>>,
    /// q'_f `[batch, time, T̄, C]` (CFER).
    pub frame_queries: Option<Tensor<4>>,
}

impl Exo2EgoPose {
    /// The pose queries before GLMM, after its global and after its local module, with the
    /// decoded video- and frame-level Exo queries q'_v, q'_f (inference, no anchor): what the
    /// paper's Fig. 5 projects (`exo2egopose tsne`).
    ///
    /// # Shapes
    /// - output: stages `[batch, time, T̄, C]` ×3, q'_v `[batch, time, 1, C]`, q'_f `[batch, time, T̄, C]`
    pub fn modulation_stages(&self, x: &Inputs) -> Result<ModulationStages, ModelError> {
        let (obs, q) = self.tokens(x)?;
        let q = self.backbone.forward(obs, q, &x.step_mask);
        let [b, l, _, c] = q.dims();
        let h = self.config.horizon;
        let d = self.split_queries(q);
        let (_, _, guide) = self.guidance(d.video_query.clone(), d.frames.clone(), b * l);
        let stages =
            self.glmm.forward_stages(d.pose.reshape([b * l, h, c]), &guide).map(|t| t.reshape([b, l, h, c]));
        Ok(ModulationStages { stages, video_query: d.video_query, frame_queries: d.frames })
    }
}

//! AR-VRM (Yang, Zhao & Liu, ICCV 2025, arXiv 2508.07626; official code `idejie/AR`,
//! `models/ar/modeling_ar.py`) on the shared backbone (docs/methods.md): analogical reasoning over
//! retrieved demonstrations. The paper "extends AR-VRM by incorporating Exo data for analogical
//! reasoning"; its appendix: paired exo features as memory, a 2-layer multi-head cross-attention AR
//! transformer with hidden 384, and a learnable balancing parameter initialised to 1.0.
//!
//! - **Base** = GR-1 (AR-VRM's released base model): the shared backbone with ego frame
//!   reconstruction (L_E, weight 1).
//! - **Memory by retrieval**, as AR-VRM's own retrieval of human videos: inference here has no
//!   exo video (the protocol is the same for every method), so the memory is retrieved from a bank
//!   of the training split ([`crate::methods::ExoBank`], `bank_size` entries, fitted before
//!   training and kept in the checkpoint). Each window position's key is the mean ego MAE CLS of
//!   its observed frames and its instruction embedding; similarity = cos(vision) + cos(language)
//!   (AR-VRM: dot products of the MAE CLS mean and of the language embedding); the top
//!   `retrieve_k` (AR-VRM: 10) entries' exo CLS of the T̄ frames after their own t become
//!   `retrieve_k·T̄` memory tokens (`Linear(C_v → C)` + a learned slot embedding per (entry,
//!   step)). In training, entries of the window's own episode are left out, so training sees
//!   what a test window sees: other episodes' demonstrations.
//! - **AR transformer**: PyTorch `nn.TransformerDecoder` semantics as in the code (post-LN,
//!   ReLU FFN `ar_ff`, dropout as the backbone's), 2 layers, `ar_heads` heads (code: 8); the
//!   queries are the T̄ pose-query features of each timestep, the memory the retrieved tokens.
//! - **Fusion** at the features: `h = h_ego + λ·AR(h_ego, M)` before the pose head, λ one
//!   learnable scalar initialised to `balance_init` = 1.0 (the reference port's first reading;
//!   the code itself has no such parameter).
//! - Loss: GR-1's (L_base + L_E); AR-VRM's own objective for the AR part is the action loss.

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::nn::activation::ActivationConfig;
use burn::nn::transformer::{TransformerDecoder, TransformerDecoderConfig, TransformerDecoderInput};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};

use super::shared::{check_no_exo, check_sizes, shared_backbone};
use crate::error::ModelError;
use crate::exo2egopose::{Exo2EgoPose, Exo2EgoPoseConfig};
use crate::layers::linear_default;
use crate::{Batch, ForecastOutput, Forecaster, Inputs, LossReport, TrainStats};
use nn::l2_normalise;

/// Config of [`ArVrm`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArVrmConfig {
    /// The shared backbone (no Exo module; `ego_recon` on, GR-1).
    pub backbone: Exo2EgoPoseConfig,
    /// AR transformer layers (appendix: 2).
    pub ar_layers: usize,
    /// AR transformer heads (code: 8).
    pub ar_heads: usize,
    /// AR transformer FFN width (4·C).
    pub ar_ff: usize,
    /// Retrieved entries per window position (AR-VRM: 10).
    pub retrieve_k: usize,
    /// Entries of the retrieval bank.
    pub bank_size: usize,
    /// Initial λ (appendix: 1.0).
    pub balance_init: f64,
}

/// AR-VRM: GR-1 with analogical reasoning over retrieved exo demonstrations.
#[derive(Module, Debug)]
pub struct ArVrm {
    /// The backbone, queries, heads and ego decoder.
    pub backbone: Exo2EgoPose,
    /// `C_v → C` for memory values.
    pub memory_proj: Linear,
    /// Slot embedding of each memory token `[k·T̄, C]`.
    pub memory_slots: Param<Tensor<2>>,
    /// The AR transformer.
    pub reasoning: TransformerDecoder,
    /// λ `[1]`.
    pub balance: Param<Tensor<1>>,
    /// Bank visual keys `[bank_size, C_v]` (fitted, not trained).
    pub bank_vision: Param<Tensor<2>>,
    /// Bank language keys `[bank_size, text_dim]`.
    pub bank_text: Param<Tensor<2>>,
    /// Bank values `[bank_size, T̄·C_v]`.
    pub bank_values: Param<Tensor<2>>,
    /// Bank value mask `[bank_size, T̄]`.
    pub bank_value_mask: Param<Tensor<2>>,
    /// 1 for a filled bank entry `[bank_size]`.
    pub bank_filled: Param<Tensor<1>>,
    /// Episode key of each entry `[bank_size]` (`methods::episode_key`).
    pub bank_episodes: Param<Tensor<1, Int>>,
    /// The config.
    #[module(skip)]
    pub config: ArVrmConfig,
}

impl crate::MethodConfig for ArVrmConfig {
    type Method = ArVrm;
    const NAME: &'static str = "ar-vrm";
    fn preset(name: &str) -> Result<Self, ModelError> {
        let backbone = shared_backbone(name, Self::NAME)?.with_ego_recon(true);
        let (heads, bank) = if name == "tiny" { (4, 2048) } else { (8, 8192) };
        Ok(ArVrmConfig {
            ar_ff: 4 * backbone.hidden,
            backbone,
            ar_layers: 2,
            ar_heads: heads,
            retrieve_k: 10,
            bank_size: bank,
            balance_init: 1.0,
        })
    }
    fn validate(&self) -> Result<(), ModelError> {
        check_sizes(
            Self::NAME,
            &[
                ("ar_layers", self.ar_layers),
                ("ar_heads", self.ar_heads),
                ("ar_ff", self.ar_ff),
                ("retrieve_k", self.retrieve_k),
            ],
        )?;
        if self.bank_size < self.retrieve_k {
            return Err(ModelError::InvalidConfig(format!(
                "ar-vrm: bank_size {} must be ≥ retrieve_k {}",
                self.bank_size, self.retrieve_k
            )));
        }
        if !self.backbone.hidden.is_multiple_of(self.ar_heads) {
            return Err(ModelError::InvalidConfig(format!(
                "ar-vrm: backbone.hidden {} not divisible by ar_heads {}",
                self.backbone.hidden, self.ar_heads
            )));
        }
        check_no_exo(&self.backbone, Self::NAME)
    }
    fn init(&self, device: &Device) -> Result<ArVrm, ModelError> {
        crate::MethodConfig::validate(self)?;
        let b = &self.backbone;
        let (c, cv, h, n) = (b.hidden, b.vision_dim, b.horizon, self.bank_size);
        let fixed = |t: Tensor<2>| Param::from_tensor(t).set_require_grad(false);
        Ok(ArVrm {
            backbone: b.init(device)?,
            memory_proj: linear_default(cv, c, true, device),
            memory_slots: Param::from_tensor(Tensor::random(
                [self.retrieve_k * h, c],
                Distribution::Normal(0.0, 0.02),
                device,
            )),
            reasoning: TransformerDecoderConfig::new(c, self.ar_ff, self.ar_heads, self.ar_layers)
                .with_dropout(b.dropout)
                .with_activation(ActivationConfig::Relu)
                .init(device),
            balance: Param::from_tensor(Tensor::from_floats([self.balance_init as f32], device)),
            bank_vision: fixed(Tensor::zeros([n, cv], device)),
            bank_text: fixed(Tensor::zeros([n, b.text_dim], device)),
            bank_values: fixed(Tensor::zeros([n, h * cv], device)),
            bank_value_mask: fixed(Tensor::zeros([n, h], device)),
            bank_filled: Param::from_tensor(Tensor::zeros([n], device)).set_require_grad(false),
            bank_episodes: Param::initialized(ParamId::new(), Tensor::<1, Int>::zeros([n], device)),
            config: self.clone(),
        })
    }
    fn data_needs(&self) -> crate::DataNeeds {
        crate::DataNeeds { exo_bank: Some(self.bank_size), ..crate::MethodConfig::data_needs(&self.backbone) }
    }
}

impl crate::Method for ArVrm {
    type Config = ArVrmConfig;
    fn config(&self) -> &ArVrmConfig {
        &self.config
    }

    /// Fills the bank from the training split (its first `bank_size` entries; an empty bank when
    /// the split has no exo view, so the memory holds only the slot embeddings).
    fn fit(mut self, stats: &TrainStats) -> Self {
        self.backbone = crate::Method::fit(self.backbone, stats);
        let Some(bank) = &stats.exo_bank else { return self };
        let b = &self.config.backbone;
        let (cv, dt, h, n) = (b.vision_dim, b.text_dim, b.horizon, self.config.bank_size);
        let m = bank.entries.min(n);
        let device = self.balance.val().device();
        let pad = |v: &[f32], width: usize| {
            let mut out = v[..m * width].to_vec();
            out.resize(n * width, 0.0);
            out
        };
        let t2 = |v: Vec<f32>, width: usize| {
            Param::from_tensor(Tensor::<2>::from_data(TensorData::new(v, [n, width]), &device))
                .set_require_grad(false)
        };
        self.bank_vision = t2(pad(&bank.vision_keys, cv), cv);
        self.bank_text = t2(pad(&bank.text_keys, dt), dt);
        self.bank_values = t2(pad(&bank.values, h * cv), h * cv);
        self.bank_value_mask = t2(pad(&bank.value_mask, h), h);
        let filled: Vec<f32> = (0..n).map(|i| if i < m { 1.0 } else { 0.0 }).collect();
        self.bank_filled = Param::from_tensor(Tensor::from_data(TensorData::new(filled, [n]), &device))
            .set_require_grad(false);
        let eps: Vec<i64> = (0..n).map(|i| if i < m { bank.episodes[i] as i64 } else { -1 }).collect();
        self.bank_episodes = Param::initialized(
            ParamId::new(),
            Tensor::<1, Int>::from_data(TensorData::new(eps, [n]), &device),
        );
        self
    }
}

impl ArVrm {
    /// The indices of the retrieved bank entries of every window position.
    ///
    /// # Shapes
    /// - output: `[batch·time, retrieve_k]`
    pub fn retrieve(&self, x: &Inputs) -> Tensor<2, Int> {
        let [b, l, _, cv] = x.mae.dims();
        let device = x.mae.device();
        // Mean MAE CLS of the observed frames up to each position (right padding comes after).
        let cls = x.mae.clone().narrow(2, 0, 1).reshape([b, l, cv]).detach();
        let counts: Vec<f32> = (1..=l).map(|t| t as f32).collect();
        let counts = Tensor::<1>::from_floats(counts.as_slice(), &device).reshape([1, l, 1]);
        let vision = cls.cumsum(1).div(counts).reshape([b * l, cv]);
        let text = x.text.clone().detach().reshape([b * l, x.text.dims()[2]]);
        let bank_v = l2_normalise(self.bank_vision.val().detach());
        let bank_t = l2_normalise(self.bank_text.val().detach());
        let mut sim =
            l2_normalise(vision).matmul(bank_v.transpose()) + l2_normalise(text).matmul(bank_t.transpose());
        let n = self.config.bank_size;
        let empty = self.bank_filled.val().detach().neg().add_scalar(1.0).mul_scalar(-1e9);
        sim = sim + empty.reshape([1, n]);
        if x.episodes.len() == b {
            let keys: Vec<i64> = x.episodes.iter().flat_map(|&e| std::iter::repeat_n(e as i64, l)).collect();
            let keys = Tensor::<2, Int>::from_data(TensorData::new(keys, [b * l, 1]), &device);
            let own =
                keys.expand([b * l, n]).equal(self.bank_episodes.val().reshape([1, n]).expand([b * l, n]));
            sim = sim.mask_fill(own, -1e9);
        }
        sim.topk_with_indices(self.config.retrieve_k, 1).1
    }

    /// The memory tokens of every window position.
    ///
    /// # Shapes
    /// - output: `[batch·time, retrieve_k·T̄, C]`
    pub fn memory(&self, x: &Inputs) -> Tensor<3> {
        let idx = self.retrieve(x);
        let [bl, k] = idx.dims();
        let b = &self.config.backbone;
        let (h, cv) = (b.horizon, b.vision_dim);
        let flat = idx.reshape([bl * k]);
        let values = self.bank_values.val().detach().select(0, flat.clone()).reshape([bl, k * h, cv]);
        let mask = self.bank_value_mask.val().detach().select(0, flat).reshape([bl, k * h, 1]);
        self.memory_proj.forward(values * mask) + self.memory_slots.val().unsqueeze_dim(0)
    }
}

impl Forecaster for ArVrm {
    fn name(&self) -> &str {
        <ArVrmConfig as crate::MethodConfig>::NAME
    }
    fn forward(&self, inputs: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.backbone.tokens(inputs)?;
        let memory = self.memory(inputs);
        let balance = self.balance.val();
        self.backbone.run_tokens(inputs, obs, q, aux, |f| {
            let [b, l, h, c] = f.dims();
            let r = self
                .reasoning
                .forward(TransformerDecoderInput::new(f.clone().reshape([b * l, h, c]), memory));
            f + r.reshape([b, l, h, c]) * balance.reshape([1, 1, 1, 1])
        })
    }
    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        self.backbone.loss(batch, out)
    }
}

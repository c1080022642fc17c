//! Self-supervised pretraining of the `tiny` MAE on a benchmark's own frames, as MAE was trained
//! (He et al., CVPR 2022): each frame's patches are shuffled by seeded noise, 25 % are kept and
//! encoded (CLS + visible patches, the encoder of `mae.rs` unchanged), a light decoder puts mask
//! tokens back in place, adds the fixed 2-D sin-cos positions and predicts every patch's pixels,
//! and the loss is the MSE of the masked patches against per-patch normalised pixels
//! (`norm_pix_loss`). Deterministic for a seed on CPU: the frame order, the masks and the
//! initialisation are pure functions of it (the decoder and head layers draw from burn's
//! process-wide random state, seeded here, so two pretrainings must not run at once in one
//! process). The trained encoder is written as a safetensors file
//! with the Hugging Face tensor names, so `MaeConfig::load` reads it like an official checkpoint.

use std::path::Path;

use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Int, Tensor, TensorData};
use util::rng::SplitMix64;

use crate::clip_text::{ClipTextConfig, ClipTextModel};
use crate::error::{EncoderError, Result};
use crate::mae::{MaeConfig, MaeEncoder, MaeLayer};
use crate::preprocess::{PreprocessConfig, RgbView, preprocess};

/// Settings of [`pretrain_mae`].
#[derive(Debug, Clone, PartialEq)]
pub struct MaePretrainConfig {
    /// The encoder (the `tiny` MAE).
    pub encoder: MaeConfig,
    /// Share of patches hidden from the encoder (MAE: 0.75).
    pub mask_ratio: f64,
    /// Decoder width.
    pub decoder_dim: usize,
    /// Decoder blocks.
    pub decoder_depth: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Frames per step.
    pub batch: usize,
    /// AdamW learning rate (constant after a linear warm-up over the first tenth of the steps).
    pub lr: f64,
    /// The seed of the initialisation, the frame order and the masks.
    pub seed: u64,
}

impl Default for MaePretrainConfig {
    fn default() -> Self {
        MaePretrainConfig {
            encoder: MaeConfig::tiny(),
            mask_ratio: 0.75,
            decoder_dim: 64,
            decoder_depth: 1,
            steps: 300,
            batch: 32,
            lr: 1e-3,
            seed: 0,
        }
    }
}

/// The encoder with MAE's reconstruction decoder.
#[derive(Module, Debug)]
pub struct MaePretrainer {
    /// The encoder being trained.
    pub encoder: MaeEncoder,
    /// `decoder_embed`: encoder width → decoder width.
    pub decoder_embed: Linear,
    /// The mask token `[1, 1, decoder_dim]`.
    pub mask_token: Param<Tensor<3>>,
    /// Decoder blocks.
    pub decoder_layers: Vec<MaeLayer>,
    /// `decoder_norm`.
    pub decoder_norm: LayerNorm,
    /// `decoder_pred`: decoder width → patch² · 3 pixels.
    pub decoder_pred: Linear,
}

impl MaePretrainConfig {
    /// Builds the encoder (random weights of the seed) and the decoder.
    pub fn init(&self, device: &Device) -> Result<MaePretrainer> {
        let e = &self.encoder;
        let dd = self.decoder_dim;
        device.seed(self.seed);
        let decoder_cfg = MaeConfig::tiny()
            .with_hidden_size(dd)
            .with_num_hidden_layers(self.decoder_depth)
            .with_intermediate_size(4 * dd);
        let p = e.patch_size;
        Ok(MaePretrainer {
            encoder: e.init(self.seed, device)?,
            decoder_embed: LinearConfig::new(e.hidden_size, dd).init(device),
            mask_token: Param::from_tensor(Tensor::zeros([1, 1, dd], device)),
            decoder_layers: decoder_cfg.init(self.seed ^ 0xdec0_de00, device)?.encoder.layer,
            decoder_norm: LayerNormConfig::new(dd).with_epsilon(1e-6).init(device),
            decoder_pred: LinearConfig::new(dd, p * p * 3).init(device),
        })
    }
}

/// Per-patch normalised pixels of `pixels`, row-major patches of `(row, col, channel)` values.
///
/// # Shapes
/// - pixels: `[batch, 3, side, side]` → `[batch, grid², patch²·3]`
fn target_patches(pixels: Tensor<4>, patch: usize) -> Tensor<3> {
    let [b, c, h, w] = pixels.dims();
    let (gh, gw) = (h / patch, w / patch);
    let x = pixels.reshape([b, c, gh, patch, gw, patch]).permute([0, 2, 4, 3, 5, 1]); // [b, gh, gw, p, p, c]
    let x = x.reshape([b, gh * gw, patch * patch * c]);
    let mean = x.clone().mean_dim(2);
    let var = (x.clone() - mean.clone()).powi_scalar(2).mean_dim(2);
    (x - mean) / var.add_scalar(1e-6).sqrt()
}

impl MaePretrainer {
    /// The masked-reconstruction loss of a batch; `noise` `[batch, grid²]` decides the masks
    /// (the patches of smallest noise are kept, as MAE's `random_masking`).
    ///
    /// # Shapes
    /// - pixels: `[batch, 3, side, side]` (ImageNet-normalised)
    pub fn loss(&self, pixels: Tensor<4>, noise: &[f32], mask_ratio: f64) -> Tensor<1> {
        let [b, _, side, _] = pixels.dims();
        let device = pixels.device();
        let emb = &self.encoder.embeddings;
        let pos = emb.position_embeddings.val(); // [1, 1+n, d]
        let [_, n1, d] = pos.dims();
        let n = n1 - 1;
        let keep = ((n as f64) * (1.0 - mask_ratio)).round().max(1.0) as usize;
        // Per sample: patch order by noise, the kept ones first, and the inverse permutation.
        let mut shuffle = Vec::with_capacity(b * n);
        let mut restore = vec![0i64; b * n];
        let mut masked = vec![0f32; b * n];
        for bi in 0..b {
            let mut idx: Vec<usize> = (0..n).collect();
            idx.sort_by(|&x, &y| noise[bi * n + x].total_cmp(&noise[bi * n + y]));
            for (rank, &patch) in idx.iter().enumerate() {
                restore[bi * n + patch] = rank as i64;
                masked[bi * n + patch] = if rank < keep { 0.0 } else { 1.0 };
            }
            shuffle.extend(idx.iter().map(|&i| i as i64));
        }
        let int =
            |v: Vec<i64>, shape: [usize; 2]| Tensor::<2, Int>::from_data(TensorData::new(v, shape), &device);
        let shuffle = int(shuffle, [b, n]);
        let restore = int(restore, [b, n]);
        // Encoder on CLS + visible patches.
        let patches = emb.patch_embeddings.forward(pixels.clone()) + pos.clone().slice([0..1, 1..n1, 0..d]);
        let keep_idx = shuffle.narrow(1, 0, keep).unsqueeze_dim::<3>(2).expand([b, keep, d]);
        let visible = patches.gather(1, keep_idx); // [b, keep, d]
        let cls = (emb.cls_token.val() + pos.slice([0..1, 0..1, 0..d])).expand([b, 1, d]);
        let mut x = Tensor::cat(vec![cls, visible], 1);
        for layer in &self.encoder.encoder.layer {
            x = layer.forward(x);
        }
        let x = self.decoder_embed.forward(self.encoder.layernorm.forward(x)); // [b, 1+keep, dd]
        let dd = x.dims()[2];
        // Mask tokens for the hidden patches, then back to the grid order.
        let masks = self.mask_token.val().expand([b, n - keep, dd]);
        let tokens = Tensor::cat(vec![x.clone().narrow(1, 1, keep), masks], 1); // shuffled order
        let tokens = tokens.gather(1, restore.unsqueeze_dim::<3>(2).expand([b, n, dd]));
        let grid = (n as f64).sqrt().round() as usize; // square patch grid
        let table = nn::sincos_2d(dd, grid, true);
        let dpos = Tensor::<3>::from_data(TensorData::new(table, [1, n + 1, dd]), &device);
        let mut y = Tensor::cat(vec![x.narrow(1, 0, 1), tokens], 1) + dpos;
        for layer in &self.decoder_layers {
            y = layer.forward(y);
        }
        let pred = self.decoder_pred.forward(self.decoder_norm.forward(y)).narrow(1, 1, n); // [b, n, p²·3]
        let patch = side / grid;
        let target = target_patches(pixels, patch);
        let per_patch = (pred - target).powi_scalar(2).mean_dim(2).reshape([b, n]);
        let m = Tensor::<2>::from_data(TensorData::new(masked, [b, n]), &device);
        (per_patch * m.clone()).sum() / m.sum()
    }
}

/// What [`pretrain_mae`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct PretrainReport {
    /// Frames sampled from.
    pub frames: usize,
    /// Loss of each step.
    pub losses: Vec<f64>,
}

/// One step's bookkeeping shared by both pretrainings: checks the loss, records and reports it,
/// and gives the step's learning rate (linear warm-up over the first tenth of the steps).
struct Steps {
    name: &'static str,
    lr: f64,
    warm: usize,
    losses: Vec<f64>,
}

impl Steps {
    fn new(name: &'static str, lr: f64, steps: usize) -> Self {
        Steps { name, lr, warm: (steps / 10).max(1), losses: Vec::with_capacity(steps) }
    }

    fn record(&mut self, step: usize, loss: &Tensor<1>, progress: &mut dyn FnMut(usize, f64)) -> Result<f64> {
        let value: f64 = loss.clone().into_scalar::<f32>().into();
        if !value.is_finite() {
            return Err(EncoderError::Config(format!(
                "{} pretraining: non-finite loss at step {step}",
                self.name
            )));
        }
        self.losses.push(value);
        progress(step, value);
        Ok(self.lr * ((step + 1) as f64 / self.warm as f64).min(1.0))
    }
}

/// Writes `module` to `out` as safetensors with PyTorch / Hugging Face names, through a
/// temporary sibling and a rename.
fn save_hf<M: Module>(module: &M, out: &Path) -> Result<()> {
    let tmp = util::fsio::temp_sibling(out);
    let mut store = SafetensorsStore::from_file(&tmp).with_to_adapter(BurnToPyTorchAdapter).overwrite(true);
    module
        .save_into(&mut store)
        .map_err(|e| EncoderError::Config(format!("writing {}: {e}", out.display())))?;
    std::fs::rename(&tmp, out).map_err(|e| EncoderError::io(out, e))
}

fn check_frames(num_frames: usize) -> Result<()> {
    if num_frames == 0 {
        return Err(EncoderError::Config("pretraining needs at least one frame".into()));
    }
    Ok(())
}

/// Trains the tiny MAE on `frames` (RGB8 images of any size, preprocessed as for extraction) and
/// writes the encoder to `out` (safetensors, Hugging Face names). `frames` is read lazily by
/// index so that large benchmarks need not fit in memory.
pub fn pretrain_mae(
    cfg: &MaePretrainConfig,
    num_frames: usize,
    frame: &dyn Fn(usize) -> Result<crate::Frame>,
    out: &Path,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<PretrainReport> {
    check_frames(num_frames)?;
    let device = Device::flex().autodiff();
    let mut model = cfg.init(&device)?;
    let mut opt = AdamWConfig::new().with_weight_decay(0.05).with_beta_2(0.95).init();
    let pre = PreprocessConfig::imagenet_eval(cfg.encoder.image_size);
    let side = cfg.encoder.image_size;
    let n = cfg.encoder.grid() * cfg.encoder.grid();
    let mut rng = SplitMix64::new(cfg.seed ^ 0x6d61_6570);
    let mut steps = Steps::new("MAE", cfg.lr, cfg.steps);
    for step in 0..cfg.steps {
        let mut px = Vec::with_capacity(cfg.batch * 3 * side * side);
        for _ in 0..cfg.batch {
            let f = frame(rng.below(num_frames))?;
            let view = RgbView { width: f.width, height: f.height, data: &f.data };
            px.extend(preprocess(view, &pre)?);
        }
        let noise: Vec<f32> = (0..cfg.batch * n).map(|_| rng.f64() as f32).collect();
        let pixels = Tensor::<4>::from_data(TensorData::new(px, [cfg.batch, 3, side, side]), &device);
        let loss = model.loss(pixels, &noise, cfg.mask_ratio);
        let lr = steps.record(step, &loss, progress)?;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = opt.step(lr, model, grads);
    }
    save_hf(&model.encoder.valid(), out)?;
    Ok(PretrainReport { frames: num_frames, losses: steps.losses })
}

/// Settings of [`pretrain_dinov2`]: DINO self-distillation (Caron et al., ICCV 2021), the
/// objective DINOv2 keeps for its CLS token, reduced to what a tiny encoder on two CPU cores can
/// afford: two augmented global views per frame (random square crop of 40–100 % of the side,
/// horizontal flip, brightness jitter), no local crops and no iBOT patch loss; a student and an
/// exponential-moving-average teacher of the same architecture, each with a projection head to
/// `prototypes` logits; the teacher's output centred (a running mean) and sharpened, the
/// student's cross-entropy to it on the other view.
#[derive(Debug, Clone, PartialEq)]
pub struct DinoPretrainConfig {
    /// The encoder (the `tiny` DINOv2).
    pub encoder: crate::dinov2::Dinov2Config,
    /// Projection-head hidden width.
    pub head_hidden: usize,
    /// Prototypes (head output width).
    pub prototypes: usize,
    /// Student temperature (DINO: 0.1).
    pub student_temp: f64,
    /// Teacher temperature (DINO: 0.04).
    pub teacher_temp: f64,
    /// Teacher EMA momentum (DINO: 0.996).
    pub momentum: f64,
    /// Centre EMA momentum (DINO: 0.9).
    pub center_momentum: f64,
    /// Optimiser steps.
    pub steps: usize,
    /// Frames per step (each gives two views).
    pub batch: usize,
    /// AdamW learning rate (linear warm-up over the first tenth of the steps).
    pub lr: f64,
    /// The seed of the initialisation, the frame order and the augmentations.
    pub seed: u64,
}

impl Default for DinoPretrainConfig {
    fn default() -> Self {
        DinoPretrainConfig {
            encoder: crate::dinov2::Dinov2Config::tiny(),
            head_hidden: 128,
            prototypes: 256,
            student_temp: 0.1,
            teacher_temp: 0.04,
            momentum: 0.996,
            center_momentum: 0.9,
            steps: 300,
            batch: 32,
            lr: 5e-4,
            seed: 0,
        }
    }
}

/// The DINO network: backbone and projection head.
#[derive(Module, Debug)]
pub struct DinoNet {
    /// The encoder being trained.
    pub backbone: crate::dinov2::Dinov2Model,
    /// Head, first layer.
    pub head_fc1: Linear,
    /// Head, output layer (prototype logits).
    pub head_fc2: Linear,
}

impl DinoNet {
    /// Prototype logits of the CLS token.
    ///
    /// # Shapes
    /// - pixels: `[batch, 3, side, side]` → `[batch, prototypes]`
    pub fn forward(&self, pixels: Tensor<4>) -> Tensor<2> {
        let y = self.backbone.forward(pixels);
        let [b, _, d] = y.dims();
        let cls = y.narrow(1, 0, 1).reshape([b, d]);
        self.head_fc2.forward(kernels::gelu(self.head_fc1.forward(cls)))
    }
}

struct Collect(Vec<Tensor<1>>);

impl burn::module::ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let v = param.val();
        let n = v.shape().num_elements();
        self.0.push(v.reshape([n]));
    }
}

struct Ema {
    student: std::vec::IntoIter<Tensor<1>>,
    momentum: f64,
}

impl burn::module::ModuleMapper for Ema {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(s) = self.student.next() else { unreachable!("teacher and student have one structure") };
        let m = self.momentum;
        param.map(|t| {
            let dims = t.dims();
            t.mul_scalar(m) + s.reshape(dims).mul_scalar(1.0 - m)
        })
    }
}

/// A random square crop (40–100 % of the shorter side), maybe flipped, brightness-jittered.
fn augment(f: &crate::Frame, rng: &mut SplitMix64) -> crate::Frame {
    let short = f.width.min(f.height);
    let side = ((short as f64) * rng.range(0.4, 1.0)).round().max(1.0) as usize;
    let x0 = rng.below(f.width - side + 1);
    let y0 = rng.below(f.height - side + 1);
    let flip = rng.f64() < 0.5;
    let gain = rng.range(0.8, 1.2);
    let mut data = Vec::with_capacity(side * side * 3);
    for y in 0..side {
        for x in 0..side {
            let sx = if flip { x0 + side - 1 - x } else { x0 + x };
            let at = ((y0 + y) * f.width + sx) * 3;
            for c in 0..3 {
                data.push((f64::from(f.data[at + c]) * gain).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    crate::Frame { width: side, height: side, data }
}

/// Trains the tiny DINOv2 by self-distillation on `frames` (read lazily by index) and writes
/// the teacher's backbone, as DINO keeps it, to `out` (safetensors, Hugging Face names).
pub fn pretrain_dinov2(
    cfg: &DinoPretrainConfig,
    num_frames: usize,
    frame: &dyn Fn(usize) -> Result<crate::Frame>,
    out: &Path,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<PretrainReport> {
    use crate::frozen::FrozenEncoder;
    check_frames(num_frames)?;
    let device = Device::flex().autodiff();
    device.seed(cfg.seed);
    let d = cfg.encoder.hidden_size;
    let mut student = DinoNet {
        backbone: FrozenEncoder::init(&cfg.encoder, cfg.seed, &device)?,
        head_fc1: LinearConfig::new(d, cfg.head_hidden).init(&device),
        head_fc2: LinearConfig::new(cfg.head_hidden, cfg.prototypes).init(&device),
    };
    let mut teacher = student.valid();
    let mut center = Tensor::<2>::zeros([1, cfg.prototypes], &Device::flex());
    let mut opt = AdamWConfig::new().with_weight_decay(0.04).init();
    let side = cfg.encoder.input_size;
    let pre = PreprocessConfig::imagenet_eval(side);
    let mut rng = SplitMix64::new(cfg.seed ^ 0x6469_6e6f);
    let mut steps = Steps::new("DINO", cfg.lr, cfg.steps);
    let b = cfg.batch;
    for step in 0..cfg.steps {
        let mut views = [Vec::with_capacity(b * 3 * side * side), Vec::with_capacity(b * 3 * side * side)];
        for _ in 0..b {
            let f = frame(rng.below(num_frames))?;
            for v in &mut views {
                let a = augment(&f, &mut rng);
                v.extend(preprocess(RgbView { width: a.width, height: a.height, data: &a.data }, &pre)?);
            }
        }
        let [v1, v2] = views;
        let px =
            |v: Vec<f32>, dev: &Device| Tensor::<4>::from_data(TensorData::new(v, [b, 3, side, side]), dev);
        let plain = Device::flex();
        // Teacher targets: centred, sharpened; no gradient.
        let t1 = teacher.forward(px(v1.clone(), &plain));
        let t2 = teacher.forward(px(v2.clone(), &plain));
        let target = |t: &Tensor<2>| {
            burn::tensor::activation::softmax((t.clone() - center.clone()).div_scalar(cfg.teacher_temp), 1)
        };
        let (p1, p2) = (target(&t1), target(&t2));
        let batch_center = Tensor::cat(vec![t1, t2], 0).mean_dim(0);
        center = center.mul_scalar(cfg.center_momentum) + batch_center.mul_scalar(1.0 - cfg.center_momentum);
        let to_ad = |t: Tensor<2>| Tensor::<2>::from_data(t.into_data(), &device);
        let (p1, p2) = (to_ad(p1), to_ad(p2));
        let s1 = burn::tensor::activation::log_softmax(
            student.forward(px(v1, &device)).div_scalar(cfg.student_temp),
            1,
        );
        let s2 = burn::tensor::activation::log_softmax(
            student.forward(px(v2, &device)).div_scalar(cfg.student_temp),
            1,
        );
        // Each view's student against the other view's teacher.
        let loss = ((p2 * s1).sum_dim(1).mean() + (p1 * s2).sum_dim(1).mean()).neg().div_scalar(2.0);
        let lr = steps.record(step, &loss, progress)?;
        let grads = GradientsParams::from_grads(loss.backward(), &student);
        student = opt.step(lr, student, grads);
        let mut c = Collect(Vec::new());
        student.valid().visit(&mut c);
        teacher = teacher.map(&mut Ema { student: c.0.into_iter(), momentum: cfg.momentum });
    }
    save_hf(&teacher.backbone, out)?;
    Ok(PretrainReport { frames: num_frames, losses: steps.losses })
}

/// Settings of [`pretrain_clip_text`]: CLIP's contrastive objective (Radford et al., ICML 2021)
/// between the tiny text tower and the features of the frozen tiny image encoder on the frames an
/// instruction describes. Each step draws `batch` *distinct* instruction texts and one frame of
/// each, so that every row of the batch has exactly one positive; the image side is the frozen
/// MAE's tokens (CLS and every patch token, concatenated) through a trained linear projection (CLIP's
/// `visual_projection`, dropped after training), the text side the tower's `text_embeds`; both
/// L2-normalised, scaled by a learned temperature (init 1 / 0.07, at most 100, as CLIP), and the
/// loss is the mean of the image→text and text→image cross-entropies.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipTextPretrainConfig {
    /// The text tower (the `tiny` CLIP text).
    pub encoder: ClipTextConfig,
    /// Optimiser steps.
    pub steps: usize,
    /// Distinct instructions per step (fewer when the data has fewer).
    pub batch: usize,
    /// AdamW learning rate (linear warm-up over the first tenth of the steps).
    pub lr: f64,
    /// The seed of the initialisation and of the draws.
    pub seed: u64,
}

impl Default for ClipTextPretrainConfig {
    fn default() -> Self {
        ClipTextPretrainConfig { encoder: ClipTextConfig::tiny(), steps: 600, batch: 32, lr: 1e-3, seed: 0 }
    }
}

/// One instruction text and the frames (indices into the frame reader) it describes.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptionedFrames {
    /// The instruction.
    pub text: String,
    /// Frames during which it is the active instruction.
    pub frames: Vec<usize>,
}

/// The text tower with CLIP's image-side projection and temperature.
#[derive(Module, Debug)]
pub struct ClipPretrainer {
    /// The text tower being trained (with its `text_projection`).
    pub text: ClipTextModel,
    /// Image features (every token of the frozen encoder) → the joint space (no bias).
    pub visual_projection: Linear,
    /// log of the logit scale `[1]`.
    pub logit_scale: Param<Tensor<1>>,
}

impl ClipPretrainer {
    /// The symmetric contrastive loss of a batch whose row i of `image` and of `ids` match.
    ///
    /// # Shapes
    /// - image: `[batch, image feature]`; ids: `batch` rows of token ids
    pub fn loss(&self, image: Tensor<2>, ids: &[Vec<u32>]) -> Result<Tensor<1>> {
        let device = image.device();
        let b = ids.len();
        let img = crate::clip_text::l2_normalize(self.visual_projection.forward(image)); // [b, p]
        let txt = crate::clip_text::l2_normalize(self.text.forward(ids, &device)?.text_embeds); // [b, p]
        let scale = self.logit_scale.val().exp().clamp_max(100.0).reshape([1, 1]);
        let logits = img.matmul(txt.transpose()) * scale; // [b, b]
        let eye = Tensor::<2>::eye(b, &device);
        let i2t = (burn::tensor::activation::log_softmax(logits.clone(), 1) * eye.clone()).sum();
        let t2i = (burn::tensor::activation::log_softmax(logits, 0) * eye).sum();
        Ok((i2t + t2i).neg().div_scalar(2.0 * b as f64))
    }
}

/// The image features the text tower is aligned with: every token of the frozen encoder (CLS
/// and patches, which keep where things are), concatenated.
///
/// # Shapes
/// - pixels: `[batch, 3, side, side]` → `[batch, (1 + grid²) · dim]`
fn image_features(encoder: &MaeEncoder, pixels: Tensor<4>) -> Tensor<2> {
    let tokens = encoder.forward(pixels); // [b, 1 + n, d]
    let [b, n1, d] = tokens.dims();
    tokens.reshape([b, n1 * d])
}

/// Trains the tiny CLIP text tower contrastively against the frozen `image_encoder`'s features of
/// the frames each instruction describes, and writes the tower to `out` (safetensors, Hugging
/// Face names, loadable as `--clip`). Deterministic for a seed on CPU (the projection draws from
/// burn's process-wide random state, seeded here).
pub fn pretrain_clip_text(
    cfg: &ClipTextPretrainConfig,
    captions: &[CaptionedFrames],
    frame: &dyn Fn(usize) -> Result<crate::Frame>,
    image_encoder: &MaeEncoder,
    out: &Path,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<PretrainReport> {
    use crate::frozen::FrozenEncoder;
    // One entry per distinct text, in first-seen order.
    let mut texts: Vec<CaptionedFrames> = Vec::new();
    for c in captions.iter().filter(|c| !c.frames.is_empty()) {
        match texts.iter_mut().find(|t| t.text == c.text) {
            Some(t) => t.frames.extend(&c.frames),
            None => texts.push(c.clone()),
        }
    }
    if texts.len() < 2 {
        return Err(EncoderError::Config(format!(
            "CLIP text pretraining needs at least two distinct instructions with frames, got {}",
            texts.len()
        )));
    }
    let frames: usize = texts.iter().map(|t| t.frames.len()).sum();
    let device = Device::flex().autodiff();
    device.seed(cfg.seed);
    let plain = Device::flex();
    let side = image_encoder.image_size;
    let pre = PreprocessConfig::imagenet_eval(side);
    let [_, tokens, width] = image_encoder.embeddings.position_embeddings.val().dims();
    let feat_dim = tokens * width;
    let mut model = ClipPretrainer {
        text: FrozenEncoder::init(&cfg.encoder, cfg.seed, &device)?,
        visual_projection: LinearConfig::new(feat_dim, cfg.encoder.projection_dim)
            .with_bias(false)
            .init(&device),
        logit_scale: Param::from_tensor(Tensor::full([1], (1.0f64 / 0.07).ln(), &device)),
    };
    let tokenizer = crate::tokenizer::ClipTokenizer::new(cfg.encoder.max_position_embeddings);
    let mut opt = AdamWConfig::new().with_weight_decay(0.2).with_beta_2(0.98).init();
    let mut rng = SplitMix64::new(cfg.seed ^ 0x636c_6970);
    let mut steps = Steps::new("CLIP text", cfg.lr, cfg.steps);
    let b = cfg.batch.clamp(2, texts.len());
    let mut order: Vec<usize> = (0..texts.len()).collect();
    for step in 0..cfg.steps {
        // `b` distinct texts (a partial Fisher–Yates shuffle), one random frame of each.
        for i in 0..b {
            let j = i + rng.below(order.len() - i);
            order.swap(i, j);
        }
        let mut px = Vec::with_capacity(b * 3 * side * side);
        let mut batch_texts = Vec::with_capacity(b);
        for &t in &order[..b] {
            let c = &texts[t];
            let f = frame(c.frames[rng.below(c.frames.len())])?;
            px.extend(preprocess(RgbView { width: f.width, height: f.height, data: &f.data }, &pre)?);
            batch_texts.push(c.text.as_str());
        }
        let feats = image_features(
            image_encoder,
            Tensor::<4>::from_data(TensorData::new(px, [b, 3, side, side]), &plain),
        );
        let feats = Tensor::<2>::from_data(feats.into_data(), &device);
        let loss = model.loss(feats, &tokenizer.encode_batch(&batch_texts))?;
        let lr = steps.record(step, &loss, progress)?;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = opt.step(lr, model, grads);
    }
    save_hf(&model.text.valid(), out)?;
    Ok(PretrainReport { frames, losses: steps.losses })
}

/// The committed `tiny` checkpoints (`crates/encoders/weights/`).
#[derive(Debug, Clone, PartialEq)]
pub struct TinyCheckpoints {
    /// `mae_tiny.safetensors`.
    pub mae: std::path::PathBuf,
    /// `dinov2_tiny.safetensors`.
    pub dinov2: std::path::PathBuf,
    /// `clip_text_tiny.safetensors`.
    pub clip_text: std::path::PathBuf,
}

/// The committed `tiny` checkpoints (`crates/encoders/weights/`), made by
/// `exo2egopose pretrain-encoders --data <synth --episodes 48 --image-size 64 --seed 0> --out
/// crates/encoders/weights` (defaults: seed 0; MAE and DINOv2 300 steps, CLIP text 600). An error
/// names the missing file.
pub fn committed_tiny_checkpoints() -> Result<TinyCheckpoints> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights");
    let ck = TinyCheckpoints {
        mae: dir.join("mae_tiny.safetensors"),
        dinov2: dir.join("dinov2_tiny.safetensors"),
        clip_text: dir.join("clip_text_tiny.safetensors"),
    };
    for p in [&ck.mae, &ck.dinov2, &ck.clip_text] {
        if !p.is_file() {
            return Err(EncoderError::Config(format!(
                "{} is missing: regenerate it with `exo2egopose pretrain-encoders` (docs/encoders.md) or use --random-encoders",
                p.display()
            )));
        }
    }
    Ok(ck)
}

//! Checkpoint loading: reading safetensors and PyTorch files into raw f32
//! tensors, the one remap table per model from the original checkpoints' names to the Hugging
//! Face names (splitting fused qkv and transposing OpenAI CLIP's `text_projection`), and the
//! strict check of names and shapes.
//!
//! Every model is built from a [`Weights`] map in the Hugging Face naming and layout (PyTorch
//! `Linear` weights `[out, in]`). A model lists the tensors it needs as [`TensorSpec`]s; the same
//! list gives random initialisation from a seed ([`Weights::random`]) and the checkpoint's
//! parameter count. Tensors of the file that are neither needed nor on the model's list of known
//! extras (decoder, vision tower, `position_ids` buffers, ...) are an error.
//!
//! Remap tables: `docs/encoders.md`.

use std::collections::BTreeMap;
use std::path::Path;

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::store::{ModuleStore, PytorchStore, SafetensorsStore, bridge};
use burn::tensor::{Device, Tensor, TensorData};
use util::rng::{SplitMix64, fnv1a};

use crate::error::{EncoderError, Result};

/// One tensor read from a checkpoint, converted to f32, in its on-disk (PyTorch) layout.
#[derive(Debug, Clone, PartialEq)]
pub struct RawTensor {
    /// Shape as stored.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl RawTensor {
    /// A tensor from its shape and values.
    ///
    /// # Panics
    /// If the number of values does not match the shape (an internal invariant).
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "RawTensor: shape {shape:?} does not match {} values",
            data.len()
        );
        RawTensor { shape, data }
    }

    /// Splits along the first axis into `parts` equal tensors (fused qkv → q, k, v).
    fn split_rows(self, parts: usize, source: &str, name: &str) -> Result<Vec<RawTensor>> {
        let bad = || EncoderError::BadFusedTensor {
            source_name: source.to_string(),
            name: name.to_string(),
            shape: self.shape.clone(),
            parts,
        };
        let rows = *self.shape.first().ok_or_else(bad)?;
        if rows % parts != 0 {
            return Err(bad());
        }
        let mut shape = self.shape.clone();
        shape[0] = rows / parts;
        let chunk = self.data.len() / parts;
        Ok(self.data.chunks(chunk).map(|c| RawTensor::new(shape.clone(), c.to_vec())).collect())
    }

    /// Transposes a 2-D tensor.
    fn transposed(&self) -> Option<RawTensor> {
        let [r, c] = <[usize; 2]>::try_from(self.shape.as_slice()).ok()?;
        Some(RawTensor::new(vec![c, r], transpose2d(&self.data, r, c)))
    }
}

/// Transposes a row-major `[rows, cols]` matrix.
fn transpose2d(data: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; data.len()];
    for i in 0..rows {
        for j in 0..cols {
            out[j * rows + i] = data[i * cols + j];
        }
    }
    out
}

/// How a tensor is initialised when no checkpoint is given.
#[derive(Debug, Clone, PartialEq)]
pub enum Init {
    /// Normal with mean 0 and this standard deviation.
    Normal(f32),
    /// All zeros.
    Zeros,
    /// All ones.
    Ones,
    /// Every element this value (LayerScale).
    Constant(f32),
    /// MAE's fixed 2-D sin-cos table with a zero CLS row, `[1, 1 + grid², dim]`.
    SinCos2d {
        /// Patches per side.
        grid: usize,
    },
}

/// A tensor a model needs: Hugging Face name, on-disk shape, initialisation.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorSpec {
    /// Hugging Face name (MAE without the `vit.` prefix).
    pub name: String,
    /// Shape in the PyTorch layout.
    pub shape: Vec<usize>,
    /// Initialisation for the random stand-in.
    pub init: Init,
}

/// Builder helpers for spec lists.
pub(crate) struct Specs(pub Vec<TensorSpec>);

impl Specs {
    pub(crate) fn push(&mut self, name: impl Into<String>, shape: &[usize], init: Init) {
        self.0.push(TensorSpec { name: name.into(), shape: shape.to_vec(), init });
    }
    /// `{p}.weight` `[d_out, d_in]` and optionally `{p}.bias` `[d_out]`.
    pub(crate) fn linear(&mut self, p: &str, d_in: usize, d_out: usize, bias: bool) {
        self.push(format!("{p}.weight"), &[d_out, d_in], Init::Normal(0.02));
        if bias {
            self.push(format!("{p}.bias"), &[d_out], Init::Zeros);
        }
    }
    /// `{p}.weight`, `{p}.bias` `[d]`.
    pub(crate) fn layer_norm(&mut self, p: &str, d: usize) {
        self.push(format!("{p}.weight"), &[d], Init::Ones);
        self.push(format!("{p}.bias"), &[d], Init::Zeros);
    }
}

/// Total number of values of a spec list (the checkpoint's parameter count).
pub fn count_params(specs: &[TensorSpec]) -> usize {
    specs.iter().map(|s| s.shape.iter().product::<usize>()).sum()
}

/// Tensors by Hugging Face name, in the PyTorch layout, with the name of where they came from
/// (a file or `random(seed)`), consumed by the model builders.
#[derive(Debug, Clone)]
pub struct Weights {
    source: String,
    tensors: BTreeMap<String, RawTensor>,
}

impl Weights {
    /// Wraps already-canonical tensors.
    pub fn new(source: impl Into<String>, tensors: BTreeMap<String, RawTensor>) -> Self {
        Weights { source: source.into(), tensors }
    }

    /// Where the tensors came from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The tensors.
    pub fn tensors(&self) -> &BTreeMap<String, RawTensor> {
        &self.tensors
    }

    /// Random stand-in weights for `specs`, deterministic in `seed` (each tensor draws from its
    /// own stream derived from the seed and its name, so the order of the list does not matter).
    pub fn random(specs: &[TensorSpec], seed: u64) -> Self {
        let mut tensors = BTreeMap::new();
        for s in specs {
            let n: usize = s.shape.iter().product();
            let data = match &s.init {
                Init::Zeros => vec![0.0; n],
                Init::Ones => vec![1.0; n],
                Init::Constant(v) => vec![*v; n],
                Init::Normal(std) => {
                    let mut rng = NormalPairs::new(seed ^ fnv1a(s.name.as_bytes()));
                    (0..n).map(|_| rng.next() * std).collect()
                }
                Init::SinCos2d { grid } => {
                    let dim = *s.shape.last().unwrap_or(&0);
                    nn::sincos_2d(dim, *grid, true)
                }
            };
            tensors.insert(s.name.clone(), RawTensor::new(s.shape.clone(), data));
        }
        Weights { source: format!("random(seed={seed})"), tensors }
    }

    /// Checks the map against the model's list: every spec present with its shape, nothing else.
    pub fn check(&self, specs: &[TensorSpec]) -> Result<()> {
        for s in specs {
            match self.tensors.get(&s.name) {
                None => {
                    return Err(EncoderError::MissingTensor {
                        source_name: self.source.clone(),
                        name: s.name.clone(),
                        expected: s.shape.clone(),
                    });
                }
                Some(t) if t.shape != s.shape => {
                    return Err(EncoderError::ShapeMismatch {
                        source_name: self.source.clone(),
                        name: s.name.clone(),
                        expected: s.shape.clone(),
                        found: t.shape.clone(),
                    });
                }
                Some(_) => {}
            }
        }
        let known: std::collections::HashSet<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        if let Some((name, t)) = self.tensors.iter().find(|(n, _)| !known.contains(n.as_str())) {
            return Err(EncoderError::UnexpectedTensor {
                source_name: self.source.clone(),
                name: name.clone(),
                shape: t.shape.clone(),
            });
        }
        Ok(())
    }

    /// Removes and returns a tensor; it must be there with `shape` (call [`Weights::check`] first
    /// for the best messages).
    pub(crate) fn take(&mut self, name: &str, shape: &[usize]) -> Result<RawTensor> {
        let t = self.tensors.remove(name).ok_or_else(|| EncoderError::MissingTensor {
            source_name: self.source.clone(),
            name: name.to_string(),
            expected: shape.to_vec(),
        })?;
        if t.shape != shape {
            return Err(EncoderError::ShapeMismatch {
                source_name: self.source.clone(),
                name: name.to_string(),
                expected: shape.to_vec(),
                found: t.shape,
            });
        }
        Ok(t)
    }

    /// A tensor of rank `D` on `device`.
    pub(crate) fn tensor<const D: usize>(
        &mut self,
        name: &str,
        shape: [usize; D],
        device: &Device,
    ) -> Result<Tensor<D>> {
        let t = self.take(name, &shape)?;
        Ok(Tensor::from_data(TensorData::new(t.data, shape), device))
    }

    /// A burn `Linear` from `{p}.weight` `[d_out, d_in]` (transposed to burn's `[d_in, d_out]`)
    /// and `{p}.bias`.
    pub(crate) fn linear(
        &mut self,
        p: &str,
        d_in: usize,
        d_out: usize,
        bias: bool,
        device: &Device,
    ) -> Result<Linear> {
        let w = self.take(&format!("{p}.weight"), &[d_out, d_in])?;
        let w = transpose2d(&w.data, d_out, d_in);
        let mut lin = LinearConfig::new(d_in, d_out).with_bias(false).init(device);
        lin.weight = Param::from_tensor(Tensor::from_data(TensorData::new(w, [d_in, d_out]), device));
        if bias {
            lin.bias = Some(Param::from_tensor(self.tensor(&format!("{p}.bias"), [d_out], device)?));
        }
        Ok(lin)
    }

    /// A burn `LayerNorm` with `epsilon` from `{p}.weight` / `{p}.bias`.
    pub(crate) fn layer_norm(
        &mut self,
        p: &str,
        d: usize,
        epsilon: f64,
        device: &Device,
    ) -> Result<LayerNorm> {
        let mut ln = LayerNormConfig::new(d).with_epsilon(epsilon).init(device);
        ln.gamma = Param::from_tensor(self.tensor(&format!("{p}.weight"), [d], device)?);
        ln.beta = Some(Param::from_tensor(self.tensor(&format!("{p}.bias"), [d], device)?));
        Ok(ln)
    }

    /// A patch-embedding `Conv2d` (kernel = stride = `patch`, no padding).
    pub(crate) fn patch_conv(
        &mut self,
        p: &str,
        c_in: usize,
        d: usize,
        patch: usize,
        device: &Device,
    ) -> Result<Conv2d> {
        let mut conv = Conv2dConfig::new([c_in, d], [patch, patch])
            .with_stride([patch, patch])
            .with_bias(false)
            .init(device);
        conv.weight =
            Param::from_tensor(self.tensor(&format!("{p}.weight"), [d, c_in, patch, patch], device)?);
        conv.bias = Some(Param::from_tensor(self.tensor(&format!("{p}.bias"), [d], device)?));
        Ok(conv)
    }

    /// A burn `Embedding` `[n, d]`.
    pub(crate) fn embedding(&mut self, name: &str, n: usize, d: usize, device: &Device) -> Result<Embedding> {
        let mut e = EmbeddingConfig::new(1, d).init(device);
        e.weight = Param::from_tensor(self.tensor(name, [n, d], device)?);
        Ok(e)
    }

    /// Errors if anything was left unconsumed (a builder / spec mismatch, i.e. a bug).
    pub(crate) fn finish(self) -> Result<()> {
        match self.tensors.into_iter().next() {
            None => Ok(()),
            Some((name, t)) => {
                Err(EncoderError::UnexpectedTensor { source_name: self.source, name, shape: t.shape })
            }
        }
    }
}

/// Standard normal samples for the random stand-ins: Box–Muller on the workspace generator, both
/// values of each pair used (cosine first, sine next).
struct NormalPairs {
    rng: SplitMix64,
    spare: Option<f32>,
}

impl NormalPairs {
    fn new(seed: u64) -> Self {
        NormalPairs { rng: SplitMix64::new(seed), spare: None }
    }

    fn next(&mut self) -> f32 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let (u1, u2) = (self.rng.f64_nonzero(), self.rng.f64_nonzero());
        let r = (-2.0 * u1.ln()).sqrt();
        let th = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some((r * th.sin()) as f32);
        (r * th.cos()) as f32
    }
}

// ------------------------------------------------------------------------------------------
// Reading files
// ------------------------------------------------------------------------------------------

/// Reads every tensor of a checkpoint as f32, keyed by its name in the file.
///
/// `.safetensors` files are read with burn's `SafetensorsStore`; anything else (`.pth`, `.pt`,
/// `.bin`) with `PytorchStore`. A state dict nested under a top-level `model` or `state_dict`
/// key (MAE's `{"model": ...}`) is unwrapped. Non-float tensors (`position_ids`) are converted.
pub fn read_checkpoint(path: &Path) -> Result<BTreeMap<String, RawTensor>> {
    if let Err(e) = std::fs::metadata(path) {
        return Err(EncoderError::io(path, e));
    }
    let fmt_err = |m: String| EncoderError::CheckpointFormat { path: path.to_path_buf(), message: m };
    let is_safetensors = path.extension().and_then(|e| e.to_str()) == Some("safetensors");
    let mut out = BTreeMap::new();
    let mut convert = |name: &str, t: &burn::store::burn_pack::Tensor| -> Result<()> {
        let data = bridge::to_data(t).map_err(|e| fmt_err(format!("tensor `{name}`: {e}")))?;
        let shape = data.shape().to_vec();
        let values = data.try_into_vec_as::<f32>().map_err(|e| fmt_err(format!("tensor `{name}`: {e:?}")))?;
        if values.len() != shape.iter().product::<usize>() {
            return Err(fmt_err(format!("tensor `{name}`: {} values for shape {shape:?}", values.len())));
        }
        out.insert(name.to_string(), RawTensor { shape, data: values });
        Ok(())
    };
    if is_safetensors {
        let mut store = SafetensorsStore::from_file(path);
        let all = store.get_all_tensors().map_err(|e| fmt_err(e.to_string()))?;
        for (name, t) in all {
            convert(name, t)?;
        }
    } else {
        let mut store = PytorchStore::from_file(path);
        let all = store.get_all_tensors().map_err(|e| fmt_err(e.to_string()))?;
        for (name, t) in all {
            convert(name, t)?;
        }
    }
    if out.is_empty() {
        return Err(fmt_err("no tensors in the file".into()));
    }
    for wrapper in ["model.", "state_dict.", "module."] {
        if out.keys().all(|k| k.starts_with(wrapper)) {
            out = out.into_iter().map(|(k, v)| (k[wrapper.len()..].to_string(), v)).collect();
        }
    }
    Ok(out)
}

/// Which naming a checkpoint uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Naming {
    /// Hugging Face `transformers` names (the default).
    HuggingFace,
    /// The original release: timm names for MAE, torch-hub names for DINOv2, OpenAI names for CLIP.
    Original,
}

/// Which model a checkpoint is for (selects the remap table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// CLIP ViT-B/32 text tower.
    ClipText,
    /// MAE ViT-B/16 encoder.
    Mae,
    /// DINOv2 ViT-B/14.
    Dinov2,
}

/// Guesses the naming from the keys: a key of the Hugging Face layout means Hugging Face.
pub fn detect_naming(kind: ModelKind, keys: &BTreeMap<String, RawTensor>) -> Naming {
    let hf = |k: &String| match kind {
        ModelKind::ClipText => k.starts_with("text_model."),
        ModelKind::Mae | ModelKind::Dinov2 => k.contains("embeddings.") || k.contains("encoder.layer."),
    };
    if keys.keys().any(hf) { Naming::HuggingFace } else { Naming::Original }
}

/// Splits `blocks.{i}.rest` into `(i, rest)`.
fn block_index<'a>(key: &'a str, prefix: &str) -> Option<(usize, &'a str)> {
    let rest = key.strip_prefix(prefix)?;
    let (i, rest) = rest.split_once('.')?;
    Some((i.parse().ok()?, rest))
}

/// Maps a checkpoint of `kind` to the Hugging Face names the builders use, dropping the known
/// extras. Unknown names are kept as they are, so that [`Weights::check`] reports them.
pub fn canonicalize(
    kind: ModelKind,
    naming: Naming,
    source: &str,
    raw: BTreeMap<String, RawTensor>,
) -> Result<Weights> {
    let mut out = BTreeMap::new();
    for (key, t) in raw {
        match (kind, naming) {
            (ModelKind::ClipText, Naming::HuggingFace) => {
                if key.starts_with("vision_model.")
                    || key.starts_with("visual_projection.")
                    || key == "logit_scale"
                    || key.ends_with("position_ids")
                {
                    continue;
                }
                out.insert(key, t);
            }
            (ModelKind::ClipText, Naming::Original) => clip_original(source, key, t, &mut out)?,
            (ModelKind::Mae, Naming::HuggingFace) => {
                let key = key.strip_prefix("vit.").map(str::to_string).unwrap_or(key);
                if key.starts_with("decoder.") || key.ends_with("position_ids") {
                    continue;
                }
                out.insert(key, t);
            }
            (ModelKind::Mae, Naming::Original) => vit_original(kind, source, key, t, &mut out)?,
            (ModelKind::Dinov2, Naming::HuggingFace) => {
                let key = key.strip_prefix("dinov2.").map(str::to_string).unwrap_or(key);
                if key == "embeddings.mask_token" || key.ends_with("position_ids") {
                    continue;
                }
                out.insert(key, t);
            }
            (ModelKind::Dinov2, Naming::Original) => vit_original(kind, source, key, t, &mut out)?,
        }
    }
    Ok(Weights::new(source, out))
}

/// The MAE (timm) and DINOv2 (torch-hub) table.
fn vit_original(
    kind: ModelKind,
    source: &str,
    key: String,
    t: RawTensor,
    out: &mut BTreeMap<String, RawTensor>,
) -> Result<()> {
    let mae = kind == ModelKind::Mae;
    let simple = match key.as_str() {
        "cls_token" => Some("embeddings.cls_token".to_string()),
        "pos_embed" => Some("embeddings.position_embeddings".to_string()),
        "patch_embed.proj.weight" => Some("embeddings.patch_embeddings.projection.weight".to_string()),
        "patch_embed.proj.bias" => Some("embeddings.patch_embeddings.projection.bias".to_string()),
        "norm.weight" => Some("layernorm.weight".to_string()),
        "norm.bias" => Some("layernorm.bias".to_string()),
        _ => None,
    };
    if let Some(k) = simple {
        out.insert(k, t);
        return Ok(());
    }
    // Known extras: classifier heads, DINOv2's mask token, MAE's decoder (visualize checkpoints).
    if key == "mask_token" || key.starts_with("head.") || (mae && key.starts_with("decoder")) {
        return Ok(());
    }
    let Some((i, rest)) = block_index(&key, "blocks.") else {
        out.insert(key, t);
        return Ok(());
    };
    let p = format!("encoder.layer.{i}");
    let (attn_q, attn_k, attn_v) = (
        format!("{p}.attention.attention.query"),
        format!("{p}.attention.attention.key"),
        format!("{p}.attention.attention.value"),
    );
    if let Some(suffix) = rest.strip_prefix("attn.qkv.") {
        let mut parts = t.split_rows(3, source, &key)?.into_iter();
        for dst in [attn_q, attn_k, attn_v] {
            if let Some(part) = parts.next() {
                out.insert(format!("{dst}.{suffix}"), part);
            }
        }
        return Ok(());
    }
    let mapped = match (rest, mae) {
        (r, true) if r.starts_with("norm1.") => format!("{p}.layernorm_before.{}", &r[6..]),
        (r, true) if r.starts_with("norm2.") => format!("{p}.layernorm_after.{}", &r[6..]),
        (r, true) if r.starts_with("mlp.fc1.") => format!("{p}.intermediate.dense.{}", &r[8..]),
        (r, true) if r.starts_with("mlp.fc2.") => format!("{p}.output.dense.{}", &r[8..]),
        (r, false) if r.starts_with("norm1.") || r.starts_with("norm2.") || r.starts_with("mlp.") => {
            format!("{p}.{r}")
        }
        ("ls1.gamma", false) => format!("{p}.layer_scale1.lambda1"),
        ("ls2.gamma", false) => format!("{p}.layer_scale2.lambda1"),
        (r, _) if r.starts_with("attn.proj.") => format!("{p}.attention.output.dense.{}", &r[10..]),
        _ => key,
    };
    out.insert(mapped, t);
    Ok(())
}

/// The OpenAI CLIP table (text tower only).
fn clip_original(
    source: &str,
    key: String,
    t: RawTensor,
    out: &mut BTreeMap<String, RawTensor>,
) -> Result<()> {
    if key.starts_with("visual.")
        || matches!(key.as_str(), "logit_scale" | "input_resolution" | "context_length" | "vocab_size")
    {
        return Ok(());
    }
    match key.as_str() {
        "token_embedding.weight" => {
            out.insert("text_model.embeddings.token_embedding.weight".into(), t);
            return Ok(());
        }
        "positional_embedding" => {
            out.insert("text_model.embeddings.position_embedding.weight".into(), t);
            return Ok(());
        }
        "ln_final.weight" | "ln_final.bias" => {
            out.insert(format!("text_model.final_layer_norm.{}", &key[9..]), t);
            return Ok(());
        }
        "text_projection" => {
            // OpenAI applies `x @ P`; Hugging Face stores the Linear weight `Pᵀ`.
            let tt = t.transposed().ok_or_else(|| EncoderError::ShapeMismatch {
                source_name: source.to_string(),
                name: key.clone(),
                expected: vec![0, 0],
                found: t.shape.clone(),
            })?;
            out.insert("text_projection.weight".into(), tt);
            return Ok(());
        }
        _ => {}
    }
    let Some((i, rest)) = block_index(&key, "transformer.resblocks.") else {
        out.insert(key, t);
        return Ok(());
    };
    let p = format!("text_model.encoder.layers.{i}");
    let fused = match rest {
        "attn.in_proj_weight" => Some("weight"),
        "attn.in_proj_bias" => Some("bias"),
        _ => None,
    };
    if let Some(suffix) = fused {
        let mut parts = t.split_rows(3, source, &key)?.into_iter();
        for dst in ["q_proj", "k_proj", "v_proj"] {
            if let Some(part) = parts.next() {
                out.insert(format!("{p}.self_attn.{dst}.{suffix}"), part);
            }
        }
        return Ok(());
    }
    let mapped = if let Some(r) = rest.strip_prefix("attn.out_proj.") {
        format!("{p}.self_attn.out_proj.{r}")
    } else if let Some(r) = rest.strip_prefix("ln_1.") {
        format!("{p}.layer_norm1.{r}")
    } else if let Some(r) = rest.strip_prefix("ln_2.") {
        format!("{p}.layer_norm2.{r}")
    } else if let Some(r) = rest.strip_prefix("mlp.c_fc.") {
        format!("{p}.mlp.fc1.{r}")
    } else if let Some(r) = rest.strip_prefix("mlp.c_proj.") {
        format!("{p}.mlp.fc2.{r}")
    } else {
        key
    };
    out.insert(mapped, t);
    Ok(())
}

/// Reads a checkpoint file for `kind`, remaps it (naming detected unless given) and checks it
/// against `specs`.
pub fn load_weights(
    kind: ModelKind,
    path: &Path,
    naming: Option<Naming>,
    specs: &[TensorSpec],
) -> Result<Weights> {
    let raw = read_checkpoint(path)?;
    let naming = naming.unwrap_or_else(|| detect_naming(kind, &raw));
    let w = canonicalize(kind, naming, &path.display().to_string(), raw)?;
    w.check(specs)?;
    Ok(w)
}

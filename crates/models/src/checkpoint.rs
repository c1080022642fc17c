//! Checkpoints of the model alone: safetensors with PyTorch-style dotted names.
//!
//! Names are the module field paths joined by `.` (Vec index = `.i.`), e.g.
//! `backbone.h.0.attn.c_attn.weight`, `perceiver_mae.layers.2.ff.fc1.weight`,
//! `glmm.gmm.amu.linear.bias`. Saved in PyTorch convention (burn-store's
//! `BurnToPyTorchAdapter`): Linear weights `[out, in]` (nn.Linear; transpose for HF GPT-2
//! `Conv1D`), LayerNorm `weight`/`bias`. The method's name and config (JSON) are stored in the
//! metadata under `exo2egopose.method` and `exo2egopose.config`. Any [`Method`] is saved the same
//! way (a parameterless baseline writes a file with no tensors). docs/model.md lists every name
//! of Exo2EgoPose for the `paper` preset.

use std::path::Path;

use burn::module::Module;
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};

use crate::error::ModelError;
use crate::{Method, MethodConfig};

/// Metadata key holding the model config (JSON).
pub const CONFIG_KEY: &str = "exo2egopose.config";
/// Metadata key holding the method name.
pub const METHOD_KEY: &str = "exo2egopose.method";

fn ck_err(path: &Path, message: impl std::fmt::Display) -> ModelError {
    ModelError::Checkpoint { path: path.display().to_string(), message: message.to_string() }
}

/// Writes the model's weights (overwriting `path`; write to a temporary name and rename for
/// atomicity, as the trainer does). The file is canonical: the same weights and config give the
/// same bytes ([`canonicalise_header`]).
pub fn save<M: Method>(model: &M, path: &Path) -> Result<(), ModelError> {
    let cfg = serde_json::to_string(model.config()).map_err(|e| ck_err(path, e))?;
    let mut store = SafetensorsStore::from_file(path)
        .with_to_adapter(BurnToPyTorchAdapter)
        .metadata(METHOD_KEY, <M::Config as MethodConfig>::NAME)
        .metadata(CONFIG_KEY, cfg)
        .overwrite(true);
    model.save_into(&mut store).map_err(|e| ck_err(path, e))?;
    canonicalise_header(path)
}

/// Rewrites the safetensors file at `path` with its header canonical
/// ([`util::fsio::canonical_safetensors`]: keys sorted, so the same weights and config give
/// the same bytes).
pub fn canonicalise_header(path: &Path) -> Result<(), ModelError> {
    let bytes = std::fs::read(path).map_err(|e| ck_err(path, e))?;
    let out = util::fsio::canonical_safetensors(&bytes)
        .map_err(|m| ck_err(path, format!("not a safetensors file: {m}")))?;
    if out == bytes {
        return Ok(());
    }
    std::fs::write(path, out).map_err(|e| ck_err(path, e))
}

/// Loads weights into `model` (built from the same config). Every tensor of the model must be
/// in the file and every tensor of the file must belong to the model.
pub fn load<M: Method>(model: M, path: &Path) -> Result<M, ModelError> {
    let mut model = model;
    let mut store = SafetensorsStore::from_file(path).with_from_adapter(PyTorchToBurnAdapter);
    let res = model.load_from(&mut store).map_err(|e| ck_err(path, e))?;
    if !res.missing.is_empty() || !res.unused.is_empty() || !res.errors.is_empty() {
        let missing: Vec<&str> = res.missing.iter().map(|(p, _)| p.as_str()).collect();
        return Err(ck_err(
            path,
            format!(
                "does not match the model: missing {missing:?}, unexpected {:?}, errors {:?}",
                res.unused, res.errors
            ),
        ));
    }
    Ok(model)
}

/// Tensor names and shapes as written by [`save`] (PyTorch convention), in module order.
pub fn tensor_names<M: Module>(model: &M) -> Vec<(String, Vec<usize>)> {
    model
        .collect(None, Some(Box::new(BurnToPyTorchAdapter)), true)
        .into_iter()
        .map(|t| (t.name.clone(), t.shape.to_vec()))
        .collect()
}

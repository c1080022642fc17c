//! Frozen-encoder features of robot frames (docs/robot.md "The student"): the MAE tokens of both
//! cameras, the DINOv2 tokens of the static camera (what an Exo2EgoPose teacher reads as its ego
//! frame), the static camera's pixels as frame-prediction targets, and CLIP text embeddings of the
//! instructions. Training encodes every frame its windows touch once ([`SplitFeatures`], held in
//! memory as f16); a served policy encodes each new frame as it arrives ([`FrameEncoder`]).

use std::collections::HashMap;
use std::path::PathBuf;

use encoders::{EncoderSet, EncoderSettings, Preset, RgbView};
use half::f16;
use serde::{Deserialize, Serialize};

use crate::calvin::{Image, Lookup, Split, WindowConfig};
use crate::policy::ARM_DIM;

/// Which frozen encoders a policy reads frames and instructions through (`[model.encoders]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncodersConfig {
    /// `tiny` or `paper` sizes.
    pub preset: String,
    /// MAE checkpoint; empty = the committed tiny MAE (preset `tiny`).
    pub mae: String,
    /// DINOv2 checkpoint (the teacher's second stream); empty = the committed tiny DINOv2.
    pub dinov2: String,
    /// CLIP checkpoint; empty = the committed tiny CLIP text tower.
    pub clip: String,
}

impl EncodersConfig {
    /// The committed tiny encoders (what `demo` and the tables extract with by default).
    pub fn tiny() -> Self {
        EncodersConfig {
            preset: "tiny".into(),
            mae: String::new(),
            dinov2: String::new(),
            clip: String::new(),
        }
    }

    /// The encoder settings: empty paths of the `tiny` preset are the committed checkpoints.
    pub fn settings(&self) -> Result<EncoderSettings, String> {
        let preset: Preset = self.preset.parse().map_err(|e| format!("model.encoders.preset: {e}"))?;
        let path = |s: &str| (!s.is_empty()).then(|| PathBuf::from(s));
        let (mut mae, mut dinov2, mut clip) = (path(&self.mae), path(&self.dinov2), path(&self.clip));
        if preset == Preset::Tiny {
            let ck = encoders::pretrain::committed_tiny_checkpoints().map_err(|e| e.to_string())?;
            mae = mae.or(Some(ck.mae));
            dinov2 = dinov2.or(Some(ck.dinov2));
            clip = clip.or(Some(ck.clip_text));
        } else if mae.is_none() || dinov2.is_none() || clip.is_none() {
            return Err(
                "model.encoders: the `paper` preset needs the mae, dinov2 and clip checkpoints".into()
            );
        }
        Ok(EncoderSettings { preset, mae, dinov2, clip, seed: 0, dinov2_input: None })
    }
}

/// Token sizes of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TokenDims {
    /// MAE tokens per frame (CLS first).
    pub mae_tokens: usize,
    /// DINOv2 tokens per frame (CLS first).
    pub dino_tokens: usize,
    /// Width of every visual token.
    pub vision_dim: usize,
    /// Width of a text embedding.
    pub text_dim: usize,
}

/// The loaded encoders.
pub struct FrameEncoder {
    /// The encoders.
    pub set: EncoderSet,
    /// Their sizes.
    pub dims: TokenDims,
}

impl std::fmt::Debug for FrameEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameEncoder").field("dims", &self.dims).finish()
    }
}

/// The features of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTokens {
    /// Static camera MAE tokens, `[mae_tokens, vision_dim]` flattened.
    pub static_mae: Vec<f32>,
    /// Gripper camera MAE tokens.
    pub gripper_mae: Vec<f32>,
    /// Static camera DINOv2 tokens (with a teacher), `[dino_tokens, vision_dim]` flattened.
    pub static_dino: Option<Vec<f32>>,
}

fn view(im: &Image) -> RgbView<'_> {
    RgbView { width: im.width, height: im.height, data: &im.data }
}

impl FrameEncoder {
    /// Loads the encoders of `cfg` on the CPU.
    pub fn load(cfg: &EncodersConfig) -> Result<Self, String> {
        let settings = cfg.settings()?;
        let set =
            settings.load(&burn::tensor::Device::flex()).map_err(|e| format!("loading the encoders: {e}"))?;
        let spec =
            set.cache_spec(encoders::cache::DatasetId { name: "robot".into(), fingerprint: String::new() });
        let dims = TokenDims {
            mae_tokens: spec.mae.tokens,
            dino_tokens: spec.dinov2.tokens,
            vision_dim: spec.mae.dim,
            text_dim: spec.clip.dim,
        };
        if spec.dinov2.dim != dims.vision_dim {
            return Err(format!("MAE width {} and DINOv2 width {} differ", spec.mae.dim, spec.dinov2.dim));
        }
        Ok(FrameEncoder { set, dims })
    }

    /// The tokens of `(static, gripper)` image pairs; DINOv2 of the static camera with `dino`.
    pub fn encode(&self, frames: &[(&Image, &Image)], dino: bool) -> Result<Vec<FrameTokens>, String> {
        let e = |err: encoders::EncoderError| err.to_string();
        let statics: Vec<RgbView<'_>> = frames.iter().map(|(s, _)| view(s)).collect();
        let grippers: Vec<RgbView<'_>> = frames.iter().map(|(_, g)| view(g)).collect();
        let s = self.set.mae_tokens(&statics).map_err(e)?;
        let g = self.set.mae_tokens(&grippers).map_err(e)?;
        let d = if dino { Some(self.set.dinov2_tokens(&statics).map_err(e)?) } else { None };
        let per = self.dims.mae_tokens * self.dims.vision_dim;
        let per_d = self.dims.dino_tokens * self.dims.vision_dim;
        Ok((0..frames.len())
            .map(|i| FrameTokens {
                static_mae: s[i * per..(i + 1) * per].to_vec(),
                gripper_mae: g[i * per..(i + 1) * per].to_vec(),
                static_dino: d.as_ref().map(|d| d[i * per_d..(i + 1) * per_d].to_vec()),
            })
            .collect())
    }

    /// L2-normalised CLIP text embeddings, `[n, text_dim]` flattened.
    pub fn texts(&self, texts: &[&str]) -> Result<Vec<f32>, String> {
        Ok(self.set.texts(texts).map_err(|e| e.to_string())?.0)
    }
}

/// The static camera's pixels resized (nearest) to `side` × `side` and cut into `grid²` patches
/// of `p·p·3` values in 0..1, patch (row, col) row-major, then (row, col, channel) inside a patch
/// (MAE's order, as the hand benchmark's ego patches).
pub fn patches(im: &Image, grid: usize, p: usize) -> Vec<f32> {
    let side = grid * p;
    let mut out = vec![0f32; side * side * 3];
    let mut o = 0;
    for pr in 0..grid {
        for pc in 0..grid {
            for r in 0..p {
                for c in 0..p {
                    let y = ((pr * p + r) * im.height) / side;
                    let x = ((pc * p + c) * im.width) / side;
                    let src = (y * im.width + x) * 3;
                    for ch in 0..3 {
                        out[o] = f32::from(im.data[src + ch]) / 255.0;
                        o += 1;
                    }
                }
            }
        }
    }
    out
}

/// What a policy needs of one frame besides its tokens.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameState {
    /// `robot_obs[:6]`.
    pub arm: [f32; ARM_DIM],
    /// `robot_obs[14]`, the gripper action (+1 open, −1 closed).
    pub gripper: f32,
    /// `rel_actions`.
    pub rel_action: [f32; crate::calvin::ACTION_DIM],
}

/// The robot state of a frame: CALVIN's `robot_obs` has 15 values (TCP position, Euler angles,
/// gripper width, 7 joints, gripper action).
pub fn frame_state(
    robot_obs: &[f32],
    rel_action: [f32; crate::calvin::ACTION_DIM],
) -> Result<FrameState, String> {
    if robot_obs.len() < 15 {
        return Err(format!("robot_obs has {} values, CALVIN's layout has 15", robot_obs.len()));
    }
    let mut arm = [0f32; ARM_DIM];
    arm.copy_from_slice(&robot_obs[..ARM_DIM]);
    Ok(FrameState { arm, gripper: robot_obs[14], rel_action })
}

/// Every frame a split's windows touch, encoded once, and each annotation's text embedding.
#[derive(Debug)]
pub struct SplitFeatures {
    /// Frame id → row.
    pub rows: HashMap<usize, usize>,
    /// Per row: static MAE tokens (f16).
    pub static_mae: Vec<f16>,
    /// Per row: gripper MAE tokens.
    pub gripper_mae: Vec<f16>,
    /// Per row: static DINOv2 tokens (with a teacher).
    pub static_dino: Option<Vec<f16>>,
    /// Per row: the static frame-prediction patches (f16, 0..1).
    pub static_patches: Vec<f16>,
    /// Per row: the state and action.
    pub states: Vec<FrameState>,
    /// Per annotation: its CLIP text embedding.
    pub texts: Vec<Vec<f32>>,
    /// Sizes.
    pub dims: TokenDims,
    /// Values per frame of `static_patches`.
    pub patch_len: usize,
}

impl SplitFeatures {
    /// Encodes the frames of every window of `lookup` (starts to start + max_window) and the
    /// split's annotations, `batch` frames per forward pass; `progress(done, total)` after each.
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        split: &Split,
        lookup: &Lookup,
        cfg: &WindowConfig,
        enc: &FrameEncoder,
        dino: bool,
        grid: usize,
        patch: usize,
        batch: usize,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Self, String> {
        let mut ids: Vec<usize> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for &start in &lookup.episode {
            for id in start..start + cfg.max_window {
                let inside = split.recordings.iter().any(|&(s, e)| (s..=e).contains(&id));
                if inside && seen.insert(id) {
                    ids.push(id);
                }
            }
        }
        ids.sort_unstable();
        let d = enc.dims;
        let patch_len = grid * grid * patch * patch * 3;
        let mut out = SplitFeatures {
            rows: HashMap::new(),
            static_mae: Vec::with_capacity(ids.len() * d.mae_tokens * d.vision_dim),
            gripper_mae: Vec::with_capacity(ids.len() * d.mae_tokens * d.vision_dim),
            static_dino: dino.then(Vec::new),
            static_patches: Vec::with_capacity(ids.len() * patch_len),
            states: Vec::with_capacity(ids.len()),
            texts: Vec::new(),
            dims: d,
            patch_len,
        };
        let half = |v: &[f32]| v.iter().map(|&x| f16::from_f32(x)).collect::<Vec<_>>();
        for chunk in ids.chunks(batch.max(1)) {
            let frames = chunk.iter().map(|&id| split.read_frame(id)).collect::<Result<Vec<_>, _>>();
            let frames = frames.map_err(|e| e.to_string())?;
            let pairs: Vec<(&Image, &Image)> =
                frames.iter().map(|f| (&f.rgb_static, &f.rgb_gripper)).collect();
            let toks = enc.encode(&pairs, dino)?;
            for ((&id, f), t) in chunk.iter().zip(&frames).zip(toks) {
                let state = frame_state(&f.robot_obs, f.rel_actions)
                    .map_err(|m| format!("{}: {m}", split.frame_path(id).display()))?;
                out.rows.insert(id, out.states.len());
                out.states.push(state);
                out.static_mae.extend(half(&t.static_mae));
                out.gripper_mae.extend(half(&t.gripper_mae));
                if let (Some(all), Some(v)) = (out.static_dino.as_mut(), t.static_dino) {
                    all.extend(half(&v));
                }
                out.static_patches.extend(half(&patches(&f.rgb_static, grid, patch)));
            }
            progress(out.states.len(), ids.len());
        }
        let texts: Vec<&str> = split.lang.iter().map(|a| a.text.as_str()).collect();
        let flat = if texts.is_empty() { Vec::new() } else { enc.texts(&texts)? };
        out.texts = flat.chunks(d.text_dim).map(<[f32]>::to_vec).collect();
        Ok(out)
    }

    /// Frames encoded.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether no frame is encoded.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

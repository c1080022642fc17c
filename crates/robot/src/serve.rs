//! A trained policy served to a simulator harness (`exo2egopose robot serve`, docs/robot.md):
//! each `step` is encoded by the run's frozen encoders, appended to the history of the current
//! subtask (the last `seq_len` frames, right-padded as GR-1's evaluation pads them), and the
//! action at the newest frame is returned.

use std::collections::VecDeque;
use std::path::Path;

use burn::tensor::Device;
use train::trainer::Which;

use crate::calvin::{ACTION_DIM, Image};
use crate::features::{FrameEncoder, FrameState, FrameTokens, frame_state};
use crate::policy::{Gr1Policy, action_at};
use crate::protocol::{Observation, Policy};
use crate::train::{RobotExperiment, RobotTrainError, history_inputs, load_policy};

/// Camera names the policy reads (CALVIN's keys).
pub const STATIC_CAMERA: &str = "rgb_static";
/// The gripper camera.
pub const GRIPPER_CAMERA: &str = "rgb_gripper";

/// A loaded policy with its encoders and the current subtask's history.
pub struct ServedPolicy {
    /// The run's config.
    pub cfg: RobotExperiment,
    /// The policy.
    pub model: Gr1Policy,
    /// The encoders.
    pub encoder: FrameEncoder,
    /// The checkpoint's step.
    pub step: usize,
    name: String,
    text: Vec<f32>,
    history: VecDeque<(FrameTokens, FrameState)>,
}

impl ServedPolicy {
    /// Loads `which` checkpoint of the run at `run`.
    pub fn load(run: &Path, which: Which) -> Result<Self, RobotTrainError> {
        let (cfg, model, step) = load_policy(run, which)?;
        let encoder = FrameEncoder::load(&cfg.model.encoders).map_err(RobotTrainError::Data)?;
        let name = format!("{} ({}, step {step})", crate::train::METHOD, run.display());
        Ok(ServedPolicy { cfg, model, encoder, step, name, text: Vec::new(), history: VecDeque::new() })
    }
}

fn image(obs: &Observation, name: &str) -> Result<Image, String> {
    let (h, w, data) = obs
        .images
        .get(name)
        .ok_or_else(|| format!("the policy reads camera `{name}`, which the step does not carry"))?;
    Ok(Image { height: *h, width: *w, channels: 3, data: data.clone() })
}

impl Policy for ServedPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self, instruction: &str, _task: &str) -> Result<(), String> {
        self.text = self.encoder.texts(&[instruction])?;
        self.history.clear();
        Ok(())
    }

    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, String> {
        if self.text.is_empty() {
            return Err("`step` before the first `reset`".into());
        }
        let (s, g) = (image(obs, STATIC_CAMERA)?, image(obs, GRIPPER_CAMERA)?);
        let tokens = self.encoder.encode(&[(&s, &g)], false)?.remove(0);
        let state = frame_state(&obs.robot_obs, [0.0; ACTION_DIM])?;
        let l = self.cfg.model.policy.backbone.seq_len;
        if self.history.len() == l {
            self.history.pop_front();
        }
        self.history.push_back((tokens, state));
        let frames: Vec<(FrameTokens, FrameState)> = self.history.iter().cloned().collect();
        let x = history_inputs(&frames, &self.text, &self.cfg.model, self.encoder.dims, &Device::flex());
        let out = self.model.forward(&x, false).map_err(|e| e.to_string())?;
        Ok(action_at(&out, frames.len() - 1).map_err(|e| e.to_string())?.to_vec())
    }
}

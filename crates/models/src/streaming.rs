//! Streaming forecasts (docs/performance.md §Streaming): one new frame at a time, the same result
//! as the full-window forward at that frame's evaluation sample, with less work per frame.
//!
//! An evaluation sample at frame t sees the window of the last min(t + 1, L) frames, left-aligned
//! (frame t at position min(t, L − 1)). What [`Stream`] keeps and recomputes follows from the
//! model, not from a choice:
//! - **the language and visual tokens** of a frame ([`Exo2EgoPose::frame_tokens`]: perceivers and
//!   projections over its features) depend on that frame alone: computed once per frame, kept
//!   for the window;
//! - **the pose-state token** of a window position reads the causal window of the last
//!   `pose_window` states, left-padded with the model window's first state: computed once for a
//!   new frame; while the window grows its first state stays, so every kept token stays valid;
//!   once it slides, a frame at a position of `pose_window − 1` or more reads the same real
//!   states at its new position as at its old one, so only the first `pose_window − 1`
//!   positions, whose padding is a new first state, run again;
//! - **observation keys/values**: while the window grows (t < L), earlier frames keep their
//!   positions, so their per-layer keys/values are kept and only the new timestep's tokens run
//!   through the transformer ([`Transformer::observe_step`](crate::transformer::Transformer::observe_step)).
//!   Once the window is full it slides: every kept frame moves one position and takes another
//!   learned timestep embedding (GR-1's e_t is per window position), which changes every key and
//!   value of every layer, so the window's observation tokens are run again (from the kept
//!   tokens);
//! - **queries** run for the newest timestep only (the full forward decodes them at all L), and
//!   the heads (GLMM, pose head) for those queries only.
//!
//! With relative positions (`positions = "relative"`) a frame's observation tokens attend within
//! their own timestep and carry no timestep embedding, and its pose token reads its own state
//! (`pose_window = 1`): each frame's per-layer keys and values are computed once, when it
//! arrives, and kept until it leaves the window; a slide recomputes nothing
//! ([`StepKind::Slide`] then only drops the oldest frame).

use std::collections::VecDeque;

use burn::tensor::{Device, Tensor, TensorData};

use crate::anchor::LastValid;
use crate::error::ModelError;
use crate::{Exo2EgoPose, ForecastOutput, Inputs, JOINTS};

/// The streaming state of one sequence.
#[derive(Debug)]
pub struct Stream<'m> {
    model: &'m Exo2EgoPose,
    /// Language and visual tokens of the window's frames, each `[1, 1, 1, C]` and `[1, 1, 2N+2, C]`.
    frames: VecDeque<(Tensor<4>, Tensor<4>)>,
    /// Poses (metres, own ego camera) and validity (0/1) of the window's frames, on the host.
    poses: VecDeque<([f32; JOINTS * 3], [f32; JOINTS])>,
    /// Pose-state tokens of the window's frames at their present positions, each `[1, 1, 1, C]`.
    pose_tokens: VecDeque<Tensor<4>>,
    /// Per-layer observation keys/values of the window while it has not slid yet.
    kv: Vec<(Tensor<4>, Tensor<4>)>,
    /// Relative positions: per frame of the window, its per-layer keys/values `[1, heads, obs,
    /// head_dim]`.
    frame_kv: VecDeque<Vec<(Tensor<4>, Tensor<4>)>>,
    /// Whether `kv` holds the window (false once it slid).
    growing: bool,
    device: Device,
}

/// Which path a [`Stream::push`] took (for latency reports).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// The window grew: only the new timestep's tokens ran through the transformer.
    Grow,
    /// The window slid: its observation tokens ran again.
    Slide,
}

impl<'m> Stream<'m> {
    /// A new stream for `model` (inference: call it on a model without autodiff, or dropout
    /// applies as in training).
    pub fn new(model: &'m Exo2EgoPose, device: &Device) -> Self {
        Stream {
            model,
            frames: VecDeque::new(),
            poses: VecDeque::new(),
            pose_tokens: VecDeque::new(),
            kv: Vec::new(),
            frame_kv: VecDeque::new(),
            growing: true,
            device: device.clone(),
        }
    }

    /// Frames in the window now.
    pub fn window_len(&self) -> usize {
        self.frames.len()
    }

    /// Forgets every frame (a new sequence).
    pub fn reset(&mut self) {
        self.frames.clear();
        self.poses.clear();
        self.pose_tokens.clear();
        self.kv.clear();
        self.frame_kv.clear();
        self.growing = true;
    }

    /// Takes the next frame and returns the forecast from it: the rows of the full-window
    /// forward at this frame's window position.
    ///
    /// # Shapes
    /// - frame: [`Inputs`] of batch 1 and time 1 (the frame's text embedding, MAE and DINOv2
    ///   tokens, pose and validity; `step_mask` 1)
    /// - output: `pose` `[1, 1, horizon, 42, 3]`, `validity_logits` `[1, 1, horizon, 42]`
    pub fn push(&mut self, frame: &Inputs) -> Result<(ForecastOutput, StepKind), ModelError> {
        let m = self.model;
        let cfg = m.config();
        let (l, c) = (cfg.seq_len, cfg.hidden);
        let [b, t, _] = frame.text.dims();
        if b != 1 || t != 1 {
            return Err(ModelError::Shape {
                name: "text",
                got: frame.text.dims().to_vec(),
                expected: vec![1, 1, cfg.text_dim],
            });
        }
        let pose = host(frame.pose.clone().reshape([JOINTS * 3]))?;
        let valid = host(frame.pose_valid.clone().reshape([JOINTS]))?;
        let relative = m.backbone.rel_bias.is_some();
        if self.frames.len() == l {
            self.frames.pop_front();
            self.poses.pop_front();
            self.pose_tokens.pop_front();
            self.frame_kv.pop_front();
            self.growing = false;
            self.kv.clear();
        }
        self.frames.push_back(m.frame_tokens(frame));
        self.poses.push_back((
            pose.try_into().map_err(|_| ModelError::Tensor("pose of 126 values".into()))?,
            valid.try_into().map_err(|_| ModelError::Tensor("validity of 42 values".into()))?,
        ));
        let h = self.frames.len();
        let flat_pose: Vec<f32> = self.poses.iter().flat_map(|(p, _)| p.iter().copied()).collect();
        let flat_valid: Vec<f32> = self.poses.iter().flat_map(|(_, v)| v.iter().copied()).collect();
        let pose_t =
            Tensor::<4>::from_data(TensorData::new(flat_pose.clone(), [1, h, JOINTS, 3]), &self.device);
        let valid_t =
            Tensor::<3>::from_data(TensorData::new(flat_valid.clone(), [1, h, JOINTS]), &self.device);
        // The new frame's pose token and, once the window slid, those of the positions whose
        // causal window reads the (new) first state as padding.
        let padded = if self.growing || relative { 0 } else { (m.pose_encoder.pose_window - 1).min(h - 1) };
        let steps: Vec<usize> = (0..padded).chain([h - 1]).collect();
        let fresh = m.pose_tokens_at(pose_t, valid_t, &steps); // [1, steps, 1, C]
        for (i, &p) in steps.iter().enumerate() {
            let token = fresh.clone().narrow(1, i, 1);
            if p == h - 1 {
                self.pose_tokens.push_back(token);
            } else {
                self.pose_tokens[p] = token;
            }
        }
        let no = cfg.obs_tokens();
        let kind = if relative {
            // The new frame's keys and values, from its own tokens only; the kept frames' stay.
            let obs = self.newest_obs()?;
            self.frame_kv.push_back(m.backbone.observe_frames(obs.reshape([1, no, c])));
            self.kv = (0..cfg.layers)
                .map(|i| {
                    let (k, v): (Vec<_>, Vec<_>) = self.frame_kv.iter().map(|f| f[i].clone()).unzip();
                    (Tensor::cat(k, 2), Tensor::cat(v, 2))
                })
                .collect();
            if self.growing { StepKind::Grow } else { StepKind::Slide }
        } else if self.growing {
            let obs = m.with_timestep(self.newest_obs()?, h - 1);
            m.backbone.observe_step(obs.reshape([1, no, c]), &mut self.kv);
            StepKind::Grow
        } else {
            let (text, visual): (Vec<_>, Vec<_>) = self.frames.iter().cloned().unzip();
            let pose = Tensor::cat(self.pose_tokens.iter().cloned().collect(), 1);
            let obs =
                m.with_timestep(Exo2EgoPose::assemble(Tensor::cat(text, 1), pose, Tensor::cat(visual, 1)), 0);
            let mask = Tensor::<2>::ones([1, h], &self.device);
            self.kv = m.backbone.observe(obs, &mask).kv;
            StepKind::Slide
        };
        let q = m.without_ego_queries(m.query_tokens());
        let nq = q.dims()[0];
        let q = m.backbone.read_latest(q.reshape([1, nq, c]), &self.kv, no).reshape([1, 1, nq, c]);
        let anchor =
            m.anchor_of(&LastValid::from_host(&flat_pose, &flat_valid, 1, h), &self.device).narrow(h - 1, 1);
        Ok((m.heads(q, false, anchor), kind))
    }
}

impl Stream<'_> {
    /// The newest frame's observation tokens, without the timestep embedding (`[1, 1, obs, C]`).
    fn newest_obs(&self) -> Result<Tensor<4>, ModelError> {
        let no_frame = || ModelError::Tensor("no frame".into());
        let (text, visual) = self.frames.back().cloned().ok_or_else(no_frame)?;
        let pose = self.pose_tokens.back().cloned().ok_or_else(no_frame)?;
        Ok(Exo2EgoPose::assemble(text, pose, visual))
    }
}

fn host(t: Tensor<1>) -> Result<Vec<f32>, ModelError> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| ModelError::Tensor(format!("{e:?}")))
}

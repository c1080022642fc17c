//! The shared GR-1-style backbone (§3.2–3.3, eq. 9; docs/design.md §4) that Exo2EgoPose and
//! every comparison method build on: multimodal tokenisation (eqs. 5–8: the language token, the
//! pose-state token of E_P, the perceiver-resampled MAE and DINOv2 tokens, the timestep
//! embedding), the query embeddings (q_p, q_v, q_f, q_e), the transformer 𝒯 over them
//! ([`crate::transformer`]) and the heads on the decoded queries (DERM's projections, GLMM, the
//! pose head, the ego decoder). The parameters are fields of [`Exo2EgoPose`] (their names are
//! the checkpoint's); a baseline embeds an `Exo2EgoPose` built without Exo parts and changes its
//! tokens through [`Exo2EgoPose::with_obs_token`], [`Exo2EgoPose::with_pose_query_bias`] or the
//! `refine` step of [`Exo2EgoPose::run_tokens`].

use burn::nn::Linear;
use burn::tensor::Tensor;
use nn::l2_normalise;

use crate::anchor::Anchors;
use crate::error::{ModelError, check_shape};
use crate::exo2egopose::{Exo2EgoPose, ExoInputWindow, ExoScale};
use crate::perceiver::Perceiver;
use crate::{AuxOutput, ForecastOutput, Inputs, JOINTS};

/// The decoded queries of [`Exo2EgoPose::split_queries`].
#[derive(Debug, Clone)]
pub struct Decoded {
    /// Pose queries `[batch, time, T̄, C]`.
    pub pose: Tensor<4>,
    /// q'_v `[batch, time, 1, C]` (VER).
    pub video_query: Option<Tensor<4>>,
    /// q'_f `[batch, time, T̄, C]` (CFER).
    pub frames: Option<Tensor<4>>,
    /// Ego frame queries `[batch, time, N + 1, C]`.
    pub ego: Option<Tensor<4>>,
}

impl Exo2EgoPose {
    /// Checks every input shape against the config.
    pub fn check_inputs(&self, x: &Inputs) -> Result<usize, ModelError> {
        let cfg = self.config();
        let b = x.text.dims()[0];
        let (l, cv) = (cfg.seq_len, cfg.vision_dim);
        check_shape("text", &x.text, [b, l, cfg.text_dim])?;
        check_shape("mae", &x.mae, [b, l, 1 + cfg.mae_patches, cv])?;
        check_shape("dino", &x.dino, [b, l, 1 + cfg.dino_patches, cv])?;
        check_shape("pose", &x.pose, [b, l, JOINTS, 3])?;
        check_shape("pose_valid", &x.pose_valid, [b, l, JOINTS])?;
        check_shape("step_mask", &x.step_mask, [b, l])?;
        Ok(b)
    }

    /// Tokenisation (§3.2): observation tokens (with timestep embedding) and query embeddings.
    ///
    /// # Shapes
    /// - output: (`[batch, time, obs=2N+4, C]`, `[batch, time, queries, C]`)
    pub fn tokens(&self, x: &Inputs) -> Result<(Tensor<4>, Tensor<4>), ModelError> {
        let b = self.check_inputs(x)?;
        let cfg = self.config();
        let (l, c) = (cfg.seq_len, cfg.hidden);
        let (text, visual) = self.frame_tokens(x);
        let pose = self.pose_tokens(x.pose.clone(), x.pose_valid.clone());
        let obs = self.with_timestep(Self::assemble(text, pose, visual), 0);
        let q = self.query_tokens();
        let nq = q.dims()[0];
        let q = q.reshape([1, 1, nq, c]).expand([b, l, nq, c]);
        Ok((obs, self.with_privileged_exo(q, x)?))
    }

    /// Adds the timestep embedding e_t of window positions `from..from + time` to observation
    /// tokens (`positions = "absolute"`, GR-1's); the identity with relative positions, where
    /// time order enters through the backbone's attention bias instead.
    ///
    /// # Shapes
    /// - obs: `[batch, time, tokens, C]` → same
    pub fn with_timestep(&self, obs: Tensor<4>, from: usize) -> Tensor<4> {
        match &self.timestep_embed {
            Some(e) => {
                let [_, l, _, c] = obs.dims();
                obs + e.val().narrow(0, from, l).reshape([1, l, 1, c])
            }
            None => obs,
        }
    }

    /// The Exo upper bound (`exo_input`): adds `W_v·v_exo` (masked) to every pose query and
    /// `W_f·f_exo[k]` (masked) to pose query k; the identity for every other model.
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]` → same
    pub fn with_privileged_exo(&self, q: Tensor<4>, x: &Inputs) -> Result<Tensor<4>, ModelError> {
        let (Some(wv), Some(wf)) = (&self.exo_input_video, &self.exo_input_frames) else { return Ok(q) };
        let p = x.privileged.as_ref().ok_or(ModelError::MissingInput("privileged (Exo targets)"))?;
        let [b, l, nq, c] = q.dims();
        let h = self.config.horizon;
        let e = self.config.exo_dim();
        check_shape("privileged.exo_video", &p.exo_video, [b, l, e])?;
        check_shape("privileged.exo_frames", &p.exo_frames, [b, l, h, e])?;
        let (video, video_mask, frames, frames_mask) = match self.config.exo_input_window {
            ExoInputWindow::Future => (
                p.exo_video.clone(),
                p.exo_video_mask.clone(),
                p.exo_frames.clone(),
                p.exo_frames_mask.clone(),
            ),
            ExoInputWindow::Observed => observed_exo(p, h),
        };
        let (video, frames) = match self.config.exo_input_scale {
            ExoScale::Standardised => (self.standardise_exo(video), self.standardise_exo(frames)),
            ExoScale::Raw => (video, frames),
        };
        let video = wv.forward(video) * video_mask.reshape([b, l, 1]);
        let frames = wf.forward(frames) * frames_mask.reshape([b, l, h, 1]);
        let bias = frames + video.reshape([b, l, 1, c]); // [b, l, h, C]
        let pose = q.clone().narrow(2, 0, h) + bias;
        Ok(if nq == h { pose } else { Tensor::cat(vec![pose, q.narrow(2, h, nq - h)], 2) })
    }

    /// The observation tokens of each timestep that depend on that timestep's inputs alone
    /// (language, and the MAE and DINOv2 latents and CLS tokens), without the timestep embedding;
    /// any number of timesteps (streaming caches them per frame).
    ///
    /// # Shapes
    /// - output: (text `[batch, time, 1, C]`, visual `[batch, time, 2N+2, C]`: MAE latents, MAE CLS,
    ///   DINOv2 CLS, DINOv2 latents)
    pub fn frame_tokens(&self, x: &Inputs) -> (Tensor<4>, Tensor<4>) {
        let cfg = self.config();
        let [b, l, _] = x.text.dims();
        let (c, cv, n) = (cfg.hidden, cfg.vision_dim, cfg.num_latents);
        // Language: L2-normalised as GR-1 (idempotent on CLIP's normalised output; zeros stay
        // zeros), the instruction active at each timestep.
        let text = self.text_proj.forward(l2_normalise(x.text.clone())).reshape([b, l, 1, c]);
        let visual = |feats: &Tensor<4>, p: usize, pr: &Perceiver, patch: &Linear, cls: &Linear| {
            let cls_tok = cls.forward(feats.clone().narrow(2, 0, 1)); // [b, l, 1, c]
            let patches = feats.clone().narrow(2, 1, p).reshape([b * l, p, cv]);
            let lat = patch.forward(pr.forward(patches)).reshape([b, l, n, c]);
            (lat, cls_tok)
        };
        let (mae_lat, mae_cls) =
            visual(&x.mae, cfg.mae_patches, &self.perceiver_mae, &self.mae_patch_proj, &self.mae_cls_proj);
        let (dino_lat, dino_cls) = visual(
            &x.dino,
            cfg.dino_patches,
            &self.perceiver_dino,
            &self.dino_patch_proj,
            &self.dino_cls_proj,
        );
        (text, Tensor::cat(vec![mae_lat, mae_cls, dino_cls, dino_lat], 2))
    }

    /// The pose-state token of each timestep: the pose encoder reads the states of a causal
    /// window inside the model's window (left-padded with its first state), so it depends on
    /// where the window starts.
    ///
    /// # Shapes
    /// - pose: `[batch, time, 42, 3]`, valid: `[batch, time, 42]` → `[batch, time, 1, C]`
    pub fn pose_tokens(&self, pose: Tensor<4>, valid: Tensor<3>) -> Tensor<4> {
        let l = pose.dims()[1];
        self.pose_tokens_at(pose, valid, &(0..l).collect::<Vec<_>>())
    }

    /// [`Exo2EgoPose::pose_tokens`] of the timesteps `steps` only (the same rows).
    ///
    /// # Shapes
    /// - pose: `[batch, time, 42, 3]`, valid: `[batch, time, 42]` → `[batch, steps.len(), 1, C]`
    pub fn pose_tokens_at(&self, pose: Tensor<4>, valid: Tensor<3>, steps: &[usize]) -> Tensor<4> {
        let b = pose.dims()[0];
        let tokens = self.pose_encoder.forward_steps(pose, valid, steps);
        self.pose_proj.forward(tokens).reshape([b, steps.len(), 1, self.config.hidden])
    }

    /// The observation tokens in their order (language, pose state, visual), without the timestep
    /// embedding.
    ///
    /// # Shapes
    /// - text `[batch, time, 1, C]`, pose `[batch, time, 1, C]`, visual `[batch, time, 2N+2, C]` →
    ///   `[batch, time, 2N+4, C]`
    pub fn assemble(text: Tensor<4>, pose: Tensor<4>, visual: Tensor<4>) -> Tensor<4> {
        Tensor::cat(vec![text, pose, visual], 2)
    }

    /// The query embeddings of one timestep: T̄ pose queries, then (as configured) the video
    /// query, T̄ frame queries and N + 1 ego queries.
    ///
    /// # Shapes
    /// - output: `[queries, C]`
    pub fn query_tokens(&self) -> Tensor<2> {
        let mut q = vec![self.pose_query.val() + self.pose_query_offsets.val()];
        for p in [&self.video_query, &self.frame_queries, &self.ego_queries].into_iter().flatten() {
            q.push(p.val());
        }
        Tensor::cat(q, 0)
    }

    /// Heads on the decoded queries: DERM projections, GLMM, pose head and (if `aux`) the ego
    /// decoder.
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]` (backbone output)
    pub fn heads(&self, q: Tensor<4>, aux: bool, anchor: Anchors) -> ForecastOutput {
        self.heads_with(q, aux, anchor, |f| f)
    }

    /// [`Exo2EgoPose::heads`] with `refine` applied to the pose-query features between GLMM and
    /// the pose head (AR-VRM's analogical-reasoning fusion; the identity for this model).
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]`; refine: `[batch, time, T̄, C]` → same
    pub fn heads_with(
        &self,
        q: Tensor<4>,
        aux: bool,
        anchor: Anchors,
        refine: impl FnOnce(Tensor<4>) -> Tensor<4>,
    ) -> ForecastOutput {
        let cfg = self.config();
        let [b, l, _, c] = q.dims();
        let h = cfg.horizon;
        let Decoded { pose: qp, video_query: qv, frames: qf, ego: qe } = self.split_queries(q);
        let (exo_video, exo_frames, guide) = self.guidance(qv, qf, b * l);
        let feats = refine(self.glmm.forward(qp.reshape([b * l, h, c]), &guide).reshape([b, l, h, c]));
        let (pose, validity_logits) = self.pose_head.forward(feats.clone());
        let pose = match anchor.pose.clone() {
            Some(a) => pose + a.unsqueeze_dim::<5>(2), // [b, l, h, 42, 3] + [b, l, 1, 42, 3]
            None => pose,
        };
        // Anchored validity: a_k·(2v_t − 1) + Δ_k.
        let validity_logits = match (&self.validity_copy, anchor.validity.clone()) {
            (Some(a), Some(v)) => {
                let sign = v.mul_scalar(2.0).sub_scalar(1.0).unsqueeze_dim::<4>(2); // [b, l, 1, 42]
                validity_logits + sign * a.val().reshape([1, 1, h, 1])
            }
            _ => validity_logits,
        };
        // Validity-history prior: + the fitted offset of each joint's history code.
        let validity_logits = match anchor.validity_prior.clone() {
            Some(p) => validity_logits + p,
            None => validity_logits,
        };
        // Projected validity: + g(forecast joint in its camera, the joint at t, v_t, k).
        let validity_logits = match (&self.validity_geometry, anchor.pose, anchor.validity) {
            (Some(g), Some(a), Some(v)) => validity_logits + g.forward(pose.clone(), a, v),
            _ => validity_logits,
        };
        let ego_frames = match (&self.ego_decoder, qe, aux) {
            (Some(dec), Some(e), true) if l > cfg.ego_target_shift => {
                let lt = l - cfg.ego_target_shift;
                let ne = e.dims()[2];
                let out = dec.forward(e.narrow(1, 0, lt).reshape([b * lt, ne, c]));
                let [_, p, v] = out.dims();
                Some(out.reshape([b, lt, p, v]))
            }
            _ => None,
        };
        ForecastOutput {
            pose,
            validity_logits,
            aux: AuxOutput {
                exo_video: exo_video.map(|v| v.reshape([b, l, cfg.exo_dim()])),
                exo_frames,
                ego_frames,
                pose_features: aux.then_some(feats),
                plan_kl: None,
            },
        }
    }

    /// The decoded queries by kind.
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]` (backbone output)
    pub fn split_queries(&self, q: Tensor<4>) -> Decoded {
        let cfg = self.config();
        let h = cfg.horizon;
        let nq = q.dims()[2];
        let mut at = 0;
        let mut take = |k: usize| {
            let t = q.clone().narrow(2, at, k);
            at += k;
            t
        };
        let pose = take(h);
        let video_query = self.video_query.as_ref().map(|_| take(1));
        let frames = self.frame_queries.as_ref().map(|_| take(h));
        // Absent after `without_ego_queries`.
        let ego = self
            .ego_queries
            .as_ref()
            .filter(|_| nq > self.non_ego_queries())
            .map(|_| take(cfg.ego_queries()));
        Decoded { pose, video_query, frames, ego }
    }

    /// Queries per timestep before the ego queries (pose, video, frame queries).
    fn non_ego_queries(&self) -> usize {
        let cfg = self.config();
        cfg.query_tokens() - cfg.ego_queries()
    }

    /// The query embeddings (`[.., queries, C]` along dim D − 2) without the ego queries, which
    /// only the ego decoder reads (the auxiliary output): inference decodes the rest alone.
    pub fn without_ego_queries<const D: usize>(&self, q: Tensor<D>) -> Tensor<D> {
        q.narrow(D - 2, 0, self.non_ego_queries())
    }

    /// Backbone and heads on given tokens (a method built on this model changes the tokens of
    /// [`Exo2EgoPose::tokens`] first; see [`Exo2EgoPose::with_obs_token`] and
    /// [`Exo2EgoPose::with_pose_query_bias`]).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]`, q: `[batch, time, queries, C]`
    pub fn run_tokens(
        &self,
        x: &Inputs,
        obs: Tensor<4>,
        q: Tensor<4>,
        aux: bool,
        refine: impl FnOnce(Tensor<4>) -> Tensor<4>,
    ) -> Result<ForecastOutput, ModelError> {
        // Without the auxiliary heads the ego queries feed nothing; queries do not attend to
        // one another, so leaving them out changes no other output.
        let q = if aux { q } else { self.without_ego_queries(q) };
        let q = self.backbone.forward(obs, q, &x.step_mask);
        Ok(self.heads_with(q, aux, self.anchor(x)?, refine))
    }

    /// Inserts one extra observation token per timestep right after the language token (with the
    /// timestep embedding, as every observation token).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]`, token: `[batch, time, C]` → `[batch, time, obs + 1, C]`
    pub fn with_obs_token(&self, obs: Tensor<4>, token: Tensor<3>) -> Tensor<4> {
        let [b, l, no, c] = obs.dims();
        let token = self.with_timestep(token.reshape([b, l, 1, c]), 0);
        Tensor::cat(vec![obs.clone().narrow(2, 0, 1), token, obs.narrow(2, 1, no - 1)], 2)
    }

    /// Adds `bias` of each timestep to that timestep's T̄ pose queries (a per-step conditioning
    /// only the queries read: no observation token, so no later timestep, sees it).
    ///
    /// # Shapes
    /// - q: `[batch, time, queries, C]`, bias: `[batch, time, C]` → same as q
    pub fn with_pose_query_bias(&self, q: Tensor<4>, bias: Tensor<3>) -> Tensor<4> {
        let [b, l, nq, c] = q.dims();
        let h = self.config.horizon;
        let pose = q.clone().narrow(2, 0, h) + bias.reshape([b, l, 1, c]);
        if nq == h { pose } else { Tensor::cat(vec![pose, q.narrow(2, h, nq - h)], 2) }
    }

    /// A per-timestep summary of the current observation: the mean of its pose-state, MAE CLS
    /// and DINOv2 CLS tokens (the "perceptual embedding" of MCIL / HULC).
    ///
    /// # Shapes
    /// - obs: `[batch, time, obs, C]` of [`Exo2EgoPose::tokens`] → `[batch, time, C]`
    pub fn observation_summary(&self, obs: &Tensor<4>) -> Tensor<3> {
        let [b, l, _, c] = obs.dims();
        let n = self.config.num_latents;
        let pick = |i: usize| obs.clone().narrow(2, i, 1);
        let sum = pick(1) + pick(2 + n) + pick(3 + n);
        sum.div_scalar(3.0).reshape([b, l, c])
    }

    /// Forward with the plain masked backbone (tests and debugging; same result as
    /// [`Forecaster::forward`](crate::Forecaster::forward)).
    pub fn forward_reference(&self, x: &Inputs, aux: bool) -> Result<ForecastOutput, ModelError> {
        let (obs, q) = self.tokens(x)?;
        let (_, q) = self.backbone.forward_reference(obs, q, &x.step_mask);
        Ok(self.heads(q, aux, self.anchor(x)?))
    }
}

/// The upper bound's `observed` input: for window position i and k = 0..T̄, the Exo frame i − k,
/// which is f_exo[0] (the frame after its position) of position i − k − 1, masked where that
/// position is before the window or its frame is missing; and as v_exo the masked mean of those
/// frames.
///
/// # Shapes
/// - output: (video `[batch, time, exo_dim]`, its mask `[batch, time]`, frames `[batch, time, T̄,
///   exo_dim]`, their mask `[batch, time, T̄]`)
fn observed_exo(p: &crate::Privileged, h: usize) -> (Tensor<3>, Tensor<2>, Tensor<4>, Tensor<3>) {
    let [b, l, _, e] = p.exo_frames.dims();
    let device = p.exo_frames.device();
    // The frame after each position, preceded by T̄ empty positions: entry h + j is frame j + 1.
    let next = p.exo_frames.clone().narrow(2, 0, 1).reshape([b, l, e]);
    let next_mask = p.exo_frames_mask.clone().narrow(2, 0, 1).reshape([b, l]);
    let next = Tensor::cat(vec![Tensor::zeros([b, h, e], &device), next], 1);
    let next_mask = Tensor::cat(vec![Tensor::zeros([b, h], &device), next_mask], 1);
    // Frame i − k = entry h + i − k − 1.
    let frames: Vec<Tensor<3>> = (0..h).map(|k| next.clone().narrow(1, h - k - 1, l)).collect();
    let masks: Vec<Tensor<2>> = (0..h).map(|k| next_mask.clone().narrow(1, h - k - 1, l)).collect();
    let frames = Tensor::stack::<4>(frames, 2);
    let mask = Tensor::stack::<3>(masks, 2);
    let count = mask.clone().sum_dim(2); // [b, l, 1]
    let video = (frames.clone() * mask.clone().reshape([b, l, h, 1])).sum_dim(2).reshape([b, l, e])
        / count.clone().clamp_min(1.0).reshape([b, l, 1]);
    let video_mask = count.reshape([b, l]).clamp_max(1.0);
    (video, video_mask, frames, mask)
}

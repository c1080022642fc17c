//! Training windows and evaluation samples (docs/design.md §3).
//!
//! A training sample is a **window of L consecutive timesteps** of one episode (GR-1 style). At
//! window position i the model sees positions 0..=i (through causal attention) and forecasts the
//! frames i+1..=i+T̄ of the episode; targets past the episode end are masked, and windows shorter
//! than L (at the episode end, or an episode shorter than L) are right-padded with a timestep mask
//! of 0.
//!
//! Evaluation (fixed, the same for every method): for every episode and every time t with at least
//! one observed frame and T̄ future frames inside the episode, the history is the last
//! min(t+1, L) frames and the forecast is scored over all T̄ future steps.

use hands::{NUM_JOINTS, Pose, Validity};

use crate::format::Episode;

/// Window length L and horizon T̄.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowSpec {
    /// Timesteps per window, L = T'max (the paper's 10).
    pub len: usize,
    /// Future steps forecast at each timestep, T̄ (the paper's 10).
    pub horizon: usize,
}

impl Default for WindowSpec {
    fn default() -> Self {
        WindowSpec { len: 10, horizon: 10 }
    }
}

/// A window of an episode: positions `start .. start + valid_len` are real frames, the rest of the
/// `len` positions are padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Index of the episode in the list the windows were made from.
    pub episode: usize,
    /// First frame.
    pub start: usize,
    /// Number of real (unpadded) positions, 1..=len.
    pub valid_len: usize,
    /// Frames in the episode (to mask targets past its end).
    pub num_frames: usize,
}

impl Window {
    /// The frame at window position `i`, or `None` for padding.
    pub fn frame(&self, i: usize) -> Option<usize> {
        (i < self.valid_len).then(|| self.start + i)
    }

    /// The target frame of position `i` at future step `k` (0-based: frame `start + i + 1 + k`),
    /// or `None` when position `i` is padding or the target is past the episode end.
    pub fn target(&self, i: usize, k: usize) -> Option<usize> {
        let f = self.frame(i)? + 1 + k;
        (f < self.num_frames).then_some(f)
    }
}

/// Every training window of `episodes`, in order: one per start frame that has at least one
/// target (`start <= num_frames - 2`); episodes with fewer than 2 frames give none.
pub fn training_windows(num_frames: &[usize], spec: WindowSpec) -> Vec<Window> {
    let mut out = Vec::new();
    for (e, &n) in num_frames.iter().enumerate() {
        for start in 0..n.saturating_sub(1) {
            out.push(Window { episode: e, start, valid_len: spec.len.min(n - start), num_frames: n });
        }
    }
    out
}

/// One evaluation sample: forecast from the history ending at frame `t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalSample {
    /// Index of the episode in the list the samples were made from.
    pub episode: usize,
    /// The last observed frame.
    pub t: usize,
}

impl EvalSample {
    /// The window the model runs on: the last min(t+1, L) frames, right-padded; the forecast is
    /// read at position [`EvalSample::position`].
    pub fn window(&self, num_frames: usize, spec: WindowSpec) -> Window {
        let h = (self.t + 1).min(spec.len);
        Window { episode: self.episode, start: self.t + 1 - h, valid_len: h, num_frames }
    }

    /// The window position of frame `t`.
    pub fn position(&self, spec: WindowSpec) -> usize {
        (self.t + 1).min(spec.len) - 1
    }
}

/// The fixed evaluation protocol: every (episode, t) with `t + horizon < num_frames`.
pub fn eval_samples(num_frames: &[usize], spec: WindowSpec) -> Vec<EvalSample> {
    let mut out = Vec::new();
    for (e, &n) in num_frames.iter().enumerate() {
        for t in 0..n.saturating_sub(spec.horizon) {
            out.push(EvalSample { episode: e, t });
        }
    }
    out
}

/// The pose arrays of one window: observations, timestep mask and targets with their masks.
/// Padded positions and masked targets hold zeros and `false` validity.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowPoses {
    /// Observed pose at each position, `[len]`, mm.
    pub obs: Vec<Pose>,
    /// Validity of each observed pose, `[len]`.
    pub obs_valid: Vec<Validity>,
    /// Timestep mask, `[len]`: true for real frames.
    pub step_mask: Vec<bool>,
    /// Target poses, `[len][horizon]`, mm.
    pub target: Vec<Vec<Pose>>,
    /// Target validity, `[len][horizon]`: the joint's GT validity, false where the target is
    /// masked (padding or past the episode end).
    pub target_valid: Vec<Vec<Validity>>,
}

/// Gathers the pose arrays of `window` from its episode.
pub fn window_poses(ep: &Episode, window: &Window, spec: WindowSpec) -> WindowPoses {
    let zero: Pose = [[0.0; 3]; NUM_JOINTS];
    let none: Validity = [false; NUM_JOINTS];
    let mut w = WindowPoses {
        obs: vec![zero; spec.len],
        obs_valid: vec![none; spec.len],
        step_mask: vec![false; spec.len],
        target: vec![vec![zero; spec.horizon]; spec.len],
        target_valid: vec![vec![none; spec.horizon]; spec.len],
    };
    for i in 0..spec.len {
        let Some(f) = window.frame(i) else { continue };
        w.obs[i] = ep.poses[f];
        w.obs_valid[i] = ep.valid[f];
        w.step_mask[i] = true;
        for k in 0..spec.horizon {
            if let Some(g) = window.target(i, k) {
                w.target[i][k] = ep.poses[g];
                w.target_valid[i][k] = ep.valid[g];
            }
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{EgoCamera, EpisodeMeta};
    use hands::{Intrinsics, Rigid};

    fn episode(n: usize) -> Episode {
        // Frame f: every joint at (f, j, 100); the left hand is invalid on odd frames.
        let poses = (0..n).map(|f| std::array::from_fn(|j| [f as f32, j as f32, 100.0])).collect();
        let valid: Vec<hands::Validity> =
            (0..n).map(|f| std::array::from_fn(|j| !(f % 2 == 1 && j >= 21))).collect();
        Episode {
            dir: "/nonexistent".into(),
            meta: EpisodeMeta {
                id: "e".into(),
                fps: 15.0,
                num_frames: n,
                ego: EgoCamera {
                    frames: "ego".into(),
                    ext: "png".into(),
                    intrinsics: Intrinsics::from_fov(8, 8, 60.0),
                },
                exo: vec![],
                instructions: vec![],
            },
            poses,
            ego_visible: valid.clone(),
            valid,
            ego_extrinsics: vec![Rigid::IDENTITY; n],
        }
    }

    #[test]
    fn windows_cover_every_start_with_a_target_and_pad_at_the_end() {
        let spec = WindowSpec::default();
        let w = training_windows(&[25, 1, 4], spec);
        // 24 starts in the first episode, none in the 1-frame one, 3 in the 4-frame one.
        assert_eq!(w.len(), 24 + 3);
        assert_eq!(w[0], Window { episode: 0, start: 0, valid_len: 10, num_frames: 25 });
        assert_eq!(w[23].start, 23);
        assert_eq!(w[23].valid_len, 2);
        // The short episode: its windows are shorter than L.
        assert_eq!(w[24], Window { episode: 2, start: 0, valid_len: 4, num_frames: 4 });
        assert_eq!(w[24].frame(3), Some(3));
        assert_eq!(w[24].frame(4), None);
    }

    #[test]
    fn targets_past_the_end_are_masked() {
        let spec = WindowSpec::default();
        let win = Window { episode: 0, start: 10, valid_len: 10, num_frames: 25 };
        // Position 0 = frame 10: targets 11..=20 all inside.
        assert!((0..10).all(|k| win.target(0, k).is_some()));
        // Position 9 = frame 19: targets 20..=29, only 20..=24 inside.
        assert_eq!(win.target(9, 0), Some(20));
        assert_eq!(win.target(9, 4), Some(24));
        assert_eq!(win.target(9, 5), None);
        let ep = episode(25);
        let p = window_poses(&ep, &win, spec);
        assert!(p.target_valid[9][5].iter().all(|v| !v));
        assert_eq!(p.target[9][5], [[0.0; 3]; NUM_JOINTS]);
        assert_eq!(p.target[9][4][0], [24.0, 0.0, 100.0]);
    }

    #[test]
    fn padding_and_invalid_hands_are_zero_and_false() {
        let spec = WindowSpec::default();
        let ep = episode(4);
        let win = training_windows(&[4], spec)[0];
        let p = window_poses(&ep, &win, spec);
        assert_eq!(p.step_mask, [true, true, true, true, false, false, false, false, false, false]);
        assert_eq!(p.obs[5], [[0.0; 3]; NUM_JOINTS]);
        assert!(p.target_valid[5].iter().all(|v| v.iter().all(|x| !x)));
        // Frame 1 has an invalid left hand: as observation and as a target of position 0.
        assert!(p.obs_valid[1][..21].iter().all(|&v| v));
        assert!(p.obs_valid[1][21..].iter().all(|&v| !v));
        assert!(p.target_valid[0][0][21..].iter().all(|&v| !v));
        assert!(p.target_valid[0][1][21..].iter().all(|&v| v));
        // Position 3 (frame 3) has no future frame at all.
        assert!(p.target_valid[3].iter().all(|v| v.iter().all(|x| !x)));
    }

    #[test]
    fn eval_samples_follow_the_fixed_protocol() {
        let spec = WindowSpec::default();
        // 25 frames: t = 0..=14 have 10 future frames inside.
        let s = eval_samples(&[25, 10, 11], spec);
        assert_eq!(s.len(), 15 + 1); // the 10-frame episode has none
        assert_eq!(s[14], EvalSample { episode: 0, t: 14 });
        assert_eq!(s[15], EvalSample { episode: 2, t: 0 });
        // History of t = 3 is frames 0..=3; of t = 14 the last 10 frames 5..=14.
        let w = s[3].window(25, spec);
        assert_eq!((w.start, w.valid_len, s[3].position(spec)), (0, 4, 3));
        let w = s[14].window(25, spec);
        assert_eq!((w.start, w.valid_len, s[14].position(spec)), (5, 10, 9));
        assert!((0..10).all(|k| w.target(9, k) == Some(15 + k)));
    }
}

//! The validity-history prior (`validity_output = "history"`, not a block of the paper;
//! docs/model.md). The anchored validity output starts every joint at "keep its validity at t"
//! with one confidence a_k per step. How likely a joint is to keep it depends, beyond k, on the
//! joint's recent validity in the window: a joint that has just become visible, a hand that is
//! down to a few annotated joints, or a hand that vanished at once from many annotated joints
//! while well inside the view (how an annotation gap looks) and has been absent for n frames.
//! [`HistoryKey`] discretises that history; [`ValidityHistory`] counts, on the training split
//! and over the evaluation protocol's windows, how often a joint with each key is valid k steps
//! later; the model turns the counts into a fixed per-key, per-step logit (`Method::fit`).

use crate::{HAND_JOINTS, JOINTS};

/// Runs and absences are capped at this many window positions (the paper's L).
pub const RUN_CAP: usize = 10;
/// A (key, step) cell is used when the training split holds at least this many cases of it;
/// rarer keys keep the plain copy.
pub const MIN_CASES: u64 = 20;
/// Fitted frequencies are clamped to [PRIOR_EPS, 1 − PRIOR_EPS] before the log-odds.
pub const PRIOR_EPS: f64 = 1e-3;
/// Each cell's frequency is shrunk towards the plain copy's probability with this many
/// pseudo-cases (additive smoothing): `(valid + m·q) / (cases + m)`, q = σ(a_k·(2v_t − 1)).
/// Chosen on the demo benchmark's val split (docs/model.md).
pub const PRIOR_PSEUDO_CASES: f64 = 10.0;

/// A hand's valid-joint count in six buckets: 0, 1–3, 4–7, 8–11, 12–15, 16–21.
pub fn count_bucket(count: usize) -> u32 {
    match count {
        0 => 0,
        1..=3 => 1,
        4..=7 => 2,
        8..=11 => 3,
        12..=15 => 4,
        _ => 5,
    }
}

/// The validity history of one joint at one window position, from positions 0..=t only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HistoryKey {
    /// The joint's validity at t.
    pub valid: bool,
    /// Positions in a row, ending at t, with the joint's validity at t (1..=[`RUN_CAP`]).
    pub run: usize,
    /// [`count_bucket`] of its hand's valid joints at t.
    pub count_now: u32,
    /// The same at t − 1; `None` at the window's first position.
    pub count_prev: Option<u32>,
    /// Positions in a row, ending at t, in which its hand has no valid joint (0 when it has one
    /// at t; capped at [`RUN_CAP`]).
    pub absent: usize,
    /// At the hand's latest position with a valid joint: the hand's [`count_bucket`] and the
    /// joint's validity; `None` when no position of the window has one.
    pub latest: Option<(u32, bool)>,
}

impl HistoryKey {
    /// Number of distinct codes.
    pub const CODES: u32 = 2 * RUN_CAP as u32 * 6 * 7 * (RUN_CAP as u32 + 1) * 7 * 3;

    /// The key's code in `0..CODES` (mixed radix).
    pub fn code(&self) -> u32 {
        let run = (self.run.clamp(1, RUN_CAP) - 1) as u32;
        let prev = self.count_prev.unwrap_or(6);
        let absent = self.absent.min(RUN_CAP) as u32;
        let (before, was) = self.latest.map_or((6, 2), |(c, v)| (c, u32::from(v)));
        let mut code = was;
        for (digit, base) in
            [(before, 7), (absent, RUN_CAP as u32 + 1), (prev, 7), (self.count_now, 6), (run, RUN_CAP as u32)]
        {
            code = code * base + digit;
        }
        code * 2 + u32::from(self.valid)
    }

    /// Whether the joint is valid at t, from a code.
    pub fn valid_of(code: u32) -> bool {
        code % 2 == 1
    }
}

/// The [`HistoryKey`] codes of every position and joint of one window, `[len][42]`, from its
/// validity `valid` `[len][42]` (0/1). Position t reads positions 0..=t only.
pub fn window_keys(valid: &[f32], len: usize) -> Vec<[u32; JOINTS]> {
    let is_valid = |t: usize, j: usize| valid[t * JOINTS + j] > 0.5;
    let mut run = [0usize; JOINTS];
    let mut prev: [Option<u32>; 2] = [None; 2];
    // Each hand's latest position with a valid joint, and its count there.
    let mut latest: [Option<(usize, usize)>; 2] = [None; 2];
    let mut out = vec![[0u32; JOINTS]; len];
    for (t, keys) in out.iter_mut().enumerate() {
        for (j, r) in run.iter_mut().enumerate() {
            *r = if t > 0 && is_valid(t, j) == is_valid(t - 1, j) { (*r + 1).min(RUN_CAP) } else { 1 };
        }
        for h in 0..2 {
            let joints = h * HAND_JOINTS..(h + 1) * HAND_JOINTS;
            let count = joints.clone().filter(|&j| is_valid(t, j)).count();
            if count > 0 {
                latest[h] = Some((t, count));
            }
            let absent = latest[h].map_or(t + 1, |(at, _)| t - at);
            for j in joints {
                keys[j] = HistoryKey {
                    valid: is_valid(t, j),
                    run: run[j],
                    count_now: count_bucket(count),
                    count_prev: prev[h],
                    absent,
                    latest: latest[h].map(|(at, c)| (count_bucket(c), is_valid(at, j))),
                }
                .code();
            }
            prev[h] = Some(count_bucket(count));
        }
    }
    out
}

/// Per [`HistoryKey`] code and step k = 1..=T̄: how many (frame t, joint) cases of the training
/// split had the code and a frame t + k in the episode, and in how many of them the joint was
/// valid at t + k. The history of frame t is read as the evaluation protocol presents it: in the
/// window of the last min(t + 1, L) frames.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ValidityHistory {
    /// T̄.
    pub horizon: usize,
    /// The codes seen, ascending.
    pub codes: Vec<u32>,
    /// Cases with a frame t + k: `[codes][horizon]`.
    pub cases: Vec<u64>,
    /// Of them, valid at t + k: `[codes][horizon]`.
    pub valid: Vec<u64>,
}

impl ValidityHistory {
    /// Counts `episodes` (each the per-frame validity of one episode) with windows of `len`
    /// frames and `horizon` steps.
    pub fn count<'a>(
        episodes: impl IntoIterator<Item = &'a [[bool; JOINTS]]>,
        len: usize,
        horizon: usize,
    ) -> Self {
        let mut cells: std::collections::BTreeMap<u32, (Vec<u64>, Vec<u64>)> = Default::default();
        for frames in episodes {
            let n = frames.len();
            let flat: Vec<f32> =
                frames.iter().flat_map(|v| v.iter().map(|&x| f32::from(u8::from(x)))).collect();
            for t in 0..n.saturating_sub(1) {
                let l = (t + 1).min(len.max(1));
                let start = t + 1 - l;
                let keys = window_keys(&flat[start * JOINTS..(t + 1) * JOINTS], l);
                for (j, &code) in keys[l - 1].iter().enumerate() {
                    let (cases, valid) =
                        cells.entry(code).or_insert_with(|| (vec![0; horizon], vec![0; horizon]));
                    for k in 1..=horizon.min(n - 1 - t) {
                        cases[k - 1] += 1;
                        valid[k - 1] += u64::from(frames[t + k][j]);
                    }
                }
            }
        }
        let mut out = ValidityHistory { horizon, ..Default::default() };
        for (code, (cases, valid)) in cells {
            out.codes.push(code);
            out.cases.extend(cases);
            out.valid.extend(valid);
        }
        out
    }

    /// The prior's table for at most `size` codes: the codes with the most cases (ties by code),
    /// ascending, and for each the logit offset `[horizon]` that brings the copy
    /// `copy[k]·(2v_t − 1)` to the log-odds of the counted frequency, shrunk towards the copy's
    /// probability with [`PRIOR_PSEUDO_CASES`], in cells with at least [`MIN_CASES`] cases (0
    /// elsewhere: the plain copy).
    pub fn table(&self, size: usize, copy: &[f32]) -> (Vec<u32>, Vec<f32>) {
        let h = self.horizon;
        let mut order: Vec<usize> = (0..self.codes.len()).collect();
        let total = |i: usize| self.cases[i * h..(i + 1) * h].iter().sum::<u64>();
        order.sort_by(|&a, &b| total(b).cmp(&total(a)).then(self.codes[a].cmp(&self.codes[b])));
        order.truncate(size);
        order.sort_by_key(|&i| self.codes[i]);
        let mut offsets = Vec::with_capacity(order.len() * h);
        for &i in &order {
            let sign = if HistoryKey::valid_of(self.codes[i]) { 1.0 } else { -1.0 };
            for k in 0..h {
                let (n, v) = (self.cases[i * h + k], self.valid[i * h + k]);
                let a = copy.get(k).copied().unwrap_or(0.0);
                offsets.push(if n >= MIN_CASES {
                    let q = 1.0 / (1.0 + (-f64::from(a * sign)).exp());
                    let m = PRIOR_PSEUDO_CASES;
                    let p = ((v as f64 + m * q) / (n as f64 + m)).clamp(PRIOR_EPS, 1.0 - PRIOR_EPS);
                    (p / (1.0 - p)).ln() as f32 - a * sign
                } else {
                    0.0
                });
            }
        }
        (order.iter().map(|&i| self.codes[i]).collect(), offsets)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_keys_read_runs_counts_and_what_a_vanished_hand_was() {
        // Six positions: the right hand has joints 0..17 valid at 0 and 1 and joints 0..10 at 2,
        // then vanishes at 3..=5 (how an annotation gap looks). The left hand is never valid.
        let l = 6;
        let mut valid = vec![0f32; l * JOINTS];
        for t in 0..3 {
            for j in 0..if t < 2 { 17 } else { 10 } {
                valid[t * JOINTS + j] = 1.0;
            }
        }
        let keys = window_keys(&valid, l);
        let key = |valid, run, count_now, count_prev, absent, latest| {
            HistoryKey { valid, run, count_now, count_prev, absent, latest }.code()
        };
        assert_eq!(keys[0][0], key(true, 1, 5, None, 0, Some((5, true))), "the first position");
        assert_eq!(keys[2][0], key(true, 3, 3, Some(5), 0, Some((3, true))));
        assert_eq!(keys[2][16], key(false, 1, 3, Some(5), 0, Some((3, false))), "left at 2");
        assert_eq!(keys[5][0], key(false, 3, 0, Some(0), 3, Some((3, true))), "three positions absent");
        assert_eq!(keys[5][16], key(false, 4, 0, Some(0), 3, Some((3, false))));
        assert_eq!(keys[4][21], key(false, 5, 0, Some(0), 5, None), "a hand never valid");
        // Causal: a position's keys read nothing after it.
        let mut later = valid.clone();
        later[4 * JOINTS..5 * JOINTS].iter_mut().for_each(|v| *v = 1.0);
        let keys2 = window_keys(&later, l);
        assert_eq!(keys[..4], keys2[..4]);
        assert_ne!(keys[4], keys2[4]);
    }

    #[test]
    fn codes_are_distinct_and_in_range() {
        let mut seen = std::collections::HashSet::new();
        for valid in [false, true] {
            for run in 1..=RUN_CAP {
                for count_now in 0..6 {
                    for count_prev in (0..6).map(Some).chain([None]) {
                        for absent in 0..=RUN_CAP {
                            for latest in
                                (0..6).flat_map(|c| [Some((c, false)), Some((c, true))]).chain([None])
                            {
                                let k = HistoryKey { valid, run, count_now, count_prev, absent, latest };
                                let code = k.code();
                                assert!(code < HistoryKey::CODES);
                                assert_eq!(HistoryKey::valid_of(code), valid);
                                assert!(seen.insert(code), "{k:?}");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn counts_follow_the_evaluation_windows_and_the_table_reaches_their_log_odds() {
        // One episode of 4 frames: joint 0 valid at frames 0 and 2, every other joint never.
        let mut frames = vec![[false; JOINTS]; 4];
        frames[0][0] = true;
        frames[2][0] = true;
        let hist = ValidityHistory::count([frames.as_slice()], 10, 2);
        // Frames t = 0, 1, 2 give a case each for k = 1 while t + k < 4; k = 2 for t = 0, 1.
        let all: u64 = hist.cases.chunks(2).map(|c| c[0]).sum();
        assert_eq!(all, 3 * JOINTS as u64);
        let all2: u64 = hist.cases.chunks(2).map(|c| c[1]).sum();
        assert_eq!(all2, 2 * JOINTS as u64);
        // Joint 0 at frame 0 (the window's first frame) is valid at t + 2.
        let flat: Vec<f32> =
            frames[..1].iter().flat_map(|v| v.iter().map(|&x| f32::from(u8::from(x)))).collect();
        let code = window_keys(&flat, 1)[0][0];
        let i = hist.codes.binary_search(&code).expect("counted");
        assert_eq!((hist.cases[i * 2], hist.valid[i * 2]), (1, 0));
        assert_eq!((hist.cases[i * 2 + 1], hist.valid[i * 2 + 1]), (1, 1));
        // Too few cases for a cell: a zero offset (the plain copy).
        let (codes, offsets) = hist.table(64, &[2.0, 1.0]);
        assert!(codes.windows(2).all(|w| w[0] < w[1]), "ascending");
        let i = codes.binary_search(&code).expect("kept");
        assert_eq!(offsets[i * 2..i * 2 + 2], [0.0, 0.0]);
        // The 41 joints never valid share codes, with 41 cases or more per cell: fitted.
        assert!(offsets.iter().any(|&o| o != 0.0));
        // Enough cases: copy + offset is the log-odds of the frequency.
        let many: Vec<&[[bool; JOINTS]]> = vec![frames.as_slice(); MIN_CASES as usize];
        let hist = ValidityHistory::count(many, 10, 2);
        let (codes, offsets) = hist.table(1024, &[2.0, 1.0]);
        let i = codes.binary_search(&code).expect("kept");
        let logit = |p: f64| ((p / (1.0 - p)).ln()) as f32;
        let shrunk = |valid: f64, a: f64| {
            let (n, m) = (MIN_CASES as f64, PRIOR_PSEUDO_CASES);
            let q = 1.0 / (1.0 + (-a).exp());
            ((valid + m * q) / (n + m)).clamp(PRIOR_EPS, 1.0 - PRIOR_EPS)
        };
        assert!((offsets[i * 2] + 2.0 - logit(shrunk(0.0, 2.0))).abs() < 1e-5, "valid at t, never at t + 1");
        assert!((offsets[i * 2 + 1] + 1.0 - logit(shrunk(MIN_CASES as f64, 1.0))).abs() < 1e-5);
        // The size keeps the codes with the most cases.
        let (few, _) = hist.table(3, &[2.0, 1.0]);
        assert_eq!(few.len(), 3);
    }
}

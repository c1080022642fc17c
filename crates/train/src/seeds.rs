//! Seeds and data order (docs/design.md §9): one seed, split into named
//! sub-seeds, so a rerun reproduces and a resumed run does not replay.
//!
//! - data order: one permutation of the window indices per epoch, from
//!   `SeedPlan::data_order(epoch)`; resuming in the middle of an epoch skips the batches already
//!   done ([`EpochOrder::batches_from`]);
//! - dropout: the trainer reseeds the backend before every optimiser step with
//!   `SeedPlan::dropout(global_step)` (burn's `Device::seed`), so the random state after a resume
//!   is the one an unbroken run would have, without serialising backend RNG state;
//! - initialisation: `SeedPlan::init()`.
//!
//! Everything is a pure function of (seed, name, index), built on the workspace's SplitMix64
//! ([`util::rng`]).

use util::rng::{SplitMix64, fnv1a, mix64};

/// The sub-seed `name`/`index` of `master`.
pub fn sub_seed(master: u64, name: &str, index: u64) -> u64 {
    mix64(mix64(master ^ mix64(fnv1a(name.as_bytes()))) ^ mix64(index.wrapping_add(0x5851_F42D_4C95_7F2D)))
}

/// The named sub-seeds of one experiment seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedPlan {
    /// The experiment's seed.
    pub master: u64,
}

impl SeedPlan {
    /// The plan of `master`.
    pub fn new(master: u64) -> Self {
        SeedPlan { master }
    }
    /// Seed of the data order of epoch `epoch` (0-based).
    pub fn data_order(&self, epoch: usize) -> u64 {
        sub_seed(self.master, "data-order", epoch as u64)
    }
    /// Seed the backend gets before optimiser step `step` (dropout and any other sampling).
    pub fn dropout(&self, step: usize) -> u64 {
        sub_seed(self.master, "dropout", step as u64)
    }
    /// Seed of the model's parameter initialisation.
    pub fn init(&self) -> u64 {
        sub_seed(self.master, "init", 0)
    }
    /// Any other named stream (e.g. `"eval-subset"`).
    pub fn named(&self, name: &str, index: u64) -> u64 {
        sub_seed(self.master, name, index)
    }
}

/// Fisher–Yates permutation of `0..n` from `seed`.
pub fn permutation(n: usize, seed: u64) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    let mut rng = SplitMix64::new(seed);
    for i in (1..n).rev() {
        let j = rng.below_mul_shift(i + 1);
        v.swap(i, j);
    }
    v
}

/// The order of one epoch: a permutation of the window indices, cut into batches.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpochOrder {
    /// The window indices in visiting order.
    pub order: Vec<usize>,
    /// Windows per batch.
    pub batch_size: usize,
    /// Whether a last, smaller batch is dropped.
    pub drop_last: bool,
}

impl EpochOrder {
    /// The order of epoch `epoch` over `n` windows.
    pub fn new(plan: &SeedPlan, epoch: usize, n: usize, batch_size: usize, drop_last: bool) -> Self {
        EpochOrder { order: permutation(n, plan.data_order(epoch)), batch_size: batch_size.max(1), drop_last }
    }
    /// Number of batches (optimiser steps) in the epoch.
    pub fn num_batches(&self) -> usize {
        let n = self.order.len();
        if self.drop_last { n / self.batch_size } else { n.div_ceil(self.batch_size) }
    }
    /// The batches, starting with batch `first` (to resume inside an epoch).
    pub fn batches_from(&self, first: usize) -> impl Iterator<Item = &[usize]> {
        self.order.chunks(self.batch_size).take(self.num_batches()).skip(first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_seeds_are_stable_distinct_and_depend_on_everything() {
        let p = SeedPlan::new(42);
        // Golden values: a change here changes every run's data order and dropout.
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(p.data_order(0), SeedPlan::new(42).data_order(0));
        let all = [
            p.data_order(0),
            p.data_order(1),
            p.dropout(0),
            p.dropout(1),
            p.init(),
            SeedPlan::new(43).data_order(0),
        ];
        for i in 0..all.len() {
            for j in 0..i {
                assert_ne!(all[i], all[j], "{i} vs {j}");
            }
        }
        assert_ne!(p.named("a", 0), p.named("b", 0));
    }

    #[test]
    fn permutation_is_a_deterministic_permutation() {
        let a = permutation(100, 7);
        let mut s = a.clone();
        s.sort_unstable();
        assert_eq!(s, (0..100).collect::<Vec<_>>());
        assert_eq!(a, permutation(100, 7));
        assert_ne!(a, permutation(100, 8));
        assert_ne!(a, (0..100).collect::<Vec<_>>());
        assert!(permutation(0, 1).is_empty());
        assert_eq!(permutation(1, 1), vec![0]);
    }

    #[test]
    fn epochs_differ_and_resume_skips_done_batches() {
        let p = SeedPlan::new(1);
        let e0 = EpochOrder::new(&p, 0, 10, 4, false);
        let e1 = EpochOrder::new(&p, 1, 10, 4, false);
        assert_ne!(e0.order, e1.order);
        assert_eq!(e0.num_batches(), 3);
        let all: Vec<&[usize]> = e0.batches_from(0).collect();
        assert_eq!(all.len(), 3);
        assert_eq!(all[2].len(), 2);
        let rest: Vec<&[usize]> = e0.batches_from(2).collect();
        assert_eq!(rest, vec![all[2]]);
        let dropped = EpochOrder::new(&p, 0, 10, 4, true);
        assert_eq!(dropped.num_batches(), 2);
        assert_eq!(dropped.batches_from(0).count(), 2);
    }
}

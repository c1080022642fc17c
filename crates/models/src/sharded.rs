//! The hook through which `train`'s data-parallel step normalises every masked mean by the
//! whole batch (`train::trainer::parallel` implements [`ShardedMeans`] and exchanges the mask
//! sums between its workers). It lives here, not in `train`, because the losses of every method
//! read it ([`crate::losses::masked_mean`]); outside [`with_sharded_means`] it is inert.

use std::sync::Arc;

/// The denominators of the masked means of one shard of a batch split across data-parallel
/// workers: every shard's loss divides by the mask sum of the whole batch, so the shards' losses
/// (and gradients) add up to the whole batch's exactly.
pub trait ShardedMeans: Send + Sync {
    /// The whole batch's mask sum of this shard's next masked mean, whose own mask sum is
    /// `local`; an error when the other shards cannot answer (one failed, or they compute
    /// different losses).
    fn global(&self, local: f64) -> Result<f64, String>;
}

std::thread_local! {
    static SHARDED: std::cell::RefCell<Option<Arc<dyn ShardedMeans>>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` (a method's loss) on this thread with the masked means normalised by `means`.
pub fn with_sharded_means<R>(means: Arc<dyn ShardedMeans>, f: impl FnOnce() -> R) -> R {
    struct Reset(Option<Arc<dyn ShardedMeans>>);
    impl Drop for Reset {
        fn drop(&mut self) {
            SHARDED.with(|s| *s.borrow_mut() = self.0.take());
        }
    }
    let _reset = Reset(SHARDED.with(|s| s.borrow_mut().replace(means)));
    f()
}

/// The exchange [`with_sharded_means`] installed on this thread, if any.
pub(crate) fn current() -> Option<Arc<dyn ShardedMeans>> {
    SHARDED.with(|s| s.borrow().clone())
}

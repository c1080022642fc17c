//! Building host batches on worker threads, handed to the consumer in a fixed order, so the result
//! does not depend on the thread count; only the tensor upload runs on the caller.

use std::sync::mpsc;

use datasets::window::Window;

use super::DataError;
use super::batch::HostBatch;
use super::episode::SplitData;

/// Builds the host batches `batches` (lists of windows) on `workers` threads and hands them to
/// `consume` **in order** (batch i before batch i+1, whatever the thread count). Worker w builds
/// batches w, w+W, …, at most two ahead. Stops at the first error of `consume`.
pub fn for_each_batch<E: From<DataError>>(
    data: &SplitData,
    batches: &[Vec<Window>],
    workers: usize,
    mut consume: impl FnMut(usize, HostBatch) -> Result<(), E>,
) -> Result<(), E> {
    let workers = workers.max(1).min(batches.len().max(1));
    if workers == 1 {
        for (i, w) in batches.iter().enumerate() {
            consume(i, data.host_batch(w))?;
        }
        return Ok(());
    }
    std::thread::scope(|s| {
        let mut rxs = Vec::with_capacity(workers);
        for w in 0..workers {
            let (tx, rx) = mpsc::sync_channel::<HostBatch>(2);
            rxs.push(rx);
            s.spawn(move || {
                for i in (w..batches.len()).step_by(workers) {
                    if tx.send(data.host_batch(&batches[i])).is_err() {
                        return; // the consumer stopped
                    }
                }
            });
        }
        for i in 0..batches.len() {
            let hb = rxs[i % workers]
                .recv()
                .map_err(|_| DataError::Loader(format!("worker {} stopped before batch {i}", i % workers)))?;
            consume(i, hb)?;
        }
        Ok(())
    })
}

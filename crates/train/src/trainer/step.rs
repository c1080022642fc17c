//! One optimiser step of a [`Session`].

use std::time::Instant;

use burn::optim::GradientsParams;
use models::{Method, MethodConfig};

use crate::data::{DataError, HostBatch};
use crate::guard::{BatchId, check_losses};

use super::{Session, TrainError, named_terms};

/// Why the batch loop ended early.
pub enum Halt {
    /// An error.
    Error(TrainError),
    /// The step budget of this call or of the run is spent.
    Stop,
}

impl From<TrainError> for Halt {
    fn from(e: TrainError) -> Self {
        Halt::Error(e)
    }
}

impl From<DataError> for Halt {
    fn from(e: DataError) -> Self {
        Halt::Error(e.into())
    }
}

/// Forward, loss and backward of `hb` on one device: the loss terms and the gradients (`None`
/// when the loss has none).
fn one_device<M: Method>(
    model: &M,
    hb: &HostBatch,
    device: &burn::tensor::Device,
) -> Result<(models::LossValues, Option<GradientsParams>), TrainError> {
    let batch = hb.to_batch(device);
    let rep = model.loss(&batch, &model.forward_train(&batch)?)?;
    let grads = rep.total.is_tracked().then(|| GradientsParams::from_grads(rep.total.backward(), model));
    Ok((rep.values(), grads))
}

impl<C: MethodConfig> Session<C> {
    /// One step on the host batch `hb` of `epoch`: forward, loss, non-finite check, backward and
    /// AdamW (skipped for a method whose loss has no gradient), progress, logs and the
    /// step-interval checkpoint.
    pub fn step(&mut self, epoch: usize, hb: &HostBatch) -> Result<(), TrainError> {
        let step = self.progress.global_step;
        let seed = self.plan.dropout(step);
        let Some(model) = self.model.take() else { unreachable!("the model is put back after every step") };
        let id = BatchId { epoch, batch: self.progress.step_in_epoch, step, windows: hb.labels.clone() };
        let lr = self.sched.lr(step);
        let computed = match &self.parallel {
            None => {
                self.device.seed(seed);
                one_device(&model, hb, &self.device)
            }
            Some(dp) => dp.grads(&model, hb, seed).map(|pg| (pg.values, pg.grads)),
        }
        .and_then(|(v, grads)| {
            check_losses(&named_terms(&v), &id)?;
            Ok((v, grads))
        });
        let (v, grads) = match computed {
            Ok(c) => c,
            Err(e) => {
                self.model = Some(model);
                return Err(e);
            }
        };
        let named = named_terms(&v);
        self.model = Some(match grads {
            Some(mut grads) => {
                crate::clip::clip_global_norm(&model, &mut grads, self.cfg.optim.grad_clip_norm);
                self.opt.step(lr, model, grads)
            }
            None => model,
        });
        self.progress.global_step += 1;
        self.progress.step_in_epoch += 1;
        let done = self.progress.global_step;
        self.loggers.progress.step(done as u64, epoch, self.cfg.train.epochs, hb.batch, lr, &named);
        let every = self.cfg.train.log_every.max(1);
        if done.is_multiple_of(every) || done == self.total_steps {
            let secs = self.log_clock.elapsed().as_secs_f64().max(1e-9);
            self.log_clock = Instant::now();
            let mut vals = named.clone();
            vals.push(("lr", lr));
            vals.push(("samples_per_s", (every * self.cfg.data.batch_size) as f64 / secs));
            self.loggers.record(&mut self.progress, epoch, "train", &vals)?;
        }
        let ck = self.cfg.train.checkpoint_every_steps;
        if ck > 0 && done.is_multiple_of(ck) {
            self.save_last()?;
        }
        Ok(())
    }
}

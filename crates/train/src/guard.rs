//! Loss guards (docs/design.md §9): NaN/inf in a loss stops the step with an error that names the
//! batch and the loss term.

use std::fmt;

/// Which batch a loss came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchId {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Batch within the epoch (0-based).
    pub batch: usize,
    /// Global optimiser step.
    pub step: usize,
    /// The windows of the batch, as `episode@t` labels (may be empty).
    pub windows: Vec<String>,
}

impl fmt::Display for BatchId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "epoch {} batch {} (step {})", self.epoch, self.batch, self.step)?;
        if !self.windows.is_empty() {
            let shown: Vec<&str> = self.windows.iter().take(8).map(String::as_str).collect();
            let more = self.windows.len().saturating_sub(8);
            write!(
                f,
                ", windows [{}{}]",
                shown.join(", "),
                if more > 0 { format!(", +{more} more") } else { String::new() }
            )?;
        }
        Ok(())
    }
}

/// A non-finite loss.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("non-finite loss `{term}` = {value} at {batch}; stopping (the last checkpoint is intact)")]
pub struct NonFiniteLoss {
    /// The loss term.
    pub term: String,
    /// Its value.
    pub value: f64,
    /// The batch.
    pub batch: BatchId,
}

/// Checks every loss term of a batch; the first non-finite one is the error.
pub fn check_losses(terms: &[(&str, f64)], batch: &BatchId) -> Result<(), NonFiniteLoss> {
    match terms.iter().find(|(_, v)| !v.is_finite()) {
        Some((term, value)) => {
            Err(NonFiniteLoss { term: (*term).to_string(), value: *value, batch: batch.clone() })
        }
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_term_and_the_batch() {
        let b = BatchId { epoch: 2, batch: 7, step: 107, windows: vec!["ep_01@12".into(), "ep_09@3".into()] };
        assert!(check_losses(&[("loss", 0.5), ("pose", 0.1)], &b).is_ok());
        let e =
            check_losses(&[("loss", 0.5), ("pose", f64::NAN), ("va", f64::INFINITY)], &b).expect_err("nan");
        assert_eq!(e.term, "pose");
        assert_eq!(
            e.to_string(),
            "non-finite loss `pose` = NaN at epoch 2 batch 7 (step 107), windows [ep_01@12, ep_09@3]; stopping (the last checkpoint is intact)"
        );
        let e = check_losses(&[("loss", f64::NEG_INFINITY)], &b).expect_err("inf");
        assert_eq!(e.value, f64::NEG_INFINITY);
    }
}

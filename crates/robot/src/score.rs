//! CALVIN's long-horizon score (the paper's Table 3; `calvin_agent/evaluation/utils.py`,
//! `count_success` and `print_and_save`): from the number of subtasks each chain of five
//! completed before its first failure, the share of chains that completed at least k = 1 … 5
//! in a row, the average length (Avg.L., the mean completed count, equal to the sum of the five
//! rates) and the average success rate (Avg.R., the mean of the five rates, Avg.L. / 5).

use serde::Serialize;

/// Subtasks per chain in CALVIN's protocol.
pub const CHAIN_LEN: usize = 5;

/// The score of a set of chains.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChainScore {
    /// Chains scored.
    pub chains: usize,
    /// Share of chains that completed at least k subtasks in a row, k = 1 … 5.
    pub success: [f64; CHAIN_LEN],
    /// Average completed length (Avg.L.).
    pub avg_len: f64,
    /// Mean of the five success rates (Avg.R.).
    pub avg_rate: f64,
}

/// Scores chains from each one's completed count (0 … 5); an empty set or a count above 5 is an
/// error.
pub fn score_chains(completed: &[usize]) -> Result<ChainScore, String> {
    if completed.is_empty() {
        return Err("no chains to score".into());
    }
    if let Some((i, n)) = completed.iter().enumerate().find(|(_, n)| **n > CHAIN_LEN) {
        return Err(format!("chain {i} completed {n} subtasks; a chain has {CHAIN_LEN}"));
    }
    let total = completed.len() as f64;
    let success: [f64; CHAIN_LEN] =
        std::array::from_fn(|k| completed.iter().filter(|&&n| n > k).count() as f64 / total);
    let avg_len = completed.iter().sum::<usize>() as f64 / total;
    Ok(ChainScore {
        chains: completed.len(),
        success,
        avg_len,
        avg_rate: success.iter().sum::<f64>() / CHAIN_LEN as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_lengths_and_the_paper_s_identities() {
        // Ten chains by hand: completed 0,1,1,2,3,3,4,5,5,5.
        let s = score_chains(&[0, 1, 1, 2, 3, 3, 4, 5, 5, 5]).expect("scores");
        assert_eq!(s.chains, 10);
        assert_eq!(s.success, [0.9, 0.7, 0.6, 0.4, 0.3]);
        assert!((s.avg_len - 2.9).abs() < 1e-12);
        assert!((s.avg_len - s.success.iter().sum::<f64>()).abs() < 1e-12, "Avg.L. is the sum of the rates");
        assert!((s.avg_rate - 0.58).abs() < 1e-12, "Avg.R. is Avg.L. / 5");
        // Table 3's GR-1 row: 85.4 / 71.2 / 59.6 / 49.7 / 40.1 % gives 3.06 and 61.2 %.
        let rates = [0.854, 0.712, 0.596, 0.497, 0.401];
        assert!((rates.iter().sum::<f64>() - 3.06).abs() < 1e-9);
        assert!((rates.iter().sum::<f64>() / 5.0 - 0.612).abs() < 1e-9);
    }

    #[test]
    fn the_idle_policy_scores_zero_and_bad_counts_are_refused() {
        let s = score_chains(&[0; 4]).expect("scores");
        assert_eq!((s.success, s.avg_len, s.avg_rate), ([0.0; 5], 0.0, 0.0));
        assert!(score_chains(&[]).is_err());
        assert!(score_chains(&[6]).expect_err("six").contains("chain 0 completed 6"));
    }
}

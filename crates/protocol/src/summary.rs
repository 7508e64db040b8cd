//! Aggregation of per-letter results into table entries.

use metrics::{Divergence, Measured};

use crate::result::LetterResult;

/// Which letters to aggregate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// The protocol's training letters.
    Train,
    /// The letters not in the training split.
    Unseen,
    /// Every letter.
    All,
}

impl Group {
    /// Whether a letter belongs to the group.
    #[must_use]
    pub fn contains(self, r: &LetterResult) -> bool {
        match self {
            Self::Train => r.train,
            Self::Unseen => !r.train,
            Self::All => true,
        }
    }

    /// Short label ("train", "unseen", "all").
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Unseen => "unseen",
            Self::All => "all",
        }
    }
}

/// Which error of a [`LetterResult`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Single reconstruction, `E_pred`.
    SinglePred,
    /// Single reconstruction, `E_lin` (method's own space).
    SingleLin,
    /// Noisy reconstructions, mean `E_pred`.
    NoisyPred,
    /// Noisy reconstructions, mean `E_lin` (method's own space).
    NoisyLin,
}

impl Quantity {
    /// All four, in table order.
    pub const ALL: [Quantity; 4] = [
        Self::SinglePred,
        Self::SingleLin,
        Self::NoisyPred,
        Self::NoisyLin,
    ];

    /// The measured value of a letter.
    #[must_use]
    pub fn of(self, r: &LetterResult) -> Measured {
        match self {
            Self::SinglePred => r.single.pred,
            Self::SingleLin => r.single.lin,
            Self::NoisyPred => r.noisy.pred,
            Self::NoisyLin => r.noisy.lin,
        }
    }

    /// Label such as "single E_pred".
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::SinglePred => "single E_pred",
            Self::SingleLin => "single E_lin",
            Self::NoisyPred => "noisy E_pred",
            Self::NoisyLin => "noisy E_lin",
        }
    }
}

/// Which statistic of a trajectory error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stat {
    /// `E`, the sum over steps (the paper's definition).
    Sum,
    /// `E / steps`.
    MeanPerStep,
}

/// Mean and median over the finite letters of a group, with their number and the number of
/// diverged letters (never averaged in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Mean over the finite letters (`None` if there are none).
    pub mean: Option<f64>,
    /// Median over the finite letters (mean of the two middle values for an even count).
    pub median: Option<f64>,
    /// Number of finite letters.
    pub n: usize,
    /// Number of diverged letters.
    pub diverged: usize,
}

impl Summary {
    /// Summarises `quantity` over the letters of `group`.
    #[must_use]
    pub fn of(results: &[LetterResult], group: Group, quantity: Quantity, stat: Stat) -> Self {
        let mut values = Vec::new();
        let mut diverged = 0;
        for r in results.iter().filter(|r| group.contains(r)) {
            match quantity.of(r) {
                Measured::Finite(e) => values.push(match stat {
                    Stat::Sum => e.sum,
                    Stat::MeanPerStep => e.mean,
                }),
                Measured::Diverged(_) => diverged += 1,
            }
        }
        Self::from_values(values, diverged)
    }

    /// Summary of finite `values` plus a count of diverged ones.
    #[must_use]
    pub fn from_values(mut values: Vec<f64>, diverged: usize) -> Self {
        let n = values.len();
        if n == 0 {
            return Self {
                mean: None,
                median: None,
                n,
                diverged,
            };
        }
        values.sort_by(f64::total_cmp);
        let mean = values.iter().sum::<f64>() / n as f64;
        let median = if !n.is_multiple_of(2) {
            values[n / 2]
        } else {
            0.5 * (values[n / 2 - 1] + values[n / 2])
        };
        Self {
            mean: Some(mean),
            median: Some(median),
            n,
            diverged,
        }
    }
}

/// The diverged letters of a quantity, with their divergence record, in result order.
#[must_use]
pub fn diverged_letters(results: &[LetterResult], quantity: Quantity) -> Vec<(&str, Divergence)> {
    results
        .iter()
        .filter_map(|r| match quantity.of(r) {
            Measured::Diverged(d) => Some((r.name.as_str(), d)),
            Measured::Finite(_) => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use metrics::ReconstructionErrors;
    use metrics::{DivergenceKind, TrajectoryError};

    fn fin(sum: f64) -> Measured {
        Measured::Finite(TrajectoryError {
            sum,
            mean: sum / 10.0,
            steps: 10,
        })
    }

    fn result(name: &str, train: bool, pred: Measured) -> LetterResult {
        let e = ReconstructionErrors {
            pred,
            lin: fin(1.0),
        };
        LetterResult {
            name: name.into(),
            train,
            single: e,
            noisy: e,
            literature: None,
            rank: 1,
            observables: 1,
            n_filtered: 0,
            samples: 10,
        }
    }

    #[test]
    fn mean_median_and_divergence_count() {
        let div = Measured::Diverged(Divergence {
            kind: DivergenceKind::NonFiniteRollout,
            first_step: 3,
            diverged: 1,
            total: 1,
            finite_mean: None,
        });
        let rs = [
            result("a", true, fin(1.0)),
            result("b", false, fin(2.0)),
            result("c", false, div),
            result("d", false, fin(9.0)),
            result("e", true, fin(4.0)),
        ];
        let all = Summary::of(&rs, Group::All, Quantity::SinglePred, Stat::Sum);
        assert_eq!((all.n, all.diverged), (4, 1));
        assert_eq!(all.mean, Some(4.0));
        assert_eq!(all.median, Some(3.0));
        let unseen = Summary::of(&rs, Group::Unseen, Quantity::NoisyPred, Stat::MeanPerStep);
        assert_eq!((unseen.n, unseen.diverged), (2, 1));
        assert!((unseen.median.unwrap() - 0.55).abs() < 1e-15);
        let train = Summary::of(&rs, Group::Train, Quantity::SinglePred, Stat::Sum);
        assert_eq!((train.n, train.diverged, train.median), (2, 0, Some(2.5)));
        assert_eq!(diverged_letters(&rs, Quantity::SinglePred)[0].0, "c");
        let empty = Summary::from_values(vec![], 3);
        assert_eq!((empty.mean, empty.n, empty.diverged), (None, 0, 3));
    }
}

//! Seeded noise-augmented copies of a trajectory for the noisy *fit* of a Koopman operator (one
//! owner for every method: aDMD's codes, pEDMD's monomials and the Hankel DMD baseline all draw
//! their copies here, and fit them through `koopman_linalg::fit_dmd_augmented`).
//!
//! A [`NoisyFit`] adds to a trajectory's clean snapshot pairs those of `copies` perturbed copies
//! `x + sigma z` of its states, `z` a standard normal (not truncated) drawn independently for
//! every component of every state of every copy. The generator is
//! `rand_chacha::ChaCha8Rng::seed_from_u64(seed)` switched to stream `stream` (one per trajectory,
//! [`crate::stream_for_name`]); draw order: copy by copy, state (column) by state, component
//! (row) by component. These are exactly the draws of aDMD's noisy-codes fit before this module
//! existed (`training::eval`), so its results did not move.
//!
//! With a column budget ([`NoisyFitParams::column_budget`]) a long trajectory draws fewer copies,
//! each weighted so the noisy pairs keep the weight of `copies` copies ([`NoisyFit::copies_for`],
//! [`NoisyFit::weight_for`]).

use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{Error, Result};

/// kdmp's default number of noise-augmented copies ([`NoisyFitParams::copies`]): aDMD's
/// evaluation (`training::EvalConfig::noisy_fit_copies`) and the primitive
/// (`primitive::PrimitiveParams::noisy_fit_copies`) read it.
pub const DEFAULT_NOISY_COPIES: usize = 10;

/// kdmp's default seed of the noise-augmented copies ([`NoisyFitParams::seed`]): aDMD's
/// evaluation (`training::EvalConfig::noisy_fit_seed`) and the primitive
/// (`primitive::PrimitiveParams::noisy_fit_seed`) read it.
pub const DEFAULT_NOISY_SEED: u64 = 7;

/// Unchecked options of a noise-augmented fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoisyFitParams {
    /// Number of noise-augmented copies (kdmp's default: [`DEFAULT_NOISY_COPIES`]).
    pub copies: usize,
    /// Standard deviation of the perturbation of every component (scaled units).
    pub sigma: f64,
    /// Seed of the ChaCha8 generator (kdmp's default: [`DEFAULT_NOISY_SEED`]).
    pub seed: u64,
    /// `None`: always `copies` copies. `Some(b)`: a trajectory of `N` states draws
    /// `ceil(b / N)` copies, clamped to `1..=copies`, each of weight `copies / drawn`.
    pub column_budget: Option<usize>,
}

impl NoisyFitParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite `sigma`, or a zero budget.
    pub fn check(self) -> Result<NoisyFit> {
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "sigma",
                value: self.sigma.to_string(),
                why: "must be finite and >= 0",
            });
        }
        if self.column_budget == Some(0) {
            return Err(Error::InvalidParameter {
                name: "column_budget",
                value: "0".into(),
                why: "must be >= 1 (or none)",
            });
        }
        Ok(NoisyFit { params: self })
    }
}

/// Checked options of a noise-augmented fit; draws the copies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoisyFit {
    params: NoisyFitParams,
}

/// The number of noise-augmented copies for a trajectory of `states` states: `max_copies` without
/// a budget; with `Some(budget)`, the fewest copies whose noisy columns reach the budget,
/// `ceil(budget / states)`, clamped to `1..=max_copies` (`max_copies` itself if it is 0).
///
/// With budget 800 and `max_copies = 10`: 80 states keep 10 copies, 400 states get 2, 980 get 1.
#[must_use]
pub fn noisy_copies(states: usize, max_copies: usize, column_budget: Option<usize>) -> usize {
    match column_budget {
        Some(budget) if max_copies > 0 => budget.div_ceil(states.max(1)).clamp(1, max_copies),
        _ => max_copies,
    }
}

impl NoisyFit {
    /// The validated parameters.
    #[must_use]
    pub fn params(&self) -> NoisyFitParams {
        self.params
    }

    /// Copies drawn for a trajectory of `states` states ([`noisy_copies`]).
    #[must_use]
    pub fn copies_for(&self, states: usize) -> usize {
        noisy_copies(states, self.params.copies, self.params.column_budget)
    }

    /// Weight of each drawn copy's snapshot pairs (the clean pairs have weight 1): exactly 1 when
    /// every copy is drawn, else `copies / drawn`.
    #[must_use]
    pub fn weight_for(&self, states: usize) -> f64 {
        let drawn = self.copies_for(states);
        if drawn == self.params.copies || drawn == 0 {
            1.0
        } else {
            self.params.copies as f64 / drawn as f64
        }
    }

    /// `drawn` perturbed copies of the column-major states `clean` (state after state, `dim`
    /// values each), concatenated copy after copy, in the module's draw order, from stream
    /// `stream`. The caller chooses `drawn` (normally [`NoisyFit::copies_for`]).
    #[must_use]
    pub fn perturb_column_major(&self, clean: &[f64], drawn: usize, stream: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.params.seed);
        rng.set_stream(stream);
        let sigma = self.params.sigma;
        let mut out = Vec::with_capacity(drawn * clean.len());
        for _ in 0..drawn {
            out.extend(clean.iter().map(|&x| {
                let z: f64 = StandardNormal.sample(&mut rng);
                x + sigma * z
            }));
        }
        out
    }

    /// The [`NoisyFit::copies_for`] perturbed copies of the trajectory `x` (`dim x N`, columns =
    /// states) as one `dim x (drawn N)` matrix, copy `c` in columns `c N .. (c + 1) N`.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a non-finite `x`.
    pub fn copies(&self, x: MatRef<'_, f64>, stream: u64) -> Result<Mat<f64>> {
        let (dim, n) = (x.nrows(), x.ncols());
        let mut clean = Vec::with_capacity(dim * n);
        for j in 0..n {
            clean.extend((0..dim).map(|i| x[(i, j)]));
        }
        if clean.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "trajectory of a noisy fit",
            });
        }
        let drawn = self.copies_for(n);
        let v = self.perturb_column_major(&clean, drawn, stream);
        Ok(MatRef::from_column_major_slice(&v, dim, drawn * n).to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fit(copies: usize, budget: Option<usize>) -> NoisyFit {
        NoisyFitParams {
            copies,
            sigma: 0.015,
            seed: 7,
            column_budget: budget,
        }
        .check()
        .expect("valid")
    }

    #[test]
    fn draws_are_chacha8_copy_state_component() {
        // Reference: the draw order written out with the generator directly.
        let x = Mat::from_fn(2, 5, |i, j| (i + 3 * j) as f64 * 0.1);
        let f = fit(3, None);
        let got = f.copies(x.as_ref(), 42).expect("finite");
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        rng.set_stream(42);
        for c in 0..3 {
            for j in 0..5 {
                for i in 0..2 {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    assert_eq!(got[(i, c * 5 + j)], x[(i, j)] + 0.015 * z);
                }
            }
        }
        assert_ne!(got, f.copies(x.as_ref(), 43).expect("finite"));
        assert_eq!(got, f.copies(x.as_ref(), 42).expect("finite"));
    }

    #[test]
    fn budget_rule_and_weights() {
        assert_eq!(noisy_copies(80, 10, Some(800)), 10);
        assert_eq!(noisy_copies(79, 10, Some(800)), 10);
        assert_eq!(noisy_copies(90, 10, Some(800)), 9);
        assert_eq!(noisy_copies(400, 10, Some(800)), 2);
        assert_eq!(noisy_copies(980, 10, Some(800)), 1);
        assert_eq!(noisy_copies(980, 10, None), 10);
        assert_eq!(noisy_copies(980, 0, Some(800)), 0);
        assert_eq!(fit(10, Some(800)).weight_for(80), 1.0);
        assert_eq!(fit(10, Some(800)).weight_for(400), 5.0);
        assert_eq!(fit(10, None).weight_for(400), 1.0);
    }

    #[test]
    fn rejects_bad_parameters() {
        for (sigma, budget) in [(-1.0, None), (f64::NAN, None), (0.1, Some(0))] {
            let p = NoisyFitParams {
                copies: 1,
                sigma,
                seed: 0,
                column_budget: budget,
            };
            assert!(p.check().is_err(), "{p:?}");
        }
        let x = Mat::from_fn(1, 2, |_, j| if j == 0 { f64::NAN } else { 0.0 });
        assert!(fit(1, None).copies(x.as_ref(), 0).is_err());
    }
}

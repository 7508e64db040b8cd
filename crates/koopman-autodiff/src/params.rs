//! Parameters of the differentiable fit (linfa style: [`KoopmanFitParams`] -> `check()` ->
//! [`KoopmanFitConfig`]).

use crate::error::{Error, Result};
use crate::Truncation;

/// Which factorisation computes `pinv(Y1)` in the forward pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// Cholesky of the Gram matrix when full rank is certified and it is well conditioned, else the
    /// Householder QR of `Y1^T` when full rank is certified, else the eigen-decomposition of the
    /// Gram matrix when that is accurate enough, else the thin SVD of Y1.
    /// See the crate docs for the exact tests.
    #[default]
    Auto,
    /// Always Cholesky of the m x m Gram matrix `W = Y1 Y1^T` (normal equations). Fails unless the
    /// truncation provably keeps every singular value.
    Cholesky,
    /// Always the Householder QR of `[Y1^T | Y2^T]` (backward stable, no Gram matrix). Fails
    /// unless the QR's certified singular-value bounds prove that the truncation keeps every
    /// singular value.
    Qr,
    /// Always the symmetric eigen-decomposition of the Gram matrix (no accuracy check).
    GramEigen,
    /// Always the SVD of Y1 (most accurate, slowest).
    Svd,
}

/// The factorisation that was actually used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitMethod {
    /// Cholesky of the Gram matrix (full rank).
    Cholesky,
    /// Householder QR of `Y1^T` (full rank).
    Qr,
    /// Symmetric eigen-decomposition of the Gram matrix.
    GramEigen,
    /// SVD of Y1.
    Svd,
}

/// Which derivative the backward pass returns when the truncation discards singular values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TruncatedGradient {
    /// The exact derivative of the forward map `Y1 -> Y2 pinv(trunc_r(Y1))` for the kept rank r
    /// (valid while sigma_r > sigma_{r+1}). Matches finite differences in every direction.
    #[default]
    Exact,
    /// The Golub & Pereyra (1973) constant-rank formula: the derivative of `pinv` on the manifold of
    /// rank-r matrices at `A_r` (discarded part treated as zero). Equals `Exact` when the discarded
    /// singular values are zero; more robust when the gap sigma_r - sigma_{r+1} is small.
    GolubPereyra,
}

/// Unchecked parameters of [`crate::koopman_fit_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KoopmanFitParams {
    /// Which singular values of Y1 are kept.
    pub truncation: Truncation,
    /// Forward factorisation.
    pub solver: Solver,
    /// Largest condition number `sigma_max / sigma_r` of the kept part of Y1 for which
    /// [`Solver::Auto`] uses the Gram matrix (normal equations; error about `eps * cond^2`).
    /// Default `1e3` (relative error of K below about `eps * 1e6 = 2.2e-10`).
    pub gram_max_cond: f64,
    /// Derivative used when singular values are discarded.
    pub gradient: TruncatedGradient,
}

/// Default `gram_max_cond`: normal-equation error about `eps * 1e6 = 2.2e-10` relative in K.
/// The gradient error of the Gram paths is about `eps * cond^2 * |Y2| / |Y2 - K Y1|` (the
/// residual enters through the computed K), i.e. ~1e-7 for a residual 1000x below the data.
pub const DEFAULT_GRAM_MAX_COND: f64 = 1e3;

impl KoopmanFitParams {
    /// Parameters with the given truncation and the documented defaults otherwise.
    pub fn new(truncation: Truncation) -> Self {
        Self {
            truncation,
            solver: Solver::Auto,
            gram_max_cond: DEFAULT_GRAM_MAX_COND,
            gradient: TruncatedGradient::Exact,
        }
    }

    /// Builder: set the solver.
    pub fn solver(mut self, solver: Solver) -> Self {
        self.solver = solver;
        self
    }

    /// Builder: set `gram_max_cond`.
    pub fn gram_max_cond(mut self, cond: f64) -> Self {
        self.gram_max_cond = cond;
        self
    }

    /// Builder: set the truncated-gradient convention.
    pub fn gradient(mut self, gradient: TruncatedGradient) -> Self {
        self.gradient = gradient;
        self
    }

    /// Validate.
    pub fn check(self) -> Result<KoopmanFitConfig> {
        check_truncation(self.truncation)?;
        if !(self.gram_max_cond.is_finite() && self.gram_max_cond > 1.0) {
            return Err(Error::InvalidGramMaxCond {
                value: self.gram_max_cond,
            });
        }
        Ok(KoopmanFitConfig(self))
    }
}

impl Default for KoopmanFitParams {
    /// `Truncation::default_rel()` (`RelTol(1e-10)`) and the defaults above.
    fn default() -> Self {
        Self::new(Truncation::default_rel())
    }
}

/// Validated parameters (see [`KoopmanFitParams::check`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KoopmanFitConfig(KoopmanFitParams);

impl KoopmanFitConfig {
    /// The validated parameters.
    pub fn params(&self) -> &KoopmanFitParams {
        &self.0
    }
}

/// [`Truncation::check`] (koopman-linalg's one check of a truncation) with its error mapped
/// into [`Error::InvalidTruncation`].
pub(crate) fn check_truncation(t: Truncation) -> Result<()> {
    match t.check() {
        Ok(_) => Ok(()),
        Err(koopman_linalg::Error::InvalidParameter { what, value, why }) => {
            Err(Error::InvalidTruncation {
                what: what.trim_start_matches("Truncation::"),
                value,
                expected: why.trim_start_matches("must be "),
            })
        }
        // `Truncation::check` reports nothing else; kept total rather than panicking.
        Err(_) => Err(Error::InvalidTruncation {
            what: "truncation",
            value: f64::NAN,
            expected: "a valid truncation",
        }),
    }
}

/// Number of kept values of `sigma` (sorted non-increasing) under `t`: koopman-linalg's rule
/// (exactly-zero values are never kept), so both crates agree on the rank.
pub(crate) fn kept_rank(sigma: &[f64], t: Truncation) -> usize {
    t.kept_rank(sigma)
}

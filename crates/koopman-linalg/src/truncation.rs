//! Which singular values a truncated pseudo-inverse keeps: [`Truncation`] and its default.
//! Its check, which returns this crate's [`crate::Error`] (whose `RankZero` names a
//! truncation), is in `svd`, beside the pseudo-inverse that applies it.

/// Which singular values a truncated pseudo-inverse keeps. Singular values are sorted descending,
/// `sigma_1 = sigma_max`; exactly-zero singular values are never kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Truncation {
    /// Keep `sigma_j > rel * sigma_max` (`rel` finite, `0 <= rel < 1`).
    RelTol(f64),
    /// Keep `sigma_j > abs` (`abs` finite, `>= 0`).
    AbsTol(f64),
    /// Keep the first `r >= 1` (fewer if the matrix has fewer nonzero singular values).
    Rank(usize),
}

impl Truncation {
    /// The default relative tolerance, `1e-10`.
    pub const DEFAULT_REL_TOL: f64 = 1e-10;

    /// The documented default: `RelTol(1e-10)`.
    ///
    /// Why not faer's `eps * max(m, n)` (about `2.2e-13` for a 20 x 980 snapshot matrix)? The
    /// pseudo-inverse amplifies a perturbation of relative size `delta` in the direction of `sigma_j` by
    /// `sigma_max / sigma_j`. Snapshot data carry at least rounding-level noise (`delta ~ 1e-16`, far more
    /// after an encoder in f32/f64 training), so a direction with `sigma_j / sigma_max = 2e-13` is pure
    /// noise amplified ~`5e12`x and dominates `K`. With `1e-10` the worst kept direction has relative
    /// error `<= ~1e-6` at rounding-level noise, while the signal's singular values of scaled LASA
    /// data (max |x| = 1) lie many orders of magnitude above `1e-10 sigma_max`, so nothing useful is
    /// cut. Callers wanting the classical choice can pass `RelTol(f64::EPSILON * max(m, n) as f64)`.
    pub fn default_rel() -> Self {
        Truncation::RelTol(Self::DEFAULT_REL_TOL)
    }

    /// Number of the descending singular values `s` this truncation keeps.
    pub fn kept_rank(self, s: &[f64]) -> usize {
        let nonzero = s.iter().take_while(|&&x| x > 0.0).count();
        let smax = s.first().copied().unwrap_or(0.0);
        match self {
            Truncation::RelTol(t) => s.iter().take_while(|&&x| x > t * smax && x > 0.0).count(),
            Truncation::AbsTol(t) => s.iter().take_while(|&&x| x > t && x > 0.0).count(),
            Truncation::Rank(r) => r.min(nonzero),
        }
    }
}

impl Default for Truncation {
    /// Same as [`Truncation::default_rel`].
    fn default() -> Self {
        Self::default_rel()
    }
}

//! Per-letter evaluation results, shared by every method.

use faer::MatRef;
use metrics::{LiteratureMetrics, Measured};

use crate::params::Letter;

/// The paper's two errors of one (single or aggregated noisy) reconstruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Errors {
    /// `E_pred`, measurement space (scaled units).
    pub pred: Measured,
    /// `E_lin`, the method's own observable/latent space: not comparable across methods.
    pub lin: Measured,
}

/// One letter's evaluation, filled by every method (pEDMD, aDMD, the DMP, Hankel DMD).
#[derive(Debug, Clone, PartialEq)]
pub struct LetterResult {
    /// Shape name.
    pub name: String,
    /// Training letter of the protocol's split.
    pub train: bool,
    /// Errors of the reconstruction from the true initial condition.
    pub single: Errors,
    /// Mean errors over the noisy initial conditions (diverged if any of them diverged; the
    /// count is in the `Divergence`).
    pub noisy: Errors,
    /// Literature metrics of the single reconstruction (first point = the true `x_1`, then the
    /// `T-1` predicted points) against the demonstration, in dataset units; `None` if the single
    /// reconstruction diverged.
    pub literature: Option<LiteratureMetrics>,
    /// Rank kept by the pseudo-inverse of the fit.
    pub rank: usize,
    /// Dimension of the observable/latent space (`k` monomials for pEDMD).
    pub observables: usize,
    /// Eigenvalues removed or stabilised by the filter in the single reconstruction.
    pub n_filtered: usize,
    /// Demonstration samples the reconstruction covers, from the first: the literature metrics
    /// compare this many, and the last sample `E` compares is the last of them. `T` for every
    /// method of Table 1 (aDMD over the paper's `N_d`-step horizon: `T - d`).
    pub samples: usize,
}

/// Literature metrics of a measurement-space reconstruction (`n x T`, scaled units, first column
/// the starting point) against the letter, both mapped to dataset units. `None` if the
/// reconstruction's errors diverged or a metric rejects the input (non-finite values).
#[must_use]
pub fn literature_metrics(
    letter: &Letter,
    reconstruction: MatRef<'_, f64>,
    errors: &Errors,
) -> Option<LiteratureMetrics> {
    if errors.pred.is_diverged() {
        return None;
    }
    let a = letter.scaling.invert(reconstruction);
    let b = letter.traj_dataset_units();
    LiteratureMetrics::compute(a.as_ref(), b.as_ref(), letter.dt).ok()
}

//! Per-letter evaluation results, shared by every method.

use faer::MatRef;
use koopman_linalg::{c64, FilterPolicy};
use metrics::{LiteratureMetrics, ReconstructionErrors};

use crate::params::Letter;

/// One letter's evaluation, filled by every method (pEDMD, aDMD, the DMP, Hankel DMD).
#[derive(Debug, Clone, PartialEq)]
pub struct LetterResult {
    /// Shape name.
    pub name: String,
    /// Training letter of the protocol's split.
    pub train: bool,
    /// Errors of the reconstruction from the true initial condition.
    pub single: ReconstructionErrors,
    /// Mean errors over the noisy initial conditions (diverged if any of them diverged; the
    /// count is in the `Divergence`).
    pub noisy: ReconstructionErrors,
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
    errors: &ReconstructionErrors,
) -> Option<LiteratureMetrics> {
    if errors.pred.is_diverged() {
        return None;
    }
    let a = letter.scaling.invert(reconstruction);
    let b = letter.traj_dataset_units();
    LiteratureMetrics::compute(a.as_ref(), b.as_ref(), letter.dt).ok()
}

/// One letter's evaluation: its result row and, for plots, its reconstructions and eigenvalues.
#[derive(Debug, Clone)]
pub struct Evaluated {
    /// The row every table reads.
    pub result: LetterResult,
    /// The reconstructions and eigenvalues.
    pub reconstructions: Reconstructions,
}

/// What a letter's evaluation returns besides its [`LetterResult`] (for plots): the
/// reconstructions in measurement space (scaled units, first column the starting point) and the
/// eigenvalues of `K` before and after the method's filter (empty for the DMP).
#[derive(Debug, Clone)]
pub struct Reconstructions {
    /// The single reconstruction (first column the true starting point), as used for the
    /// literature metrics.
    pub single: faer::Mat<f64>,
    /// The noisy reconstructions, one per noisy initial condition, in the sampler's order.
    pub noisy: Vec<faer::Mat<f64>>,
    /// Eigenvalues of the fitted `K` (order of `koopman_linalg::Eigen`; aDMD's stable fit: the
    /// plain pseudo-inverse fit's).
    pub eigenvalues_before: Vec<c64>,
    /// Eigenvalues after the filter policy (or of the stable fit's operator).
    pub eigenvalues_after: Vec<c64>,
}

/// The eigenvalues of `k` and of its filtered operator under `policy` (the same list for
/// [`FilterPolicy::None`]).
///
/// # Errors
/// As `koopman_linalg::eigen` and `koopman_linalg::filtered_operator`.
pub(crate) fn eigenvalue_pair(
    k: MatRef<'_, f64>,
    policy: FilterPolicy,
) -> koopman_linalg::Result<(Vec<c64>, Vec<c64>)> {
    let before = koopman_linalg::eigen(k)?.eigenvalues;
    let after = match policy {
        FilterPolicy::None => before.clone(),
        p => {
            let (kf, _) = koopman_linalg::filtered_operator(k, p)?;
            koopman_linalg::eigen(kf.as_ref())?.eigenvalues
        }
    };
    Ok((before, after))
}

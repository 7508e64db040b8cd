//! The pEDMD evaluation: polynomial eDMD fitted on each letter, its single and noisy
//! reconstructions and their errors.

use faer::Mat;
use koopman_linalg::FilterPolicy;
use metrics::NoisyFit;
use poly_edmd::{PolyEdmd, PolyEdmdModel, PolyEdmdParams};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};
use crate::result::{literature_metrics, LetterResult, Reconstructions};

mod errors;
#[cfg(test)]
mod tests;

use self::errors::{explicit_rollouts, letter_errors};

/// Evaluates polynomial eDMD of the given degree on every letter (each fitted on itself), in
/// parallel across letters: fit `K` on the letter, reconstruct `T-1` steps from `x_1` and from
/// the protocol's noisy initial conditions (stream `metrics::stream_for_name(name)`), and measure
/// `E_pred`, `E_lin` (monomial space) and the literature metrics.
///
/// The noisy aggregate is computed without rolling out each noisy initial condition: the sum
/// over them of each step's squared error equals `c` times the squared error of their mean plus
/// the centred spread `||K^m R^T||_F^2` (`R^T R` = their centred second moments), rolled out as
/// `k - 1` lifted vectors next to the mean and the single reconstruction (one `(1 + k) x k` by
/// `k x k` product per step instead of `(1 + noisy_ics) x k`). Exact up to rounding (sums of
/// squares, no cancellation). Divergence stays typed exactly: a letter whose step totals are not
/// certified far below `f64` overflow (`ProtocolParams::certified_max_step_sum`, default
/// [`CERTIFIED_MAX_STEP_SUM`](crate::CERTIFIED_MAX_STEP_SUM) = `1e250`), or whose fit is ill-conditioned
/// (`cond_r > ProtocolParams::centred_max_cond`, default [`CENTRED_MAX_COND`](crate::CENTRED_MAX_COND), where the values
/// depend on rounding whatever the route),
/// rolls out every noisy initial condition and classifies each (`metrics::aggregate_mean`), as
/// before. The single reconstruction's errors are bit-identical on both routes. A filter policy
/// other than [`FilterPolicy::None`] replaces `K` by the filtered operator first
/// (`koopman_linalg::filtered_operator`).
///
/// # Errors
/// [`Error::PolyEdmd`] for an invalid degree or a failed fit (naming the letter),
/// [`Error::Metrics`] if sampling fails.
pub fn evaluate_pedmd(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
) -> Result<Vec<LetterResult>> {
    evaluate_pedmd_fit(protocol, letters, degree, policy, PedmdFit::Clean)
}

/// How each letter's pEDMD `K` is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PedmdFit {
    /// From the letter's clean trajectory only (the paper's baseline; `PolyEdmd::fit`).
    Clean,
    /// From the clean trajectory plus the noise-augmented copies of `metrics::NoisyFit` (every
    /// component of every sample perturbed; stream `metrics::stream_for_name(name)`, the same
    /// options, draws and stacked fit as aDMD's noisy-codes fit; `PolyEdmd::fit_augmented`).
    Noisy(NoisyFit),
}

/// [`evaluate_pedmd`] with the given [`PedmdFit`].
///
/// # Errors
/// As [`evaluate_pedmd`].
pub fn evaluate_pedmd_fit(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
    fit: PedmdFit,
) -> Result<Vec<LetterResult>> {
    per_letter(protocol, letters, degree, fit, |letter, model| {
        evaluate_pedmd_letter(protocol, letter, model, policy, None)
    })
}

/// Fits polynomial eDMD of `degree` to one letter's trajectory by `fit`.
///
/// # Errors
/// As `PolyEdmd::fit` / `PolyEdmd::fit_augmented`.
pub fn fit_pedmd_letter(
    method: &PolyEdmd,
    letter: &Letter,
    fit: PedmdFit,
) -> poly_edmd::Result<PolyEdmdModel> {
    let x = letter.traj.as_ref();
    match fit {
        PedmdFit::Clean => method.fit(x),
        PedmdFit::Noisy(noisy) => {
            let copies = noisy
                .copies(x, metrics::stream_for_name(&letter.name))
                .map_err(|_| poly_edmd::Error::NonFinite { what: "trajectory" })?;
            method.fit_augmented(x, copies.as_ref(), noisy.weight_for(x.ncols()))
        }
    }
}

/// Fits polynomial eDMD of `degree` to every letter (in parallel, by `fit`) and applies `f` to
/// each fitted model; errors name the letter.
fn per_letter<T: Send>(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    fit: PedmdFit,
    f: impl Fn(&Letter, &PolyEdmdModel) -> poly_edmd::Result<T> + Sync,
) -> Result<Vec<T>> {
    let method = PolyEdmdParams::new(degree)
        .truncation(protocol.params().truncation)
        .check()
        .map_err(|source| Error::PolyEdmd {
            name: String::new(),
            source,
        })?;
    letters
        .par_iter()
        .map(|letter| {
            let pe = |source| Error::PolyEdmd {
                name: letter.name.clone(),
                source,
            };
            let model = fit_pedmd_letter(&method, letter, fit).map_err(pe)?;
            f(letter, &model).map_err(pe)
        })
        .collect()
}

/// [`evaluate_pedmd`] that also returns each letter's reconstructions and eigenvalues
/// ([`Reconstructions`]), so callers need not re-fit for plots. The [`LetterResult`]s are
/// identical to those of [`evaluate_pedmd`] (same code path); the extra cost is one explicit
/// batched rollout of the `count` noisy initial conditions (stored) and one `k x k`
/// eigen-decomposition per letter.
///
/// # Errors
/// As [`evaluate_pedmd`]; eigen-decomposition errors (as [`Error::PolyEdmd`]).
pub fn evaluate_pedmd_with_reconstructions(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
) -> Result<Vec<(LetterResult, Reconstructions)>> {
    evaluate_pedmd_with_reconstructions_fit(protocol, letters, degree, policy, PedmdFit::Clean)
}

/// [`evaluate_pedmd_with_reconstructions`] with the given [`PedmdFit`].
///
/// # Errors
/// As [`evaluate_pedmd_with_reconstructions`].
pub fn evaluate_pedmd_with_reconstructions_fit(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
    fit: PedmdFit,
) -> Result<Vec<(LetterResult, Reconstructions)>> {
    per_letter(protocol, letters, degree, fit, |letter, model| {
        let mut recon = Reconstructions {
            single: Mat::zeros(0, 0),
            noisy: Vec::new(),
            eigenvalues_before: Vec::new(),
            eigenvalues_after: Vec::new(),
        };
        let result = evaluate_pedmd_letter(protocol, letter, model, policy, Some(&mut recon))?;
        Ok((result, recon))
    })
}

fn evaluate_pedmd_letter(
    protocol: &Protocol,
    letter: &Letter,
    model: &PolyEdmdModel,
    policy: FilterPolicy,
    recon: Option<&mut Reconstructions>,
) -> poly_edmd::Result<LetterResult> {
    let x = letter.traj.as_ref();
    let (n, t) = (x.nrows(), x.ncols());
    let steps = t - 1;
    let dict = &model.dictionary;
    let k = dict.len();
    let truth_g = dict.lift(x.subcols(1, steps))?;
    let noisy_ics = protocol
        .sampler()
        .sample_column(x, 0, metrics::stream_for_name(&letter.name))
        .expect("letter trajectories are finite and non-empty");
    // Filtering = rolling out the filtered operator K_f, so every policy runs the same way.
    let (filtered, n_filtered) = model.with_filter(policy)?;
    let x1: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
    // The same computation with or without `recon`, so both public functions return identical
    // results; the stored noisy reconstructions come from a separate explicit rollout.
    let errors = letter_errors(
        protocol.params(),
        &filtered,
        &x1,
        noisy_ics.as_ref(),
        truth_g.as_ref(),
    )?;
    let literature = literature_metrics(letter, errors.single_traj.as_ref(), &errors.single);
    if let Some(r) = recon {
        r.noisy = explicit_rollouts(&filtered, noisy_ics.as_ref(), steps)?;
        // Eigenvalues of K before and after the policy (one eigen-decomposition of k x k).
        let z0 = model.dictionary.lift_point(&x1)?;
        let f = koopman_linalg::filtered_rollout(model.k(), &z0, 1, policy)?;
        r.eigenvalues_before = f.eigenvalues_before;
        r.eigenvalues_after = f.eigenvalues_after;
        r.single = errors.single_traj;
    }
    Ok(LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: errors.single,
        noisy: errors.noisy,
        literature,
        rank: model.fit.rank,
        observables: k,
        n_filtered,
        samples: t,
    })
}

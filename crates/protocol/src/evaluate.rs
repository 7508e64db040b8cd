//! Per-letter evaluation results (shared by every method) and the pEDMD evaluation.

use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use metrics::{BatchErrorAccumulator, LiteratureMetrics, Measured};
use poly_edmd::{PolyEdmdModel, PolyEdmdParams};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};

/// The paper's two errors of one (single or aggregated noisy) reconstruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Errors {
    /// `E_pred`, measurement space (scaled units).
    pub pred: Measured,
    /// `E_lin`, the method's own observable/latent space: not comparable across methods.
    pub lin: Measured,
}

/// One letter's evaluation, filled by any method (pEDMD here, aDMD elsewhere).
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
}

fn col(m: MatRef<'_, f64>, j: usize) -> &[f64] {
    m.col(j)
        .try_as_col_major()
        .expect("faer Mat columns are contiguous")
        .as_slice()
}

/// Evaluates polynomial eDMD of the given degree on every letter (each fitted on itself), in
/// parallel across letters: fit `K` on the letter, reconstruct `T-1` steps from `x_1` and from
/// the protocol's noisy initial conditions (stream `metrics::stream_for_name(name)`), and measure
/// `E_pred`, `E_lin` (monomial space) and the literature metrics.
///
/// The single and all noisy reconstructions run as one batched rollout (one
/// `(1 + noisy_ics) x k` by `k x k` product per step); a filter policy other than [`FilterPolicy::None`]
/// replaces `K` by the filtered operator first (`koopman_linalg::filtered_operator`).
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
            let model = method.fit(letter.traj.as_ref()).map_err(pe)?;
            evaluate_pedmd_letter(protocol, letter, &model, policy).map_err(pe)
        })
        .collect()
}

fn evaluate_pedmd_letter(
    protocol: &Protocol,
    letter: &Letter,
    model: &PolyEdmdModel,
    policy: FilterPolicy,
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
    let count = noisy_ics.ncols();
    // Column 0: the true x_1; columns 1..=count: the noisy initial conditions.
    let x0 = Mat::from_fn(n, count + 1, |i, j| {
        if j == 0 {
            x[(i, 0)]
        } else {
            noisy_ics[(i, j - 1)]
        }
    });
    let mut lin = BatchErrorAccumulator::new(count + 1);
    let mut pred = BatchErrorAccumulator::new(count + 1);
    // The single reconstruction in measurement space, starting with the true x_1.
    let mut single = Mat::<f64>::zeros(n, t);
    for i in 0..n {
        single[(i, 0)] = x[(i, 0)];
    }
    let lr = dict.linear_rows();
    // Filtering = rolling out the filtered operator K_f, so every policy runs batched.
    let (filtered, n_filtered) = model.with_filter(policy)?;
    // z is (1 + count) x k: one reconstruction per row.
    filtered.rollout_batch(x0.as_ref(), steps, |m, z| {
        let g = col(truth_g.as_ref(), m - 1);
        lin.push(z, g);
        pred.push(z.subcols(lr.start, n), &g[lr.clone()]);
        for i in 0..n {
            single[(i, m)] = z[(0, lr.start + i)];
        }
    })?;
    let (lin, pred) = (lin.finish(), pred.finish());
    let single_errors = Errors {
        pred: pred[0],
        lin: lin[0],
    };
    let noisy = Errors {
        pred: metrics::aggregate_mean(&pred[1..]),
        lin: metrics::aggregate_mean(&lin[1..]),
    };
    let literature = literature_metrics(letter, single.as_ref(), &single_errors);
    Ok(LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: single_errors,
        noisy,
        literature,
        rank: model.fit.rank,
        observables: k,
        n_filtered,
    })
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

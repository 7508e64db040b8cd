//! The DMP baseline on the protocol's letters: one discrete DMP per letter, fitted on the letter
//! itself.

use faer::{Mat, MatRef};
use metrics::ReconstructionErrors;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};
use crate::result::{literature_metrics, Evaluated, LetterResult, Reconstructions};

/// Evaluates the DMP baseline on every letter (in parallel, results in the letters' order): one
/// DMP per letter fitted on the letter itself (its own goal = the letter's last point, the
/// origin), reconstructing `x_2 .. x_T` from `x_1` and from the protocol's noisy initial
/// conditions (stream `metrics::stream_for_name(name)`, the same draws as pEDMD). `E_lin` does
/// not apply: both errors hold `E_pred`; rank and observables 0, no eigenvalues.
///
/// # Errors
/// [`Error::Dmp`] (fit) or [`Error::Metrics`] (sampling), naming the letter.
pub fn evaluate_dmp(
    protocol: &Protocol,
    letters: &[Letter],
    params: &dmp::ValidDmpParams,
) -> Result<Vec<Evaluated>> {
    letters
        .par_iter()
        .map(|letter| dmp_letter(protocol, letter, params))
        .collect()
}

/// One letter's DMP fit, reconstructions and errors.
fn dmp_letter(
    protocol: &Protocol,
    letter: &Letter,
    params: &dmp::ValidDmpParams,
) -> Result<Evaluated> {
    let x = letter.traj.as_ref();
    let steps = x.ncols() - 1;
    let truth = x.subcols(1, steps);
    let dmp = dmp::Dmp::fit(x, letter.dt, params).map_err(|source| Error::Dmp {
        name: letter.name.clone(),
        source,
    })?;
    let x1 = column(x, 0);
    let single_pred = dmp.reconstruct(&x1, steps);
    let single_err = metrics::e_pred(single_pred.as_ref(), truth);
    let ics = protocol
        .sampler()
        .sample(&x1, metrics::stream_for_name(&letter.name))
        .map_err(|source| Error::Metrics {
            name: letter.name.clone(),
            source,
        })?;
    let mut noisy_errs = Vec::with_capacity(ics.ncols());
    let mut noisy = Vec::with_capacity(ics.ncols());
    for j in 0..ics.ncols() {
        let ic = column(ics.as_ref(), j);
        let pred = dmp.reconstruct(&ic, steps);
        noisy_errs.push(metrics::e_pred(pred.as_ref(), truth));
        noisy.push(with_start(&ic, pred.as_ref()));
    }
    let single = with_start(&x1, single_pred.as_ref());
    let single_errors = ReconstructionErrors::both(single_err);
    let literature = literature_metrics(letter, single.as_ref(), &single_errors);
    let result = LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: single_errors,
        noisy: ReconstructionErrors::both(metrics::aggregate_mean(&noisy_errs)),
        literature,
        rank: 0,
        observables: 0,
        n_filtered: 0,
        samples: x.ncols(),
    };
    Ok(Evaluated {
        result,
        reconstructions: Reconstructions {
            single,
            noisy,
            eigenvalues_before: Vec::new(),
            eigenvalues_after: Vec::new(),
        },
    })
}

/// Column `j` of `m`.
fn column(m: MatRef<'_, f64>, j: usize) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, j)]).collect()
}

/// `x1` then the `n x steps` prediction: the reconstruction with its starting point.
fn with_start(x1: &[f64], predicted: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(predicted.nrows(), predicted.ncols() + 1, |i, j| {
        if j == 0 {
            x1[i]
        } else {
            predicted[(i, j - 1)]
        }
    })
}

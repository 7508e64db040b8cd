//! The Hankel DMD baseline: DMD on each letter's own delay windows, no encoder.

use faer::{Mat, MatRef};
use koopman_linalg::{FitRoute, GramRoute};
use metrics::{DelayWindows, Measured, NoisyFit, Observables, ReconstructionErrors};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};
use crate::result::{Evaluated, LetterResult, Reconstructions};

/// How each letter's Hankel DMD `K` is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HankelDmd {
    /// `Some`: the clean pairs plus those of the noise-augmented copies of the delay windows
    /// (`metrics::NoisyFit`, stream `metrics::stream_for_name(name)`, the same draws and stacked
    /// fit as aDMD's and pEDMD's noisy fits: in effect a ridge regression); `None`: the clean
    /// pairs only.
    pub noisy: Option<NoisyFit>,
    /// `Some(rho_max)`: the stable fit of the same pairs (`koopman_linalg::fit_dmd_stable_from`,
    /// spectral radius at most `rho_max`); `None`: the plain fit.
    pub stable_rho_max: Option<f64>,
}

/// Evaluates the Hankel DMD baseline on every letter (in parallel, results in the letters'
/// order): `K = X2 pinv(X1)` on the letter's own delay windows ([`DelayWindows`], `n (d + 1)`
/// dimensions, the protocol's delays and truncation), rolled out from the first window (and the
/// protocol's noisy ones), read through the first `n` rows. `E_lin` is not computed: the delay
/// space is the state space, so both errors hold `E_pred`; no literature metrics, rank 0.
///
/// # Errors
/// [`Error::Delay`] (embedding), [`Error::Metrics`] (noise draws, sampling, a window of the wrong
/// size) or [`Error::Linalg`] (fit, stable fit), each naming the letter.
pub fn evaluate_hankel_dmd(
    protocol: &Protocol,
    letters: &[Letter],
    method: &HankelDmd,
) -> Result<Vec<LetterResult>> {
    Ok(evaluate_hankel_reconstructions(protocol, letters, method)?
        .into_iter()
        .map(|e| e.result)
        .collect())
}

/// [`evaluate_hankel_dmd`] with each letter's reconstructions (the first `n` rows of each
/// rollout after the starting window's oldest sample; no eigenvalues).
///
/// # Errors
/// As [`evaluate_hankel_dmd`].
pub(crate) fn evaluate_hankel_reconstructions(
    protocol: &Protocol,
    letters: &[Letter],
    method: &HankelDmd,
) -> Result<Vec<Evaluated>> {
    letters
        .par_iter()
        .map(|letter| hankel_letter(protocol, letter, method))
        .collect()
}

/// One letter: lift, fit, roll out the single and the noisy starts, score.
fn hankel_letter(protocol: &Protocol, letter: &Letter, method: &HankelDmd) -> Result<Evaluated> {
    let me = |source| Error::Metrics {
        name: letter.name.clone(),
        source,
    };
    let x = letter.traj.as_ref();
    let xd = lift(protocol, letter)?;
    let stream = metrics::stream_for_name(&letter.name);
    let k = fit(protocol, letter, method, xd.as_ref(), stream)?;
    let noisy_starts = protocol
        .sampler()
        .sample_column(xd.as_ref(), 0, stream)
        .map_err(me)?;
    let steps = xd.ncols() - 1;
    let (single_err, single) = roll_out_and_score(k.as_ref(), xd.as_ref(), 0, x, steps);
    let (noisy_errors, noisy): (Vec<Measured>, Vec<Mat<f64>>) = (0..noisy_starts.ncols())
        .map(|j| roll_out_and_score(k.as_ref(), noisy_starts.as_ref(), j, x, steps))
        .unzip();
    let result = LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: ReconstructionErrors::both(single_err),
        noisy: ReconstructionErrors::both(metrics::aggregate_mean(&noisy_errors)),
        literature: None,
        rank: 0,
        observables: xd.nrows(),
        n_filtered: 0,
        samples: xd.ncols(),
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

/// The letter's observables: its delay windows through [`DelayWindows`] (the identity).
fn lift(protocol: &Protocol, letter: &Letter) -> Result<Mat<f64>> {
    let windows = delay_coordinates::embed(letter.traj.as_ref(), protocol.params().delays)
        .map_err(|source| Error::Delay {
            name: letter.name.clone(),
            source,
        })?;
    let g = DelayWindows {
        dim: windows.nrows(),
    };
    g.lift(windows.as_ref()).map_err(|source| Error::Metrics {
        name: letter.name.clone(),
        source,
    })
}

/// `K` of the windows `xd`: the clean (or noise-augmented) pairs by the Gram route, then the
/// stable fit if asked for.
fn fit(
    protocol: &Protocol,
    letter: &Letter,
    method: &HankelDmd,
    xd: MatRef<'_, f64>,
    stream: u64,
) -> Result<Mat<f64>> {
    let le = |source| Error::Linalg {
        name: letter.name.clone(),
        source,
    };
    let (copies, weight) = match &method.noisy {
        Some(f) => (
            f.copies(xd, stream).map_err(|source| Error::Metrics {
                name: letter.name.clone(),
                source,
            })?,
            f.weight_for(xd.ncols()),
        ),
        None => (Mat::zeros(xd.nrows(), 0), 1.0),
    };
    let fit = koopman_linalg::fit_dmd_augmented(
        xd,
        copies.as_ref(),
        weight,
        protocol.params().truncation,
        FitRoute::Gram,
        GramRoute::default(),
    )
    .map_err(le)?;
    Ok(match method.stable_rho_max {
        Some(rho_max) => {
            koopman_linalg::fit_dmd_stable_from(&fit.fit, fit.y1.as_ref(), fit.y2.as_ref(), rho_max)
                .map_err(le)?
                .k
        }
        None => fit.fit.k,
    })
}

/// Rolls `K` out `steps` steps from column `j` of `starts`, reads the first `n` rows (the
/// windows' oldest sample) and scores them against `x_2 .. x_{steps + 1}`; returns the error and
/// the reconstruction (`n x (steps + 1)`, first column the start's oldest sample).
fn roll_out_and_score(
    k: MatRef<'_, f64>,
    starts: MatRef<'_, f64>,
    j: usize,
    x: MatRef<'_, f64>,
    steps: usize,
) -> (Measured, Mat<f64>) {
    let n = x.nrows();
    let z0: Vec<f64> = (0..starts.nrows()).map(|i| starts[(i, j)]).collect();
    let r = koopman_linalg::rollout(k, &z0, steps);
    let mut acc = metrics::ErrorAccumulator::new();
    for s in 0..steps {
        let pred: Vec<f64> = (0..n).map(|i| r[(i, s)]).collect();
        let truth: Vec<f64> = (0..n).map(|i| x[(i, s + 1)]).collect();
        acc.push(&pred, &truth);
    }
    let reconstruction = Mat::from_fn(
        n,
        steps + 1,
        |i, c| {
            if c == 0 {
                z0[i]
            } else {
                r[(i, c - 1)]
            }
        },
    );
    (acc.finish(), reconstruction)
}

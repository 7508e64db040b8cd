//! The Hankel DMD baseline: DMD on each letter's own delay windows, no encoder.

use faer::Mat;
use koopman_linalg::{FitRoute, GramRoute};
use metrics::{DelayWindows, NoisyFit, Observables};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};
use crate::result::{Errors, LetterResult};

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
    letters
        .par_iter()
        .map(|letter| hankel_letter(protocol, letter, method))
        .collect()
}

fn hankel_letter(protocol: &Protocol, letter: &Letter, method: &HankelDmd) -> Result<LetterResult> {
    let name = || letter.name.clone();
    let me = |source| Error::Metrics {
        name: name(),
        source,
    };
    let le = |source| Error::Linalg {
        name: name(),
        source,
    };
    let delays = protocol.params().delays;
    let x = letter.traj.as_ref();
    let n = x.nrows();
    let windows = delay_coordinates::embed(x, delays).map_err(|source| Error::Delay {
        name: name(),
        source,
    })?;
    let g = DelayWindows {
        dim: windows.nrows(),
    };
    let xd = g.lift(windows.as_ref()).map_err(me)?;
    let steps = xd.ncols() - 1;
    let stream = metrics::stream_for_name(&letter.name);
    let (copies, weight) = match &method.noisy {
        Some(f) => (
            f.copies(xd.as_ref(), stream).map_err(me)?,
            f.weight_for(xd.ncols()),
        ),
        None => (Mat::zeros(xd.nrows(), 0), 1.0),
    };
    let fit = koopman_linalg::fit_dmd_augmented(
        xd.as_ref(),
        copies.as_ref(),
        weight,
        protocol.params().truncation,
        FitRoute::Gram,
        GramRoute::default(),
    )
    .map_err(le)?;
    let k = match method.stable_rho_max {
        Some(rho_max) => {
            koopman_linalg::fit_dmd_stable_from(&fit.fit, fit.y1.as_ref(), fit.y2.as_ref(), rho_max)
                .map_err(le)?
                .k
        }
        None => fit.fit.k,
    };
    let noisy = protocol
        .sampler()
        .sample_column(xd.as_ref(), 0, stream)
        .map_err(me)?;
    let error_of = |z0: Vec<f64>| {
        let r = koopman_linalg::rollout(k.as_ref(), &z0, steps);
        let mut acc = metrics::ErrorAccumulator::new();
        for s in 0..steps {
            let pred: Vec<f64> = (0..n).map(|i| r[(i, s)]).collect();
            let truth: Vec<f64> = (0..n).map(|i| x[(i, s + 1)]).collect();
            acc.push(&pred, &truth);
        }
        acc.finish()
    };
    let col = |m: &Mat<f64>, j: usize| (0..m.nrows()).map(|i| m[(i, j)]).collect();
    let single = error_of(col(&xd, 0));
    let noisy_errors: Vec<metrics::Measured> = (0..noisy.ncols())
        .map(|j| error_of(col(&noisy, j)))
        .collect();
    let noisy = metrics::aggregate_mean(&noisy_errors);
    Ok(LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: Errors {
            pred: single,
            lin: single,
        },
        noisy: Errors {
            pred: noisy,
            lin: noisy,
        },
        literature: None,
        rank: 0,
        observables: g.dim(),
        n_filtered: 0,
        samples: xd.ncols(),
    })
}

//! The observables of a demo: the codes of its delay states (clean and noisy copies) with the
//! state rows appended, encoded concurrently.

use autoencoder::Autoencoder;
use candle_core::Tensor;
use faer::{Mat, MatRef};

use crate::config::EvalConfig;
use crate::eval::{Horizon, Readout};
use crate::{Error, Result};

/// The observables of delay states (`n_d x N`, columns = delay states): their codes `Phi(x^(d))`
/// (`m x N`) with the first `state_rows` rows of each delay state appended below
/// (`(m + state_rows) x N`; `state_rows = 0`: the codes alone). [`Readout::StateInclusive`] uses
/// `state_rows = n`, the state dimension ([`Readout::state_rows`]).
///
/// # Errors
/// Encoder errors (non-finite input).
///
/// # Panics
/// If `delay_states` does not have the encoder's input dimension as rows, or `state_rows`
/// exceeds it (caller bug).
#[track_caller]
pub fn observables(
    model: &Autoencoder,
    delay_states: MatRef<'_, f64>,
    state_rows: usize,
) -> Result<Mat<f64>> {
    observables_of(model, delay_states, StateRows::oldest(state_rows))
}

/// [`observables`] with the state rows `state.first .. state.first + state.count`.
#[track_caller]
pub(super) fn observables_of(
    model: &Autoencoder,
    delay_states: MatRef<'_, f64>,
    state: StateRows,
) -> Result<Mat<f64>> {
    assert!(
        state.first + state.count <= delay_states.nrows(),
        "observables: state rows {}..{} asked of {}-dimensional delay states",
        state.first,
        state.first + state.count,
        delay_states.nrows()
    );
    let codes = model.encode_mat(delay_states)?;
    let m = codes.nrows();
    Ok(Mat::from_fn(
        m + state.count,
        delay_states.ncols(),
        |i, j| {
            if i < m {
                codes[(i, j)]
            } else {
                delay_states[(state.first + i - m, j)]
            }
        },
    ))
}

/// Default column budget of [`noisy_copies`](metrics::noisy_copies) used by the `kdmp` tool (`--noisy-columns`;
/// `EvalConfig::noisy_fit_column_budget`): the protocol's 10 noisy copies of 80 delay states
/// (LASA at T = 100, d = 20).
pub const DEFAULT_NOISY_COLUMN_BUDGET: usize = 800;

/// The noisy-fit options of an evaluation configuration as the shared [`metrics::NoisyFit`]
/// (`noisy_fit_draws` copies of sigma `noisy_fit_sigma`, seed `noisy_fit_seed`, budget
/// `noisy_fit_column_budget`): the one owner of the noise-augmented copies, which pEDMD's and
/// the Hankel DMD baseline's noisy fits draw from the same options.
///
/// # Errors
/// [`Error::InvalidConfig`] for a non-finite or negative `noisy_fit_sigma`.
pub fn noisy_fit(noisy: &EvalConfig) -> Result<metrics::NoisyFit> {
    metrics::NoisyFitParams {
        copies: noisy.noisy_fit_draws,
        sigma: noisy.noisy_fit_sigma,
        seed: noisy.noisy_fit_seed,
        column_budget: noisy.noisy_fit_column_budget,
    }
    .check()
    .map_err(|_| Error::InvalidConfig {
        field: "eval.noisy_fit_sigma",
        value: noisy.noisy_fit_sigma.to_string(),
        reason: "must be finite and >= 0",
    })
}

/// Where the appended state rows of the observables come from: `count` rows of each delay state
/// starting at row `first` (`first = 0`: the window's oldest sample; `n d`: its newest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateRows {
    /// Rows appended (0: the codes alone).
    pub count: usize,
    /// First row of the delay state appended.
    pub first: usize,
}

impl StateRows {
    /// No state rows: the codes alone.
    #[must_use]
    pub fn none() -> Self {
        Self { count: 0, first: 0 }
    }

    /// `count` rows from the window's oldest sample (row 0).
    #[must_use]
    pub fn oldest(count: usize) -> Self {
        Self { count, first: 0 }
    }

    /// The state rows a readout and horizon use for an `n`-dimensional state with `delays`
    /// delays: [`Readout::state_rows`]`(n)` rows, from the sample [`Horizon::lag`] of each
    /// window (none for the readouts that decode).
    #[must_use]
    pub fn of(readout: Readout, horizon: Horizon, n: usize, delays: usize) -> Self {
        let count = readout.state_rows(n);
        Self {
            count,
            first: if count > 0 {
                horizon.lag(delays) * n
            } else {
                0
            },
        }
    }
}

/// A letter's codes, the clean ones and those of the noise-augmented copies.
pub(super) struct Codes {
    /// Column-major `m x n`: the clean codes.
    pub(super) clean: Vec<f64>,
    /// Column-major `m x (copies n)`: copy `c`'s codes in columns `c n .. (c + 1) n`.
    pub(super) noisy: Vec<f64>,
    pub(super) m: usize,
    pub(super) n: usize,
    /// Weight of each noisy copy's pairs (`draws / copies`, exactly 1 without a budget).
    pub(super) weight: f64,
}

impl Codes {
    /// Block 0: the clean codes; block `c >= 1`: those of copy `c`.
    #[cfg(test)]
    pub(super) fn block(&self, b: usize) -> MatRef<'_, f64> {
        let len = self.m * self.n;
        let slice = if b == 0 {
            &self.clean[..]
        } else {
            &self.noisy[(b - 1) * len..b * len]
        };
        MatRef::from_column_major_slice(slice, self.m, self.n)
    }

    pub(super) fn clean(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.clean, self.m, self.n)
    }

    pub(super) fn copies(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.noisy, self.m, self.noisy.len() / self.m.max(1))
    }
}

/// Encodes states given as rows (`rows.len() / nd` states of `nd` values): the encoder's output,
/// row-major `states x m`, which is the column-major `m x states` code matrix. With
/// `state.count > 0` each state's values `state.first .. state.first + state.count` are
/// appended to its code (`m + state.count` observables).
pub(super) fn encode_rows(
    model: &Autoencoder,
    rows: Vec<f64>,
    nd: usize,
    state: StateRows,
) -> Result<Vec<f64>> {
    let states = rows.len() / nd;
    let heads: Vec<f64> = if state.count > 0 {
        rows.chunks_exact(nd)
            .flat_map(|r| r[state.first..state.first + state.count].iter().copied())
            .collect()
    } else {
        Vec::new()
    };
    let t = Tensor::from_vec(rows, (states, nd), model.device())?;
    let mut codes: Vec<f64> = model.encode(&t)?.flatten_all()?.to_vec1()?;
    if state.count > 0 {
        let m = codes.len() / states;
        codes = codes
            .chunks_exact(m)
            .zip(heads.chunks_exact(state.count))
            .flat_map(|(c, h)| c.iter().chain(h).copied())
            .collect();
    }
    Ok(codes)
}

/// Encodes the clean delay states and `copies` noisy copies (drawn by [`noisy_fit`]'s
/// `metrics::NoisyFit` on `stream`: copy by copy, state by state, component by component),
/// written straight into the encoder's row layout: the clean states in one encoder call and the
/// noise draws and all copies in a second, the two forked with `rayon::join` on the caller's
/// current pool (one thread: one after the other; see [`FIT_THREADS`]). Each call sees the same
/// input whatever the threads, so the codes are deterministic.
#[allow(clippy::too_many_arguments)]
#[track_caller]
pub(super) fn encode_blocks(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    draws: usize,
    noisy: &EvalConfig,
    stream: u64,
    weight: f64,
    state: StateRows,
) -> Result<Codes> {
    let (nd, n) = (traj_delay.nrows(), traj_delay.ncols());
    assert_eq!(
        nd,
        model.config().get().input_dim,
        "fit: the delay states have {nd} rows, the encoder takes {}",
        model.config().get().input_dim
    );
    let sampler = if draws > 0 {
        Some(noisy_fit(noisy)?)
    } else {
        None
    };
    let mut clean = Vec::with_capacity(n * nd);
    for j in 0..n {
        clean.extend(traj_delay.col(j).iter().copied());
    }
    if !clean.iter().all(|v| v.is_finite()) {
        return Err(autoencoder::Error::NonFinite {
            what: "input matrix",
        }
        .into());
    }
    let (clean_codes, noisy_codes) = match sampler {
        None => (encode_rows(model, clean, nd, state)?, Vec::new()),
        Some(s) => {
            let (a, b) = rayon::join(
                || encode_rows(model, clean.clone(), nd, state),
                || {
                    encode_rows(
                        model,
                        s.perturb_column_major(&clean, draws, stream),
                        nd,
                        state,
                    )
                },
            );
            (a?, b?)
        }
    };
    let m = clean_codes.len() / n;
    Ok(Codes {
        clean: clean_codes,
        noisy: noisy_codes,
        m,
        n,
        weight,
    })
}

/// Width of the fit's fork: the encoding of a demo's clean states and that of its noisy copies
/// are two tasks forked with `rayon::join` on the caller's current rayon pool
/// ([`ValidDemoFitParams::fit`](crate::ValidDemoFitParams::fit)), so a pool of more threads gives
/// one fit no more speed (it can still run several fits at once). The library owns no threads:
/// on a one-thread pool (programs that start with `RAYON_NUM_THREADS=1`, such as `kdmp`) the two
/// calls run one after the other; the programs that want them concurrent build a pool of this
/// many threads and run their fits inside it (`rayon::ThreadPool::install`: `kdmp eval`, Python's
/// `Model.eval`, xtask's letter loops). The codes do not depend on the threads.
pub const FIT_THREADS: usize = 2;

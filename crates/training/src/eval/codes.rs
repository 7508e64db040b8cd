//! The observables of a demo: the codes of its delay states (clean and noisy copies) with the
//! state rows appended, encoded concurrently.

use autoencoder::Autoencoder;
use candle_core::Tensor;
use faer::{Mat, MatRef};

use super::settings::{noisy_fit, StateRows};
use crate::config::EvalConfig;
use crate::Result;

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

/// Encodes the clean delay states and `copies` noisy copies (drawn by [`noisy_fit`](crate::eval::noisy_fit)'s
/// `metrics::NoisyFit` on `stream`: copy by copy, state by state, component by component),
/// written straight into the encoder's row layout: the clean states in one encoder call and the
/// noise draws and all copies in a second, the two forked with `rayon::join` on the caller's
/// current pool (one thread: one after the other; see [`FIT_THREADS`](crate::eval::FIT_THREADS)). Each call sees the same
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

/// The frozen encoder as the aDMD evaluation's [`metrics::Observables`]: the codes `Phi(x^(d))`
/// of delay windows, with the `state` rows of each window appended (state-inclusive, see
/// [`StateRows`]; [`StateRows::none`](crate::StateRows::none): the codes alone).
#[derive(Debug, Clone, Copy)]
pub struct EncoderObservables<'a> {
    /// The frozen encoder.
    pub model: &'a Autoencoder,
    /// The delay-window rows appended to each code.
    pub state: StateRows,
}

impl metrics::Observables for EncoderObservables<'_> {
    type Error = crate::Error;

    fn input_dim(&self) -> usize {
        self.model.config().get().input_dim
    }

    fn dim(&self) -> usize {
        self.model.config().get().latent_dim + self.state.count
    }

    /// The codes with the state rows appended, `dim() x N` (as [`observables`]).
    ///
    /// # Errors
    /// `Error::Metrics` (`ShapeMismatch`) if `states` does not have `input_dim()` rows or the
    /// state rows exceed them; encoder errors (non-finite input).
    fn lift(&self, states: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let rows = self.input_dim();
        if states.nrows() != rows || self.state.first + self.state.count > rows {
            return Err(metrics::Error::ShapeMismatch {
                what: "encoder observables: delay windows",
                a_rows: states.nrows(),
                a_cols: states.ncols(),
                b_rows: rows,
                b_cols: states.ncols(),
            }
            .into());
        }
        observables_of(self.model, states, self.state)
    }
}

//! Evaluation with the frozen encoder: every letter (trained on or not) gets its own `K` from one
//! pseudo-inverse of its own latent codes, then the paper's single and noisy reconstructions.
//!
//! For a letter with delay states `x^(d)_1..x^(d)_N`:
//! 1. codes `Y = Phi(X^(d))` (`m x N`), and `K = Y2 pinv(Y1)` (koopman-linalg, truncated SVD) from
//!    either the clean codes ([`KFit::Clean`]) or the clean codes plus `draws` noise-augmented copies
//!    of the letter (`N(0, sigma^2)` on every delay-state component, as in training), their shifted
//!    pairs stacked side by side ([`KFit::NoisyCodes`]);
//!    Or, with [`EvalSettings::stable_rho_max`] set, the *stable* fit of the same snapshot pairs
//!    (`koopman_linalg::fit_dmd_stable`: eigenvalues clipped to the radius and re-fitted by
//!    constrained least squares, so `rho(K) <= rho_max` by construction; when the plain `K`
//!    already has `rho <= rho_max` it is returned at once, decided from its eigenvalues alone).
//!    The noisy copies are drawn by `metrics::NoisyFit` ([`noisy_fit`]) and the stacked fit is
//!    `koopman_linalg::fit_dmd_augmented`, the one owner of both for every method (pEDMD's
//!    `[noisy fit]` rows and the study's Hankel DMD call the same code). The stacked pairs are
//!    never formed when they need not be: `G = sum_c w_c Y1_c Y1_c^T` and
//!    `C = sum_c w_c Y2_c Y1_c^T` are accumulated block by block and the fit runs on the
//!    equivalent `m x m` pair `(L, C L^{-T})`, `G = L L^T`, whenever the computed conditioning
//!    certifies it ([`GRAM_MIN_RCOND`]; E_pred of the protocol evaluation agrees with the stack's
//!    to <= 1e-11 relative, up to 1e-7 where the stable fit clips, its iterative solver
//!    amplifying the difference within its tolerance); otherwise the truncated SVD of the stack
//!    (the reference algorithm, [`FitRoute::Stack`]). The clean states and all copies are
//!    encoded in two encoder calls run concurrently ([`FIT_THREADS`]); the noise stream is drawn
//!    copy by copy, state by state, component by component, so the codes are deterministic and
//!    independent of the threads;
//!    With `EvalConfig::noisy_fit_column_budget` (default none; the `kdmp` tool sets
//!    [`DEFAULT_NOISY_COLUMN_BUDGET`]) a letter of `N` states draws only
//!    `k = `[`noisy_copies`]`(N, draws, budget)` copies, each weighted `w_c = draws / k` (the
//!    clean block has weight 1), so the noisy pairs keep the weight of `draws` copies; without a
//!    budget, or when `k = draws` (the protocol at T = 100), `w_c = 1` and exactly `draws` copies;
//!    With [`Readout::StateInclusive`] the observables are the codes plus the current state,
//!    `z = [Phi(x^(d)); x]` (the first `n` rows of the delay state appended to its code, clean or
//!    noisy alike), and every step above runs on them unchanged (`K` is `(m + n) x (m + n)`);
//! 2. optionally the eigenmode filter (`FilterPolicy`), applied to `K` once
//!    (`koopman_linalg::filtered_operator`, so every initial condition shares it);
//! 3. `z_m = K^m Phi(x^(d)_1)`, `m = 1..N-1`, and the measurement-space prediction
//!    `h(Psi(z_m))` = the first `n` rows of `Psi(z_m)` (or the [`Readout`]'s map; for
//!    [`Readout::StateInclusive`] the state rows of `z_m`, no decoder);
//! 4. `E_pred = sum_m mse(h(Psi(z_m)), x_{m+1})` and `E_lin = sum_m mse(z_m, Phi(x^(d)_{m+1}))`
//!    (metrics crate); the noisy versions average over the protocol's noisy initial conditions
//!    (every component of `x^(d)_1` perturbed, stream `metrics::stream_for_name(name)`).
//!
//! Steps 3 and 4 as written are the paper's `N_d`-step horizon ([`Horizon::Windows`], the state =
//! each window's oldest sample, [`evaluate_letter`]); Table 1 uses [`Horizon::Demo`]
//! ([`evaluate_letter_over`]): the state is each window's newest sample, so the reconstruction
//! (the first window's samples, then the predictions) covers all `T` samples, as pEDMD's does.

use autoencoder::Autoencoder;
use candle_core::Tensor;
use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, FilterPolicy, StableFit, Truncation};
use metrics::{ErrorAccumulator, Measured};
use protocol::{Errors, Letter, LetterResult, Protocol};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::EvalConfig;
use crate::{Error, Result};

/// Which codes `K` is fitted from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum KFit {
    /// The letter's clean codes only: `Y1 = Y[:, 0..N-1]`, `Y2 = Y[:, 1..N]`.
    Clean,
    /// The clean pairs plus the pairs of `draws` noise-augmented copies, stacked as extra columns.
    NoisyCodes,
}

/// How rolled-out codes are mapped back to the measurement space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Readout {
    /// The paper's `h(Psi(z))`: the first `n` rows of the decoded delay state.
    Decoder,
    /// A per-demo linear readout `x ~= C [z; 1]`, `C = X pinv([Y; 1])` from the demo's own clean
    /// codes `Y` and samples `X` (eDMD's reconstruction through Koopman modes, Williams et al.
    /// 2015): one more pseudo-inverse, no retraining; the decoder is not used.
    Linear,
    /// The decoder plus a per-demo linear correction of its residual:
    /// `x ~= h(Psi(z)) + C [z; 1]`, `C = (X - h(Psi(Y))) pinv([Y; 1])`.
    DecoderPlusLinear,
    /// State-inclusive observables: `K` is fitted on and rolls out `z = [Phi(x^(d)); x]`, the
    /// codes with the current state `x` (the delay state's first `n` rows, its oldest sample;
    /// over [`Horizon::Demo`] its last `n` rows, the newest) appended, and `x` is
    /// read from those rows of `K^m z` (no decoder, no extra fit). The dictionary of polynomial
    /// eDMD likewise contains the state itself (Williams et al. 2015, whose reconstruction reads
    /// the linear monomials); here the learnt codes supply the nonlinear observables.
    StateInclusive,
}

impl Readout {
    /// The name as written in configurations (`snake_case`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Readout::Decoder => "decoder",
            Readout::Linear => "linear",
            Readout::DecoderPlusLinear => "decoder_plus_linear",
            Readout::StateInclusive => "state_inclusive",
        }
    }

    /// Rows of the delay state appended to the codes as observables: the state dimension `n`
    /// for [`Readout::StateInclusive`], else 0.
    #[must_use]
    pub fn state_rows(self, n: usize) -> usize {
        if self == Readout::StateInclusive {
            n
        } else {
            0
        }
    }
}

/// Everything the evaluation of one letter needs besides the model and the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalSettings {
    /// The K-fitting setting.
    pub kfit: KFit,
    /// Eigenmode filtering.
    pub policy: FilterPolicy,
    /// Pseudo-inverse truncation (the protocol's).
    pub truncation: Truncation,
    /// Noise-augmentation settings for [`KFit::NoisyCodes`].
    pub noisy: EvalConfig,
    /// `Some(rho_max)`: fit `K` with `koopman_linalg::fit_dmd_stable` (spectral radius at most
    /// `rho_max`, in `(0, 1]`) instead of the plain pseudo-inverse; `None`: the plain fit.
    pub stable_rho_max: Option<f64>,
    /// The map from codes back to measurements.
    pub readout: Readout,
}

/// A new demonstration's own Koopman operator from the frozen encoder.
#[derive(Debug, Clone)]
pub struct DemoFit {
    /// `K`, its kept rank and the singular values of `Y1`.
    pub fit: DmdFit,
    /// The clean codes `Phi(X^(d))`, `m x N`.
    pub codes: Mat<f64>,
}

/// "A new demo gets its own K": encodes the delay-embedded demonstration `traj_delay`
/// (`n_d x N`, columns = delay states) and fits `K = Y2 pinv(Y1)` from its clean codes with one
/// truncated pseudo-inverse.
///
/// # Errors
/// Encoder errors (non-finite input), fit errors (rank zero, ...).
///
/// # Panics
/// If `traj_delay` does not have the encoder's input dimension as rows (caller bug).
#[track_caller]
pub fn fit_new_demo(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    truncation: Truncation,
) -> Result<DemoFit> {
    let codes = model.encode_mat(traj_delay)?;
    let fit = koopman_linalg::fit_dmd_shifted(codes.as_ref(), truncation)?;
    Ok(DemoFit { fit, codes })
}

/// [`fit_new_demo`] with a K-fitting setting; for [`KFit::NoisyCodes`] the noise is drawn from
/// `ChaCha8(noisy.noisy_fit_seed)` on stream `stream`, copy by copy, state by state.
///
/// `K` solves the same least-squares problem over the stacked clean and noisy snapshot pairs as
/// `Y2 pinv(Y1)` of the stack, but through the Gram matrices accumulated copy by copy when their
/// conditioning certifies it ([`GRAM_MIN_RCOND`]); otherwise by the truncated SVD of the stack.
/// [`DmdFit::singular_values`] are those of the stacked `Y1` either way.
///
/// # Errors
/// As [`fit_new_demo`]; [`Error::InvalidConfig`] for a non-finite or negative
/// `noisy.noisy_fit_sigma` with noisy codes.
///
/// # Panics
/// If `traj_delay` does not have the encoder's input dimension as rows (caller bug).
#[track_caller]
pub fn fit_new_demo_with(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
) -> Result<DemoFit> {
    fit_new_demo_observables(model, traj_delay, 0, kfit, truncation, noisy, stream)
}

/// [`fit_new_demo_with`] plus the stable fit (`koopman_linalg::fit_dmd_stable`) of the same
/// snapshot pairs: [`StableFit::k`] has spectral radius at most `rho_max` by construction (an
/// already stable fit is returned unchanged), and the [`StableFit`] reports the radius before and
/// after and the clipped count. The [`DemoFit`] holds the plain fit `Y2 pinv(Y1)` and the codes.
/// On the Gram route the stable fit's quadratic programme is built from the equivalent `m x m`
/// pair (same Gram matrices, see [`GRAM_MIN_RCOND`]), so it is the stack's in exact arithmetic.
///
/// # Errors
/// As [`fit_new_demo_with`]; `rho_max` outside `(0, 1]`; a defective fitted `K` (singular modes).
///
/// # Panics
/// If `traj_delay` does not have the encoder's input dimension as rows (caller bug).
#[track_caller]
pub fn fit_new_demo_stable(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    rho_max: f64,
) -> Result<(DemoFit, StableFit)> {
    let f = fit_new_demo_stable_by(
        model,
        traj_delay,
        kfit,
        truncation,
        noisy,
        stream,
        rho_max,
        FitRoute::Gram,
    )?;
    Ok((f.demo, f.stable))
}

/// [`fit_new_demo_stable_by`]'s result.
#[derive(Debug, Clone)]
pub struct StableDemoFit {
    /// The plain fit `Y2 pinv(Y1)` and the clean codes.
    pub demo: DemoFit,
    /// The stable fit.
    pub stable: StableFit,
    /// The eigenvalues of the plain `demo.fit.k` (`koopman_linalg::eigenvalues`, in
    /// `koopman_linalg::eigen`'s order).
    pub eigenvalues: Vec<koopman_linalg::c64>,
    /// The route used.
    pub route: FitRoute,
}

/// [`fit_new_demo_stable`] by the requested `route` (`FitRoute::Stack`: always the reference
/// algorithm), also returning the plain `K`'s eigenvalues and the route used.
///
/// The eigenvalues (values only) decide the stable fit: every `|lambda| <= rho_max` gives
/// `StableMethod::Unchanged` at once (the plain `K`, as `koopman_linalg::fit_dmd_stable_from`
/// returns it, whose own eigendecomposition is skipped; the eigenvalues without eigenvectors may
/// differ from those by rounding, which only matters for a modulus within rounding of
/// `rho_max`); otherwise `fit_dmd_stable_from` runs.
///
/// # Errors
/// As [`fit_new_demo_stable`].
///
/// # Panics
/// As [`fit_new_demo_stable`].
#[allow(clippy::too_many_arguments)]
#[track_caller]
pub fn fit_new_demo_stable_by(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    rho_max: f64,
    route: FitRoute,
) -> Result<StableDemoFit> {
    fit_new_demo_stable_observables(
        model, traj_delay, 0, kfit, truncation, noisy, stream, rho_max, route,
    )
}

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
fn observables_of(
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

/// [`fit_new_demo_with`] on the [`observables`] with `state_rows` rows of the delay state
/// appended (`state_rows = n` for [`Readout::StateInclusive`]); [`DemoFit::codes`] holds those
/// observables of the clean delay states, and `K` is `(m + state_rows)` square.
///
/// # Errors
/// As [`fit_new_demo_with`].
///
/// # Panics
/// As [`fit_new_demo_with`]; `state_rows` above the delay-state dimension.
#[track_caller]
pub fn fit_new_demo_observables(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    state_rows: usize,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
) -> Result<DemoFit> {
    let p = fit_pairs(
        model,
        traj_delay,
        kfit,
        truncation,
        noisy,
        stream,
        FitRoute::Gram,
        StateRows::oldest(state_rows),
    )?;
    Ok(DemoFit {
        fit: p.fit,
        codes: p.codes,
    })
}

/// [`fit_new_demo_stable_by`] on the [`observables`] with `state_rows` rows of the delay state
/// appended (see [`fit_new_demo_observables`]).
///
/// # Errors
/// As [`fit_new_demo_stable_by`].
///
/// # Panics
/// As [`fit_new_demo_stable_by`]; `state_rows` above the delay-state dimension.
#[allow(clippy::too_many_arguments)]
#[track_caller]
pub fn fit_new_demo_stable_observables(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    state_rows: usize,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    rho_max: f64,
    route: FitRoute,
) -> Result<StableDemoFit> {
    fit_stable_of(
        model,
        traj_delay,
        StateRows::oldest(state_rows),
        kfit,
        truncation,
        noisy,
        stream,
        rho_max,
        route,
    )
}

/// [`fit_new_demo_stable_observables`] with the state rows `state`.
#[allow(clippy::too_many_arguments)]
#[track_caller]
fn fit_stable_of(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    state: StateRows,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    rho_max: f64,
    route: FitRoute,
) -> Result<StableDemoFit> {
    if !(rho_max.is_finite() && rho_max > 0.0 && rho_max <= 1.0) {
        // koopman-linalg's own error for the same parameter.
        return Err(koopman_linalg::Error::InvalidParameter {
            what: "rho_max",
            value: rho_max,
            why: "must be finite and in (0, 1]",
        }
        .into());
    }
    let p = fit_pairs(
        model, traj_delay, kfit, truncation, noisy, stream, route, state,
    )?;
    let eigenvalues = koopman_linalg::eigenvalues(p.fit.k.as_ref())?;
    let rho = eigenvalues.iter().map(|l| l.norm()).fold(0.0, f64::max);
    let stable = if rho <= rho_max {
        StableFit {
            k: p.fit.k.clone(),
            rank: p.fit.rank,
            spectral_radius_before: rho,
            spectral_radius: rho,
            n_clipped: 0,
            method: koopman_linalg::StableMethod::Unchanged,
        }
    } else {
        koopman_linalg::fit_dmd_stable_from(&p.fit, p.y1.as_ref(), p.y2.as_ref(), rho_max)?
    };
    Ok(StableDemoFit {
        demo: DemoFit {
            fit: p.fit,
            codes: p.codes,
        },
        stable,
        eigenvalues,
        route: p.route,
    })
}

pub use koopman_linalg::{FitRoute, GRAM_MIN_RCOND};
pub use metrics::noisy_copies;

/// Default column budget of [`noisy_copies`] used by the `kdmp` tool (`--noisy-columns`;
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
/// starting at row `first` (`first = 0`: the window's oldest sample; `nd - n`: its newest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct StateRows {
    count: usize,
    first: usize,
}

impl StateRows {
    fn oldest(count: usize) -> Self {
        Self { count, first: 0 }
    }
}

/// A letter's codes, the clean ones and those of the noise-augmented copies.
struct Codes {
    /// Column-major `m x n`: the clean codes.
    clean: Vec<f64>,
    /// Column-major `m x (copies n)`: copy `c`'s codes in columns `c n .. (c + 1) n`.
    noisy: Vec<f64>,
    m: usize,
    n: usize,
    /// Weight of each noisy copy's pairs (`draws / copies`, exactly 1 without a budget).
    weight: f64,
}

impl Codes {
    /// Block 0: the clean codes; block `c >= 1`: those of copy `c`.
    #[cfg(test)]
    fn block(&self, b: usize) -> MatRef<'_, f64> {
        let len = self.m * self.n;
        let slice = if b == 0 {
            &self.clean[..]
        } else {
            &self.noisy[(b - 1) * len..b * len]
        };
        MatRef::from_column_major_slice(slice, self.m, self.n)
    }

    fn clean(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.clean, self.m, self.n)
    }

    fn copies(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.noisy, self.m, self.noisy.len() / self.m.max(1))
    }
}

/// Encodes states given as rows (`rows.len() / nd` states of `nd` values): the encoder's output,
/// row-major `states x m`, which is the column-major `m x states` code matrix. With
/// `state.count > 0` each state's values `state.first .. state.first + state.count` are
/// appended to its code (`m + state.count` observables).
fn encode_rows(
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
/// written straight into the encoder's row layout: the clean states in one encoder call and,
/// concurrently (`rayon::join`), the noise draws and all copies in a second call. Each call sees
/// the same input whatever the threads, so the codes are deterministic.
#[allow(clippy::too_many_arguments)]
#[track_caller]
fn encode_blocks(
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
            let (a, b) = join2(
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

/// Threads of the dedicated pool that encodes the clean states and the noisy copies concurrently
/// when the caller's rayon pool has only one thread (programs that call
/// `prefer_single_threaded_candle`, such as `kdmp`); with two or more, the caller's pool is used.
/// The codes do not depend on the threads.
pub const FIT_THREADS: usize = 2;

/// `rayon::join(a, b)` on the current pool if it has at least two threads, else on a dedicated
/// pool of [`FIT_THREADS`] threads (built once per process; sequential if it cannot be built).
/// The results do not depend on where the closures run.
fn join2<A, B, RA, RB>(a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    static POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    if rayon::current_num_threads() >= 2 {
        return rayon::join(a, b);
    }
    let pool = POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(FIT_THREADS)
            .thread_name(|i| format!("kdmp-fit-{i}"))
            .build()
            .ok()
    });
    match pool {
        Some(p) => p.join(a, b),
        None => (a(), b()),
    }
}

/// The unconstrained fit, the pair it was fitted on (for the stable fit) and the clean codes.
struct PairFit {
    fit: DmdFit,
    y1: Mat<f64>,
    y2: Mat<f64>,
    codes: Mat<f64>,
    route: FitRoute,
}

/// `K Y1 ~= Y2` over the clean and (for [`KFit::NoisyCodes`]) noise-augmented snapshot pairs,
/// by `koopman_linalg::fit_dmd_augmented` (the Gram route when `route` allows and
/// [`GRAM_MIN_RCOND`] certifies it, else the truncated SVD of the stacked pairs); the
/// observables are the codes plus the `state` rows of the delay state ([`Readout::state_rows`]).
#[allow(clippy::too_many_arguments)]
#[track_caller]
fn fit_pairs(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    route: FitRoute,
    state: StateRows,
) -> Result<PairFit> {
    let (nd, n) = (traj_delay.nrows(), traj_delay.ncols());
    if n < 2 {
        // The same error the plain shifted fit gives.
        return Err(koopman_linalg::Error::EmptyInput {
            what: "shifted snapshots (need >= 2 delay states)",
            rows: nd,
            cols: n,
        }
        .into());
    }
    let (copies, weight) = match kfit {
        KFit::Clean => (0, 1.0),
        KFit::NoisyCodes => {
            let f = noisy_fit(noisy)?;
            (f.copies_for(n), f.weight_for(n))
        }
    };
    assert!(
        state.first + state.count <= nd,
        "fit: state rows {}..{} asked of {nd}-dimensional delay states",
        state.first,
        state.first + state.count
    );
    let codes = encode_blocks(model, traj_delay, copies, noisy, stream, weight, state)?;
    let a = koopman_linalg::fit_dmd_augmented(
        codes.clean(),
        codes.copies(),
        codes.weight,
        truncation,
        route,
    )?;
    Ok(PairFit {
        fit: a.fit,
        y1: a.y1,
        y2: a.y2,
        codes: codes.clean().to_owned(),
        route: a.route,
    })
}

/// Decodes columns (any values, divergent ones included) without the finiteness check of
/// `Autoencoder::decode_mat`.
fn decode_cols(model: &Autoencoder, z: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let (m, b) = (z.nrows(), z.ncols());
    let mut v = Vec::with_capacity(m * b);
    for j in 0..b {
        for i in 0..m {
            v.push(z[(i, j)]);
        }
    }
    let t = Tensor::from_vec(v, (b, m), model.device())?;
    Ok(autoencoder::rows_to_mat(&model.decode(&t)?)?)
}

/// One reconstruction set of a letter.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// Single reconstruction in measurement space, `n x S` with `S` = [`LetterResult::samples`]
    /// (the first `lag + 1` columns = the initial window's samples, see [`Horizon`]; then the
    /// state read from `K^m z_0`), scaled units.
    pub single: Mat<f64>,
    /// Noisy reconstructions in measurement space, `n x S` each (the first columns = the
    /// perturbed initial window's samples), scaled units, in the sampler's order.
    pub noisy: Vec<Mat<f64>>,
    /// The letter's fitted (unfiltered) Koopman matrix (the stable fit's, if one was asked for).
    pub k: Mat<f64>,
    /// The plain pseudo-inverse fit `Y2 pinv(Y1)` when [`Reconstruction::k`] is the stable fit's
    /// (`None` otherwise).
    pub unconstrained_k: Option<Mat<f64>>,
    /// Eigenvalues removed or stabilised by the filter, plus those clipped by the stable fit.
    pub n_filtered: usize,
    /// Spectral radius of the fitted (unfiltered) `K` (after the stable fit, if one was asked for).
    pub spectral_radius: f64,
    /// Kept rank of the fit.
    pub rank: usize,
}

/// Evaluates one letter (see the module docs) over the paper's horizon ([`Horizon::Windows`]);
/// also returns the single reconstruction. Table 1 uses [`evaluate_letter_over`] with
/// [`Horizon::Demo`].
///
/// # Errors
/// [`Error::Eval`] naming the letter for fit, filter or sampling failures.
pub fn evaluate_letter(
    model: &Autoencoder,
    protocol: &Protocol,
    letter: &Letter,
    settings: &EvalSettings,
) -> Result<(LetterResult, Reconstruction)> {
    evaluate_letter_over(model, protocol, letter, settings, Horizon::Windows)
}

/// Which samples of a demonstration `x_0 .. x_{T-1}` an aDMD reconstruction covers and is scored
/// on. The rollout from the first delay window `w_0 = [x_0; ..; x_d]` predicts the windows
/// `w_1 .. w_{N_d - 1}` (`N_d = T - d`); the horizon says which sample of each window is the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Horizon {
    /// The whole demonstration, like pEDMD and the DMP (Table 1's headline rows): the state is
    /// each window's **newest** sample (`x_{s+d}` of `w_s`; for [`Readout::StateInclusive`] the
    /// observables are `[Phi(w); x_newest]`, for the decoder the last `n` rows of `Psi(z)`). The
    /// first window's `d + 1` samples are the initial condition (inputs, like pEDMD's `x_1`;
    /// perturbed with it in the noisy reconstructions), the `N_d - 1` predictions are samples
    /// `d + 1 .. T - 1`, so the reconstruction is `n x T`, `E` sums the `N_d - 1` predicted
    /// samples (the inputs are not scored, as pEDMD's `x_1` is not), and the literature metrics
    /// compare all `T` samples (final point = the demo's last, the goal).
    Demo,
    /// The paper's `N_d`-step horizon: the state is each window's **oldest** sample, the
    /// reconstruction covers samples `0 .. N_d - 1` only (`n x N_d`), `E` sums the `N_d - 1`
    /// predicted samples `1 .. N_d - 1`, and the literature metrics compare the demo's first
    /// `N_d` samples (final point = sample `N_d - 1`, not the goal): the final `d` samples of the
    /// approach to the goal are never scored.
    Windows,
}

impl Horizon {
    /// The name used in tables (`demo`, `windows`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Horizon::Demo => "demo",
            Horizon::Windows => "windows",
        }
    }

    /// Offset of the state sample in its window: `delays` (newest) or 0 (oldest).
    #[must_use]
    pub fn lag(self, delays: usize) -> usize {
        match self {
            Horizon::Demo => delays,
            Horizon::Windows => 0,
        }
    }
}

/// [`evaluate_letter`] over the given [`Horizon`].
///
/// # Errors
/// [`Error::Eval`] naming the letter for fit, filter or sampling failures.
pub fn evaluate_letter_over(
    model: &Autoencoder,
    protocol: &Protocol,
    letter: &Letter,
    settings: &EvalSettings,
    horizon: Horizon,
) -> Result<(LetterResult, Reconstruction)> {
    let ev = |e: Error| Error::Eval {
        name: letter.name.clone(),
        what: e.to_string(),
    };
    let delays = protocol.params().delays;
    let x = letter.traj.as_ref();
    let n = x.nrows();
    let xd = delay_coordinates::embed(x, delays).map_err(|e| ev(e.into()))?;
    let nd_states = xd.ncols();
    let steps = nd_states - 1;
    let stream = metrics::stream_for_name(&letter.name);
    let state_rows = settings.readout.state_rows(n);
    let lag = horizon.lag(delays);
    let state = StateRows {
        count: state_rows,
        first: if state_rows > 0 { lag * n } else { 0 },
    };
    // Samples covered by the reconstruction: the first window's `lag + 1`, then the predictions.
    let samples = nd_states + lag;
    // `k_fit`: the operator the rollouts use before any filter.
    let (fit, k_fit, spectral_radius, clipped, unconstrained_k) = match settings.stable_rho_max {
        None => {
            let p = fit_pairs(
                model,
                xd.as_ref(),
                settings.kfit,
                settings.truncation,
                &settings.noisy,
                stream,
                FitRoute::Gram,
                state,
            )
            .map_err(ev)?;
            let fit = DemoFit {
                fit: p.fit,
                codes: p.codes,
            };
            let rho =
                koopman_linalg::spectral_radius(fit.fit.k.as_ref()).map_err(|e| ev(e.into()))?;
            let k = fit.fit.k.clone();
            (fit, k, rho, 0, None)
        }
        Some(rho_max) => {
            let StableDemoFit {
                demo: fit, stable, ..
            } = fit_stable_of(
                model,
                xd.as_ref(),
                state,
                settings.kfit,
                settings.truncation,
                &settings.noisy,
                stream,
                rho_max,
                FitRoute::Gram,
            )
            .map_err(ev)?;
            let plain = fit.fit.k.clone();
            (
                fit,
                stable.k,
                stable.spectral_radius,
                stable.n_clipped,
                Some(plain),
            )
        }
    };
    let (k, n_filtered) = match settings.policy {
        FilterPolicy::None => (k_fit.clone(), clipped),
        p => {
            let (k, n) =
                koopman_linalg::filtered_operator(k_fit.as_ref(), p).map_err(|e| ev(e.into()))?;
            (k, n + clipped)
        }
    };
    // Initial conditions: column 0 the true x^(d)_1, then the protocol's noisy ones.
    let noisy_ics = protocol
        .sampler()
        .sample_column(xd.as_ref(), 0, stream)
        .map_err(|e| ev(e.into()))?;
    let count = noisy_ics.ncols();
    let nd = xd.nrows();
    let ics = Mat::from_fn(nd, count + 1, |i, j| {
        if j == 0 {
            xd[(i, 0)]
        } else {
            noisy_ics[(i, j - 1)]
        }
    });
    // The observables of every initial condition: its code, then (state-inclusive) its state.
    let z0 = observables_of(model, ics.as_ref(), state).map_err(ev)?;
    let m = z0.nrows();
    let m_codes = m - state_rows;
    let b = count + 1;
    // Rollout of every initial condition: z_s = K^s z_0, stored step-major (column s * b + ic).
    let mut z_all = Mat::<f64>::zeros(m, steps * b);
    let mut cur = z0.clone();
    for s in 0..steps {
        cur = &k * &cur;
        z_all.subcols_mut(s * b, b).copy_from(&cur);
    }
    koopman_linalg::clear_upper_avx_state();
    let decoded = match settings.readout {
        Readout::StateInclusive => Mat::zeros(0, 0),
        _ => decode_cols(model, z_all.as_ref()).map_err(ev)?,
    };
    // The per-demo linear readout (or residual correction), fitted on the clean codes.
    let readout = match settings.readout {
        Readout::Decoder | Readout::StateInclusive => None,
        r => {
            let codes = fit.codes.as_ref();
            let cols = codes.ncols();
            let yaug = Mat::from_fn(m + 1, cols, |i, j| if i < m { codes[(i, j)] } else { 1.0 });
            let target = if r == Readout::Linear {
                Mat::from_fn(n, cols, |i, j| x[(i, j + lag)])
            } else {
                let own = decode_cols(model, codes).map_err(ev)?;
                Mat::from_fn(n, cols, |i, j| x[(i, j + lag)] - own[(lag * n + i, j)])
            };
            let c = koopman_linalg::fit_dmd(yaug.as_ref(), target.as_ref(), settings.truncation)
                .map_err(|e| ev(e.into()))?
                .k;
            Some((c, r == Readout::DecoderPlusLinear))
        }
    };
    let read = |col: usize| -> Vec<f64> {
        match &readout {
            None if state_rows > 0 => (0..n).map(|i| z_all[(m_codes + i, col)]).collect(),
            None => (0..n).map(|i| decoded[(lag * n + i, col)]).collect(),
            Some((c, plus_decoder)) => (0..n)
                .map(|i| {
                    let mut v = c[(i, m)];
                    for r in 0..m {
                        v += c[(i, r)] * z_all[(r, col)];
                    }
                    if *plus_decoder {
                        v += decoded[(lag * n + i, col)];
                    }
                    v
                })
                .collect(),
        }
    };
    let mut lin = vec![ErrorAccumulator::new(); b];
    let mut pred = vec![ErrorAccumulator::new(); b];
    // Columns 0..=lag: the initial window's samples (inputs), then the predictions.
    let start = |c: usize| {
        Mat::from_fn(
            n,
            samples,
            |i, j| {
                if j <= lag {
                    ics[(j * n + i, c)]
                } else {
                    0.0
                }
            },
        )
    };
    let mut single = start(0);
    let mut noisy_recs: Vec<Mat<f64>> = (0..count).map(|c| start(c + 1)).collect();
    for s in 0..steps {
        let truth_code = fit.codes.col(s + 1);
        let truth_x: Vec<f64> = (0..n).map(|i| x[(i, s + 1 + lag)]).collect();
        let tc: Vec<f64> = (0..m).map(|i| truth_code[i]).collect();
        for ic in 0..b {
            let c = s * b + ic;
            let zc: Vec<f64> = (0..m).map(|i| z_all[(i, c)]).collect();
            let hc = read(c);
            lin[ic].push(&zc, &tc);
            pred[ic].push(&hc, &truth_x);
            let target = if ic == 0 {
                &mut single
            } else {
                &mut noisy_recs[ic - 1]
            };
            for (i, &v) in hc.iter().enumerate() {
                target[(i, s + 1 + lag)] = v;
            }
        }
    }
    let finish = |acc: &[ErrorAccumulator]| -> Vec<Measured> {
        acc.iter().map(ErrorAccumulator::finish).collect()
    };
    let (lin, pred) = (finish(&lin), finish(&pred));
    let single_errors = Errors {
        pred: pred[0],
        lin: lin[0],
    };
    let noisy = Errors {
        pred: metrics::aggregate_mean(&pred[1..]),
        lin: metrics::aggregate_mean(&lin[1..]),
    };
    // Literature metrics against the reconstruction's span (all T samples for `Horizon::Demo`, the
    // first N_d for the paper's), dataset units.
    let literature = if single_errors.pred.is_diverged() {
        None
    } else {
        let a = letter.scaling.invert(single.as_ref());
        let full = letter.traj_dataset_units();
        let b_ref = full.as_ref().subcols(0, samples);
        metrics::LiteratureMetrics::compute(a.as_ref(), b_ref, letter.dt).ok()
    };
    let result = LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: single_errors,
        noisy,
        literature,
        rank: fit.fit.rank,
        observables: m,
        n_filtered,
        samples,
    };
    Ok((
        result,
        Reconstruction {
            single,
            noisy: noisy_recs,
            k: k_fit,
            unconstrained_k,
            n_filtered,
            spectral_radius,
            rank: fit.fit.rank,
        },
    ))
}

/// [`evaluate_letter`] for every letter, in parallel across letters (rayon's current pool); results
/// in the letters' order.
///
/// # Errors
/// The first letter's error, as [`evaluate_letter`].
pub fn evaluate_letters(
    model: &Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &EvalSettings,
) -> Result<Vec<(LetterResult, Reconstruction)>> {
    evaluate_letters_over(model, protocol, letters, settings, Horizon::Windows)
}

/// [`evaluate_letters`] over the given [`Horizon`].
///
/// # Errors
/// As [`evaluate_letter_over`].
pub fn evaluate_letters_over(
    model: &Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &EvalSettings,
    horizon: Horizon,
) -> Result<Vec<(LetterResult, Reconstruction)>> {
    letters
        .par_iter()
        .map(|l| evaluate_letter_over(model, protocol, l, settings, horizon))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::noise_rng;
    use autoencoder::AutoencoderConfig;
    use rand_distr::{Distribution, StandardNormal};

    fn model() -> Autoencoder {
        let config = AutoencoderConfig::default().check().expect("valid");
        Autoencoder::new(&config, 3).expect("model")
    }

    /// A planar spiral of `t` samples, delay-embedded with the default 20 delays (`42 x (t - 20)`).
    fn spiral(t: usize) -> Mat<f64> {
        let x = Mat::from_fn(2, t, |i, j| {
            let u = j as f64 / (t - 1) as f64;
            let r = 1.0 - 0.8 * u;
            if i == 0 {
                r * (6.0 * u).cos()
            } else {
                r * (6.0 * u).sin()
            }
        });
        delay_coordinates::embed(x.as_ref(), 20).expect("embeds")
    }

    /// `max |a - b| / max |b|`.
    fn rel_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let (mut d, mut s) = (0.0f64, 0.0f64);
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                d = d.max((a[(i, j)] - b[(i, j)]).abs());
                s = s.max(b[(i, j)].abs());
            }
        }
        d / s
    }

    fn run(
        xd: MatRef<'_, f64>,
        kfit: KFit,
        noisy: &EvalConfig,
        route: FitRoute,
    ) -> (DemoFit, StableFit, FitRoute) {
        let model = model();
        let f = fit_new_demo_stable_by(
            &model,
            xd,
            kfit,
            Truncation::default_rel(),
            noisy,
            11,
            1.0,
            route,
        )
        .expect("fits");
        (f.demo, f.stable, f.route)
    }

    #[test]
    fn observables_are_the_codes_then_the_state_rows() {
        let model = model();
        let xd = spiral(60);
        let codes = model.encode_mat(xd.as_ref()).expect("encodes");
        let z = observables(&model, xd.as_ref(), 2).expect("observables");
        assert_eq!(z.shape(), (codes.nrows() + 2, xd.ncols()));
        assert_eq!(z.subrows(0, codes.nrows()), codes);
        assert_eq!(z.subrows(codes.nrows(), 2), xd.subrows(0, 2));
        assert_eq!(observables(&model, xd.as_ref(), 0).expect("codes"), codes);
    }

    #[test]
    fn state_inclusive_fit_predicts_a_linear_system_exactly() {
        // x_{t+1} = A x_t (a damped rotation): the state rows of Y2 are A times those of Y1, so the
        // least-squares K on [codes; x] (Y1 of full row rank: 22 x 79) predicts the state part
        // with zero residual in exact arithmetic, whatever the (random) codes. Reference: the
        // normal equations' unique solution has state rows [0 A].
        let (c, s) = (0.05f64.cos(), 0.05f64.sin());
        let a = [[0.995 * c, -0.995 * s], [0.995 * s, 0.995 * c]];
        let mut x = Mat::<f64>::zeros(2, 100);
        x[(0, 0)] = 1.0;
        for j in 1..100 {
            for i in 0..2 {
                x[(i, j)] = a[i][0] * x[(0, j - 1)] + a[i][1] * x[(1, j - 1)];
            }
        }
        let xd = delay_coordinates::embed(x.as_ref(), 20).expect("embeds");
        let model = model();
        let fit = fit_new_demo_observables(
            &model,
            xd.as_ref(),
            2,
            KFit::Clean,
            Truncation::default_rel(),
            &EvalConfig::default(),
            1,
        )
        .expect("fits");
        let dim = model.config().get().latent_dim + 2;
        assert_eq!(fit.fit.k.shape(), (dim, dim));
        assert_eq!(fit.codes.nrows(), dim);
        let z = &fit.codes;
        let next = &fit.fit.k * z.subcols(0, z.ncols() - 1);
        let mut worst = 0.0f64;
        for j in 0..next.ncols() {
            for i in 0..2 {
                worst = worst.max((next[(dim - 2 + i, j)] - x[(i, j + 1)]).abs());
            }
        }
        assert!(worst < 1e-8, "one-step state residual {worst}");
        // The codes' own rows are only approximated: not exact (the encoder is random).
        let mut code_res = 0.0f64;
        for j in 0..next.ncols() {
            code_res = code_res.max((next[(0, j)] - z[(0, j + 1)]).abs());
        }
        assert!(code_res > worst, "codes {code_res} vs state {worst}");
    }

    #[test]
    fn gram_route_agrees_with_the_stacked_svd() {
        // The protocol's shape (80 delay states, 10 copies), a long demo with a budget (3 copies of
        // weight 10/3), and a clean fit: whenever the Gram route is certified, K, the stable K and
        // the singular values match the stack's truncated SVD to the bound of the squared
        // conditioning, eps / rcond^2 (the normal equations' first-order error).
        let cases = [
            (100, KFit::NoisyCodes, None),
            (300, KFit::NoisyCodes, Some(800)),
            (100, KFit::Clean, None),
        ];
        let mut gram_used = 0;
        for (t, kfit, budget) in cases {
            let xd = spiral(t);
            let noisy = EvalConfig {
                noisy_fit_column_budget: budget,
                ..EvalConfig::default()
            };
            let (fa, sa, route) = run(xd.as_ref(), kfit, &noisy, FitRoute::Gram);
            let (fb, sb, stack) = run(xd.as_ref(), kfit, &noisy, FitRoute::Stack);
            assert_eq!(stack, FitRoute::Stack);
            let s = &fb.fit.singular_values;
            let rcond = s[s.len() - 1] / s[0];
            assert_eq!(
                route == FitRoute::Gram,
                rcond >= GRAM_MIN_RCOND * (1.0 + 1e-6)
            );
            if route == FitRoute::Stack {
                assert_eq!(fa.fit.k, fb.fit.k, "the fallback is the stack route");
                continue;
            }
            gram_used += 1;
            let tol = 100.0 * f64::EPSILON / (rcond * rcond);
            let dk = rel_diff(fa.fit.k.as_ref(), fb.fit.k.as_ref());
            assert!(dk <= tol, "T = {t} {kfit:?}: K differs by {dk:e} > {tol:e}");
            let ds = rel_diff(sa.k.as_ref(), sb.k.as_ref());
            assert!(ds <= 10.0 * tol, "stable K differs by {ds:e}");
            assert_eq!((sa.n_clipped, sa.method), (sb.n_clipped, sb.method));
            assert_eq!(fa.fit.rank, fb.fit.rank);
            for (a, b) in fa.fit.singular_values.iter().zip(s) {
                assert!((a - b).abs() <= tol * s[0], "singular value {a} vs {b}");
            }
            assert_eq!(fa.codes, fb.codes);
        }
        assert!(gram_used >= 2, "the noisy cases must take the Gram route");
    }

    #[test]
    fn rank_deficient_codes_fall_back_to_the_stack() {
        // A constant demo: every code column is the same, G has rank 1, so the Gram route is not
        // certified and the result is exactly the stack's rank-1 truncated fit.
        let xd = Mat::from_fn(42, 30, |i, _| 0.01 * i as f64);
        let noisy = EvalConfig::default();
        let (fa, sa, route) = run(xd.as_ref(), KFit::Clean, &noisy, FitRoute::Gram);
        let (fb, sb, _) = run(xd.as_ref(), KFit::Clean, &noisy, FitRoute::Stack);
        assert_eq!(route, FitRoute::Stack);
        assert_eq!(fa.fit.rank, 1);
        assert_eq!(fa.fit.k, fb.fit.k);
        assert_eq!(fa.fit.singular_values, fb.fit.singular_values);
        assert_eq!(sa.k, sb.k);
    }

    #[test]
    fn codes_and_noise_stream_are_the_pre_gram_ones() {
        // Reference: the previous construction (copy by copy, state by state, component by
        // component from ChaCha8(seed, stream); all copies in one `encode_mat` call).
        let model = model();
        let xd = spiral(40);
        let (nd, n) = (xd.nrows(), xd.ncols());
        let noisy = EvalConfig {
            noisy_fit_draws: 3,
            ..EvalConfig::default()
        };
        let mut rng = noise_rng(noisy.noisy_fit_seed, 5);
        let mut copies = Mat::<f64>::zeros(nd, 3 * n);
        for c in 0..3 {
            for j in 0..n {
                for i in 0..nd {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    copies[(i, c * n + j)] = xd[(i, j)] + noisy.noisy_fit_sigma * z;
                }
            }
        }
        let want_clean = model.encode_mat(xd.as_ref()).expect("encodes");
        let want_noisy = model.encode_mat(copies.as_ref()).expect("encodes");
        let codes = encode_blocks(&model, xd.as_ref(), 3, &noisy, 5, 1.0, StateRows::oldest(0))
            .expect("encodes");
        assert_eq!(codes.block(0).to_owned(), want_clean);
        for c in 0..3 {
            assert_eq!(
                codes.block(c + 1).to_owned(),
                want_noisy.as_ref().subcols(c * n, n).to_owned()
            );
        }
    }

    #[test]
    fn a_budget_that_keeps_every_copy_changes_nothing() {
        // The protocol: 80 states, budget 800 -> exactly 10 copies of weight 1, bit for bit.
        let xd = spiral(100);
        assert_eq!(xd.ncols(), 80);
        let budget = EvalConfig {
            noisy_fit_column_budget: Some(DEFAULT_NOISY_COLUMN_BUDGET),
            ..EvalConfig::default()
        };
        let (fa, sa, _) = run(xd.as_ref(), KFit::NoisyCodes, &budget, FitRoute::Gram);
        let none = EvalConfig::default();
        let (fb, sb, _) = run(xd.as_ref(), KFit::NoisyCodes, &none, FitRoute::Gram);
        assert_eq!(fa.fit.k, fb.fit.k);
        assert_eq!(sa.k, sb.k);
    }

    #[test]
    fn unchanged_shortcut_is_the_stable_fit() {
        // With every |lambda| <= rho_max the shortcut returns what `fit_dmd_stable_from` returns
        // (the plain K, unchanged), up to the rounding of the eigenvalue-only spectral radius;
        // with a small rho_max the clipping path runs and bounds the radius.
        let model = model();
        let xd = spiral(100);
        let noisy = EvalConfig::default();
        let fit = |rho_max: f64| {
            fit_new_demo_stable_by(
                &model,
                xd.as_ref(),
                KFit::NoisyCodes,
                Truncation::default_rel(),
                &noisy,
                11,
                rho_max,
                FitRoute::Gram,
            )
            .expect("fits")
        };
        // Just above the radius, so rounding cannot make either path clip.
        let rho = fit(1.0).eigenvalues[0].norm() * (1.0 + 1e-9);
        let p = fit_pairs(
            &model,
            xd.as_ref(),
            KFit::NoisyCodes,
            Truncation::default_rel(),
            &noisy,
            11,
            FitRoute::Gram,
            StateRows::oldest(0),
        )
        .expect("fits");
        let reference =
            koopman_linalg::fit_dmd_stable_from(&p.fit, p.y1.as_ref(), p.y2.as_ref(), rho)
                .expect("stable fit");
        let shortcut = fit(rho);
        assert_eq!(
            shortcut.stable.method,
            koopman_linalg::StableMethod::Unchanged
        );
        assert_eq!(shortcut.stable.k, reference.k);
        assert_eq!(shortcut.stable.n_clipped, reference.n_clipped);
        assert!((shortcut.stable.spectral_radius - reference.spectral_radius).abs() <= 1e-12);
        let clipped = fit(0.5 * rho);
        assert!(clipped.stable.n_clipped > 0);
        assert!(clipped.stable.spectral_radius <= 0.5 * rho * (1.0 + 1e-9));
        assert!(matches!(
            fit_new_demo_stable_by(
                &model,
                xd.as_ref(),
                KFit::NoisyCodes,
                Truncation::default_rel(),
                &noisy,
                11,
                1.5,
                FitRoute::Gram,
            ),
            Err(Error::Linalg(
                koopman_linalg::Error::InvalidParameter { .. }
            ))
        ));
    }

    /// One synthetic letter through the protocol (T = 100, d = 20): a line in x, a sine in y.
    fn letter() -> (Protocol, Letter) {
        let shape = lasa::Shape {
            name: "Angle".into(),
            demos: vec![lasa::Demo {
                pos: Mat::from_fn(2, 1000, |i, j| {
                    let s = 1.0 - j as f64 / 999.0;
                    if i == 0 {
                        10.0 * s
                    } else {
                        5.0 * (3.0 * s).sin()
                    }
                }),
                vel: Mat::zeros(2, 1000),
                acc: Mat::zeros(2, 1000),
                t: (0..1000).map(|j| j as f64 * 0.01).collect(),
                dt: 0.01,
            }],
        };
        let protocol = protocol::ProtocolParams {
            shapes: vec!["Angle".into()],
            ..Default::default()
        }
        .check()
        .expect("protocol");
        let letter = protocol.prepare(&[shape]).expect("letter").remove(0);
        (protocol, letter)
    }

    #[test]
    fn demo_horizon_scores_every_sample_like_pedmd() {
        // Horizon::Demo: the reconstruction spans all T samples (the first window's d + 1 are the
        // inputs), E sums the N_d - 1 predicted samples d + 1 .. T - 1 (checked against the
        // stored reconstruction), and the literature metrics compare all T; Horizon::Windows is
        // the paper's N_d-sample span.
        let model = model();
        let (protocol, letter) = letter();
        let x = letter.traj.as_ref();
        let (t, d) = (x.ncols(), protocol.params().delays);
        for readout in [Readout::StateInclusive, Readout::Decoder, Readout::Linear] {
            let settings = EvalSettings {
                kfit: KFit::NoisyCodes,
                policy: FilterPolicy::None,
                truncation: Truncation::default_rel(),
                noisy: EvalConfig {
                    noisy_fit_sigma: 0.015,
                    ..EvalConfig::default()
                },
                stable_rho_max: None,
                readout,
            };
            let (r, rec) =
                evaluate_letter_over(&model, &protocol, &letter, &settings, Horizon::Demo)
                    .expect("evaluates");
            assert_eq!(r.samples, t);
            assert_eq!(rec.single.ncols(), t);
            assert_eq!(rec.single.subcols(0, d + 1), x.subcols(0, d + 1));
            assert!(rec.noisy.iter().all(|m| m.ncols() == t));
            let e = r.single.pred.finite().expect("finite");
            assert_eq!(e.steps, t - d - 1);
            let mut sum = 0.0;
            for j in d + 1..t {
                let mut sq = 0.0;
                for i in 0..2 {
                    sq += (rec.single[(i, j)] - x[(i, j)]).powi(2);
                }
                sum += sq / 2.0;
            }
            assert!(
                (sum - e.sum).abs() <= 1e-12 * e.sum.max(1e-300),
                "{sum} vs {}",
                e.sum
            );
            assert!(r.literature.is_some());
            let (w, wrec) =
                evaluate_letter_over(&model, &protocol, &letter, &settings, Horizon::Windows)
                    .expect("evaluates");
            assert_eq!(w.samples, t - d);
            assert_eq!(wrec.single.ncols(), t - d);
            assert_eq!(w.single.pred.finite().expect("finite").steps, t - d - 1);
            // The default entry point is the paper's horizon (kdmp's `eval` keeps it).
            let (p, _) = evaluate_letter(&model, &protocol, &letter, &settings).expect("evaluates");
            assert_eq!(p, w);
        }
    }

    #[test]
    fn noisy_copies_rule() {
        assert_eq!(noisy_copies(80, 10, Some(800)), 10);
        assert_eq!(noisy_copies(79, 10, Some(800)), 10); // ceil(10.1) capped
        assert_eq!(noisy_copies(90, 10, Some(800)), 9);
        assert_eq!(noisy_copies(400, 10, Some(800)), 2);
        assert_eq!(noisy_copies(980, 10, Some(800)), 1);
        assert_eq!(noisy_copies(5000, 10, Some(800)), 1);
        assert_eq!(noisy_copies(80, 3, Some(800)), 3);
        assert_eq!(noisy_copies(980, 10, None), 10);
        assert_eq!(noisy_copies(980, 0, Some(800)), 0);
    }
}

//! Evaluation with the frozen encoder: every demonstration (a letter trained on or not, a user's
//! demo) gets its own `K` from one pseudo-inverse of its own latent codes
//! ([`DemoFitParams`] -> [`DemoFitParams::check`] -> [`ValidDemoFitParams::fit`]), then the
//! paper's single and noisy reconstructions ([`evaluate_demo`]). Nothing here knows LASA: the
//! letter loops of the tables (a `protocol::Letter` -> [`Demo`], [`DemoResult`] ->
//! `protocol::LetterResult`) are `xtask::admd`.
//!
//! For a demo with delay states `x^(d)_1..x^(d)_N`:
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
//!    certifies it (`DemoFitParams::gram_min_rcond`, default [`GRAM_MIN_RCOND`]; E_pred of the protocol evaluation agrees with the stack's
//!    to <= 1e-11 relative, up to 1e-7 where the stable fit clips, its iterative solver
//!    amplifying the difference within its tolerance); otherwise the truncated SVD of the stack
//!    (the reference algorithm, [`FitRoute::Stack`]). The clean states and all copies are
//!    encoded in two encoder calls forked with `rayon::join` on the caller's current rayon pool
//!    (concurrent in a pool of [`FIT_THREADS`] or more threads, one after the other on one
//!    thread; the library owns no pool, see the crate docs); the noise stream is drawn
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
//! each window's oldest sample); Table 1 uses [`Horizon::Demo`] (both through
//! [`evaluate_demo`]'s `horizon`): the state is each window's newest sample, so the reconstruction
//! (the first window's samples, then the predictions) covers all `T` samples, as pEDMD's does.

use autoencoder::Autoencoder;
use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, FilterPolicy, StableFit, Truncation};
use serde::{Deserialize, Serialize};

use crate::config::EvalConfig;
use crate::Result;

mod codes;
mod demo;
mod fit;
#[cfg(test)]
mod tests;

use self::codes::{encode_blocks, observables_of};
pub use self::codes::{
    noisy_fit, observables, StateRows, DEFAULT_NOISY_COLUMN_BUDGET, FIT_THREADS,
};
pub use self::demo::{evaluate_demo, Demo, DemoErrors, DemoResult, Horizon, Reconstruction};
use self::fit::fit_pairs;
pub use koopman_linalg::{FitRoute, GramRoute, GRAM_MIN_RCOND};
pub use metrics::noisy_copies;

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

/// Everything the evaluation of one demo ([`evaluate_demo`]) needs besides the model and the demo.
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

/// Every choice of the paper's (plain, not goal-relative) per-demo fit with the frozen encoder:
/// `K` from one pseudo-inverse of a demonstration's own observables, clean or noise-augmented,
/// plain or stable. The one entry point: [`DemoFitParams::check`] -> [`ValidDemoFitParams::fit`].
///
/// This is the fit Table 1 scores (`docs/protocol.md`). The movement primitive of a demo, with
/// goal-relative observables and a contracting `K` (the fit `kdmp fit`, Python's `Model.fit` and
/// `cargo xtask primitives` use), is `primitive::Primitive::fit`.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoFitParams {
    /// Which snapshot pairs `K` is fitted from.
    pub kfit: KFit,
    /// Pseudo-inverse truncation (the protocol's: `Truncation::RelTol(1e-10)`).
    pub truncation: Truncation,
    /// The noise-augmentation options of [`KFit::NoisyCodes`] (copies, sigma, seed, column
    /// budget; see [`noisy_fit`]).
    pub noisy: EvalConfig,
    /// Stream of the augmentation noise (the LASA runner and `kdmp` use
    /// `metrics::stream_for_name` of the demo's name).
    pub stream: u64,
    /// Rows of the delay state appended to the codes as observables ([`StateRows::none`]: the
    /// codes alone; [`Readout::StateInclusive`]: `n` rows, see [`StateRows::of`]).
    pub state: StateRows,
    /// `Some(rho_max)`: also the stable fit (`koopman_linalg::fit_dmd_stable_from`, spectral
    /// radius at most `rho_max`, in `(0, 1]`) of the same snapshot pairs; `None`: the plain fit
    /// only.
    pub stable_rho_max: Option<f64>,
    /// [`FitRoute::Gram`] (the Gram route when `gram_min_rcond` certifies it, else the stack)
    /// or [`FitRoute::Stack`] (always the truncated SVD of the stacked pairs, the reference).
    pub route: FitRoute,
    /// Smallest reciprocal condition number of the stacked `Y1` for which [`FitRoute::Gram`]
    /// keeps the Gram route (`koopman_linalg::GramRoute::min_rcond`; finite, in `[0, 1]`;
    /// default [`GRAM_MIN_RCOND`] = `1e-4`; `1` forces the stack's SVD in practice).
    pub gram_min_rcond: f64,
}

impl Default for DemoFitParams {
    /// Clean codes, the protocol's truncation, the default noise options, stream 0, the codes
    /// alone, no stable fit, the Gram route certified by [`GRAM_MIN_RCOND`].
    fn default() -> Self {
        Self {
            kfit: KFit::Clean,
            truncation: Truncation::default_rel(),
            noisy: EvalConfig::default(),
            stream: 0,
            state: StateRows::none(),
            stable_rho_max: None,
            route: FitRoute::Gram,
            gram_min_rcond: GRAM_MIN_RCOND,
        }
    }
}

/// [`DemoFitParams`] that passed [`DemoFitParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidDemoFitParams(DemoFitParams);

impl DemoFitParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// [`Error::Linalg`](crate::Error::Linalg) (`InvalidParameter`, koopman-linalg's own error for the same parameter)
    /// for `stable_rho_max` outside `(0, 1]` or `gram_min_rcond` outside `[0, 1]` (named
    /// `min_rcond`); [`Error::InvalidConfig`](crate::Error::InvalidConfig) for a non-finite or
    /// negative `noisy.noisy_fit_sigma` with [`KFit::NoisyCodes`].
    pub fn check(&self) -> Result<ValidDemoFitParams> {
        if let Some(rho_max) = self.stable_rho_max {
            if !(rho_max.is_finite() && rho_max > 0.0 && rho_max <= 1.0) {
                return Err(koopman_linalg::Error::InvalidParameter {
                    what: "rho_max",
                    value: rho_max,
                    why: "must be finite and in (0, 1]",
                }
                .into());
            }
        }
        GramRoute {
            min_rcond: self.gram_min_rcond,
        }
        .check()?;
        if self.kfit == KFit::NoisyCodes {
            noisy_fit(&self.noisy)?;
        }
        Ok(ValidDemoFitParams(self.clone()))
    }
}

impl ValidDemoFitParams {
    /// The checked parameters.
    #[must_use]
    pub fn get(&self) -> &DemoFitParams {
        &self.0
    }

    /// "A new demo gets its own K": encodes the delay-embedded demonstration `traj_delay`
    /// (`n_d x N`, columns = delay states) and fits `K Y1 ~= Y2` on its [`observables`] (the
    /// codes plus the `state` rows) over the clean and, for [`KFit::NoisyCodes`], the
    /// noise-augmented snapshot pairs (drawn from `ChaCha8(noisy.noisy_fit_seed)` on `stream`,
    /// copy by copy, state by state), by `koopman_linalg::fit_dmd_augmented`: the Gram matrices
    /// accumulated copy by copy when their conditioning certifies it (`gram_min_rcond`),
    /// otherwise the truncated SVD of the stack. [`DmdFit::singular_values`] are those of the
    /// stacked `Y1` either way.
    ///
    /// With `stable_rho_max`, also the stable fit of the same snapshot pairs: the plain `K`'s
    /// eigenvalues (values only) decide it: every `|lambda| <= rho_max` gives
    /// `StableMethod::Unchanged` at once (the plain `K`, as `koopman_linalg::fit_dmd_stable_from`
    /// returns it, whose own eigendecomposition is skipped; the eigenvalues without eigenvectors
    /// may differ from those by rounding, which only matters for a modulus within rounding of
    /// `rho_max`); otherwise `fit_dmd_stable_from` runs (eigenvalues clipped to the radius and
    /// re-fitted by constrained least squares). On the Gram route its quadratic programme is
    /// built from the equivalent `m x m` pair, so it is the stack's in exact arithmetic.
    ///
    /// # Errors
    /// Encoder errors (non-finite input), fit errors (fewer than 2 delay states, rank zero, ...),
    /// a defective fitted `K` (singular modes) in the stable fit.
    ///
    /// # Panics
    /// If `traj_delay` does not have the encoder's input dimension as rows, or the `state` rows
    /// exceed it (caller bug).
    #[track_caller]
    pub fn fit(&self, model: &Autoencoder, traj_delay: MatRef<'_, f64>) -> Result<DemoFit> {
        let p = &self.0;
        let pairs = fit_pairs(
            model,
            traj_delay,
            p.kfit,
            p.truncation,
            &p.noisy,
            p.stream,
            p.route,
            GramRoute {
                min_rcond: p.gram_min_rcond,
            },
            p.state,
        )?;
        let Some(rho_max) = p.stable_rho_max else {
            return Ok(DemoFit {
                fit: pairs.fit,
                codes: pairs.codes,
                route: pairs.route,
                stable: None,
            });
        };
        let eigenvalues = koopman_linalg::eigenvalues(pairs.fit.k.as_ref())?;
        let rho = eigenvalues.iter().map(|l| l.norm()).fold(0.0, f64::max);
        let stable = if rho <= rho_max {
            StableFit {
                k: pairs.fit.k.clone(),
                rank: pairs.fit.rank,
                spectral_radius_before: rho,
                spectral_radius: rho,
                n_clipped: 0,
                method: koopman_linalg::StableMethod::Unchanged,
            }
        } else {
            koopman_linalg::fit_dmd_stable_from(
                &pairs.fit,
                pairs.y1.as_ref(),
                pairs.y2.as_ref(),
                rho_max,
            )?
        };
        Ok(DemoFit {
            fit: pairs.fit,
            codes: pairs.codes,
            route: pairs.route,
            stable: Some(StableDemoFit {
                stable,
                eigenvalues,
            }),
        })
    }
}

/// A new demonstration's own Koopman operator from the frozen encoder
/// ([`ValidDemoFitParams::fit`]).
#[derive(Debug, Clone)]
pub struct DemoFit {
    /// The plain fit `Y2 pinv(Y1)`: `K`, its kept rank and the singular values of `Y1`.
    pub fit: DmdFit,
    /// The observables of the clean delay states (the codes `Phi(X^(d))`, `m x N`, with the
    /// `state` rows appended: `(m + count) x N`).
    pub codes: Mat<f64>,
    /// The route used.
    pub route: FitRoute,
    /// The stable fit, with `stable_rho_max` (`None` otherwise).
    pub stable: Option<StableDemoFit>,
}

/// The stable part of a [`DemoFit`].
#[derive(Debug, Clone)]
pub struct StableDemoFit {
    /// The stable fit: [`StableFit::k`] has spectral radius at most `rho_max` by construction
    /// (an already stable fit unchanged); it reports the radius before and after and the clipped
    /// count.
    pub stable: StableFit,
    /// The eigenvalues of the plain [`DemoFit::fit`]'s `K` (`koopman_linalg::eigenvalues`, in
    /// `koopman_linalg::eigen`'s order).
    pub eigenvalues: Vec<koopman_linalg::c64>,
}

//! The per-demo fit of `K` with the frozen encoder: its parameters, the least-squares fit on
//! the clean and noisy snapshot pairs of the codes, and the optional stable fit.

use autoencoder::Autoencoder;
use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, FitRoute, GramRoute, StableFit, Truncation, GRAM_MAX_COND};

use super::codes::encode_blocks;
use super::settings::{noisy_fit, KFit, StateRows};
use crate::config::EvalConfig;
use crate::Result;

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
    /// The noise-augmentation options of [`KFit::NoisyCodes`](crate::KFit::NoisyCodes) (copies, sigma, seed, column
    /// budget; see [`noisy_fit`]).
    pub noisy: EvalConfig,
    /// Stream of the augmentation noise (the LASA runner and `kdmp` use
    /// `metrics::stream_for_name` of the demo's name).
    pub stream: u64,
    /// Rows of the delay state appended to the codes as observables ([`StateRows::none`](crate::StateRows::none): the
    /// codes alone; [`Readout::StateInclusive`](crate::Readout::StateInclusive): `n` rows, see [`StateRows::of`](crate::StateRows::of)).
    pub state: StateRows,
    /// `Some(rho_max)`: also the stable fit (`koopman_linalg::fit_dmd_stable_from`, spectral
    /// radius at most `rho_max`, in `(0, 1]`) of the same snapshot pairs; `None`: the plain fit
    /// only.
    pub stable_rho_max: Option<f64>,
    /// [`FitRoute::Gram`] (the Gram route when `gram_max_cond` certifies it, else the stack)
    /// or [`FitRoute::Stack`] (always the truncated SVD of the stacked pairs, the reference).
    pub route: FitRoute,
    /// Largest condition number of the stacked `Y1` for which [`FitRoute::Gram`] keeps the Gram
    /// route (`koopman_linalg::GramRoute::max_cond`; `>= 1`, infinity allowed; default
    /// [`GRAM_MAX_COND`] = `1e4`; `1` forces the stack's SVD in practice).
    pub gram_max_cond: f64,
}

impl Default for DemoFitParams {
    /// Clean codes, the protocol's truncation, the default noise options, stream 0, the codes
    /// alone, no stable fit, the Gram route certified by [`GRAM_MAX_COND`].
    fn default() -> Self {
        Self {
            kfit: KFit::Clean,
            truncation: Truncation::default_rel(),
            noisy: EvalConfig::default(),
            stream: 0,
            state: StateRows::none(),
            stable_rho_max: None,
            route: FitRoute::Gram,
            gram_max_cond: GRAM_MAX_COND,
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
    /// for `stable_rho_max` outside `(0, 1]` or `gram_max_cond` below 1 or NaN (named
    /// `max_cond`); [`Error::InvalidConfig`](crate::Error::InvalidConfig) for a non-finite or
    /// negative `noisy.noisy_fit_sigma` with [`KFit::NoisyCodes`](crate::KFit::NoisyCodes).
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
            max_cond: self.gram_max_cond,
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
    /// (`n_d x N`, columns = delay states) and fits `K Y1 ~= Y2` on its [`observables`](crate::observables) (the
    /// codes plus the `state` rows) over the clean and, for [`KFit::NoisyCodes`](crate::KFit::NoisyCodes), the
    /// noise-augmented snapshot pairs (drawn from `ChaCha8(noisy.noisy_fit_seed)` on `stream`,
    /// copy by copy, state by state), by `koopman_linalg::fit_dmd_augmented`: the Gram matrices
    /// accumulated copy by copy when their conditioning certifies it (`gram_max_cond`),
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
                max_cond: p.gram_max_cond,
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

pub(super) struct PairFit {
    pub(super) fit: DmdFit,
    pub(super) y1: Mat<f64>,
    pub(super) y2: Mat<f64>,
    pub(super) codes: Mat<f64>,
    pub(super) route: FitRoute,
}

/// `K Y1 ~= Y2` over the clean and (for [`KFit::NoisyCodes`](crate::KFit::NoisyCodes)) noise-augmented snapshot pairs,
/// by `koopman_linalg::fit_dmd_augmented` (the Gram route when `route` allows and
/// `gram` certifies it, else the truncated SVD of the stacked pairs); the
/// observables are the codes plus the `state` rows of the delay state ([`Readout::state_rows`]).
#[allow(clippy::too_many_arguments)]
#[track_caller]
pub(super) fn fit_pairs(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    route: FitRoute,
    gram: GramRoute,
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
        gram,
    )?;
    Ok(PairFit {
        fit: a.fit,
        y1: a.y1,
        y2: a.y2,
        codes: codes.clean().to_owned(),
        route: a.route,
    })
}

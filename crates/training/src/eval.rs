//! Evaluation with the frozen encoder: every demonstration (a letter trained on or not, a user's
//! demo) gets its own `K` from one pseudo-inverse of its own latent codes
//! ([`DemoFitParams`] -> [`DemoFitParams::check`] -> [`ValidDemoFitParams::fit`]), then the
//! paper's single and noisy reconstructions ([`evaluate_demo`]). Nothing here knows LASA: the
//! letter loops of the tables (a `protocol::Letter` -> [`Demo`], [`DemoResult`] ->
//! `protocol::LetterResult`) are `protocol::admd`.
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
//!    certifies it (`DemoFitParams::gram_max_cond`, default [`GRAM_MAX_COND`]; E_pred of the protocol evaluation agrees with the stack's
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

mod codes;
mod demo;
mod fit;
mod settings;
#[cfg(test)]
mod tests;

pub use self::codes::{observables, EncoderObservables};
pub use self::demo::{evaluate_demo, Demo, DemoResult, Reconstruction};
pub use self::fit::{DemoFit, DemoFitParams, StableDemoFit, ValidDemoFitParams};
pub use self::settings::{
    fit_label, noisy_fit, EvalSettings, FilterName, Horizon, KFit, Readout, StateRows,
    DEFAULT_NOISY_COLUMN_BUDGET, FIT_THREADS, STATE_INCLUSIVE_NOISY_SIGMA,
};
pub use koopman_linalg::{FitRoute, GramRoute, GRAM_MAX_COND};
pub use metrics::noisy_copies;

//! Differentiable eDMD for candle: `K = Y2 pinv(Y1)` and the Koopman rollout as custom ops with
//! exact backward passes.
//!
//! # The two ops
//!
//! * [`koopman_fit`] : `(Y1, Y2)` (both m x N, f64, CPU) -> `K = Y2 pinv_r(Y1)` (m x m), where
//!   `pinv_r` is the pseudo-inverse of the rank-r truncation of `Y1` and r is chosen by a
//!   [`Truncation`] (`RelTol`: keep `sigma_j > tol * sigma_1`; `AbsTol`: `sigma_j > tol`;
//!   `Rank(r)`: the first r). [`koopman_fit_shifted`] takes one trajectory `y` and uses
//!   `Y1 = y[:, 0..N-1]`, `Y2 = y[:, 1..N]` (two `narrow` views, so candle adds both gradients).
//! * [`rollout`] : `(K, z0)` -> `Z = [K z0, K^2 z0, ..., K^steps z0]` (m x steps) as ONE graph
//!   node (no per-step nodes).
//!
//! # Maths of the fit
//!
//! Let `W = Y1 Y1^T = U diag(lam) U^T` (`lam = sigma^2`, non-increasing, `U` m x m orthogonal)
//! and `C = Y2 Y1^T`. For every `Y1`, `pinv(trunc_r(Y1)) = V_r S_r^-1 U_r^T = Y1^T Q` with
//! `Q = U_r diag(1/lam_r) U_r^T`, the rank-r pseudo-inverse of the symmetric `W`. Hence
//! `K = C Q`, and `Q` is a *spectral function* of `W`: `Q = U phi(diag(lam)) U^T` with
//! `phi(l) = 1/l` on the kept eigenvalues and `0` on the discarded ones. While
//! `sigma_r > sigma_{r+1}` the kept index set is locally constant and `phi` is smooth, so the
//! Daleckii-Krein theorem gives the exact derivative
//! `dQ = U (F o (U^T dW U)) U^T` with the divided differences
//!
//! | block (i, j) | `F_ij` |
//! |---|---|
//! | kept, kept | `(1/lam_i - 1/lam_j)/(lam_i - lam_j) = -1/(lam_i lam_j)` (no degeneracy problem) |
//! | kept i, discarded j | `1/(lam_i (lam_i - lam_j))` |
//! | discarded, discarded | `0` |
//!
//! **What is differentiated**: the forward map itself, `(Y1, Y2) -> Y2 pinv(trunc_r(Y1))` for the
//! kept rank r held fixed, in *every* direction (the discarded singular values are not frozen).
//! It matches central finite differences for random perturbations as long as the gap
//! `sigma_r - sigma_{r+1}` is not tiny relative to the step. With `G = dL/dK`, `Gamma = U^T G U`,
//! `Chat = U^T C U`, `M = Chat^T Gamma`, `T = Q G^T` and `E = Y2 - K Y1` (the fit residual):
//!
//! ```text
//! dL/dY2 = G pinv_r(Y1)^T = G Q Y1            (= G U_r S_r^-1 V_r^T)
//! dL/dY1 = T E + U X U^T Y1,   X_ij = -M_ij/(lam_i lam_j)              (i, j kept)
//!                              X_ij = (M_ij + M_ji)/(lam_i (lam_i - lam_j))   (i kept, j discarded)
//!                              X_ij = (M_ij + M_ji)/(lam_j (lam_j - lam_i))   (i discarded, j kept)
//!                              X_ij = 0                                (both discarded)
//! ```
//!
//! (derivation: `dL = <G, dY2 Y1^T Q + Y2 dY1^T Q + C dQ>`, `dW = dY1 Y1^T + Y1 dY1^T`; the
//! `Q G^T Y2` term is split as `T E + T K Y1`, and `T K` cancels the kept-kept part of
//! `F o M^T`.) At full rank this is the known formula
//! `dL/dY1 = -K^T G pinv(Y1)^T + (Y1 Y1^T)^-1 G^T (Y2 - K Y1)`.
//!
//! **Relation to Golub & Pereyra (1973)**, "The differentiation of pseudo-inverses and nonlinear
//! least squares problems whose variables separate", SIAM J. Numer. Anal. 10(2): for constant
//! rank, `dP = -P dA P + P P^T dA^T (I - A P) + (I - P A) dA^T P^T P` (with `A P = U_r U_r^T`,
//! `P A = V_r V_r^T`), which contracts to
//! `dL/dY1 = -K^T G P^T + (I - U_r U_r^T) G^T K P^T + P^T P G^T E`. In the `X` notation this is
//! `X_ij = 0` (kept i, discarded j) and `X_ij = M_ji / lam_j^2` (discarded i, kept j): the
//! derivative of `pinv` on the rank-r manifold at `A_r` (the discarded part of `Y1` treated as
//! zero). It equals the exact derivative when the discarded singular values are 0 and differs by
//! `O(sigma_{r+1} / sigma_r)` otherwise. Select it with [`TruncatedGradient::GolubPereyra`]
//! (default: [`TruncatedGradient::Exact`]).
//!
//! # Maths of the rollout
//!
//! `z_j = K z_{j-1}` (j = 1..steps). With `G_j = dL/dz_j`, the adjoint recurrence
//! `a_steps = G_steps`, `a_j = G_j + K^T a_{j+1}` gives `dL/dK = sum_j a_j z_{j-1}^T`
//! (one m x steps x m product) and `dL/dz0 = K^T a_1`.
//!
//! # Design
//!
//! * Forward factorisation ([`Solver::Auto`], all `Par::Seq`, m ~ 20 so every decision is made on
//!   m x m matrices; the only O(N) work is a few m x m x N products):
//!   1. **Cholesky** of `W` (unblocked, m^3/3 flops: [`koopman_linalg::cholesky_inverse`]) when the truncation provably keeps all m
//!      values: with the certified bounds `lam_max <= ||W^2||_F^(1/2)` and
//!      `1/lam_min <= ||W^-2||_F^(1/2)` (each loose by at most `m^(1/4)`), it requires their
//!      ratio `<= gram_max_cond^2` and the truncation test to pass on the bounds. Normal-equation error is about `eps * cond(Y1)^2`.
//!   2. else the **Householder QR of `[Y1^T | Y2^T]`** (vectorised, about `8 m^2 N` flops:
//!      [`koopman_linalg::householder_qr_in_place`]; all
//!      `min(2m, N)` columns reduced; `K = (Y2 Q1) R11^{-T}`, backward on the orthonormal factors:
//!      `dL/dY2 = (G R11^{-1}) Q1^T`, `dL/dY1 = (-K^T G R11^{-1}) Q1^T + (R11^{-1} R11^{-T} G^T
//!      R22^T) Q2^T`, the residual being exactly `E = R22^T Q2^T`, with `Q^T` applied in compact WY
//!      form), when its certified bounds
//!      `sigma_max <= ||R||_F + delta`, `sigma_min >= 1/||R^{-1}||_F - delta` (`delta` the
//!      Householder backward-error bound) prove that the truncation keeps all m values. Accurate
//!      to about `eps * cond(Y1)` like the SVD (no Gram matrix), so no `gram_max_cond` limit
//!      applies. This is the usual tier for trained codes (cond(Y1) ~ 1e3 to 1e5 on the LASA
//!      letters). Its backward must not be the normal-equation form of the Cholesky tier
//!      (`W^{-1} G^T (Y2 - K Y1) - K^T G W^{-1} Y1`): there the m x m coefficients, of norm
//!      `||G|| / sigma_min^2`, multiply `Y1` and `Y2` themselves, so rounding is amplified by
//!      `cond(Y1)^2`, and after the chain rule's cancellations the encoder gradient on the real
//!      letters was 1e-4 to 1e-1 off (the training crate's finite-difference test on the
//!      7 LASA training letters guards it). The Cholesky and Gram-eigen tiers keep the `W`-based
//!      form: they only run where `cond(Y1) <= gram_max_cond`, where it is accurate.
//!   3. else the **symmetric eigen-decomposition of `W`** (faer), if the kept part has
//!      `sigma_1/sigma_r <= gram_max_cond` and a tolerance threshold lies above the eigenvalue
//!      noise floor (`RelTol(tol)` needs `tol >= 1/gram_max_cond`), so the kept/discarded
//!      decision is reliable.
//!   4. else the **SVD of Y1** (faer; `K = (Y2 V_r) S_r^-1 U_r^T`, backward uses `V` explicitly),
//!      accurate to `eps * cond(Y1)`.
//!
//!   [`KoopmanFitParams::gram_max_cond`] defaults to `1e3` ([`DEFAULT_GRAM_MAX_COND`]): worst-case
//!   relative error of K about `2e-10` on the Gram paths. The tests check that the paths agree
//!   with a least-squares reference (within `1e-14 cond^2` on the Gram paths, `1e-14 cond` for
//!   QR and SVD), and every path against finite differences.
//! * The op object stores the forward factorisation (a few m x m matrices; plus `V` for the SVD
//!   path) for its backward; `Y1`, `Y2` are read from the graph, strided views (e.g. `narrow`)
//!   are used in place without copies.
//! * faer's AVX-512 kernels leave the upper AVX state dirty, which makes later libm calls on the
//!   same thread (candle's `exp`/`elu`) ~15-35x slower; every `cpu_fwd`/`bwd` ends with
//!   [`cpu_dispatch::clear_upper_avx_state`] (`vzeroupper`). The bench `avx_trap/elu_after_fit` guards this.
//! * [`dense`] exposes the same forward and backward numerics on faer matrices, without candle
//!   (`fit_forward[_shifted]`, `fit_backward[_shifted]` accumulating into caller buffers,
//!   `rollout_forward`, `rollout_backward`); the candle ops call them, and so does the training
//!   crate's native engine. The fit's backward is a short list of `coef * rhs` terms (m x m
//!   coefficients times `Y1`, `Y2` or `V^T`), so its O(N) work is a few m x m x N products.
//! * In [`Solver::Auto`], when the Cholesky tier's Rayleigh-quotient bounds already prove
//!   `cond(W) > gram_max_cond^2` (and the truncation threshold lies below the eigenvalue noise
//!   floor), the eigen tier is skipped: it would reject `W`, so the result is the same.
//! * f64 and CPU only (typed errors otherwise). Second-order derivatives are not supported (the
//!   gradients returned by `bwd` are constants in the graph).
//!
//! # Example
//!
//! ```
//! use candle_core::{Device, Tensor, Var};
//! use koopman_autodiff::{koopman_fit_shifted, rollout, Truncation};
//!
//! // A latent trajectory y = tanh(W x) with trainable W (20 x 2), 41 snapshots.
//! let dev = Device::Cpu;
//! let t: Vec<f64> = (0..41).map(|i| i as f64 * 0.1).collect();
//! let x = Tensor::from_vec(
//!     t.iter().map(|t| t.cos()).chain(t.iter().map(|t| t.sin())).collect::<Vec<_>>(), (2, 41), &dev)?;
//! let w = Var::from_tensor(&Tensor::from_vec(
//!     (0..40).map(|i| ((i * 7 % 11) as f64 - 5.0) / 5.0).collect::<Vec<_>>(), (20, 2), &dev)?)?;
//! let y = w.as_tensor().matmul(&x)?.tanh()?;
//! let k = koopman_fit_shifted(&y, Truncation::RelTol(1e-10))?;            // 20 x 20
//! let z = rollout(&k, &y.narrow(1, 0, 1)?, 40)?;                          // 20 x 40
//! let loss = (z - y.narrow(1, 1, 40)?)?.sqr()?.mean_all()?;               // linear loss
//! let grads = loss.backward()?;
//! let dw = grads.get(w.as_tensor()).expect("gradient reaches W");
//! assert_eq!(dw.dims(), &[20, 2]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod dense;
mod error;
mod fit;
mod ops;
mod params;
mod qr;
mod rollout;
mod terms;

pub use error::{Error, Result};
pub use ops::{KoopmanFitOp, RolloutOp};
pub use params::{
    FitMethod, KoopmanFitConfig, KoopmanFitParams, Solver, TruncatedGradient, DEFAULT_GRAM_MAX_COND,
};

pub use koopman_linalg::Truncation;

use candle_core::Tensor;

/// What [`koopman_fit_with`] returns.
#[derive(Debug, Clone)]
pub struct KoopmanFitOutput {
    /// `K = Y2 pinv_r(Y1)`, m x m, recorded for autograd.
    pub k: Tensor,
    /// The kept rank r.
    pub rank: usize,
    /// The factorisation used in the forward pass.
    pub method: FitMethod,
}

/// `K = Y2 pinv_r(Y1)` (m x m) for f64 CPU tensors `Y1`, `Y2` (both m x N) with the truncation
/// `t`, differentiable w.r.t. both inputs. Other settings at their defaults
/// ([`KoopmanFitParams::new`]).
pub fn koopman_fit(y1: &Tensor, y2: &Tensor, t: Truncation) -> candle_core::Result<Tensor> {
    Ok(koopman_fit_with(y1, y2, &KoopmanFitParams::new(t).check()?)?.k)
}

/// [`koopman_fit`] that also returns the kept rank.
pub fn koopman_fit_with_rank(
    y1: &Tensor,
    y2: &Tensor,
    t: Truncation,
) -> candle_core::Result<(Tensor, usize)> {
    let out = koopman_fit_with(y1, y2, &KoopmanFitParams::new(t).check()?)?;
    Ok((out.k, out.rank))
}

/// [`koopman_fit`] with explicit, validated parameters; returns K, the rank and the method.
pub fn koopman_fit_with(
    y1: &Tensor,
    y2: &Tensor,
    cfg: &KoopmanFitConfig,
) -> candle_core::Result<KoopmanFitOutput> {
    let op = KoopmanFitOp::new(*cfg);
    let cache = op.cache.clone();
    let k = y1.apply_op2(y2, op)?;
    let guard = cache.lock().unwrap_or_else(|e| e.into_inner());
    let c = guard
        .as_ref()
        .ok_or(Error::MissingForward { op: "koopman-fit" })?;
    Ok(KoopmanFitOutput {
        k,
        rank: c.rank,
        method: c.method,
    })
}

/// `K` from one trajectory `y` (m x N): `Y1 = y[:, 0..N-1]`, `Y2 = y[:, 1..N]` (views via
/// `narrow`, so the gradient w.r.t. `y` sums both contributions).
pub fn koopman_fit_shifted(y: &Tensor, t: Truncation) -> candle_core::Result<Tensor> {
    Ok(koopman_fit_shifted_with(y, &KoopmanFitParams::new(t).check()?)?.k)
}

/// [`koopman_fit_shifted`] with explicit parameters.
pub fn koopman_fit_shifted_with(
    y: &Tensor,
    cfg: &KoopmanFitConfig,
) -> candle_core::Result<KoopmanFitOutput> {
    let (_, n) = y.dims2()?;
    if n < 2 {
        return Err(Error::Shape {
            what: format!("koopman_fit_shifted needs at least 2 snapshots, got {n}"),
        }
        .into());
    }
    let y1 = y.narrow(1, 0, n - 1)?;
    let y2 = y.narrow(1, 1, n - 1)?;
    koopman_fit_with(&y1, &y2, cfg)
}

/// Fused rollout: `Z = [K z0, K^2 z0, ..., K^steps z0]` (m x steps) for `K` (m x m) and `z0`
/// (m or m x 1), one graph node with an adjoint-recurrence backward.
pub fn rollout(k: &Tensor, z0: &Tensor, steps: usize) -> candle_core::Result<Tensor> {
    k.apply_op2(z0, RolloutOp::new(steps)?)
}

#[cfg(test)]
mod tests;

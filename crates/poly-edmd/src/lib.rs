//! Polynomial extended DMD (eDMD) baseline: monomial dictionary, lift, fit, reconstruct.
//!
//! # Maths
//! For a trajectory `x_1, ..., x_T` in `R^n`, the dictionary `g: R^n -> R^k` holds every monomial
//! of total degree `<= p`, `k = C(n+p, p)` (10 for `n = 2, p = 3`; 15 for `p = 4`), ordered by degree
//! then lexicographically (`1, x, y, x², xy, y², x³, ...`). With the lifted snapshot matrices
//! `Y1 = [g(x_1) .. g(x_{T-1})]` and `Y2 = [g(x_2) .. g(x_T)]`, the Koopman matrix is
//! `K = Y2 pinv(Y1)` with a truncated SVD pseudo-inverse (`koopman_linalg::fit_dmd`).
//! A reconstruction starts from `g(x_1)` and takes `K^m g(x_1)`, `m = 1..T-1`; the map back to
//! measurement space (the paper's `h`) reads the linear monomials, rows `1..=n`.
//! Unstable modes can be filtered with a [`koopman_linalg::FilterPolicy`].
//!
//! # Design
//! [`PolyEdmdParams`] (unchecked) -> [`PolyEdmdParams::check`] -> [`PolyEdmd`] ->
//! [`PolyEdmd::fit`] -> [`PolyEdmdModel`]. Degree 1 is plain DMD on `[1; x]`.
//! [`PolyEdmdModel::rollout_batch`] propagates many initial conditions with one matrix product
//! per step (used by the noisy-reconstruction evaluation); [`PolyEdmdModel::rollout_batch_errors`]
//! also returns each step's squared errors against a lifted truth, computed in the product kernel,
//! and [`PolyEdmdModel::rollout_lifted_batch_errors`] does the same from vectors already in the
//! lifted space (e.g. the mean and centred factor of an ensemble, as the protocol's noisy
//! evaluation uses).
//! The fit takes the QR route (`koopman_linalg::fit_dmd_qr`) unless it is ill conditioned
//! (`cond_r` above [`PolyEdmdParams::qr_fit_max_cond`], default [`QR_FIT_MAX_COND`]), where the
//! reference SVD of `Y1` is used.
//!
//! # Example
//! ```
//! use faer::Mat;
//! use koopman_linalg::FilterPolicy;
//! use poly_edmd::PolyEdmdParams;
//!
//! // A decaying rotation sampled at 50 instants.
//! let x = Mat::from_fn(2, 50, |i, j| {
//!     let (r, a) = (0.97f64.powi(j as i32), 0.15 * j as f64);
//!     if i == 0 { r * a.cos() } else { r * a.sin() }
//! });
//! let model = PolyEdmdParams::new(3).check()?.fit(x.as_ref())?;
//! assert_eq!(model.dictionary.len(), 10);
//! let rec = model.reconstruct(&[x[(0, 0)], x[(1, 0)]], 49, FilterPolicy::None)?;
//! assert_eq!((rec.measurement.nrows(), rec.measurement.ncols()), (2, 49));
//! assert!((rec.measurement[(0, 48)] - x[(0, 49)]).abs() < 1e-6);
//! Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod dictionary;
pub mod error;
mod kernels;
pub mod model;

pub use dictionary::{
    dictionary_size, monomial_exponents, MonomialDictionary, MAX_DICTIONARY_SIZE,
};
pub use error::{Error, Result};
pub use model::{
    check_truncation, PolyEdmd, PolyEdmdModel, PolyEdmdParams, Reconstruction, QR_FIT_MAX_COND,
};

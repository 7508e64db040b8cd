//! Koopman movement primitives that arrive: one demonstration and a frozen encoder give a
//! [`Primitive`] that converges to its goal from any start, can be sent to a new start and goal,
//! played faster or slower at any output rate, and stepped in closed loop.
//!
//! # Pipeline
//!
//! [`PrimitiveParams`] -> [`PrimitiveParams::check`] -> [`Primitive::fit`]`(model, demo, dt,
//! params)` -> [`Primitive::generate`] / [`Primitive::stepper`] + [`Stepper::step`].
//!
//! # Maths
//!
//! **Demo and windows.** The demo `x_0 .. x_{T-1}` (`n x T`, period `dt`) is divided by
//! `c = scale_factor` (the encoder's units) and **padded**: `d` copies of `x_0` before it (the
//! robot starts at rest) and `p = goal_padding` (default `d`) copies of the goal `g = x_{T-1}`
//! after it. The delay windows `w_j = [x_{j-d}; ..; x_j]` (oldest first, `n (d + 1)` values, the
//! encoder's input) are taken for `j = 0 .. T + p - 1`, so `w_0 = [x_0 .. x_0]` (a start needs
//! one state), window `j < T` ends with the demo's sample `x_j` (the reconstruction covers all
//! `T` samples, the last ones included), and the last window is `w_g = [g .. g]`.
//!
//! **Goal-relative observables.**
//!
//! ```text
//! z(w) = [ Phi(w) - Phi(w_g) ;  x_newest(w) - g ]        (m + n values)
//! ```
//!
//! so `z(w_g) = 0` exactly. `K` is the least-squares solution of `K z(w_j) ~= z(w_{j+1})` over
//! the clean pairs and those of `noisy_copies` copies of the windows with `N(0, noise_sigma^2)`
//! on every component (the noise-augmented fit of `docs/protocol.md`, which makes `K` robust to
//! states off the demo), solved through the Gram matrices when certified
//! ([`fit::GRAM_MIN_RCOND`]) or the truncated SVD of the stacked pairs. Then, if its spectral
//! radius exceeds
//!
//! ```text
//! rho_max = settle_residual ^ (1 / (settle_durations (T - 1)))
//! ```
//!
//! (every mode decays by `settle_residual` within `settle_durations` demo durations), `K` is
//! re-fitted with `koopman_linalg::fit_dmd_stable_from` (eigenvalues clipped to `rho_max` and
//! re-fitted by constrained least squares, eigenvectors fixed). The fit fails with
//! [`Error::NotContracting`] unless the computed `rho(K) < 1`.
//!
//! **Readout.** The state is read linearly from the last `n` observables:
//! `x = g + c C z`, `C = [0 I_n]`.
//!
//! **The convergence guarantee.** (1) The goal is an equilibrium: `z(w_g) = 0` and `K 0 = 0`
//! for any linear `K`, so the motion resting at `g` stays there. (2) Every rollout converges to
//! it: `rho(K) < 1` implies `K^k -> 0` (Gelfand: `||K^k||^(1/k) -> rho(K)`), so for **every**
//! initial observable vector `z_0` — the demo's start, any other start, a pushed state —
//! `z_k = K^k z_0 -> 0` geometrically, at a rate that is eventually `rho(K)^k` up to a
//! polynomial factor, and the readout `x_k = g + c C z_k -> g`. No condition on the start or the
//! encoder is needed; the argument is about the linear rollout, which is what [`Primitive::
//! generate`] computes. (3) The similarity transform below is an affine bijection fixing
//! `S(g) = g'`, so the transformed motion converges to `g'`. (4) In closed loop
//! ([`Stepper::step`]) the re-lifted measured window changes `z_k`; once disturbances stop and
//! the robot follows the commands, the rollout from the last re-lifted `z` converges as in (2).
//! What the guarantee does not say: how close the motion stays to the demo (that is the fit's
//! accuracy, measured in `docs/primitives.md`), or how fast a nearly-1 mode with a large
//! amplitude settles within a finite horizon (that is `rho_max`, an explicit parameter).
//!
//! **New start and goal.** Generation runs in the demo's frame from `z(w_0)` and maps every
//! sample through `S(x) = g' + a R (x - g)`, the minimal rotation `R` taking the direction of
//! `x_0 - g` to that of `s' - g'` and the scale `a = |s' - g'| / |x_0 - g|`
//! ([`similarity::Similarity`]). The shape is preserved exactly (no per-axis scaling, so no
//! mirroring or overshoot when the goal moves close to the start, the failure of DMPs' per-axis
//! `g - y0` scaling), the motion starts exactly at `s'` and arrives at `g'`. Unchanged start and
//! goal give the identity. `s' = g'` is [`Error::DegenerateStartGoal`]; a demo with
//! `x_0 = g` (within `min_span` of its extent) accepts no new start or goal
//! ([`Error::DegenerateDemo`]) but generates and steps unchanged.
//!
//! **tau and output rate.** Output sample `k` is at demo time `s_k = k h`,
//! `h = dt_out / (tau dt)` demo samples (`tau = 0.5`: twice as fast). With
//! `K = V diag(lambda) V^{-1}`, `z(s) = Re(V diag(lambda^s) V^{-1} z_0)` on the principal
//! branch: conjugate pairs give real values exactly; a **negative real eigenvalue** (a mode
//! alternating in sign each step, which has no real continuous-time generator) contributes
//! `Re(lambda^s) = |lambda|^s cos(pi s)`, equal to `lambda^s` at integer `s` and bounded by
//! `|lambda|^s`, so convergence is kept. `lambda^{kh}` is computed as `(lambda^h)^k`. When the
//! real eigenvector basis has condition number above `max_mode_condition` (default `1e8`: a
//! nearly **defective** `K`, whose modal sums lose `cond * eps`), or the eigendecomposition
//! fails, generation instead rolls out integer steps `K^j z_0` and interpolates linearly in
//! demo time; the stepper then uses `(1 - f) K^p + f K^(p+1)` (`p = floor h`, `f = h - p`),
//! whose eigenvalues `lambda^p ((1 - f) + f lambda)` still have modulus `< 1`. Integer `h`
//! always uses exact powers in the stepper.
//!
//! **Closed loop.** A [`Stepper`] carries a lifted state `z_k` and the history of measured
//! states. [`Stepper::step`]`(observed)` maps the measurement into the demo frame (`S^{-1}`)
//! and compares it with the state it expected, `g + c C z_k`. If they differ by more than
//! `relift_tolerance` times the demo's extent (a push, or the first step), it **re-lifts**:
//! the delay window at demo spacing is rebuilt from the measured history (linear
//! interpolation in time when the control period is not the demo's; before the first
//! measurement, the first one, at rest) and `z_k = z(w_measured)`. Otherwise it keeps `z_k`
//! and replaces its state rows by the measurement, `C z_k = x_measured - g`. Then
//! `z_{k+1} = A_h z_k` and the command is `S(g + c C z_{k+1})`. The guarantee: between
//! re-lifts the loop is the linear system `z_{k+1} = A_h (z_k + [0; e_k])` driven by the
//! tracking error `e_k` (`|e_k|` below the tolerance), which with `rho(A_h) < 1` is
//! input-to-state stable: it converges to the goal when the error vanishes and stays within a
//! bound proportional to the tolerance otherwise; a re-lift restarts it from the measured
//! window. So a pushed robot continues from where it is and arrives, as long as pushes stop.
//! Re-lifting at every step (`relift_tolerance = 0`) is a nonlinear feedback through the
//! encoder with no such guarantee (it can diverge far from the demo: tested).
//!
//! # Example
//!
//! ```
//! use autoencoder::{Autoencoder, AutoencoderConfig};
//! use primitive::{GenerateOptions, Primitive, PrimitiveParams};
//!
//! // A random encoder on 2-D windows of 5 delays, and a curved 2-D demo ending at (0, 0).
//! let config = AutoencoderConfig { input_dim: 12, latent_dim: 6, hidden: vec![8], ..Default::default() }
//!     .check()?;
//! let model = Autoencoder::new(&config, 1)?;
//! let demo = faer::Mat::from_fn(2, 60, |i, j| {
//!     let u = j as f64 / 59.0;
//!     let r = 1.0 - u;
//!     if i == 0 { r * (3.0 * u).cos() } else { r * (3.0 * u).sin() }
//! });
//! let params = PrimitiveParams::default().check()?;
//! let p = Primitive::fit(&model, demo.as_ref(), 0.01, &params)?;
//! assert!(p.spectral_radius() < 1.0);
//!
//! // A new goal, twice as slow, at a 10x output rate, for 20 demo durations.
//! let opts = GenerateOptions { goal: Some(vec![0.5, 0.5]), tau: 2.0, dt: Some(0.001), ..GenerateOptions::new(20 * 2 * 590) };
//! let x = p.generate(&opts)?;
//! let last = x.ncols() - 1;
//! assert!((x[(0, last)] - 0.5).abs() < 1e-6 && (x[(1, last)] - 0.5).abs() < 1e-6);
//! assert_eq!((x[(0, 0)], x[(1, 0)]), (1.0, 0.0)); // starts exactly at the demo's start
//!
//! // Closed loop: the commanded state from a measured one.
//! let mut s = p.stepper(&GenerateOptions::new(0))?;
//! let next = s.step(&[1.0, 0.0])?;
//! assert!((next[0] - x[(0, 0)]).abs() < 0.5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod encoder;
mod error;
pub mod fit;
mod params;
mod primitive;
pub mod similarity;

pub use encoder::FrozenEncoder;
pub use error::{Error, Result};
pub use fit::{FitReport, FitRoute, MIN_SAMPLES};
pub use params::{NoiseTargets, PrimitiveParams, ValidPrimitiveParams};
pub use primitive::{GenerateOptions, Modal, Primitive, Stepper};

#[cfg(test)]
mod tests;

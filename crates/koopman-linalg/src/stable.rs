//! Stable Koopman fit: `K` with spectral radius `<= rho_max` by construction.
//!
//! # Method (eigenvalue clipping + eigenvalue least squares with fixed eigenvectors)
//!
//! 1. Fit `K = Y2 pinv(Y1)` as [`fit_dmd`] does and eigendecompose `K = V diag(lambda) V^{-1}`
//!    ([`eigen`]).
//! 2. If every `|lambda_j| <= rho_max`, return `K` unchanged ([`StableMethod::Unchanged`]).
//! 3. Otherwise clip: `mu_j = rho_max lambda_j / |lambda_j|` for `|lambda_j| > rho_max` (a conjugate
//!    pair together, so the operator stays real); `K_c = V diag(mu) V^{-1}` is the plain clipped
//!    operator (the `Stabilize` idea of the eigenmode-filtering section of the paper, with a radius
//!    `rho_max` instead of 1).
//! 4. Re-fit the eigenvalues with the eigenvectors held fixed: minimise the one-step residual
//!    `||Y2 - V diag(d) V^{-1} Y1||_F` over all `d` with `|d_j| <= rho_max` and conjugate structure.
//!    In the real basis `P = [.., Re v_j, Im v_j, ..]` the operator is `P M(theta) P^{-1}` with
//!    `M` block diagonal (`d` for a real eigenvalue, `[[a, b], [-b, a]]` for a pair `a +- ib`), which is
//!    *linear* in the `n` real parameters `theta`; the constraint set is a product of intervals and
//!    disks. This convex quadratic programme is solved by monotone accelerated projected gradient
//!    (MFISTA, Beck & Teboulle 2009) with step `1 / L` (`L` = largest eigenvalue of the Hessian),
//!    started from the clipped `mu`, for at most [`STABLE_MAX_ITER`] iterations or until the
//!    projected-gradient step is below [`STABLE_STEP_TOL`] (relative). The iterate never increases
//!    the objective, so the result predicts `Y2` from `Y1` at least as well as `K_c`
//!    ([`StableMethod::EigenvalueLs`]); should rounding make the assembled operator's residual worse,
//!    `K_c` is returned ([`StableMethod::Clipped`]). Cost: `O(n^2 N)` for the Hessian and
//!    right-hand side (through `X X^T`, `P^T P` and `P^T Y2 X^T`, `X = P^{-1} Y1`), negligible
//!    iterations.
//!
//! Why not re-fit a full matrix `W` in `K_s = W diag(mu) V^{-1}` (`min_W ||Y2 - W diag(mu) V^{-1} Y1||`)?
//! When `diag(mu) V^{-1}` is invertible that is just the unconstrained fit re-parametrised
//! (`K_s = Y2 Y1^+`, the original unstable `K`), so it never helps; fixing the eigenvectors keeps the
//! problem convex and the bound exact.
//!
//! # Guarantee
//!
//! The returned `K` is exactly `P M P^{-1}` with every eigenvalue of `M` of modulus `<= rho_max`, so
//! in exact arithmetic `rho(K) <= rho_max`. In floating point the eigenvalues of the assembled `K`
//! differ from those of `M` by about `cond(V) * eps * ||K||` (Bauer-Fike); the *computed*
//! spectral radius is reported in [`StableFit::spectral_radius`]. A defective or nearly defective `K`
//! (singular `V`) gives [`Error::SingularModes`].
//!
//! # Example
//!
//! ```
//! use faer::Mat;
//! use koopman_linalg::{fit_dmd_stable_shifted, rollout, StableMethod, Truncation};
//!
//! // x_{k+1} = A x_k with a rotation by 0.3 rad scaled by 1.05 (unstable) plus a little "noise".
//! let (c, s) = (1.05 * 0.3f64.cos(), 1.05 * 0.3f64.sin());
//! let a = Mat::from_fn(2, 2, |i, j| [[c, -s], [s, c]][i][j]);
//! let r = rollout(a.as_ref(), &[1.0, 0.0], 39);
//! let y = Mat::from_fn(2, 40, |i, t| {
//!     let x = if t == 0 { [1.0, 0.0][i] } else { r[(i, t - 1)] };
//!     x + 1e-3 * ((7 * t + 3 * i) as f64).sin()
//! });
//! let fit = fit_dmd_stable_shifted(y.as_ref(), Truncation::default_rel(), 1.0)?;
//! assert!(fit.spectral_radius_before > 1.04);
//! assert_eq!(fit.n_clipped, 2); // the conjugate pair, together
//! assert!(fit.spectral_radius <= 1.0 + 1e-12);
//! assert_ne!(fit.method, StableMethod::Unchanged);
//! Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Related literature (not implemented here): Boots, Gordon, Siddiqi 2008, "A constraint generation
//! approach to learning stable linear dynamical systems" (NIPS); Mamakoukas et al. 2020,
//! "Memory-efficient learning of stable linear dynamical systems for prediction and control" (NeurIPS),
//! which also optimise the eigenvectors.

use cpu_dispatch::clear_upper_avx_state;
use faer::{Accum, Mat, MatRef, Par};

use crate::dmd::{fit_dmd, shifted_pair, DmdFit};
use crate::eigen::{eigen, lu_solve_seq, spectral_radius, Block, Eigen};
use crate::error::{Error, Result};
use crate::truncation::Truncation;

/// Maximum projected-gradient iterations of the eigenvalue least squares.
pub const STABLE_MAX_ITER: usize = 2000;

/// The eigenvalue least squares stops when the projected-gradient step from the extrapolated point is
/// `<= STABLE_STEP_TOL * max(1, ||theta||)` (`theta`: the `n` real eigenvalue parameters).
pub const STABLE_STEP_TOL: f64 = 1e-13;

/// Which path [`fit_dmd_stable`] took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StableMethod {
    /// Every eigenvalue already had modulus `<= rho_max`: `K` is exactly [`fit_dmd`]'s.
    Unchanged,
    /// Plain clipped operator `V diag(mu) V^{-1}` (the eigenvalue re-fit did not improve on it).
    Clipped,
    /// Eigenvalues re-fitted by constrained least squares with the eigenvectors fixed.
    EigenvalueLs,
}

/// A stable Koopman fit.
#[derive(Debug, Clone)]
pub struct StableFit {
    /// The operator (`n x n`).
    pub k: Mat<f64>,
    /// Rank kept by the truncated pseudo-inverse of `Y1`.
    pub rank: usize,
    /// Spectral radius of the unconstrained fit `Y2 pinv(Y1)`.
    pub spectral_radius_before: f64,
    /// Computed spectral radius of [`StableFit::k`].
    pub spectral_radius: f64,
    /// Number of eigenvalues with modulus above `rho_max` that were clipped (a pair counts 2).
    pub n_clipped: usize,
    /// Which path was used.
    pub method: StableMethod,
}

/// `K Y1 ~= Y2` with `rho(K) <= rho_max` (see the module doc for the method and the exact guarantee).
///
/// # Errors
/// [`Error::InvalidParameter`] unless `rho_max` is finite and in `(0, 1]`; as [`fit_dmd`];
/// [`Error::ShapeMismatch`] if `Y1` and `Y2` have different row counts (K not square);
/// [`Error::NoConvergence`], [`Error::SingularModes`] from the eigendecomposition.
pub fn fit_dmd_stable(
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    t: Truncation,
    rho_max: f64,
) -> Result<StableFit> {
    let out = fit_dmd(y1, y2, t).and_then(|fit| stable_impl(&fit, y1, y2, rho_max));
    clear_upper_avx_state();
    out
}

/// [`fit_dmd_stable`] from an unconstrained fit `fit` of the same `Y1`, `Y2` (as [`fit_dmd`] or
/// [`crate::fit_dmd_qr`] returns it), for callers that need both without fitting twice.
///
/// # Errors
/// As [`fit_dmd_stable`], without the fit's own errors.
///
/// # Panics
/// If `fit.k` is not `Y1.nrows()` square (caller bug: a fit of other snapshots).
#[track_caller]
pub fn fit_dmd_stable_from(
    fit: &DmdFit,
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    rho_max: f64,
) -> Result<StableFit> {
    assert!(
        fit.k.nrows() == y1.nrows() && fit.k.ncols() == y1.nrows(),
        "fit_dmd_stable_from: K is {} x {} but Y1 has {} rows",
        fit.k.nrows(),
        fit.k.ncols(),
        y1.nrows()
    );
    let out = stable_impl(fit, y1, y2, rho_max);
    clear_upper_avx_state();
    out
}

/// [`fit_dmd_stable`] on one trajectory: `Y1` = columns `0..N-1`, `Y2` = columns `1..N` of `y`.
///
/// # Errors
/// As [`fit_dmd_stable`]; [`Error::EmptyInput`] if `y` has fewer than 2 columns.
pub fn fit_dmd_stable_shifted(
    y: MatRef<'_, f64>,
    t: Truncation,
    rho_max: f64,
) -> Result<StableFit> {
    let (y1, y2) = shifted_pair(y)?;
    fit_dmd_stable(y1, y2, t, rho_max)
}

fn stable_impl(
    fit: &DmdFit,
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    rho_max: f64,
) -> Result<StableFit> {
    check_stable_inputs(y1, y2, rho_max)?;
    let eig = eigen(fit.k.as_ref())?;
    let rho_before = eig.spectral_radius();
    let blocks = eig.blocks()?;
    let n = eig.dim();
    let (theta, n_clipped) = clipped_parameters(&eig, &blocks, rho_max);
    if n_clipped == 0 {
        return Ok(StableFit {
            k: fit.k.clone(),
            rank: fit.rank,
            spectral_radius_before: rho_before,
            spectral_radius: rho_before,
            n_clipped: 0,
            method: StableMethod::Unchanged,
        });
    }

    // Real eigenbasis P and its inverse.
    let p = real_basis(&eig, &blocks);
    let mut pinv = Mat::<f64>::identity(n, n);
    lu_solve_seq(p.clone(), pinv.as_mut());
    if let Some(value) = pinv
        .col_iter()
        .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
        .find(|v| !v.is_finite())
    {
        return Err(Error::SingularModes { value });
    }
    let k_c = assemble(&p, &pinv, &blocks, &theta);

    let (h, rhs) = normal_equations(p.as_ref(), pinv.as_ref(), &blocks, y1, y2);
    // f(theta) = theta^T H theta - 2 rhs^T theta (+ ||Y2||^2); grad = 2 (H theta - rhs), Lipschitz
    // constant 2 l_max(H), so the 1/L step is theta - (H theta - rhs) / l_max.
    let l_max = spectral_radius(h.as_ref())?;
    let mut method = StableMethod::Clipped;
    let mut k_out = None;
    if l_max.is_finite() && l_max > 0.0 {
        let theta0 = theta.clone();
        let theta = eigenvalue_least_squares(h.as_ref(), &rhs, &blocks, rho_max, l_max, theta);
        if theta != theta0 && theta.iter().all(|v| v.is_finite()) {
            let k_s = assemble(&p, &pinv, &blocks, &theta);
            if residual(k_s.as_ref(), y1, y2) <= residual(k_c.as_ref(), y1, y2) {
                method = StableMethod::EigenvalueLs;
                k_out = Some(k_s);
            }
        }
    }
    let k = k_out.unwrap_or(k_c);
    let rho = spectral_radius(k.as_ref())?;
    Ok(StableFit {
        k,
        rank: fit.rank,
        spectral_radius_before: rho_before,
        spectral_radius: rho,
        n_clipped,
        method,
    })
}

/// `rho_max` in `(0, 1]` and a square `K` (`Y1`, `Y2` with as many rows).
fn check_stable_inputs(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, rho_max: f64) -> Result<()> {
    if !(rho_max.is_finite() && rho_max > 0.0 && rho_max <= 1.0) {
        return Err(Error::InvalidParameter {
            what: "rho_max",
            value: rho_max,
            why: "must be finite and in (0, 1]",
        });
    }
    if y1.nrows() != y2.nrows() {
        return Err(Error::ShapeMismatch {
            what: format!(
                "stable fit needs a square K: Y1 has {} rows but Y2 has {}",
                y1.nrows(),
                y2.nrows()
            ),
        });
    }
    Ok(())
}

/// The clipped parameters theta (real: d; pair at j: (a, b) at j, j + 1 for a + ib), every
/// eigenvalue of modulus above `rho_max` scaled onto the circle, and how many were.
fn clipped_parameters(eig: &Eigen, blocks: &[Block], rho_max: f64) -> (Vec<f64>, usize) {
    let mut theta = vec![0.0; eig.dim()];
    let mut n_clipped = 0;
    for b in blocks {
        match *b {
            Block::Real(j) => {
                let l = eig.eigenvalues[j].re;
                theta[j] = if l.abs() > rho_max {
                    n_clipped += 1;
                    rho_max * l.signum()
                } else {
                    l
                };
            }
            Block::Pair(j) => {
                let l = eig.eigenvalues[j];
                let r = l.norm();
                let m = if r > rho_max {
                    n_clipped += 2;
                    l * (rho_max / r)
                } else {
                    l
                };
                theta[j] = m.re;
                theta[j + 1] = m.im;
            }
        }
    }
    (theta, n_clipped)
}

/// Minimises `theta^T H theta - 2 rhs^T theta` over the eigenvalue parameters with modulus at most
/// `rho_max`, from `theta` (the clipped parameters), with step `1 / l_max(H)`: the iterate.
fn eigenvalue_least_squares(
    h: MatRef<'_, f64>,
    rhs: &[f64],
    blocks: &[Block],
    rho_max: f64,
    l_max: f64,
    mut theta: Vec<f64>,
) -> Vec<f64> {
    let n = theta.len();
    // H row-major: the loop's products read it contiguously (same sums, same order, as
    // `sum_l H[k, l] v[l]`).
    let h_rows: Vec<f64> = (0..n * n).map(|q| h[(q / n, q % n)]).collect();
    let hv_into = |v: &[f64], out: &mut [f64]| {
        for (k, o) in out.iter_mut().enumerate() {
            let row = &h_rows[k * n..(k + 1) * n];
            *o = (0..n).map(|l| row[l] * v[l]).sum::<f64>();
        }
    };
    let mut hbuf = vec![0.0; n];
    let mut obj = |v: &[f64]| -> f64 {
        hv_into(v, &mut hbuf);
        (0..n).map(|k| v[k] * hbuf[k] - 2.0 * rhs[k] * v[k]).sum()
    };
    let step = 1.0 / (l_max * (1.0 + 1e-9));
    // Monotone FISTA (Beck & Teboulle 2009, "Fast gradient-based algorithms for constrained total
    // variation image denoising and deblurring", MFISTA): accelerated projected gradient whose
    // iterate x_k never increases f. Buffers are reused across iterations.
    let mut f_x = obj(&theta);
    let mut yk = theta.clone();
    let mut tk = 1.0f64;
    let mut hy = vec![0.0; n];
    let mut z = vec![0.0; n];
    let mut x_new = vec![0.0; n];
    for _ in 0..STABLE_MAX_ITER {
        hv_into(&yk, &mut hy);
        for k in 0..n {
            z[k] = yk[k] - step * (hy[k] - rhs[k]);
        }
        project(&mut z, blocks, rho_max);
        let gap = norm(z.iter().zip(&yk).map(|(a, b)| a - b));
        let f_z = obj(&z);
        if f_z <= f_x {
            f_x = f_z;
            x_new.copy_from_slice(&z);
        } else {
            x_new.copy_from_slice(&theta);
        }
        let t_next = 0.5 * (1.0 + (1.0 + 4.0 * tk * tk).sqrt());
        for k in 0..n {
            yk[k] = x_new[k]
                + (tk / t_next) * (z[k] - x_new[k])
                + ((tk - 1.0) / t_next) * (x_new[k] - theta[k]);
        }
        std::mem::swap(&mut theta, &mut x_new);
        tk = t_next;
        if gap <= STABLE_STEP_TOL * norm(theta.iter().copied()).max(1.0) {
            break;
        }
    }
    theta
}

/// Real eigenbasis `P = [.., v_j, .., Re v_j, Im v_j, ..]` (real eigenvector; pair, `+im` member).
/// The quadratic programme's Hessian `H` and right-hand side: `||Y2 - P M(theta) P^{-1} Y1||^2 =
/// theta^T H theta - 2 rhs^T theta + ||Y2||^2`.
fn normal_equations(
    p: MatRef<'_, f64>,
    pinv: MatRef<'_, f64>,
    blocks: &[Block],
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
) -> (Mat<f64>, Vec<f64>) {
    let n = p.nrows();
    // Basis images G_k = P E_k X, X = P^{-1} Y1, so that P M(theta) P^{-1} Y1 = sum_k theta_k G_k.
    // Each G_k is a sum of one or two signed outer products p_a x_b^T (p_a: column a of P, x_b: row
    // b of X): a real eigenvalue j gives G_j = p_j x_j^T; a pair at (j, j + 1) gives
    // G_j = p_j x_j^T + p_{j+1} x_{j+1}^T and G_{j+1} = p_j x_{j+1}^T - p_{j+1} x_j^T. Then
    // H_kl = <G_k, G_l> = sum c c' (P^T P)[a, a'] (X X^T)[b, b'] and
    // rhs_k = <G_k, Y2> = sum c (P^T Y2 X^T)[a, b]: O(n^2 N) work and n x n memory instead of
    // forming the n x n N matrix of all vec(G_k).
    let x = matmul(pinv, y1);
    let xxt = matmul(x.as_ref(), x.transpose());
    let ptp = matmul(p.transpose(), p);
    let y2xt = matmul(y2, x.transpose());
    let w = matmul(p.transpose(), y2xt.as_ref());
    let mut terms: Vec<Vec<(f64, usize, usize)>> = vec![Vec::new(); n];
    for b in blocks {
        match *b {
            Block::Real(j) => terms[j].push((1.0, j, j)),
            Block::Pair(j) => {
                terms[j].extend([(1.0, j, j), (1.0, j + 1, j + 1)]);
                terms[j + 1].extend([(1.0, j, j + 1), (-1.0, j + 1, j)]);
            }
        }
    }
    let h = Mat::from_fn(n, n, |k, l| {
        let mut v = 0.0;
        for &(c, a, b) in &terms[k] {
            for &(c2, a2, b2) in &terms[l] {
                v += c * c2 * ptp[(a, a2)] * xxt[(b, b2)];
            }
        }
        v
    });
    let rhs: Vec<f64> = (0..n)
        .map(|k| terms[k].iter().map(|&(c, a, b)| c * w[(a, b)]).sum())
        .collect();
    (h, rhs)
}

fn real_basis(eig: &crate::eigen::Eigen, blocks: &[Block]) -> Mat<f64> {
    let n = eig.dim();
    let mut p = Mat::<f64>::zeros(n, n);
    for b in blocks {
        let j = match *b {
            Block::Real(j) | Block::Pair(j) => j,
        };
        for i in 0..n {
            p[(i, j)] = eig.modes[(i, j)].re;
            if matches!(*b, Block::Pair(_)) {
                p[(i, j + 1)] = eig.modes[(i, j)].im;
            }
        }
    }
    p
}

fn norm(v: impl Iterator<Item = f64>) -> f64 {
    v.map(|a| a * a).sum::<f64>().sqrt()
}

/// Projects each block onto `|d| <= rho_max` (interval for a real eigenvalue, disk for a pair).
fn project(theta: &mut [f64], blocks: &[Block], rho_max: f64) {
    for b in blocks {
        match *b {
            Block::Real(j) => theta[j] = theta[j].clamp(-rho_max, rho_max),
            Block::Pair(j) => {
                let r = theta[j].hypot(theta[j + 1]);
                if r > rho_max {
                    theta[j] *= rho_max / r;
                    theta[j + 1] *= rho_max / r;
                }
            }
        }
    }
}

/// `P M(theta) P^{-1}`.
fn assemble(p: &Mat<f64>, pinv: &Mat<f64>, blocks: &[Block], theta: &[f64]) -> Mat<f64> {
    let n = p.nrows();
    let mut m = Mat::<f64>::zeros(n, n);
    for b in blocks {
        match *b {
            Block::Real(j) => m[(j, j)] = theta[j],
            Block::Pair(j) => {
                let (a, bb) = (theta[j], theta[j + 1]);
                // K [p q] = [p q] [[a, b], [-b, a]] for the eigenpair (a + ib, p + iq).
                m[(j, j)] = a;
                m[(j + 1, j + 1)] = a;
                m[(j, j + 1)] = bb;
                m[(j + 1, j)] = -bb;
            }
        }
    }
    let mp = matmul(m.as_ref(), pinv.as_ref());
    matmul(p.as_ref(), mp.as_ref())
}

fn matmul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a, b, 1.0, Par::Seq);
    out
}

/// `||Y2 - K Y1||_F`.
fn residual(k: MatRef<'_, f64>, y1: MatRef<'_, f64>, y2: MatRef<'_, f64>) -> f64 {
    let ky = matmul(k, y1);
    (y2 - &ky).norm_l2()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::eigen;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Starting from a given unconstrained fit gives exactly the one-call result.
    #[test]
    fn from_fit_equals_one_call() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = system(&[1.08, 0.4], &[(1.03, 0.7)], &mut rng);
        let y1 = random(4, 30, &mut rng);
        let y2 = &a * &y1 + random(4, 30, &mut rng) * 1e-3;
        let t = Truncation::default_rel();
        let one = fit_dmd_stable(y1.as_ref(), y2.as_ref(), t, 1.0).unwrap();
        let fit = fit_dmd(y1.as_ref(), y2.as_ref(), t).unwrap();
        let from = fit_dmd_stable_from(&fit, y1.as_ref(), y2.as_ref(), 1.0).unwrap();
        assert_eq!(one.k, from.k);
        assert_eq!(one.n_clipped, from.n_clipped);
        assert!(one.n_clipped > 0);
    }

    /// The O(n^2 N) normal equations equal the explicit ones built from every vec(G_k).
    #[test]
    fn normal_equations_match_the_explicit_construction() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let a = system(&[1.1, 0.5, -0.7], &[(1.05, 0.4), (0.8, 1.3)], &mut rng);
        let (n, cols) = (7, 40);
        let y1 = random(n, cols, &mut rng);
        let y2 = &a * &y1 + random(n, cols, &mut rng) * 1e-2;
        let eig = eigen(a.as_ref()).unwrap();
        let blocks = eig.blocks().unwrap();
        let p = real_basis(&eig, &blocks);
        let mut pinv = Mat::<f64>::identity(n, n);
        lu_solve_seq(p.clone(), pinv.as_mut());
        let (h, rhs) =
            normal_equations(p.as_ref(), pinv.as_ref(), &blocks, y1.as_ref(), y2.as_ref());
        // Explicit: row k of g is vec(G_k) (the construction of the first implementation).
        let x = &pinv * &y1;
        let mut g = Mat::<f64>::zeros(n, n * cols);
        for b in &blocks {
            for c in 0..cols {
                for i in 0..n {
                    match *b {
                        Block::Real(j) => g[(j, c * n + i)] = p[(i, j)] * x[(j, c)],
                        Block::Pair(j) => {
                            let (pi, qi) = (p[(i, j)], p[(i, j + 1)]);
                            let (xa, xb) = (x[(j, c)], x[(j + 1, c)]);
                            g[(j, c * n + i)] = pi * xa + qi * xb;
                            g[(j + 1, c * n + i)] = pi * xb - qi * xa;
                        }
                    }
                }
            }
        }
        let y2v = Mat::from_fn(n * cols, 1, |r, _| y2[(r % n, r / n)]);
        let h_ref = &g * g.transpose();
        let rhs_ref = &g * &y2v;
        let scale = h_ref.norm_max();
        for k in 0..n {
            assert!((rhs[k] - rhs_ref[(k, 0)]).abs() <= 1e-12 * scale, "rhs {k}");
            for l in 0..n {
                assert!(
                    (h[(k, l)] - h_ref[(k, l)]).abs() <= 1e-12 * scale,
                    "H[{k}, {l}]: {} vs {}",
                    h[(k, l)],
                    h_ref[(k, l)]
                );
            }
        }
    }

    fn random(m: usize, n: usize, rng: &mut ChaCha8Rng) -> Mat<f64> {
        Mat::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0))
    }

    /// `A = Q D Q^{-1}` with `D` block diagonal holding the given real eigenvalues and pairs
    /// `r e^{+-i phi}`; `Q = I + 0.3 R` (well conditioned).
    fn system(reals: &[f64], pairs: &[(f64, f64)], rng: &mut ChaCha8Rng) -> Mat<f64> {
        let n = reals.len() + 2 * pairs.len();
        let mut d = Mat::<f64>::zeros(n, n);
        let mut j = 0;
        for &(r, phi) in pairs {
            let (a, b) = (r * phi.cos(), r * phi.sin());
            d[(j, j)] = a;
            d[(j + 1, j + 1)] = a;
            d[(j, j + 1)] = -b;
            d[(j + 1, j)] = b;
            j += 2;
        }
        for &l in reals {
            d[(j, j)] = l;
            j += 1;
        }
        let q = Mat::<f64>::identity(n, n) + random(n, n, rng) * 0.3;
        let mut qinv = Mat::<f64>::identity(n, n);
        lu_solve_seq(q.clone(), qinv.as_mut());
        matmul(matmul(q.as_ref(), d.as_ref()).as_ref(), qinv.as_ref())
    }

    /// Snapshot pairs `Y2 = A Y1 + noise * E` with random `Y1` (`n x ncols`).
    fn data(a: &Mat<f64>, ncols: usize, noise: f64, rng: &mut ChaCha8Rng) -> (Mat<f64>, Mat<f64>) {
        let n = a.nrows();
        let y1 = random(n, ncols, rng);
        let y2 = matmul(a.as_ref(), y1.as_ref()) + random(n, ncols, rng) * noise;
        (y1, y2)
    }

    fn clipped(k: &Mat<f64>, rho_max: f64) -> Mat<f64> {
        let (kf, _) = crate::filter::filtered_operator(
            (k * (1.0 / rho_max)).as_ref(),
            crate::FilterPolicy::Stabilize { tol: 0.0 },
        )
        .unwrap();
        kf * rho_max
    }

    #[test]
    fn bound_holds_on_unstable_systems() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut refits = 0;
        for case in 0..40 {
            let r1 = rng.random_range(1.0..1.3);
            let r2 = rng.random_range(0.5..1.3);
            let l = rng.random_range(1.01..1.3) * if case % 2 == 0 { 1.0 } else { -1.0 };
            let a = system(
                &[l, rng.random_range(-0.9..0.9)],
                &[
                    (r1, rng.random_range(0.1..3.0)),
                    (r2, rng.random_range(0.1..3.0)),
                ],
                &mut rng,
            );
            let noise = [0.0, 1e-3, 0.05][case % 3];
            let (y1, y2) = data(&a, 60, noise, &mut rng);
            for rho_max in [1.0, 0.95] {
                let s =
                    fit_dmd_stable(y1.as_ref(), y2.as_ref(), Truncation::default_rel(), rho_max)
                        .unwrap();
                assert!(
                    s.spectral_radius_before > 1.0,
                    "case {case}: test system must be unstable"
                );
                assert!(s.n_clipped >= 1);
                assert_ne!(s.method, StableMethod::Unchanged);
                // Independent recomputation of the spectral radius of the returned K.
                let rho = eigen(s.k.as_ref()).unwrap().spectral_radius();
                assert!(rho <= rho_max + 1e-12, "case {case}: rho {rho} > {rho_max}");
                assert!((rho - s.spectral_radius).abs() <= 1e-14);
                assert!(s.k.col_iter().all(|c| c.iter().all(|v| v.is_finite())));
                // One-step residual not worse than plain clipping.
                let kc = clipped(
                    &fit_dmd(y1.as_ref(), y2.as_ref(), Truncation::default_rel())
                        .unwrap()
                        .k,
                    rho_max,
                );
                let (rs, rc) = (
                    residual(s.k.as_ref(), y1.as_ref(), y2.as_ref()),
                    residual(kc.as_ref(), y1.as_ref(), y2.as_ref()),
                );
                assert!(rs <= rc * (1.0 + 1e-10), "case {case}: {rs} > {rc}");
                if s.method == StableMethod::EigenvalueLs {
                    refits += 1;
                    assert!(rs < rc, "refit must strictly improve when taken");
                }
            }
        }
        assert!(refits > 10, "refit path taken only {refits} times");
    }

    #[test]
    fn stable_fit_is_unchanged() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let a = system(&[0.9, -0.3], &[(0.97, 0.4), (0.5, 2.0)], &mut rng);
        let (y1, y2) = data(&a, 50, 1e-4, &mut rng);
        let t = Truncation::default_rel();
        let plain = fit_dmd(y1.as_ref(), y2.as_ref(), t).unwrap();
        let s = fit_dmd_stable(y1.as_ref(), y2.as_ref(), t, 1.0).unwrap();
        assert_eq!(s.method, StableMethod::Unchanged);
        assert_eq!(s.n_clipped, 0);
        assert_eq!(s.k, plain.k);
        assert_eq!(s.rank, plain.rank);
        assert_eq!(s.spectral_radius, s.spectral_radius_before);
    }

    #[test]
    fn clipping_target_below_one() {
        // rho = 0.97 is stable but above rho_max = 0.9: it must be clipped.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = system(&[0.5], &[(0.97, 0.4)], &mut rng);
        let (y1, y2) = data(&a, 40, 0.0, &mut rng);
        let s = fit_dmd_stable(y1.as_ref(), y2.as_ref(), Truncation::default_rel(), 0.9).unwrap();
        assert_eq!(s.n_clipped, 2);
        assert!(s.spectral_radius <= 0.9 + 1e-12);
        assert!((s.spectral_radius_before - 0.97).abs() < 1e-10);
    }

    #[test]
    fn shifted_matches_pair_version() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = system(&[1.1], &[(1.05, 0.3)], &mut rng);
        let mut y = Mat::<f64>::zeros(3, 40);
        let z0 = [1.0, -0.5, 0.3];
        for i in 0..3 {
            y[(i, 0)] = z0[i];
        }
        let r = crate::rollout(a.as_ref(), &z0, 39);
        for c in 1..40 {
            for i in 0..3 {
                y[(i, c)] = r[(i, c - 1)] + 1e-3 * rng.random_range(-1.0..1.0);
            }
        }
        let t = Truncation::default_rel();
        let s1 = fit_dmd_stable_shifted(y.as_ref(), t, 1.0).unwrap();
        let s2 = fit_dmd_stable(y.subcols(0, 39), y.subcols(1, 39), t, 1.0).unwrap();
        assert_eq!(s1.k, s2.k);
        assert!(s1.spectral_radius <= 1.0 + 1e-12);
        assert!(fit_dmd_stable_shifted(y.subcols(0, 1), t, 1.0).is_err());
    }

    #[test]
    fn eigenvalue_ls_is_optimal_among_feasible_perturbations() {
        // First-order optimality of the constrained least squares: no feasible perturbation of the
        // eigenvalues (eigenvectors fixed) lowers the one-step residual.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut checked = 0;
        for case in 0..10 {
            let a = system(
                &[1.2, 0.4],
                &[(1.1, rng.random_range(0.2..2.5)), (0.8, 1.0)],
                &mut rng,
            );
            let (y1, y2) = data(&a, 50, 0.02, &mut rng);
            let s =
                fit_dmd_stable(y1.as_ref(), y2.as_ref(), Truncation::default_rel(), 1.0).unwrap();
            assert_eq!(s.method, StableMethod::EigenvalueLs, "case {case}");
            let eig = eigen(s.k.as_ref()).unwrap();
            let blocks = eig.blocks().unwrap();
            let n_pairs = blocks
                .iter()
                .filter(|b| matches!(b, Block::Pair(_)))
                .count();
            if n_pairs != 2 {
                continue; // a pair collapsed onto the real axis: the labelling below would differ
            }
            let p = real_basis(&eig, &blocks);
            let mut pinv = Mat::<f64>::identity(6, 6);
            lu_solve_seq(p.clone(), pinv.as_mut());
            let mut theta = vec![0.0; 6];
            for b in &blocks {
                match *b {
                    Block::Real(j) => theta[j] = eig.eigenvalues[j].re,
                    Block::Pair(j) => {
                        theta[j] = eig.eigenvalues[j].re;
                        theta[j + 1] = eig.eigenvalues[j].im;
                    }
                }
            }
            let base = residual(
                assemble(&p, &pinv, &blocks, &theta).as_ref(),
                y1.as_ref(),
                y2.as_ref(),
            );
            assert!((base - residual(s.k.as_ref(), y1.as_ref(), y2.as_ref())).abs() <= 1e-9 * base);
            for _ in 0..50 {
                let mut t2: Vec<f64> = theta
                    .iter()
                    .map(|v| v + 1e-3 * rng.random_range(-1.0..1.0))
                    .collect();
                project(&mut t2, &blocks, 1.0);
                let r = residual(
                    assemble(&p, &pinv, &blocks, &t2).as_ref(),
                    y1.as_ref(),
                    y2.as_ref(),
                );
                assert!(r >= base * (1.0 - 1e-10), "case {case}: {r} < {base}");
            }
            checked += 1;
        }
        assert!(checked >= 5, "only {checked} cases checked");
    }

    #[test]
    fn invalid_rho_max_is_rejected() {
        let y = Mat::<f64>::identity(2, 3);
        let t = Truncation::default_rel();
        for bad in [0.0, -0.5, 1.0 + 1e-12, 2.0, f64::NAN, f64::INFINITY] {
            match fit_dmd_stable_shifted(y.as_ref(), t, bad) {
                Err(Error::InvalidParameter { what, .. }) => assert_eq!(what, "rho_max"),
                other => panic!("rho_max = {bad}: expected InvalidParameter, got {other:?}"),
            }
        }
        let y2 = Mat::<f64>::zeros(3, 3);
        assert!(matches!(
            fit_dmd_stable(y.as_ref(), y2.as_ref(), t, 1.0),
            Err(Error::ShapeMismatch { .. })
        ));
    }
}

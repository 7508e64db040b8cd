//! Dense (faer) numerics of `K = Y2 pinv_r(Y1)` and its backward pass, independent of candle.
//!
//! Notation (see the crate docs): `W = Y1 Y1^T = U diag(lam) U^T` (`lam` non-increasing),
//! `C = Y2 Y1^T`, `Q = U_r diag(1/lam_r) U_r^T` (the rank-r pseudo-inverse of `W`), so that
//! `pinv_r(Y1) = Y1^T Q` and `K = C Q`.

use cpu_dispatch::clear_upper_avx_state;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::linalg::svd::{svd, svd_scratch, ComputeSvdVectors};
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::error::{Error, Result};
use crate::params::{
    kept_rank, FitMethod, KoopmanFitConfig, KoopmanFitParams, Solver, TruncatedGradient,
};
use crate::terms::{mm, mul, GradTerms, Rhs};
use crate::Truncation;

/// The factorisation kept from the forward pass for the backward pass.
#[derive(Debug, Clone)]
pub(crate) enum Factor {
    /// Full rank, `q = W^{-1}` from a Cholesky factorisation of `W` ([`FitMethod::Cholesky`]).
    Cholesky {
        /// `W^{-1}` (m x m).
        q: Mat<f64>,
    },
    /// Full rank, the orthonormal factors of the Householder QR of `[Y1^T | Y2^T]`
    /// ([`FitMethod::Qr`]; backward in `crate::qr`).
    Qr(crate::qr::QrFactor),
    /// Spectral factorisation (Gram eigen-decomposition or SVD of Y1).
    Spectral(Spectral),
}

/// Spectral data of `W = Y1 Y1^T`.
#[derive(Debug, Clone)]
pub(crate) struct Spectral {
    /// Eigenvectors of `W` / left singular vectors of Y1 (m x m, orthogonal), columns ordered by
    /// non-increasing `lam`.
    pub u: Mat<f64>,
    /// Eigenvalues of `W` (= sigma^2), length m, non-increasing, clamped at 0.
    pub lam: Vec<f64>,
    /// `U^T C U` (m x m).
    pub chat: Mat<f64>,
    /// SVD only: singular values (length p = min(m, N)) and right singular vectors (N x p).
    pub svd: Option<(Vec<f64>, Mat<f64>)>,
}

/// Result of the forward pass.
#[derive(Debug, Clone)]
pub(crate) struct FitCache {
    pub k: Mat<f64>,
    pub rank: usize,
    pub method: FitMethod,
    pub factor: Factor,
    pub gradient: TruncatedGradient,
}

pub(crate) fn all_finite(a: MatRef<'_, f64>) -> bool {
    (0..a.ncols()).all(|j| a.col(j).iter().all(|x| x.is_finite()))
}

/// `(lower bound of lam_max, upper bound of lam_min)` of the SPD `w` with `q = w^{-1}`: the largest
/// Rayleigh quotient `v^T W v / v^T v` over 8 power iterations with `W` and the smallest over 8
/// inverse iterations (products with `Q`). Every Rayleigh quotient lies in `[lam_min, lam_max]`.
fn rayleigh_bounds(w: MatRef<'_, f64>, q: MatRef<'_, f64>) -> (f64, f64) {
    let n = w.nrows();
    // Column-major copies: for a symmetric matrix (A v)_j = <A[:, j], v>.
    let dense =
        |a: MatRef<'_, f64>| -> Vec<f64> { (0..n * n).map(|k| a[(k % n, k / n)]).collect() };
    let (wd, qd) = (dense(w), dense(q));
    let matvec = |a: &[f64], v: &[f64], out: &mut [f64]| {
        for (j, o) in out.iter_mut().enumerate() {
            *o = a[j * n..(j + 1) * n]
                .iter()
                .zip(v)
                .map(|(x, y)| x * y)
                .sum();
        }
    };
    let mut wv = vec![0.0; n];
    let mut rq = |v: &[f64]| -> f64 {
        matvec(&wd, v, &mut wv);
        let num: f64 = v.iter().zip(&wv).map(|(a, b)| a * b).sum();
        let den: f64 = v.iter().map(|a| a * a).sum();
        num / den
    };
    let mut iterate = |a: &[f64], keep_max: bool| -> f64 {
        // A fixed start with every component non-zero.
        let mut v: Vec<f64> = (0..n).map(|i| 1.0 + 0.1 * i as f64).collect();
        let mut best = rq(&v);
        let mut next = vec![0.0; n];
        for _ in 0..8 {
            matvec(a, &v, &mut next);
            let norm = next.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(norm.is_finite() && norm > 0.0) {
                break;
            }
            for (vi, ni) in v.iter_mut().zip(&next) {
                *vi = ni / norm;
            }
            let r = rq(&v);
            best = if keep_max { best.max(r) } else { best.min(r) };
        }
        best
    };
    let hi = iterate(&wd, true);
    let lo = iterate(&qd, false);
    (hi, lo)
}

/// Symmetric eigen-decomposition, eigenvalues non-increasing.
fn sym_eig_desc(w: MatRef<'_, f64>) -> Result<(Mat<f64>, Vec<f64>)> {
    let n = w.nrows();
    let par = Par::Seq;
    let mut buf = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        par,
        Default::default(),
    ));
    let mut s = faer::diag::Diag::<f64>::zeros(n);
    let mut u = Mat::<f64>::zeros(n, n);
    let res = self_adjoint_evd(
        w,
        s.as_mut(),
        Some(u.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|_| Error::NoConvergence {
        what: "symmetric eigen-decomposition of Y1 Y1^T",
    });
    clear_upper_avx_state();
    res?;
    // faer returns non-decreasing order: reverse.
    let sv = s.column_vector();
    let lam: Vec<f64> = (0..n).rev().map(|i| sv[i]).collect();
    let u = Mat::from_fn(n, n, |i, j| u[(i, n - 1 - j)]);
    Ok((u, lam))
}

/// SVD of Y1 (m x N): U (m x m), s (p = min(m, N)), V (N x p).
fn svd_y1(y1: MatRef<'_, f64>) -> Result<(Mat<f64>, Vec<f64>, Mat<f64>)> {
    let (m, n) = y1.shape();
    let p = m.min(n);
    let par = Par::Seq;
    let cu = if m > n {
        ComputeSvdVectors::Full
    } else {
        ComputeSvdVectors::Thin
    };
    let mut buf = MemBuffer::new(svd_scratch::<f64>(
        m,
        n,
        cu,
        ComputeSvdVectors::Thin,
        par,
        Default::default(),
    ));
    let mut s = faer::diag::Diag::<f64>::zeros(p);
    let mut u = Mat::<f64>::zeros(m, m);
    let mut v = Mat::<f64>::zeros(n, p);
    let res = svd(
        y1,
        s.as_mut(),
        Some(u.as_mut()),
        Some(v.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|_| Error::NoConvergence { what: "SVD of Y1" });
    clear_upper_avx_state();
    res?;
    let sv = s.column_vector();
    Ok((u, (0..p).map(|i| sv[i]).collect(), v))
}

fn rank_zero(t: Truncation, sigma_max: f64) -> Error {
    Error::RankZero {
        truncation: format!("{t:?}"),
        sigma_max,
    }
}

/// Forward pass: `K = Y2 pinv_r(Y1)` with the factorisation chosen by `cfg`: the solver tiers in
/// order ([`cholesky_tier`], [`qr_tier`], [`gram_eigen_tier`] unless [`skips_eigen`], [`svd_tier`]),
/// the first that applies giving the fit.
pub(crate) fn forward(
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    cfg: &KoopmanFitConfig,
) -> Result<FitCache> {
    let prm = *cfg.params();
    let (m, n) = y1.shape();
    if y2.shape() != (m, n) || m == 0 || n == 0 {
        return Err(Error::Shape {
            what: format!(
                "Y1 is {m}x{n}, Y2 is {}x{}; both must be the same non-empty m x N",
                y2.nrows(),
                y2.ncols()
            ),
        });
    }
    // Non-finite inputs: Y1 checked in O(m^2) on W = Y1 Y1^T (diagonal = squared row norms) on
    // the Gram paths, Y2 directly (and Y1 too for the SVD-only solver).
    let t = prm.truncation;
    let c2 = prm.gram_max_cond * prm.gram_max_cond;
    let w = gram_inputs(y1, y2, prm.solver)?;
    let mut c = Cross { y1, y2, c: None };
    // Tiers 1 and 1b only when the truncation provably keeps all m singular values.
    let may_keep_all = m <= n && !matches!(t, Truncation::Rank(r) if r < m);
    let chol_q = match cholesky_tier(&w, &mut c, &prm, (m, n), may_keep_all, c2)? {
        Tier1::Done(fit) => return Ok(fit),
        Tier1::Uncertified(q) => Some(q),
        Tier1::NotApplicable => None,
    };
    if let Some(fit) = qr_tier(y1, y2, &prm, may_keep_all)? {
        return Ok(fit);
    }
    let skip_eigen = skips_eigen(&w, chol_q.as_ref(), &prm, c2);
    if !skip_eigen && matches!(prm.solver, Solver::Auto | Solver::GramEigen) {
        if let Some(fit) = gram_eigen_tier(&w, c.get()?, &prm, (m, n), c2)? {
            return Ok(fit);
        }
    }
    svd_tier(y1, y2, &prm)
}

/// The Gram matrix `W = Y1 Y1^T` when `solver` may use it (else empty), and the check that the
/// inputs are finite.
fn gram_inputs(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, solver: Solver) -> Result<Mat<f64>> {
    let m = y1.nrows();
    let want_gram = matches!(solver, Solver::Auto | Solver::Cholesky | Solver::GramEigen);
    if want_gram {
        let w = mul(y1, y1.transpose());
        if !(0..m).all(|i| w[(i, i)].is_finite()) {
            return Err(Error::NonFinite { what: "Y1" });
        }
        if !all_finite(y2) {
            return Err(Error::NonFinite { what: "Y2" });
        }
        Ok(w)
    } else {
        if !all_finite(y1) {
            return Err(Error::NonFinite { what: "Y1" });
        }
        if !all_finite(y2) {
            return Err(Error::NonFinite { what: "Y2" });
        }
        Ok(Mat::zeros(0, 0))
    }
}

/// `C = Y2 Y1^T`, computed when a tier first needs it (the Cholesky and Gram-eigen tiers; the QR
/// tier, which the fits of trained codes mostly take after an uncertified Cholesky, does not).
struct Cross<'a> {
    y1: MatRef<'a, f64>,
    y2: MatRef<'a, f64>,
    c: Option<Mat<f64>>,
}

impl Cross<'_> {
    /// `C`; [`Error::NonFinite`] if it overflowed (finite inputs were checked first).
    fn get(&mut self) -> Result<&Mat<f64>> {
        if self.c.is_none() {
            let c = mul(self.y2, self.y1.transpose());
            if !all_finite(c.as_ref()) {
                return Err(Error::NonFinite { what: "Y2" });
            }
            self.c = Some(c);
        }
        Ok(self.c.as_ref().expect("computed above"))
    }
}

/// What the Cholesky tier ([`cholesky_tier`]) concluded.
// Returned once per forward pass and unpacked at once, so the size difference costs nothing.
#[allow(clippy::large_enum_variant)]
enum Tier1 {
    /// The fit.
    Done(FitCache),
    /// `W` is positive definite but not certified well conditioned: its inverse, for the
    /// eigen-skip test ([`skips_eigen`]).
    Uncertified(Mat<f64>),
    /// The tier did not apply (or `W` is not numerically positive definite).
    NotApplicable,
}

/// Tier 1: `K = C W^{-1}` by Cholesky, when the truncation provably keeps all m singular values
/// (`may_keep_all`) and `W` is certified well conditioned (`cond(W) <= c2`, or forced by
/// [`Solver::Cholesky`]).
fn cholesky_tier(
    w: &Mat<f64>,
    c: &mut Cross<'_>,
    prm: &KoopmanFitParams,
    shape: (usize, usize),
    may_keep_all: bool,
    c2: f64,
) -> Result<Tier1> {
    let (m, n) = shape;
    let t = prm.truncation;
    if matches!(prm.solver, Solver::Auto | Solver::Cholesky) && may_keep_all {
        if let Some(q) = koopman_linalg::cholesky_inverse(w.as_ref()) {
            // Certified bounds: lam_max <= (sum lam^4)^(1/4) = ||W^2||_F^(1/2) and
            // 1/lam_min <= ||Q^2||_F^(1/2) (each over-estimates by at most m^(1/4)).
            let lam_max_ub = mul(w.as_ref(), w.as_ref()).norm_l2().sqrt();
            let lam_min_lb = 1.0 / mul(q.as_ref(), q.as_ref()).norm_l2().sqrt();
            let keeps_all = match t {
                Truncation::RelTol(r) => lam_min_lb > r * r * lam_max_ub,
                Truncation::AbsTol(a) => lam_min_lb > a * a,
                Truncation::Rank(_) => true,
            };
            let conditioned = lam_max_ub <= c2 * lam_min_lb;
            if keeps_all && (conditioned || prm.solver == Solver::Cholesky) {
                let k = mul(c.get()?.as_ref(), q.as_ref());
                return Ok(Tier1::Done(FitCache {
                    k,
                    rank: m,
                    method: FitMethod::Cholesky,
                    factor: Factor::Cholesky { q },
                    gradient: prm.gradient,
                }));
            }
            if prm.solver == Solver::Cholesky {
                return Err(Error::SolverUnavailable {
                    solver: "Cholesky",
                    why: format!("cannot certify that {t:?} keeps all {m} singular values"),
                });
            }
            // Kept for the eigen-skip test (after the QR tier, which usually succeeds).
            return Ok(Tier1::Uncertified(q));
        } else if prm.solver == Solver::Cholesky {
            return Err(Error::SolverUnavailable {
                solver: "Cholesky",
                why: "Y1 Y1^T is not numerically positive definite".into(),
            });
        }
    } else if prm.solver == Solver::Cholesky {
        return Err(Error::SolverUnavailable {
            solver: "Cholesky",
            why: format!("{t:?} on a {m}x{n} Y1 may discard singular values"),
        });
    }
    Ok(Tier1::NotApplicable)
}

/// Tier 1b: Householder QR of `[Y1^T | Y2^T]` (no Gram matrix, error ~ eps cond(Y1) like the
/// SVD), when its certified singular-value bounds prove that the truncation keeps all m.
/// `None`: fall through to the next tier.
fn qr_tier(
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    prm: &KoopmanFitParams,
    may_keep_all: bool,
) -> Result<Option<FitCache>> {
    let (m, n) = y1.shape();
    let t = prm.truncation;
    if matches!(prm.solver, Solver::Auto | Solver::Qr) && may_keep_all {
        if let Some(f) = crate::qr::fit(y1, y2) {
            let (lo, hi) = (f.sigma_min_lb, f.sigma_max_ub);
            let keeps_all = lo > 0.0
                && match t {
                    Truncation::RelTol(r) => lo > r * hi,
                    Truncation::AbsTol(a) => lo > a,
                    Truncation::Rank(_) => true,
                };
            if keeps_all {
                return Ok(Some(FitCache {
                    k: f.k,
                    rank: m,
                    method: FitMethod::Qr,
                    factor: Factor::Qr(f.factor),
                    gradient: prm.gradient,
                }));
            }
        }
        if prm.solver == Solver::Qr {
            return Err(Error::SolverUnavailable {
                solver: "Qr",
                why: format!("cannot certify that {t:?} keeps all {m} singular values"),
            });
        }
    } else if prm.solver == Solver::Qr {
        return Err(Error::SolverUnavailable {
            solver: "Qr",
            why: format!("{t:?} on a {m}x{n} Y1 may discard singular values"),
        });
    }
    Ok(None)
}

/// Whether the Gram eigen-decomposition can be skipped (same result, less work), from tier 1's
/// factorisation (computed only when the QR tier did not apply).
fn skips_eigen(w: &Mat<f64>, chol_q: Option<&Mat<f64>>, prm: &KoopmanFitParams, c2: f64) -> bool {
    let t = prm.truncation;
    match chol_q {
        None => false,
        Some(q) => {
            // Rayleigh quotients bound lam_max from below and lam_min from above
            // (`rayleigh_bounds`: a few power / inverse iterations on m x m matrices). If
            // cond(W) > gram_max_cond^2 even so (with 1% margin over rounding, about
            // eps * cond), tier 2 would fail its `kept_ok` test at r = m, and at r < m its
            // `thr_ok` test fails whenever the threshold lies below the eigenvalue noise floor:
            // skip the eigen-decomposition (same result, less work).
            let (lam_max_lb, lam_min_ub) = rayleigh_bounds(w.as_ref(), q.as_ref());
            let ill = lam_max_lb > 1.01 * c2 * lam_min_ub;
            let thr_fails = match t {
                Truncation::RelTol(tol) => tol * tol * c2 < 1.0,
                Truncation::AbsTol(a) => a * a * c2 < lam_max_lb,
                Truncation::Rank(_) => false,
            };
            // (c2 <= 1e10 keeps 1/c2 far above the eigenvalues' rounding floor, ~1e-15 lam_max.)
            prm.solver == Solver::Auto && ill && thr_fails && c2 <= 1e10
        }
    }
}

/// Tier 2: eigen-decomposition of the Gram matrix `W`, when the kept part is well conditioned
/// and a tolerance threshold lies well above the eigenvalue noise floor (or forced by
/// [`Solver::GramEigen`]). `None`: fall through to the SVD.
fn gram_eigen_tier(
    w: &Mat<f64>,
    c: &Mat<f64>,
    prm: &KoopmanFitParams,
    shape: (usize, usize),
    c2: f64,
) -> Result<Option<FitCache>> {
    let (m, n) = shape;
    let t = prm.truncation;
    let (u, mut lam) = sym_eig_desc(w.as_ref())?;
    for l in &mut lam {
        *l = l.max(0.0);
    }
    let sigma: Vec<f64> = lam.iter().map(|l| l.sqrt()).collect();
    let r = kept_rank(&sigma[..m.min(n)], t);
    if r == 0 {
        return Err(rank_zero(t, sigma[0]));
    }
    let lam1 = lam[0];
    // The kept part must be well conditioned, and a tolerance threshold must lie well above
    // the eigenvalue noise floor eps * lam1 (so that the kept/discarded decision is reliable).
    let kept_ok = lam[r - 1] * c2 >= lam1;
    let thr_ok = r == m
        || match t {
            Truncation::RelTol(tol) => tol * tol * c2 >= 1.0,
            Truncation::AbsTol(a) => a * a * c2 >= lam1,
            Truncation::Rank(_) => true,
        };
    if prm.solver == Solver::GramEigen || (kept_ok && thr_ok) {
        if lam[r - 1] <= 0.0 {
            return Err(rank_zero(t, sigma[0]));
        }
        let cu = mul(c.as_ref(), u.as_ref());
        // K = (C U_r) diag(1/lam_r) U_r^T
        let mut cu_scaled = cu.subcols(0, r).to_owned();
        for j in 0..r {
            let inv = 1.0 / lam[j];
            for i in 0..m {
                cu_scaled[(i, j)] *= inv;
            }
        }
        let k = mul(cu_scaled.as_ref(), u.subcols(0, r).transpose());
        let chat = mul(u.transpose(), cu.as_ref());
        return Ok(Some(FitCache {
            k,
            rank: r,
            method: FitMethod::GramEigen,
            factor: Factor::Spectral(Spectral {
                u,
                lam,
                chat,
                svd: None,
            }),
            gradient: prm.gradient,
        }));
    }
    Ok(None)
}

/// Tier 3: thin SVD of `Y1` (any truncation).
fn svd_tier(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, prm: &KoopmanFitParams) -> Result<FitCache> {
    let m = y1.nrows();
    let t = prm.truncation;
    let (u, s, v) = svd_y1(y1)?;
    let p = s.len();
    let r = kept_rank(&s, t);
    if r == 0 || s[r - 1] <= 0.0 {
        return Err(rank_zero(t, s[0]));
    }
    // Y2 V (m x p)
    let y2v = mul(y2, v.as_ref());
    // K = (Y2 V_r) diag(1/s_r) U_r^T
    let mut y2v_r = y2v.subcols(0, r).to_owned();
    for j in 0..r {
        let inv = 1.0 / s[j];
        for i in 0..m {
            y2v_r[(i, j)] *= inv;
        }
    }
    let k = mul(y2v_r.as_ref(), u.subcols(0, r).transpose());
    // chat = U^T C U = U^T (Y2 V) S, zero columns beyond p.
    let mut cu = Mat::<f64>::zeros(m, m);
    for j in 0..p {
        for i in 0..m {
            cu[(i, j)] = y2v[(i, j)] * s[j];
        }
    }
    let chat = mul(u.transpose(), cu.as_ref());
    let mut lam = vec![0.0; m];
    for (l, sj) in lam.iter_mut().zip(&s) {
        *l = sj * sj;
    }
    Ok(FitCache {
        k,
        rank: r,
        method: FitMethod::Svd,
        factor: Factor::Spectral(Spectral {
            u,
            lam,
            chat,
            svd: Some((s, v)),
        }),
        gradient: prm.gradient,
    })
}

/// A zeroed m x n buffer in candle's row-major layout and a faer view of it.
pub(crate) struct RowMajor {
    pub data: Vec<f64>,
    pub nrows: usize,
    pub ncols: usize,
}

impl RowMajor {
    pub(crate) fn zeros(nrows: usize, ncols: usize) -> Self {
        Self {
            data: vec![0.0; nrows * ncols],
            nrows,
            ncols,
        }
    }
    pub(crate) fn as_mut(&mut self) -> MatMut<'_, f64> {
        MatMut::from_row_major_slice_mut(&mut self.data, self.nrows, self.ncols)
    }
    #[cfg(test)]
    pub(crate) fn to_mat(&self) -> Mat<f64> {
        MatRef::from_row_major_slice(&self.data, self.nrows, self.ncols).to_owned()
    }
}

/// `dst += sum coef * rhs` for `terms`.
pub(crate) fn accumulate(
    terms: &[(Mat<f64>, Rhs)],
    cache: &FitCache,
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    mut dst: MatMut<'_, f64>,
) {
    for (coef, rhs) in terms {
        let r = match *rhs {
            Rhs::Y1 => y1,
            Rhs::Y2 => y2,
            Rhs::Vt(k) => match &cache.factor {
                Factor::Spectral(Spectral {
                    svd: Some((_, v)), ..
                }) => v.as_ref().subcols(0, k).transpose(),
                _ => unreachable!("Rhs::Vt is only produced by the SVD path"),
            },
            Rhs::Ht(rows) => match &cache.factor {
                Factor::Qr(f) => f.wt(rows),
                _ => unreachable!("Rhs::Ht(_) is only produced by the QR path"),
            },
            Rhs::Top(p) => {
                let mut top = dst.as_mut().subcols_mut(0, p);
                for j in 0..p {
                    for i in 0..coef.nrows() {
                        top[(i, j)] += coef[(i, j)];
                    }
                }
                continue;
            }
        };
        mm(dst.as_mut(), Accum::Add, coef.as_ref(), r, 1.0);
    }
}

/// Backward pass: given `G = dL/dK`, return `(dL/dY1, dL/dY2)` (row-major buffers).
pub(crate) fn backward(
    cache: &FitCache,
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
) -> (RowMajor, RowMajor) {
    let (m, n) = y1.shape();
    let terms = grad_terms(cache, g);
    let mut dy1 = RowMajor::zeros(m, n);
    let mut dy2 = RowMajor::zeros(m, n);
    accumulate(&terms.dy1, cache, y1, y2, dy1.as_mut());
    accumulate(&terms.dy2, cache, y1, y2, dy2.as_mut());
    (dy1, dy2)
}

/// The gradient terms for `G = dL/dK` (all m x m work; no O(N) products).
pub(crate) fn grad_terms(cache: &FitCache, g: MatRef<'_, f64>) -> GradTerms {
    let k = cache.k.as_ref();
    match &cache.factor {
        Factor::Cholesky { q } => {
            // dY2 = G Q Y1 ; dY1 = T Y2 + (-K^T G Q - T K) Y1 with T = Q G^T.
            let gq = mul(g, q.as_ref());
            let t = mul(q.as_ref(), g.transpose());
            let mut s = mul(t.as_ref(), k);
            mm(s.as_mut(), Accum::Add, k.transpose(), gq.as_ref(), 1.0);
            for j in 0..s.ncols() {
                for i in 0..s.nrows() {
                    s[(i, j)] = -s[(i, j)];
                }
            }
            GradTerms {
                dy1: vec![(t, Rhs::Y2), (s, Rhs::Y1)],
                dy2: vec![(gq, Rhs::Y1)],
            }
        }
        Factor::Qr(f) => f.grad_terms(k, g),
        Factor::Spectral(sp) => grad_terms_spectral(sp, cache.rank, cache.gradient, k, g),
    }
}

fn grad_terms_spectral(
    sp: &Spectral,
    r: usize,
    mode: TruncatedGradient,
    k: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
) -> GradTerms {
    let m = k.nrows();
    let u = sp.u.as_ref();
    let lam = &sp.lam;
    // Gamma = U^T G U, M = chat^T Gamma.
    let gu = mul(g, u);
    let gamma = mul(u.transpose(), gu.as_ref());
    let mmat = mul(sp.chat.transpose(), gamma.as_ref());
    let x = daleckii_krein(mmat.as_ref(), lam, r, mode);
    // T = U_r diag(1/lam_r) Gamma_r:^T U^T  (= Q G^T), m x m.
    let mut phi_gt = Mat::<f64>::zeros(r, m); // diag(1/lam_r) (Gamma^T)_{r,:}
    for j in 0..m {
        for i in 0..r {
            phi_gt[(i, j)] = gamma[(j, i)] / lam[i];
        }
    }
    let tmp = mul(u.subcols(0, r), phi_gt.as_ref());
    let t = mul(tmp.as_ref(), u.transpose());
    let ux = mul(u, x.as_ref());
    match &sp.svd {
        None => {
            // dY1 = T Y2 + (U X U^T - T K) Y1 ; dY2 = G Q Y1 = (G U_r diag(1/lam_r) U_r^T) Y1.
            let mut s = mul(ux.as_ref(), u.transpose());
            mm(s.as_mut(), Accum::Add, t.as_ref(), k, -1.0);
            let mut gur = gu.subcols(0, r).to_owned();
            for j in 0..r {
                let inv = 1.0 / lam[j];
                for i in 0..m {
                    gur[(i, j)] *= inv;
                }
            }
            let gq = mul(gur.as_ref(), u.subcols(0, r).transpose());
            GradTerms {
                dy1: vec![(t, Rhs::Y2), (s, Rhs::Y1)],
                dy2: vec![(gq, Rhs::Y1)],
            }
        }
        Some((s, _)) => svd_grad_terms(s, r, (k, u), (t, ux, gu)),
    }
}

/// X, the Daleckii-Krein weights of the spectral backward pass (see crate docs), from
/// `M = chat^T Gamma`, the eigenvalues `lam` and the kept rank `r`.
fn daleckii_krein(
    mmat: MatRef<'_, f64>,
    lam: &[f64],
    r: usize,
    mode: TruncatedGradient,
) -> Mat<f64> {
    let m = mmat.nrows();
    let mut x = Mat::<f64>::zeros(m, m);
    for j in 0..m {
        for i in 0..m {
            let (ki, kj) = (i < r, j < r);
            x[(i, j)] = match (ki, kj, mode) {
                (true, true, _) => -mmat[(i, j)] / (lam[i] * lam[j]),
                (true, false, TruncatedGradient::Exact) => {
                    (mmat[(i, j)] + mmat[(j, i)]) / (lam[i] * (lam[i] - lam[j]))
                }
                (false, true, TruncatedGradient::Exact) => {
                    (mmat[(i, j)] + mmat[(j, i)]) / (lam[j] * (lam[j] - lam[i]))
                }
                (true, false, TruncatedGradient::GolubPereyra) => 0.0,
                (false, true, TruncatedGradient::GolubPereyra) => mmat[(j, i)] / (lam[j] * lam[j]),
                (false, false, _) => 0.0,
            };
        }
    }
    x
}

/// The SVD route's terms, from the singular values `s`, `K`, `U`, `T = Q G^T`, `U X` and `G U`.
fn svd_grad_terms(
    s: &[f64],
    r: usize,
    (k, u): (MatRef<'_, f64>, MatRef<'_, f64>),
    (t, ux, gu): (Mat<f64>, Mat<f64>, Mat<f64>),
) -> GradTerms {
    let m = k.nrows();
    let p = s.len();
    // dY1 = T E + (U X S_p) V_p^T with E = Y2 - (Y2 V_r) V_r^T, i.e.
    // dY1 = T Y2 - (T Y2 V_r) V_r^T + (U X S_p) V_p^T. Here Y2 V_r = K U_r S_r
    // (K = (Y2 V_r) S_r^-1 U_r^T and U_r^T U_r = I), so no O(N) product is needed.
    let mut ks = mul(k, u.subcols(0, r));
    for j in 0..r {
        for i in 0..m {
            ks[(i, j)] *= s[j];
        }
    }
    let mut tks = mul(t.as_ref(), ks.as_ref());
    for j in 0..r {
        for i in 0..m {
            tks[(i, j)] = -tks[(i, j)];
        }
    }
    let mut uxs = ux.subcols(0, p).to_owned();
    for j in 0..p {
        for i in 0..m {
            uxs[(i, j)] *= s[j];
        }
    }
    // dY2 = (G U_r diag(1/s_r)) V_r^T
    let mut gus = gu.subcols(0, r).to_owned();
    for j in 0..r {
        let inv = 1.0 / s[j];
        for i in 0..m {
            gus[(i, j)] *= inv;
        }
    }
    GradTerms {
        dy1: vec![(t, Rhs::Y2), (tks, Rhs::Vt(r)), (uxs, Rhs::Vt(p))],
        dy2: vec![(gus, Rhs::Vt(r))],
    }
}

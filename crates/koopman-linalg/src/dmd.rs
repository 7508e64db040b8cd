//! DMD / eDMD fit `K = Y2 pinv(Y1)`, by truncated SVD (default) or by normal equations.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::{Accum, Conj, Mat, MatRef, Par};

use crate::avx::clear_upper_avx_state;
use crate::error::{check_matrix, Error, Result};
use crate::svd::{thin_svd, Truncation};

/// A fitted linear operator with what the fit kept.
#[derive(Debug, Clone)]
pub struct DmdFit {
    /// The operator `K` (`m2 x m1` for `Y1` `m1 x N`, `Y2` `m2 x N`; square for DMD).
    pub k: Mat<f64>,
    /// Rank kept by the truncation (`m1` for the normal-equation fit).
    pub rank: usize,
    /// All singular values of `Y1`, descending (empty for the normal-equation fit, which does not
    /// compute them).
    pub singular_values: Vec<f64>,
}

/// How [`fit_dmd_with`] solves `K Y1 = Y2` in the least-squares sense.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FitMethod {
    /// `K = Y2 V_r diag(1/s_r) U_r^T` from the thin SVD `Y1 = U S V^T`, truncated by the given rule.
    /// Robust for rank-deficient / ill-conditioned `Y1`. The default (with [`Truncation::default_rel`]).
    Svd(Truncation),
    /// `K^T = G^{-1} C^T` with `G = Y1 Y1^T`, `C = Y2 Y1^T`, by Cholesky; about 20x faster for 20 x 980
    /// snapshots, but squares the condition number (`cond(G) = cond(Y1)^2`) and does not truncate.
    /// The fit is rejected with [`Error::IllConditioned`] when `(min L_ii / max L_ii)^2 <
    /// min_pivot_ratio_sq`; that ratio only *bounds* `1/cond(G)` from above, so it is a cheap guard,
    /// not a guarantee. Use only where `Y1` is known to be well conditioned.
    NormalEquations {
        /// Rejection threshold for `(min L_ii / max L_ii)^2` (finite, `>= 0`), e.g. `1e-10`.
        min_pivot_ratio_sq: f64,
    },
}

impl Default for FitMethod {
    /// `Svd(Truncation::default_rel())`.
    fn default() -> Self {
        FitMethod::Svd(Truncation::default_rel())
    }
}

fn check_pair(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>) -> Result<()> {
    check_matrix(y1, "Y1")?;
    check_matrix(y2, "Y2")?;
    if y1.ncols() != y2.ncols() {
        return Err(Error::ShapeMismatch {
            what: format!(
                "Y1 is {} x {} but Y2 is {} x {} (need equal column counts)",
                y1.nrows(),
                y1.ncols(),
                y2.nrows(),
                y2.ncols()
            ),
        });
    }
    Ok(())
}

/// `K = Y2 pinv(Y1)` with the SVD truncated by `t` (the paper's eDMD with truncated pseudo-inverse).
///
/// # Errors
/// [`Error::EmptyInput`], [`Error::NonFinite`], [`Error::ShapeMismatch`] (different column counts),
/// [`Error::InvalidParameter`], [`Error::RankZero`], [`Error::NoConvergence`].
pub fn fit_dmd(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    fit_dmd_with(y1, y2, FitMethod::Svd(t))
}

/// [`fit_dmd`] on one trajectory: `Y1` = columns `0..N-1`, `Y2` = columns `1..N` of `y`.
///
/// # Errors
/// As [`fit_dmd`]; [`Error::EmptyInput`] if `y` has fewer than 2 columns.
pub fn fit_dmd_shifted(y: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    let (y1, y2) = shifted_pair(y)?;
    fit_dmd(y1, y2, t)
}

/// The one-step snapshot pair of one trajectory: `Y1` = columns `0..N-1`, `Y2` = columns `1..N`.
///
/// # Errors
/// [`Error::EmptyInput`] if `y` has fewer than 2 columns.
pub(crate) fn shifted_pair(y: MatRef<'_, f64>) -> Result<(MatRef<'_, f64>, MatRef<'_, f64>)> {
    if y.ncols() < 2 {
        return Err(Error::EmptyInput {
            what: "shifted snapshots (need >= 2 columns)",
            rows: y.nrows(),
            cols: y.ncols(),
        });
    }
    let n = y.ncols() - 1;
    Ok((y.subcols(0, n), y.subcols(1, n)))
}

/// `K Y1 ~= Y2` solved by the chosen [`FitMethod`]. All kernels run with `Par::Seq`; parallelise across
/// trajectories in the caller.
///
/// # Errors
/// As [`fit_dmd`]; [`Error::IllConditioned`] for a rejected normal-equation fit.
pub fn fit_dmd_with(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, method: FitMethod) -> Result<DmdFit> {
    check_pair(y1, y2)?;
    let out = match method {
        FitMethod::Svd(t) => fit_svd(y1, y2, t),
        FitMethod::NormalEquations { min_pivot_ratio_sq } => fit_normal(y1, y2, min_pivot_ratio_sq),
    };
    clear_upper_avx_state();
    out
}

fn fit_svd(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    let t = t.check()?;
    let svd = thin_svd(y1)?;
    let rank = svd.kept_rank(t);
    if rank == 0 {
        return Err(Error::RankZero {
            truncation: t,
            sigma_max: svd.s.first().copied().unwrap_or(0.0),
        });
    }
    // K = (Y2 V_r diag(1/s_r)) U_r^T: m2 x N x r then m2 x r x m1, never forming the N x m1 pinv.
    let vs = svd.v_scaled(rank);
    let mut w = Mat::<f64>::zeros(y2.nrows(), rank);
    faer::linalg::matmul::matmul(w.as_mut(), Accum::Replace, y2, vs.as_ref(), 1.0, Par::Seq);
    let mut k = Mat::<f64>::zeros(y2.nrows(), y1.nrows());
    faer::linalg::matmul::matmul(
        k.as_mut(),
        Accum::Replace,
        w.as_ref(),
        svd.u.subcols(0, rank).transpose(),
        1.0,
        Par::Seq,
    );
    Ok(DmdFit {
        k,
        rank,
        singular_values: svd.s,
    })
}

fn fit_normal(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, min_ratio: f64) -> Result<DmdFit> {
    if !(min_ratio.is_finite() && min_ratio >= 0.0) {
        return Err(Error::InvalidParameter {
            what: "min_pivot_ratio_sq",
            value: min_ratio,
            why: "must be finite and >= 0",
        });
    }
    let (m1, m2) = (y1.nrows(), y2.nrows());
    let par = Par::Seq;
    // G = Y1 Y1^T (m1 x m1), rhs = C^T = Y1 Y2^T (m1 x m2).
    let mut g = Mat::<f64>::zeros(m1, m1);
    faer::linalg::matmul::matmul(g.as_mut(), Accum::Replace, y1, y1.transpose(), 1.0, par);
    let mut rhs = Mat::<f64>::zeros(m1, m2);
    faer::linalg::matmul::matmul(rhs.as_mut(), Accum::Replace, y1, y2.transpose(), 1.0, par);
    let mut buf = MemBuffer::new(
        faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
            m1,
            par,
            Default::default(),
        ),
    );
    let fact = faer::linalg::cholesky::llt::factor::cholesky_in_place(
        g.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    );
    if fact.is_err() {
        return Err(Error::IllConditioned {
            why: "Y1 Y1^T is not numerically positive definite",
            pivot_ratio_sq: 0.0,
        });
    }
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for i in 0..m1 {
        let d = g[(i, i)].abs();
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let ratio_sq = (lo / hi).powi(2);
    if ratio_sq.is_nan() || ratio_sq < min_ratio {
        return Err(Error::IllConditioned {
            why: "Cholesky pivots of Y1 Y1^T spread too widely",
            pivot_ratio_sq: ratio_sq,
        });
    }
    faer::linalg::cholesky::llt::solve::solve_in_place_with_conj(
        g.as_ref(),
        Conj::No,
        rhs.as_mut(),
        par,
        MemStack::new(&mut MemBuffer::new(
            faer::linalg::cholesky::llt::solve::solve_in_place_scratch::<f64>(m1, m2, par),
        )),
    );
    Ok(DmdFit {
        k: rhs.transpose().to_owned(),
        rank: m1,
        singular_values: Vec::new(),
    })
}

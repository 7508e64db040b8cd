//! DMD / eDMD fit `K = Y2 pinv(Y1)`, by truncated SVD (default) or by normal equations.

use cpu_dispatch::clear_upper_avx_state;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::{Accum, Conj, Mat, MatRef, Par};

use crate::error::{check_matrix, Error, Result};
use crate::svd::{thin_svd, ThinSvd};
use crate::truncation::Truncation;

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

/// [`fit_dmd`] computed through a Householder QR of `Y1^T` and the SVD of the small triangular
/// factor: same `K`, kept rank and singular values up to rounding, but much cheaper when `Y1`
/// is short and wide (`m1 x N`, `m1 <= N`, e.g. 15 x 99 lifted snapshots).
///
/// Maths: `Y1^T = Q_1 R` (`Q_1` `N x m1` with orthonormal columns, `R` `m1 x m1`), so
/// `Y1 = R^T Q_1^T`; with the SVD `R^T = U diag(s) W^T`, `Y1 = U diag(s) (Q_1 W)^T` is a thin SVD
/// of `Y1` (`V = Q_1 W`), and the truncated fit is `K = Y2 V_r diag(1/s_r) U_r^T =
/// (Q_1^T Y2^T)^T W_r diag(1/s_r) U_r^T`. `Q_1` is never formed: the reflectors are applied to
/// `Y2^T` as they are built. Householder QR is backward stable, so the singular values agree with
/// those of [`thin_svd`]`(Y1)` to `O(eps * m1 * s_max)` and `K` to `O(eps * size * cond_r)`
/// relative, with `cond_r = s_1 / s_r`. For `m1 > N` this is exactly [`fit_dmd`].
///
/// # Errors
/// As [`fit_dmd`].
pub fn fit_dmd_qr(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    check_pair(y1, y2)?;
    let out = if y1.nrows() <= y1.ncols() {
        fit_qr(y1, y2, t)
    } else {
        fit_svd(y1, y2, t)
    };
    clear_upper_avx_state();
    out
}

/// [`fit_dmd_qr`] on one trajectory: `Y1` = columns `0..N-1`, `Y2` = columns `1..N` of `y`.
///
/// # Errors
/// As [`fit_dmd_qr`]; [`Error::EmptyInput`] if `y` has fewer than 2 columns.
pub fn fit_dmd_qr_shifted(y: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    let (y1, y2) = shifted_pair(y)?;
    fit_dmd_qr(y1, y2, t)
}

fn fit_qr(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    let t = t.check()?;
    let (m1, m2, n) = (y1.nrows(), y2.nrows(), y1.ncols());
    // Column-major N x m1 copy of Y1^T (column i = row i of Y1) and N x m2 copy of Y2^T.
    let transpose = |y: MatRef<'_, f64>| {
        let m = y.nrows();
        let mut out = vec![0.0; n * m];
        for (c, col) in y.col_iter().enumerate() {
            for (i, &v) in col.iter().enumerate() {
                out[i * n + c] = v;
            }
        }
        out
    };
    let (mut a, mut b) = (transpose(y1), transpose(y2));
    // Householder QR of Y1^T in place; the same reflectors applied to Y2^T give Q^T Y2^T.
    let rt = crate::qr::householder_qr_apply(&mut a, &mut b, n, m1);
    finish_qr_fit(rt, &b, n, m2, t)
}

/// The rest of [`fit_qr`] from `R^T` and `Q^T Y2^T` (the first `m1` rows of the columns of `b`).
fn finish_qr_fit(rt: Mat<f64>, b: &[f64], n: usize, m2: usize, t: Truncation) -> Result<DmdFit> {
    let m1 = rt.nrows();
    // R^T = U diag(s) W^T; Y1 = U diag(s) (Q_1 W)^T.
    let svd = thin_svd(rt.as_ref())?;
    // C = (Q_1^T Y2^T)^T (m2 x m1); K = (C W_r diag(1/s_r)) U_r^T.
    let c = Mat::from_fn(m2, m1, |i, j| b[i * n + j]);
    truncated_solve(svd, c.as_ref(), t)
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
    truncated_solve(thin_svd(y1)?, y2, t)
}

/// `K = (rhs V_r diag(1/s_r)) U_r^T` from a thin SVD `A = U diag(s) V^T` of the snapshot matrix
/// (or of a factor with the same `U` and `s`, as the QR route's `R^T`) and the matching right-hand
/// side (`m2 x` the SVD's columns): `m2 x N x r` then `m2 x r x m1`, never forming the pinv.
fn truncated_solve(svd: ThinSvd, rhs: MatRef<'_, f64>, t: Truncation) -> Result<DmdFit> {
    let rank = svd.kept_rank(t);
    if rank == 0 {
        return Err(Error::RankZero {
            truncation: t,
            sigma_max: svd.s.first().copied().unwrap_or(0.0),
        });
    }
    let vs = svd.v_scaled(rank);
    let mut w = Mat::<f64>::zeros(rhs.nrows(), rank);
    faer::linalg::matmul::matmul(w.as_mut(), Accum::Replace, rhs, vs.as_ref(), 1.0, Par::Seq);
    let mut k = Mat::<f64>::zeros(rhs.nrows(), svd.u.nrows());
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

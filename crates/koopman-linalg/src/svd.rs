//! Thin SVD and the truncated Moore-Penrose pseudo-inverse.

use cpu_dispatch::clear_upper_avx_state;
use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::svd::ComputeSvdVectors;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{check_matrix, Error, Result};
use crate::truncation::Truncation;

// The check of a truncation lives here rather than in `truncation` because the error it returns
// names a truncation (`Error::RankZero`).
impl Truncation {
    /// Validates the truncation: the one check of a [`Truncation`] in the workspace (poly-edmd's
    /// and koopman-autodiff's parameter checks call it and map the error into their own types).
    /// Valid: `RelTol(r)` with `r` finite and `0 <= r < 1`, `AbsTol(a)` with `a` finite and
    /// `>= 0`, `Rank(k)` with `k >= 1`; the others (negative or non-finite tolerances, and
    /// `RelTol(r >= 1)` and `Rank(0)`, which can keep no singular value) are rejected.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the variant (`what`: `"Truncation::RelTol"`, ...), its
    /// value and the admissible range (`why`).
    pub fn check(self) -> Result<Self> {
        let (what, value, why) = match self {
            Truncation::RelTol(r) if !(r.is_finite() && (0.0..1.0).contains(&r)) => {
                ("Truncation::RelTol", r, "must be finite, >= 0 and < 1")
            }
            Truncation::AbsTol(a) if !(a.is_finite() && a >= 0.0) => {
                ("Truncation::AbsTol", a, "must be finite and >= 0")
            }
            Truncation::Rank(0) => ("Truncation::Rank", 0.0, "must be >= 1"),
            t => return Ok(t),
        };
        Err(Error::InvalidParameter { what, value, why })
    }
}

/// A thin SVD `A = U diag(s) V^T` with `A` of size `m x n`, `p = min(m, n)`, `U` `m x p`, `V` `n x p`,
/// `s` descending and non-negative.
#[derive(Debug, Clone)]
pub struct ThinSvd {
    /// Left singular vectors, `m x p`, orthonormal columns.
    pub u: Mat<f64>,
    /// Singular values, descending.
    pub s: Vec<f64>,
    /// Right singular vectors, `n x p`, orthonormal columns.
    pub v: Mat<f64>,
}

impl ThinSvd {
    /// Rank kept by truncation `t` (see [`Truncation`]); may be 0.
    pub fn kept_rank(&self, t: Truncation) -> usize {
        t.kept_rank(&self.s)
    }

    /// The truncated pseudo-inverse `V_r diag(1/s_r) U_r^T` (`n x m`) for rank `r <= p`.
    ///
    /// # Panics
    /// If `r > p` (caller misuse).
    #[track_caller]
    pub fn pinv_rank(&self, r: usize) -> Mat<f64> {
        assert!(
            r <= self.s.len(),
            "pinv_rank: rank {r} exceeds the {} singular values",
            self.s.len()
        );
        let vs = self.v_scaled(r);
        let mut out = Mat::<f64>::zeros(self.v.nrows(), self.u.nrows());
        faer::linalg::matmul::matmul(
            out.as_mut(),
            Accum::Replace,
            vs.as_ref(),
            self.u.subcols(0, r).transpose(),
            1.0,
            Par::Seq,
        );
        out
    }

    /// `V_r diag(1 / s_r)`, `n x r`.
    pub(crate) fn v_scaled(&self, r: usize) -> Mat<f64> {
        Mat::from_fn(self.v.nrows(), r, |i, j| self.v[(i, j)] / self.s[j])
    }
}

/// Thin SVD of `a` (faer, `Par::Seq`).
///
/// # Errors
/// [`Error::EmptyInput`], [`Error::NonFinite`], [`Error::NoConvergence`].
pub fn thin_svd(a: MatRef<'_, f64>) -> Result<ThinSvd> {
    check_matrix(a, "matrix to decompose")?;
    let (m, n) = a.shape();
    let p = m.min(n);
    let mut u = Mat::<f64>::zeros(m, p);
    let mut v = Mat::<f64>::zeros(n, p);
    let mut s = Diag::<f64>::zeros(p);
    let par = Par::Seq;
    let mut buf = MemBuffer::new(faer::linalg::svd::svd_scratch::<f64>(
        m,
        n,
        ComputeSvdVectors::Thin,
        ComputeSvdVectors::Thin,
        par,
        Default::default(),
    ));
    let res = faer::linalg::svd::svd(
        a,
        s.as_mut(),
        Some(u.as_mut()),
        Some(v.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    );
    clear_upper_avx_state();
    res.map_err(|_| Error::NoConvergence { what: "thin SVD" })?;
    let s: Vec<f64> = (0..p).map(|j| s.as_ref()[j]).collect();
    Ok(ThinSvd { u, s, v })
}

/// A truncated pseudo-inverse with the rank it kept.
#[derive(Debug, Clone)]
pub struct Pinv {
    /// The `n x m` pseudo-inverse `V_r diag(1/s_r) U_r^T` of the `m x n` input.
    pub pinv: Mat<f64>,
    /// Number of singular values kept.
    pub rank: usize,
    /// All `min(m, n)` singular values of the input, descending (kept and dropped).
    pub singular_values: Vec<f64>,
}

/// Truncated Moore-Penrose pseudo-inverse of `a` via [`thin_svd`], keeping the singular values selected
/// by `t`.
///
/// # Errors
/// As [`thin_svd`]; [`Error::InvalidParameter`] for a bad tolerance; [`Error::RankZero`] if `t` keeps
/// nothing (the pseudo-inverse would be the zero matrix, which is never what a DMD fit wants).
pub fn pinv(a: MatRef<'_, f64>, t: Truncation) -> Result<Pinv> {
    let t = t.check()?;
    let svd = thin_svd(a)?;
    let rank = svd.kept_rank(t);
    if rank == 0 {
        return Err(Error::RankZero {
            truncation: t,
            sigma_max: svd.s.first().copied().unwrap_or(0.0),
        });
    }
    let pinv = svd.pinv_rank(rank);
    clear_upper_avx_state();
    Ok(Pinv {
        pinv,
        rank,
        singular_values: svd.s,
    })
}

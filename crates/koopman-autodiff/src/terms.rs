//! The dense products of the fit's backward pass and the form of its result: the gradients as
//! sums of small-coefficient products (`coef * rhs`), shared by the Cholesky, spectral and QR
//! routes (`fit`, `qr`) and the rollout.

use cpu_dispatch::clear_upper_avx_state;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// `dst (+)= alpha * lhs * rhs`, sequential.
#[inline]
pub(crate) fn mm(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
    // faer's kernels leave the upper AVX state dirty; our own scalar/SSE loops that follow (and
    // candle's libm calls) would otherwise pay the AVX-SSE transition penalty (measured: the
    // 20x20 hand-written Cholesky, `koopman_linalg::cholesky_inverse`, after the Gram product
    // went from ~3 us to ~100 us).
    clear_upper_avx_state();
}

/// `lhs * rhs` into a new matrix, sequential.
#[inline]
pub(crate) fn mul(lhs: MatRef<'_, f64>, rhs: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(lhs.nrows(), rhs.ncols());
    mm(out.as_mut(), Accum::Replace, lhs, rhs, 1.0);
    out
}

/// The right-hand factor of one gradient term `coef * rhs`.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Rhs {
    /// `Y1` (m x N).
    Y1,
    /// `Y2` (m x N).
    Y2,
    /// `V_k^T` (k x N), the first k right singular vectors of the SVD path.
    Vt(usize),
    /// The first p rows of the N x N identity: the term adds `coef` (m x p) to columns `0..p`.
    Top(usize),
    /// The first `rows` rows of the QR path's `[V | [0; C]]^T` (2m x N: the Householder vectors
    /// `V^T`, then the residual coordinates; see `qr`).
    Ht(usize),
}

/// The gradients as sums of small-coefficient products:
/// `dL/dY1 = sum coef * rhs` over `dy1`, `dL/dY2` likewise over `dy2`. Every `coef` is m x m
/// (or m x k for `Rhs::Vt(k)` and `Rhs::Ht(k)`), so applying the terms costs a few m x m x N products.
#[derive(Debug, Clone)]
pub(crate) struct GradTerms {
    pub dy1: Vec<(Mat<f64>, Rhs)>,
    pub dy2: Vec<(Mat<f64>, Rhs)>,
}

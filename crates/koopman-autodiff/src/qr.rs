//! The full-rank least-squares tier: Householder QR of `[Y1^T | Y2^T]` (N x 2m), by hand.
//!
//! `Y1^T = Q R` (Q N x m orthonormal, R m x m upper triangular) and, applying the same reflectors
//! to `Y2^T`, `(Q^T Y2^T)_{1:m} = (Y2 Q)^T`, so `K = (Y2 Q) R^{-T}` is the least-squares solution of
//! `K Y1 ~= Y2` by a backward-stable method (error about `eps cond(Y1)`, like the SVD; the Gram
//! matrix `W = Y1 Y1^T` is never formed, so nothing is squared). The backward pass needs
//! `W^{-1} = R^{-1} R^{-T}`, whose relative error is also about `eps cond(Y1)`.
//!
//! Certified full rank: `sigma_max(R) <= ||R||_F` and `sigma_min(R) >= 1/||R^{-1}||_F`, and the R
//! of the computed factorisation is the exact R of `Y1 + E` with `||E||_F <= c m N eps ||Y1||_F`
//! (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., Thm. 19.4), so the singular
//! values of `Y1` lie in `[1/||R^{-1}||_F - delta, ||R||_F + delta]` with `delta` that bound.
//!
//! The kernel is plain loops (dot products with 8 fixed partial sums, axpys) compiled for AVX-512F,
//! AVX2 or the baseline; no FMA contraction happens, so every variant gives the same bits. At
//! m = 20 and N ~ 80 it takes a few microseconds where faer's SVD took ~130 us.

use faer::{Mat, MatMut, MatRef};

/// `K`, `W^{-1} = R^{-1} R^{-T}` and the certified singular-value bounds of `Y1`.
pub(crate) struct QrFit {
    /// `K = (Y2 Q) R^{-T}` (m x m).
    pub k: Mat<f64>,
    /// `W^{-1} = R^{-1} R^{-T}` (m x m).
    pub q: Mat<f64>,
    /// Lower bound of `sigma_min(Y1)` (may be <= 0: nothing certified).
    pub sigma_min_lb: f64,
    /// Upper bound of `sigma_max(Y1)`.
    pub sigma_max_ub: f64,
}

/// Backward-error constant of the certified bounds: `delta = QR_ERR_C m N eps ||R||_F`.
const QR_ERR_C: f64 = 4.0;

/// Largest `m eps ||R||_F ||R^{-1}||_F` for which the computed `||R^{-1}||_F` is trusted to 0.1%
/// (the computed triangular inverse has relative error about `m eps cond(R)`; Higham, Sec. 14.2).
const QR_MAX_INV_ERR: f64 = 1e-3;

/// Householder QR fit of `y1`, `y2` (both m x N, N >= m, any strides). `None` if R has a zero or
/// non-finite diagonal entry (then nothing is certified).
pub(crate) fn fit(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>) -> Option<QrFit> {
    let (m, n) = y1.shape();
    debug_assert!(n >= m && y2.shape() == (m, n));
    let w = 2 * m;
    // [Y1^T | Y2^T], column-major N x 2m (for a column-major samples-as-rows code matrix, each
    // column is one contiguous read).
    let mut a = vec![0.0; n * w];
    for (k, src) in [y1.transpose(), y2.transpose()].into_iter().enumerate() {
        if src.row_stride() == 1 {
            for (j, dst) in a[k * m * n..(k + 1) * m * n]
                .chunks_exact_mut(n)
                .enumerate()
            {
                let c = src.col(j).try_as_col_major().expect("unit row stride");
                dst.copy_from_slice(c.as_slice());
            }
        } else {
            MatMut::from_column_major_slice_mut(&mut a[k * m * n..(k + 1) * m * n], n, m)
                .copy_from(src);
            crate::clear_upper_avx_state();
        }
    }
    householder_fast(&mut a, n, w, m);
    // R (upper, m x m) and its inverse, column-major m x m.
    let mut r = vec![0.0; m * m];
    for j in 0..m {
        r[j * m..j * m + j + 1].copy_from_slice(&a[j * n..j * n + j + 1]);
    }
    if !(0..m).all(|i| r[i * m + i] != 0.0 && r[i * m + i].is_finite()) {
        return None;
    }
    let mut ri = vec![0.0; m * m];
    for j in 0..m {
        ri[j * m + j] = 1.0 / r[j * m + j];
        for i in (0..j).rev() {
            let mut s = 0.0;
            for l in i + 1..=j {
                s += r[l * m + i] * ri[j * m + l];
            }
            ri[j * m + i] = -s / r[i * m + i];
        }
    }
    let frob = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let (rn, rin) = (frob(&r), frob(&ri));
    if !(rn.is_finite() && rin.is_finite()) {
        return None;
    }
    let eps = f64::EPSILON;
    let delta = QR_ERR_C * (m * n) as f64 * eps * rn;
    let inv_ok = m as f64 * eps * rn * rin <= QR_MAX_INV_ERR;
    let sigma_min_lb = if inv_ok {
        (1.0 - QR_MAX_INV_ERR) / rin - delta
    } else {
        0.0
    };
    let ri = MatRef::from_column_major_slice(&ri, m, m);
    // (Q^T Y2^T)_{1:m} = (Y2 Q)^T, m x m, rows 0..m of the last m columns.
    let qtb = MatRef::from_column_major_slice(&a, n, w)
        .subcols(m, m)
        .subrows(0, m);
    // K = (Y2 Q) R^{-T} = qtb^T ri^T.
    let k = crate::fit::mul(qtb.transpose(), ri.transpose());
    let q = crate::fit::mul(ri, ri.transpose());
    Some(QrFit {
        k,
        q,
        sigma_min_lb,
        sigma_max_ub: rn + delta,
    })
}

/// `sum x_i y_i` with 8 partial sums (element i into sum `i % 8`) combined in a fixed order,
/// then the `len % 8` tail products added one by one.
#[inline(always)]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let mut xc = x.chunks_exact(8);
    let mut yc = y.chunks_exact(8);
    for (a, b) in (&mut xc).zip(&mut yc) {
        for l in 0..8 {
            acc[l] += a[l] * b[l];
        }
    }
    finish(acc, xc.remainder(), yc.remainder())
}

#[inline(always)]
fn finish(acc: [f64; 8], xr: &[f64], yr: &[f64]) -> f64 {
    let mut tail = 0.0;
    for (a, b) in xr.iter().zip(yr) {
        tail += a * b;
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7])) + tail
}

/// `y -= f x` (8-wide chunks, then the tail).
#[inline(always)]
fn axpy_neg(y: &mut [f64], f: f64, x: &[f64]) {
    let mut yc = y.chunks_exact_mut(8);
    let mut xc = x.chunks_exact(8);
    for (a, b) in (&mut yc).zip(&mut xc) {
        for l in 0..8 {
            a[l] -= f * b[l];
        }
    }
    for (a, b) in yc.into_remainder().iter_mut().zip(xc.remainder()) {
        *a -= f * b;
    }
}

/// [`dot`] with AVX-512 registers (one 8-lane accumulator: the same sums in the same order).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn dot_avx512(x: &[f64], y: &[f64]) -> f64 {
    use std::arch::x86_64::*;
    let n = x.len().min(y.len());
    let split = n - n % 8;
    let mut acc = _mm512_setzero_pd();
    let mut i = 0;
    while i < split {
        let a: &[f64; 8] = x[i..i + 8].try_into().expect("8 lanes");
        let b: &[f64; 8] = y[i..i + 8].try_into().expect("8 lanes");
        // SAFETY: `a` and `b` are 8 valid f64 each (unaligned loads).
        let (va, vb) = unsafe { (_mm512_loadu_pd(a.as_ptr()), _mm512_loadu_pd(b.as_ptr())) };
        acc = _mm512_add_pd(acc, _mm512_mul_pd(va, vb));
        i += 8;
    }
    let mut lanes = [0.0; 8];
    // SAFETY: `lanes` has room for 8 f64.
    unsafe { _mm512_storeu_pd(lanes.as_mut_ptr(), acc) };
    finish(lanes, &x[split..n], &y[split..n])
}

/// [`axpy_neg`] with AVX-512 registers (same operations).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn axpy_neg_avx512(y: &mut [f64], f: f64, x: &[f64]) {
    use std::arch::x86_64::*;
    let n = x.len().min(y.len());
    let split = n - n % 8;
    let vf = _mm512_set1_pd(f);
    let mut i = 0;
    while i < split {
        let a: &mut [f64; 8] = (&mut y[i..i + 8]).try_into().expect("8 lanes");
        let b: &[f64; 8] = x[i..i + 8].try_into().expect("8 lanes");
        // SAFETY: `a` and `b` are 8 valid f64 each (unaligned loads and store).
        unsafe {
            let r = _mm512_sub_pd(
                _mm512_loadu_pd(a.as_ptr()),
                _mm512_mul_pd(vf, _mm512_loadu_pd(b.as_ptr())),
            );
            _mm512_storeu_pd(a.as_mut_ptr(), r);
        }
        i += 8;
    }
    for (a, b) in y[split..n].iter_mut().zip(&x[split..n]) {
        *a -= f * b;
    }
}

/// Householder QR (LAPACK `dgeqr2` conventions) of the first `m` columns of `a` (n x w,
/// column-major, contiguous), the reflectors applied to all `w` columns. On return the upper
/// triangle of `a[0..m, 0..m]` is R and `a[0..m, m..w]` is `(Q^T a[:, m..w])_{1:m}`. `dot` and
/// `axpy` are [`dot`] / [`axpy_neg`] or their AVX-512 twins (same bits).
macro_rules! householder {
    ($a:expr, $n:expr, $w:expr, $m:expr, $dot:expr, $axpy:expr) => {{
        let (a, n, w, m) = ($a, $n, $w, $m);
        for k in 0..m {
            let (left, right) = a.split_at_mut((k + 1) * n);
            let col = &mut left[k * n + k..];
            let x0 = col[0];
            let sigma = $dot(&col[1..], &col[1..]);
            if sigma == 0.0 {
                // H = I (tau = 0): the column is already reduced.
                continue;
            }
            let norm = (x0 * x0 + sigma).sqrt();
            let beta = if x0 >= 0.0 { -norm } else { norm };
            let tau = (beta - x0) / beta;
            let scale = 1.0 / (x0 - beta);
            col[0] = beta;
            for v in &mut col[1..] {
                *v *= scale;
            }
            let v = &col[1..];
            for cj in right.chunks_exact_mut(n).take(w - k - 1) {
                let cj = &mut cj[k..];
                let f = tau * (cj[0] + $dot(v, &cj[1..]));
                cj[0] -= f;
                $axpy(&mut cj[1..], f, v);
            }
        }
    }};
}

#[inline(always)]
fn householder_kernel(a: &mut [f64], n: usize, w: usize, m: usize) {
    householder!(a, n, w, m, dot, axpy_neg)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn householder_avx512(a: &mut [f64], n: usize, w: usize, m: usize) {
    householder!(a, n, w, m, dot_avx512, axpy_neg_avx512)
}

/// [`householder_kernel`] for the widest available vector unit (same bits on every path).
fn householder_fast(a: &mut [f64], n: usize, w: usize, m: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2(a: &mut [f64], n: usize, w: usize, m: usize) {
            householder_kernel(a, n, w, m)
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            unsafe { householder_avx512(a, n, w, m) };
            crate::clear_upper_avx_state();
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            unsafe { avx2(a, n, w, m) };
            crate::clear_upper_avx_state();
            return;
        }
    }
    householder_kernel(a, n, w, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(n: usize, w: usize) -> Vec<f64> {
        (0..n * w)
            .map(|i| ((i * 7919 % 1009) as f64 / 1009.0 - 0.5) + 0.01 * (i as f64).sin())
            .collect()
    }

    #[test]
    fn vector_paths_give_the_same_bits_as_the_scalar_kernel() {
        for (n, m) in [(79, 20), (980, 20), (13, 5), (8, 8)] {
            let a0 = data(n, 2 * m);
            let (mut a, mut b) = (a0.clone(), a0);
            householder_kernel(&mut a, n, 2 * m, m);
            householder_fast(&mut b, n, 2 * m, m);
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "n {n} m {m}"
            );
        }
    }

    #[test]
    fn r_reproduces_the_gram_matrix_and_k_solves_least_squares() {
        // Reference: faer's Householder QR least squares (independent code).
        use faer::linalg::solvers::SolveLstsq;
        let (m, n) = (6, 40);
        let (d1, d2) = (data(n, m), data(n + 3, m));
        let y1 = Mat::from_fn(m, n, |i, j| d1[i * n + j]);
        let y2 = Mat::from_fn(m, n, |i, j| d2[i * n + j + 3]);
        let f = fit(y1.as_ref(), y2.as_ref()).expect("full rank");
        let kref = y1
            .transpose()
            .qr()
            .solve_lstsq(y2.transpose())
            .transpose()
            .to_owned();
        let err = (&f.k - &kref).norm_max() / kref.norm_max();
        assert!(err < 1e-12, "K differs from least squares by {err:e}");
        // q = (Y1 Y1^T)^{-1}
        let w = &y1 * y1.transpose();
        let eye = &w * &f.q;
        let e = (&eye - Mat::<f64>::identity(m, m)).norm_max();
        assert!(e < 1e-12, "W q - I = {e:e}");
        let s = y1.singular_values().expect("svd");
        assert!(f.sigma_min_lb <= s[m - 1] && s[0] <= f.sigma_max_ub && f.sigma_min_lb > 0.0);
    }
}

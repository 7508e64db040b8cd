//! The full-rank least-squares tier: Householder QR of `[Y1^T | Y2^T]` (N x 2m), by hand.
//!
//! `Y1^T = Q R` (Q N x m orthonormal, R m x m upper triangular) and, applying the same reflectors
//! to `Y2^T`, `(Q^T Y2^T)_{1:m} = (Y2 Q)^T`, so `K = (Y2 Q) R^{-T}` is the least-squares solution of
//! `K Y1 ~= Y2` by a backward-stable method (error about `eps cond(Y1)`, like the SVD; the Gram
//! matrix `W = Y1 Y1^T` is never formed, so nothing is squared). The backward pass needs
//! `W^{-1} = R^{-1} R^{-T}`, whose relative error is also about `eps cond(Y1)`.
//!
//! The factorisation is continued over the `Y2^T` columns (`min(2m, N)` reflectors in all), so that
//! `[Y1^T | Y2^T] = Q [[R11, R12], [0, R22]]` with `Q = [Q1 Q2 ...]` orthonormal. Then
//! `pinv(Y1)^T = R11^{-1} Q1^T` and the fit residual is `E = Y2 - K Y1 = R22^T Q2^T` exactly, and
//! the backward pass is written on those orthonormal factors ([`QrFactor::grad_terms`]):
//!
//! ```text
//! dL/dY2 = G pinv(Y1)^T = (G R11^{-1}) Q1^T
//! dL/dY1 = -K^T G pinv(Y1)^T + W^{-1} G^T E = (-K^T G R11^{-1}) Q1^T + (R11^{-1} R11^{-T} G^T R22^T) Q2^T
//! ```
//!
//! Why not the normal-equation form `Q G^T (Y2 - K Y1) - K^T G Q Y1` with `Q = W^{-1}`: its m x m
//! coefficients have norm `||G|| / sigma_min^2` and multiply `Y1` and `Y2` themselves, so their
//! rounding (of relative size `eps`, but spread over every direction of the data) is amplified by
//! `cond(Y1)^2`; on the real LASA training codes (`cond(Y1)` ~ 1e5) the encoder gradient came out
//! 1e-4 to 1e-1 off (issue 12). Here the large coefficients multiply orthonormal rows and the
//! residual never comes from a difference of large terms. `Q^T` is applied in compact WY form,
//! `H_0 ... H_{p-1} = I - V T V^T` (Schreiber & Van Loan 1989), so the O(N) work is three
//! matrix products: `V^T V` (for T) and `M^T V^T` for each gradient.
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

/// `K`, the orthonormal factorisation for the backward pass, and the certified singular-value
/// bounds of `Y1`.
pub(crate) struct QrFit {
    /// `K = (Y2 Q) R^{-T}` (m x m).
    pub k: Mat<f64>,
    /// What the backward pass needs.
    pub factor: QrFactor,
    /// Lower bound of `sigma_min(Y1)` (may be <= 0: nothing certified).
    pub sigma_min_lb: f64,
    /// Upper bound of `sigma_max(Y1)`.
    pub sigma_max_ub: f64,
}

/// The Householder factorisation of `[Y1^T | Y2^T]` kept for the backward pass.
#[derive(Debug, Clone)]
pub(crate) struct QrFactor {
    /// The Householder vectors `v_k` as columns (N x p, `p = min(2m, N)`), unit diagonal and zeros
    /// above it written out, so that `H_k = I - tau_k v_k v_k^T`.
    v: Mat<f64>,
    /// The compact-WY factor (p x p, upper triangular): `H_0 H_1 ... H_{p-1} = I - V T V^T`.
    t: Mat<f64>,
    /// `R11^{-1}` (m x m, upper triangular).
    ri: Mat<f64>,
    /// `R22` ((p - m) x m, upper trapezoidal): `E^T = Q2 R22`.
    r22: Mat<f64>,
}

impl QrFactor {
    /// `W^{-1} = R11^{-1} R11^{-T}` (m x m).
    #[cfg(test)]
    pub(crate) fn w_inv(&self) -> Mat<f64> {
        crate::fit::mul(self.ri.as_ref(), self.ri.as_ref().transpose())
    }

    /// The gradient terms for `G = dL/dK` (see the module docs), as `coef * rhs` products with the
    /// identity rows `I[0..p, :]` and `V^T`: `(Q B)^T = B^T - (T V^T B)^T V^T`, where
    /// `B = [[C1, D1], [C2, 0], [0, 0]]` (N x 2m, zero below row p) holds the coefficients of
    /// `dL/dY1^T = Q [C1; C2]` and `dL/dY2^T = Q [D1; 0]`, so `V^T B = V[0..p, :]^T B[0..p, :]`
    /// is a p x p x 2m product.
    pub(crate) fn grad_terms(
        &self,
        k: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
    ) -> crate::fit::GradTerms {
        use crate::fit::{mm, mul, Rhs};
        use faer::Accum;
        let m = k.nrows();
        let p = self.v.ncols();
        let ri = self.ri.as_ref();
        // D1 = R11^{-T} G^T, C1 = -D1 K, C2 = R22 (G R11^{-1}) R11^{-T} = R22 D1^T R11^{-T}.
        let d1 = mul(ri.transpose(), g.transpose());
        let gw = mul(d1.transpose(), ri.transpose());
        // B[0..p, :] (p x 2m), written block by block.
        let mut b = Mat::<f64>::zeros(p, 2 * m);
        mm(
            b.as_mut().submatrix_mut(0, 0, m, m),
            Accum::Replace,
            d1.as_ref(),
            k,
            -1.0,
        );
        mm(
            b.as_mut().submatrix_mut(m, 0, p - m, m),
            Accum::Replace,
            self.r22.as_ref(),
            gw.as_ref(),
            1.0,
        );
        b.as_mut().submatrix_mut(0, m, m, m).copy_from(d1.as_ref());
        crate::clear_upper_avx_state();
        // -M = -T (V[0..p, :]^T B[0..p, :]) (p x 2m): the terms subtract `M^T V^T`.
        let vtb = mul(self.v.as_ref().subrows(0, p).transpose(), b.as_ref());
        let mut neg_m = Mat::<f64>::zeros(p, 2 * m);
        mm(
            neg_m.as_mut(),
            Accum::Replace,
            self.t.as_ref(),
            vtb.as_ref(),
            -1.0,
        );
        let coef = |a: &Mat<f64>, c0: usize| a.as_ref().subcols(c0, m).transpose().to_owned();
        crate::fit::GradTerms {
            dy1: vec![(coef(&b, 0), Rhs::Top(p)), (coef(&neg_m, 0), Rhs::Ht)],
            dy2: vec![(coef(&b, m), Rhs::Top(p)), (coef(&neg_m, m), Rhs::Ht)],
        }
    }

    /// `V^T` (p x N), the right-hand factor of [`crate::fit::Rhs::Ht`].
    pub(crate) fn vt(&self) -> MatRef<'_, f64> {
        self.v.as_ref().transpose()
    }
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
    // All min(2m, N) reflectors: the first m reduce Y1^T (and give R11, R12 = (Y2 Q1)^T), the
    // rest reduce the residual block to R22.
    let p = w.min(n);
    let mut taus = vec![0.0; p];
    householder_fast(&mut a, n, w, p, &mut taus);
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
    let ri = MatRef::from_column_major_slice(&ri, m, m).to_owned();
    let af = MatRef::from_column_major_slice(&a, n, w);
    // (Q^T Y2^T)_{1:m} = (Y2 Q)^T, m x m, rows 0..m of the last m columns (the reflectors after
    // the first m do not touch rows 0..m).
    let qtb = af.subcols(m, m).subrows(0, m);
    // K = (Y2 Q) R^{-T} = qtb^T ri^T.
    let k = crate::fit::mul(qtb.transpose(), ri.as_ref().transpose());
    // R22: rows m..p of the last m columns, upper trapezoidal.
    let r22 = Mat::from_fn(
        p - m,
        m,
        |i, j| if i <= j { af[(m + i, m + j)] } else { 0.0 },
    );
    // V (N x p): unit diagonal, zeros above, the stored vectors below.
    let v = Mat::from_fn(n, p, |i, j| match i.cmp(&j) {
        std::cmp::Ordering::Less => 0.0,
        std::cmp::Ordering::Equal => 1.0,
        std::cmp::Ordering::Greater => af[(i, j)],
    });
    let t = compact_wy(v.as_ref(), &taus);
    Some(QrFit {
        k,
        factor: QrFactor { v, t, ri, r22 },
        sigma_min_lb,
        sigma_max_ub: rn + delta,
    })
}

/// The upper-triangular `T` of `H_0 H_1 ... H_{p-1} = I - V T V^T` (Schreiber & Van Loan 1989):
/// `T[k, k] = tau_k`, `T[0..k, k] = -tau_k T[0..k, 0..k] (V[:, 0..k]^T v_k)`.
fn compact_wy(v: MatRef<'_, f64>, taus: &[f64]) -> Mat<f64> {
    let p = taus.len();
    let s = crate::fit::mul(v.transpose(), v);
    let mut t = Mat::<f64>::zeros(p, p);
    for k in 0..p {
        t[(k, k)] = taus[k];
        // y = T[0..k, 0..k] s[0..k, k] (upper triangular times a vector).
        for i in 0..k {
            let mut y = 0.0;
            for l in i..k {
                y += t[(i, l)] * s[(l, k)];
            }
            t[(i, k)] = -taus[k] * y;
        }
    }
    t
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
/// column-major, contiguous, `m <= min(n, w)`), the reflectors applied to all `w` columns, `tau_k`
/// into `taus[k]` and `v_k` (unit first entry implicit) below the diagonal of column k. On return
/// the upper triangle of `a[0..m, 0..m]` is R and `a[0..m, m..w]` is `(Q^T a[:, m..w])_{1:m}`. `dot` and
/// `axpy` are [`dot`] / [`axpy_neg`] or their AVX-512 twins (same bits).
macro_rules! householder {
    ($a:expr, $n:expr, $w:expr, $m:expr, $taus:expr, $dot:expr, $axpy:expr) => {{
        let (a, n, w, m, taus) = ($a, $n, $w, $m, $taus);
        for k in 0..m {
            let (left, right) = a.split_at_mut((k + 1) * n);
            let col = &mut left[k * n + k..];
            let x0 = col[0];
            let sigma = $dot(&col[1..], &col[1..]);
            if sigma == 0.0 {
                // H = I (tau = 0): the column is already reduced.
                taus[k] = 0.0;
                continue;
            }
            let norm = (x0 * x0 + sigma).sqrt();
            let beta = if x0 >= 0.0 { -norm } else { norm };
            let tau = (beta - x0) / beta;
            taus[k] = tau;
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
fn householder_kernel(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    householder!(a, n, w, m, taus, dot, axpy_neg)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn householder_avx512(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    householder!(a, n, w, m, taus, dot_avx512, axpy_neg_avx512)
}

/// [`householder_kernel`] for the widest available vector unit (same bits on every path).
fn householder_fast(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
            householder_kernel(a, n, w, m, taus)
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            unsafe { householder_avx512(a, n, w, m, taus) };
            crate::clear_upper_avx_state();
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            unsafe { avx2(a, n, w, m, taus) };
            crate::clear_upper_avx_state();
            return;
        }
    }
    householder_kernel(a, n, w, m, taus)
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
            let p = (2 * m).min(n);
            let (mut ta, mut tb) = (vec![0.0; p], vec![0.0; p]);
            householder_kernel(&mut a, n, 2 * m, p, &mut ta);
            householder_fast(&mut b, n, 2 * m, p, &mut tb);
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits())
                    && ta.iter().zip(&tb).all(|(x, y)| x.to_bits() == y.to_bits()),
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
        let eye = &w * &f.factor.w_inv();
        let e = (&eye - Mat::<f64>::identity(m, m)).norm_max();
        assert!(e < 1e-12, "W q - I = {e:e}");
        let s = y1.singular_values().expect("svd");
        assert!(f.sigma_min_lb <= s[m - 1] && s[0] <= f.sigma_max_ub && f.sigma_min_lb > 0.0);
    }
}

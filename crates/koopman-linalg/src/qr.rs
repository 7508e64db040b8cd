//! Householder QR kernels: the one owner of the workspace's Householder reflections.
//!
//! * [`householder_qr_in_place`]: unblocked QR in place (LAPACK `dgeqr2`: `R`, the reflectors and
//!   their `tau`s) of the leading columns of a matrix, the reflectors applied to all its trailing
//!   columns; AVX-512F / AVX2 intrinsics, two-column passes. The forward factorisation of
//!   koopman-autodiff's QR tier (`[Y1^T | Y2^T]`), whose backward (compact WY form, gradient
//!   terms) stays beside it in `koopman_autodiff::qr`.
//! * [`householder_qr_apply`]: `Y1^T = Q R` with `Q^T` applied to `Y2^T` on the fly, the kernel of
//!   [`crate::fit_dmd_qr`] (LAPACK `dlarfg` convention, scaled norms, 8-lane dot products,
//!   multi-versioned through `cpu-dispatch`).
//! * [`householder_r`]: the triangular factor only, with zero columns skipped, the kernel of the
//!   protocol's centred noisy-error route (`protocol::evaluate`).
//!
//! The three compute the same maths and differ in rounding, and each keeps the bits of the results
//! computed with it, so none calls another: [`householder_qr_apply`] scales each column by its
//! largest entry before the norm (`dlarfg`, overflow-safe) and combines its 8 partial sums as
//! `((s0 + s4) + (s1 + s5)) + ((s2 + s6) + (s3 + s7))` with the tail added to that sum one
//! product at a time, where [`householder_qr_in_place`] takes the unscaled norm, combines
//! `((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))` and adds the tail summed apart (pEDMD's
//! QR route, `fit_dmd_qr`, would change its bits on the other kernel, and the autodiff fit its
//! own); [`householder_r`] uses `beta = 2 / v^T v` and one serial sum per dot product (pEDMD's
//! noisy errors).

mod in_place;

pub use in_place::householder_qr_in_place;

use faer::Mat;

/// Householder reflector of `x` (LAPACK `dlarfg` convention): returns `(beta, tau)` and overwrites
/// `x[1..]` with `v[1..]` (`v[0] = 1`) so that `(I - tau v v^T) x = beta e_1`. `tau = 0` (identity)
/// when `x[1..]` is zero. The norm is computed on `x / max|x|`, so it cannot overflow.
fn householder(x: &mut [f64]) -> (f64, f64) {
    let alpha = x[0];
    let scale = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 {
        return (0.0, 0.0);
    }
    let inv_scale = 1.0 / scale;
    let tail: f64 = x[1..]
        .iter()
        .map(|v| (v * inv_scale) * (v * inv_scale))
        .sum();
    if tail == 0.0 {
        return (alpha, 0.0);
    }
    let a = alpha * inv_scale;
    let norm = scale * (a * a + tail).sqrt();
    let beta = if alpha >= 0.0 { -norm } else { norm };
    let tau = (beta - alpha) / beta;
    let inv = 1.0 / (alpha - beta);
    for v in &mut x[1..] {
        *v *= inv;
    }
    (beta, tau)
}

/// `sum_i a_i b_i` with 8 independent partial sums (not latency-bound on one accumulator).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Applies `I - tau v v^T` (`v = [1; tail]`) to the column `c` (same length as `v`).
#[inline]
fn apply_reflector(tail: &[f64], tau: f64, c: &mut [f64]) {
    let (c0, rest) = c.split_first_mut().expect("non-empty column");
    let w = *c0 + dot(tail, rest);
    let tw = tau * w;
    *c0 -= tw;
    for (x, v) in rest.iter_mut().zip(tail) {
        *x -= tw * v;
    }
}

cpu_dispatch::multiversion! {
    /// Householder QR of the column-major `n x m1` matrix `a` in place, the reflectors also
    /// applied to the column-major `n x m2` matrix `b` (so `b` becomes `Q^T b`); returns `R^T`
    /// (`m1 x m1`, lower triangular). The kernel of [`crate::fit_dmd_qr`]: reflectors in the
    /// LAPACK `dlarfg` convention on scaled norms, 8-lane dot products, on the vector unit
    /// [`cpu_dispatch::Isa::active`] picks (the same source; no reassociation or contraction
    /// differs, so every path gives bit-identical results).
    pub(crate) fn householder_qr_apply(a: &mut [f64], b: &mut [f64], n: usize, m1: usize) -> Mat<f64> => householder_qr
}

/// Householder QR of the column-major `n x m1` matrix `a` in place, the reflectors also applied to
/// the column-major `n x m2` matrix `b`; returns `R^T` (`m1 x m1`, lower triangular).
#[inline(always)]
fn householder_qr(a: &mut [f64], b: &mut [f64], n: usize, m1: usize) -> Mat<f64> {
    let mut rt = Mat::<f64>::zeros(m1, m1); // R^T, lower triangular
    for p in 0..m1 {
        let (done, rest) = a.split_at_mut((p + 1) * n);
        let col = &mut done[p * n + p..(p + 1) * n];
        let (beta, tau) = householder(col);
        rt[(p, p)] = beta;
        let tail = &col[1..];
        for (q, cq) in rest.chunks_exact_mut(n).enumerate() {
            if tau != 0.0 {
                apply_reflector(tail, tau, &mut cq[p..]);
            }
            rt[(p + 1 + q, p)] = cq[p];
        }
        if tau != 0.0 {
            for cb in b.chunks_exact_mut(n) {
                apply_reflector(tail, tau, &mut cb[p..]);
            }
        }
    }
    rt
}

/// The triangular factor of a Householder QR of the column-major `rows x cols` matrix `a`
/// (overwritten): `R` (`p x cols`, `p = min(rows, cols)`, row-major) with `R^T R = A^T A` up to
/// rounding (backward stable). A zero column is skipped (identity reflection), so rank-deficient
/// inputs (the constant monomial's deviations are exactly zero) are fine. `None` if a column norm
/// or a reflector is not finite.
///
/// The kernel of the protocol's centred noisy-error route (`R^T R` is the Gram matrix of the
/// error deviations); it differs from [`crate::fit_dmd_qr`]'s kernel on purpose (unscaled norms,
/// `beta = 2 / v^T v`, one serial sum per dot product, zero columns skipped), and each keeps the
/// bits its callers' results were published with.
pub fn householder_r(a: &mut [f64], rows: usize, cols: usize) -> Option<Vec<f64>> {
    debug_assert_eq!(a.len(), rows * cols);
    let p = rows.min(cols);
    let mut r = vec![0.0; p * cols];
    for c in 0..p {
        let (head, tail) = a.split_at_mut((c + 1) * rows);
        let v = &mut head[c * rows + c..];
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !norm.is_finite() {
            return None;
        }
        let row = &mut r[c * cols..(c + 1) * cols];
        if norm == 0.0 {
            for (l, col) in tail.chunks_exact(rows).enumerate() {
                row[c + 1 + l] = col[c];
            }
            continue;
        }
        // v = x - alpha e_1 with alpha = -sign(x_1) ||x|| (no cancellation); H = I - beta v v^T,
        // beta = 2 / (v^T v) = -1 / (alpha v_1).
        let alpha = if v[0] > 0.0 { -norm } else { norm };
        v[0] -= alpha;
        let beta = -1.0 / (alpha * v[0]);
        if !beta.is_finite() {
            return None;
        }
        row[c] = alpha;
        for (l, col) in tail.chunks_exact_mut(rows).enumerate() {
            let col = &mut col[c..];
            let w = beta * v.iter().zip(col.iter()).map(|(a, b)| a * b).sum::<f64>();
            for (x, &vi) in col.iter_mut().zip(v.iter()) {
                *x -= w * vi;
            }
            row[c + 1 + l] = col[0];
        }
    }
    Some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn householder_factor_reproduces_the_gram_matrix() {
        // R^T R = A^T A for a random tall matrix with a zero column (as the constant monomial's
        // deviations), and for a wide one (p = rows < cols).
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for (rows, cols) in [(100, 15), (7, 4), (3, 5)] {
            let a: Vec<f64> = (0..rows * cols)
                .map(|i| if i < rows { 0.0 } else { rnd() })
                .collect();
            let r = householder_r(&mut a.clone(), rows, cols).unwrap();
            let p = rows.min(cols);
            assert_eq!(r.len(), p * cols);
            for i in 0..cols {
                for l in 0..cols {
                    let ata: f64 = (0..rows).map(|j| a[i * rows + j] * a[l * rows + j]).sum();
                    let rtr: f64 = (0..p).map(|j| r[j * cols + i] * r[j * cols + l]).sum();
                    assert!((ata - rtr).abs() <= 1e-13 * rows as f64, "{rows}x{cols}");
                }
                // Upper triangular.
                for j in i + 1..p {
                    assert_eq!(r[j * cols + i], 0.0);
                }
            }
        }
        assert!(householder_r(&mut [f64::INFINITY, 1.0], 2, 1).is_none());
    }
}

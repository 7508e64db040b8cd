//! [`householder_qr_in_place`]: unblocked Householder QR (LAPACK `dgeqr2` conventions) of the
//! leading columns of a column-major matrix, the reflectors applied to every trailing column; the
//! kernel of koopman-autodiff's QR tier (`[Y1^T | Y2^T]`: R, `(Y2 Q)^T` and the residual
//! coordinates in one pass).
//!
//! Plain loops (dot products with 8 fixed partial sums, axpys; trailing columns two at a time)
//! with AVX-512F and AVX2 intrinsic twins of its dot and axpy; no FMA anywhere, so every path
//! gives the same bits (the tests below force each path the CPU has with
//! [`cpu_dispatch::with_isa`]).

use cpu_dispatch::{clear_upper_avx_state, Isa};

/// Householder QR in place (LAPACK `dgeqr2` conventions) of the first `k = taus.len()` columns
/// of the column-major, contiguous `rows x cols` matrix `a`, the reflectors applied to all `cols`
/// columns.
///
/// For column `j < k`, with `x = a[j.., j]`, `sigma = ||x[1..]||^2`, `beta = -sign(x_0)
/// sqrt(x_0^2 + sigma)` (`+` for `x_0 < 0`): `tau_j = (beta - x_0) / beta` into `taus[j]`,
/// `beta` into `a[j, j]` and `v_j[1..] = x[1..] / (x_0 - beta)` below it (unit first entry
/// implicit), so `H_j = I - tau_j v_j v_j^T` maps `x` to `beta e_1`; `H_j` is then applied to
/// `a[j.., j + 1..cols]`. A column already reduced (`sigma = 0`) gets `tau_j = 0` (`H_j = I`) and
/// is left as it is. On return the upper triangle of `a[0..k, 0..k]` is `R` and `a[0..k, k..cols]`
/// is `(Q^T a[:, k..cols])[0..k, :]` (with `Q = H_0 ... H_{k-1}`); `a[k.., k..cols]` holds the rest
/// of `Q^T a[:, k..cols]` (for a least-squares fit: the residual coordinates).
///
/// Norms are not scaled (no overflow guard: an entry above ~1e154 overflows its square), dot
/// products use 8 partial sums in a fixed order, and the trailing columns are updated two at a
/// time; the vector unit is the one [`Isa::active`] picks, every path giving the same bits. This
/// kernel rounds differently from the one of [`crate::fit_dmd_qr`] (see the `qr` module docs).
///
/// # Panics
/// If `a.len() != rows * cols` or `taus.len() > min(rows, cols)` (caller bug).
#[track_caller]
pub fn householder_qr_in_place(a: &mut [f64], rows: usize, cols: usize, taus: &mut [f64]) {
    assert!(
        a.len() == rows * cols && taus.len() <= rows.min(cols),
        "householder_qr_in_place: a has {} entries for {rows} x {cols} and {} reflectors are asked \
         (at most min(rows, cols))",
        a.len(),
        taus.len()
    );
    let k = taus.len();
    householder_on(Isa::active(), a, rows, cols, k, taus)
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

/// [`dot`] of `x` with `y1` and with `y2` in one pass (each sum accumulated exactly as [`dot`]
/// does, so the same bits; `x` is read once).
#[inline(always)]
fn dot2(x: &[f64], y1: &[f64], y2: &[f64]) -> (f64, f64) {
    let (mut acc1, mut acc2) = ([0.0; 8], [0.0; 8]);
    let mut xc = x.chunks_exact(8);
    let mut c1 = y1.chunks_exact(8);
    let mut c2 = y2.chunks_exact(8);
    for ((a, b1), b2) in (&mut xc).zip(&mut c1).zip(&mut c2) {
        for l in 0..8 {
            acc1[l] += a[l] * b1[l];
            acc2[l] += a[l] * b2[l];
        }
    }
    (
        finish(acc1, xc.remainder(), c1.remainder()),
        finish(acc2, xc.remainder(), c2.remainder()),
    )
}

/// [`axpy_neg`] into `y1` with `f1` and into `y2` with `f2` in one pass (same bits).
#[inline(always)]
fn axpy2_neg(y1: &mut [f64], f1: f64, y2: &mut [f64], f2: f64, x: &[f64]) {
    let mut c1 = y1.chunks_exact_mut(8);
    let mut c2 = y2.chunks_exact_mut(8);
    let mut xc = x.chunks_exact(8);
    for ((a1, a2), b) in (&mut c1).zip(&mut c2).zip(&mut xc) {
        for l in 0..8 {
            a1[l] -= f1 * b[l];
            a2[l] -= f2 * b[l];
        }
    }
    let xr = xc.remainder();
    for (a, b) in c1.into_remainder().iter_mut().zip(xr) {
        *a -= f1 * b;
    }
    for (a, b) in c2.into_remainder().iter_mut().zip(xr) {
        *a -= f2 * b;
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
/// `axpy` are [`dot`] / [`axpy_neg`] or their AVX-512 twins, `dot2` / `axpy2` their two-column
/// forms (same bits).
macro_rules! householder {
    ($a:expr, $n:expr, $w:expr, $m:expr, $taus:expr, $dot:expr, $axpy:expr, $dot2:expr, $axpy2:expr) => {{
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
            // The trailing columns two at a time (v read once per pair), then the odd one.
            let mut cols = right.chunks_exact_mut(n).take(w - k - 1);
            loop {
                match (cols.next(), cols.next()) {
                    (Some(c1), Some(c2)) => {
                        let (c1, c2) = (&mut c1[k..], &mut c2[k..]);
                        let (d1, d2) = $dot2(v, &c1[1..], &c2[1..]);
                        let (f1, f2) = (tau * (c1[0] + d1), tau * (c2[0] + d2));
                        c1[0] -= f1;
                        c2[0] -= f2;
                        $axpy2(&mut c1[1..], f1, &mut c2[1..], f2, v);
                    }
                    (Some(cj), None) => {
                        let cj = &mut cj[k..];
                        let f = tau * (cj[0] + $dot(v, &cj[1..]));
                        cj[0] -= f;
                        $axpy(&mut cj[1..], f, v);
                    }
                    _ => break,
                }
            }
        }
    }};
}

#[inline(always)]
fn householder_kernel(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    householder!(a, n, w, m, taus, dot, axpy_neg, dot2, axpy2_neg)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn householder_avx512(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    householder!(
        a,
        n,
        w,
        m,
        taus,
        dot_avx512,
        axpy_neg_avx512,
        dot2_avx512,
        axpy2_neg_avx512
    )
}

/// [`dot2`] on AVX-512: the single-column kernel twice (no second set of intrinsics to keep in
/// step; same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn dot2_avx512(x: &[f64], y1: &[f64], y2: &[f64]) -> (f64, f64) {
    (dot_avx512(x, y1), dot_avx512(x, y2))
}

/// [`axpy2_neg`] on AVX-512: the single-column kernel twice (same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn axpy2_neg_avx512(y1: &mut [f64], f1: f64, y2: &mut [f64], f2: f64, x: &[f64]) {
    axpy_neg_avx512(y1, f1, x);
    axpy_neg_avx512(y2, f2, x);
}

/// [`dot`] with AVX2 registers: partial sums 0..4 and 4..8 in two 4-lane accumulators, combined
/// by [`finish`] (the same sums in the same order, no FMA).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn dot_avx2(x: &[f64], y: &[f64]) -> f64 {
    use std::arch::x86_64::*;
    let n = x.len().min(y.len());
    let split = n - n % 8;
    let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    let mut i = 0;
    while i < split {
        let a: &[f64; 8] = x[i..i + 8].try_into().expect("8 lanes");
        let b: &[f64; 8] = y[i..i + 8].try_into().expect("8 lanes");
        // SAFETY: `a` and `b` are 8 valid f64 each (unaligned loads of lanes 0..4 and 4..8).
        unsafe {
            let (a0, a1) = (
                _mm256_loadu_pd(a.as_ptr()),
                _mm256_loadu_pd(a.as_ptr().add(4)),
            );
            let (b0, b1) = (
                _mm256_loadu_pd(b.as_ptr()),
                _mm256_loadu_pd(b.as_ptr().add(4)),
            );
            lo = _mm256_add_pd(lo, _mm256_mul_pd(a0, b0));
            hi = _mm256_add_pd(hi, _mm256_mul_pd(a1, b1));
        }
        i += 8;
    }
    finish(lanes_avx2(lo, hi), &x[split..n], &y[split..n])
}

/// The 8 partial sums held in two AVX2 registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_avx2(lo: std::arch::x86_64::__m256d, hi: std::arch::x86_64::__m256d) -> [f64; 8] {
    use std::arch::x86_64::*;
    let mut lanes = [0.0; 8];
    // SAFETY: `lanes` has room for 8 f64 (two unaligned stores of 4).
    unsafe {
        _mm256_storeu_pd(lanes.as_mut_ptr(), lo);
        _mm256_storeu_pd(lanes.as_mut_ptr().add(4), hi);
    }
    lanes
}

/// [`dot2`] with AVX2 registers (`x` loaded once per 8 elements; same bits as [`dot`] twice).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn dot2_avx2(x: &[f64], y1: &[f64], y2: &[f64]) -> (f64, f64) {
    use std::arch::x86_64::*;
    let n = x.len().min(y1.len()).min(y2.len());
    let split = n - n % 8;
    let (mut lo1, mut hi1) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    let (mut lo2, mut hi2) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    let mut i = 0;
    while i < split {
        let a: &[f64; 8] = x[i..i + 8].try_into().expect("8 lanes");
        let b: &[f64; 8] = y1[i..i + 8].try_into().expect("8 lanes");
        let c: &[f64; 8] = y2[i..i + 8].try_into().expect("8 lanes");
        // SAFETY: `a`, `b` and `c` are 8 valid f64 each (unaligned loads).
        unsafe {
            let (a0, a1) = (
                _mm256_loadu_pd(a.as_ptr()),
                _mm256_loadu_pd(a.as_ptr().add(4)),
            );
            let (b0, b1) = (
                _mm256_loadu_pd(b.as_ptr()),
                _mm256_loadu_pd(b.as_ptr().add(4)),
            );
            let (c0, c1) = (
                _mm256_loadu_pd(c.as_ptr()),
                _mm256_loadu_pd(c.as_ptr().add(4)),
            );
            lo1 = _mm256_add_pd(lo1, _mm256_mul_pd(a0, b0));
            hi1 = _mm256_add_pd(hi1, _mm256_mul_pd(a1, b1));
            lo2 = _mm256_add_pd(lo2, _mm256_mul_pd(a0, c0));
            hi2 = _mm256_add_pd(hi2, _mm256_mul_pd(a1, c1));
        }
        i += 8;
    }
    (
        finish(lanes_avx2(lo1, hi1), &x[split..n], &y1[split..n]),
        finish(lanes_avx2(lo2, hi2), &x[split..n], &y2[split..n]),
    )
}

/// [`axpy_neg`] with AVX2 registers (same operations: `y - f x`, no FMA).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn axpy_neg_avx2(y: &mut [f64], f: f64, x: &[f64]) {
    use std::arch::x86_64::*;
    let n = x.len().min(y.len());
    let split = n - n % 4;
    let vf = _mm256_set1_pd(f);
    let mut i = 0;
    while i < split {
        let a: &mut [f64; 4] = (&mut y[i..i + 4]).try_into().expect("4 lanes");
        let b: &[f64; 4] = x[i..i + 4].try_into().expect("4 lanes");
        // SAFETY: `a` and `b` are 4 valid f64 each (unaligned loads and store).
        unsafe {
            let r = _mm256_sub_pd(
                _mm256_loadu_pd(a.as_ptr()),
                _mm256_mul_pd(vf, _mm256_loadu_pd(b.as_ptr())),
            );
            _mm256_storeu_pd(a.as_mut_ptr(), r);
        }
        i += 4;
    }
    for (a, b) in y[split..n].iter_mut().zip(&x[split..n]) {
        *a -= f * b;
    }
}

/// [`axpy2_neg`] with AVX2 registers (`x` loaded once per 4 elements; same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn axpy2_neg_avx2(y1: &mut [f64], f1: f64, y2: &mut [f64], f2: f64, x: &[f64]) {
    use std::arch::x86_64::*;
    let n = x.len().min(y1.len()).min(y2.len());
    let split = n - n % 4;
    let (vf1, vf2) = (_mm256_set1_pd(f1), _mm256_set1_pd(f2));
    let mut i = 0;
    while i < split {
        let a1: &mut [f64; 4] = (&mut y1[i..i + 4]).try_into().expect("4 lanes");
        let a2: &mut [f64; 4] = (&mut y2[i..i + 4]).try_into().expect("4 lanes");
        let b: &[f64; 4] = x[i..i + 4].try_into().expect("4 lanes");
        // SAFETY: `a1`, `a2` and `b` are 4 valid f64 each (unaligned loads and stores).
        unsafe {
            let vb = _mm256_loadu_pd(b.as_ptr());
            let r1 = _mm256_sub_pd(_mm256_loadu_pd(a1.as_ptr()), _mm256_mul_pd(vf1, vb));
            let r2 = _mm256_sub_pd(_mm256_loadu_pd(a2.as_ptr()), _mm256_mul_pd(vf2, vb));
            _mm256_storeu_pd(a1.as_mut_ptr(), r1);
            _mm256_storeu_pd(a2.as_mut_ptr(), r2);
        }
        i += 4;
    }
    for (a, b) in y1[split..n].iter_mut().zip(&x[split..n]) {
        *a -= f1 * b;
    }
    for (a, b) in y2[split..n].iter_mut().zip(&x[split..n]) {
        *a -= f2 * b;
    }
}

/// [`householder_kernel`] with the AVX2 kernels (same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn householder_avx2(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    householder!(
        a,
        n,
        w,
        m,
        taus,
        dot_avx2,
        axpy_neg_avx2,
        dot2_avx2,
        axpy2_neg_avx2
    )
}

/// [`householder_kernel`] on `isa` (the dispatch of [`householder_qr_in_place`], which passes
/// [`Isa::active`]), which the CPU must have (checked; falls back to the plain loops otherwise).
fn householder_on(isa: Isa, a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if isa == Isa::Avx512 && isa.is_supported() {
            // SAFETY: the CPU supports AVX-512F (checked above).
            unsafe { householder_avx512(a, n, w, m, taus) };
            clear_upper_avx_state();
            return;
        }
        if isa == Isa::Avx2 && isa.is_supported() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { householder_avx2(a, n, w, m, taus) };
            clear_upper_avx_state();
            return;
        }
    }
    let _ = isa;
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
        // Every path this CPU supports, forced in turn (an AVX-512 machine also checks AVX2).
        let isas = Isa::supported();
        eprintln!("Householder paths checked: {isas:?}");
        for (n, m) in [(79, 20), (980, 20), (13, 5), (8, 8), (30, 7)] {
            let a0 = data(n, 2 * m);
            let mut a = a0.clone();
            let p = (2 * m).min(n);
            let mut ta = vec![0.0; p];
            householder_kernel(&mut a, n, 2 * m, p, &mut ta);
            for &isa in &isas {
                let mut b = a0.clone();
                let mut tb = vec![0.0; p];
                cpu_dispatch::with_isa(isa, || householder_qr_in_place(&mut b, n, 2 * m, &mut tb));
                assert!(
                    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits())
                        && ta.iter().zip(&tb).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{isa:?}: n {n} m {m}"
                );
            }
        }
    }

    /// The Householder loop with each pair's fused dot and axpy replaced by the single-column
    /// [`dot`] / [`axpy_neg`] twice (the definition the two-column kernels must reproduce).
    fn householder_by_columns(a: &mut [f64], n: usize, w: usize, m: usize, taus: &mut [f64]) {
        householder!(
            a,
            n,
            w,
            m,
            taus,
            dot,
            axpy_neg,
            |x: &[f64], y1: &[f64], y2: &[f64]| (dot(x, y1), dot(x, y2)),
            |y1: &mut [f64], f1: f64, y2: &mut [f64], f2: f64, x: &[f64]| {
                axpy_neg(y1, f1, x);
                axpy_neg(y2, f2, x);
            }
        )
    }

    #[test]
    fn two_column_pass_gives_the_bits_of_the_column_by_column_loop() {
        // Odd and even trailing-column counts, lengths with and without a tail of 8.
        for (n, m, w) in [
            (79, 20, 40),
            (980, 20, 40),
            (13, 5, 10),
            (8, 8, 16),
            (30, 7, 15),
        ] {
            let a0 = data(n, w);
            let (mut a, mut b) = (a0.clone(), a0);
            let (mut ta, mut tb) = (vec![0.0; m], vec![0.0; m]);
            householder_by_columns(&mut a, n, w, m, &mut ta);
            householder_kernel(&mut b, n, w, m, &mut tb);
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits())
                    && ta.iter().zip(&tb).all(|(x, y)| x.to_bits() == y.to_bits()),
                "n {n} m {m} w {w}"
            );
        }
    }

    #[test]
    fn factor_reproduces_the_gram_matrices_and_keeps_column_norms() {
        // A = [A1 | A2] (A1: the k reduced columns): A1 = Q R, so R^T R = A1^T A1,
        // R^T (Q^T A2)[0..k] = A1^T A2, and Q^T keeps every column's norm.
        for (n, k, w) in [(79, 20, 40), (13, 5, 9), (8, 8, 8), (30, 7, 15)] {
            let a0 = data(n, w);
            let mut a = a0.clone();
            let mut taus = vec![0.0; k];
            householder_qr_in_place(&mut a, n, w, &mut taus);
            let r = |i: usize, j: usize| if i <= j { a[j * n + i] } else { 0.0 };
            for j in 0..w {
                for i in 0..k {
                    let want: f64 = (0..n).map(|l| a0[i * n + l] * a0[j * n + l]).sum();
                    // Column j of R (j < k) or of (Q^T A2)[0..k] (j >= k), times R^T's row i.
                    let got: f64 = (0..=i.min(j)).map(|l| r(l, i) * a[j * n + l]).sum();
                    assert!(
                        (want - got).abs() < 1e-12 * n as f64,
                        "n {n} k {k}: ({i}, {j})"
                    );
                }
                if j >= k {
                    let norm = |c: &[f64]| c.iter().map(|x| x * x).sum::<f64>();
                    let (before, after) =
                        (norm(&a0[j * n..(j + 1) * n]), norm(&a[j * n..(j + 1) * n]));
                    assert!((before - after).abs() < 1e-12 * n as f64);
                }
            }
            assert!(taus.iter().all(|t| (0.0..=2.0).contains(t)));
        }
    }

    #[test]
    #[should_panic(expected = "householder_qr_in_place")]
    fn more_reflectors_than_columns_is_a_caller_bug() {
        householder_qr_in_place(&mut [0.0; 6], 3, 2, &mut [0.0; 3]);
    }
}

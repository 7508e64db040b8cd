//! The AVX2 + FMA kernels (256-bit vectors of 4 rows), also run by the AVX-512F path.
//!
//! They evaluate exactly the operations of the generic kernels with the [`Fused`] flavour, in the
//! same order (written out in intrinsics because LLVM does not vectorise the generic
//! `mul_add` arrays reliably), so every element has the bits of
//! `gemm_kernel::<Fused>` / `gemm_tn_kernel::<Fused>` / `elu::<Fused>`.

// The micro-kernels index their register blocks with constant-bound loops on purpose (fully
// unrolled, one accumulator per index).
#![allow(clippy::needless_range_loop)]

use std::arch::x86_64::*;

use super::{block, Act, Fused, Gemm, GemmTn, RawEpi};

/// Output columns per block of [`gemm_kernel`] (with 8 rows: 10 accumulators, 2 row vectors and
/// one broadcast fit the 16 registers; 12 x 4 spilled an accumulator). The block shape does not
/// change any bits: each element is reduced in the same order whatever the blocking.
const NC: usize = 5;
/// Columns of `d` and of `a` per block of [`gemm_tn_kernel`] (10 accumulators).
const TJ: usize = 2;
const TK: usize = 5;

/// `[f64; 4]` view of a vector.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn lanes(v: __m256d) -> [f64; 4] {
    // SAFETY: same size, any bit pattern is valid.
    unsafe { std::mem::transmute::<__m256d, [f64; 4]>(v) }
}

/// [`super::exp_nonpos_with`]`::<Fused>` on 4 lanes (same operations, same bits).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn exp_nonpos(x: __m256d) -> __m256d {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    const C: [f64; 13] = [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ];
    // max(-708, x) returns x when x is NaN (the second operand), like the scalar clamp.
    let x = _mm256_max_pd(_mm256_set1_pd(-708.0), x);
    let shift = _mm256_set1_pd(SHIFT);
    let t = _mm256_fmadd_pd(x, _mm256_set1_pd(LOG2E), shift);
    let k = _mm256_sub_pd(t, shift);
    // fnmadd(k, c, x) = round(x - k c) = fma(-k, c, x).
    let r = _mm256_fnmadd_pd(
        k,
        _mm256_set1_pd(LN2_LO),
        _mm256_fnmadd_pd(k, _mm256_set1_pd(LN2_HI), x),
    );
    let mut p = _mm256_set1_pd(C[0]);
    for &c in &C[1..] {
        p = _mm256_fmadd_pd(p, r, _mm256_set1_pd(c));
    }
    let kbits = _mm256_sub_epi64(
        _mm256_castpd_si256(t),
        _mm256_set1_epi64x(SHIFT.to_bits() as i64),
    );
    let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(
        kbits,
        _mm256_set1_epi64x(1023),
    )));
    _mm256_mul_pd(p, scale)
}

/// [`super::elu`]`::<Fused>` on 4 lanes.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn elu(z: __m256d, alpha: f64) -> __m256d {
    let zero = _mm256_setzero_pd();
    let pos = _mm256_cmp_pd::<_CMP_GT_OQ>(z, zero);
    if _mm256_movemask_pd(pos) == 0b1111 {
        // All four lanes positive (common: the rows are consecutive time samples, so a unit's
        // sign changes rarely between neighbours): ELU is the identity, skip the exp.
        return z;
    }
    let e = exp_nonpos(_mm256_blendv_pd(z, zero, pos));
    let neg = _mm256_mul_pd(_mm256_set1_pd(alpha), _mm256_sub_pd(e, _mm256_set1_pd(1.0)));
    _mm256_blendv_pd(neg, z, pos)
}

/// [`super::grad`] on 4 lanes.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn grad(f: Act, g: __m256d, a: __m256d) -> __m256d {
    let pos = _mm256_cmp_pd::<_CMP_GT_OQ>(a, _mm256_setzero_pd());
    match f {
        Act::Elu(alpha) => {
            let neg = _mm256_mul_pd(g, _mm256_add_pd(a, _mm256_set1_pd(alpha)));
            _mm256_blendv_pd(neg, g, pos)
        }
        Act::Relu => _mm256_and_pd(g, pos),
        Act::Tanh => _mm256_mul_pd(g, _mm256_sub_pd(_mm256_set1_pd(1.0), _mm256_mul_pd(a, a))),
    }
}

/// [`super::gemm_kernel`] with 4-row vectors.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_kernel(g: Gemm) {
    let (n, m) = (g.n, g.m);
    let mut i0 = 0;
    while i0 < n {
        let (rows, start) = if n >= 8 {
            (8, i0.min(n - 8))
        } else if n >= 4 {
            (4, i0.min(n - 4))
        } else {
            (1, i0)
        };
        let mut c0 = 0;
        while c0 < m {
            let cs = if m >= NC { c0.min(m - NC) } else { 0 };
            let cols: [usize; NC] = std::array::from_fn(|t| (cs + t).min(m - 1));
            // SAFETY: rows start..start + rows are < n, columns are < m (caller's contract).
            unsafe {
                match rows {
                    8 => vblock::<2>(&g, start, cols),
                    4 => vblock::<1>(&g, start, cols),
                    _ => {
                        // The generic 1-row block (4 columns; the fifth repeated).
                        block::<Fused, 1, 1>(&g, start, [cols[0], cols[1], cols[2], cols[3]]);
                        block::<Fused, 1, 1>(&g, start, [cols[4]; 4]);
                    }
                }
            }
            c0 += NC;
        }
        i0 += rows;
    }
}

/// One `4 R x NC` block of [`gemm_kernel`].
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn vblock<const R: usize>(g: &Gemm, i0: usize, cols: [usize; NC]) {
    // SAFETY (whole body): rows i0..i0 + 4R < n, columns cols < m, k < g.k (caller's contract).
    unsafe {
        let mut acc = [[_mm256_setzero_pd(); R]; NC];
        if !g.bias.is_null() {
            for (acc, &c) in acc.iter_mut().zip(&cols) {
                *acc = [_mm256_set1_pd(*g.bias.add(c)); R];
            }
        }
        let boff: [isize; NC] = std::array::from_fn(|t| cols[t] as isize * g.b_cs);
        for kk in 0..g.k {
            let ap = g.a.offset(kk as isize * g.a_cs).add(i0);
            let av: [__m256d; R] = std::array::from_fn(|r| _mm256_loadu_pd(ap.add(4 * r)));
            let bp = g.b.offset(kk as isize * g.b_rs);
            for t in 0..NC {
                let bv = _mm256_set1_pd(*bp.offset(boff[t]));
                for r in 0..R {
                    acc[t][r] = _mm256_fmadd_pd(av[r], bv, acc[t][r]);
                }
            }
        }
        for t in 0..NC {
            let op = g.out.offset(cols[t] as isize * g.out_cs).add(i0);
            match g.epi {
                RawEpi::Store => {
                    for r in 0..R {
                        _mm256_storeu_pd(op.add(4 * r), acc[t][r]);
                    }
                }
                RawEpi::Act(Act::Elu(alpha)) => {
                    for r in 0..R {
                        _mm256_storeu_pd(op.add(4 * r), elu(acc[t][r], alpha));
                    }
                }
                RawEpi::Act(_) => {
                    for r in 0..R {
                        let v = _mm256_max_pd(acc[t][r], _mm256_setzero_pd());
                        _mm256_storeu_pd(op.add(4 * r), v);
                    }
                }
                RawEpi::Grad(f, a, a_cs) => {
                    let ap = a.offset(cols[t] as isize * a_cs).add(i0);
                    for r in 0..R {
                        let av = _mm256_loadu_pd(ap.add(4 * r));
                        _mm256_storeu_pd(op.add(4 * r), grad(f, acc[t][r], av));
                    }
                }
            }
        }
    }
}

/// [`super::gemm_tn_kernel`] with 4-row vectors.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_tn_kernel(g: GemmTn) {
    let mut j0 = 0;
    while j0 < g.fo {
        let js = if g.fo >= TJ { j0.min(g.fo - TJ) } else { 0 };
        let jj: [usize; TJ] = std::array::from_fn(|t| (js + t).min(g.fo - 1));
        let mut k0 = 0;
        while k0 < g.fi {
            let ks = if g.fi >= TK { k0.min(g.fi - TK) } else { 0 };
            let kk: [usize; TK] = std::array::from_fn(|t| (ks + t).min(g.fi - 1));
            // SAFETY: columns jj < fo, kk < fi (caller's contract).
            unsafe { tn_block(&g, jj, kk) };
            k0 += TK;
        }
        j0 += TJ;
    }
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn tn_block(g: &GemmTn, jj: [usize; TJ], kk: [usize; TK]) {
    // SAFETY (whole body): columns jj < fo of `d`, kk < fi of `a`, rows < n; dw entries < fo fi.
    unsafe {
        let dp: [*const f64; TJ] = std::array::from_fn(|t| g.d.offset(jj[t] as isize * g.d_cs));
        let ap: [*const f64; TK] = std::array::from_fn(|u| g.a.offset(kk[u] as isize * g.a_cs));
        let mut acc = [[_mm256_setzero_pd(); TK]; TJ];
        let n4 = g.n / 4 * 4;
        let mut i = 0;
        while i < n4 {
            let dv: [__m256d; TJ] = std::array::from_fn(|t| _mm256_loadu_pd(dp[t].add(i)));
            let av: [__m256d; TK] = std::array::from_fn(|u| _mm256_loadu_pd(ap[u].add(i)));
            for t in 0..TJ {
                for u in 0..TK {
                    acc[t][u] = _mm256_fmadd_pd(dv[t], av[u], acc[t][u]);
                }
            }
            i += 4;
        }
        for t in 0..TJ {
            for u in 0..TK {
                let v = lanes(acc[t][u]);
                let mut s = (v[0] + v[1]) + (v[2] + v[3]);
                for i in n4..g.n {
                    s = (*dp[t].add(i)).mul_add(*ap[u].add(i), s);
                }
                *g.dw.add(jj[t] * g.fi + kk[u]) = s;
            }
        }
    }
}

/// [`super::elu_slice_kernel`] with 4-lane vectors (tail by the scalar formula, same bits).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn elu_slice_kernel(z: &[f64], a: &mut [f64], alpha: f64) {
    let n = z.len().min(a.len());
    let n4 = n / 4 * 4;
    let mut i = 0;
    while i < n4 {
        // SAFETY: i + 4 <= n, within both slices.
        unsafe {
            let v = _mm256_loadu_pd(z.as_ptr().add(i));
            _mm256_storeu_pd(a.as_mut_ptr().add(i), elu(v, alpha));
        }
        i += 4;
    }
    for i in n4..n {
        a[i] = super::elu::<Fused>(z[i], alpha);
    }
}

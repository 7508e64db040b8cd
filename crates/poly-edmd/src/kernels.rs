//! The batch-rollout kernels of polynomial eDMD: `dst = z K^T` over a batch of lifted states,
//! register-blocked, with the squared errors of a step fused in ([`rows_times_kt`]), on the
//! vector unit `cpu_dispatch::Isa::active` picks (AVX-512F intrinsics, AVX2+FMA, portable; every
//! path bit-identical).

use cpu_dispatch::Isa;

/// The row padding [`rows_times_kt`] needs on this CPU: 8 (one vector) for the AVX-512 kernel,
/// [`ROW_BLOCK`] for the others.
pub(crate) fn row_padding() -> usize {
    match Isa::active() {
        Isa::Avx512 => 8,
        Isa::Avx2 | Isa::Scalar => ROW_BLOCK,
    }
}

/// Rows per register block of [`rows_times_kt`].
pub(crate) const ROW_BLOCK: usize = 16;
/// Output columns per register block of [`rows_times_kt`].
const COL_BLOCK: usize = 4;

/// Squared-error outputs of one step, fused into [`rows_times_kt`]: for each row `b`,
/// `all[b] += (dst[b, i] - truth[i])^2` for every output column `i` in ascending order, and
/// `linear[b] += ...` for `i` in `linear_rows` (both zeroed by the caller before the step).
pub(crate) struct SqErrors<'a> {
    pub(crate) truth: &'a [f64],
    pub(crate) all: &'a mut [f64],
    pub(crate) linear: &'a mut [f64],
    pub(crate) linear_rows: (usize, usize),
}

/// `dst = z * K^T` for column-major `ld x k` buffers (`ld` a multiple of [`ROW_BLOCK`]) and
/// `kt[j * k + i] = K[i, j]`: `dst[b, i] = sum_j z[b, j] K[i, j]`, summed over `j` in ascending
/// order from `0.0` with one fused multiply-add (`f64::mul_add`, correctly rounded) per term.
/// With `sq`, also the squared errors of `dst` against `sq.truth` (see [`SqErrors`]), from the
/// register tiles.
///
/// Register-blocked: a `ROW_BLOCK x COL_BLOCK` tile of `dst` stays in registers while `j` runs,
/// so each step loads every element of `z` `k / COL_BLOCK` times instead of `k` times and never
/// reloads `dst`. The same source is compiled for AVX-512F, for AVX2+FMA (runtime checks) and
/// portably; since every path performs the same correctly rounded operations in the same order,
/// all give bit-identical results (the portable path is slower only where the CPU lacks FMA).
/// Sequential: callers parallelise across trajectories.
pub(crate) fn rows_times_kt(
    dst: &mut [f64],
    z: &[f64],
    kt: &[f64],
    ld: usize,
    kk: usize,
    sq: Option<&mut SqErrors<'_>>,
) {
    #[cfg(target_arch = "x86_64")]
    match Isa::active() {
        Isa::Avx512 => {
            // SAFETY: `Isa::active` returns only supported units: the CPU has AVX-512F, the only
            // requirement of a `#[target_feature(enable = "avx512f")]` function.
            unsafe { avx512::rows_times_kt(dst, z, kt, ld, kk, sq) };
            return;
        }
        Isa::Avx2 => {
            // SAFETY: as above: the CPU has AVX2 and FMA, the only requirement of a
            // `#[target_feature(enable = "avx2,fma")]` function; the body is safe Rust.
            unsafe { rows_times_kt_avx2(dst, z, kt, ld, kk, sq) };
            return;
        }
        Isa::Scalar => {}
    }
    rows_times_kt_portable(dst, z, kt, ld, kk, sq);
}

/// The AVX-512F kernel of [`rows_times_kt`] written with intrinsics (the portable source
/// compiled for AVX-512F was auto-vectorised with a mix of 512-, 256- and 128-bit operations).
/// Each register tile holds `R` vectors of 8 rows times `C` output columns; per term it performs
/// the same correctly rounded `fma(z[b, j], K[i, j], acc)` in ascending `j` from `0.0`, and the
/// squared errors the same `d = v - g_i; s += d * d` in ascending `i`, so the results are
/// bit-identical to the portable path.
#[cfg(target_arch = "x86_64")]
// The AVX-512 intrinsics and `#[target_feature(enable = "avx512f")]` are stable since Rust 1.89,
// the workspace's MSRV.
mod avx512 {
    use super::SqErrors;
    use std::arch::x86_64::{
        __m512d, _mm512_add_pd, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_mul_pd, _mm512_set1_pd,
        _mm512_setzero_pd, _mm512_storeu_pd, _mm512_sub_pd,
    };

    /// Lanes per vector.
    const W: usize = 8;
    /// Most vectors (of 8 rows) per register tile.
    const MAX_R: usize = 6;
    /// Output columns per register tile (`R * C <= 21` accumulators plus `R` loads: at most 28
    /// of the 32 vector registers).
    const C: usize = 3;

    /// `dst = z * K^T` (and the squared errors), see [`super::rows_times_kt`]; `ld` must be a
    /// multiple of 8.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn rows_times_kt(
        dst: &mut [f64],
        z: &[f64],
        kt: &[f64],
        ld: usize,
        kk: usize,
        mut sq: Option<&mut SqErrors<'_>>,
    ) {
        assert!(
            ld.is_multiple_of(W),
            "rows_times_kt: ld {ld} is not a multiple of {W}"
        );
        assert!(z.len() >= ld * kk && dst.len() >= ld * kk && kt.len() >= kk * kk);
        if let Some(s) = sq.as_deref() {
            assert!(s.all.len() >= ld && s.linear.len() >= ld && s.truth.len() >= kk);
        }
        // Split the `ld / 8` row vectors into near-equal chunks of at most MAX_R.
        let nv = ld / W;
        let chunks = nv.div_ceil(MAX_R);
        let (base, extra) = (nv / chunks.max(1), nv % chunks.max(1));
        let mut v0 = 0;
        for c in 0..chunks {
            let r = base + usize::from(c < extra);
            // SAFETY (all arms): AVX-512F is enabled in this function, which is all `chunk`
            // requires; the slice bounds it relies on were asserted above.
            unsafe {
                match r {
                    1 => chunk::<1>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    2 => chunk::<2>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    3 => chunk::<3>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    4 => chunk::<4>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    5 => chunk::<5>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    6 => chunk::<6>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    7 => chunk::<7>(dst, z, kt, ld, kk, v0, sq.as_deref_mut()),
                    _ => unreachable!("chunk of {r} vectors"),
                }
            }
            v0 += r;
        }
    }

    /// Row vectors `v0..v0 + R`, all output columns.
    ///
    /// # Safety
    /// AVX-512F; the caller asserted the slice lengths of [`rows_times_kt`].
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn chunk<const R: usize>(
        dst: &mut [f64],
        z: &[f64],
        kt: &[f64],
        ld: usize,
        kk: usize,
        v0: usize,
        mut sq: Option<&mut SqErrors<'_>>,
    ) {
        let mut ib = 0;
        // SAFETY (all calls): as for this function.
        unsafe {
            while ib + C <= kk {
                tile::<R, C>(dst, z, kt, ld, kk, v0, ib, sq.as_deref_mut());
                ib += C;
            }
            match kk - ib {
                0 => {}
                1 => tile::<R, 1>(dst, z, kt, ld, kk, v0, ib, sq),
                2 => tile::<R, 2>(dst, z, kt, ld, kk, v0, ib, sq),
                r => unreachable!("remainder {r} >= {C}"),
            }
        }
    }

    /// One `8R x IC` register tile: output columns `ib..ib + IC`, rows `8 v0..8 (v0 + R)`.
    ///
    /// # Safety
    /// AVX-512F; `z`, `dst` hold `ld * kk`, `kt` `kk * kk` values, `8 (v0 + R) <= ld`,
    /// `ib + IC <= kk`, and `sq`'s buffers hold `ld` (`truth`: `kk`) values.
    #[target_feature(enable = "avx512f")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tile<const R: usize, const IC: usize>(
        dst: &mut [f64],
        z: &[f64],
        kt: &[f64],
        ld: usize,
        kk: usize,
        v0: usize,
        ib: usize,
        sq: Option<&mut SqErrors<'_>>,
    ) {
        let r0 = v0 * W;
        let mut acc = [[_mm512_setzero_pd(); R]; IC];
        for j in 0..kk {
            let zs = &z[j * ld + r0..j * ld + r0 + R * W];
            let ks = &kt[j * kk + ib..j * kk + ib + IC];
            let kb: [__m512d; IC] = std::array::from_fn(|c| _mm512_set1_pd(ks[c]));
            // One row vector at a time: `R * IC` accumulators, `IC` broadcasts and one load live.
            for r in 0..R {
                // SAFETY: `zs` holds R * W values, so the 8-lane load at `r * W` is in bounds.
                let zr = unsafe { _mm512_loadu_pd(zs.as_ptr().add(r * W)) };
                for (a, &k) in acc.iter_mut().zip(&kb) {
                    a[r] = _mm512_fmadd_pd(zr, k, a[r]);
                }
            }
        }
        for (t, a) in acc.iter().enumerate() {
            let out = &mut dst[(ib + t) * ld + r0..(ib + t) * ld + r0 + R * W];
            for (r, &v) in a.iter().enumerate() {
                // SAFETY: `out` holds R * W values.
                unsafe { _mm512_storeu_pd(out.as_mut_ptr().add(r * W), v) };
            }
        }
        if let Some(sq) = sq {
            let all = &mut sq.all[r0..r0 + R * W];
            let lin = &mut sq.linear[r0..r0 + R * W];
            let g: [__m512d; IC] = std::array::from_fn(|t| _mm512_set1_pd(sq.truth[ib + t]));
            let linear: [bool; IC] =
                std::array::from_fn(|t| (sq.linear_rows.0..sq.linear_rows.1).contains(&(ib + t)));
            let any_linear = linear.iter().any(|&l| l);
            #[allow(clippy::needless_range_loop)] // `r` indexes `acc[t]` for every `t` below
            for r in 0..R {
                // SAFETY: `all` and `lin` hold R * W values, so the loads and stores at `r * W`
                // are in bounds.
                unsafe {
                    let pa = all.as_mut_ptr().add(r * W);
                    let pl = lin.as_mut_ptr().add(r * W);
                    // Column by column in ascending `i`, kept in registers across the tile.
                    let mut s = _mm512_loadu_pd(pa);
                    let mut l = if any_linear {
                        _mm512_loadu_pd(pl)
                    } else {
                        _mm512_setzero_pd()
                    };
                    for t in 0..IC {
                        let d = _mm512_sub_pd(acc[t][r], g[t]);
                        let e = _mm512_mul_pd(d, d);
                        s = _mm512_add_pd(s, e);
                        if linear[t] {
                            l = _mm512_add_pd(l, e);
                        }
                    }
                    _mm512_storeu_pd(pa, s);
                    if any_linear {
                        _mm512_storeu_pd(pl, l);
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rows_times_kt_avx2(
    dst: &mut [f64],
    z: &[f64],
    kt: &[f64],
    ld: usize,
    kk: usize,
    sq: Option<&mut SqErrors<'_>>,
) {
    rows_times_kt_portable(dst, z, kt, ld, kk, sq);
}

#[inline(always)]
fn rows_times_kt_portable(
    dst: &mut [f64],
    z: &[f64],
    kt: &[f64],
    ld: usize,
    kk: usize,
    mut sq: Option<&mut SqErrors<'_>>,
) {
    debug_assert_eq!(ld % ROW_BLOCK, 0);
    let mut ib = 0;
    while ib + COL_BLOCK <= kk {
        tile::<COL_BLOCK>(dst, z, kt, ld, kk, ib, sq.as_deref_mut());
        ib += COL_BLOCK;
    }
    match kk - ib {
        0 => {}
        1 => tile::<1>(dst, z, kt, ld, kk, ib, sq),
        2 => tile::<2>(dst, z, kt, ld, kk, ib, sq),
        3 => tile::<3>(dst, z, kt, ld, kk, ib, sq),
        r => unreachable!("remainder {r} >= COL_BLOCK"),
    }
}

/// Output columns `ib..ib + IC` of `dst = z * K^T`, one `ROW_BLOCK x IC` register tile at a time.
#[inline(always)]
fn tile<const IC: usize>(
    dst: &mut [f64],
    z: &[f64],
    kt: &[f64],
    ld: usize,
    kk: usize,
    ib: usize,
    mut sq: Option<&mut SqErrors<'_>>,
) {
    for rb in (0..ld).step_by(ROW_BLOCK) {
        let mut acc = [[0.0f64; ROW_BLOCK]; IC];
        for j in 0..kk {
            let zj: &[f64; ROW_BLOCK] = z[j * ld + rb..j * ld + rb + ROW_BLOCK]
                .try_into()
                .expect("ROW_BLOCK elements");
            let kr: &[f64; IC] = kt[j * kk + ib..j * kk + ib + IC]
                .try_into()
                .expect("IC elements");
            for (a, &kij) in acc.iter_mut().zip(kr) {
                for (v, &zv) in a.iter_mut().zip(zj) {
                    *v = zv.mul_add(kij, *v);
                }
            }
        }
        for (t, a) in acc.iter().enumerate() {
            dst[(ib + t) * ld + rb..(ib + t) * ld + rb + ROW_BLOCK].copy_from_slice(a);
        }
        if let Some(sq) = sq.as_deref_mut() {
            let all: &mut [f64; ROW_BLOCK] = (&mut sq.all[rb..rb + ROW_BLOCK])
                .try_into()
                .expect("ROW_BLOCK elements");
            let lin: &mut [f64; ROW_BLOCK] = (&mut sq.linear[rb..rb + ROW_BLOCK])
                .try_into()
                .expect("ROW_BLOCK elements");
            for (t, a) in acc.iter().enumerate() {
                let i = ib + t;
                let gi = sq.truth[i];
                if (sq.linear_rows.0..sq.linear_rows.1).contains(&i) {
                    for ((s, l), &v) in all.iter_mut().zip(lin.iter_mut()).zip(a) {
                        let d = v - gi;
                        let e = d * d;
                        *s += e;
                        *l += e;
                    }
                } else {
                    for (s, &v) in all.iter_mut().zip(a) {
                        let d = v - gi;
                        *s += d * d;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_path_is_bit_identical() {
        // The dispatched kernel on every path (AVX-512 intrinsics, AVX2+FMA, portable) against
        // the portable source, with and without the fused squared errors, on random data with
        // k = 10 and 15.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for (kk, ld) in [(10, 16), (15, 48), (15, 112)] {
            let z: Vec<f64> = (0..ld * kk).map(|_| rnd()).collect();
            let kt: Vec<f64> = (0..kk * kk).map(|_| rnd()).collect();
            let truth: Vec<f64> = (0..kk).map(|_| rnd()).collect();
            let run = |portable: bool| {
                let mut dst = vec![0.0; ld * kk];
                let (mut all, mut lin) = (vec![0.0; ld], vec![0.0; ld]);
                let mut sq = SqErrors {
                    truth: &truth,
                    all: &mut all,
                    linear: &mut lin,
                    linear_rows: (1, 3),
                };
                if portable {
                    rows_times_kt_portable(&mut dst, &z, &kt, ld, kk, Some(&mut sq));
                } else {
                    rows_times_kt(&mut dst, &z, &kt, ld, kk, Some(&mut sq));
                }
                let mut plain = vec![0.0; ld * kk];
                rows_times_kt(&mut plain, &z, &kt, ld, kk, None);
                assert_eq!(plain, dst);
                (dst, all, lin)
            };
            let want = run(true);
            // Every vector path this CPU has, forced in turn.
            for isa in Isa::supported() {
                let got = cpu_dispatch::with_isa(isa, || run(false));
                assert_eq!(got, want, "{isa:?}: k = {kk}, ld = {ld}");
            }
        }
    }
}

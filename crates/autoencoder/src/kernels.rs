//! Register-blocked small-GEMM kernels for [`crate::dense`], with the activation fused in.
//!
//! # What they compute
//! Matrices are column-major with unit row stride (samples as rows, `N x width`); the weight
//! operand `B` has any strides. Two kernels cover one layer's forward and backward:
//!
//! * [`gemm`]: `Out = A B + 1 b^T` (`A` is `N x k`, `B` is `k x m`, `b` an optional bias), then an
//!   epilogue on each finished element while it is still in registers: store it ([`Epi::Store`]),
//!   store `f(Out)` ([`Epi::Act`], ELU or ReLU: the forward `A_l = f(A_{l-1} W_l^T + b_l)`, so the
//!   pre-activation never goes to memory), or store `Out .* f'(A_prev)` ([`Epi::Grad`], the
//!   backward `D_{l-1} = (D_l W_l) .* f'(A_{l-1})`, with `f'` computed from the activation:
//!   ELU `1` if `a > 0` else `a + alpha` (for `alpha >= 0`, `a > 0` exactly when `z > 0`), ReLU
//!   `a > 0`, tanh `1 - a^2`).
//! * [`gemm_tn`]: `dW = D^T A` (`D` is `N x fo`, `A` is `N x fi`), written row-major `fo x fi`
//!   (the layout of `W` in `theta`).
//!
//! # Blocking
//! [`gemm`] keeps a block of rows by output columns in accumulators: on the AVX2 path (module
//! `avx2`, 256-bit intrinsics) 8 rows (2 vectors of 4) by 5 columns, 10 accumulators, so that with
//! the 2 row vectors and one broadcast everything stays in the 16 registers (a 12 x 4 block
//! spilled an accumulator and ran slower than faer); per step of the reduction it loads 2 vectors
//! of `A`, broadcasts 5 entries of `B` and issues 10 fused multiply-adds. The generic (baseline)
//! kernel uses 12 x 4 arrays. The last row and column blocks are shifted back to end at the
//! matrix's edge (they recompute a few elements of the previous block, with bit-identical results
//! since every element is always reduced in the same order), so no masked tails are needed;
//! matrices with fewer rows than a block use 4-row, then 1-row blocks. [`gemm_tn`] keeps 2 x 5
//! (AVX2) or 3 x 4 (generic) dot products, each as 4 partial sums (rows `i = l mod 4` in lane `l`),
//! over the whole of `N`; the lanes are summed `(l0 + l1) + (l2 + l3)` and the `N mod 4` last rows
//! added one by one, in that order. The block shapes change no bits (each element's order of
//! operations is the same in every block shape), only the speed. The vector ELU skips the `exp`
//! of a 4-row vector whose lanes are all positive (rows are consecutive time samples, so a unit's
//! sign rarely changes between neighbours); that changes no bits either.
//!
//! # Numerics and bits
//! Each element's reduction has one fixed order, independent of the vector width. The multiply-add
//! is a fused `mul_add` on the AVX2 (+FMA) and AVX-512 paths (the AVX-512 path runs the same
//! 256-bit AVX2 code, compiled with AVX-512F enabled; it compiles, but the development VM
//! has no AVX-512 to test it on), so those two give the same bits; the
//! baseline path uses it too where the baseline target has a hardware FMA (aarch64, or x86_64
//! built with `+fma`), and otherwise a separate multiply and add (a software `fma` would be tens
//! of times slower), so on a plain x86_64 baseline its bits differ from the vector paths' by
//! rounding. Every path is deterministic (no threads, no data-dependent order): one seed gives
//! the same results run to run on one machine and path.
//!
//! ELU uses [`exp_nonpos_with`]: Cody-Waite reduction `x = k ln2 + r`, `|r| <= ln2/2`, then the
//! Taylor polynomial of degree 12 in Horner form (truncation below `(ln2/2)^13 / 13! < 2e-16`
//! relative), times `2^k` from the exponent bits; measured worst relative error against
//! `f64::exp` about 3e-16 on either multiply-add flavour (tests).

// The micro-kernels index their register blocks with constant-bound loops on purpose (fully
// unrolled, one accumulator per index).
#![allow(clippy::needless_range_loop)]

use cpu_dispatch::{cleared, Isa};

/// A multiply-add flavour: `a * b + c`, fused (one rounding) or not (two).
pub(crate) trait Madd {
    /// `a * b + c`.
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

/// One rounding (`f64::mul_add`; a single instruction where the target has FMA).
pub(crate) struct Fused;

impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// Two roundings (a multiply, then an add).
#[cfg_attr(any(target_arch = "aarch64", target_feature = "fma"), allow(dead_code))]
pub(crate) struct Unfused;

impl Madd for Unfused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// The baseline path's flavour: fused where the baseline target has a hardware FMA.
#[cfg(any(target_arch = "aarch64", target_feature = "fma"))]
pub(crate) type Baseline = Fused;
/// The baseline path's flavour: fused where the baseline target has a hardware FMA.
#[cfg(not(any(target_arch = "aarch64", target_feature = "fma")))]
pub(crate) type Baseline = Unfused;

/// Defines an `unsafe fn` that runs `$vector` (the AVX2 + FMA kernels of [`avx2`], on 256-bit
/// vectors) when [`Isa::active`] picks AVX2 or AVX-512F (compiled for the unit picked; both give
/// the same bits), then clears the upper AVX state; else `$kernel::<Baseline>`.
macro_rules! dispatch {
    (
        $(#[$meta:meta])*
        unsafe fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $kernel:ident, $vector:path
    ) => {
        $(#[$meta])*
        unsafe fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                    // SAFETY: forwarded from the caller; AVX2 and FMA are enabled here.
                    unsafe { $vector($($arg),*) }
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    // SAFETY: forwarded from the caller; AVX2 and FMA are enabled here.
                    unsafe { $vector($($arg),*) }
                }
                match Isa::active() {
                    // SAFETY: `Isa::active` returns only units this CPU has (AVX-512F CPUs have
                    // AVX2 and FMA; `Isa::Avx2` means AVX2 and FMA); the rest is the caller's
                    // contract.
                    Isa::Avx512 => return cleared(unsafe { avx512($($arg),*) }),
                    // SAFETY: as above.
                    Isa::Avx2 => return cleared(unsafe { avx2($($arg),*) }),
                    Isa::Scalar => {}
                }
            }
            // SAFETY: forwarded from the caller.
            unsafe { $kernel::<Baseline>($($arg),*) }
        }
    };
}

/// An activation, for the epilogues.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Act {
    /// ELU with this `alpha >= 0`.
    Elu(f64),
    /// `max(z, 0)`.
    Relu,
    /// `tanh` (its forward is not fused: only [`Epi::Grad`] takes it).
    Tanh,
}

/// What [`gemm`] does with each finished element `v` of `Out`.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Epi<'a> {
    /// `out = v`.
    Store,
    /// `out = f(v)` (ELU or ReLU).
    Act(Act),
    /// `out = v f'(a)`, `a` the matching element of this `N x m` activation (unit row stride).
    Grad(Act, faer::MatRef<'a, f64>),
}

/// Raw operands of [`gemm`] (checked by it).
#[derive(Clone, Copy)]
pub(crate) struct Gemm {
    n: usize,
    k: usize,
    m: usize,
    a: *const f64,
    a_cs: isize,
    b: *const f64,
    b_rs: isize,
    b_cs: isize,
    /// Null for no bias.
    bias: *const f64,
    out: *mut f64,
    out_cs: isize,
    epi: RawEpi,
}

#[derive(Clone, Copy)]
pub(crate) enum RawEpi {
    Store,
    Act(Act),
    Grad(Act, *const f64, isize),
}

/// `out = epi(a b + 1 bias^T)`: `a` is `N x k` and `out` `N x m`, both with unit row stride;
/// `b` is `k x m` (any strides); `bias` has length `m`. `out` must not overlap the inputs.
///
/// # Panics
/// If the shapes or strides disagree (caller bug).
#[track_caller]
pub(crate) fn gemm(
    out: faer::MatMut<'_, f64>,
    a: faer::MatRef<'_, f64>,
    b: faer::MatRef<'_, f64>,
    bias: Option<&[f64]>,
    epi: Epi<'_>,
) {
    let (n, k, m) = (a.nrows(), a.ncols(), b.ncols());
    assert!(
        b.nrows() == k && out.nrows() == n && out.ncols() == m,
        "gemm: a {:?}, b {:?}, out {:?}",
        a.shape(),
        b.shape(),
        out.shape()
    );
    assert!(
        bias.is_none_or(|b| b.len() == m),
        "gemm: bias length {:?}, {m} columns",
        bias.map(<[f64]>::len)
    );
    assert!(
        n <= 1 || (a.row_stride() == 1 && out.row_stride() == 1),
        "gemm: a and out need unit row strides"
    );
    let epi = match epi {
        Epi::Store => RawEpi::Store,
        Epi::Act(f) => {
            assert!(f != Act::Tanh, "gemm: tanh's forward is not fused");
            RawEpi::Act(f)
        }
        Epi::Grad(f, act) => {
            assert!(
                act.shape() == (n, m) && (n <= 1 || act.row_stride() == 1),
                "gemm: activation {:?} for out {:?}",
                act.shape(),
                (n, m)
            );
            RawEpi::Grad(f, act.as_ptr(), act.col_stride())
        }
    };
    if n == 0 || m == 0 {
        return;
    }
    let g = Gemm {
        n,
        k,
        m,
        a: a.as_ptr(),
        a_cs: a.col_stride(),
        b: b.as_ptr(),
        b_rs: b.row_stride(),
        b_cs: b.col_stride(),
        bias: bias.map_or(std::ptr::null(), <[f64]>::as_ptr),
        out: out.as_ptr_mut(),
        out_cs: out.col_stride(),
        epi,
    };
    // SAFETY: the shapes and strides were checked above, so every offset the kernel forms
    // (rows < n with unit stride, columns < m or < k with the views' strides) is inside the
    // views; `out` is a unique borrow and the caller keeps it apart from the inputs.
    unsafe { gemm_raw(g) }
}

dispatch! {
    /// [`gemm_kernel`] on the active vector unit.
    unsafe fn gemm_raw(g: Gemm) => gemm_kernel, avx2::gemm_kernel
}

/// Output columns per block.
pub(crate) const NC: usize = 4;

#[inline(always)]
unsafe fn gemm_kernel<M: Madd>(g: Gemm) {
    let (n, m) = (g.n, g.m);
    let mut i0 = 0;
    while i0 < n {
        // The row block: 12 rows, else 4, else 1; the last one shifted back to end at n.
        let (rows, start) = if n >= 12 {
            (12, i0.min(n - 12))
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
                    12 => block::<M, 4, 3>(&g, start, cols),
                    4 => block::<M, 4, 1>(&g, start, cols),
                    _ => block::<M, 1, 1>(&g, start, cols),
                }
            }
            c0 += NC;
        }
        i0 += rows;
    }
}

/// Loads `L` consecutive values.
#[inline(always)]
unsafe fn load<const L: usize>(p: *const f64) -> [f64; L] {
    // SAFETY: the caller guarantees `L` readable values at `p`.
    unsafe { std::ptr::read_unaligned(p.cast::<[f64; L]>()) }
}

/// Stores `L` consecutive values.
#[inline(always)]
unsafe fn store<const L: usize>(p: *mut f64, v: [f64; L]) {
    // SAFETY: the caller guarantees `L` writable values at `p`.
    unsafe { std::ptr::write_unaligned(p.cast::<[f64; L]>(), v) }
}

/// One `(R L) x NC` block of [`gemm`] at rows `i0..`, columns `cols`.
#[inline(always)]
pub(crate) unsafe fn block<M: Madd, const L: usize, const R: usize>(
    g: &Gemm,
    i0: usize,
    cols: [usize; NC],
) {
    let mut acc = [[[0.0f64; L]; R]; NC];
    if !g.bias.is_null() {
        for (acc, &c) in acc.iter_mut().zip(&cols) {
            // SAFETY: c < m, the bias length.
            let b = unsafe { *g.bias.add(c) };
            *acc = [[b; L]; R];
        }
    }
    let boff: [isize; NC] = std::array::from_fn(|t| cols[t] as isize * g.b_cs);
    for kk in 0..g.k {
        // SAFETY: rows i0 + r L + l < n and column kk < k of `a`; entry (kk, cols[t]) of `b`.
        unsafe {
            let ap = g.a.offset(kk as isize * g.a_cs).add(i0);
            let av: [[f64; L]; R] = std::array::from_fn(|r| load::<L>(ap.add(r * L)));
            let bp = g.b.offset(kk as isize * g.b_rs);
            for t in 0..NC {
                let bv = *bp.offset(boff[t]);
                for r in 0..R {
                    for l in 0..L {
                        acc[t][r][l] = M::madd(av[r][l], bv, acc[t][r][l]);
                    }
                }
            }
        }
    }
    for t in 0..NC {
        // SAFETY: rows i0.. and column cols[t] of `out` (and of the activation for `Grad`).
        unsafe {
            let op = g.out.offset(cols[t] as isize * g.out_cs).add(i0);
            match g.epi {
                RawEpi::Store => {
                    for r in 0..R {
                        store::<L>(op.add(r * L), acc[t][r]);
                    }
                }
                RawEpi::Act(Act::Elu(alpha)) => {
                    for r in 0..R {
                        let v = acc[t][r];
                        store::<L>(
                            op.add(r * L),
                            std::array::from_fn(|l| elu::<M>(v[l], alpha)),
                        );
                    }
                }
                RawEpi::Act(_) => {
                    for r in 0..R {
                        let v = acc[t][r];
                        store::<L>(op.add(r * L), std::array::from_fn(|l| v[l].max(0.0)));
                    }
                }
                RawEpi::Grad(f, a, a_cs) => {
                    let ap = a.offset(cols[t] as isize * a_cs).add(i0);
                    for r in 0..R {
                        let v = acc[t][r];
                        let av = load::<L>(ap.add(r * L));
                        let d: [f64; L] = std::array::from_fn(|l| grad(f, v[l], av[l]));
                        store::<L>(op.add(r * L), d);
                    }
                }
            }
        }
    }
}

/// `g f'(z)` from the activation `a = f(z)`.
#[inline(always)]
pub(crate) fn grad(f: Act, g: f64, a: f64) -> f64 {
    match f {
        Act::Elu(alpha) => {
            if a > 0.0 {
                g
            } else {
                g * (a + alpha)
            }
        }
        Act::Relu => {
            if a > 0.0 {
                g
            } else {
                0.0
            }
        }
        Act::Tanh => g * (1.0 - a * a),
    }
}

/// ELU: `z` for `z > 0`, `alpha (exp(z) - 1)` otherwise; NaN propagates.
#[inline(always)]
pub(crate) fn elu<M: Madd>(z: f64, alpha: f64) -> f64 {
    // Written so that NaN propagates (comparisons with NaN are false).
    let e = exp_nonpos_with::<M>(if z > 0.0 { 0.0 } else { z });
    if z > 0.0 {
        z
    } else {
        alpha * (e - 1.0)
    }
}

/// `exp(x)` for `x <= 0`, branch-free (see the module doc): arguments below -708 return
/// `exp(-708)` (about 3e-308); NaN propagates.
#[inline(always)]
pub(crate) fn exp_nonpos_with<M: Madd>(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has 32 significant bits, so k * LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    let x = if x < -708.0 { -708.0 } else { x }; // not `max`: NaN must stay NaN
    let t = M::madd(x, LOG2E, SHIFT);
    let k = t - SHIFT;
    let r = M::madd(-k, LN2_LO, M::madd(-k, LN2_HI, x));
    // Taylor coefficients 1/j!, Horner.
    let mut p = 1.0 / 479_001_600.0; // 1/12!
    p = M::madd(p, r, 1.0 / 39_916_800.0);
    p = M::madd(p, r, 1.0 / 3_628_800.0);
    p = M::madd(p, r, 1.0 / 362_880.0);
    p = M::madd(p, r, 1.0 / 40_320.0);
    p = M::madd(p, r, 1.0 / 5_040.0);
    p = M::madd(p, r, 1.0 / 720.0);
    p = M::madd(p, r, 1.0 / 120.0);
    p = M::madd(p, r, 1.0 / 24.0);
    p = M::madd(p, r, 1.0 / 6.0);
    p = M::madd(p, r, 0.5);
    p = M::madd(p, r, 1.0);
    p = M::madd(p, r, 1.0);
    // 2^k: t's low mantissa bits hold k (two's complement, offset by SHIFT's bits).
    let kbits = t.to_bits().wrapping_sub(SHIFT.to_bits());
    let scale = f64::from_bits(kbits.wrapping_add(1023) << 52);
    p * scale
}

/// `a = elu(z)` elementwise with the `M` flavour.
#[inline(always)]
unsafe fn elu_slice_kernel<M: Madd>(z: &[f64], a: &mut [f64], alpha: f64) {
    for (a, &z) in a.iter_mut().zip(z) {
        *a = elu::<M>(z, alpha);
    }
}

dispatch! {
    /// [`elu_slice_kernel`] on the active vector unit (safe: no pointers).
    unsafe fn elu_slice_raw(z: &[f64], a: &mut [f64], alpha: f64) => elu_slice_kernel, avx2::elu_slice_kernel
}

/// `a = elu(z)` elementwise on the active vector unit (same flavour and bits as [`gemm`]'s ELU
/// epilogue on that unit).
pub(crate) fn elu_slice(z: &[f64], a: &mut [f64], alpha: f64) {
    // SAFETY: the kernel only reads and writes through the slices.
    unsafe { elu_slice_raw(z, a, alpha) }
}

/// Raw operands of [`gemm_tn`].
#[derive(Clone, Copy)]
pub(crate) struct GemmTn {
    n: usize,
    fo: usize,
    fi: usize,
    d: *const f64,
    d_cs: isize,
    a: *const f64,
    a_cs: isize,
    /// Row-major `fo x fi`, contiguous.
    dw: *mut f64,
}

/// `dw = d^T a`, written row-major `fo x fi` into `dw`: `d` is `N x fo` and `a` `N x fi`, both
/// with unit row stride.
///
/// # Panics
/// If the shapes or strides disagree (caller bug).
#[track_caller]
pub(crate) fn gemm_tn(dw: &mut [f64], d: faer::MatRef<'_, f64>, a: faer::MatRef<'_, f64>) {
    let (n, fo, fi) = (d.nrows(), d.ncols(), a.ncols());
    assert!(
        a.nrows() == n && dw.len() == fo * fi,
        "gemm_tn: d {:?}, a {:?}, dw {}",
        d.shape(),
        a.shape(),
        dw.len()
    );
    assert!(
        n <= 1 || (d.row_stride() == 1 && a.row_stride() == 1),
        "gemm_tn: d and a need unit row strides"
    );
    if fo == 0 || fi == 0 {
        return;
    }
    let g = GemmTn {
        n,
        fo,
        fi,
        d: d.as_ptr(),
        d_cs: d.col_stride(),
        a: a.as_ptr(),
        a_cs: a.col_stride(),
        dw: dw.as_mut_ptr(),
    };
    // SAFETY: shapes and strides checked above; `dw` is a unique borrow of fo * fi values.
    unsafe { gemm_tn_raw(g) }
}

dispatch! {
    /// [`gemm_tn_kernel`] on the active vector unit.
    unsafe fn gemm_tn_raw(g: GemmTn) => gemm_tn_kernel, avx2::gemm_tn_kernel
}

/// Columns of `d` (rows of `dw`) per block.
pub(crate) const TJ: usize = 3;
/// Columns of `a` (columns of `dw`) per block.
pub(crate) const TK: usize = 4;

#[inline(always)]
unsafe fn gemm_tn_kernel<M: Madd>(g: GemmTn) {
    let mut j0 = 0;
    while j0 < g.fo {
        let js = if g.fo >= TJ { j0.min(g.fo - TJ) } else { 0 };
        let jj: [usize; TJ] = std::array::from_fn(|t| (js + t).min(g.fo - 1));
        let mut k0 = 0;
        while k0 < g.fi {
            let ks = if g.fi >= TK { k0.min(g.fi - TK) } else { 0 };
            let kk: [usize; TK] = std::array::from_fn(|t| (ks + t).min(g.fi - 1));
            // SAFETY: columns jj < fo, kk < fi (caller's contract).
            unsafe { tn_block::<M>(&g, jj, kk) };
            k0 += TK;
        }
        j0 += TJ;
    }
}

/// One `TJ x TK` block of `dw`.
#[inline(always)]
unsafe fn tn_block<M: Madd>(g: &GemmTn, jj: [usize; TJ], kk: [usize; TK]) {
    // SAFETY (whole body): columns jj < fo of `d`, kk < fi of `a`, rows < n; dw entries < fo fi.
    unsafe {
        let dp: [*const f64; TJ] = std::array::from_fn(|t| g.d.offset(jj[t] as isize * g.d_cs));
        let ap: [*const f64; TK] = std::array::from_fn(|u| g.a.offset(kk[u] as isize * g.a_cs));
        let mut acc = [[[0.0f64; 4]; TK]; TJ];
        let n4 = g.n / 4 * 4;
        let mut i = 0;
        while i < n4 {
            let dv: [[f64; 4]; TJ] = std::array::from_fn(|t| load::<4>(dp[t].add(i)));
            let av: [[f64; 4]; TK] = std::array::from_fn(|u| load::<4>(ap[u].add(i)));
            for t in 0..TJ {
                for u in 0..TK {
                    for l in 0..4 {
                        acc[t][u][l] = M::madd(dv[t][l], av[u][l], acc[t][u][l]);
                    }
                }
            }
            i += 4;
        }
        for t in 0..TJ {
            for u in 0..TK {
                let v = acc[t][u];
                let mut s = (v[0] + v[1]) + (v[2] + v[3]);
                for i in n4..g.n {
                    s = M::madd(*dp[t].add(i), *ap[u].add(i), s);
                }
                *g.dw.add(jj[t] * g.fi + kk[u]) = s;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2;

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// Deterministic pseudo-random values in [-1.5, 1.5).
    fn fill(r: usize, c: usize, seed: u64) -> Mat<f64> {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        Mat::from_fn(r, c, |_, _| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 3.0 - 1.5
        })
    }

    fn close(got: f64, want: f64, scale: f64, what: impl Fn() -> String) {
        assert!(
            (got - want).abs() <= 1e-13 * scale.max(1.0) || (got.is_nan() && want.is_nan()),
            "{}: {got} vs {want}",
            what()
        );
    }

    /// The oracle's ELU and derivative: libm's `exp`, the textbook formulas.
    fn elu_ref(z: f64, alpha: f64) -> f64 {
        if z > 0.0 {
            z
        } else {
            alpha * (z.exp() - 1.0)
        }
    }

    #[test]
    fn exp_is_accurate_on_every_flavour() {
        let mut worst = [0.0f64; 2];
        for i in 0..400_000 {
            let x = -(i as f64) * 1.77e-3 - (i % 7) as f64 * 1e-9;
            let b = x.exp();
            if b > 1e-300 {
                let fused = exp_nonpos_with::<Fused>(x);
                let unfused = exp_nonpos_with::<Unfused>(x);
                worst[0] = worst[0].max(((fused - b) / b).abs());
                worst[1] = worst[1].max(((unfused - b) / b).abs());
            }
        }
        eprintln!(
            "exp worst relative error: fused {:e}, unfused {:e}",
            worst[0], worst[1]
        );
        assert!(worst.iter().all(|&w| w < 1e-15), "{worst:?}");
        for x in [0.0, -0.0] {
            assert_eq!(exp_nonpos_with::<Fused>(x), 1.0);
            assert_eq!(exp_nonpos_with::<Unfused>(x), 1.0);
        }
        assert!(exp_nonpos_with::<Fused>(-1000.0) < 1e-300);
        assert!(exp_nonpos_with::<Fused>(f64::NAN).is_nan());
        assert!(exp_nonpos_with::<Unfused>(f64::NAN).is_nan());
    }

    #[test]
    fn elu_slice_matches_libm_on_every_path() {
        let z: Vec<f64> = (0..1003)
            .map(|i| ((i * 7919 % 1009) as f64 - 504.0) * 0.013)
            .chain([f64::NAN, 0.0, -0.0, -800.0])
            .collect();
        for isa in Isa::supported() {
            let mut a = vec![0.0; z.len()];
            let mut b = vec![0.0; z.len()];
            cpu_dispatch::with_isa(isa, || elu_slice(&z, &mut a, 0.7));
            cpu_dispatch::with_isa(isa, || elu_slice(&z, &mut b, 0.7));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
            for (&z, &a) in z.iter().zip(&a) {
                let want = elu_ref(z, 0.7);
                assert!(
                    (a - want).abs() <= 2e-16 * want.abs().max(1.0)
                        || (a.is_nan() && want.is_nan()),
                    "{isa:?} {z}: {a} vs {want}"
                );
            }
        }
    }

    /// Every epilogue, shapes around the block edges, strided `b`, with and without bias.
    #[test]
    fn gemm_matches_a_naive_triple_loop_on_every_path() {
        let acts = [Act::Elu(1.0), Act::Elu(0.3), Act::Relu, Act::Tanh];
        for isa in Isa::supported() {
            for &n in &[0usize, 1, 3, 4, 5, 11, 12, 13, 25, 240, 301] {
                for &(k, m) in &[
                    (42usize, 20usize),
                    (20, 20),
                    (20, 42),
                    (3, 1),
                    (1, 5),
                    (7, 6),
                ] {
                    let a = fill(n, k, (n * 131 + k * 7 + m) as u64);
                    let w = fill(m, k, (k * 3 + m) as u64); // b = w^T: strided
                    let bias: Vec<f64> = (0..m).map(|c| (c as f64 * 0.37).sin()).collect();
                    let raw = fill(n, m, 99 + n as u64);
                    let prev = Mat::from_fn(n, m, |i, c| elu_ref(raw[(i, c)], 1.0));
                    // The oracle: bias + sum_k a w, in order.
                    let naive = |with_bias: bool| {
                        Mat::from_fn(n, m, |i, c| {
                            let mut s = if with_bias { bias[c] } else { 0.0 };
                            for r in 0..k {
                                s += a[(i, r)] * w[(c, r)];
                            }
                            s
                        })
                    };
                    for with_bias in [false, true] {
                        let want = naive(with_bias);
                        let b = with_bias.then_some(&bias[..]);
                        let mut epis = vec![(Epi::Store, None)];
                        for &f in &acts {
                            if f != Act::Tanh {
                                epis.push((Epi::Act(f), Some((f, false))));
                            }
                            epis.push((Epi::Grad(f, prev.as_ref()), Some((f, true))));
                        }
                        for (epi, what) in epis {
                            let mut out = Mat::<f64>::zeros(n, m);
                            let mut again = Mat::<f64>::zeros(n, m);
                            cpu_dispatch::with_isa(isa, || {
                                gemm(out.as_mut(), a.as_ref(), w.transpose(), b, epi);
                                gemm(again.as_mut(), a.as_ref(), w.transpose(), b, epi);
                            });
                            assert!(out == again, "{isa:?}: not deterministic");
                            for i in 0..n {
                                for c in 0..m {
                                    let v = want[(i, c)];
                                    let p = prev[(i, c)];
                                    let expect = match what {
                                        None => v,
                                        Some((Act::Elu(al), false)) => elu_ref(v, al),
                                        Some((_, false)) => v.max(0.0),
                                        Some((Act::Elu(al), true)) => {
                                            if p > 0.0 {
                                                v
                                            } else {
                                                v * (p + al)
                                            }
                                        }
                                        Some((Act::Relu, true)) => {
                                            if p > 0.0 {
                                                v
                                            } else {
                                                0.0
                                            }
                                        }
                                        Some((Act::Tanh, true)) => v * (1.0 - p * p),
                                    };
                                    close(out[(i, c)], expect, k as f64, || {
                                        format!("{isa:?} n {n} k {k} m {m} {epi:?} ({i}, {c})")
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn fused_paths_give_the_bits_of_an_in_order_fused_loop() {
        // The vector paths use one rounding per multiply-add, in the order of the reduction.
        let (n, k, m) = (37, 20, 42);
        let a = fill(n, k, 5);
        let w = fill(m, k, 6);
        let bias: Vec<f64> = (0..m).map(|c| c as f64 * 0.01).collect();
        let want = Mat::from_fn(n, m, |i, c| {
            (0..k).fold(bias[c], |s, r| a[(i, r)].mul_add(w[(c, r)], s))
        });
        for isa in Isa::supported().into_iter().filter(|&i| i != Isa::Scalar) {
            let mut out = Mat::<f64>::zeros(n, m);
            cpu_dispatch::with_isa(isa, || {
                gemm(
                    out.as_mut(),
                    a.as_ref(),
                    w.transpose(),
                    Some(&bias),
                    Epi::Store,
                )
            });
            assert!(out == want, "{isa:?}");
            // The ELU epilogue: the scalar fused ELU of those values, bit for bit.
            let mut act = Mat::<f64>::zeros(n, m);
            cpu_dispatch::with_isa(isa, || {
                let epi = Epi::Act(Act::Elu(0.8));
                gemm(act.as_mut(), a.as_ref(), w.transpose(), Some(&bias), epi)
            });
            assert!(act == Mat::from_fn(n, m, |i, c| elu::<Fused>(want[(i, c)], 0.8)));
            // D^T A: lanes i mod 4, summed (l0 + l1) + (l2 + l3), then the tail rows.
            let mut dw = vec![0.0; k * m];
            cpu_dispatch::with_isa(isa, || gemm_tn(&mut dw, a.as_ref(), out.as_ref()));
            for j in 0..k {
                for c in 0..m {
                    let mut l = [0.0f64; 4];
                    for i in 0..n / 4 * 4 {
                        l[i % 4] = a[(i, j)].mul_add(out[(i, c)], l[i % 4]);
                    }
                    let mut s = (l[0] + l[1]) + (l[2] + l[3]);
                    for i in n / 4 * 4..n {
                        s = a[(i, j)].mul_add(out[(i, c)], s);
                    }
                    assert_eq!(dw[j * m + c].to_bits(), s.to_bits(), "{isa:?} ({j}, {c})");
                }
            }
        }
    }

    #[test]
    fn gemm_tn_matches_a_naive_triple_loop_on_every_path() {
        for isa in Isa::supported() {
            for &n in &[0usize, 1, 3, 4, 7, 12, 241, 300] {
                for &(fo, fi) in &[
                    (20usize, 42usize),
                    (20, 20),
                    (42, 20),
                    (1, 1),
                    (2, 3),
                    (5, 7),
                ] {
                    let d = fill(n, fo, (n + fo * 11 + fi) as u64);
                    let a = fill(n, fi, (n * 3 + fo + fi * 5) as u64);
                    let mut dw = vec![f64::NAN; fo * fi];
                    let mut again = vec![f64::NAN; fo * fi];
                    cpu_dispatch::with_isa(isa, || {
                        gemm_tn(&mut dw, d.as_ref(), a.as_ref());
                        gemm_tn(&mut again, d.as_ref(), a.as_ref());
                    });
                    assert!(
                        dw.iter()
                            .zip(&again)
                            .all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{isa:?}: not deterministic"
                    );
                    for j in 0..fo {
                        for kk in 0..fi {
                            let mut s = 0.0;
                            for i in 0..n {
                                s += d[(i, j)] * a[(i, kk)];
                            }
                            close(dw[j * fi + kk], s, n as f64, || {
                                format!("{isa:?} n {n} fo {fo} fi {fi} ({j}, {kk})")
                            });
                        }
                    }
                }
            }
        }
    }
}

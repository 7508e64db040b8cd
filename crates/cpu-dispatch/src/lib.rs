//! CPU-feature dispatch for the workspace's SIMD kernels, and the fix for the AVX upper-state trap.
//!
//! This crate is the one owner of three things every numerical crate of the workspace needs:
//!
//! * **Which vector unit a kernel runs on** ([`Isa`]): the widest one this CPU has
//!   ([`Isa::widest`]), or the one a test forced on the current thread ([`with_isa`]); kernels ask
//!   [`Isa::active`]. The tests beside each kernel force every path this CPU has
//!   ([`Isa::supported`]). Where every path performs the same operations in the same order (one
//!   source through [`multiversion!`], or intrinsic twins of the plain loop, with no reassociation
//!   between paths; Rust never contracts `a * b + c` into an FMA), the paths give the same bits and
//!   the tests compare bits: poly-edmd's rollout kernels, metrics' trajectory and literature
//!   kernels, koopman-linalg's Householder QR kernels, koopman-autodiff's rollout, and training's
//!   Adam step, column sums and Box-Muller noise. The MLP kernels of `autoencoder::kernels`
//!   (`gemm`, `gemm_tn`, the ELU) are the exception: their AVX2 and AVX-512 paths round each
//!   multiply-add once (fused) and give the same bits as each other and as an in-order fused loop,
//!   but the baseline path on an x86_64 target without `+fma` multiplies and adds separately, so
//!   its results differ by rounding; its tests bound it against a plain loop (1e-13 times the
//!   reduction length; the ELU within 2e-16 relative of libm's).
//! * **Multi-versioning** ([`multiversion!`]): one `#[inline(always)]` kernel compiled for AVX-512F,
//!   AVX2 and the baseline target, behind one dispatching function.
//! * **The AVX upper-state fix** ([`clear_upper_avx_state`]): after a faer matmul or SVD on a thread,
//!   scalar glibc libm calls (`exp`, `tanh`, `ln_1p`, ...) on that thread were measured about 35x
//!   slower (19 600 `f64::exp`: 71 us -> 2718 us), until one `vzeroupper` instruction is executed. The
//!   likely cause (inferred) is a gemm micro-kernel that leaves the upper halves of the vector
//!   registers dirty, so later SSE code pays AVX-SSE transition penalties. Every faer-heavy public
//!   function and every vector path of the workspace calls it before returning.
//!
//! It depends on nothing (std only), so any crate may use it.
//!
//! ```
//! use cpu_dispatch::{with_isa, Isa};
//!
//! cpu_dispatch::multiversion! {
//!     /// `sum of squares`, on the widest vector unit.
//!     fn sum_sq(x: &[f64]) -> f64 => sum_sq_kernel
//! }
//! #[inline(always)]
//! fn sum_sq_kernel(x: &[f64]) -> f64 {
//!     x.iter().map(|v| v * v).sum()
//! }
//!
//! let x = [1.0, 2.0, 3.0];
//! for isa in Isa::supported() {
//!     assert_eq!(with_isa(isa, || sum_sq(&x)).to_bits(), 14.0f64.to_bits());
//! }
//! ```

#![deny(missing_docs)]

use std::cell::Cell;

/// A vector unit a kernel can be compiled for, narrowest first (`Ord` follows width).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// The baseline target (whatever it vectorises; SSE2 on x86_64); available everywhere.
    Scalar,
    /// AVX2 with FMA (x86_64; every AVX2 CPU shipped also has FMA, and the kernels of this tier may
    /// use both).
    Avx2,
    /// AVX-512F (x86_64).
    Avx512,
}

thread_local! {
    /// The path forced on this thread by [`with_isa`], if any (always a supported one).
    static FORCED: Cell<Option<Isa>> = const { Cell::new(None) };
}

impl Isa {
    /// Every variant, narrowest first.
    pub const ALL: [Isa; 3] = [Isa::Scalar, Isa::Avx2, Isa::Avx512];

    /// Whether this CPU can run code compiled for `self` (the detection is cached by std).
    #[inline]
    pub fn is_supported(self) -> bool {
        match self {
            Isa::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2 | Isa::Avx512 => false,
        }
    }

    /// The widest vector unit this CPU has.
    #[inline]
    pub fn widest() -> Isa {
        if Isa::Avx512.is_supported() {
            Isa::Avx512
        } else if Isa::Avx2.is_supported() {
            Isa::Avx2
        } else {
            Isa::Scalar
        }
    }

    /// Every vector unit this CPU has, narrowest first (what a test iterates to check every path).
    pub fn supported() -> Vec<Isa> {
        Isa::ALL
            .into_iter()
            .filter(|isa| isa.is_supported())
            .collect()
    }

    /// The vector unit kernels run on, on this thread: the one forced by the innermost enclosing
    /// [`with_isa`], else [`Isa::widest`]. Always a supported one.
    #[inline]
    pub fn active() -> Isa {
        FORCED.with(Cell::get).unwrap_or_else(Isa::widest)
    }
}

/// Runs `f` with every kernel dispatched through [`Isa::active`] on this thread forced onto `isa`
/// (nested calls: the innermost wins; the previous choice is restored on return or unwind). Other
/// threads, including ones `f` spawns, are unaffected. For tests and benchmarks of each path.
///
/// # Panics
/// If this CPU does not support `isa` (a caller error: iterate [`Isa::supported`]).
#[track_caller]
pub fn with_isa<R>(isa: Isa, f: impl FnOnce() -> R) -> R {
    assert!(
        isa.is_supported(),
        "with_isa: this CPU does not support {isa:?}"
    );
    struct Restore(Option<Isa>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(FORCED.with(|c| c.replace(Some(isa))));
    f()
}

/// Clears the upper halves of the AVX registers (`vzeroupper`) on x86_64 CPUs with AVX; a no-op on
/// other CPUs and architectures. Safe, cheap (one instruction plus a cached feature check) and
/// idempotent. See the crate docs for the trap it avoids.
#[inline]
pub fn clear_upper_avx_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU supports AVX (checked just above), which is all `zeroupper` requires.
            unsafe { zeroupper() }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zeroupper() {
    // `vzeroupper` only zeroes bits 128.. of ymm0-15, which no live Rust value can hold across this
    // call boundary (the ABI treats them as caller-saved), so it cannot corrupt state.
    std::arch::x86_64::_mm256_zeroupper();
}

/// [`clear_upper_avx_state`], then `value`: the tail of a vector path (`return cleared(unsafe {
/// kernel_avx2(..) })`), used by [`multiversion!`].
#[inline(always)]
pub fn cleared<R>(value: R) -> R {
    clear_upper_avx_state();
    value
}

/// Defines a function that runs an `#[inline(always)]` kernel compiled for the vector unit
/// [`Isa::active`] picks: AVX-512F (`target_feature(enable = "avx512f")`), AVX2
/// (`enable = "avx2"`) or the baseline target, then clears the upper AVX state
/// ([`clear_upper_avx_state`]) after a vector path. The kernel is the same source on every path,
/// so (without reassociation, which Rust never does for floats) every path gives the same bits.
///
/// ```
/// cpu_dispatch::multiversion! {
///     /// `y += a x`.
///     pub fn axpy(a: f64, x: &[f64], y: &mut [f64]) => axpy_kernel
/// }
/// #[inline(always)]
/// fn axpy_kernel(a: f64, x: &[f64], y: &mut [f64]) {
///     for (y, x) in y.iter_mut().zip(x) {
///         *y += a * x;
///     }
/// }
/// let mut y = [1.0, 1.0];
/// axpy(2.0, &[1.0, 2.0], &mut y);
/// assert_eq!(y, [3.0, 5.0]);
/// ```
#[macro_export]
macro_rules! multiversion {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $kernel:path
    ) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $kernel($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $kernel($($arg),*)
                }
                match $crate::Isa::active() {
                    // SAFETY: `Isa::active` only returns vector units this CPU supports.
                    $crate::Isa::Avx512 => return $crate::cleared(unsafe { avx512($($arg),*) }),
                    // SAFETY: as above, for AVX2.
                    $crate::Isa::Avx2 => return $crate::cleared(unsafe { avx2($($arg),*) }),
                    $crate::Isa::Scalar => {}
                }
            }
            $kernel($($arg),*)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clearing_is_callable_and_keeps_values() {
        let x = [1.0f64, 2.0, 3.0];
        clear_upper_avx_state();
        clear_upper_avx_state();
        assert_eq!(x.iter().sum::<f64>(), 6.0);
        assert_eq!(1.0f64.exp(), std::f64::consts::E);
        assert_eq!(cleared(7), 7);
    }

    #[test]
    fn supported_paths_are_ordered_and_include_the_widest() {
        let s = Isa::supported();
        assert_eq!(s[0], Isa::Scalar);
        assert!(s.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(*s.last().unwrap(), Isa::widest());
        eprintln!("supported paths: {s:?}");
    }

    #[test]
    fn forcing_nests_restores_and_stays_on_its_thread() {
        assert_eq!(Isa::active(), Isa::widest());
        with_isa(Isa::Scalar, || {
            assert_eq!(Isa::active(), Isa::Scalar);
            let other = std::thread::spawn(Isa::active).join().unwrap();
            assert_eq!(other, Isa::widest());
            with_isa(Isa::widest(), || assert_eq!(Isa::active(), Isa::widest()));
            assert_eq!(Isa::active(), Isa::Scalar);
        });
        assert_eq!(Isa::active(), Isa::widest());
        let unwound = std::panic::catch_unwind(|| with_isa(Isa::Scalar, || panic!("inside")));
        assert!(unwound.is_err());
        assert_eq!(Isa::active(), Isa::widest(), "restored after an unwind");
    }

    #[test]
    fn forcing_an_unsupported_path_is_refused() {
        if let Some(&isa) = Isa::ALL.iter().find(|isa| !isa.is_supported()) {
            assert!(std::panic::catch_unwind(|| with_isa(isa, || ())).is_err());
            assert_eq!(Isa::active(), Isa::widest());
        }
    }

    crate::multiversion! {
        /// Eight partial sums, the shape of the workspace's reductions.
        fn sum8(s: &[f64]) -> f64 => sum8_kernel
    }
    #[inline(always)]
    fn sum8_kernel(s: &[f64]) -> f64 {
        let mut acc = [0.0; 8];
        let mut chunks = s.chunks_exact(8);
        for ch in &mut chunks {
            for k in 0..8 {
                acc[k] += ch[k];
            }
        }
        acc.iter().sum::<f64>() + chunks.remainder().iter().sum::<f64>()
    }

    crate::multiversion! {
        fn scale(a: f64, x: &mut [f64]) => scale_kernel
    }
    #[inline(always)]
    fn scale_kernel(a: f64, x: &mut [f64]) {
        x.iter_mut().for_each(|v| *v *= a);
    }

    #[test]
    fn every_multiversioned_path_gives_the_same_bits() {
        let x: Vec<f64> = (0..1003).map(|i| (i as f64 * 0.37).sin() / 3.0).collect();
        let want = sum8_kernel(&x);
        let mut want_scaled = x.clone();
        scale_kernel(1.0 / 3.0, &mut want_scaled);
        for isa in Isa::supported() {
            assert_eq!(
                with_isa(isa, || sum8(&x)).to_bits(),
                want.to_bits(),
                "{isa:?}"
            );
            let mut y = x.clone();
            with_isa(isa, || scale(1.0 / 3.0, &mut y));
            assert!(
                y.iter()
                    .zip(&want_scaled)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{isa:?}"
            );
        }
    }
}

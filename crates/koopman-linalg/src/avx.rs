//! Work-around for the AVX upper-state performance trap after faer kernels.
//!
//! After a faer matmul or SVD on a thread, scalar glibc libm calls (`exp`, `tanh`, `ln_1p`, ...) on
//! that thread were measured about 35x slower (19 600 `f64::exp`: 71 us -> 2718 us), until one
//! `vzeroupper` instruction is executed. The likely cause (inferred) is a gemm micro-kernel that leaves
//! the upper halves of the vector registers dirty, so later SSE code pays AVX-SSE transition
//! penalties. [`clear_upper_avx_state`] executes `vzeroupper`; every faer-heavy public function of this
//! crate calls it before returning, and callers that run faer themselves (training loops) should call it
//! after their own faer calls and before elementwise transcendental work.

/// Clears the upper halves of the AVX registers (`vzeroupper`) on x86_64 CPUs with AVX; a no-op on
/// other CPUs and architectures. Safe, cheap (one instruction plus a cached feature check) and
/// idempotent.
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

#[cfg(test)]
mod tests {
    #[test]
    fn is_callable_and_keeps_values() {
        let x = [1.0f64, 2.0, 3.0];
        super::clear_upper_avx_state();
        super::clear_upper_avx_state();
        assert_eq!(x.iter().sum::<f64>(), 6.0);
        assert_eq!(1.0f64.exp(), std::f64::consts::E);
    }
}

//! Clean vector registers after faer's kernels.
//!
//! faer's AVX-512 kernels can return with the upper halves of the vector registers dirty (no
//! `vzeroupper`). Until one runs, every legacy-SSE instruction on that thread — glibc's `exp`, and
//! all of this crate's code, compiled for baseline x86-64 — pays a state-transition penalty:
//! after one parallel Cholesky, the GP's kernel sums ran 30x slower on the rayon workers
//! (docs/PERFORMANCE.md, "Vector state"). So every faer call is followed by [`settle`].
use faer::Par;

/// Clears the upper register halves on this thread (a no-op without AVX).
#[inline]
pub fn settle_here() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked above), which is all `vzeroupper` needs.
        unsafe { zero_upper() }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zero_upper() {
    std::arch::x86_64::_mm256_zeroupper();
}

/// Clears the upper register halves on this thread and, after a parallel faer call, on every
/// rayon worker too.
pub fn settle(par: Par) {
    settle_here();
    if matches!(par, Par::Rayon(_)) {
        rayon::broadcast(|_| settle_here());
    }
}

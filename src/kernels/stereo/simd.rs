//! Runtime dispatch of the hot loops to an AVX2 + POPCNT build where the CPU has them (the crate
//! is compiled for baseline x86-64: SSE2, no hardware popcount).

/// Runs `f` inside a function compiled with AVX2 and POPCNT enabled when the CPU supports them
/// (`f` should be `#[inline(always)]` so its body is generated there), plainly otherwise. The
/// result is identical either way (integer code).
#[inline(always)]
pub(crate) fn fast<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("popcnt")
        {
            // SAFETY: the features `avx2` enables were detected on this CPU just above.
            return unsafe { avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

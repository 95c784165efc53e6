//! CPU-feature dispatch: which instruction set the hot loops run, detected once per process.
//!
//! The crate is compiled for the baseline target (x86-64: SSE2, no FMA, no hardware popcount).
//! A hot loop is written once, as portable code marked `#[inline(always)]`, and [`Isa::run`]
//! executes it inside a function compiled for a wider instruction set, so the same source is
//! vectorised for AVX2 or AVX-512 where the CPU has them. Hand-written intrinsics (the
//! bilateral's AVX-512 row kernel, SGM's AVX2 sweeps) are `#[target_feature]` functions of their
//! own, called only when [`isa`] reports their tier.
//!
//! | tier | features (each tier includes the one above) | for example |
//! |---|---|---|
//! | [`Isa::Scalar`] | the baseline target | any x86-64, other architectures |
//! | [`Isa::Avx2`] | AVX2, FMA, POPCNT (and the AVX / SSE4.2 they imply) | Intel Haswell, AMD Zen |
//! | [`Isa::Avx512`] | AVX-512 F, BW, VL and DQ | Intel Skylake-SP, AMD Zen 4 |
//!
//! Integer and min/max kernels give bit-identical results on every tier. Float kernels whose
//! wider paths fuse multiply-adds or use another `exp2` (separable correlation, bilateral) say
//! so in their docs, and their tests run every tier this CPU has ([`available`]) against the
//! scalar path or a reference.

use std::sync::OnceLock;

/// An instruction-set tier (ordered: a wider tier compares greater).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// The baseline target, auto-vectorised for it.
    Scalar,
    /// AVX2 + FMA + POPCNT.
    Avx2,
    /// AVX-512 F/BW/VL/DQ on top of [`Isa::Avx2`].
    Avx512,
}

/// The widest tier this CPU runs, detected on the first call.
#[inline]
pub fn isa() -> Isa {
    static DETECTED: OnceLock<Isa> = OnceLock::new();
    *DETECTED.get_or_init(detect)
}

/// Every tier this CPU runs, narrowest first (what the tests check against each other).
pub fn available() -> Vec<Isa> {
    [Isa::Scalar, Isa::Avx2, Isa::Avx512]
        .into_iter()
        .filter(|&t| t <= isa())
        .collect()
}

fn detect() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma") && has!("popcnt");
        let avx512 =
            avx2 && has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512dq");
        if avx512 {
            return Isa::Avx512;
        }
        if avx2 {
            return Isa::Avx2;
        }
    }
    Isa::Scalar
}

impl Isa {
    /// The narrower of `self` and [`isa`]: the tier a kernel tuned for `self` runs here.
    #[inline]
    pub fn capped(self) -> Isa {
        self.min(isa())
    }

    /// Runs `f` compiled for `self`, or for the widest tier below it that this CPU runs
    /// ([`Isa::capped`]), so any `Isa` is safe to pass. Only code inlined into `f` is compiled for
    /// the tier: mark the closure and the functions it calls `#[inline(always)]`. The result is
    /// whatever `f` computes; only the instructions differ.
    #[inline(always)]
    pub fn run<R>(self, f: impl FnOnce() -> R) -> R {
        match self.capped() {
            Isa::Scalar => f(),
            // SAFETY: `capped` never exceeds `isa()`, which detected every feature of the tier.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { run_avx2(f) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { run_avx512(f) },
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2 | Isa::Avx512 => f(),
        }
    }
}

/// # Safety
/// The CPU must have the [`Isa::Avx2`] features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// # Safety
/// The CPU must have the [`Isa::Avx512`] features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn run_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiers_are_ordered_and_capped() {
        assert!(Isa::Scalar < Isa::Avx2 && Isa::Avx2 < Isa::Avx512);
        let all = available();
        assert_eq!(all[0], Isa::Scalar);
        assert_eq!(*all.last().unwrap(), isa());
        assert_eq!(isa(), detect());
        for t in [Isa::Scalar, Isa::Avx2, Isa::Avx512] {
            assert!(t.capped() <= t && t.capped() <= isa());
            assert_eq!(t.run(|| 40 + 2), 42);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn tiers_match_the_features_they_promise() {
        use std::arch::is_x86_feature_detected as has;
        if isa() >= Isa::Avx2 {
            assert!(has!("avx2") && has!("fma") && has!("popcnt"));
        }
        if isa() >= Isa::Avx512 {
            assert!(has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512dq"));
        }
    }
}

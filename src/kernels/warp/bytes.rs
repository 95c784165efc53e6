//! The byte stores of the 8-bit translation (`translate8`): rows of `f32` levels rounded to
//! bytes exactly as [`level_to_byte`] (`round(clamp(v, 0, 255))`, half away from zero, NaN as
//! 0), 64 samples a step on AVX-512 through saturating packs instead of LLVM's per-vector
//! `vpmovdb` stores.
//!
//! On AVX-512 a block of 64 levels is clamped (`max(v, 0)` first, which maps NaN to 0, then
//! `min(v, 255)`), `0.49999997` (the largest `f32` below one half) is added and the sum is
//! truncated to `i32` (for `v >= 0` that is `round`, half away from zero: LLVM's own lowering of
//! `f32::round`), then packed to bytes (`vpackssdw`, `vpackuswb`, a dword permute restoring the
//! order). AVX2 does the same 32 samples a step (the packs, then a dword permute). Every tier
//! gives the bytes of [`level_to_byte`] (tested on edge values and halves).

use std::mem::MaybeUninit;

use crate::kernels::cpu::Isa;
use crate::kernels::image8::level_to_byte;

/// Rounds `src` to bytes into `dst` (`dst.len()` samples, `src` at least as long) on the tier
/// `isa`, as [`level_to_byte`] of each sample.
#[inline(always)]
pub(super) fn levels_to_bytes(src: &[f32], dst: &mut [MaybeUninit<u8>], isa: Isa) {
    let src = &src[..dst.len()];
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx512 {
        // SAFETY: the capped tier has the AVX-512 features.
        return unsafe { levels_to_bytes_avx512(src, dst) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx2 {
        // SAFETY: the capped tier has the AVX2 features.
        return unsafe { levels_to_bytes_avx2(src, dst) };
    }
    isa.run(
        #[inline(always)]
        || {
            for (o, &v) in dst.iter_mut().zip(src) {
                o.write(level_to_byte(v));
            }
        },
    );
}

/// `dst[i] = level_to_byte(t0 e[i] + t1 e[i + cn])` for every `i < dst.len()` (`e` holds at
/// least `dst.len() + cn` samples) on the tier `isa`: the 2-tap row pass of the translation,
/// with the products and sum in that order (no fused multiply-add) on every tier.
#[inline(always)]
pub(super) fn two_tap_bytes(
    e: &[f32],
    cn: usize,
    [t0, t1]: [f32; 2],
    dst: &mut [MaybeUninit<u8>],
    isa: Isa,
) {
    let n = dst.len();
    let (a, b) = (&e[..n], &e[cn..cn + n]);
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx512 {
        // SAFETY: the capped tier has the AVX-512 features.
        return unsafe { two_tap_bytes_avx512(a, b, [t0, t1], dst) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx2 {
        // SAFETY: the capped tier has the AVX2 features.
        return unsafe { two_tap_bytes_avx2(a, b, [t0, t1], dst) };
    }
    isa.run(
        #[inline(always)]
        || {
            for ((o, &x), &y) in dst.iter_mut().zip(a).zip(b) {
                o.write(level_to_byte(t0 * x + t1 * y));
            }
        },
    );
}

/// The bytes of four vectors of levels (see the module docs), in order.
#[cfg(target_arch = "x86_64")]
macro_rules! pack_levels {
    ($v0:expr, $v1:expr, $v2:expr, $v3:expr) => {{
        use std::arch::x86_64::*;
        // Written as a macro, not a closure, so that it is compiled with the caller's features.
        macro_rules! q {
            ($v:expr) => {{
                let v = _mm512_max_ps($v, _mm512_setzero_ps());
                let v = _mm512_min_ps(v, _mm512_set1_ps(255.0));
                _mm512_cvttps_epi32(_mm512_add_ps(v, _mm512_set1_ps(0.499_999_97)))
            }};
        }
        let lo = _mm512_packs_epi32(q!($v0), q!($v1));
        let hi = _mm512_packs_epi32(q!($v2), q!($v3));
        // Lane k of the packs holds samples 4k..4k+3 of v0, v1, v2, v3 (one dword each).
        let order = _mm512_setr_epi32(0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15);
        _mm512_permutexvar_epi32(order, _mm512_packus_epi16(lo, hi))
    }};
}

/// [`pack_levels`] with AVX2: the bytes of four vectors of eight levels, in order.
#[cfg(target_arch = "x86_64")]
macro_rules! pack_levels_avx2 {
    ($v0:expr, $v1:expr, $v2:expr, $v3:expr) => {{
        use std::arch::x86_64::*;
        macro_rules! q {
            ($v:expr) => {{
                let v = _mm256_max_ps($v, _mm256_setzero_ps());
                let v = _mm256_min_ps(v, _mm256_set1_ps(255.0));
                _mm256_cvttps_epi32(_mm256_add_ps(v, _mm256_set1_ps(0.499_999_97)))
            }};
        }
        let lo = _mm256_packs_epi32(q!($v0), q!($v1));
        let hi = _mm256_packs_epi32(q!($v2), q!($v3));
        // The packs (per 128-bit lane) leave the groups of four samples in the order
        // 0, 2, 4, 6, 1, 3, 5, 7: the dword permute restores it.
        let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
        _mm256_permutevar8x32_epi32(_mm256_packus_epi16(lo, hi), order)
    }};
}

/// [`levels_to_bytes`] with AVX2, 32 samples a step (the AVX-512 path's operations on
/// vectors of eight).
///
/// # Safety
/// The CPU must have the [`Isa::Avx2`] features; `src.len() >= dst.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn levels_to_bytes_avx2(src: &[f32], dst: &mut [MaybeUninit<u8>]) {
    use std::arch::x86_64::*;
    let n = dst.len();
    assert!(src.len() >= n);
    let mut i = 0;
    // SAFETY: each step reads samples `i .. i + 32 <= n` of `src` and writes bytes
    // `i .. i + 32` of `dst`.
    unsafe {
        while i + 32 <= n {
            let p = src.as_ptr().add(i);
            let v = pack_levels_avx2!(
                _mm256_loadu_ps(p),
                _mm256_loadu_ps(p.add(8)),
                _mm256_loadu_ps(p.add(16)),
                _mm256_loadu_ps(p.add(24))
            );
            _mm256_storeu_si256(dst.as_mut_ptr().add(i).cast(), v);
            i += 32;
        }
    }
    for (o, &v) in dst[i..].iter_mut().zip(&src[i..n]) {
        o.write(level_to_byte(v));
    }
}

/// [`two_tap_bytes`] with AVX2, 32 samples a step (products and sum unfused, as every tier).
///
/// # Safety
/// The CPU must have the [`Isa::Avx2`] features; `a` and `b` must hold `dst.len()` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn two_tap_bytes_avx2(
    a: &[f32],
    b: &[f32],
    [t0, t1]: [f32; 2],
    dst: &mut [MaybeUninit<u8>],
) {
    use std::arch::x86_64::*;
    let n = dst.len();
    assert!(a.len() == n && b.len() == n);
    let (w0, w1) = (_mm256_set1_ps(t0), _mm256_set1_ps(t1));
    let mut i = 0;
    // SAFETY: each step reads samples `i .. i + 32 <= n` of `a` and `b` and writes bytes
    // `i .. i + 32` of `dst`.
    unsafe {
        macro_rules! lerp {
            ($k:expr) => {
                _mm256_add_ps(
                    _mm256_mul_ps(w0, _mm256_loadu_ps(a.as_ptr().add($k))),
                    _mm256_mul_ps(w1, _mm256_loadu_ps(b.as_ptr().add($k))),
                )
            };
        }
        while i + 32 <= n {
            let v = pack_levels_avx2!(lerp!(i), lerp!(i + 8), lerp!(i + 16), lerp!(i + 24));
            _mm256_storeu_si256(dst.as_mut_ptr().add(i).cast(), v);
            i += 32;
        }
    }
    for ((o, &x), &y) in dst[i..].iter_mut().zip(&a[i..]).zip(&b[i..]) {
        o.write(level_to_byte(t0 * x + t1 * y));
    }
}

/// [`levels_to_bytes`] with AVX-512 F/BW.
///
/// # Safety
/// The CPU must have the [`Isa::Avx512`] features; `src.len() >= dst.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn levels_to_bytes_avx512(src: &[f32], dst: &mut [MaybeUninit<u8>]) {
    use std::arch::x86_64::*;
    let n = dst.len();
    assert!(src.len() >= n);
    let mut i = 0;
    // SAFETY: each step reads samples `i .. i + 64 <= n` of `src` and writes bytes
    // `i .. i + 64` of `dst`.
    unsafe {
        while i + 64 <= n {
            let p = src.as_ptr().add(i);
            let v = pack_levels!(
                _mm512_loadu_ps(p),
                _mm512_loadu_ps(p.add(16)),
                _mm512_loadu_ps(p.add(32)),
                _mm512_loadu_ps(p.add(48))
            );
            _mm512_storeu_si512(dst.as_mut_ptr().add(i).cast(), v);
            i += 64;
        }
    }
    for (o, &v) in dst[i..].iter_mut().zip(&src[i..n]) {
        o.write(level_to_byte(v));
    }
}

/// [`two_tap_bytes`] with AVX-512 F/BW.
///
/// # Safety
/// The CPU must have the [`Isa::Avx512`] features; `a` and `b` must hold `dst.len()` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn two_tap_bytes_avx512(
    a: &[f32],
    b: &[f32],
    [t0, t1]: [f32; 2],
    dst: &mut [MaybeUninit<u8>],
) {
    use std::arch::x86_64::*;
    let n = dst.len();
    assert!(a.len() == n && b.len() == n);
    let (w0, w1) = (_mm512_set1_ps(t0), _mm512_set1_ps(t1));
    let mut i = 0;
    // SAFETY: each step reads samples `i .. i + 64 <= n` of `a` and `b` and writes bytes
    // `i .. i + 64` of `dst`.
    unsafe {
        macro_rules! lerp {
            ($k:expr) => {
                _mm512_add_ps(
                    _mm512_mul_ps(w0, _mm512_loadu_ps(a.as_ptr().add($k))),
                    _mm512_mul_ps(w1, _mm512_loadu_ps(b.as_ptr().add($k))),
                )
            };
        }
        while i + 64 <= n {
            let v = pack_levels!(lerp!(i), lerp!(i + 16), lerp!(i + 32), lerp!(i + 48));
            _mm512_storeu_si512(dst.as_mut_ptr().add(i).cast(), v);
            i += 64;
        }
    }
    for ((o, &x), &y) in dst[i..].iter_mut().zip(&a[i..]).zip(&b[i..]) {
        o.write(level_to_byte(t0 * x + t1 * y));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::cpu;
    use crate::kernels::testutil::rng;

    /// Levels around every half and integer of [0, 255], past both ends, NaN and infinities.
    fn edge_levels() -> Vec<f32> {
        let mut v = vec![
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -0.0,
            0.0,
            -1e9,
            1e9,
        ];
        for k in -3..260 {
            for base in [k as f32, k as f32 + 0.5] {
                let mut x = base;
                let mut y = base;
                for _ in 0..4 {
                    v.extend([x, y]);
                    x = x.next_up();
                    y = y.next_down();
                }
            }
        }
        let mut r = rng(9);
        v.extend((0..5000).map(|_| (r() % 1_000_000) as f32 * 3e-4 - 20.0));
        v
    }

    #[test]
    fn levels_to_bytes_is_level_to_byte_on_every_tier() {
        let src = edge_levels();
        let want: Vec<u8> = src.iter().map(|&v| level_to_byte(v)).collect();
        for isa in cpu::available() {
            for n in [0, 1, 31, 32, 33, 63, 64, 65, 130, src.len()] {
                let mut out = vec![MaybeUninit::new(7u8); n];
                levels_to_bytes(&src, &mut out, isa);
                // SAFETY: `levels_to_bytes` wrote every element (and they started written).
                let got: Vec<u8> = out.iter().map(|b| unsafe { b.assume_init() }).collect();
                assert_eq!(got, want[..n], "{isa:?} {n}");
            }
        }
    }

    #[test]
    fn two_tap_bytes_is_the_scalar_sum_on_every_tier() {
        let mut r = rng(4);
        let e: Vec<f32> = (0..1000).map(|_| (r() % 25600) as f32 / 100.0).collect();
        for cn in [1, 3, 4] {
            for t in [[0.5, 0.5], [0.75, 0.25], [0.3, 0.7], [1.0 - 1e-6, 1e-6]] {
                let n = e.len() - cn;
                let want: Vec<u8> = (0..n)
                    .map(|i| level_to_byte(t[0] * e[i] + t[1] * e[i + cn]))
                    .collect();
                for isa in cpu::available() {
                    for m in [0, 5, 32, 33, 64, 200, n] {
                        let mut out = vec![MaybeUninit::new(0u8); m];
                        two_tap_bytes(&e, cn, t, &mut out, isa);
                        // SAFETY: every element was written.
                        let got: Vec<u8> = out.iter().map(|b| unsafe { b.assume_init() }).collect();
                        assert_eq!(got, want[..m], "{isa:?} {cn} {t:?} {m}");
                    }
                }
            }
        }
    }
}

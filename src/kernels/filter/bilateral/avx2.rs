//! AVX2 + FMA row kernel of the exact bilateral: 8 pixels a vector, the taps in the inner loop
//! with the sums in registers. The weight `2^e`, `e = lw - D_s^2 <= 0` (see [`super::exact`]),
//! is evaluated as in [`super::avx512`], without its two AVX-512 instructions: `e` is clamped
//! to `[-125, 0]`, `n = floor(e)` by `vroundps`, `f = e - n` in `[0, 1)` (exact), `2^f` by the
//! polynomial [`EXP2_POLY01`] (the same fused multiply-adds), and `2^f 2^n` by adding `n` to
//! the exponent field of `2^f` (exact, as `vscalefps`). The sums fuse their multiply-adds as
//! the AVX-512 kernel, so the two kernels give the same bits wherever no weight falls below
//! `2^-125` (there AVX-512 keeps the smaller weight, this kernel `2^-125`); against the
//! portable path the weights differ in their last bits (relative error below `3e-7` both).

use std::arch::x86_64::*;

use super::exact::{EXP2_POLY01, Job, row_portable};

/// Row `y` of `job` into `out` (interleaved, 8-bit units, unrounded).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn row(job: &Job<'_>, y: usize, out: &mut [f32]) {
    if job.w < 8 {
        return row_portable(job, y, out);
    }
    // SAFETY (all arms): AVX2 and FMA are enabled here; `row_n` checks its slice bounds.
    unsafe {
        match (job.nc, job.nd) {
            (3, 3) => row_n::<3, 3>(job, y, out),
            (4, 3) => row_n::<4, 3>(job, y, out),
            _ => row_n::<1, 1>(job, y, out),
        }
    }
}

/// `NC` planes, the first `ND` defining the distance.
///
/// # Safety
/// The CPU must support AVX2 and FMA; the slice bounds are asserted.
#[target_feature(enable = "avx2,fma")]
unsafe fn row_n<const NC: usize, const ND: usize>(job: &Job<'_>, y: usize, out: &mut [f32]) {
    let (w, pw, st, r) = (job.w, job.pw, job.stride, job.r);
    let centre = r * st + r;
    let base = y * st;
    // Plane `c` reads at `c pw + base + x0 + ofs + k`, `x0 + 8 <= w`, `ofs <= 2 r st + 2 r`,
    // `k < 8`, `c < NC`: below `(y + 2 r + 1) st`, within the `(h + 2 r) st` samples as `y < h`.
    assert!(job.data.len() >= (y + 2 * r + 1) * st && st == NC * pw);
    assert!(out.len() >= w * NC && w >= 8);
    assert!(job.taps.iter().all(|t| t.ofs <= 2 * r * st + 2 * r));
    let ptr: [*const f32; NC] = std::array::from_fn(|c| job.data[c * pw..].as_ptr());
    let cf: [__m256; 6] = std::array::from_fn(|k| _mm256_set1_ps(EXP2_POLY01[k]));
    let abs = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
    let lo = _mm256_set1_ps(-125.0);
    let mut res = [[0f32; 8]; NC];
    let mut x = 0;
    loop {
        // The last vector overlaps the previous one when 8 does not divide `w`.
        let x0 = x.min(w - 8);
        let tl = base + x0;
        let mut v0 = [_mm256_setzero_ps(); NC];
        for c in 0..NC {
            // SAFETY: in bounds (see the assertions).
            v0[c] = unsafe { _mm256_loadu_ps(ptr[c].add(tl + centre)) };
        }
        let mut acc = [_mm256_setzero_ps(); NC];
        let mut wsum = _mm256_setzero_ps();
        for t in job.taps {
            let o = tl + t.ofs;
            let mut v = [_mm256_setzero_ps(); NC];
            for c in 0..NC {
                // SAFETY: in bounds (see the assertions).
                v[c] = unsafe { _mm256_loadu_ps(ptr[c].add(o)) };
            }
            let mut d = _mm256_and_ps(_mm256_sub_ps(v[0], v0[0]), abs);
            for c in 1..ND {
                d = _mm256_add_ps(d, _mm256_and_ps(_mm256_sub_ps(v[c], v0[c]), abs));
            }
            // e = lw - d^2 in [-125, 0] (finite: see `range_scale`); n = floor(e),
            // f = e - n in [0, 1).
            let e = _mm256_max_ps(_mm256_fnmadd_ps(d, d, _mm256_set1_ps(t.lw)), lo);
            let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(e);
            let f = _mm256_sub_ps(e, n);
            let mut p = cf[5];
            for k in (0..5).rev() {
                p = _mm256_fmadd_ps(p, f, cf[k]);
            }
            // p in [1 - 2^-24, 2) times 2^n, n >= -125: a normal float, n added to p's exponent.
            let sh = _mm256_slli_epi32::<23>(_mm256_cvtps_epi32(n));
            let wt = _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), sh));
            wsum = _mm256_add_ps(wsum, wt);
            for c in 0..NC {
                acc[c] = _mm256_fmadd_ps(wt, v[c], acc[c]);
            }
        }
        for c in 0..NC {
            // SAFETY: `res[c]` holds 8 floats.
            unsafe { _mm256_storeu_ps(res[c].as_mut_ptr(), _mm256_div_ps(acc[c], wsum)) };
        }
        for k in 0..8 {
            for c in 0..NC {
                out[(x0 + k) * NC + c] = res[c][k];
            }
        }
        if x0 + 8 >= w {
            break;
        }
        x += 8;
    }
}

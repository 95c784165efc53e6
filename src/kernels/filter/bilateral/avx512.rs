//! AVX-512F row kernel of the exact bilateral: 16 pixels a vector, the taps in the inner loop
//! with the sums in registers; the weight `2^e`, `e = lw - D_s^2` (see [`super::exact`]), as
//! `2^f 2^floor(e)`: `f = e - floor(e)` by `vreduceps` (AVX-512DQ), `2^f` by the polynomial
//! [`EXP2_POLY01`], the product by `vscalefps`, which floors its exponent itself.

use std::arch::x86_64::*;

use super::exact::{EXP2_POLY01, Job, row_portable};

/// Row `y` of `job` into `out` (interleaved, 8-bit units, unrounded).
///
/// # Safety
/// The CPU must support AVX-512F and AVX-512DQ.
#[target_feature(enable = "avx512f,avx512dq")]
pub(super) unsafe fn row(job: &Job<'_>, y: usize, out: &mut [f32]) {
    if job.w < 16 {
        return row_portable(job, y, out);
    }
    // SAFETY (all arms): AVX-512F and DQ are enabled here; `row_n` checks its slice bounds.
    unsafe {
        match (job.nc, job.nd) {
            (3, 3) => row_n::<3, 3>(job, y, out),
            (4, 3) => row_n::<4, 3>(job, y, out),
            _ => row_n::<1, 1>(job, y, out),
        }
    }
}

/// `NC` planes, the first `ND` defining the distance.
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn row_n<const NC: usize, const ND: usize>(job: &Job<'_>, y: usize, out: &mut [f32]) {
    let (w, pw, st, r) = (job.w, job.pw, job.stride, job.r);
    let centre = r * st + r;
    let base = y * st;
    // Plane `c` reads at `c pw + base + x0 + ofs + k`, `x0 + 16 <= w`, `ofs <= 2 r st + 2 r`,
    // `k < 16`, `c < NC`: below `(y + 2 r + 1) st`, within the `(h + 2 r) st` samples as `y < h`.
    assert!(job.data.len() >= (y + 2 * r + 1) * st && st == NC * pw);
    assert!(out.len() >= w * NC && w >= 16);
    let ptr: [*const f32; NC] = std::array::from_fn(|c| job.data[c * pw..].as_ptr());
    let cf: [__m512; 6] = std::array::from_fn(|k| _mm512_set1_ps(EXP2_POLY01[k]));
    let mut res = [[0f32; 16]; NC];
    let mut x = 0;
    loop {
        // The last vector overlaps the previous one when 16 does not divide `w`.
        let x0 = x.min(w - 16);
        let tl = base + x0;
        let mut v0 = [_mm512_setzero_ps(); NC];
        for c in 0..NC {
            // SAFETY: in bounds (see `need`).
            v0[c] = unsafe { _mm512_loadu_ps(ptr[c].add(tl + centre)) };
        }
        let mut acc = [_mm512_setzero_ps(); NC];
        let mut wsum = _mm512_setzero_ps();
        for t in job.taps {
            let o = tl + t.ofs;
            let mut v = [_mm512_setzero_ps(); NC];
            for c in 0..NC {
                // SAFETY: in bounds (see `need`).
                v[c] = unsafe { _mm512_loadu_ps(ptr[c].add(o)) };
            }
            let mut d = _mm512_abs_ps(_mm512_sub_ps(v[0], v0[0]));
            for c in 1..ND {
                d = _mm512_add_ps(d, _mm512_abs_ps(_mm512_sub_ps(v[c], v0[c])));
            }
            // e = lw - d^2 <= 0 (finite: see `range_scale`); f = e - floor(e) in [0, 1).
            let e = _mm512_fnmadd_ps(d, d, _mm512_set1_ps(t.lw));
            let f = _mm512_reduce_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(e);
            let mut p = cf[5];
            for k in (0..5).rev() {
                p = _mm512_fmadd_ps(p, f, cf[k]);
            }
            let wt = _mm512_scalef_ps(p, e);
            wsum = _mm512_add_ps(wsum, wt);
            for c in 0..NC {
                acc[c] = _mm512_fmadd_ps(wt, v[c], acc[c]);
            }
        }
        for c in 0..NC {
            // SAFETY: `res[c]` holds 16 floats.
            unsafe { _mm512_storeu_ps(res[c].as_mut_ptr(), _mm512_div_ps(acc[c], wsum)) };
        }
        for k in 0..16 {
            for c in 0..NC {
                out[(x0 + k) * NC + c] = res[c][k];
            }
        }
        if x0 + 16 >= w {
            break;
        }
        x += 16;
    }
}

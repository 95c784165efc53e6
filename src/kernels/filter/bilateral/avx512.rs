//! AVX-512F row kernel of the exact bilateral: 16 pixels a vector, the taps in the inner loop
//! with the sums in registers; the weight `2^(lw - k D^2)` (see [`super::exact`]) by
//! `vrndscaleps`, the polynomial [`EXP2_POLY`] and `vscalefps`.

use std::arch::x86_64::*;

use super::exact::{EXP2_POLY, Job, row_portable};

/// Row `y` of `job` into `out` (interleaved, 8-bit units, unrounded).
///
/// # Safety
/// The CPU must support AVX-512F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn row(job: &Job<'_>, y: usize, out: &mut [f32]) {
    if job.w < 16 {
        return row_portable(job, y, out);
    }
    // SAFETY (all arms): AVX-512F is enabled here; `row_n` checks its slice bounds.
    unsafe {
        match (job.planes.len(), job.nd) {
            (3, 3) => row_n::<3, 3>(job, y, out),
            (4, 3) => row_n::<4, 3>(job, y, out),
            _ => row_n::<1, 1>(job, y, out),
        }
    }
}

/// `NC` planes, the first `ND` defining the distance.
#[target_feature(enable = "avx512f")]
unsafe fn row_n<const NC: usize, const ND: usize>(job: &Job<'_>, y: usize, out: &mut [f32]) {
    let (w, pw, r) = (job.w, job.pw, job.r);
    let centre = r * pw + r;
    let base = y * pw;
    // Every read is at `base + x0 + ofs + k`, `x0 + 16 <= w`, `ofs <= 2 r pw + 2 r`, `k < 16`:
    // below `(y + 2 r + 1) pw`, within the `(h + 2 r) pw` samples of each plane as `y < h`.
    let need = (y + 2 * r + 1) * pw;
    assert!(job.planes[..NC].iter().all(|p| p.len() >= need));
    assert!(out.len() >= w * NC && w >= 16);
    let ptr: [*const f32; NC] = std::array::from_fn(|c| job.planes[c].as_ptr());
    let kc = _mm512_set1_ps(job.kc);
    let cf: [__m512; 6] = std::array::from_fn(|k| _mm512_set1_ps(EXP2_POLY[k]));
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
            // e = lw - k d^2 <= 0; 2^e = 2^f 2^n, n = round(e), |f| <= 0.5.
            let e = _mm512_fnmadd_ps(_mm512_mul_ps(d, d), kc, _mm512_set1_ps(t.lw));
            let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(e);
            let f = _mm512_sub_ps(e, n);
            let mut p = cf[5];
            for k in (0..5).rev() {
                p = _mm512_fmadd_ps(p, f, cf[k]);
            }
            let wt = _mm512_scalef_ps(p, n);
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

//! AVX-512F row kernel of the exact bilateral: 16 pixels a vector, the taps in the inner loop
//! with the sums in registers. The range weight is a gather from the table
//! (`vgatherdps`) times the spatial weight, or `2^-(k D^2 + e)` by `vrndscaleps`, the
//! polynomial [`EXP2_POLY`] and `vscalefps` (see [`super::exact`]).

use std::arch::x86_64::*;

use super::exact::{EXP2_POLY, Job, Range, row_portable};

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
        match (job.planes.len(), job.nd, job.range) {
            (3, 3, Range::Lut(l)) => row_n::<3, 3, true>(job, y, out, l, 0.0),
            (4, 3, Range::Lut(l)) => row_n::<4, 3, true>(job, y, out, l, 0.0),
            (_, _, Range::Lut(l)) => row_n::<1, 1, true>(job, y, out, l, 0.0),
            (3, 3, &Range::Exp(k)) => row_n::<3, 3, false>(job, y, out, &[], k),
            (4, 3, &Range::Exp(k)) => row_n::<4, 3, false>(job, y, out, &[], k),
            (_, _, &Range::Exp(k)) => row_n::<1, 1, false>(job, y, out, &[], k),
        }
    }
}

/// `NC` planes, the first `ND` defining the distance; `LUT` selects the table (`lut`, at least
/// one entry) over the exponential (`kc`).
#[target_feature(enable = "avx512f")]
unsafe fn row_n<const NC: usize, const ND: usize, const LUT: bool>(
    job: &Job<'_>,
    y: usize,
    out: &mut [f32],
    lut: &[f32],
    kc: f32,
) {
    let (w, pw, r) = (job.w, job.pw, job.r);
    let centre = r * pw + r;
    let base = y * pw;
    // Every read is at `base + x0 + ofs + k`, `x0 + 16 <= w`, `ofs <= 2 r pw + 2 r`, `k < 16`:
    // below `(y + 2 r + 1) pw`, within the `(h + 2 r) pw` samples of each plane as `y < h`.
    let need = (y + 2 * r + 1) * pw;
    assert!(job.planes[..NC].iter().all(|p| p.len() >= need));
    assert!(out.len() >= w * NC && w >= 16 && (!LUT || !lut.is_empty()));
    let ptr: [*const f32; NC] = std::array::from_fn(|c| job.planes[c].as_ptr());
    let last = _mm512_set1_epi32(lut.len().saturating_sub(1) as i32);
    let kc = _mm512_set1_ps(kc);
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
            let wt = if LUT {
                let i = _mm512_min_epi32(_mm512_cvttps_epi32(d), last);
                // SAFETY: `0 <= i <= lut.len() - 1` (distances are non-negative; NaN converts
                // to `i32::MIN`, which `min` keeps, so NaN cannot reach here: planes of bytes).
                let g = unsafe { _mm512_i32gather_ps::<4>(i, lut.as_ptr()) };
                _mm512_mul_ps(g, _mm512_set1_ps(t.ws))
            } else {
                let e = _mm512_fmadd_ps(_mm512_mul_ps(d, d), kc, _mm512_set1_ps(t.e));
                let n =
                    _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(e);
                let f = _mm512_sub_ps(n, e);
                let mut p = cf[5];
                for k in (0..5).rev() {
                    p = _mm512_fmadd_ps(p, f, cf[k]);
                }
                _mm512_scalef_ps(p, _mm512_sub_ps(_mm512_setzero_ps(), n))
            };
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

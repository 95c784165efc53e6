//! Semi-global matching (Hirschmuller 2008) on the quantised cost volume.
//!
//! For every path direction `r` the cost along the path is
//! `L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d-1) + P1, L_r(p-r, d+1) + P1,
//! min_k L_r(p-r, k) + P2) - min_k L_r(p-r, k)`, and `S(p, d) = sum_r L_r(p, d)`.
//! `P2` adapts to the left-image intensity step along the path:
//! `P2(p, r) = max(P1, P2' tau / (tau + |I(p) - I(p-r)|))` (gray levels; `tau = 0` disables it).
//! Paths start at the image border with `L_r = C`. 4 paths: left/right/up/down; 8 paths add the
//! diagonals. `L_r <= C_max + P2`, so with `P2 <= 4 * COST_ONE` the sum of 8 paths fits `u16`.

use super::cost::CostVolume;
use crate::kernels::cpu::{self, Isa};
use crate::kernels::{KernelError, Stop};

/// SGM settings in quantised cost units.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SgmSettings {
    pub p1: u16,
    pub p2: u16,
    pub tau: f32,
    pub paths: usize,
}

#[inline(always)]
fn penalty2(s: &SgmSettings, a: u8, b: u8) -> u16 {
    if s.tau <= 0.0 {
        return s.p2;
    }
    let p = f32::from(s.p2) * s.tau / (s.tau + f32::from(a.abs_diff(b)));
    (p as u16).max(s.p1)
}

/// Path start: `L = C`. Adds into `acc`, returns `min L`.
#[inline(always)]
fn start(c: &[u16], out: &mut [u16], acc: &mut [u16]) -> u16 {
    let mut m = u16::MAX;
    for ((o, a), &v) in out.iter_mut().zip(acc.iter_mut()).zip(c) {
        *o = v;
        *a += v;
        m = m.min(v);
    }
    m
}

/// One recurrence step along a path (see module docs). Adds into `acc`, returns `min L`.
#[inline(always)]
fn step(
    c: &[u16],
    prev: &[u16],
    pmin: u16,
    p1: u16,
    p2: u16,
    out: &mut [u16],
    acc: &mut [u16],
) -> u16 {
    let n = c.len();
    let big = pmin + p2;
    if n == 1 {
        let v = c[0] + prev[0].min(big) - pmin;
        out[0] = v;
        acc[0] += v;
        return v;
    }
    let mut m;
    {
        let v = c[0] + prev[0].min(prev[1] + p1).min(big) - pmin;
        out[0] = v;
        acc[0] += v;
        m = v;
    }
    {
        let (pm, p0, pp) = (&prev[..n - 2], &prev[1..n - 1], &prev[2..]);
        let it = out[1..n - 1]
            .iter_mut()
            .zip(acc[1..n - 1].iter_mut())
            .zip(&c[1..n - 1])
            .zip(pm.iter().zip(p0).zip(pp));
        for (((o, a), &cv), ((&l, &z), &r)) in it {
            let v = cv + z.min(l + p1).min(r + p1).min(big) - pmin;
            *o = v;
            *a += v;
            m = m.min(v);
        }
    }
    {
        let v = c[n - 1] + prev[n - 1].min(prev[n - 2] + p1).min(big) - pmin;
        out[n - 1] = v;
        acc[n - 1] += v;
        m = m.min(v);
    }
    m
}

/// Aggregated cost `S` (same layout as the volume). `guide` is the left gray image.
///
/// Two independent sweeps run in parallel, each over all rows in order without any
/// synchronisation: top-down (paths from above and from the left) and bottom-up (paths from below
/// and from the right); their sums are added at the end.
#[cfg(test)]
pub(crate) fn sgm(
    vol: &CostVolume,
    guide: &[u8],
    s: &SgmSettings,
    stop: Stop<'_>,
) -> Result<Vec<u16>, KernelError> {
    sgm_with(vol, guide, s, cpu::isa(), stop)
}

/// [`sgm`] with the sweeps of tier `isa` (capped at the CPU's): the tests compare every tier.
#[cfg(test)]
pub(crate) fn sgm_with(
    vol: &CostVolume,
    guide: &[u8],
    s: &SgmSettings,
    isa: Isa,
    stop: Stop<'_>,
) -> Result<Vec<u16>, KernelError> {
    use rayon::prelude::*;
    let (mut a, b) = sgm_parts(vol, guide, s, isa, stop)?;
    a.par_chunks_mut(1 << 16)
        .zip(b.par_chunks(1 << 16))
        .for_each(|(a, b)| {
            for (a, &b) in a.iter_mut().zip(b) {
                *a += b;
            }
        });
    Ok(a)
}

/// The two sweeps' sums of [`sgm_with`] (top-down paths, bottom-up paths), not yet added: the
/// service adds them row by row inside the winner-takes-all (`refine::wta_sum`).
pub(crate) fn sgm_parts(
    vol: &CostVolume,
    guide: &[u8],
    s: &SgmSettings,
    isa: Isa,
    stop: Stop<'_>,
) -> Result<(Vec<u16>, Vec<u16>), KernelError> {
    let isa = isa.min(cpu::isa());
    let run = |down: bool| match isa {
        // SAFETY: `isa` is at most the detected tier, which has every feature of its sweep.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { x86::avx512::sweep(vol, guide, s, down, stop) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::avx2::sweep(vol, guide, s, down, stop) },
        _ => sweep(vol, guide, s, down, stop),
    };
    let (a, b) = rayon::join(|| run(true), || run(false));
    Ok((a?, b?))
}

/// [`sgm`] with the portable sweeps only (the reference the AVX2 sweeps are tested against).
#[cfg(test)]
pub(crate) fn sgm_portable(
    vol: &CostVolume,
    guide: &[u8],
    s: &SgmSettings,
) -> Result<Vec<u16>, KernelError> {
    let mut a = sweep(vol, guide, s, true, Stop::never())?;
    let b = sweep(vol, guide, s, false, Stop::never())?;
    a.iter_mut().zip(&b).for_each(|(a, &b)| *a += b);
    Ok(a)
}

/// `P2` of every gray-level step `0..=255` ([`penalty2`] as a table).
fn penalty2_table(s: &SgmSettings) -> [u16; 256] {
    std::array::from_fn(|d| penalty2(s, d as u8, 0))
}

/// SIMD sweeps: the same recurrence as [`sweep`], `LANES` disparities per vector (16 per
/// `__m256i` with AVX2, 32 per `__m512i` with AVX-512 BW), written once by [`simd_sweep`] over
/// each tier's vector operations.
///
/// Each row's costs are read in place when the label count is a multiple of `LANES`, otherwise
/// copied into a buffer padded to one; padding lanes of every `L` vector are forced to `0xffff`,
/// so they never win a minimum and their `d +- 1` neighbours see `+inf` through saturating adds
/// (exactly the scalar boundary rule). The four paths of a sweep (three from the previous row, one
/// along the row) are done in one pass over the row, in the direction of the row path.
#[cfg(target_arch = "x86_64")]
mod x86 {
    /// Writes `start`, `step` and `sweep` for one vector tier. The module it expands in provides
    /// `V` (the vector type), `LANES` (u16 lanes of `V`) and the operations `load`, `store`,
    /// `splat`, `adds` (saturating), `add`, `sub`, `or`, `min` (all u16 lane-wise),
    /// `shift_up(v, lo)` (lane `i` takes `v[i - 1]`, lane 0 takes the last lane of `lo`),
    /// `shift_down(v, hi)` (lane `i` takes `v[i + 1]`, the last lane takes `hi[0]`) and `hmin`.
    macro_rules! simd_sweep {
        ($features:literal) => {
            use crate::kernels::stereo::cost::CostVolume;
            use crate::kernels::stereo::sgm::{SgmSettings, penalty2_table};
            use crate::kernels::{KernelError, Stop};

            /// Path start `L = C` over `nv` vectors; adds into `acc` (stores into it when
            /// `FIRST`: the pixel's first path of the sweep), returns `min L`.
            #[inline(always)]
            unsafe fn start<const FIRST: bool>(
                c: *const u16,
                pad: *const u16,
                nv: usize,
                out: *mut u16,
                acc: *mut u16,
            ) -> u16 {
                unsafe {
                    let mut vmin = splat(u16::MAX);
                    for j in 0..nv {
                        let o = j * LANES;
                        let v = or(load(c.add(o)), load(pad.add(o)));
                        store(out.add(o), v);
                        store(acc.add(o), if FIRST { v } else { add(load(acc.add(o)), v) });
                        vmin = min(vmin, v);
                    }
                    hmin(vmin)
                }
            }

            /// One recurrence step (see the module docs of `sgm`); adds into `acc` (stores
            /// into it when `FIRST`), returns `min L`.
            #[allow(clippy::too_many_arguments)]
            #[inline(always)]
            unsafe fn step<const FIRST: bool>(
                c: *const u16,
                prev: *const u16,
                pmin: u16,
                p1: V,
                p2: u16,
                pad: *const u16,
                nv: usize,
                out: *mut u16,
                acc: *mut u16,
            ) -> u16 {
                unsafe {
                    let ones = splat(u16::MAX);
                    let big = splat(pmin + p2);
                    let vpmin = splat(pmin);
                    let mut vmin = ones;
                    let mut below = ones;
                    let mut cur = load(prev);
                    for j in 0..nv {
                        let o = j * LANES;
                        let next = if j + 1 < nv {
                            load(prev.add(o + LANES))
                        } else {
                            ones
                        };
                        let dm = adds(shift_up(cur, below), p1);
                        let dp = adds(shift_down(cur, next), p1);
                        let m = min(min(cur, dm), min(dp, big));
                        let v = or(sub(add(load(c.add(o)), m), vpmin), load(pad.add(o)));
                        store(out.add(o), v);
                        store(acc.add(o), if FIRST { v } else { add(load(acc.add(o)), v) });
                        vmin = min(vmin, v);
                        below = cur;
                        cur = next;
                    }
                    hmin(vmin)
                }
            }

            /// This tier's version of `super::sweep` (same arguments, same result).
            ///
            /// # Safety
            /// The CPU must support this tier's features.
            #[target_feature(enable = $features)]
            pub(crate) unsafe fn sweep(
                vol: &CostVolume,
                guide: &[u8],
                s: &SgmSettings,
                downward: bool,
                stop: Stop<'_>,
            ) -> Result<Vec<u16>, KernelError> {
                let (w, h, nd) = (vol.width, vol.height, vol.ndisp);
                let c = &vol.data;
                let nv = nd.div_ceil(LANES);
                let ndp = nv * LANES;
                // Whole vectors: read the volume and accumulate into the sum in place.
                let dense = ndp == nd;
                let lut = penalty2_table(s);
                let mut pad = vec![0u16; ndp];
                pad[nd..].fill(u16::MAX);
                // Written once per entry through `sump` (the first path of each pixel stores, the
                // others add; without whole vectors, each row is copied from `acc`); its length
                // is set at the end.
                let mut sum: Vec<u16> = Vec::with_capacity(w * h * nd);
                let sump = sum.as_mut_ptr();
                let dxs: &[isize] = if s.paths == 8 { &[-1, 0, 1] } else { &[0] };
                let nr = dxs.len();
                let mut prev = vec![u16::MAX; w * nr * ndp];
                let mut prev_min = vec![0u16; w * nr];
                let mut cur = vec![u16::MAX; w * nr * ndp];
                let mut cur_min = vec![0u16; w * nr];
                let mut crow = if dense {
                    Vec::new()
                } else {
                    vec![0u16; w * ndp]
                };
                let mut acc = if dense {
                    Vec::new()
                } else {
                    vec![0u16; w * ndp]
                };
                let mut hp = vec![u16::MAX; ndp];
                let mut hc = vec![u16::MAX; ndp];
                // SAFETY: the features are enabled on this function.
                let p1 = unsafe { splat(s.p1) };
                let pad = pad.as_ptr();
                for i in 0..h {
                    stop.check()?;
                    let y = if downward { i } else { h - 1 - i };
                    let py = if downward { y.wrapping_sub(1) } else { y + 1 };
                    let row = y * w * nd..(y + 1) * w * nd;
                    let (cbase, abase) = if dense {
                        // SAFETY: `row` is inside the capacity of `sum`.
                        (c[row.clone()].as_ptr(), unsafe { sump.add(row.start) })
                    } else {
                        for (dst, src) in crow
                            .chunks_exact_mut(ndp)
                            .zip(c[row.clone()].chunks_exact(nd))
                        {
                            dst[..nd].copy_from_slice(src);
                        }
                        (crow.as_ptr(), acc.as_mut_ptr())
                    };
                    let g = &guide[y * w..(y + 1) * w];
                    let gp = if i == 0 {
                        g
                    } else {
                        &guide[py * w..(py + 1) * w]
                    };
                    let mut hmin_prev = 0u16;
                    let mut last = 0usize;
                    for t in 0..w {
                        let x = if downward { t } else { w - 1 - t };
                        // SAFETY: `x < w`; the row bases hold `w` blocks of `ndp` labels (the
                        // volume's and the sum's rows when `ndp == nd`), the path buffers `w * nr`
                        // blocks; `px` is checked inside `0..w`; the features are enabled here.
                        unsafe {
                            let cp = cbase.add(x * ndp);
                            let a = abase.add(x * ndp);
                            for (ri, &dx) in dxs.iter().enumerate() {
                                let px = x as isize + dx;
                                let k = x * nr + ri;
                                let o = cur.as_mut_ptr().add(k * ndp);
                                let first = ri == 0;
                                cur_min[k] = if i == 0 || px < 0 || px >= w as isize {
                                    if first {
                                        start::<true>(cp, pad, nv, o, a)
                                    } else {
                                        start::<false>(cp, pad, nv, o, a)
                                    }
                                } else {
                                    let px = px as usize;
                                    let q = px * nr + ri;
                                    let p2 = lut[usize::from(g[x].abs_diff(gp[px]))];
                                    let pv = prev.as_ptr().add(q * ndp);
                                    let pm = prev_min[q];
                                    if first {
                                        step::<true>(cp, pv, pm, p1, p2, pad, nv, o, a)
                                    } else {
                                        step::<false>(cp, pv, pm, p1, p2, pad, nv, o, a)
                                    }
                                };
                            }
                            hmin_prev = if t == 0 {
                                start::<false>(cp, pad, nv, hc.as_mut_ptr(), a)
                            } else {
                                let p2 = lut[usize::from(g[x].abs_diff(g[last]))];
                                step::<false>(
                                    cp,
                                    hp.as_ptr(),
                                    hmin_prev,
                                    p1,
                                    p2,
                                    pad,
                                    nv,
                                    hc.as_mut_ptr(),
                                    a,
                                )
                            };
                        }
                        std::mem::swap(&mut hp, &mut hc);
                        last = x;
                    }
                    if !dense {
                        for (x, src) in acc.chunks_exact(ndp).enumerate() {
                            // SAFETY: pixel `x`'s `nd` labels of row `y` are inside the capacity
                            // of `sum`; `src` holds at least `nd`.
                            unsafe {
                                std::ptr::copy_nonoverlapping(
                                    src.as_ptr(),
                                    sump.add(row.start + x * nd),
                                    nd,
                                )
                            };
                        }
                    }
                    std::mem::swap(&mut prev, &mut cur);
                    std::mem::swap(&mut prev_min, &mut cur_min);
                }
                // SAFETY: every row of every pixel was written above.
                unsafe { sum.set_len(w * h * nd) };
                Ok(sum)
            }
        };
    }

    /// Lane-wise operations `name(a, b)` of the module's vector type `V`, one intrinsic each.
    macro_rules! lanewise {
        ($($name:ident = $intrinsic:ident),*) => {
            $(
                #[inline(always)]
                unsafe fn $name(a: V, b: V) -> V {
                    unsafe { $intrinsic(a, b) }
                }
            )*
        };
    }

    /// AVX2: 16 labels per `__m256i`.
    pub(super) mod avx2 {
        use std::arch::x86_64::*;

        type V = __m256i;
        const LANES: usize = 16;

        // SAFETY (every operation of this module): only called from `sweep`, compiled with AVX2,
        // which the caller detected; pointers stay inside buffers of whole vectors (see `sweep`).
        #[inline(always)]
        unsafe fn load(p: *const u16) -> V {
            unsafe { _mm256_loadu_si256(p.cast()) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut u16, v: V) {
            unsafe { _mm256_storeu_si256(p.cast(), v) }
        }
        #[inline(always)]
        unsafe fn splat(x: u16) -> V {
            unsafe { _mm256_set1_epi16(x as i16) }
        }
        lanewise!(
            adds = _mm256_adds_epu16,
            add = _mm256_add_epi16,
            sub = _mm256_sub_epi16,
            or = _mm256_or_si256,
            min = _mm256_min_epu16
        );
        #[inline(always)]
        unsafe fn shift_up(v: V, lo: V) -> V {
            unsafe {
                let t = _mm256_permute2x128_si256(v, lo, 0x03);
                _mm256_alignr_epi8(v, t, 14)
            }
        }
        #[inline(always)]
        unsafe fn shift_down(v: V, hi: V) -> V {
            unsafe {
                let t = _mm256_permute2x128_si256(v, hi, 0x21);
                _mm256_alignr_epi8(t, v, 2)
            }
        }
        #[inline(always)]
        unsafe fn hmin(v: V) -> u16 {
            unsafe {
                let m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
                (_mm_cvtsi128_si32(_mm_minpos_epu16(m)) & 0xffff) as u16
            }
        }

        simd_sweep!("avx2");
    }

    /// AVX-512 BW: 32 labels per `__m512i`; the one-label shifts across vectors are two-source
    /// word permutes.
    pub(super) mod avx512 {
        use std::arch::x86_64::*;

        type V = __m512i;
        const LANES: usize = 32;

        // SAFETY (every operation of this module): only called from `sweep`, compiled with
        // AVX-512 F/BW, which the caller detected; pointers stay inside buffers of whole vectors.
        #[inline(always)]
        unsafe fn load(p: *const u16) -> V {
            unsafe { _mm512_loadu_si512(p.cast()) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut u16, v: V) {
            unsafe { _mm512_storeu_si512(p.cast(), v) }
        }
        #[inline(always)]
        unsafe fn splat(x: u16) -> V {
            unsafe { _mm512_set1_epi16(x as i16) }
        }
        lanewise!(
            adds = _mm512_adds_epu16,
            add = _mm512_add_epi16,
            sub = _mm512_sub_epi16,
            or = _mm512_or_si512,
            min = _mm512_min_epu16
        );
        /// Word indices of `permutex2var(lo, idx, v)` (`0..32` pick `lo`, `32..64` pick `v`):
        /// lane 0 takes `lo[31]`, lane `i` takes `v[i - 1]`.
        #[inline(always)]
        unsafe fn shift_up(v: V, lo: V) -> V {
            const IDX: [u16; 32] = {
                let mut a = [0u16; 32];
                let mut i = 0;
                while i < 32 {
                    a[i] = if i == 0 { 31 } else { 31 + i as u16 };
                    i += 1;
                }
                a
            };
            unsafe { _mm512_permutex2var_epi16(lo, load(IDX.as_ptr()), v) }
        }
        /// `permutex2var(v, idx, hi)`: lane `i < 31` takes `v[i + 1]`, lane 31 takes `hi[0]`.
        #[inline(always)]
        unsafe fn shift_down(v: V, hi: V) -> V {
            const IDX: [u16; 32] = {
                let mut a = [0u16; 32];
                let mut i = 0;
                while i < 32 {
                    a[i] = i as u16 + 1;
                    i += 1;
                }
                a
            };
            unsafe { _mm512_permutex2var_epi16(v, load(IDX.as_ptr()), hi) }
        }
        #[inline(always)]
        unsafe fn hmin(v: V) -> u16 {
            unsafe {
                let m =
                    _mm256_min_epu16(_mm512_castsi512_si256(v), _mm512_extracti64x4_epi64(v, 1));
                let m = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
                (_mm_cvtsi128_si32(_mm_minpos_epu16(m)) & 0xffff) as u16
            }
        }

        simd_sweep!("avx512f,avx512bw");
    }
}

/// One sweep: `downward` runs rows top to bottom with the paths coming from the row above
/// (`dx = -1, 0, 1`, or only `0` with 4 paths) and the left-to-right path; otherwise bottom to top
/// with the paths from the row below and the right-to-left path.
fn sweep(
    vol: &CostVolume,
    guide: &[u8],
    s: &SgmSettings,
    downward: bool,
    stop: Stop<'_>,
) -> Result<Vec<u16>, KernelError> {
    let (w, h, nd) = (vol.width, vol.height, vol.ndisp);
    let c = &vol.data;
    let mut sum = vec![0u16; w * h * nd];
    let dxs: &[isize] = if s.paths == 8 { &[-1, 0, 1] } else { &[0] };
    let nr = dxs.len();
    let mut prev = vec![0u16; w * nr * nd];
    let mut prev_min = vec![0u16; w * nr];
    let mut cur = vec![0u16; w * nr * nd];
    let mut cur_min = vec![0u16; w * nr];
    let mut hp = vec![0u16; nd];
    let mut hc = vec![0u16; nd];
    for i in 0..h {
        stop.check()?;
        let y = if downward { i } else { h - 1 - i };
        let py = if downward { y.wrapping_sub(1) } else { y + 1 };
        let crow = &c[y * w * nd..(y + 1) * w * nd];
        let acc = &mut sum[y * w * nd..(y + 1) * w * nd];
        let g = &guide[y * w..(y + 1) * w];
        Isa::Avx2.run(
            #[inline(always)]
            || {
                for x in 0..w {
                    let cp = &crow[x * nd..(x + 1) * nd];
                    let a = &mut acc[x * nd..(x + 1) * nd];
                    for (ri, &dx) in dxs.iter().enumerate() {
                        let px = x as isize + dx;
                        let out = &mut cur[(x * nr + ri) * nd..(x * nr + ri + 1) * nd];
                        if i == 0 || px < 0 || px >= w as isize {
                            cur_min[x * nr + ri] = start(cp, out, a);
                        } else {
                            let px = px as usize;
                            let p2 = penalty2(s, g[x], guide[py * w + px]);
                            let pv = &prev[(px * nr + ri) * nd..(px * nr + ri + 1) * nd];
                            cur_min[x * nr + ri] =
                                step(cp, pv, prev_min[px * nr + ri], s.p1, p2, out, a);
                        }
                    }
                }
                // Horizontal path of this row.
                let xs: Box<dyn Iterator<Item = usize>> = if downward {
                    Box::new(0..w)
                } else {
                    Box::new((0..w).rev())
                };
                let mut m = 0u16;
                let mut last = usize::MAX;
                for x in xs {
                    let cp = &crow[x * nd..(x + 1) * nd];
                    let a = &mut acc[x * nd..(x + 1) * nd];
                    m = if last == usize::MAX {
                        start(cp, &mut hp, a)
                    } else {
                        let p2 = penalty2(s, g[x], g[last]);
                        let v = step(cp, &hp, m, s.p1, p2, &mut hc, a);
                        std::mem::swap(&mut hp, &mut hc);
                        v
                    };
                    last = x;
                }
            },
        );
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
    Ok(sum)
}

/// Slow reference: each path run separately over the whole image in `i64`, then summed.
#[cfg(test)]
pub(crate) fn sgm_reference(vol: &CostVolume, guide: &[u8], s: &SgmSettings) -> Vec<u16> {
    let (w, h, nd) = (vol.width as isize, vol.height as isize, vol.ndisp);
    let dirs: Vec<(isize, isize)> = if s.paths == 8 {
        vec![
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (-1, 1),
            (1, -1),
            (-1, -1),
        ]
    } else {
        vec![(1, 0), (-1, 0), (0, 1), (0, -1)]
    };
    let mut total = vec![0i64; vol.data.len()];
    for (dx, dy) in dirs {
        let mut l = vec![0i64; vol.data.len()];
        // Visit in an order where p - r is done before p.
        let ys: Vec<isize> = if dy >= 0 {
            (0..h).collect()
        } else {
            (0..h).rev().collect()
        };
        let xs: Vec<isize> = if dx >= 0 {
            (0..w).collect()
        } else {
            (0..w).rev().collect()
        };
        for &y in &ys {
            for &x in &xs {
                let p = ((y * w + x) as usize) * nd;
                let (qx, qy) = (x - dx, y - dy);
                if qx < 0 || qy < 0 || qx >= w || qy >= h {
                    for k in 0..nd {
                        l[p + k] = i64::from(vol.data[p + k]);
                    }
                    continue;
                }
                let q = ((qy * w + qx) as usize) * nd;
                let p2 = i64::from(penalty2(
                    s,
                    guide[(y * w + x) as usize],
                    guide[(qy * w + qx) as usize],
                ));
                let p1 = i64::from(s.p1);
                let mn = (0..nd).map(|k| l[q + k]).min().unwrap();
                for k in 0..nd {
                    let mut best = l[q + k];
                    if k > 0 {
                        best = best.min(l[q + k - 1] + p1);
                    }
                    if k + 1 < nd {
                        best = best.min(l[q + k + 1] + p1);
                    }
                    best = best.min(mn + p2);
                    l[p + k] = i64::from(vol.data[p + k]) + best - mn;
                }
            }
        }
        for (t, v) in total.iter_mut().zip(&l) {
            *t += v;
        }
    }
    total.into_iter().map(|v| v as u16).collect()
}

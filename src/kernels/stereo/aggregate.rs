//! Cost filtering before the optimiser: box, separable bilateral-weighted, and cross-based
//! (ADCensus-style) support regions.
//!
//! All filters average the cost over a support region and write the mean back into the `u16`
//! volume (rounded), so the cost range is unchanged. Two-pass filters are "mean of means": the
//! horizontal pass averages along each row segment, the vertical pass averages those row means.

use rayon::prelude::*;

use super::cost::CostVolume;
use crate::kernels::cpu::Isa;
use crate::kernels::disjoint::DisjointPtr;
use crate::kernels::{KernelError, Stop};

/// Arms of the cross-shaped support region of every pixel (lengths in pixels, not counting the
/// pixel itself): the region of `p` spans `[x - left, x + right]` horizontally and
/// `[y - up, y + down]` vertically, always inside the image.
pub(crate) struct Arms {
    pub left: Vec<u16>,
    pub right: Vec<u16>,
    pub up: Vec<u16>,
    pub down: Vec<u16>,
}

/// Settings of the cross-based support (Mei et al. 2011): an arm from `p` grows to `q` while the
/// colour difference (max over channels, gray levels) `D(p, q) < tau1`, the step difference
/// `D(q, q - step) < tau1`, the length `< l1`, and `D(p, q) < tau2` once the length exceeds `l2`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct CrossSettings {
    pub l1: usize,
    pub l2: usize,
    pub tau1: u8,
    pub tau2: u8,
}

#[cfg(test)]
#[inline]
fn cdiff(img: &[[u8; 3]], a: usize, b: usize) -> u8 {
    let (pa, pb) = (img[a], img[b]);
    pa[0]
        .abs_diff(pb[0])
        .max(pa[1].abs_diff(pb[1]))
        .max(pa[2].abs_diff(pb[2]))
}

/// Slow reference: arm length from pixel index `p` stepping by `step` indices, at most `max`
/// steps (the rule of [`CrossSettings`], one pixel at a time).
#[cfg(test)]
pub(crate) fn arm_reference(
    img: &[[u8; 3]],
    p: usize,
    step: isize,
    max: usize,
    s: &CrossSettings,
) -> u16 {
    let mut len = 0usize;
    let mut prev = p;
    while len < max && len + 1 < s.l1 {
        let q = (p as isize + step * (len as isize + 1)) as usize;
        let dpq = cdiff(img, p, q);
        if dpq >= s.tau1 || cdiff(img, q, prev) >= s.tau1 || (len + 1 > s.l2 && dpq >= s.tau2) {
            break;
        }
        len += 1;
        prev = q;
    }
    len as u16
}

/// Planar 8-bit image: `planes[c][y * w + x]`, 1 or 3 planes.
struct Planes<'a> {
    planes: Vec<&'a [u8]>,
    w: usize,
    h: usize,
}

/// Up (`up = true`) or down arms of every pixel of row `y`, grown one row at a time for the whole
/// row with branch-free byte arithmetic (`alive` is an all-ones/zero byte mask and `out` counts
/// the steps taken while alive, which is the arm length since a dead arm never revives); same
/// rule as [`arm_reference`].
#[inline(always)]
fn vertical_arms_row(img: &Planes<'_>, y: usize, up: bool, s: &CrossSettings, out: &mut [u8]) {
    let (w, h) = (img.w, img.h);
    out.fill(0);
    let mut alive = vec![0xffu8; w];
    let mut dpq = vec![0u8; w];
    let mut dqr = vec![0u8; w];
    let max = if up { y } else { h - 1 - y };
    let mut py = y;
    for len in 1..s.l1.min(max + 1) {
        let yy = if up { y - len } else { y + len };
        dpq.fill(0);
        dqr.fill(0);
        for plane in &img.planes {
            let centre = &plane[y * w..(y + 1) * w];
            let row = &plane[yy * w..(yy + 1) * w];
            let prev = &plane[py * w..(py + 1) * w];
            for ((((a, b), &p), &q), &r) in dpq
                .iter_mut()
                .zip(dqr.iter_mut())
                .zip(centre)
                .zip(row)
                .zip(prev)
            {
                *a = (*a).max(p.abs_diff(q));
                *b = (*b).max(q.abs_diff(r));
            }
        }
        let t_pq = if len > s.l2 {
            s.tau1.min(s.tau2)
        } else {
            s.tau1
        };
        let mut any = 0u8;
        for (((al, o), &a), &b) in alive.iter_mut().zip(out.iter_mut()).zip(&dpq).zip(&dqr) {
            let ok = if a < t_pq && b < s.tau1 { 0xffu8 } else { 0 };
            *al &= ok;
            *o += *al & 1;
            any |= *al;
        }
        if any == 0 {
            break;
        }
        py = yy;
    }
}

/// Up and down arms of every pixel (`up`, `down`, row-major `w x h`), rows in parallel.
fn vertical_arms(img: &Planes<'_>, s: &CrossSettings, up: &mut [u16], down: &mut [u16]) {
    let w = img.w;
    up.par_chunks_mut(w)
        .zip(down.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (u, d))| {
            let mut buf = vec![0u8; w];
            Isa::Avx512.run(
                #[inline(always)]
                || {
                    vertical_arms_row(img, y, true, s, &mut buf);
                    u.iter_mut().zip(&buf).for_each(|(o, &v)| *o = u16::from(v));
                    vertical_arms_row(img, y, false, s, &mut buf);
                    d.iter_mut().zip(&buf).for_each(|(o, &v)| *o = u16::from(v));
                },
            );
        });
}

/// Transpose of a row-major `w x h` array (result `h x w`), in square tiles.
fn transpose<T: Copy + Default + Send + Sync>(src: &[T], w: usize, h: usize) -> Vec<T> {
    const B: usize = 32;
    let mut out = vec![T::default(); w * h];
    out.par_chunks_mut(h * B)
        .enumerate()
        .for_each(|(bx, tile)| {
            // Output rows x in [bx B, bx B + B) are input columns.
            let x0 = bx * B;
            let xs = B.min(w - x0);
            for y0 in (0..h).step_by(B) {
                for y in y0..(y0 + B).min(h) {
                    let row = &src[y * w + x0..y * w + x0 + xs];
                    for (j, &v) in row.iter().enumerate() {
                        tile[j * h + y] = v;
                    }
                }
            }
        });
    out
}

/// Cross arms on image `img` (`c` interleaved channels; colour difference = max over the first
/// three channels). Vertical arms are grown row-parallel; horizontal arms are the vertical arms
/// of the transposed image.
pub(crate) fn cross_arms(img: &[u8], w: usize, h: usize, c: usize, s: &CrossSettings) -> Arms {
    let n = w * h;
    let nc = c.min(3);
    let planar: Vec<Vec<u8>> = (0..nc)
        .map(|k| img.iter().skip(k).step_by(c).copied().collect())
        .collect();
    let mut a = Arms {
        left: vec![0; n],
        right: vec![0; n],
        up: vec![0; n],
        down: vec![0; n],
    };
    let p = Planes {
        planes: planar.iter().map(Vec::as_slice).collect(),
        w,
        h,
    };
    vertical_arms(&p, s, &mut a.up, &mut a.down);
    let tplanes: Vec<Vec<u8>> = planar.iter().map(|pl| transpose(pl, w, h)).collect();
    let tp = Planes {
        planes: tplanes.iter().map(Vec::as_slice).collect(),
        w: h,
        h: w,
    };
    let (mut tl, mut tr) = (vec![0u16; n], vec![0u16; n]);
    vertical_arms(&tp, s, &mut tl, &mut tr);
    a.left = transpose(&tl, h, w);
    a.right = transpose(&tr, h, w);
    a
}

/// Fixed square arms of radius `r`, clipped at the borders (a box filter).
pub(crate) fn box_arms(w: usize, h: usize, r: usize) -> Arms {
    let n = w * h;
    let mut a = Arms {
        left: vec![0; n],
        right: vec![0; n],
        up: vec![0; n],
        down: vec![0; n],
    };
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            a.left[p] = r.min(x) as u16;
            a.right[p] = r.min(w - 1 - x) as u16;
            a.up[p] = r.min(y) as u16;
            a.down[p] = r.min(h - 1 - y) as u16;
        }
    }
    a
}

/// `o[k] = round((hi[k] - lo[k]) inv)`: the means of window sums of `u16` costs (`< 2^31`),
/// written so it vectorises (signed conversions, which equal the unsigned ones in this range).
#[inline(always)]
fn mean_into(o: &mut [u16], hi: &[u32], lo: &[u32], inv: f32) {
    for ((o, &a), &b) in o.iter_mut().zip(hi).zip(lo) {
        let m = (a.wrapping_sub(b) as i32) as f32 * inv + 0.5;
        // SAFETY: `m` is finite and in `[0.5, 65536)`: a mean of `u16` values plus one half.
        *o = unsafe { m.to_int_unchecked::<i32>() } as u16;
    }
}

/// Horizontal pass: `C(x) <- mean of C over [x - left, x + right]` on every row, per disparity.
pub(crate) fn horizontal_mean(
    vol: &mut CostVolume,
    arms: &Arms,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    horizontal_means(vol, arms, 1, stop)
}

/// `passes` [`horizontal_mean`]s in a row, all of them on one row before the next (the row stays
/// in cache).
fn horizontal_means(
    vol: &mut CostVolume,
    arms: &Arms,
    passes: usize,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let (w, nd) = (vol.width, vol.ndisp);
    vol.data
        .par_chunks_mut(w * nd)
        .enumerate()
        // One prefix buffer per worker: every entry but the leading zeros is rewritten per row.
        .try_for_each_init(
            || vec![0u32; (w + 1) * nd],
            |pre, (y, row)| {
                stop.check()?;
                let (al, ar) = (
                    &arms.left[y * w..(y + 1) * w],
                    &arms.right[y * w..(y + 1) * w],
                );
                Isa::Avx512.run(
                    #[inline(always)]
                    || {
                        for _ in 0..passes {
                            for x in 0..w {
                                let (a, b) = pre.split_at_mut((x + 1) * nd);
                                let prev = &a[x * nd..];
                                for ((o, &p), &c) in
                                    b[..nd].iter_mut().zip(prev).zip(&row[x * nd..(x + 1) * nd])
                                {
                                    *o = p + u32::from(c);
                                }
                            }
                            for (x, ((o, &l), &r)) in
                                row.chunks_exact_mut(nd).zip(al).zip(ar).enumerate()
                            {
                                let (l, r) = (usize::from(l), usize::from(r));
                                let inv = 1.0 / (l + r + 1) as f32;
                                let hi = &pre[(x + r + 1) * nd..(x + r + 2) * nd];
                                let lo = &pre[(x - l) * nd..(x - l + 1) * nd];
                                mean_into(o, hi, lo, inv);
                            }
                        }
                    },
                );
                Ok(())
            },
        )
}

/// Vertical pass: `C(y) <- mean of C over [y - up, y + down]` in every column, per disparity.
pub(crate) fn vertical_mean(
    vol: &mut CostVolume,
    arms: &Arms,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    vertical_means(vol, arms, 1, stop)
}

/// `passes` [`vertical_mean`]s in a row. Works on strips of columns, each strip's passes done
/// together and in place: the strip's `u32` prefix sums over all rows are complete before its
/// means overwrite it, and no two workers share a column.
fn vertical_means(
    vol: &mut CostVolume,
    arms: &Arms,
    passes: usize,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let (w, h, nd) = (vol.width, vol.height, vol.ndisp);
    // Strip width: the strip's `u32` prefix sums stay within ~256 KiB (L2), 1..=16 columns.
    let strip = (256 * 1024 / ((h + 1) * nd * 4)).clamp(1, 16);
    // Each strip's worker touches only its own columns.
    let base = DisjointPtr::new(&mut vol.data);
    let (up, down) = (&arms.up[..], &arms.down[..]);
    (0..w.div_ceil(strip)).into_par_iter().try_for_each_init(
        // One prefix buffer per worker: every entry but the leading zeros is rewritten per pass.
        || vec![0u32; (h + 1) * strip * nd],
        |pre, si| {
            stop.check()?;
            let x0 = si * strip;
            let sw = strip.min(w - x0);
            let len = sw * nd;
            let base = base.get();
            // Row `y` of the strip: `len` entries from `(y w + x0) nd`, inside the volume
            // (`x0 + sw <= w`, `y < h`).
            let at = |y: usize| (y * w + x0) * nd;
            pre[..len].fill(0);
            Isa::Avx512.run(
                #[inline(always)]
                || {
                    for _ in 0..passes {
                        for y in 0..h {
                            // SAFETY: this worker's strip of row `y` (see `at`); no other worker
                            // touches these columns.
                            let src = unsafe { std::slice::from_raw_parts(base.add(at(y)), len) };
                            let (a, b) = pre.split_at_mut((y + 1) * len);
                            for ((o, &p), &c) in b[..len].iter_mut().zip(&a[y * len..]).zip(src) {
                                *o = p + u32::from(c);
                            }
                        }
                        for y in 0..h {
                            // SAFETY: as above; the prefix sums no longer read the volume.
                            let orow =
                                unsafe { std::slice::from_raw_parts_mut(base.add(at(y)), len) };
                            let p = y * w + x0;
                            let (au, ad) = (&up[p..p + sw], &down[p..p + sw]);
                            for (j, ((o, &u), &d)) in
                                orow.chunks_exact_mut(nd).zip(au).zip(ad).enumerate()
                            {
                                let (u, d) = (usize::from(u), usize::from(d));
                                let inv = 1.0 / (u + d + 1) as f32;
                                let hi = &pre[(y + d + 1) * len + j * nd..][..nd];
                                let lo = &pre[(y - u) * len + j * nd..][..nd];
                                mean_into(o, hi, lo, inv);
                            }
                        }
                    }
                },
            );
            Ok(())
        },
    )
}

/// Cross-based aggregation: `iterations` rounds alternating horizontal-then-vertical and
/// vertical-then-horizontal passes (Mei et al. 2011). Consecutive passes along the same
/// direction (the second round's vertical pass follows the first's, and so on) are done
/// together, each row or column strip staying in cache between them.
pub(crate) fn cross_aggregate(
    vol: &mut CostVolume,
    arms: &Arms,
    iterations: usize,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    // The pass sequence H V V H H V ...: `true` for horizontal.
    let seq: Vec<bool> = (0..iterations)
        .flat_map(|i| {
            if i % 2 == 0 {
                [true, false]
            } else {
                [false, true]
            }
        })
        .collect();
    for run in seq.chunk_by(|a, b| a == b) {
        if run[0] {
            horizontal_means(vol, arms, run.len(), stop)?;
        } else {
            vertical_means(vol, arms, run.len(), stop)?;
        }
    }
    Ok(())
}

/// Separable bilateral-weighted (adaptive support weight) filtering on the left image `guide`
/// (gray): weights `exp(-|I_p - I_q| / gamma_c - |p - q| / gamma_p)` over a `2 r + 1` segment,
/// normalised; applied along rows and then along columns (a separable approximation of the 2-D
/// adaptive-weight window of Yoon and Kweon).
pub(crate) fn bilateral_aggregate(
    vol: &mut CostVolume,
    guide: &[u8],
    r: usize,
    gamma_c: f32,
    gamma_p: f32,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let (w, h, nd) = (vol.width, vol.height, vol.ndisp);
    let wc: Vec<f32> = (0..256).map(|i| (-(i as f32) / gamma_c).exp()).collect();
    let wp: Vec<f32> = (0..=r).map(|i| (-(i as f32) / gamma_p).exp()).collect();
    // Along rows.
    vol.data
        .par_chunks_mut(w * nd)
        .enumerate()
        .try_for_each(|(y, row)| {
            stop.check()?;
            let src = row.to_vec();
            let g = &guide[y * w..(y + 1) * w];
            let mut acc = vec![0f32; nd];
            for x in 0..w {
                acc.iter_mut().for_each(|a| *a = 0.0);
                let mut ws = 0.0;
                for q in x.saturating_sub(r)..(x + r + 1).min(w) {
                    let wt = wc[g[x].abs_diff(g[q]) as usize] * wp[x.abs_diff(q)];
                    ws += wt;
                    for (a, &c) in acc.iter_mut().zip(&src[q * nd..(q + 1) * nd]) {
                        *a += wt * f32::from(c);
                    }
                }
                let inv = 1.0 / ws;
                for (o, &a) in row[x * nd..(x + 1) * nd].iter_mut().zip(&acc) {
                    *o = (a * inv + 0.5) as u16;
                }
            }
            Ok::<(), KernelError>(())
        })?;
    stop.check()?;
    // Along columns: rows of output computed in parallel from a copy.
    let src = vol.data.clone();
    vol.data
        .par_chunks_mut(w * nd)
        .enumerate()
        .try_for_each(|(y, row)| {
            stop.check()?;
            let mut acc = vec![0f32; w * nd];
            let mut ws = vec![0f32; w];
            for q in y.saturating_sub(r)..(y + r + 1).min(h) {
                let wpq = wp[y.abs_diff(q)];
                for x in 0..w {
                    let wt = wc[guide[y * w + x].abs_diff(guide[q * w + x]) as usize] * wpq;
                    ws[x] += wt;
                    let s = &src[(q * w + x) * nd..(q * w + x + 1) * nd];
                    for (a, &c) in acc[x * nd..(x + 1) * nd].iter_mut().zip(s) {
                        *a += wt * f32::from(c);
                    }
                }
            }
            for x in 0..w {
                let inv = 1.0 / ws[x];
                for (o, &a) in row[x * nd..(x + 1) * nd]
                    .iter_mut()
                    .zip(&acc[x * nd..(x + 1) * nd])
                {
                    *o = (a * inv + 0.5) as u16;
                }
            }
            Ok::<(), KernelError>(())
        })
}

//! Matching costs and the cost volume.
//!
//! Every cost is normalised to `[0, 1]` and quantised to `u16` levels `0..=COST_ONE`
//! (`COST_ONE = 1024`), so that SGM penalties given in the same normalised units mean the same for
//! every cost, and the SGM sums of 8 paths fit `u16`.
//!
//! Conventions: images are 8-bit (`round(255 v)` of the `[0, 1]` input); disparity `d` compares
//! left `(x, y)` with right `(x - d, y)`; right columns outside the image are clamped to the
//! border column (the pixels concerned are occluded and are later rejected by the left-right
//! check or filled).

use rayon::prelude::*;

use crate::kernels::cpu::Isa;
use crate::kernels::fresh::Fresh;
use crate::kernels::{Image, KernelError, Stop};

/// One normalised cost unit in the quantised volume.
pub(crate) const COST_ONE: u16 = 1024;

/// The pixelwise matching cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatchingCost {
    /// Census transform over a `census_width x census_height` window of the gray image (bit set
    /// when the neighbour is darker than the centre), Hamming distance by popcount, divided by the
    /// number of bits.
    Census,
    /// AD-Census (Mei et al. 2011): `(1 - exp(-census / lambda_census)) + (1 - exp(-ad /
    /// lambda_ad))`, halved; `census` is the Hamming distance in bits and `ad` the mean absolute
    /// colour difference in gray levels (0..255).
    AdCensus,
    /// Absolute difference of the horizontal gradients `(I(x+1) - I(x-1)) / 2`, each clipped to
    /// `[-truncation, truncation]` gray levels, divided by `2 truncation`.
    Gradient,
    /// Absolute difference (mean over colour channels, gray levels), truncated at `truncation`
    /// and divided by it.
    Sad,
    /// Birchfield-Tomasi sampling-insensitive dissimilarity on the gray image (symmetric, half-pixel
    /// linear interpolation), truncated at `truncation` gray levels and divided by it.
    Bt,
}

/// Settings of the matching cost (a subset of [`super::StereoParams`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct CostSettings {
    pub cost: MatchingCost,
    pub census_width: usize,
    pub census_height: usize,
    pub lambda_census: f32,
    pub lambda_ad: f32,
    pub truncation: f32,
}

/// A quantised cost volume, layout `[y][x][k]` with `k = d - min_disparity` innermost.
pub(crate) struct CostVolume {
    pub width: usize,
    pub height: usize,
    pub ndisp: usize,
    pub data: Vec<u16>,
}

/// 8-bit samples of an image in `[0, 1]`, channels interleaved: `floor(255 v + 1/2)` clamped to
/// `0..=255`, NaN to 0.
pub(crate) fn to_u8(img: &Image) -> Vec<u8> {
    img.data()
        .par_iter()
        .with_min_len(1 << 14)
        .map(|&v| q8(v))
        .collect()
}

#[inline(always)]
fn q8(v: f32) -> u8 {
    // `as` saturates and maps NaN to 0.
    (v * 255.0 + 0.5) as u8
}

/// 8-bit samples of the first three channels (all of them when fewer), interleaved.
pub(crate) fn colour_u8(img: &Image) -> Vec<u8> {
    let c = img.channels();
    if c <= 3 {
        return to_u8(img);
    }
    img.data()
        .chunks_exact(c)
        .flat_map(|px| px[..3].iter().map(|&v| q8(v)))
        .collect()
}

/// 8-bit gray of an image in `[0, 1]`: the mean of its first three channels, quantised as
/// [`to_u8`].
pub(crate) fn gray_u8(img: &Image) -> Vec<u8> {
    let c = img.channels();
    let k = c.min(3);
    img.data()
        .par_chunks_exact(c)
        .with_min_len(1 << 12)
        .map(|px| q8(px[..k].iter().sum::<f32>() / k as f32))
        .collect()
}

/// Pixels packed as `[u8; 3]` (missing channels 0, so they add nothing to differences).
pub(crate) fn pack(img: &[u8], c: usize) -> Vec<[u8; 3]> {
    img.chunks_exact(c)
        .map(|px| {
            let mut o = [0u8; 3];
            for (o, &v) in o.iter_mut().zip(px) {
                *o = v;
            }
            o
        })
        .collect()
}

/// Census transform: bit `i` (window order, centre skipped) is set when the `i`-th window sample
/// is darker than the centre. Borders replicate. Window `cw x ch`, both odd, `cw ch - 1 <= 64`.
pub(crate) fn census_transform(gray: &[u8], w: usize, h: usize, cw: usize, ch: usize) -> Vec<u64> {
    let (rx, ry) = (cw / 2, ch / 2);
    let pw = w + 2 * rx;
    // Rows padded by replication, so every window offset is a plain shifted slice.
    let mut padded = vec![0u8; pw * h];
    for (y, prow) in padded.chunks_exact_mut(pw).enumerate() {
        let src = &gray[y * w..(y + 1) * w];
        prow[rx..rx + w].copy_from_slice(src);
        let (first, last) = (src[0], src[w - 1]);
        prow[..rx].fill(first);
        prow[rx + w..].fill(last);
    }
    let mut out = vec![0u64; w * h];
    // Window offsets in bit order (centre skipped).
    let offsets: Vec<(usize, usize)> = (0..ch)
        .flat_map(|j| (0..cw).map(move |dx| (j, dx)))
        .filter(|&(j, dx)| j != ry || dx != rx)
        .collect();
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let centre = &gray[y * w..(y + 1) * w];
        let mut byte = vec![0u8; w];
        Isa::Avx512.run(
            #[inline(always)]
            || {
                // Groups of up to 8 comparisons are packed into bytes (32 per AVX2 operation),
                // then shifted into the code, most significant first.
                for group in offsets.chunks(8) {
                    byte.fill(0);
                    for &(j, dx) in group {
                        let yy = (y + j).saturating_sub(ry).min(h - 1);
                        let src = &padded[yy * pw + dx..yy * pw + dx + w];
                        for ((b, &v), &c) in byte.iter_mut().zip(src).zip(centre) {
                            *b = (*b << 1) | u8::from(v < c);
                        }
                    }
                    let n = group.len();
                    for (o, &b) in row.iter_mut().zip(&byte) {
                        *o = (*o << n) | u64::from(b);
                    }
                }
            },
        );
    });
    out
}

/// Slow reference census code of one pixel (same bit order as [`census_transform`]).
#[cfg(test)]
pub(crate) fn census_reference(
    gray: &[u8],
    w: usize,
    h: usize,
    cw: usize,
    ch: usize,
    x: usize,
    y: usize,
) -> u64 {
    let mut code = 0u64;
    let at = |xx: isize, yy: isize| {
        let xx = xx.clamp(0, w as isize - 1) as usize;
        let yy = yy.clamp(0, h as isize - 1) as usize;
        gray[yy * w + xx]
    };
    let c = at(x as isize, y as isize);
    for dy in -((ch / 2) as isize)..=(ch / 2) as isize {
        for dx in -((cw / 2) as isize)..=(cw / 2) as isize {
            if dx == 0 && dy == 0 {
                continue;
            }
            code = (code << 1) | u64::from(at(x as isize + dx, y as isize + dy) < c);
        }
    }
    code
}

#[inline]
fn quant(v: f32) -> u16 {
    (v.clamp(0.0, 1.0) * f32::from(COST_ONE)).round() as u16
}

/// Right column matched by left column `x` at disparity `d`, clamped into the image.
#[inline]
fn right_x(x: usize, d: i32, w: usize) -> usize {
    (x as i64 - i64::from(d)).clamp(0, w as i64 - 1) as usize
}

/// Builds the quantised cost volume over `[min_disparity, min_disparity + ndisp)`.
///
/// `left`/`right` are 8-bit interleaved with `channels` channels, `gl`/`gr` their gray versions.
#[allow(clippy::too_many_arguments)]
pub(crate) fn cost_volume(
    left: &[u8],
    right: &[u8],
    gl: &[u8],
    gr: &[u8],
    w: usize,
    h: usize,
    channels: usize,
    min_disparity: i32,
    ndisp: usize,
    s: &CostSettings,
    stop: Stop<'_>,
) -> Result<CostVolume, KernelError> {
    // Every entry is written exactly once below (each branch covers every row, pixel and label).
    let mut data = Fresh::<u16>::new(w * h * ndisp);
    let row_len = w * ndisp;
    match s.cost {
        MatchingCost::Census | MatchingCost::AdCensus => {
            let cl = census_transform(gl, w, h, s.census_width, s.census_height);
            stop.check()?;
            let cr = census_transform(gr, w, h, s.census_width, s.census_height);
            stop.check()?;
            let bits = s.census_width * s.census_height - 1;
            let census_lut: Vec<f32> = (0..=64)
                .map(|hd| match s.cost {
                    MatchingCost::Census => hd as f32 / bits as f32,
                    _ => 1.0 - (-(hd as f32) / s.lambda_census).exp(),
                })
                .collect();
            // AD over channels: sum of |diff| in 0..=255*channels.
            let ad_lut: Vec<f32> = (0..=255 * channels)
                .map(|sum| 1.0 - (-(sum as f32 / channels as f32) / s.lambda_ad).exp())
                .collect();
            // Combined cost as a table over (Hamming distance, sum of |colour differences|).
            let census_only = s.cost == MatchingCost::Census;
            let stride = 255 * channels + 1;
            let table: Vec<u16> = if census_only {
                census_lut.iter().map(|&v| quant(v)).collect()
            } else {
                (0..=64)
                    .flat_map(|hd| ad_lut.iter().map(move |&a| (hd, a)))
                    .map(|(hd, a)| quant(0.5 * (census_lut[hd] + a)))
                    .collect()
            };
            let (pl, pr) = (pack(left, channels), pack(right, channels));
            // Right samples of a row reversed and clamped: index `w - 1 - x + k` holds right
            // column `clamp(x - min_disparity - k)`, so every pixel reads `ndisp` ascending
            // entries.
            let ext = w + ndisp - 1;
            let src_col = |i: usize| {
                (w as isize - 1 - i as isize - min_disparity as isize).clamp(0, w as isize - 1)
                    as usize
            };
            // Scratch rows per worker, every entry rewritten per row.
            let scratch = || {
                (
                    vec![0u64; ext],
                    [vec![0u8; ext], vec![0u8; ext], vec![0u8; ext]],
                    vec![0u8; row_len],
                    vec![0u16; row_len],
                )
            };
            data.par_chunks_mut(row_len).enumerate().try_for_each_init(
                scratch,
                |(rc, rp, hd, sad), (y, out)| {
                    stop.check()?;
                    let cl = &cl[y * w..(y + 1) * w];
                    let cr = &cr[y * w..(y + 1) * w];
                    let l = &pl[y * w..(y + 1) * w];
                    let r = &pr[y * w..(y + 1) * w];
                    for (i, o) in rc.iter_mut().enumerate() {
                        *o = cr[src_col(i)];
                    }
                    for (c, plane) in rp.iter_mut().enumerate() {
                        for (i, o) in plane.iter_mut().enumerate() {
                            *o = r[src_col(i)][c];
                        }
                    }
                    let (rc, rp): (&[u64], &[Vec<u8>; 3]) = (rc, rp);
                    Isa::Avx512.run(
                        #[inline(always)]
                        || {
                            // Phase 1 (vectorised over labels): Hamming distances and colour
                            // differences.
                            for (x, (h, sd)) in hd
                                .chunks_exact_mut(ndisp)
                                .zip(sad.chunks_exact_mut(ndisp))
                                .enumerate()
                            {
                                let b = w - 1 - x;
                                let a = cl[x];
                                for (o, &v) in h.iter_mut().zip(&rc[b..b + ndisp]) {
                                    *o = (a ^ v).count_ones() as u8;
                                }
                                if !census_only {
                                    sd.fill(0);
                                    for (c, plane) in rp.iter().enumerate() {
                                        let lv = l[x][c];
                                        for (o, &v) in sd.iter_mut().zip(&plane[b..b + ndisp]) {
                                            *o += u16::from(lv.abs_diff(v));
                                        }
                                    }
                                }
                            }
                            // Phase 2: table lookups. The table and its stride are local
                            // copies (so they are not reloaded per entry) and indexed
                            // unchecked (no bounds check per entry).
                            let (table, stride) = (&table[..], stride);
                            if census_only {
                                for (o, &h) in out.iter_mut().zip(hd.iter()) {
                                    // SAFETY: Hamming distances are at most 64, and the table
                                    // has 65 entries.
                                    o.write(unsafe { *table.get_unchecked(usize::from(h)) });
                                }
                            } else {
                                for ((o, &h), &sd) in out.iter_mut().zip(hd.iter()).zip(sad.iter())
                                {
                                    let i = usize::from(h) * stride + usize::from(sd);
                                    // SAFETY: `h <= 64` and `sd <= 255 channels = stride - 1`,
                                    // so `i < 65 stride`, the table's length.
                                    o.write(unsafe { *table.get_unchecked(i) });
                                }
                            }
                        },
                    );
                    Ok::<(), KernelError>(())
                },
            )?;
        }
        MatchingCost::Sad => {
            let t = s.truncation;
            data.par_chunks_mut(row_len)
                .enumerate()
                .try_for_each(|(y, out)| {
                    stop.check()?;
                    let l = &left[y * w * channels..(y + 1) * w * channels];
                    let r = &right[y * w * channels..(y + 1) * w * channels];
                    for (x, o) in out.chunks_exact_mut(ndisp).enumerate() {
                        let lp = &l[x * channels..(x + 1) * channels];
                        for (k, ok) in o.iter_mut().enumerate() {
                            let xr = right_x(x, min_disparity + k as i32, w);
                            let rp = &r[xr * channels..(xr + 1) * channels];
                            let sad: u32 = lp
                                .iter()
                                .zip(rp)
                                .map(|(&p, &q)| u32::from(p.abs_diff(q)))
                                .sum();
                            ok.write(quant((sad as f32 / channels as f32).min(t) / t));
                        }
                    }
                    Ok::<(), KernelError>(())
                })?;
        }
        MatchingCost::Gradient => {
            let t = s.truncation;
            let grad = |g: &[u8]| -> Vec<f32> {
                let mut o = vec![0f32; w * h];
                for y in 0..h {
                    for x in 0..w {
                        let a = g[y * w + x.saturating_sub(1)] as f32;
                        let b = g[y * w + (x + 1).min(w - 1)] as f32;
                        o[y * w + x] = (0.5 * (b - a)).clamp(-t, t);
                    }
                }
                o
            };
            let (dl, dr) = (grad(gl), grad(gr));
            data.par_chunks_mut(row_len)
                .enumerate()
                .try_for_each(|(y, out)| {
                    stop.check()?;
                    for (x, o) in out.chunks_exact_mut(ndisp).enumerate() {
                        let a = dl[y * w + x];
                        for (k, ok) in o.iter_mut().enumerate() {
                            let xr = right_x(x, min_disparity + k as i32, w);
                            ok.write(quant((a - dr[y * w + xr]).abs() / (2.0 * t)));
                        }
                    }
                    Ok::<(), KernelError>(())
                })?;
        }
        MatchingCost::Bt => {
            let t = s.truncation;
            data.par_chunks_mut(row_len)
                .enumerate()
                .try_for_each(|(y, out)| {
                    stop.check()?;
                    let l = &gl[y * w..(y + 1) * w];
                    let r = &gr[y * w..(y + 1) * w];
                    let (lmin, lmax) = half_pixel_range(l);
                    let (rmin, rmax) = half_pixel_range(r);
                    for (x, o) in out.chunks_exact_mut(ndisp).enumerate() {
                        let il = l[x] as f32;
                        for (k, ok) in o.iter_mut().enumerate() {
                            let xr = right_x(x, min_disparity + k as i32, w);
                            let ir = r[xr] as f32;
                            let dl = (il - rmax[xr]).max(rmin[xr] - il).max(0.0);
                            let dr = (ir - lmax[x]).max(lmin[x] - ir).max(0.0);
                            ok.write(quant(dl.min(dr).min(t) / t));
                        }
                    }
                    Ok::<(), KernelError>(())
                })?;
        }
    }
    Ok(CostVolume {
        width: w,
        height: h,
        ndisp,
        // SAFETY: every branch above wrote each entry (all rows, pixels and labels).
        data: unsafe { data.assume_init() },
    })
}

/// Per sample, the min and max of the linearly interpolated signal over `[x - 1/2, x + 1/2]`
/// (Birchfield-Tomasi).
fn half_pixel_range(row: &[u8]) -> (Vec<f32>, Vec<f32>) {
    let n = row.len();
    let mut lo = vec![0f32; n];
    let mut hi = vec![0f32; n];
    for x in 0..n {
        let c = row[x] as f32;
        let m = 0.5 * (c + row[x.saturating_sub(1)] as f32);
        let p = 0.5 * (c + row[(x + 1).min(n - 1)] as f32);
        lo[x] = c.min(m).min(p);
        hi[x] = c.max(m).max(p);
    }
    (lo, hi)
}

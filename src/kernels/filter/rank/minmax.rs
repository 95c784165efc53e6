//! Minimum and maximum filters (the erosion and dilation of morphology).
//!
//! - Rectangles are separable: a horizontal 1-D pass then a vertical one. Windows up to
//!   [`DIRECT_STREAM_V`] x [`DIRECT_MAX_H`] stream row by row ([`minmax_stream`]: the vertical op
//!   of the source rows straight into a padded row, then the horizontal op, on register
//!   blocks); larger ones filter each band's padded rows, then its columns ([`minmax_rect`]).
//! - A 1-D pass is direct (`k - 1` comparisons on shifted slices, vectorised) for short windows
//!   and van Herk / Gil-Werman for long ones: prefix and suffix extrema over blocks of `k`
//!   samples, `out[x] = op(suffix[x], prefix[x + k - 1])`, 3 comparisons a sample whatever `k`.
//! - Other footprints are decomposed into horizontal runs; each distinct run length is
//!   filtered once (1-D), then the runs are combined row by row ([`minmax_runs`]).
//!
//! The loops run compiled for the AVX2 tier where the CPU has it ([`Isa::run`]; min and max are
//! exact, so every tier gives the same samples).

use rayon::prelude::*;

use super::planes::{Plane, Source};
use super::{BAND, Sample};
use crate::kernels::Stop;
use crate::kernels::border::source_index;
use crate::kernels::cpu::Isa;
use crate::kernels::filter::footprint::Footprint;
use crate::kernels::fresh::Fresh;

#[inline(always)]
fn op<T: Sample, const MIN: bool>(a: T, b: T) -> T {
    if MIN { a.mn(b) } else { a.mx(b) }
}

/// Horizontal window lengths up to which the direct method (k - 1 comparisons on shifted
/// slices, vectorised) is used; van Herk / Gil-Werman (scalar recurrences) beyond.
pub(super) const DIRECT_MAX_H: usize = 15;
/// Vertical window lengths up to which the direct method is used; van Herk / Gil-Werman on
/// whole rows (vectorised) beyond.
const DIRECT_MAX_V: usize = 6;

/// Vertical window lengths up to which [`minmax_rect`] streams row by row (direct vertical op on
/// the source rows, no intermediate image).
pub(super) const DIRECT_STREAM_V: usize = 15;

/// Samples a register block of the streaming min/max holds.
const STREAM_BLOCK: usize = 64;

/// 1-D sliding min/max of length `k`: `out[x] = op(src[x..x + k])`, `out.len() = src.len() -
/// k + 1`. Direct for `k <= DIRECT_MAX_H`, van Herk / Gil-Werman otherwise (`g`, `h` scratch).
#[inline(always)]
fn slide<T: Sample, const MIN: bool>(
    src: &[T],
    k: usize,
    out: &mut [T],
    g: &mut Vec<T>,
    h: &mut Vec<T>,
) {
    let n = out.len();
    debug_assert_eq!(src.len(), n + k - 1);
    if k <= DIRECT_MAX_H {
        out.copy_from_slice(&src[..n]);
        for j in 1..k {
            for (o, &s) in out.iter_mut().zip(&src[j..j + n]) {
                *o = op::<T, MIN>(*o, s);
            }
        }
        return;
    }
    let m = src.len();
    g.clear();
    g.resize(m, T::default());
    h.clear();
    h.resize(m, T::default());
    for s in (0..m).step_by(k) {
        let e = (s + k).min(m);
        let (gb, sb, hb) = (&mut g[s..e], &src[s..e], &mut h[s..e]);
        let mut acc = sb[0];
        for (gi, &v) in gb.iter_mut().zip(sb) {
            acc = op::<T, MIN>(acc, v);
            *gi = acc;
        }
        let mut acc = sb[sb.len() - 1];
        for (hi, &v) in hb.iter_mut().zip(sb).rev() {
            acc = op::<T, MIN>(acc, v);
            *hi = acc;
        }
    }
    for ((o, &a), &b) in out.iter_mut().zip(&h[..n]).zip(&g[k - 1..k - 1 + n]) {
        *o = op::<T, MIN>(a, b);
    }
}

/// Vertical sliding min/max of `kh` rows over `rows` (each `ow` long, `rows.len() / ow` rows)
/// into `out` (`out.len() / ow` rows). Direct for short windows, van Herk / Gil-Werman on
/// whole rows otherwise.
#[inline(always)]
fn slide_rows<T: Sample, const MIN: bool>(
    rows: &[T],
    ow: usize,
    kh: usize,
    out: &mut [T],
    g: &mut Vec<T>,
    h: &mut Vec<T>,
) {
    let n_out = out.len() / ow;
    let n_in = rows.len() / ow;
    debug_assert_eq!(n_in, n_out + kh - 1);
    if kh <= DIRECT_MAX_V {
        for (y, o) in out.chunks_exact_mut(ow).enumerate() {
            o.copy_from_slice(&rows[y * ow..(y + 1) * ow]);
            for j in 1..kh {
                let s = &rows[(y + j) * ow..(y + j + 1) * ow];
                for (a, &b) in o.iter_mut().zip(s) {
                    *a = op::<T, MIN>(*a, b);
                }
            }
        }
        return;
    }
    g.clear();
    g.resize(rows.len(), T::default());
    h.clear();
    h.resize(rows.len(), T::default());
    for s in (0..n_in).step_by(kh) {
        let e = (s + kh).min(n_in);
        g[s * ow..(s + 1) * ow].copy_from_slice(&rows[s * ow..(s + 1) * ow]);
        for y in s + 1..e {
            let (prev, cur) = g.split_at_mut(y * ow);
            let prev = &prev[(y - 1) * ow..];
            for ((c, &p), &v) in cur[..ow]
                .iter_mut()
                .zip(prev)
                .zip(&rows[y * ow..(y + 1) * ow])
            {
                *c = op::<T, MIN>(p, v);
            }
        }
        h[(e - 1) * ow..e * ow].copy_from_slice(&rows[(e - 1) * ow..e * ow]);
        for y in (s..e - 1).rev() {
            let (cur, next) = h.split_at_mut((y + 1) * ow);
            let cur = &mut cur[y * ow..];
            for ((c, &p), &v) in cur
                .iter_mut()
                .zip(&next[..ow])
                .zip(&rows[y * ow..(y + 1) * ow])
            {
                *c = op::<T, MIN>(p, v);
            }
        }
    }
    for (y, o) in out.chunks_exact_mut(ow).enumerate() {
        let a = &h[y * ow..(y + 1) * ow];
        let b = &g[(y + kh - 1) * ow..(y + kh) * ow];
        for ((d, &x), &z) in o.iter_mut().zip(a).zip(b) {
            *d = op::<T, MIN>(x, z);
        }
    }
}

/// [`minmax_rect`] for windows up to [`DIRECT_STREAM_V`] x [`DIRECT_MAX_H`], streaming: per
/// output row, the vertical op of the `kh` source rows straight into a padded row (columns
/// outside the image follow the same padding, so their reduced value is that of their source
/// column), then the horizontal op into the output, both on register blocks. The output is
/// written once, never zeroed first (at memory speed a zeroing pass costs as much as the
/// filter). `None` when stopped.
pub(super) fn minmax_stream<T: Sample, const MIN: bool>(
    s: &Source<'_, T>,
    kw: usize,
    kh: usize,
    stop: Stop<'_>,
) -> Option<Vec<T>> {
    let ow = s.w;
    let n = ow * s.h;
    let mut out: Vec<T> = Vec::with_capacity(n);
    out.spare_capacity_mut()[..n]
        .par_chunks_mut(ow * BAND)
        .enumerate()
        .for_each(|(bi, chunk)| {
            // A stopped band still writes its rows (cheaply) so that every sample is written.
            Isa::Avx2.run(
                #[inline(always)]
                || minmax_stream_band::<T, MIN>(s, kw, kh, bi * BAND, chunk),
            );
        });
    // SAFETY: the bands cover `out[..n]` (chunks of whole rows) and every band writes each
    // sample of its rows exactly once (`minmax_stream_band` stores every `x` of every row).
    unsafe { out.set_len(n) };
    (!stop.raised()).then_some(out)
}

/// `op` over `srcs[r][x0..x0 + N]` for every `r`, accumulated in registers.
#[inline(always)]
fn reduce<T: Sample, const MIN: bool, const N: usize>(srcs: &[&[T]], x0: usize) -> [T; N] {
    let mut acc = [T::default(); N];
    acc.copy_from_slice(&srcs[0][x0..x0 + N]);
    for src in &srcs[1..] {
        let v = &src[x0..x0 + N];
        for i in 0..N {
            acc[i] = op::<T, MIN>(acc[i], v[i]);
        }
    }
    acc
}

/// One band of [`minmax_stream`]: output rows `y0..` into `chunk` (whole rows).
#[inline(always)]
fn minmax_stream_band<T: Sample, const MIN: bool>(
    s: &Source<'_, T>,
    kw: usize,
    kh: usize,
    y0: usize,
    chunk: &mut [std::mem::MaybeUninit<T>],
) {
    let (l, _, t, _) = s.reach;
    let w = s.w;
    let pw = w + kw - 1;
    let mut row = vec![T::default(); pw];
    let fill_row = vec![s.fill; w];
    let mut rows: Vec<&[T]> = Vec::with_capacity(kh);
    let full = w / STREAM_BLOCK * STREAM_BLOCK;
    for (yy, o) in chunk.chunks_exact_mut(w).enumerate() {
        rows.clear();
        for j in 0..kh {
            let sy = source_index((y0 + yy + j) as isize - t as isize, s.h, s.padding);
            rows.push(sy.map_or(&fill_row[..], |sy| &s.src[sy * w..(sy + 1) * w]));
        }
        let mid = &mut row[l..l + w];
        for x0 in (0..full).step_by(STREAM_BLOCK) {
            mid[x0..x0 + STREAM_BLOCK].copy_from_slice(&reduce::<T, MIN, STREAM_BLOCK>(&rows, x0));
        }
        for (x0, m) in mid.iter_mut().enumerate().skip(full) {
            *m = reduce::<T, MIN, 1>(&rows, x0)[0];
        }
        for i in (0..l).chain(l + w..pw) {
            row[i] = source_index(i as isize - l as isize, w, s.padding)
                .map_or(s.fill, |sx| row[l + sx]);
        }
        let shifted: [&[T]; DIRECT_MAX_H] = std::array::from_fn(|j| &row[j.min(kw - 1)..]);
        let shifted = &shifted[..kw];
        for x0 in (0..full).step_by(STREAM_BLOCK) {
            let acc = reduce::<T, MIN, STREAM_BLOCK>(shifted, x0);
            for (d, v) in o[x0..x0 + STREAM_BLOCK].iter_mut().zip(acc) {
                d.write(v);
            }
        }
        for (x0, d) in o.iter_mut().enumerate().skip(full) {
            d.write(reduce::<T, MIN, 1>(shifted, x0)[0]);
        }
    }
}

/// Min/max over a `kw x kh` rectangle: `out(x, y) = op padded[y..y + kh][x..x + kw]`.
/// `false` when stopped.
pub(super) fn minmax_rect<T: Sample, const MIN: bool>(
    s: &Source<'_, T>,
    kw: usize,
    kh: usize,
    out: &mut [T],
    stop: Stop<'_>,
) -> bool {
    let ow = s.w;
    out.par_chunks_mut(ow * BAND)
        .enumerate()
        .for_each(|(bi, chunk)| {
            if stop.raised() {
                return;
            }
            Isa::Avx2.run(
                #[inline(always)]
                || minmax_rect_band::<T, MIN>(s, kw, kh, bi * BAND, chunk),
            );
        });
    !stop.raised()
}

/// One band of [`minmax_rect`]: output rows `y0..` into `chunk`.
#[inline(always)]
fn minmax_rect_band<T: Sample, const MIN: bool>(
    s: &Source<'_, T>,
    kw: usize,
    kh: usize,
    y0: usize,
    chunk: &mut [T],
) {
    let ow = s.w;
    let pw = ow + kw - 1;
    let rows_out = chunk.len() / ow;
    let rows_in = rows_out + kh - 1;
    let (mut g, mut h) = (Vec::new(), Vec::new());
    let mut row = vec![T::default(); pw];
    let mut tmp = vec![T::default(); rows_in * ow];
    for (j, t) in tmp.chunks_exact_mut(ow).enumerate() {
        s.padded_row(y0 + j, &mut row);
        slide::<T, MIN>(&row, kw, t, &mut g, &mut h);
    }
    slide_rows::<T, MIN>(&tmp, ow, kh, chunk, &mut g, &mut h);
}

/// Min/max over any footprint of a padded plane (padded by the footprint's reach), by
/// horizontal runs.
pub(super) fn minmax_runs<T: Sample, const MIN: bool>(
    p: &Plane<T>,
    fp: &Footprint,
    out: &mut [T],
    stop: Stop<'_>,
) -> bool {
    let (kw, kh) = (fp.width(), fp.height());
    let (cx, cy) = fp.anchor();
    let ow = p.w + 1 - kw;
    // Runs relative to the mask's top-left corner.
    let runs: Vec<(usize, usize, usize)> = fp
        .runs()
        .iter()
        .map(|r| {
            (
                (r.dy + cy as isize) as usize,
                (r.dx + cx as isize) as usize,
                r.len,
            )
        })
        .collect();
    let mut lens: Vec<usize> = runs.iter().map(|r| r.2).collect();
    lens.sort_unstable();
    lens.dedup();
    out.par_chunks_mut(ow * BAND)
        .enumerate()
        .for_each(|(bi, chunk)| {
            if stop.raised() {
                return;
            }
            let y0 = bi * BAND;
            let rows_out = chunk.len() / ow;
            let rows_in = rows_out + kh - 1;
            let (mut g, mut h) = (Vec::new(), Vec::new());
            // hs[i]: rows_in rows of width p.w - lens[i] + 1.
            let hs: Vec<Vec<T>> = lens
                .iter()
                .map(|&len| {
                    let hw = p.w + 1 - len;
                    let mut v = vec![T::default(); rows_in * hw];
                    for (j, t) in v.chunks_exact_mut(hw).enumerate() {
                        slide::<T, MIN>(p.row(y0 + j), len, t, &mut g, &mut h);
                    }
                    v
                })
                .collect();
            for (y, o) in chunk.chunks_exact_mut(ow).enumerate() {
                o.fill(if MIN { T::TOP } else { T::BOTTOM });
                for &(ry, rx, len) in &runs {
                    let li = lens.binary_search(&len).unwrap_or(0);
                    let hw = p.w + 1 - len;
                    let s = &hs[li][(y + ry) * hw + rx..(y + ry) * hw + rx + ow];
                    for (a, &b) in o.iter_mut().zip(s) {
                        *a = op::<T, MIN>(*a, b);
                    }
                }
            }
        });
    !stop.raised()
}

/// Rows per parallel band of [`minmax_runs_stream`] (its `kh - 1` rows of overlap are filtered
/// horizontally by both neighbouring bands).
const RUNS_BAND: usize = 64;

/// [`minmax_runs`] for footprints up to [`DIRECT_STREAM_V`] x [`DIRECT_MAX_H`], streaming row
/// by row without padding the whole plane: per band, each padded source row is filtered once
/// per distinct run length (direct 1-D op) into a ring of `kh` rows per length, and each output
/// row is the op of the footprint's runs read from the rings (register blocks), written once
/// (no zeroing pass). Compiled for `isa` (any tier gives the same samples: min and max are
/// exact). `None` when stopped.
pub(super) fn minmax_runs_stream<T: Sample, const MIN: bool>(
    s: &Source<'_, T>,
    fp: &Footprint,
    isa: Isa,
    stop: Stop<'_>,
) -> Option<Vec<T>> {
    let (kw, kh) = (fp.width(), fp.height());
    debug_assert!(kw <= DIRECT_MAX_H && kh <= DIRECT_STREAM_V);
    let (cx, cy) = fp.anchor();
    // Runs relative to the mask's top-left corner: (row, column, length index).
    let mut lens: Vec<usize> = fp.runs().iter().map(|r| r.len).collect();
    lens.sort_unstable();
    lens.dedup();
    let runs: Vec<(usize, usize, usize)> = fp
        .runs()
        .iter()
        .map(|r| {
            (
                (r.dy + cy as isize) as usize,
                (r.dx + cx as isize) as usize,
                lens.binary_search(&r.len).unwrap_or(0),
            )
        })
        .collect();
    let w = s.w;
    let n = w * s.h;
    let mut out = Fresh::<T>::new(n);
    out.par_chunks_mut(w * RUNS_BAND)
        .enumerate()
        .for_each(|(bi, chunk)| {
            // A stopped band still writes its rows (cheaply) so that every sample is written.
            isa.run(
                #[inline(always)]
                || minmax_runs_band::<T, MIN>(s, kw, kh, &lens, &runs, bi * RUNS_BAND, chunk),
            );
        });
    // SAFETY: the bands cover `out` (chunks of whole rows) and `minmax_runs_band` writes every
    // sample of every row of its chunk.
    let out = unsafe { out.assume_init() };
    (!stop.raised()).then_some(out)
}

/// One band of [`minmax_runs_stream`]: output rows `y0..` into `chunk` (whole rows).
#[inline(always)]
fn minmax_runs_band<T: Sample, const MIN: bool>(
    s: &Source<'_, T>,
    kw: usize,
    kh: usize,
    lens: &[usize],
    runs: &[(usize, usize, usize)],
    y0: usize,
    chunk: &mut [std::mem::MaybeUninit<T>],
) {
    let w = s.w;
    let pw = w + kw - 1;
    let mut row = vec![T::default(); pw];
    // rings[li][j % kh]: padded row `y0 + j` filtered by length `lens[li]`, `pw - len + 1` wide.
    let mut rings: Vec<Vec<Vec<T>>> = lens
        .iter()
        .map(|&len| vec![vec![T::default(); pw + 1 - len]; kh])
        .collect();
    // pows[k - 1]: op over `2^k` consecutive samples of `row`, `pw + 1 - 2^k` wide (doubling:
    // a run of length `len` is the op of two overlapping runs of the largest power of two
    // `p <= len`, at `x` and `x + len - p`).
    let top = lens.last().map_or(0, |&l| l.ilog2() as usize);
    let mut pows: Vec<Vec<T>> = (1..=top)
        .map(|k| vec![T::default(); pw + 1 - (1 << k)])
        .collect();
    let rows_out = chunk.len() / w;
    let full = w / STREAM_BLOCK * STREAM_BLOCK;
    let mut outs = chunk.chunks_exact_mut(w);
    for j in 0..rows_out + kh - 1 {
        s.padded_row(y0 + j, &mut row);
        for k in 1..=top {
            let (done, next) = pows.split_at_mut(k - 1);
            let src: &[T] = if k == 1 { &row } else { &done[k - 2] };
            let half = 1 << (k - 1);
            let dst = &mut next[0];
            let n = dst.len();
            for ((d, &a), &b) in dst.iter_mut().zip(&src[..n]).zip(&src[half..half + n]) {
                *d = op::<T, MIN>(a, b);
            }
        }
        for (ring, &len) in rings.iter_mut().zip(lens) {
            let k = len.ilog2() as usize;
            let src: &[T] = if k == 0 { &row } else { &pows[k - 1] };
            let dst = &mut ring[j % kh];
            let n = dst.len();
            let shift = len - (1 << k);
            for ((d, &a), &b) in dst.iter_mut().zip(&src[..n]).zip(&src[shift..shift + n]) {
                *d = op::<T, MIN>(a, b);
            }
        }
        if j + 1 < kh {
            continue;
        }
        // Output row `y0 + j + 1 - kh`: its footprint row `ry` is ring row `j + 1 - kh + ry`.
        let base = j + 1 - kh;
        let srcs: Vec<&[T]> = runs
            .iter()
            .map(|&(ry, rx, li)| &rings[li][(base + ry) % kh][rx..rx + w])
            .collect();
        let Some(o) = outs.next() else { break };
        for x0 in (0..full).step_by(STREAM_BLOCK) {
            let acc = reduce::<T, MIN, STREAM_BLOCK>(&srcs, x0);
            for (d, v) in o[x0..x0 + STREAM_BLOCK].iter_mut().zip(acc) {
                d.write(v);
            }
        }
        for (x0, d) in o.iter_mut().enumerate().skip(full) {
            d.write(reduce::<T, MIN, 1>(&srcs, x0)[0]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Padding;
    use crate::kernels::filter::rank::tests::random_u8_image;
    use crate::kernels::filter::rank::{RankOp, rank_filter, rank_filter_naive};
    use crate::kernels::testutil::rng;

    #[test]
    fn slides_match_brute_force() {
        let mut r = rng(12);
        let src: Vec<u8> = (0..97).map(|_| r() as u8).collect();
        let (mut g, mut h) = (Vec::new(), Vec::new());
        // Direct (k <= DIRECT_MAX_H) and van Herk lengths, blocks that do and do not divide.
        for k in [1, 2, 5, DIRECT_MAX_H, DIRECT_MAX_H + 1, 31, 97] {
            let n = src.len() + 1 - k;
            let mut lo = vec![0u8; n];
            let mut hi = vec![0u8; n];
            slide::<u8, true>(&src, k, &mut lo, &mut g, &mut h);
            slide::<u8, false>(&src, k, &mut hi, &mut g, &mut h);
            for x in 0..n {
                let win = &src[x..x + k];
                assert_eq!(lo[x], *win.iter().min().unwrap(), "min k {k} x {x}");
                assert_eq!(hi[x], *win.iter().max().unwrap(), "max k {k} x {x}");
            }
        }
        // Vertical: rows of width 7, direct (kh <= DIRECT_MAX_V) and van Herk heights.
        let ow = 7;
        let rows: Vec<f32> = (0..ow * 40).map(|_| (r() % 1000) as f32).collect();
        let (mut gf, mut hf) = (Vec::new(), Vec::new());
        for kh in [1, 3, DIRECT_MAX_V, DIRECT_MAX_V + 1, 13, 40] {
            let n = 40 + 1 - kh;
            let mut out = vec![0f32; n * ow];
            slide_rows::<f32, false>(&rows, ow, kh, &mut out, &mut gf, &mut hf);
            for y in 0..n {
                for x in 0..ow {
                    let m = (y..y + kh)
                        .map(|j| rows[j * ow + x])
                        .fold(f32::MIN, f32::max);
                    assert_eq!(out[y * ow + x], m, "kh {kh} ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn runs_stream_matches_naive_on_every_tier() {
        let mask = vec![
            true, false, false, true, false, true, true, false, true, true, false, false,
        ];
        let fps = [
            Footprint::square(1).unwrap(),
            Footprint::disk(7).unwrap(),
            Footprint::disk(15).unwrap(),
            Footprint::cross(5).unwrap(),
            Footprint::rect(15, 2).unwrap(),
            Footprint::from_mask(4, 3, mask, Some((1, 2))).unwrap(),
        ];
        let pads = [
            (Padding::Replicate, 0u8),
            (Padding::Constant(51.0 / 255.0), 51),
            (Padding::Reflect, 0),
        ];
        for (k, (w, h)) in [(1, 1), (5, 3), (70, 131), (130, 9)]
            .into_iter()
            .enumerate()
        {
            let img = random_u8_image(w, h, 1, 256, 20 + k as u64);
            let plane: Vec<u8> = img
                .data()
                .iter()
                .map(|&v| (v * 255.0).round() as u8)
                .collect();
            for fp in &fps {
                for (padding, fill) in pads {
                    let s = Source {
                        src: &plane,
                        w,
                        h,
                        reach: fp.reach(),
                        padding,
                        fill,
                    };
                    for isa in crate::kernels::cpu::available() {
                        for op in [RankOp::Min, RankOp::Max] {
                            let got = if op == RankOp::Min {
                                minmax_runs_stream::<u8, true>(&s, fp, isa, Stop::never())
                            } else {
                                minmax_runs_stream::<u8, false>(&s, fp, isa, Stop::never())
                            }
                            .unwrap();
                            let want = rank_filter_naive(&img, op, fp, padding);
                            let want: Vec<u8> = want
                                .data()
                                .iter()
                                .map(|&v| (v * 255.0).round() as u8)
                                .collect();
                            assert_eq!(
                                got,
                                want,
                                "{op:?} {}x{} {padding:?} {isa:?} on {w}x{h}",
                                fp.width(),
                                fp.height()
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn large_footprints_take_the_run_planes() {
        // Beyond the streaming sizes (disk 17): `minmax_runs` on the padded plane.
        let img = random_u8_image(60, 45, 1, 256, 31);
        let fp = Footprint::disk(17).unwrap();
        for op in [RankOp::Min, RankOp::Max] {
            let got = rank_filter(&img, op, &fp, Padding::Replicate, Stop::never()).unwrap();
            let want = rank_filter_naive(&img, op, &fp, Padding::Replicate);
            assert_eq!(got, want, "{op:?}");
        }
    }

    #[test]
    fn van_herk_matches_naive() {
        // van Herk (k > DIRECT_MAX_H).
        let img = random_u8_image(150, 90, 1, 256, 9);
        for n in [15, 31] {
            let fp = Footprint::square(n).unwrap();
            for op in [RankOp::Min, RankOp::Max] {
                let got = rank_filter(&img, op, &fp, Padding::Replicate, Stop::never()).unwrap();
                let want = rank_filter_naive(&img, op, &fp, Padding::Replicate);
                assert_eq!(got, want, "{op:?} {n}");
            }
        }
    }
}

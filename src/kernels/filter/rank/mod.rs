//! Rank filters: median, minimum, maximum over a footprint.
//!
//! `out(x, y) = rank_k { in(x + dx, y + dy) : (dx, dy) in footprint }` with samples outside the
//! image given by the [`Padding`] (default replicate, OpenCV `medianBlur`'s border; for min/max
//! with a footprint containing its anchor, replicate is the same as treating outside pixels as
//! absent). The median is the sample of rank `count / 2` (0-based) of the `count` samples
//! under the footprint: the middle one for odd counts, the upper middle for even counts (SciPy
//! `median_filter`). Channels are filtered independently.
//!
//! Algorithms (all compute exactly the definition):
//! - exactly-8-bit input (see [`super::pixelwise`]) runs on `u8` planes, float input on `f32`;
//! - min/max over a rectangle: separable 1-D passes, direct for short windows and van Herk /
//!   Gil-Werman (3 comparisons per sample whatever the length) for long ones; other footprints
//!   are decomposed into horizontal runs, each run length filtered once (1-D), then the runs
//!   combined row by row;
//! - median 3x3 and 5x5: sorting networks (Paeth / Devillard) evaluated on vectors of lanes;
//! - median of larger squares on `u8`: Perreault & Hebert's constant-time histogram median
//!   (column histograms, 16-bin coarse + lazily updated 256-bin fine kernel histograms);
//! - everything else (float data with large squares, non-square footprints): per-pixel
//!   selection (`select_nth_unstable`) over the gathered samples.

use rayon::prelude::*;

use super::footprint::Footprint;
use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu::{self, Isa};
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Which order statistic a rank filter takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RankOp {
    /// Rank `count / 2`.
    Median,
    /// Smallest sample.
    Min,
    /// Largest sample.
    Max,
}

/// Sample types the order kernels run on.
pub(crate) trait Sample: Copy + Send + Sync + Default + PartialOrd + 'static {
    /// Identity of `min`.
    const TOP: Self;
    /// Identity of `max`.
    const BOTTOM: Self;
    fn mn(self, o: Self) -> Self;
    fn mx(self, o: Self) -> Self;
}

impl Sample for u8 {
    const TOP: Self = u8::MAX;
    const BOTTOM: Self = 0;
    #[inline(always)]
    fn mn(self, o: Self) -> Self {
        self.min(o)
    }
    #[inline(always)]
    fn mx(self, o: Self) -> Self {
        self.max(o)
    }
}

impl Sample for f32 {
    const TOP: Self = f32::INFINITY;
    const BOTTOM: Self = f32::NEG_INFINITY;
    #[inline(always)]
    fn mn(self, o: Self) -> Self {
        if o < self { o } else { self }
    }
    #[inline(always)]
    fn mx(self, o: Self) -> Self {
        if o > self { o } else { self }
    }
}

#[inline(always)]
fn op<T: Sample, const MIN: bool>(a: T, b: T) -> T {
    if MIN { a.mn(b) } else { a.mx(b) }
}

/// A single-channel row-major plane.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Plane<T> {
    pub w: usize,
    pub h: usize,
    pub data: Vec<T>,
}

impl<T: Sample> Plane<T> {
    #[inline]
    fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.w..(y + 1) * self.w]
    }
}

/// Pads a `w x h` plane by `l, r, t, b` samples; where `padding` gives no source sample
/// (zero / constant) `fill` is used.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pad_plane<T: Sample>(
    src: &[T],
    w: usize,
    h: usize,
    (l, r, t, b): (usize, usize, usize, usize),
    padding: Padding,
    fill: T,
) -> Plane<T> {
    let pw = w + l + r;
    let ph = h + t + b;
    let xs: Vec<Option<usize>> = (0..pw)
        .map(|i| source_index(i as isize - l as isize, w, padding))
        .collect();
    let mut data = vec![fill; pw * ph];
    data.par_chunks_mut(pw).enumerate().for_each(|(j, row)| {
        if let Some(sy) = source_index(j as isize - t as isize, h, padding) {
            let s = &src[sy * w..(sy + 1) * w];
            row[l..l + w].copy_from_slice(s);
            for i in (0..l).chain(l + w..pw) {
                row[i] = xs[i].map_or(fill, |sx| s[sx]);
            }
        }
    });
    Plane { w: pw, h: ph, data }
}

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

/// Horizontal window lengths up to which the direct method (k - 1 comparisons on shifted
/// slices, vectorised) is used; van Herk / Gil-Werman (scalar recurrences) beyond.
const DIRECT_MAX_H: usize = 15;
/// Vertical window lengths up to which the direct method is used; van Herk / Gil-Werman on
/// whole rows (vectorised) beyond.
const DIRECT_MAX_V: usize = 6;

/// Vertical window lengths up to which [`minmax_rect`] streams row by row (direct vertical op on
/// the source rows, no intermediate image).
const DIRECT_STREAM_V: usize = 15;

/// Samples a register block of the streaming min/max holds.
const STREAM_BLOCK: usize = 64;

/// Output rows per parallel band.
const BAND: usize = 32;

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

/// A plane and how to extend it: padded rows are built on the fly, band by band, so the
/// separable min/max never copies the whole image.
#[derive(Clone, Copy)]
pub(crate) struct Source<'a, T> {
    src: &'a [T],
    w: usize,
    h: usize,
    /// `(left, right, top, bottom)` padding.
    reach: (usize, usize, usize, usize),
    padding: Padding,
    fill: T,
}

impl<T: Sample> Source<'_, T> {
    /// Padded row `j` (`0..h + top + bottom`) into `dst` (`w + left + right` long).
    #[inline]
    fn padded_row(&self, j: usize, dst: &mut [T]) {
        let (l, _, t, _) = self.reach;
        let w = self.w;
        match source_index(j as isize - t as isize, self.h, self.padding) {
            None => dst.fill(self.fill),
            Some(sy) => {
                let s = &self.src[sy * w..(sy + 1) * w];
                dst[l..l + w].copy_from_slice(s);
                for i in (0..l).chain(l + w..dst.len()) {
                    dst[i] = source_index(i as isize - l as isize, w, self.padding)
                        .map_or(self.fill, |sx| s[sx]);
                }
            }
        }
    }
}

/// [`minmax_rect`] for windows up to [`DIRECT_STREAM_V`] x [`DIRECT_MAX_H`], streaming: per
/// output row, the vertical op of the `kh` source rows straight into a padded row (columns
/// outside the image follow the same padding, so their reduced value is that of their source
/// column), then the horizontal op into the output, both on register blocks. The output is
/// written once, never zeroed first (at memory speed a zeroing pass costs as much as the
/// filter). `None` when stopped.
fn minmax_stream<T: Sample, const MIN: bool>(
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
fn minmax_rect<T: Sample, const MIN: bool>(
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
fn minmax_runs<T: Sample, const MIN: bool>(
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

/// Compare-exchange of two lane vectors: `a <- min, b <- max`.
#[inline(always)]
fn cx<T: Sample, const L: usize, const N: usize>(p: &mut [[T; L]; N], i: usize, j: usize) {
    let (a, b) = (p[i], p[j]);
    let mut lo = a;
    let mut hi = b;
    for k in 0..L {
        lo[k] = a[k].mn(b[k]);
        hi[k] = a[k].mx(b[k]);
    }
    p[i] = lo;
    p[j] = hi;
}

macro_rules! network {
    ($pairs:ident, $func:ident, $n:expr, $mid:expr, [$(($a:expr, $b:expr)),* $(,)?]) => {
        /// The comparator list (checked by the 0-1 principle test; stereo's median reuses it).
        #[allow(dead_code)]
        pub(crate) const $pairs: &[(usize, usize)] = &[$(($a, $b)),*];
        /// Leaves the median of the lanes' `$n` values in vector `$mid`.
        #[inline(always)]
        fn $func<T: Sample, const L: usize>(p: &mut [[T; L]; 25]) {
            $( cx(p, $a, $b); )*
        }
    };
}

// Paeth's 3x3 median (19 exchanges), median in p[4].
network!(
    MED9,
    med9,
    9,
    4,
    [
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 1),
        (3, 4),
        (6, 7),
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 3),
        (5, 8),
        (4, 7),
        (3, 6),
        (1, 4),
        (2, 5),
        (4, 7),
        (4, 2),
        (6, 4),
        (4, 2),
    ]
);

// Devillard's 5x5 median (99 exchanges), median in p[12].
network!(
    MED25,
    med25,
    25,
    12,
    [
        (0, 1),
        (3, 4),
        (2, 4),
        (2, 3),
        (6, 7),
        (5, 7),
        (5, 6),
        (9, 10),
        (8, 10),
        (8, 9),
        (12, 13),
        (11, 13),
        (11, 12),
        (15, 16),
        (14, 16),
        (14, 15),
        (18, 19),
        (17, 19),
        (17, 18),
        (21, 22),
        (20, 22),
        (20, 21),
        (23, 24),
        (2, 5),
        (3, 6),
        (0, 6),
        (0, 3),
        (4, 7),
        (1, 7),
        (1, 4),
        (11, 14),
        (8, 14),
        (8, 11),
        (12, 15),
        (9, 15),
        (9, 12),
        (13, 16),
        (10, 16),
        (10, 13),
        (20, 23),
        (17, 23),
        (17, 20),
        (21, 24),
        (18, 24),
        (18, 21),
        (19, 22),
        (8, 17),
        (9, 18),
        (0, 18),
        (0, 9),
        (10, 19),
        (1, 19),
        (1, 10),
        (11, 20),
        (2, 20),
        (2, 11),
        (12, 21),
        (3, 21),
        (3, 12),
        (13, 22),
        (4, 22),
        (4, 13),
        (14, 23),
        (5, 23),
        (5, 14),
        (15, 24),
        (6, 24),
        (6, 15),
        (7, 16),
        (7, 19),
        (13, 21),
        (15, 23),
        (7, 13),
        (7, 15),
        (1, 9),
        (3, 11),
        (5, 17),
        (11, 17),
        (9, 17),
        (4, 10),
        (6, 12),
        (7, 14),
        (4, 6),
        (4, 7),
        (12, 14),
        (10, 14),
        (6, 7),
        (10, 12),
        (6, 10),
        (6, 17),
        (12, 17),
        (7, 17),
        (7, 10),
        (12, 18),
        (7, 12),
        (10, 18),
        (12, 20),
        (10, 20),
        (10, 12),
    ]
);

/// Median of an `S x S` square (`S` = 3 or 5) by a sorting network on `L` lanes: output row
/// `y` of a padded plane (padded by `S / 2` on each side), into `o`.
#[inline(always)]
fn median_net_row<T: Sample, const L: usize, const S: usize>(p: &Plane<T>, y: usize, o: &mut [T]) {
    let ow = o.len();
    if ow < L {
        median_select_row(p, &square_offsets(S), y, o);
        return;
    }
    let rows: [&[T]; S] = std::array::from_fn(|dy| p.row(y + dy));
    let mut v = [[T::default(); L]; 25];
    let mut x0 = 0;
    loop {
        let x = x0.min(ow - L);
        for dy in 0..S {
            let r = &rows[dy][x..x + L + S - 1];
            for dx in 0..S {
                v[dy * S + dx].copy_from_slice(&r[dx..dx + L]);
            }
        }
        let m = if S == 3 {
            med9(&mut v);
            v[4]
        } else {
            med25(&mut v);
            v[12]
        };
        o[x..x + L].copy_from_slice(&m);
        if x + L >= ow {
            break;
        }
        x0 += L;
    }
}

/// Sorting-network medians of output rows `y0..` (band `chunk`, width `ow`).
#[inline(always)]
fn median_net_band<T: Sample, const L: usize>(
    p: &Plane<T>,
    n: usize,
    y0: usize,
    chunk: &mut [T],
    ow: usize,
) {
    for (yy, o) in chunk.chunks_exact_mut(ow).enumerate() {
        if n == 3 {
            median_net_row::<T, L, 3>(p, y0 + yy, o);
        } else {
            median_net_row::<T, L, 5>(p, y0 + yy, o);
        }
    }
}

fn square_offsets(n: usize) -> Vec<(usize, usize)> {
    (0..n * n).map(|k| (k % n, k / n)).collect()
}

/// Median by selection over `offs` (relative to the padded window's top-left) for output row
/// `y`.
fn median_select_row<T: Sample>(p: &Plane<T>, offs: &[(usize, usize)], y: usize, o: &mut [T]) {
    let mut buf: Vec<T> = Vec::with_capacity(offs.len());
    let k = offs.len() / 2;
    for (x, d) in o.iter_mut().enumerate() {
        buf.clear();
        buf.extend(offs.iter().map(|&(i, j)| p.data[(y + j) * p.w + x + i]));
        let (_, m, _) = buf.select_nth_unstable_by(k, |a, b| {
            a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal)
        });
        *d = *m;
    }
}

/// Perreault & Hebert constant-time median of an `n x n` square over output rows `y0..y0 +
/// rows` of a padded `u8` plane.
fn median_ctmf_band(p: &Plane<u8>, n: usize, y0: usize, out: &mut [u8], ow: usize) {
    let pw = p.w;
    let mut fine = vec![0u16; pw * 256];
    let mut coarse = vec![0u16; pw * 16];
    for j in 0..n {
        for (x, &v) in p.row(y0 + j).iter().enumerate() {
            fine[x * 256 + v as usize] += 1;
            coarse[x * 16 + (v >> 4) as usize] += 1;
        }
    }
    let t = ((n * n) / 2) as u16;
    for (yy, o) in out.chunks_exact_mut(ow).enumerate() {
        let y = y0 + yy;
        if yy > 0 {
            let (old, new) = (p.row(y - 1), p.row(y + n - 1));
            for (x, (&a, &b)) in old.iter().zip(new).enumerate() {
                fine[x * 256 + a as usize] -= 1;
                coarse[x * 16 + (a >> 4) as usize] -= 1;
                fine[x * 256 + b as usize] += 1;
                coarse[x * 16 + (b >> 4) as usize] += 1;
            }
        }
        let mut hc = [0u16; 16];
        for c in coarse[..n * 16].chunks_exact(16) {
            for (a, &b) in hc.iter_mut().zip(c) {
                *a += b;
            }
        }
        let mut hf = [[0u16; 16]; 16];
        let mut last = [usize::MAX; 16];
        for (x, d) in o.iter_mut().enumerate() {
            if x > 0 {
                let add = &coarse[(x + n - 1) * 16..(x + n) * 16];
                let sub = &coarse[(x - 1) * 16..x * 16];
                for ((a, &p1), &m1) in hc.iter_mut().zip(add).zip(sub) {
                    *a = *a + p1 - m1;
                }
            }
            let mut acc = 0u16;
            let mut b = 0;
            while acc + hc[b] <= t {
                acc += hc[b];
                b += 1;
            }
            let hb = &mut hf[b];
            if last[b] == usize::MAX || 2 * (x - last[b]) >= n {
                *hb = [0; 16];
                for c in x..x + n {
                    let f = &fine[c * 256 + b * 16..c * 256 + b * 16 + 16];
                    for (a, &v) in hb.iter_mut().zip(f) {
                        *a += v;
                    }
                }
            } else {
                for c in last[b]..x {
                    let f = &fine[c * 256 + b * 16..c * 256 + b * 16 + 16];
                    let g = &fine[(c + n) * 256 + b * 16..(c + n) * 256 + b * 16 + 16];
                    for ((a, &m1), &p1) in hb.iter_mut().zip(f).zip(g) {
                        *a = *a + p1 - m1;
                    }
                }
            }
            last[b] = x;
            let mut i = 0;
            while acc + hb[i] <= t {
                acc += hb[i];
                i += 1;
            }
            *d = (b * 16 + i) as u8;
        }
    }
}

/// A band kernel for large square medians: `(padded plane, first output row, output rows,
/// output width)`.
type Ctmf<T> = dyn Fn(&Plane<T>, usize, &mut [T], usize) + Sync;

/// Median of a plane over the footprint, band by band: each band pads its own rows (so the
/// image is never copied whole, and the copy stays in cache). `false` when stopped.
fn median_plane<T: Sample, const L: usize>(
    s: &Source<'_, T>,
    fp: &Footprint,
    out: &mut [T],
    stop: Stop<'_>,
    ctmf: Option<&Ctmf<T>>,
) -> bool {
    let (kw, kh) = (fp.width(), fp.height());
    let ow = s.w;
    let pw = ow + kw - 1;
    let square = fp.is_rect() && kw == kh;
    let band = if square && kw > 5 {
        (2 * kw).max(64)
    } else {
        BAND
    };
    let offs: Vec<(usize, usize)> = fp
        .offsets()
        .iter()
        .map(|&(dx, dy)| {
            (
                (dx + fp.anchor().0 as isize) as usize,
                (dy + fp.anchor().1 as isize) as usize,
            )
        })
        .collect();
    let isa = cpu::isa();
    out.par_chunks_mut(ow * band)
        .enumerate()
        .for_each(|(bi, chunk)| {
            if stop.raised() {
                return;
            }
            let rows_in = chunk.len() / ow + kh - 1;
            let mut data = vec![T::default(); rows_in * pw];
            for (j, row) in data.chunks_exact_mut(pw).enumerate() {
                s.padded_row(bi * band + j, row);
            }
            let p = &Plane {
                w: pw,
                h: rows_in,
                data,
            };
            // Rows of the band's own padded plane.
            let y0 = 0;
            if square && (kw == 3 || kw == 5) {
                // AVX-512's 32 vector registers hold a whole 5 x 5 network.
                isa.run(
                    #[inline(always)]
                    || median_net_band::<T, L>(p, kw, y0, chunk, ow),
                );
                return;
            }
            if square && let Some(f) = ctmf {
                f(p, y0, chunk, ow);
                return;
            }
            for (yy, o) in chunk.chunks_exact_mut(ow).enumerate() {
                if stop.raised() {
                    return;
                }
                median_select_row(p, &offs, y0 + yy, o);
            }
        });
    !stop.raised()
}

/// Rank filter of one plane on `T` samples; `fill` where the padding supplies constants.
#[allow(clippy::too_many_arguments)]
fn rank_plane<T: Sample, const L: usize>(
    src: &[T],
    w: usize,
    h: usize,
    op: RankOp,
    fp: &Footprint,
    padding: Padding,
    fill: T,
    stop: Stop<'_>,
    ctmf: Option<&Ctmf<T>>,
) -> Option<Vec<T>> {
    let s = Source {
        src,
        w,
        h,
        reach: fp.reach(),
        padding,
        fill,
    };
    let (kw, kh) = (fp.width(), fp.height());
    if fp.is_rect() && op != RankOp::Median && kh <= DIRECT_STREAM_V && kw <= DIRECT_MAX_H {
        return if op == RankOp::Min {
            minmax_stream::<T, true>(&s, kw, kh, stop)
        } else {
            minmax_stream::<T, false>(&s, kw, kh, stop)
        };
    }
    let mut out = vec![T::default(); w * h];
    if fp.is_rect() && op != RankOp::Median {
        let done = if op == RankOp::Min {
            minmax_rect::<T, true>(&s, fp.width(), fp.height(), &mut out, stop)
        } else {
            minmax_rect::<T, false>(&s, fp.width(), fp.height(), &mut out, stop)
        };
        return done.then_some(out);
    }
    let done = match op {
        RankOp::Min | RankOp::Max => {
            let p = pad_plane(src, w, h, fp.reach(), padding, fill);
            if op == RankOp::Min {
                minmax_runs::<T, true>(&p, fp, &mut out, stop)
            } else {
                minmax_runs::<T, false>(&p, fp, &mut out, stop)
            }
        }
        RankOp::Median => median_plane::<T, L>(&s, fp, &mut out, stop, ctmf),
    };
    done.then_some(out)
}

/// Splits interleaved samples into planes.
pub(crate) fn deinterleave<T: Copy + Default>(data: &[T], c: usize) -> Vec<Vec<T>> {
    if c == 1 {
        return vec![data.to_vec()];
    }
    let n = data.len() / c;
    let mut planes = vec![vec![T::default(); n]; c];
    for (i, px) in data.chunks_exact(c).enumerate() {
        for (k, &v) in px.iter().enumerate() {
            planes[k][i] = v;
        }
    }
    planes
}

/// Interleaves planes.
pub(crate) fn interleave<T: Copy + Default>(planes: Vec<Vec<T>>) -> Vec<T> {
    let c = planes.len();
    if c == 1 {
        return planes.into_iter().next().unwrap_or_default();
    }
    let n = planes[0].len();
    let mut out = vec![T::default(); n * c];
    for (i, px) in out.chunks_exact_mut(c).enumerate() {
        for (k, v) in px.iter_mut().enumerate() {
            *v = planes[k][i];
        }
    }
    out
}

/// Rank filter on one 8-bit plane (`w x h`, row-major): the 8-bit kernel behind
/// [`rank_filter`]. `fill` is used where `padding` supplies a constant (zero / constant).
#[allow(clippy::too_many_arguments)]
pub fn rank_filter_u8(
    src: &[u8],
    w: usize,
    h: usize,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
    fill: u8,
    stop: Stop<'_>,
) -> Result<Vec<u8>, KernelError> {
    if src.len() != w * h {
        return Err(KernelError::invalid("image", "plane size mismatch"));
    }
    if w == 0 || h == 0 {
        return Ok(Vec::new());
    }
    let square = footprint.is_rect() && footprint.width() == footprint.height();
    let n = footprint.width();
    let ctmf =
        move |p: &Plane<u8>, y0: usize, o: &mut [u8], ow: usize| median_ctmf_band(p, n, y0, o, ow);
    rank_plane::<u8, 32>(
        src,
        w,
        h,
        op,
        footprint,
        padding,
        fill,
        stop,
        square.then_some(&ctmf as &Ctmf<u8>),
    )
    .ok_or(KernelError::Cancelled)
}

/// Rank filter (see the module doc) of every channel of `img` over `footprint`, samples
/// outside the image given by `padding`.
pub fn rank_filter(
    img: &Image,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let fill_u8 = padding.constant_u8();
    let u8_op = |pl: &[u8], fill: u8| rank_filter_u8(pl, w, h, op, footprint, padding, fill, stop);
    let u8_op = fill_u8.map(|fill| move |pl: &[u8]| u8_op(pl, fill));
    map_planes_u8_or_f32(
        img,
        u8_op.as_ref().map(|f| f as &PlaneOp<u8>),
        &|pl: &[f32]| {
            rank_plane::<f32, 8>(
                pl,
                w,
                h,
                op,
                footprint,
                padding,
                padding.constant(),
                stop,
                None,
            )
            .ok_or(KernelError::Cancelled)
        },
    )
}

/// [`rank_filter`] on an 8-bit image: the same answer (it is one of the input values), in bytes.
/// A `constant` padding value that is not an 8-bit level is refused (use the float image).
pub fn rank_filter8(
    img: &Image8,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let fill = padding
        .constant_u8()
        .ok_or_else(|| KernelError::invalid("value", "is not an 8-bit level k / 255"))?;
    map_planes_u8(img, &|pl: &[u8]| {
        rank_filter_u8(pl, w, h, op, footprint, padding, fill, stop)
    })
}

/// One plane in, one plane out (row-major, `width x height`).
pub(crate) type PlaneOp<'a, T> = dyn Fn(&[T]) -> Result<Vec<T>, KernelError> + 'a;

/// Applies a per-plane operation to every channel of `img` and interleaves the results: on
/// exactly 8-bit data (every sample `k / 255`, see [`to_u8_exact`]) through `u8_op` when one is
/// given, converting back exactly; otherwise through `f32_op`.
pub(crate) fn map_planes_u8_or_f32(
    img: &Image,
    u8_op: Option<&PlaneOp<'_, u8>>,
    f32_op: &PlaneOp<'_, f32>,
) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    if let Some(u8_op) = u8_op
        && let Some(img8) = Image8::from_f32_exact(img)
    {
        return Ok(map_planes_u8(&img8, u8_op)?.to_f32());
    }
    let split;
    let planes: Vec<&[f32]> = if c == 1 {
        vec![img.data()]
    } else {
        split = deinterleave(img.data(), c);
        split.iter().map(|p| p.as_slice()).collect()
    };
    let planes = planes
        .iter()
        .map(|p| f32_op(p))
        .collect::<Result<Vec<_>, _>>()?;
    Image::from_vec(w, h, c, interleave(planes))
}

/// Applies a per-plane operation to every channel of an 8-bit image and interleaves the results.
pub(crate) fn map_planes_u8(img: &Image8, op: &PlaneOp<'_, u8>) -> Result<Image8, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let planes = if c == 1 {
        vec![op(img.data())?]
    } else {
        deinterleave(img.data(), c)
            .iter()
            .map(|p| op(p))
            .collect::<Result<Vec<_>, _>>()?
    };
    Image8::from_vec(w, h, c, interleave(planes))
}

/// Min/max of one plane with pixels outside the image absent (morphology's border): padding
/// with the operation's identity.
pub(crate) fn minmax_absent<T: Sample, const L: usize>(
    src: &[T],
    w: usize,
    h: usize,
    min: bool,
    fp: &Footprint,
    stop: Stop<'_>,
) -> Option<Vec<T>> {
    let (op, fill) = if min {
        (RankOp::Min, T::TOP)
    } else {
        (RankOp::Max, T::BOTTOM)
    };
    rank_plane::<T, L>(src, w, h, op, fp, Padding::Zero, fill, stop, None)
}

/// The obviously-right reference: for every pixel, gather the footprint's samples (padding
/// outside) and sort them.
pub fn rank_filter_naive(
    img: &Image,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
) -> Image {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let offs = footprint.offsets();
    Image::from_fn(w, h, c, |x, y, ch| {
        let mut v: Vec<f32> = offs
            .iter()
            .map(|&(dx, dy)| {
                let sx = source_index(x as isize + dx, w, padding);
                let sy = source_index(y as isize + dy, h, padding);
                match (sx, sy) {
                    (Some(i), Some(j)) => img.get(i, j, ch),
                    _ => padding.constant(),
                }
            })
            .collect();
        v.sort_by(|a, b| a.total_cmp(b));
        match op {
            RankOp::Min => v[0],
            RankOp::Max => v[v.len() - 1],
            RankOp::Median => v[v.len() / 2],
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::filter::footprint::FootprintShape;
    use crate::kernels::testutil::rng;

    fn random_u8_image(w: usize, h: usize, c: usize, levels: u64, seed: u64) -> Image {
        let mut r = rng(seed);
        Image::from_fn(w, h, c, |_, _, _| (r() % levels) as f32 / 255.0)
    }

    fn random_f32_image(w: usize, h: usize, c: usize, seed: u64) -> Image {
        let mut r = rng(seed);
        Image::from_fn(w, h, c, |_, _, _| (r() % 1_000_000) as f32 / 999_983.0)
    }

    /// 0-1 principle: a comparator network selects the median of all inputs iff it does for
    /// every 0-1 input. 64 inputs at a time as bits of a `u64`.
    fn check_network(pairs: &[(usize, usize)], n: usize, mid: usize) {
        let total: u64 = 1 << n;
        let mut base = 0u64;
        while base < total {
            let mut v = vec![0u64; n];
            let lanes = (total - base).min(64);
            for l in 0..lanes {
                let word = base + l;
                for (i, vi) in v.iter_mut().enumerate() {
                    *vi |= ((word >> i) & 1) << l;
                }
            }
            for &(a, b) in pairs {
                assert!(a < n && b < n);
                let (x, y) = (v[a], v[b]);
                v[a] = x & y;
                v[b] = x | y;
            }
            for l in 0..lanes {
                let ones = (base + l).count_ones() as usize;
                // The median (rank mid of n, ascending) is 1 iff more than mid zeros... i.e.
                // iff ones >= n - mid.
                let expect = (ones >= n - mid) as u64;
                assert_eq!((v[mid] >> l) & 1, expect, "input {:b}", base + l);
            }
            base += 64;
        }
    }

    #[test]
    fn median_networks_are_correct() {
        check_network(MED9, 9, 4);
        check_network(MED25, 25, 12);
    }

    #[test]
    fn matches_naive_u8_and_float() {
        let pads = [
            Padding::Replicate,
            Padding::Reflect,
            Padding::Zero,
            Padding::Constant(0.2),
            Padding::Constant(51.0 / 255.0),
            Padding::Symmetric,
            Padding::Circular,
        ];
        let fps = [
            Footprint::square(1).unwrap(),
            Footprint::square(3).unwrap(),
            Footprint::square(5).unwrap(),
            Footprint::square(7).unwrap(),
            Footprint::square(9).unwrap(),
            Footprint::disk(5).unwrap(),
            Footprint::cross(7).unwrap(),
            Footprint::rect(3, 8).unwrap(),
            Footprint::from_mask(
                4,
                3,
                vec![
                    true, false, false, true, false, true, true, false, true, true, false, false,
                ],
                Some((1, 2)),
            )
            .unwrap(),
        ];
        let imgs = [
            random_u8_image(45, 37, 1, 256, 1),
            random_u8_image(40, 70, 3, 5, 2),
            random_f32_image(41, 38, 2, 3),
            random_u8_image(3, 4, 1, 256, 4),
        ];
        let mut k = 0;
        for img in &imgs {
            for fp in &fps {
                for op in [RankOp::Median, RankOp::Min, RankOp::Max] {
                    let pad = pads[k % pads.len()];
                    k += 1;
                    let got = rank_filter(img, op, fp, pad, Stop::never()).unwrap();
                    let want = rank_filter_naive(img, op, fp, pad);
                    assert_eq!(
                        got,
                        want,
                        "{op:?} {}x{} {pad:?} on {}x{}x{}",
                        fp.width(),
                        fp.height(),
                        img.width(),
                        img.height(),
                        img.channels()
                    );
                }
            }
        }
    }

    #[test]
    fn large_windows_use_fast_paths() {
        // van Herk (k > DIRECT_MAX_H) and constant-time median.
        let img = random_u8_image(150, 90, 1, 256, 9);
        for n in [15, 31] {
            let fp = Footprint::square(n).unwrap();
            for op in [RankOp::Median, RankOp::Min, RankOp::Max] {
                let got = rank_filter(&img, op, &fp, Padding::Replicate, Stop::never()).unwrap();
                let want = rank_filter_naive(&img, op, &fp, Padding::Replicate);
                assert_eq!(got, want, "{op:?} {n}");
            }
        }
        let f = random_f32_image(70, 50, 1, 10);
        let fp = Footprint::new(FootprintShape::Disk, 13).unwrap();
        for op in [RankOp::Median, RankOp::Min, RankOp::Max] {
            let got = rank_filter(&f, op, &fp, Padding::Reflect, Stop::never()).unwrap();
            assert_eq!(
                got,
                rank_filter_naive(&f, op, &fp, Padding::Reflect),
                "{op:?}"
            );
        }
    }

    #[test]
    fn cancelled_when_stopped() {
        let flag = std::sync::atomic::AtomicBool::new(true);
        let img = random_u8_image(20, 20, 1, 256, 1);
        let fp = Footprint::square(3).unwrap();
        assert_eq!(
            rank_filter(
                &img,
                RankOp::Median,
                &fp,
                Padding::Replicate,
                Stop::new(&flag)
            ),
            Err(KernelError::Cancelled)
        );
    }

    proptest::proptest! {
        #[test]
        fn min_le_median_le_max(w in 1usize..20, h in 1usize..20, seed in 0u64..1000, n in 0usize..4) {
            let img = random_f32_image(w, h, 1, seed);
            let fp = Footprint::square(2 * n + 1).unwrap();
            let lo = rank_filter(&img, RankOp::Min, &fp, Padding::Replicate, Stop::never()).unwrap();
            let md = rank_filter(&img, RankOp::Median, &fp, Padding::Replicate, Stop::never()).unwrap();
            let hi = rank_filter(&img, RankOp::Max, &fp, Padding::Replicate, Stop::never()).unwrap();
            for ((a, b), c) in lo.data().iter().zip(md.data()).zip(hi.data()) {
                proptest::prop_assert!(a <= b && b <= c);
            }
        }
    }
}

//! The row engine shared by every linear filter of the family.
//!
//! All linear filters here are written as a *correlation* over a padded image `P`:
//!
//! ```text
//! out(x, y) = sum_{j < kh} sum_{i < kw} t[j][i] * P(x + sx + i, y + sy + j)
//! ```
//!
//! where `t` are the correlation taps (a convolution kernel flipped in both axes), `(sx, sy)` the
//! offset of the top-left tap for output `(0, 0)` (zero or negative), and `P(x, y)` the image
//! sample under a [`Padding`] (see `border.rs`). Channels are interleaved and filtered
//! independently: on an interleaved row a horizontal tap step of one pixel is a step of
//! `channels` samples, so no split/merge is needed.
//!
//! Hot loops:
//! - output rows are produced in row bands (one rayon task per band); a band first extends the
//!   source rows it needs with the padding (`extend_row` for interleaved rows), so the inner loops
//!   run without a branch;
//! - the inner loops are register-blocked: [`LANES`] consecutive outputs are accumulated in
//!   registers across all taps (one load and one multiply-add per tap and lane), and the vertical
//!   pass accumulates whole contiguous rows (`out_row += t[j] * row[y + j]`) rather than striding
//!   down columns;
//! - on the [`Isa::Avx2`] tier and wider (detected at run time, see [`crate::kernels::cpu`]) the
//!   same loops are compiled for AVX2 and use fused multiply-adds, so their sums round once per
//!   tap instead of twice (results differ from the scalar tier's in the last bits).

use rayon::prelude::*;

use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu::Isa;
use crate::kernels::{Image, KernelError, Stop};

/// Outputs accumulated together in registers by the inner loops.
const LANES: usize = 64;

#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, acc: f32) -> f32 {
    if FMA { a.mul_add(b, acc) } else { a * b + acc }
}

/// `out[j] = sum_t taps[t] * src[j + t * step]`.
#[inline(always)]
fn corr_1d_impl<const FMA: bool>(src: &[f32], taps: &[f32], step: usize, out: &mut [f32]) {
    let n = out.len();
    if n == 0 {
        return;
    }
    assert!(src.len() >= n + (taps.len().saturating_sub(1)) * step);
    let mut chunks = out.chunks_exact_mut(LANES);
    let mut base = 0;
    for oc in &mut chunks {
        let mut acc = [0f32; LANES];
        for (t, &k) in taps.iter().enumerate() {
            let o = base + t * step;
            let s: &[f32; LANES] = src[o..o + LANES].try_into().unwrap();
            for l in 0..LANES {
                acc[l] = madd::<FMA>(k, s[l], acc[l]);
            }
        }
        oc.copy_from_slice(&acc);
        base += LANES;
    }
    for (j, o) in chunks.into_remainder().iter_mut().enumerate() {
        let mut acc = 0.0;
        for (t, &k) in taps.iter().enumerate() {
            acc = madd::<FMA>(k, src[base + j + t * step], acc);
        }
        *o = acc;
    }
}

/// Mirror symmetry of a tap vector: `taps[t] = taps[n-1-t]` (even) or `-taps[n-1-t]` (odd).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    /// No symmetry.
    None,
    /// `taps[t] == taps[n - 1 - t]` (smoothing kernels).
    Even,
    /// `taps[t] == -taps[n - 1 - t]` (derivative kernels).
    Odd,
}

/// The mirror symmetry of `taps` (exact comparison).
pub fn symmetry(taps: &[f32]) -> Symmetry {
    let n = taps.len();
    let pairs = || (0..n / 2).map(|t| (taps[t], taps[n - 1 - t]));
    if n > 1 && pairs().all(|(a, b)| a == b) {
        Symmetry::Even
    } else if n > 1 && pairs().all(|(a, b)| a == -b) && (n.is_multiple_of(2) || taps[n / 2] == 0.0)
    {
        Symmetry::Odd
    } else {
        Symmetry::None
    }
}

#[inline(always)]
fn pair<const ODD: bool>(a: f32, b: f32) -> f32 {
    if ODD { a - b } else { a + b }
}

/// [`corr_1d_impl`] for mirror-symmetric taps: `taps[t] * (s[t] +- s[n-1-t])`, half the
/// multiplies.
#[inline(always)]
fn corr_1d_sym_impl<const FMA: bool, const ODD: bool>(
    src: &[f32],
    taps: &[f32],
    step: usize,
    out: &mut [f32],
) {
    let n = out.len();
    let nt = taps.len();
    if n == 0 || nt == 0 {
        return;
    }
    assert!(src.len() >= n + (nt - 1) * step);
    let (half, centre) = (nt / 2, (nt % 2 == 1).then(|| taps[nt / 2]));
    let mut chunks = out.chunks_exact_mut(LANES);
    let mut base = 0;
    for oc in &mut chunks {
        let mut acc = [0f32; LANES];
        if let Some(k) = centre {
            let o = base + half * step;
            let s: &[f32; LANES] = src[o..o + LANES].try_into().unwrap();
            for l in 0..LANES {
                acc[l] = k * s[l];
            }
        }
        for (t, &k) in taps[..half].iter().enumerate() {
            let (oa, ob) = (base + t * step, base + (nt - 1 - t) * step);
            let a: &[f32; LANES] = src[oa..oa + LANES].try_into().unwrap();
            let b: &[f32; LANES] = src[ob..ob + LANES].try_into().unwrap();
            for l in 0..LANES {
                acc[l] = madd::<FMA>(k, pair::<ODD>(a[l], b[l]), acc[l]);
            }
        }
        oc.copy_from_slice(&acc);
        base += LANES;
    }
    for (j, o) in chunks.into_remainder().iter_mut().enumerate() {
        let mut acc = 0.0;
        for (t, &k) in taps.iter().enumerate() {
            acc = madd::<FMA>(k, src[base + j + t * step], acc);
        }
        *o = acc;
    }
}

/// `out[j] = sum_t taps[t] * rows[t][j]`.
#[inline(always)]
fn corr_rows_impl<const FMA: bool>(rows: &[&[f32]], taps: &[f32], out: &mut [f32]) {
    let n = out.len();
    assert_eq!(rows.len(), taps.len());
    assert!(rows.iter().all(|r| r.len() >= n));
    let mut chunks = out.chunks_exact_mut(LANES);
    let mut base = 0;
    for oc in &mut chunks {
        let mut acc = [0f32; LANES];
        for (row, &k) in rows.iter().zip(taps) {
            let s: &[f32; LANES] = row[base..base + LANES].try_into().unwrap();
            for l in 0..LANES {
                acc[l] = madd::<FMA>(k, s[l], acc[l]);
            }
        }
        oc.copy_from_slice(&acc);
        base += LANES;
    }
    for (j, o) in chunks.into_remainder().iter_mut().enumerate() {
        let mut acc = 0.0;
        for (row, &k) in rows.iter().zip(taps) {
            acc = madd::<FMA>(k, row[base + j], acc);
        }
        *o = acc;
    }
}

/// Output rows produced together by the column pass of [`correlate_separable`].
pub const V_ROWS: usize = 4;
const V_LANES: usize = 16;

/// `outs[r][j] = sum_i kpad[i + V_ROWS - 1 - r] * rows[i][j]`: `V_ROWS` consecutive outputs of
/// a column filter at once, with `kpad` the taps padded by `V_ROWS - 1` zeros on both sides
/// (`kpad.len() == rows.len() + V_ROWS - 1`).
#[inline(always)]
fn corr_rows_multi_impl<const FMA: bool>(
    rows: &[&[f32]],
    kpad: &[f32],
    outs: &mut [&mut [f32]; V_ROWS],
) {
    let n = outs[0].len();
    assert!(outs.iter().all(|o| o.len() == n));
    assert_eq!(kpad.len(), rows.len() + V_ROWS - 1);
    assert!(rows.iter().all(|r| r.len() >= n));
    let full = n / V_LANES * V_LANES;
    let mut base = 0;
    while base < full {
        let mut acc = [[0f32; V_LANES]; V_ROWS];
        for (i, row) in rows.iter().enumerate() {
            let s: &[f32; V_LANES] = row[base..base + V_LANES].try_into().unwrap();
            let kk: &[f32; V_ROWS] = kpad[i..i + V_ROWS].try_into().unwrap();
            for (r, a) in acc.iter_mut().enumerate() {
                let k = kk[V_ROWS - 1 - r];
                for l in 0..V_LANES {
                    a[l] = madd::<FMA>(k, s[l], a[l]);
                }
            }
        }
        for (o, a) in outs.iter_mut().zip(&acc) {
            o[base..base + V_LANES].copy_from_slice(a);
        }
        base += V_LANES;
    }
    for j in full..n {
        for (r, o) in outs.iter_mut().enumerate() {
            let mut a = 0.0;
            for (i, row) in rows.iter().enumerate() {
                a = madd::<FMA>(kpad[i + V_ROWS - 1 - r], row[j], a);
            }
            o[j] = a;
        }
    }
}

/// `out[j] = sum_r sum_t taps[r * kw + t] * rows[r][j + t * step]`.
#[inline(always)]
fn corr_2d_impl<const FMA: bool>(
    rows: &[&[f32]],
    taps: &[f32],
    kw: usize,
    step: usize,
    out: &mut [f32],
) {
    let n = out.len();
    if n == 0 || kw == 0 {
        return;
    }
    assert_eq!(rows.len() * kw, taps.len());
    assert!(rows.iter().all(|r| r.len() >= n + (kw - 1) * step));
    let mut chunks = out.chunks_exact_mut(LANES);
    let mut base = 0;
    for oc in &mut chunks {
        let mut acc = [0f32; LANES];
        for (row, tr) in rows.iter().zip(taps.chunks_exact(kw)) {
            for (t, &k) in tr.iter().enumerate() {
                let o = base + t * step;
                let s: &[f32; LANES] = row[o..o + LANES].try_into().unwrap();
                for l in 0..LANES {
                    acc[l] = madd::<FMA>(k, s[l], acc[l]);
                }
            }
        }
        oc.copy_from_slice(&acc);
        base += LANES;
    }
    for (j, o) in chunks.into_remainder().iter_mut().enumerate() {
        let mut acc = 0.0;
        for (row, tr) in rows.iter().zip(taps.chunks_exact(kw)) {
            for (t, &k) in tr.iter().enumerate() {
                acc = madd::<FMA>(k, row[base + j + t * step], acc);
            }
        }
        *o = acc;
    }
}

/// Whether the correlations fuse their multiply-adds: on the [`Isa::Avx2`] tier and wider
/// (which have FMA), the loops run compiled for AVX2 with `mul_add`; on the scalar tier they
/// multiply, then add. The tier is capped at AVX2 (AVX-512 measured no faster here).
#[inline]
fn fma_tier() -> Option<Isa> {
    let isa = Isa::Avx2.capped();
    (isa > Isa::Scalar).then_some(isa)
}

/// `out[j] = sum_t taps[t] * src[j + t * step]` (panics when `src` is too short). Mirror
/// symmetric taps take the folded loop.
pub fn correlate_1d(src: &[f32], taps: &[f32], step: usize, out: &mut [f32]) {
    let sym = symmetry(taps);
    if let Some(isa) = fma_tier() {
        return isa.run(
            #[inline(always)]
            || match sym {
                Symmetry::Even => corr_1d_sym_impl::<true, false>(src, taps, step, out),
                Symmetry::Odd => corr_1d_sym_impl::<true, true>(src, taps, step, out),
                Symmetry::None => corr_1d_impl::<true>(src, taps, step, out),
            },
        );
    }
    match sym {
        Symmetry::Even => corr_1d_sym_impl::<false, false>(src, taps, step, out),
        Symmetry::Odd => corr_1d_sym_impl::<false, true>(src, taps, step, out),
        Symmetry::None => corr_1d_impl::<false>(src, taps, step, out),
    }
}

/// `out[j] = sum_t taps[t] * rows[t][j]` (panics when a row is too short).
pub fn correlate_rows(rows: &[&[f32]], taps: &[f32], out: &mut [f32]) {
    match fma_tier() {
        Some(isa) => isa.run(
            #[inline(always)]
            || corr_rows_impl::<true>(rows, taps, out),
        ),
        None => corr_rows_impl::<false>(rows, taps, out),
    }
}

/// `outs[r][j] = sum_t taps[t] * rows[r + t][j]`, `r < V_ROWS` (`rows.len() == taps.len() +
/// V_ROWS - 1`): the column pass of [`correlate_separable`]. (A folded loop for symmetric taps
/// measured slower here than this register-blocked one, so there is none.)
pub fn correlate_columns(rows: &[&[f32]], taps: &[f32], outs: &mut [&mut [f32]; V_ROWS]) {
    let mut kpad = [0f32; 64];
    let n = taps.len() + 2 * (V_ROWS - 1);
    let mut heap;
    let kpad: &mut [f32] = if n <= kpad.len() {
        &mut kpad[..n]
    } else {
        heap = vec![0f32; n];
        &mut heap
    };
    kpad[V_ROWS - 1..V_ROWS - 1 + taps.len()].copy_from_slice(taps);
    correlate_rows_multi(rows, kpad, outs)
}

/// `outs[r][j] = sum_i kpad[i + V_ROWS - 1 - r] * rows[i][j]` (see `corr_rows_multi_impl`).
pub fn correlate_rows_multi(rows: &[&[f32]], kpad: &[f32], outs: &mut [&mut [f32]; V_ROWS]) {
    match fma_tier() {
        Some(isa) => isa.run(
            #[inline(always)]
            || corr_rows_multi_impl::<true>(rows, kpad, outs),
        ),
        None => corr_rows_multi_impl::<false>(rows, kpad, outs),
    }
}

/// `out[j] = sum_r sum_t taps[r * kw + t] * rows[r][j + t * step]` (panics when a row is too
/// short).
pub fn correlate_2d(rows: &[&[f32]], taps: &[f32], kw: usize, step: usize, out: &mut [f32]) {
    match fma_tier() {
        Some(isa) => isa.run(
            #[inline(always)]
            || corr_2d_impl::<true>(rows, taps, kw, step, out),
        ),
        None => corr_2d_impl::<false>(rows, taps, kw, step, out),
    }
}

/// Where a correlation reads: output `(x, y)` combines `P(x + sx + i, y + sy + j)` for taps
/// `i < kw`, `j < kh`, over an `out_w x out_h` output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Horizontal offset of tap 0 (`<= 0` for the usual modes).
    pub sx: isize,
    /// Vertical offset of tap 0.
    pub sy: isize,
    /// Taps per row.
    pub kw: usize,
    /// Taps per column.
    pub kh: usize,
    /// Output width.
    pub out_w: usize,
    /// Output height.
    pub out_h: usize,
}

impl Window {
    /// The centred window of an odd `kw x kh` filter, output as large as the input.
    pub fn centred(w: usize, h: usize, kw: usize, kh: usize) -> Self {
        Window {
            sx: -((kw / 2) as isize),
            sy: -((kh / 2) as isize),
            kw,
            kh,
            out_w: w,
            out_h: h,
        }
    }
}

/// Horizontal extension of the source rows for a window: `left` padded pixels before the row,
/// `right` after.
struct RowExt {
    left: usize,
    right: usize,
}

impl RowExt {
    fn new(w: usize, win: &Window) -> Self {
        let left = (-win.sx).max(0) as usize;
        let last = win.out_w as isize - 1 + win.sx + win.kw as isize - 1;
        let right = (last - (w as isize - 1)).max(0) as usize;
        RowExt { left, right }
    }

    /// Sample offset, in an extended row, of tap 0 for output 0.
    fn origin(&self, win: &Window, c: usize) -> usize {
        (win.sx + self.left as isize) as usize * c
    }

    fn len(&self, w: usize, c: usize) -> usize {
        (self.left + w + self.right) * c
    }

    /// Writes the padded interleaved row into `dst` (length [`RowExt::len`]).
    fn extend(&self, src: &[f32], w: usize, c: usize, padding: Padding, dst: &mut [f32]) {
        dst[self.left * c..(self.left + w) * c].copy_from_slice(src);
        self.fill_borders(dst, w, c, padding, padding.constant());
    }

    /// Fills the `left` and `right` pixels of a padded row whose middle `w` pixels are set,
    /// from the middle by the padding (`constant` where the padding is a constant).
    fn fill_borders(&self, dst: &mut [f32], w: usize, c: usize, padding: Padding, constant: f32) {
        let (l, r) = (self.left, self.right);
        let (left, rest) = dst.split_at_mut(l * c);
        let (mid, right) = rest.split_at_mut(w * c);
        let fill = |dst: &mut [f32], p: isize| match source_index(p, w, padding) {
            Some(s) => dst.copy_from_slice(&mid[s * c..(s + 1) * c]),
            None => dst.fill(constant),
        };
        for k in 0..l {
            fill(&mut left[k * c..(k + 1) * c], k as isize - l as isize);
        }
        for k in 0..r {
            fill(&mut right[k * c..(k + 1) * c], (w + k) as isize);
        }
    }
}

/// The source rows a band of output rows `y0..y1` reads: `(lo, hi, needs_constant)` with
/// `lo..=hi` the range of image rows (empty when `lo > hi`).
fn band_sources(
    y0: usize,
    y1: usize,
    win: &Window,
    h: usize,
    padding: Padding,
) -> (usize, usize, bool) {
    let (mut lo, mut hi, mut constant) = (usize::MAX, 0usize, false);
    let first = y0 as isize + win.sy;
    let last = y1 as isize - 1 + win.sy + win.kh as isize - 1;
    for p in first..=last {
        match source_index(p, h, padding) {
            Some(s) => {
                lo = lo.min(s);
                hi = hi.max(s);
            }
            None => constant = true,
        }
    }
    (lo, hi, constant)
}

/// Rows per band: large enough that the `kh - 1` rows of halo each band recomputes stay a small
/// overhead, small enough that both cores get several bands.
fn band_rows(out_h: usize, kh: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let by_threads = out_h.div_ceil(4 * threads);
    by_threads
        .max(8 * kh.saturating_sub(1))
        .max(16)
        .min(out_h.max(1))
}

fn check_image(img: &Image) -> Result<(), KernelError> {
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid(
            "image",
            "must have at least one pixel",
        ));
    }
    Ok(())
}

/// Output pixels per column tile of [`correlate_separable`] (the chessboard's fused saddle
/// pass tiles its rows the same way, to get the same bits).
pub(crate) const TILE: usize = 512;

/// Output rows per band (rayon task) of [`correlate_separable`].
const BAND_ROWS: usize = 64;

/// Separable correlation over the window `win`: vertical taps `ty` (length `win.kh`), then
/// horizontal taps `tx` (length `win.kw`):
/// `out(x, y) = sum_i tx[i] sum_j ty[j] P(x + sx + i, y + sy + j)`.
///
/// Work is split in row bands (one rayon task each) and, within a band, column tiles of
/// [`TILE`] output pixels, so the working set stays in L2 whatever the image width. For a tile,
/// the padded source rows `P(x0 + sx .. x1 + sx + kw - 1, p)` are gathered once each (borders by
/// the padding, a plain copy inside) into a ring buffer; the column pass produces [`V_ROWS`]
/// rows at once from `kh + V_ROWS - 1` ring rows (each loaded vector feeds up to `V_ROWS`
/// multiply-adds), and the row pass runs on each result into the output. Because the padding is
/// applied to the source before both passes, the result is the 2-D correlation with the
/// outer-product kernel under any padding, exactly as defined.
pub fn correlate_separable(
    img: &Image,
    tx: &[f32],
    ty: &[f32],
    win: &Window,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_image(img)?;
    assert_eq!(tx.len(), win.kw);
    assert_eq!(ty.len(), win.kh);
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let out_row = win.out_w * c;
    let mut out = Image::zeros(win.out_w, win.out_h, c);
    if out_row == 0 || win.out_h == 0 {
        return Ok(out);
    }
    let (kw, kh) = (win.kw, win.kh);
    let nr = kh + V_ROWS - 1;
    let ring = nr + V_ROWS;
    let tile = TILE.min(win.out_w);
    let seg_max = (tile + kw - 1) * c;
    let cv = padding.constant();
    // Short bands: the source rows of a band (re-read once per column tile) stay in cache.
    let band = BAND_ROWS.min(win.out_h.next_multiple_of(V_ROWS));
    out.data_mut()
        .par_chunks_mut(band * out_row)
        .enumerate()
        .try_for_each_init(
            || {
                (
                    vec![0f32; ring * seg_max],
                    vec![0f32; V_ROWS * seg_max],
                    Vec::new(),
                )
            },
            |(rbuf, vbuf, cmap): &mut (Vec<f32>, Vec<f32>, Vec<Option<usize>>), (bi, chunk)| {
                stop.check()?;
                let y0 = bi * band;
                let nrows = chunk.len() / out_row;
                for x0 in (0..win.out_w).step_by(tile) {
                    let x1 = (x0 + tile).min(win.out_w);
                    let seg_px = x1 - x0 + kw - 1;
                    let seg = seg_px * c;
                    let p0 = x0 as isize + win.sx;
                    cmap.clear();
                    cmap.extend((0..seg_px).map(|k| source_index(p0 + k as isize, w, padding)));
                    // Pixels k in ka..kb of the segment lie inside the image: one copy; the
                    // few others through the padding map.
                    let ka = (-p0).clamp(0, seg_px as isize) as usize;
                    let kb = (w as isize - p0).clamp(ka as isize, seg_px as isize) as usize;
                    let gather = |dst: &mut [f32], py: isize| match source_index(py, h, padding) {
                        None => dst.fill(cv),
                        Some(sy) => {
                            let src = img.row(sy);
                            if kb > ka {
                                let a = (p0 + ka as isize) as usize * c;
                                dst[ka * c..kb * c].copy_from_slice(&src[a..a + (kb - ka) * c]);
                            }
                            for k in (0..ka).chain(kb..seg_px) {
                                let d = &mut dst[k * c..(k + 1) * c];
                                match cmap[k] {
                                    Some(sx) => d.copy_from_slice(&src[sx * c..(sx + 1) * c]),
                                    None => d.fill(cv),
                                }
                            }
                        }
                    };
                    let first = y0 as isize + win.sy;
                    let mut next = first; // next padded row to gather
                    for g in (0..nrows).step_by(V_ROWS) {
                        let top = first + g as isize;
                        while next < top + nr as isize {
                            let slot = next.rem_euclid(ring as isize) as usize;
                            gather(&mut rbuf[slot * seg_max..slot * seg_max + seg], next);
                            next += 1;
                        }
                        {
                            let rb: &[f32] = rbuf;
                            let refs: Vec<&[f32]> = (0..nr)
                                .map(|j| {
                                    let slot =
                                        (top + j as isize).rem_euclid(ring as isize) as usize;
                                    &rb[slot * seg_max..slot * seg_max + seg]
                                })
                                .collect();
                            let mut it = vbuf.chunks_exact_mut(seg_max);
                            let mut outs: [&mut [f32]; V_ROWS] = std::array::from_fn(|_| {
                                &mut it.next().expect("V_ROWS rows")[..seg]
                            });
                            correlate_columns(&refs, ty, &mut outs);
                        }
                        let valid = V_ROWS.min(nrows - g);
                        for (r, v) in vbuf.chunks_exact(seg_max).take(valid).enumerate() {
                            let orow = &mut chunk[(g + r) * out_row..(g + r + 1) * out_row];
                            correlate_1d(&v[..seg], tx, c, &mut orow[x0 * c..x1 * c]);
                        }
                    }
                }
                Ok(())
            },
        )?;
    Ok(out)
}

/// Dense 2-D correlation with row-major taps `t` (`win.kh` rows of `win.kw`) over the window:
/// `out(x, y) = sum_j sum_i t[j * kw + i] P(x + sx + i, y + sy + j)`.
///
/// Row bands: each band extends the source rows it needs once, then every output row is
/// accumulated in registers across all `kw * kh` taps.
pub fn correlate_dense(
    img: &Image,
    taps: &[f32],
    win: &Window,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_image(img)?;
    assert_eq!(taps.len(), win.kw * win.kh);
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let ext = RowExt::new(w, win);
    let ext_len = ext.len(w, c);
    let origin = ext.origin(win, c);
    let out_row = win.out_w * c;
    let mut out = Image::zeros(win.out_w, win.out_h, c);
    if out_row == 0 || win.out_h == 0 {
        return Ok(out);
    }
    let band = band_rows(win.out_h, win.kh);
    out.data_mut()
        .par_chunks_mut(band * out_row)
        .enumerate()
        .try_for_each_init(Vec::new, |ebuf: &mut Vec<f32>, (bi, chunk)| {
            stop.check()?;
            let y0 = bi * band;
            let y1 = y0 + chunk.len() / out_row;
            let (lo, hi, _) = band_sources(y0, y1, win, h, padding);
            let nsrc = if lo <= hi { hi - lo + 1 } else { 0 };
            ebuf.clear();
            ebuf.resize((nsrc + 1) * ext_len, 0.0);
            let (erows, econst) = ebuf.split_at_mut(nsrc * ext_len);
            econst.fill(padding.constant());
            for (k, er) in erows.chunks_exact_mut(ext_len).enumerate() {
                ext.extend(img.row(lo + k), w, c, padding, er);
            }
            let erows: &[f32] = erows;
            let econst: &[f32] = econst;
            let mut refs: Vec<&[f32]> = Vec::with_capacity(win.kh);
            for (dy, orow) in chunk.chunks_exact_mut(out_row).enumerate() {
                // Per output row: a band of a large kernel can take seconds.
                stop.check()?;
                let y = (y0 + dy) as isize + win.sy;
                refs.clear();
                refs.extend((0..win.kh).map(|j| {
                    let r = match source_index(y + j as isize, h, padding) {
                        Some(s) => &erows[(s - lo) * ext_len..(s - lo + 1) * ext_len],
                        None => econst,
                    };
                    &r[origin..]
                }));
                correlate_2d(&refs, taps, win.kw, c, orow);
            }
            Ok(())
        })?;
    Ok(out)
}

/// The slow reference for both engines: the definition, sample by sample.
pub fn correlate_reference(img: &Image, taps: &[f32], win: &Window, padding: Padding) -> Image {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    Image::from_fn(win.out_w, win.out_h, c, |x, y, ch| {
        let mut acc = 0.0f64;
        for j in 0..win.kh {
            for i in 0..win.kw {
                let px = x as isize + win.sx + i as isize;
                let py = y as isize + win.sy + j as isize;
                let v = match (source_index(px, w, padding), source_index(py, h, padding)) {
                    (Some(sx), Some(sy)) => img.get(sx, sy, ch),
                    _ => padding.constant(),
                };
                acc += f64::from(taps[j * win.kw + i]) * f64::from(v);
            }
        }
        acc as f32
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::noise;

    const PADS: [Padding; 6] = [
        Padding::Zero,
        Padding::Constant(0.7),
        Padding::Replicate,
        Padding::Circular,
        Padding::Reflect,
        Padding::Symmetric,
    ];

    fn max_diff(a: &Image, b: &Image) -> f32 {
        assert_eq!(a.dims(), b.dims());
        a.data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn row_kernels_match_scalar_sums() {
        let src: Vec<f32> = (0..300).map(|i| ((i * 37) % 23) as f32 - 11.0).collect();
        let taps = [0.5, -1.0, 2.0, 0.25];
        for n in [0, 1, 63, 64, 65, 200] {
            let mut out = vec![0.0; n];
            correlate_1d(&src, &taps, 3, &mut out);
            for (j, o) in out.iter().enumerate() {
                let e: f32 = taps
                    .iter()
                    .enumerate()
                    .map(|(t, k)| k * src[j + 3 * t])
                    .sum();
                assert!((o - e).abs() < 1e-4, "n {n} j {j}");
            }
            let rows: Vec<&[f32]> = (0..4).map(|t| &src[t * 7..]).collect();
            correlate_rows(&rows, &taps, &mut out);
            for (j, o) in out.iter().enumerate() {
                let e: f32 = taps
                    .iter()
                    .enumerate()
                    .map(|(t, k)| k * src[t * 7 + j])
                    .sum();
                assert!((o - e).abs() < 1e-4);
            }
            let rows2: Vec<&[f32]> = (0..2).map(|r| &src[r * 11..]).collect();
            correlate_2d(&rows2, &taps, 2, 2, &mut out);
            for (j, o) in out.iter().enumerate() {
                let e = taps[0] * src[j]
                    + taps[1] * src[j + 2]
                    + taps[2] * src[11 + j]
                    + taps[3] * src[11 + j + 2];
                assert!((o - e).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn folded_loops_match_plain_sums() {
        let src: Vec<f32> = (0..400)
            .map(|i| ((i * 53) % 29) as f32 * 0.1 - 1.0)
            .collect();
        for taps in [
            vec![0.1, 0.3, 0.5, 0.3, 0.1],
            vec![-1.0, 0.0, 1.0],
            vec![0.25, 0.25],
            vec![-0.5, -1.0, 1.0, 0.5],
            vec![0.2, 0.7, -0.1],
        ] {
            let nt = taps.len();
            for n in [5, 64, 100, 130] {
                let mut out = vec![0.0; n];
                correlate_1d(&src, &taps, 2, &mut out);
                for (j, o) in out.iter().enumerate() {
                    let e: f32 = taps
                        .iter()
                        .enumerate()
                        .map(|(t, k)| k * src[j + 2 * t])
                        .sum();
                    assert!((o - e).abs() < 1e-4, "{taps:?} n {n}");
                }
                let rows: Vec<&[f32]> = (0..nt + V_ROWS - 1).map(|i| &src[i * 9..]).collect();
                let mut buf = vec![0.0; V_ROWS * n];
                {
                    let mut it = buf.chunks_exact_mut(n);
                    let mut outs: [&mut [f32]; V_ROWS] =
                        std::array::from_fn(|_| it.next().unwrap());
                    correlate_columns(&rows, &taps, &mut outs);
                }
                for (r, o) in buf.chunks_exact(n).enumerate() {
                    for (j, v) in o.iter().enumerate() {
                        let e: f32 = taps
                            .iter()
                            .enumerate()
                            .map(|(t, k)| k * rows[r + t][j])
                            .sum();
                        assert!((v - e).abs() < 1e-4, "{taps:?} n {n} r {r}");
                    }
                }
            }
        }
        assert_eq!(symmetry(&[1.0, 2.0, 1.0]), Symmetry::Even);
        assert_eq!(symmetry(&[-1.0, 0.0, 1.0]), Symmetry::Odd);
        assert_eq!(symmetry(&[-1.0, 0.5, 1.0]), Symmetry::None);
        assert_eq!(symmetry(&[1.0]), Symmetry::None);
    }

    #[test]
    fn engines_match_reference_for_every_padding_and_window() {
        let img = noise(13, 9, 2, 3);
        let tx = [0.2, -0.5, 1.0, 0.3];
        let ty = [0.6, 0.1, -0.4];
        let taps: Vec<f32> = ty
            .iter()
            .flat_map(|a| tx.iter().map(move |b| a * b))
            .collect();
        for pad in PADS {
            for (sx, sy, ow, oh) in [
                (-1, -1, 13, 9),
                (0, 0, 10, 7),
                (-3, -2, 16, 11),
                (-20, -15, 60, 40),
            ] {
                let win = Window {
                    sx,
                    sy,
                    kw: 4,
                    kh: 3,
                    out_w: ow,
                    out_h: oh,
                };
                let r = correlate_reference(&img, &taps, &win, pad);
                let s = correlate_separable(&img, &tx, &ty, &win, pad, Stop::never()).unwrap();
                let d = correlate_dense(&img, &taps, &win, pad, Stop::never()).unwrap();
                assert!(
                    max_diff(&r, &s) < 1e-5,
                    "{pad:?} {win:?}: sep {}",
                    max_diff(&r, &s)
                );
                assert!(
                    max_diff(&r, &d) < 1e-5,
                    "{pad:?} {win:?}: dense {}",
                    max_diff(&r, &d)
                );
            }
        }
    }

    #[test]
    fn tall_images_use_several_bands() {
        let img = noise(70, 300, 1, 9);
        let tx = [0.25, 0.5, 0.25];
        let taps: Vec<f32> = tx
            .iter()
            .flat_map(|a| tx.iter().map(move |b| a * b))
            .collect();
        let win = Window::centred(70, 300, 3, 3);
        let r = correlate_reference(&img, &taps, &win, Padding::Reflect);
        let s = correlate_separable(&img, &tx, &tx, &win, Padding::Reflect, Stop::never()).unwrap();
        let d = correlate_dense(&img, &taps, &win, Padding::Reflect, Stop::never()).unwrap();
        assert!(max_diff(&r, &s) < 1e-5);
        assert!(max_diff(&r, &d) < 1e-5);
    }

    #[test]
    fn wide_images_use_several_tiles() {
        let img = noise(1100, 6, 2, 4);
        let tx = [0.1, 0.2, 0.4, -0.3, 0.6];
        let ty = [0.5, -0.25, 0.75];
        let taps: Vec<f32> = ty
            .iter()
            .flat_map(|a| tx.iter().map(move |b| a * b))
            .collect();
        for pad in [Padding::Circular, Padding::Constant(0.4), Padding::Reflect] {
            let win = Window {
                sx: -3,
                sy: -1,
                kw: 5,
                kh: 3,
                out_w: 1103,
                out_h: 7,
            };
            let r = correlate_reference(&img, &taps, &win, pad);
            let s = correlate_separable(&img, &tx, &ty, &win, pad, Stop::never()).unwrap();
            assert!(max_diff(&r, &s) < 1e-5, "{pad:?}");
        }
    }

    #[test]
    fn a_raised_stop_cancels() {
        let flag = std::sync::atomic::AtomicBool::new(true);
        let img = noise(8, 8, 1, 1);
        let win = Window::centred(8, 8, 3, 3);
        let e = correlate_separable(
            &img,
            &[1.0; 3],
            &[1.0; 3],
            &win,
            Padding::Zero,
            Stop::new(&flag),
        );
        assert_eq!(e.unwrap_err(), KernelError::Cancelled);
    }
}

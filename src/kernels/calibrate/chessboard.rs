//! Inner corners of a chessboard: saddle points, grid growing, ordering, sub-pixel refinement.
//!
//! 1. **Saddle response.** The gray image's Hessian at scale `sigma` (Gaussian second
//!    derivatives); an X-junction of the board is a saddle, `det H = I_xx I_yy - I_xy^2 < 0`,
//!    and `S = max(0, -det H)` peaks there. Candidates are local maxima of `S` within a 7 x 7
//!    neighbourhood above `1 %` of the image's largest `S` (contrast-relative, so lighting
//!    changes across the board lower the bar rather than hide corners).
//! 2. **X test.** The smoothed image is read on a ring of radius `ring` around each candidate
//!    (16 samples); an X-junction of two lines is point-symmetric and alternates dark / light four
//!    times: the samples thresholded at their mean must change sign exactly 4 times around the
//!    ring (radius `max(3, 2.5 sigma)` px), agree with their opposite sample at 10 of 16 angles
//!    (samples next to an edge may flip when the saddle is off by a fraction of a pixel) and span
//!    a contrast of at least a tenth of the image's range.
//! 3. **Grid growing.** From a seed candidate, its nearest neighbour `a` and the nearest `b` at
//!    60 to 120 degrees from it are grid steps `(1, 0)` and `(0, 1)`; the 3 x 3 grid
//!    `s + i a + j b` (`i, j` in `-1..=1`) must match candidates within 30 % of the step. Then
//!    whole rows and columns are added on each of the four sides: each node of the new line is
//!    predicted from the last two lines (`2 p - p_back`) or three (`3 p - 3 p_1 + p_2`, which
//!    follows perspective and lens curvature), and the line is accepted when every node finds an
//!    unused candidate within 30 % of the local spacing. Growing stops when no side grows; the
//!    board is found when the grid is exactly `cols x rows` (either way round), and a grid that
//!    outgrows the pattern is dropped. Up to 30 seeds are tried per scale, strongest response
//!    first; the first match wins. The board's outer edge has no X-junctions, so the grid stops
//!    at the inner corners by itself.
//! 4. **Order.** Rows hold `cols` corners. Of the orderings that do, those whose row step `a` and
//!    column step `b` satisfy `a_x b_y - a_y b_x > 0` (rows run clockwise into columns on screen:
//!    "row by row, left to right, top to bottom" for an upright board) are kept, and of those the
//!    one whose first square (corners `0, 1, cols, cols + 1`) is black, as OpenCV orders boards
//!    with one odd side (the order is then fixed to the board itself: a stereo pair agrees);
//!    when colour cannot decide (both sides odd or even) the first corner is the one nearest the
//!    image's top-left (smallest `x + y`).
//! 5. **Sub-pixel.** OpenCV's `cornerSubPix`: at the true corner `q`, every gradient `g_i` in the
//!    window is orthogonal to `p_i - q`, so `q` solves `sum w_i g_i g_i^T q = sum w_i g_i g_i^T p_i`
//!    with Gaussian weights `w = exp(-(dx^2 + dy^2) / win^2)` over a `(2 win + 1)^2` window
//!    (bilinear samples of the unsmoothed image, border replicated, central-difference gradients),
//!    iterated from the saddle until the step is under `eps` (or `max_iterations`); a corner that
//!    wanders more than `win` from its start keeps the start.

use nalgebra::Matrix3;

use rayon::prelude::*;

use crate::kernels::border::source_index;
use crate::kernels::filter::derivative::gaussian_derivative_taps;
#[cfg(any(test, doc))]
use crate::kernels::filter::derivative::hessian;
#[cfg(any(test, doc))]
use crate::kernels::filter::gaussian::gaussian_blur;
use crate::kernels::filter::gaussian::{check_sigma, gaussian_kernel_1d, gaussian_radius};
use crate::kernels::filter::separable::{V_ROWS, correlate_1d, correlate_rows_multi};
use crate::kernels::fresh::Fresh;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Padding, Stop};

/// Inner corners per row or column: at least 2 and 3 (a pattern of 2 x 2 inner corners is a
/// 3 x 3-square board; the smaller side at least 2, the larger at least 3 so the order is
/// defined).
pub const PATTERN_SIDE: Range = Range::int(2, 64);
/// Half-size of the sub-pixel window (OpenCV's `winSize`): the window is `2 win + 1` square.
pub const SUBPIX_WINDOW: Range = Range::int(1, 32);
/// Sub-pixel iterations.
pub const SUBPIX_ITERATIONS: Range = Range::int(1, 100);
/// Saddle scale (px).
pub const SIGMA: Range = Range::closed(0.5, 8.0);

/// Settings of [`find_chessboard`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChessboardParams {
    /// Inner corners per row.
    pub cols: usize,
    /// Inner corners per column.
    pub rows: usize,
    /// Scale of the saddle response (px); the detector also tries twice this when the first
    /// scale finds no board (blur, large squares).
    pub sigma: f64,
    /// Sub-pixel window half-size (OpenCV's `winSize`; 11 is its calibration sample's).
    pub subpix_window: usize,
    /// Sub-pixel iteration cap (OpenCV's sample: 30).
    pub subpix_iterations: usize,
    /// Sub-pixel convergence: stop when a step is under this (px; OpenCV's sample: 0.001).
    pub subpix_eps: f64,
}

impl ChessboardParams {
    /// Defaults for a pattern of `cols x rows` inner corners.
    pub fn new(cols: usize, rows: usize) -> Self {
        Self {
            cols,
            rows,
            sigma: 1.5,
            subpix_window: 11,
            subpix_iterations: 30,
            subpix_eps: 0.001,
        }
    }
}

/// Checks a pattern size (field `pattern`).
pub fn check_pattern(cols: usize, rows: usize) -> Result<(), KernelError> {
    let ok = |v: usize| PATTERN_SIDE.contains(v as f64);
    if !ok(cols) || !ok(rows) || cols.max(rows) < 3 {
        return Err(KernelError::invalid(
            "pattern",
            format!(
                "[{cols}, {rows}] cannot be a chessboard's inner corners: each side must be 2 to 64 and one at least 3"
            ),
        ));
    }
    Ok(())
}

/// A saddle candidate.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    p: [f64; 2],
    s: f32,
}

/// Bilinear sample with the border replicated.
#[inline]
fn sample(img: &Image, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width() as isize, img.height() as isize);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as isize, y0 as isize);
    let at = |xi: isize, yi: isize| {
        let xi = xi.clamp(0, w - 1) as usize;
        let yi = yi.clamp(0, h - 1) as usize;
        f64::from(img.data()[yi * w as usize + xi])
    };
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
    let bot = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
    top * (1.0 - fy) + bot * fy
}

/// The 16 directions of the X test's ring, `(cos, sin)` of `2 pi k / 16`.
fn ring_directions() -> [[f64; 2]; 16] {
    std::array::from_fn(|k| {
        let a = std::f64::consts::TAU * k as f64 / 16.0;
        [a.cos(), a.sin()]
    })
}

/// The X test of step 2.
fn is_x_corner(
    smooth: &Image,
    p: [f64; 2],
    ring: f64,
    min_contrast: f64,
    dirs: &[[f64; 2]; 16],
) -> bool {
    const N: usize = 16;
    let mut v = [0.0; N];
    for (s, d) in v.iter_mut().zip(dirs) {
        *s = sample(smooth, p[0] + ring * d[0], p[1] + ring * d[1]);
    }
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &x| {
        (a.0.min(x), a.1.max(x))
    });
    if hi - lo < min_contrast {
        return false;
    }
    let mean = v.iter().sum::<f64>() / N as f64;
    let b: Vec<bool> = v.iter().map(|&x| x > mean).collect();
    let changes = (0..N).filter(|&k| b[k] != b[(k + 1) % N]).count();
    let symmetric = (0..N).filter(|&k| b[k] == b[(k + N / 2) % N]).count();
    changes == 4 && symmetric >= 10
}

/// Output pixels per column tile of the saddle pass: [`correlate_separable`]'s tile, so the
/// horizontal taps see the same split of each row into register blocks and remainders and the
/// maps are bit for bit those of [`hessian`] and [`gaussian_blur`].
///
/// [`correlate_separable`]: crate::kernels::filter::separable::correlate_separable
const SADDLE_TILE: usize = crate::kernels::filter::separable::TILE;
/// Output rows per rayon task of the saddle pass (15 tasks on a 640 x 480 image).
const SADDLE_BAND: usize = 32;

/// What the candidates are found on, at one scale.
struct SaddleMaps {
    /// `S = max(I_xy^2 - I_xx I_yy, 0)`, row-major.
    s: Vec<f32>,
    /// The gray image blurred at the same scale (the X test samples it).
    smooth: Image,
    /// The largest `S`.
    smax: f32,
    /// The gray image's smallest and largest values ([`Image::min_max`]).
    lo: f32,
    hi: f32,
}

/// A saddle-pass worker's buffers: the ring of gathered source rows, the three column
/// passes' `V_ROWS` rows, the four row-pass outputs of a tile, the tile's source columns.
type SaddleScratch = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<Option<usize>>);

/// The Hessian's three planes and the blur at scale `sigma` (reflect padding), fused: one
/// gather of each tile's padded source rows feeds the three column passes (Gaussian, first and
/// second derivative; the Gaussian one serves both `I_xx` and the blur), the four row passes
/// run on each result row while it is in L1, and only `S` and the blur are written. The taps,
/// the column-pass and row-pass functions and the tiles are [`hessian`]'s and
/// [`gaussian_blur`]'s, so the maps equal theirs exactly (tested) on every tier. Row bands in
/// parallel.
fn saddle_maps(gray: &Image, sigma: f32, stop: Stop<'_>) -> Result<SaddleMaps, KernelError> {
    check_sigma("sigma", sigma)?;
    let (w, h) = gray.dims();
    let r = gaussian_radius(sigma).max(1);
    debug_assert_eq!(
        r,
        gaussian_radius(sigma),
        "sigma >= 0.5: the blur's radius too"
    );
    let g = gaussian_kernel_1d(sigma, r);
    let d1 = gaussian_derivative_taps(sigma, r, 1);
    let d2 = gaussian_derivative_taps(sigma, r, 2);
    let k = g.len();
    // The column taps padded by V_ROWS - 1 zeros on both sides (`correlate_columns`'s form).
    let padded = |t: &[f32]| {
        let mut p = vec![0f32; k + 2 * (V_ROWS - 1)];
        p[V_ROWS - 1..V_ROWS - 1 + k].copy_from_slice(t);
        p
    };
    let (kg, kd1, kd2) = (padded(&g), padded(&d1), padded(&d2));
    let nr = k + V_ROWS - 1;
    let ring = nr + V_ROWS;
    let tile = SADDLE_TILE.min(w);
    let seg_max = tile + k - 1;
    let half = (k / 2) as isize;
    let padding = Padding::Reflect;
    let mut s = Fresh::<f32>::new(w * h);
    let mut sm = Fresh::<f32>::new(w * h);
    let band = SADDLE_BAND.min(h);
    let parts = s
        .par_chunks_mut(band * w)
        .zip(sm.par_chunks_mut(band * w))
        .enumerate()
        .map_init(
            || {
                (
                    vec![0f32; ring * seg_max],
                    vec![0f32; 3 * V_ROWS * seg_max],
                    vec![0f32; 4 * tile],
                    Vec::new(),
                )
            },
            |(rbuf, vbuf, hbuf, cmap): &mut SaddleScratch, (bi, (s_out, sm_out))| {
                stop.check()?;
                let y0 = bi * band;
                let nrows = s_out.len() / w;
                let mut lanes = [0f32; 16];
                for x0 in (0..w).step_by(tile) {
                    let x1 = (x0 + tile).min(w);
                    let tw = x1 - x0;
                    let seg = tw + k - 1;
                    let p0 = x0 as isize - half;
                    cmap.clear();
                    cmap.extend((0..seg).map(|i| source_index(p0 + i as isize, w, padding)));
                    // Pixels ka..kb of the segment lie inside the image: one copy.
                    let ka = (-p0).clamp(0, seg as isize) as usize;
                    let kb = (w as isize - p0).clamp(ka as isize, seg as isize) as usize;
                    let gather = |dst: &mut [f32], py: isize| {
                        // Reflect padding never supplies a constant.
                        let sy = source_index(py, h, padding).unwrap_or(0);
                        let src = gray.row(sy);
                        if kb > ka {
                            let a = (p0 + ka as isize) as usize;
                            dst[ka..kb].copy_from_slice(&src[a..a + (kb - ka)]);
                        }
                        for i in (0..ka).chain(kb..seg) {
                            dst[i] = src[cmap[i].unwrap_or(0)];
                        }
                    };
                    let first = y0 as isize - half;
                    let mut next = first;
                    for gi in (0..nrows).step_by(V_ROWS) {
                        let top = first + gi as isize;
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
                            for taps in [&kg, &kd1, &kd2] {
                                let mut outs: [&mut [f32]; V_ROWS] = std::array::from_fn(|_| {
                                    &mut it.next().expect("3 V_ROWS rows")[..seg]
                                });
                                correlate_rows_multi(&refs, taps, &mut outs);
                            }
                        }
                        let (hxx, rest) = hbuf.split_at_mut(tile);
                        let (hsm, rest) = rest.split_at_mut(tile);
                        let (hxy, hyy) = rest.split_at_mut(tile);
                        for rr in 0..V_ROWS.min(nrows - gi) {
                            let vg = &vbuf[rr * seg_max..rr * seg_max + seg];
                            let vd1 = &vbuf[(V_ROWS + rr) * seg_max..][..seg];
                            let vd2 = &vbuf[(2 * V_ROWS + rr) * seg_max..][..seg];
                            correlate_1d(vg, &d2, 1, &mut hxx[..tw]);
                            correlate_1d(vg, &g, 1, &mut hsm[..tw]);
                            correlate_1d(vd1, &d1, 1, &mut hxy[..tw]);
                            correlate_1d(vd2, &g, 1, &mut hyy[..tw]);
                            // S into hxx (vectorised), its maximum on 16 lanes, then both
                            // rows out.
                            for ((a, &b), &c) in
                                hxx[..tw].iter_mut().zip(&hxy[..tw]).zip(&hyy[..tw])
                            {
                                *a = (b * b - *a * c).max(0.0);
                            }
                            let mut chunks = hxx[..tw].chunks_exact(16);
                            for ch in &mut chunks {
                                for (l, &v) in lanes.iter_mut().zip(ch) {
                                    *l = if v > *l { v } else { *l };
                                }
                            }
                            for &v in chunks.remainder() {
                                lanes[0] = if v > lanes[0] { v } else { lanes[0] };
                            }
                            let o = (gi + rr) * w + x0;
                            for (d, &v) in s_out[o..o + tw].iter_mut().zip(&hxx[..tw]) {
                                d.write(v);
                            }
                            for (d, &v) in sm_out[o..o + tw].iter_mut().zip(&hsm[..tw]) {
                                d.write(v);
                            }
                        }
                    }
                }
                let m = lanes
                    .into_iter()
                    .fold(0f32, |a, v| if v > a { v } else { a });
                let rows = &gray.data()[y0 * w..(y0 + nrows) * w];
                let (lo, hi) = min_max16(rows);
                Ok((m, lo, hi))
            },
        )
        .collect::<Result<Vec<_>, KernelError>>()?;
    // SAFETY: the bands cover both buffers and every band wrote each of its pixels (every
    // tile, every row).
    let (s, sm) = unsafe { (s.assume_init(), sm.assume_init()) };
    let smooth = Image::from_vec(w, h, 1, sm).expect("w x h samples");
    let (smax, lo, hi) = parts.iter().fold(
        (0f32, f32::INFINITY, f32::NEG_INFINITY),
        |(m, lo, hi), &(pm, plo, phi)| {
            (
                m.max(pm),
                if plo < lo { plo } else { lo },
                if phi > hi { phi } else { hi },
            )
        },
    );
    Ok(SaddleMaps {
        s,
        smooth,
        smax,
        lo,
        hi,
    })
}

/// The smallest and largest of `v`, NaN skipped ([`Image::min_max`]'s loop: 16 lanes of plain
/// comparisons, so it vectorises).
fn min_max16(v: &[f32]) -> (f32, f32) {
    const L: usize = 16;
    let (mut lo, mut hi) = ([f32::INFINITY; L], [f32::NEG_INFINITY; L]);
    let chunks = v.chunks_exact(L);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..L {
            lo[i] = if c[i] < lo[i] { c[i] } else { lo[i] };
            hi[i] = if c[i] > hi[i] { c[i] } else { hi[i] };
        }
    }
    for (i, &x) in rest.iter().enumerate() {
        lo[i] = if x < lo[i] { x } else { lo[i] };
        hi[i] = if x > hi[i] { x } else { hi[i] };
    }
    (
        lo.into_iter()
            .fold(f32::INFINITY, |a, x| if x < a { x } else { a }),
        hi.into_iter()
            .fold(f32::NEG_INFINITY, |a, x| if x > a { x } else { a }),
    )
}

/// `out[i] = max(src[i..i + 7])` (vectorised; `src.len() >= out.len() + 6`).
#[inline]
fn max7(src: &[f32], out: &mut [f32]) {
    let n = out.len();
    let src = &src[..n + 6];
    for (i, o) in out.iter_mut().enumerate() {
        let mut m = src[i];
        for &v in &src[i + 1..i + 7] {
            m = if v > m { v } else { m };
        }
        *o = m;
    }
}

/// Whether any `s[i] > thr` is also `>= m[i]` (its 7 x 7 maximum): a pixel that can be a
/// candidate.
#[inline]
fn any_peak(s: &[f32; 16], m: &[f32; 16], thr: f32) -> bool {
    s.iter()
        .zip(m)
        .fold(false, |a, (&v, &mx)| a | ((v > thr) & (v >= mx)))
}

/// Output rows per rayon task of the candidate search.
const CANDIDATE_BAND: usize = 24;

/// Saddle candidates at scale `sigma` (steps 1 and 2), in raster order then sorted by
/// response: row bands searched in parallel (each pixel's test is independent), joined in
/// order.
fn candidates(
    gray: &Image,
    sigma: f64,
    stop: Stop<'_>,
) -> Result<(Vec<Candidate>, Image), KernelError> {
    let SaddleMaps {
        s,
        smooth,
        smax,
        lo,
        hi,
    } = saddle_maps(gray, sigma as f32, stop)?;
    let (w, h) = gray.dims();
    if !(smax > 0.0) {
        return Ok((Vec::new(), smooth));
    }
    let thr = 0.01 * smax;
    let r = 3isize;
    let ring = (2.5 * sigma).max(3.0);
    let min_contrast = 0.1 * f64::from(hi - lo);
    let dirs = ring_directions();
    let border = (ring.ceil() as usize + 1).max(r as usize);
    let (ya, yb) = (border, h.saturating_sub(border));
    let (xa, xb) = (border, w.saturating_sub(border));
    if ya >= yb || xa >= xb {
        return Ok((Vec::new(), smooth));
    }
    let s = &s[..];
    let smooth_ref = &smooth;
    let bands: Vec<Vec<Candidate>> = (ya..yb)
        .step_by(CANDIDATE_BAND)
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|y0| -> Result<Vec<Candidate>, KernelError> {
            // Only a pixel above the threshold that equals its 7 x 7 maximum can be a
            // candidate: the maxima of the band's rows (7 wide, then 7 high, vectorised) pick
            // the few that take the exact test.
            let y1 = (y0 + CANDIDATE_BAND).min(yb);
            let n = xb - xa;
            let mut hm = vec![0f32; (y1 - y0 + 6) * n];
            for (k, out) in hm.chunks_exact_mut(n).enumerate() {
                let y = y0 + k - 3;
                max7(&s[y * w + xa - 3..], out);
            }
            let mut vm = vec![0f32; n];
            let mut out = Vec::new();
            for y in y0..y1 {
                stop.check()?;
                let k = y - y0;
                vm.copy_from_slice(&hm[k * n..(k + 1) * n]);
                for d in 1..7 {
                    for (m, &v) in vm.iter_mut().zip(&hm[(k + d) * n..(k + d + 1) * n]) {
                        *m = if v > *m { v } else { *m };
                    }
                }
                let row = &s[y * w + xa..y * w + xb];
                let mut hit = |i: usize| {
                    if row[i] > thr && row[i] >= vm[i] {
                        let c = candidate_at(
                            s,
                            w,
                            xa + i,
                            y,
                            thr,
                            ring,
                            min_contrast,
                            &dirs,
                            smooth_ref,
                        );
                        out.extend(c);
                    }
                };
                let full = n / 16 * 16;
                for i0 in (0..full).step_by(16) {
                    let (sv, mv) = (&row[i0..i0 + 16], &vm[i0..i0 + 16]);
                    if any_peak(sv.try_into().unwrap(), mv.try_into().unwrap(), thr) {
                        (i0..i0 + 16).for_each(&mut hit);
                    }
                }
                (full..n).for_each(&mut hit);
            }
            Ok(out)
        })
        .collect::<Result<_, _>>()?;
    let mut out: Vec<Candidate> = bands.into_iter().flatten().collect();
    out.sort_by(|a, b| b.s.total_cmp(&a.s));
    out.truncate(4000);
    Ok((out, smooth))
}

/// The candidate at pixel `(x, y)` of the saddle map `s` (width `w`; `(x, y)` at least 3 px
/// inside): a strict 7 x 7 maximum above `thr` (ties go to the top-left), refined by a
/// quadratic fit to within half a pixel, that passes the X test.
#[allow(clippy::too_many_arguments)]
#[inline]
fn candidate_at(
    s: &[f32],
    w: usize,
    x: usize,
    y: usize,
    thr: f32,
    ring: f64,
    min_contrast: f64,
    dirs: &[[f64; 2]; 16],
    smooth: &Image,
) -> Option<Candidate> {
    let r = 3isize;
    let v = s[y * w + x];
    if v <= thr {
        return None;
    }
    for dy in -r..=r {
        let row = &s[(y as isize + dy) as usize * w + x - r as usize..][..2 * r as usize + 1];
        for (i, &q) in row.iter().enumerate() {
            let dx = i as isize - r;
            if dx == 0 && dy == 0 {
                continue;
            }
            // Ties broken towards the top-left so a plateau keeps one maximum.
            if q > v || (q == v && (dy < 0 || (dy == 0 && dx < 0))) {
                return None;
            }
        }
    }
    // Quadratic peak refinement of S (within half a pixel).
    let at = |dx: isize, dy: isize| {
        f64::from(s[(y as isize + dy) as usize * w + (x as isize + dx) as usize])
    };
    let (c, l, rr, u, d) = (at(0, 0), at(-1, 0), at(1, 0), at(0, -1), at(0, 1));
    let ox = {
        let den = l - 2.0 * c + rr;
        if den < 0.0 {
            (0.5 * (l - rr) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let oy = {
        let den = u - 2.0 * c + d;
        if den < 0.0 {
            (0.5 * (u - d) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let p = [x as f64 + ox, y as f64 + oy];
    is_x_corner(smooth, p, ring, min_contrast, dirs).then_some(Candidate { p, s: v })
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn norm(a: [f64; 2]) -> f64 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

fn nearest(cands: &[Candidate], used: &[bool], q: [f64; 2], radius: f64) -> Option<usize> {
    // Squared distances: the same order without a square root per candidate.
    let mut best = None;
    let mut bd = radius * radius;
    for (k, c) in cands.iter().enumerate() {
        let (dx, dy) = (c.p[0] - q[0], c.p[1] - q[1]);
        let d = dx * dx + dy * dy;
        if d < bd && !used[k] {
            bd = d;
            best = Some(k);
        }
    }
    best
}

/// A grid of positions, `g[row][col]`, and the candidate each came from.
type Nodes = Vec<Vec<([f64; 2], Option<usize>)>>;

/// The 3 x 3 seed grid around candidate `s` (step 3).
fn seed_grid(cands: &[Candidate], s: usize, used: &mut [bool]) -> Option<Nodes> {
    let p0 = cands[s].p;
    let mut near: Vec<(f64, usize)> = cands
        .iter()
        .enumerate()
        .filter(|&(k, _)| k != s)
        .map(|(k, c)| (norm(sub(c.p, p0)), k))
        .collect();
    if near.len() > 8 {
        near.select_nth_unstable_by(8, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near.truncate(8);
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let &(da, a) = near.first()?;
    let va = sub(cands[a].p, p0);
    let &(db, b) = near.iter().skip(1).find(|&&(d, k)| {
        let vb = sub(cands[k].p, p0);
        let cos = (va[0] * vb[0] + va[1] * vb[1]) / (da * d);
        cos.abs() < 0.5 && d < 2.0 * da
    })?;
    let vb = sub(cands[b].p, p0);
    let tol = 0.3 * da.min(db);
    used[s] = true;
    let mut g: Nodes = Vec::new();
    for j in -1..=1 {
        let mut row = Vec::new();
        for i in -1..=1 {
            let q = [
                p0[0] + i as f64 * va[0] + j as f64 * vb[0],
                p0[1] + i as f64 * va[1] + j as f64 * vb[1],
            ];
            let k = if (i, j) == (0, 0) {
                Some(s)
            } else {
                nearest(cands, used, q, tol)
            };
            let k = k?;
            used[k] = true;
            row.push((cands[k].p, Some(k)));
        }
        g.push(row);
    }
    Some(g)
}

/// The next line beyond `lines[last]` predicted from the last two or three lines (linear, or
/// quadratic when three are known), matched to candidates: `None` unless every node is one.
fn extend(
    cands: &[Candidate],
    used: &mut [bool],
    lines: &[Vec<([f64; 2], Option<usize>)>],
) -> Option<Vec<([f64; 2], Option<usize>)>> {
    let n = lines.len();
    let len = lines[0].len();
    let mut out = Vec::with_capacity(len);
    let mut found = 0;
    let mut taken = Vec::new();
    for c in 0..len {
        let e = lines[n - 1][c].0;
        let e1 = lines[n - 2][c].0;
        let step = norm(sub(e, e1));
        let q = if n >= 3 {
            let e2 = lines[n - 3][c].0;
            [
                3.0 * e[0] - 3.0 * e1[0] + e2[0],
                3.0 * e[1] - 3.0 * e1[1] + e2[1],
            ]
        } else {
            [2.0 * e[0] - e1[0], 2.0 * e[1] - e1[1]]
        };
        // The local spacing along the line, for the tolerance too.
        let along = if c + 1 < len {
            norm(sub(lines[n - 1][c + 1].0, e))
        } else {
            norm(sub(e, lines[n - 1][c - 1].0))
        };
        match nearest(cands, used, q, 0.3 * step.min(along)) {
            Some(k) => {
                used[k] = true;
                taken.push(k);
                found += 1;
                out.push((cands[k].p, Some(k)));
            }
            None => out.push((q, None)),
        }
    }
    if found == len {
        Some(out)
    } else {
        for k in taken {
            used[k] = false;
        }
        None
    }
}

fn transpose(g: &Nodes) -> Nodes {
    (0..g[0].len())
        .map(|c| g.iter().map(|row| row[c]).collect())
        .collect()
}

/// Step 3: grows whole rows and columns from the seed's 3 x 3 grid while they match; `None`
/// when the grid outgrows the pattern.
fn grow(cands: &[Candidate], s: usize, cols: usize, rows: usize) -> Option<Nodes> {
    let mut used = vec![false; cands.len()];
    let mut g = seed_grid(cands, s, &mut used)?;
    let big = cols.max(rows);
    loop {
        let mut added = false;
        // Bottom, top, then the same on the transposed grid (right, left).
        for side in 0..4 {
            let mut t = if side < 2 { g.clone() } else { transpose(&g) };
            if side % 2 == 1 {
                t.reverse();
            }
            if let Some(line) = extend(cands, &mut used, &t) {
                t.push(line);
                if side % 2 == 1 {
                    t.reverse();
                }
                g = if side < 2 { t } else { transpose(&t) };
                added = true;
            }
            if g.len() > big || g[0].len() > big {
                return None;
            }
        }
        if !added {
            break;
        }
    }
    Some(g)
}

/// The grid as `rows x cols` points when it has the pattern's size (either way round).
fn extract(g: &Nodes, cols: usize, rows: usize) -> Option<Vec<Vec<[f64; 2]>>> {
    let (h, w) = (g.len(), g[0].len());
    let pts = |g: &Nodes| g.iter().map(|r| r.iter().map(|n| n.0).collect()).collect();
    if (w, h) == (cols, rows) {
        Some(pts(g))
    } else if (w, h) == (rows, cols) {
        Some(pts(&transpose(g)))
    } else {
        None
    }
}

/// Step 4: the documented order of a `rows x cols` grid.
fn order(mut g: Vec<Vec<[f64; 2]>>, smooth: &Image) -> Vec<[f64; 2]> {
    let cross = |g: &Vec<Vec<[f64; 2]>>| {
        let a = sub(g[0][1], g[0][0]);
        let b = sub(g[1][0], g[0][0]);
        a[0] * b[1] - a[1] * b[0]
    };
    if cross(&g) < 0.0 {
        for row in g.iter_mut() {
            row.reverse();
        }
    }
    let (rows, cols) = (g.len(), g[0].len());
    let mut options: Vec<Vec<[f64; 2]>> = Vec::new();
    let flat: Vec<[f64; 2]> = g.iter().flatten().copied().collect();
    let mut rot = flat.clone();
    rot.reverse();
    options.push(flat);
    options.push(rot);
    if rows == cols {
        // Quarter turns keep rows of `cols` and the handedness.
        let n = rows;
        let turn = |v: &Vec<[f64; 2]>| -> Vec<[f64; 2]> {
            // New (r, c) = old (n - 1 - c, r).
            (0..n)
                .flat_map(|r| (0..n).map(move |c| (r, c)))
                .map(|(r, c)| v[(n - 1 - c) * n + r])
                .collect()
        };
        let t0 = turn(&options[0]);
        let t1 = turn(&options[1]);
        options.push(t0);
        options.push(t1);
    }
    let first_square = |v: &Vec<[f64; 2]>| {
        let q = [v[0], v[1], v[cols], v[cols + 1]];
        let c = [
            (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4.0,
            (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4.0,
        ];
        sample(smooth, c[0], c[1])
    };
    let second_square = |v: &Vec<[f64; 2]>| {
        let q = [v[1], v[2], v[cols + 1], v[cols + 2]];
        let c = [
            (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4.0,
            (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4.0,
        ];
        sample(smooth, c[0], c[1])
    };
    // Black first square where colour decides (the first square darker than its neighbour).
    let dark: Vec<bool> = options
        .iter()
        .map(|v| cols < 3 || first_square(v) < second_square(v))
        .collect();
    let decided = dark.iter().any(|&d| d) && !dark.iter().all(|&d| d);
    let mut best: Option<(usize, f64)> = None;
    for (k, v) in options.iter().enumerate() {
        if decided && !dark[k] {
            continue;
        }
        let key = v[0][0] + v[0][1];
        if best.is_none_or(|(_, b)| key < b) {
            best = Some((k, key));
        }
    }
    options.swap_remove(best.map_or(0, |b| b.0))
}

/// Step 5 on `img` (gray): OpenCV's `cornerSubPix` with window half-size `win`. The corners
/// are refined in parallel (each on its own); per iteration the `(2 win + 3)^2` bilinear samples
/// are blended from `2 win + 4` horizontally interpolated rows (each row serves two sample rows,
/// the same sums as sampling each point on its own) and the window's terms are formed a row at
/// a time before they are summed in raster order, so every corner is the serial loop's to the
/// bit.
pub fn corner_subpix(
    img: &Image,
    corners: &mut [[f64; 2]],
    win: usize,
    max_iterations: usize,
    eps: f64,
) {
    let n = 2 * win + 1;
    let mut mask = vec![0.0; n * n];
    for i in 0..n {
        let y = (i as f64 - win as f64) / win as f64;
        for j in 0..n {
            let x = (j as f64 - win as f64) / win as f64;
            mask[i * n + j] = (-y * y).exp() * (-x * x).exp();
        }
    }
    let mask = &mask[..];
    corners.par_iter_mut().with_min_len(4).for_each_init(
        || SubpixScratch::new(win),
        |scr, c| *c = refine_corner(img, *c, win, mask, max_iterations, eps, scr),
    );
}

/// Buffers of one [`refine_corner`] worker.
struct SubpixScratch {
    /// `b + 1` rows of `b` horizontally interpolated samples (`b = 2 win + 3`).
    rows: Vec<f64>,
    /// The `b x b` bilinear samples (OpenCV's `getRectSubPix`).
    buf: Vec<f64>,
    /// One window row's terms: `g_x^2 m`, `g_x g_y m`, `g_y^2 m` and the two right-hand terms.
    terms: [Vec<f64>; 5],
    /// Source columns of the `b + 1` samples of a row (border replicated).
    cols: Vec<usize>,
}

impl SubpixScratch {
    fn new(win: usize) -> Self {
        let (n, b) = (2 * win + 1, 2 * win + 3);
        Self {
            rows: vec![0.0; (b + 1) * b],
            buf: vec![0.0; b * b],
            terms: std::array::from_fn(|_| vec![0.0; n]),
            cols: vec![0; b + 1],
        }
    }
}

/// One corner of [`corner_subpix`] from `start`.
fn refine_corner(
    img: &Image,
    start: [f64; 2],
    win: usize,
    mask: &[f64],
    max_iterations: usize,
    eps: f64,
    scr: &mut SubpixScratch,
) -> [f64; 2] {
    let n = 2 * win + 1;
    let b = n + 2;
    let (w, h) = (img.width() as f64, img.height() as f64);
    let (iw, ih) = (img.width() as isize, img.height() as isize);
    let d = img.data();
    let mut q = start;
    for _ in 0..max_iterations {
        // getRectSubPix: buf(i, j) = img(q + (j - (b - 1) / 2, i - (b - 1) / 2)), bilinear:
        // row(r, j) = img(x0 + j, y0 + r) (1 - fx) + img(x0 + j + 1, y0 + r) fx, then
        // buf(i, j) = row(i, j) (1 - fy) + row(i + 1, j) fy.
        let half = (b as f64 - 1.0) / 2.0;
        let (ox, oy) = (q[0] - half, q[1] - half);
        let (fx0, fy0) = (ox.floor(), oy.floor());
        let (fx, fy) = (ox - fx0, oy - fy0);
        let (gx0, gy0) = (1.0 - fx, 1.0 - fy);
        let (x0, y0) = (fx0 as isize, fy0 as isize);
        let inside = x0 >= 0 && x0 + (b as isize) < iw;
        if !inside {
            for (j, c) in scr.cols.iter_mut().enumerate() {
                *c = (x0 + j as isize).clamp(0, iw - 1) as usize;
            }
        }
        for (r, out) in scr.rows.chunks_exact_mut(b).enumerate() {
            let yi = (y0 + r as isize).clamp(0, ih - 1) as usize;
            let src = &d[yi * iw as usize..(yi + 1) * iw as usize];
            if inside {
                let src = &src[x0 as usize..x0 as usize + b + 1];
                for (j, o) in out.iter_mut().enumerate() {
                    *o = f64::from(src[j]) * gx0 + f64::from(src[j + 1]) * fx;
                }
            } else {
                for (j, o) in out.iter_mut().enumerate() {
                    let (c0, c1) = (scr.cols[j], scr.cols[j + 1]);
                    *o = f64::from(src[c0]) * gx0 + f64::from(src[c1]) * fx;
                }
            }
        }
        for i in 0..b {
            let (top, bot) = (
                &scr.rows[i * b..(i + 1) * b],
                &scr.rows[(i + 1) * b..(i + 2) * b],
            );
            for ((o, &t), &u) in scr.buf[i * b..(i + 1) * b].iter_mut().zip(top).zip(bot) {
                *o = t * gy0 + u * fy;
            }
        }
        let (mut a, mut bb, mut cc, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let [txx, txy, tyy, t1, t2] = &mut scr.terms;
        for i in 0..n {
            let py = i as f64 - win as f64;
            let k0 = (i + 1) * b + 1;
            let (up, mid, down) = (
                &scr.buf[k0 - b..k0 - b + n],
                &scr.buf[k0 - 1..k0 + n + 1],
                &scr.buf[k0 + b..k0 + b + n],
            );
            let m = &mask[i * n..(i + 1) * n];
            for j in 0..n {
                let gx = mid[j + 2] - mid[j];
                let gy = down[j] - up[j];
                let (gxx, gxy, gyy) = (gx * gx * m[j], gx * gy * m[j], gy * gy * m[j]);
                let px = j as f64 - win as f64;
                txx[j] = gxx;
                txy[j] = gxy;
                tyy[j] = gyy;
                t1[j] = gxx * px + gxy * py;
                t2[j] = gxy * px + gyy * py;
            }
            for j in 0..n {
                a += txx[j];
                bb += txy[j];
                cc += tyy[j];
                b1 += t1[j];
                b2 += t2[j];
            }
        }
        let det = a * cc - bb * bb;
        if !(det.abs() > f64::EPSILON * f64::EPSILON) {
            break;
        }
        let s = 1.0 / det;
        let nq = [
            q[0] + cc * s * b1 - bb * s * b2,
            q[1] - bb * s * b1 + a * s * b2,
        ];
        let err = (nq[0] - q[0]).powi(2) + (nq[1] - q[1]).powi(2);
        q = nq;
        if q[0] < 0.0 || q[0] >= w || q[1] < 0.0 || q[1] >= h || err <= eps * eps {
            break;
        }
    }
    if (q[0] - start[0]).abs() > win as f64
        || (q[1] - start[1]).abs() > win as f64
        || !(q[0].is_finite() && q[1].is_finite())
    {
        q = start;
    }
    q
}

/// Finds the board (module docs): `Some(corners)` (`cols x rows`, row by row in the documented
/// order, sub-pixel) or `None` when it is not in the image. `img` may have any channels (their
/// mean is used). Errors: a pattern size that cannot be a chessboard (`pattern`), parameters out
/// of range, an empty image, cancellation.
pub fn find_chessboard(
    img: &Image,
    params: &ChessboardParams,
    stop: Stop<'_>,
) -> Result<Option<Vec<[f64; 2]>>, KernelError> {
    check_pattern(params.cols, params.rows)?;
    SIGMA.check("sigma", params.sigma)?;
    SUBPIX_WINDOW.check("subpix_window", params.subpix_window)?;
    SUBPIX_ITERATIONS.check("subpix_iterations", params.subpix_iterations)?;
    if img.pixels() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let gray = if img.channels() == 1 {
        std::borrow::Cow::Borrowed(img)
    } else {
        std::borrow::Cow::Owned(img.to_gray_mean())
    };
    let n = params.cols * params.rows;
    for sigma in [params.sigma, 2.0 * params.sigma] {
        let (cands, smooth) = candidates(&gray, sigma, stop)?;
        if cands.len() < n {
            continue;
        }
        for s in 0..cands.len().min(30) {
            stop.check()?;
            let g = grow(&cands, s, params.cols, params.rows);
            let Some(g) = g else { continue };
            let Some(g) = extract(&g, params.cols, params.rows) else {
                continue;
            };
            let mut corners = order(g, &smooth);
            corner_subpix(
                &gray,
                &mut corners,
                params.subpix_window,
                params.subpix_iterations,
                params.subpix_eps,
            );
            return Ok(Some(corners));
        }
    }
    Ok(None)
}

/// A synthetic chessboard image: `squares_x x squares_y` squares of `side` px, warped by the
/// homography `h` (board plane in px -> image), antialiased by 4 x 4 supersampling, black
/// squares `lo`, white `hi`; the board's outer square at `(0, 0)` is black. For tests and the
/// route's examples.
pub fn render_chessboard(
    width: usize,
    height: usize,
    squares: [usize; 2],
    side: f64,
    h: &Matrix3<f64>,
    lo: f32,
    hi: f32,
) -> Image {
    let inv = h.try_inverse().unwrap_or_else(Matrix3::identity);
    let margin = side;
    let (bw, bh) = (squares[0] as f64 * side, squares[1] as f64 * side);
    Image::from_fn(width, height, 1, |x, y, _| {
        let mut acc = 0.0;
        for sy in 0..4 {
            for sx in 0..4 {
                let px = x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5;
                let py = y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5;
                let v = inv * nalgebra::Vector3::new(px, py, 1.0);
                let (u, w) = (v[0] / v[2], v[1] / v[2]);
                let val = if u < -margin || w < -margin || u > bw + margin || w > bh + margin {
                    0.5 * (lo + hi)
                } else if u < 0.0 || w < 0.0 || u >= bw || w >= bh {
                    hi
                } else {
                    let (i, j) = ((u / side).floor() as i64, (w / side).floor() as i64);
                    if (i + j) % 2 == 0 { lo } else { hi }
                };
                acc += val;
            }
        }
        acc / 16.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::calibrate::camera::rodrigues;
    use nalgebra::Vector3;

    /// A board of 10 x 7 squares (9 x 6 inner corners) of 30 px seen in perspective.
    fn view(tilt: f64) -> (Image, Matrix3<f64>) {
        let r = rodrigues(&Vector3::new(tilt, -0.6 * tilt, 0.15));
        let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0);
        // Board plane (px units of the board) at depth 700 px-units, centred.
        let c = Vector3::new(-150.0, -105.0, 700.0);
        let m = Matrix3::from_columns(&[
            r.column(0).into_owned(),
            r.column(1).into_owned(),
            r * Vector3::new(0.0, 0.0, 0.0) + c,
        ]);
        let h = k * m;
        (render_chessboard(640, 480, [10, 7], 30.0, &h, 0.1, 0.9), h)
    }

    fn truth(h: &Matrix3<f64>) -> Vec<[f64; 2]> {
        (1..7)
            .flat_map(|j| (1..10).map(move |i| (i, j)))
            .map(|(i, j)| {
                let v = h * Vector3::new(i as f64 * 30.0, j as f64 * 30.0, 1.0);
                [v[0] / v[2], v[1] / v[2]]
            })
            .collect()
    }

    #[test]
    fn synthetic_board_corners_to_a_tenth_of_a_pixel() {
        for tilt in [0.0, 0.3, -0.45] {
            let (img, h) = view(tilt);
            let found = find_chessboard(&img, &ChessboardParams::new(9, 6), Stop::never())
                .unwrap()
                .expect("found");
            let t = truth(&h);
            // The board's (0, 0) square is black, so our order is the rendering's, from (1, 1).
            let err = found
                .iter()
                .zip(&t)
                .map(|(a, b)| norm(sub(*a, *b)))
                .fold(0.0, f64::max);
            println!("tilt {tilt}: max error {err:.4} px");
            assert!(err < 0.1, "tilt {tilt}: {err}");
        }
    }

    #[test]
    fn robust_to_blur_noise_and_a_lighting_ramp() {
        let (img, h) = view(0.25);
        let blurred = gaussian_blur(&img, 2.0, Padding::Reflect, Stop::never()).unwrap();
        let mut rng = crate::kernels::geometry::rng::Rng::new(3);
        let lit = Image::from_fn(640, 480, 1, |x, y, _| {
            let gain = 0.35 + 0.65 * (x as f32 / 640.0);
            blurred.get(x, y, 0) * gain + 0.02 * rng.normal() as f32
        });
        let found = find_chessboard(&lit, &ChessboardParams::new(9, 6), Stop::never())
            .unwrap()
            .expect("found");
        let err = found
            .iter()
            .zip(&truth(&h))
            .map(|(a, b)| norm(sub(*a, *b)))
            .sum::<f64>()
            / 54.0;
        println!("mean error {err:.4} px");
        assert!(err < 0.15);
    }

    #[test]
    fn no_board_and_wrong_pattern_are_not_found() {
        let flat = Image::filled(200, 150, 1, 0.5);
        assert_eq!(
            find_chessboard(&flat, &ChessboardParams::new(9, 6), Stop::never()).unwrap(),
            None
        );
        let (img, _) = view(0.2);
        assert_eq!(
            find_chessboard(&img, &ChessboardParams::new(8, 6), Stop::never()).unwrap(),
            None
        );
        assert!(matches!(
            find_chessboard(&img, &ChessboardParams::new(1, 6), Stop::never()),
            Err(KernelError::Invalid { .. })
        ));
        assert!(matches!(
            find_chessboard(&img, &ChessboardParams::new(2, 2), Stop::never()),
            Err(KernelError::Invalid { .. })
        ));
    }

    /// cornerSubPix converges to an exact corner from a start 2 px off.
    #[test]
    fn subpix_converges_to_the_true_corner() {
        let (img, h) = view(0.1);
        let t = truth(&h);
        let mut c: Vec<[f64; 2]> = t.iter().map(|p| [p[0] + 1.5, p[1] - 1.2]).collect();
        corner_subpix(&img, &mut c, 5, 30, 0.001);
        let err = c
            .iter()
            .zip(&t)
            .map(|(a, b)| norm(sub(*a, *b)))
            .fold(0.0, f64::max);
        assert!(err < 0.1, "{err}");
    }

    /// The saddle map and blur as they were computed before the fused pass: the three Hessian
    /// planes and the blur as four separable correlations, then `S` pixel by pixel.
    fn saddle_reference(gray: &Image, sigma: f32) -> (Vec<f32>, Image) {
        let hes = hessian(gray, sigma, Padding::Reflect, Stop::never()).unwrap();
        let smooth = gaussian_blur(gray, sigma, Padding::Reflect, Stop::never()).unwrap();
        let s = (hes
            .ixx
            .data()
            .iter()
            .zip(hes.iyy.data())
            .zip(hes.ixy.data()))
        .map(|((&a, &c), &b)| (b * b - a * c).max(0.0))
        .collect();
        (s, smooth)
    }

    /// The fused pass equals the four correlations bit for bit: odd sizes, one pixel, images
    /// narrower than the kernel, more than one column tile (with a remainder), several bands.
    #[test]
    fn saddle_maps_equal_the_hessian_and_blur_exactly() {
        use crate::kernels::testutil::noise;
        let (board, _) = view(0.3);
        let sizes = [
            (1, 1),
            (2, 3),
            (7, 300),
            (65, 33),
            (513, 41),
            (1030, 37),
            (600, 70),
        ];
        for (i, &(w, h)) in sizes.iter().enumerate() {
            let img = if w <= 640 && h <= 480 && i % 2 == 0 {
                Image::from_fn(w, h, 1, |x, y, _| board.get(x + 640 - w, y + 480 - h, 0))
            } else {
                noise(w, h, 1, 40 + i as u64)
            };
            for sigma in [0.5f32, 1.5, 3.0, 8.0] {
                let m = saddle_maps(&img, sigma, Stop::never()).unwrap();
                let (s, smooth) = saddle_reference(&img, sigma);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&m.s), bits(&s), "{w}x{h} sigma {sigma}: S");
                assert_eq!(m.smooth.dims(), smooth.dims());
                assert_eq!(
                    bits(m.smooth.data()),
                    bits(smooth.data()),
                    "{w}x{h} {sigma}"
                );
                let smax = s.iter().fold(0f32, |a, &v| a.max(v));
                assert_eq!(m.smax.to_bits(), smax.to_bits(), "{w}x{h} sigma {sigma}");
                assert_eq!((m.lo, m.hi), img.min_max(), "{w}x{h}");
            }
        }
    }

    /// The corner refinement as it was written first: one corner after the other, each
    /// bilinear sample on its own.
    fn corner_subpix_reference(
        img: &Image,
        corners: &mut [[f64; 2]],
        win: usize,
        max_iterations: usize,
        eps: f64,
    ) {
        let n = 2 * win + 1;
        let mut mask = vec![0.0; n * n];
        for i in 0..n {
            let y = (i as f64 - win as f64) / win as f64;
            for j in 0..n {
                let x = (j as f64 - win as f64) / win as f64;
                mask[i * n + j] = (-y * y).exp() * (-x * x).exp();
            }
        }
        let b = n + 2;
        let mut buf = vec![0.0; b * b];
        let (w, h) = (img.width() as f64, img.height() as f64);
        for c in corners.iter_mut() {
            let start = *c;
            let mut q = start;
            for _ in 0..max_iterations {
                let half = (b as f64 - 1.0) / 2.0;
                let (ox, oy) = (q[0] - half, q[1] - half);
                let (fx0, fy0) = (ox.floor(), oy.floor());
                let (fx, fy) = (ox - fx0, oy - fy0);
                let (iw, ih) = (img.width() as isize, img.height() as isize);
                let d = img.data();
                let at = |xi: isize, yi: isize| {
                    f64::from(
                        d[yi.clamp(0, ih - 1) as usize * iw as usize
                            + xi.clamp(0, iw - 1) as usize],
                    )
                };
                for i in 0..b {
                    let yi = fy0 as isize + i as isize;
                    for j in 0..b {
                        let xi = fx0 as isize + j as isize;
                        let top = at(xi, yi) * (1.0 - fx) + at(xi + 1, yi) * fx;
                        let bot = at(xi, yi + 1) * (1.0 - fx) + at(xi + 1, yi + 1) * fx;
                        buf[i * b + j] = top * (1.0 - fy) + bot * fy;
                    }
                }
                let (mut a, mut bb, mut cc, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for i in 0..n {
                    let py = i as f64 - win as f64;
                    for j in 0..n {
                        let m = mask[i * n + j];
                        let k = (i + 1) * b + j + 1;
                        let gx = buf[k + 1] - buf[k - 1];
                        let gy = buf[k + b] - buf[k - b];
                        let (gxx, gxy, gyy) = (gx * gx * m, gx * gy * m, gy * gy * m);
                        let px = j as f64 - win as f64;
                        a += gxx;
                        bb += gxy;
                        cc += gyy;
                        b1 += gxx * px + gxy * py;
                        b2 += gxy * px + gyy * py;
                    }
                }
                let det = a * cc - bb * bb;
                if !(det.abs() > f64::EPSILON * f64::EPSILON) {
                    break;
                }
                let s = 1.0 / det;
                let nq = [
                    q[0] + cc * s * b1 - bb * s * b2,
                    q[1] - bb * s * b1 + a * s * b2,
                ];
                let err = (nq[0] - q[0]).powi(2) + (nq[1] - q[1]).powi(2);
                q = nq;
                if q[0] < 0.0 || q[0] >= w || q[1] < 0.0 || q[1] >= h || err <= eps * eps {
                    break;
                }
            }
            if (q[0] - start[0]).abs() > win as f64
                || (q[1] - start[1]).abs() > win as f64
                || !(q[0].is_finite() && q[1].is_finite())
            {
                q = start;
            }
            *c = q;
        }
    }

    /// The parallel, row-shared refinement equals the serial one to the bit: starts inside,
    /// on and beyond every border, windows of 1 to 11, one-pixel and tiny images.
    #[test]
    fn subpix_equals_the_serial_reference_exactly() {
        use crate::kernels::testutil::noise;
        let (board, h) = view(0.2);
        let mut starts: Vec<[f64; 2]> =
            truth(&h).iter().map(|p| [p[0] + 0.7, p[1] - 1.1]).collect();
        starts.extend([
            [0.0, 0.0],
            [639.4, 479.9],
            [-3.0, 200.0],
            [320.0, 478.5],
            [2.5, 3.5],
        ]);
        let small = noise(9, 7, 1, 5);
        let one = Image::filled(1, 1, 1, 0.25);
        for (img, pts) in [
            (&board, starts.clone()),
            (&small, vec![[4.0, 3.0], [0.5, 6.5], [8.9, 0.1]]),
            (&one, vec![[0.0, 0.0], [0.3, 0.7]]),
        ] {
            for win in [1, 2, 5, 11] {
                let mut ours = pts.clone();
                let mut want = pts.clone();
                corner_subpix(img, &mut ours, win, 30, 0.001);
                corner_subpix_reference(img, &mut want, win, 30, 0.001);
                let bits = |v: &[[f64; 2]]| {
                    v.iter()
                        .map(|p| [p[0].to_bits(), p[1].to_bits()])
                        .collect::<Vec<_>>()
                };
                assert_eq!(
                    bits(&ours),
                    bits(&want),
                    "{}x{} win {win}",
                    img.width(),
                    img.height()
                );
            }
        }
    }
}

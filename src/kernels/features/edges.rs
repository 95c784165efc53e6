//! Canny edge detection, following OpenCV's `Canny` step by step.
//!
//! 1. Optional Gaussian smoothing (`sigma`; OpenCV has none, the caller blurs first).
//! 2. 3x3 Sobel gradient (`I_x`, `I_y`, OpenCV scale) with replicated borders, as OpenCV. The
//!    image is scaled by 255 first, so for 8-bit data (`v / 255`) the gradients are the exact
//!    integers OpenCV computes on the `u8` image.
//! 3. Magnitude `|I_x| + |I_y|` (L1, OpenCV's default) or `sqrt(I_x^2 + I_y^2)` (`l2_gradient`).
//! 4. Non-maximum suppression over four directions quantised at 22.5 and 67.5 degrees with
//!    OpenCV's fixed-point tangent (`tan 22.5 ~ 13573 / 2^15`): a pixel is kept when its
//!    magnitude exceeds `low` and is a maximum against its two neighbours across the edge
//!    (strictly against the left/up neighbour, `>=` against the right/down one, strictly against
//!    both diagonal ones, exactly as OpenCV; magnitudes outside the image are 0).
//! 5. Hysteresis: kept pixels above `high` seed edges, which grow through 8-connected kept
//!    pixels.
//!
//! Thresholds are in the units of the input image's gradient magnitude: for an image in
//! `[0, 1]` decoded from 8 bits, OpenCV's `threshold1/2` divided by 255 (`low = 100/255` is
//! `Canny(u8, 100, ...)`). They are swapped when `low > high`. The output is a one-channel map
//! of 1 (edge) and 0.

use crate::kernels::Padding;
use crate::kernels::cpu;
use crate::kernels::filter::derivative::{DerivativeOperator, gradient};
use crate::kernels::filter::gaussian::{check_sigma, gaussian_blur};
use crate::kernels::fresh::Fresh;
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Accepted hysteresis thresholds `low` and `high` on the Sobel magnitude (image units);
/// `high` must also be at least `low`.
pub const THRESHOLD: Range = Range::closed(0.0, 1.0e6);

/// Settings of [`canny`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CannyParams {
    /// Lower hysteresis threshold (gradient magnitude of the input scale).
    pub low: f32,
    /// Upper hysteresis threshold.
    pub high: f32,
    /// Gaussian pre-smoothing standard deviation in pixels; `None` for none (OpenCV).
    pub sigma: Option<f32>,
    /// L2 magnitude instead of L1 (OpenCV's `L2gradient`).
    pub l2_gradient: bool,
}

impl Default for CannyParams {
    fn default() -> Self {
        CannyParams {
            low: 50.0 / 255.0,
            high: 150.0 / 255.0,
            sigma: None,
            l2_gradient: false,
        }
    }
}

/// `tan(22.5 deg)` in OpenCV's 15-bit fixed point.
const TG22: f64 = 13573.0;
const SHIFT: f64 = 32768.0;

/// Step 4's direction across the edge of gradient `(gx, gy)`: the offset `(ox, oy)` of the two
/// neighbours a maximum is compared with, `(x - ox, y - oy)` and `(x + ox, y + oy)`. `(1, 0)`
/// when `|gy| < tan(22.5 deg) |gx|`, `(0, 1)` when `|gy| > tan(67.5 deg) |gx|`, else the
/// diagonal `(1, 1)` (`gx`, `gy` of one sign) or `(-1, 1)`; the tangents in OpenCV's fixed point
/// (`tan 67.5 = tan 22.5 + 2`).
#[inline]
pub fn across_edge(gx: f32, gy: f32) -> (isize, isize) {
    let (dx, dy) = (f64::from(gx), f64::from(gy));
    let (ax, ay) = (dx.abs(), dy.abs() * SHIFT);
    let tg22x = ax * TG22;
    if ay < tg22x {
        (1, 0)
    } else if ay > tg22x + ax * 2.0 * SHIFT {
        (0, 1)
    } else if (dx < 0.0) != (dy < 0.0) {
        (-1, 1)
    } else {
        (1, 1)
    }
}

/// Step 4's test: magnitude `m` is a maximum across the edge against its neighbours `before`
/// (at `-(ox, oy)`) and `after` (at `+(ox, oy)`), [`across_edge`]'s offset: strictly above
/// `before` and at least `after` along the axes, strictly above both on the diagonals.
#[inline]
pub fn is_maximum_across((ox, oy): (isize, isize), m: f32, before: f32, after: f32) -> bool {
    if ox != 0 && oy != 0 {
        m > before && m > after
    } else {
        m > before && m >= after
    }
}

/// Canny edges of a one-channel image (colour images: use [`Image::to_gray_mean`] first).
/// Errors: more than one channel (`image`), non-finite or negative thresholds (`low`, `high`),
/// bad `sigma`.
pub fn canny(gray: &Image, params: &CannyParams, stop: Stop<'_>) -> Result<Image, KernelError> {
    if gray.channels() != 1 {
        return Err(KernelError::invalid(
            "image",
            format!("canny needs one channel, got {}", gray.channels()),
        ));
    }
    for (field, v) in [("low", params.low), ("high", params.high)] {
        THRESHOLD.check(field, v)?;
    }
    let (low, high) = if params.low > params.high {
        (params.high, params.low)
    } else {
        (params.low, params.high)
    };
    let mut scaled = gray.clone();
    scaled.data_mut().iter_mut().for_each(|v| *v *= 255.0);
    if let Some(s) = params.sigma {
        check_sigma("sigma", s)?;
        scaled = gaussian_blur(&scaled, s, Padding::Reflect, stop)?;
    }
    let g = gradient(&scaled, DerivativeOperator::Sobel, Padding::Replicate, stop)?;
    let (w, h) = gray.dims();
    // Magnitude on a grid with a zero border of one pixel.
    let (pw, ph) = (w + 2, h + 2);
    let mut mag = vec![0f32; pw * ph];
    for y in 0..h {
        let (gx, gy) = (g.gx.row(y), g.gy.row(y));
        let mrow = &mut mag[(y + 1) * pw + 1..(y + 1) * pw + 1 + w];
        for ((m, &a), &b) in mrow.iter_mut().zip(gx).zip(gy) {
            *m = if params.l2_gradient {
                (a * a + b * b).sqrt()
            } else {
                a.abs() + b.abs()
            };
        }
    }
    stop.check()?;
    // Thresholds compared on the input scale (m / 255), so that 8-bit thresholds `t / 255`
    // compare exactly as OpenCV's integer `m > floor(t)`.
    let above = |m: f32, t: f32| m / 255.0 > t;
    // 0: not an edge, 1: weak candidate, 2: edge.
    let mut map = vec![0u8; pw * ph];
    let mut stack: Vec<usize> = Vec::new();
    for y in 0..h {
        let (gx, gy) = (g.gx.row(y), g.gy.row(y));
        for x in 0..w {
            let i = (y + 1) * pw + x + 1;
            let m = mag[i];
            if !above(m, low) {
                continue;
            }
            let o = across_edge(gx[x], gy[x]);
            let step = o.1 * pw as isize + o.0;
            let (before, after) = (
                mag[(i as isize - step) as usize],
                mag[(i as isize + step) as usize],
            );
            let keep = is_maximum_across(o, m, before, after);
            if keep {
                if above(m, high) {
                    map[i] = 2;
                    stack.push(i);
                } else {
                    map[i] = 1;
                }
            }
        }
        if y % 64 == 0 {
            stop.check()?;
        }
    }
    grow_edges(&mut map, pw, stack);
    Ok(Image::from_fn(w, h, 1, |x, y, _| {
        if map[(y + 1) * pw + x + 1] == 2 {
            1.0
        } else {
            0.0
        }
    }))
}

/// Canny's hysteresis: from the edge pixels (2) on `stack`, every weak candidate (1)
/// 8-connected to an edge becomes an edge, on a map of row stride `pw` with a one-pixel frame of
/// zeros (so no neighbour index leaves the map).
fn grow_edges(map: &mut [u8], pw: usize, mut stack: Vec<usize>) {
    let pw = pw as isize;
    while let Some(i) = stack.pop() {
        for off in [-pw - 1, -pw, -pw + 1, -1, 1, pw - 1, pw, pw + 1] {
            let j = (i as isize + off) as usize;
            if map[j] == 1 {
                map[j] = 2;
                stack.push(j);
            }
        }
    }
}

/// Rows per parallel band of [`canny8`].
const BAND_ROWS: usize = 64;

/// [`canny`] of an 8-bit gray image without smoothing (`params.sigma` must be `None`), in
/// integers: the Sobel gradients of the bytes are the exact integers the float path computes
/// on `255 v`, the direction test is [`across_edge`]'s in exact integer arithmetic, the L1
/// magnitudes are exact integers (`i32`; L2 ones the float path's `f32`), and the threshold
/// tests `m / 255 > t` are the float path's, turned once into the equivalent `m > cut(t)`, so
/// the edge map is the same pixel for pixel (edges 255, others 0). Gradient, magnitude and
/// suppression run fused, row by row on three-row rings in bands of rows across both cores
/// (branch-free, vectorised); the hysteresis is one pass over the seeds.
pub fn canny8(gray: &Image8, params: &CannyParams, stop: Stop<'_>) -> Result<Image8, KernelError> {
    canny8_isa(gray, params, cpu::isa(), stop)
}

/// [`canny8`] with its loops compiled for `isa` (every tier gives the same map).
fn canny8_isa(
    gray: &Image8,
    params: &CannyParams,
    isa: cpu::Isa,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    use rayon::prelude::*;
    if gray.channels() != 1 {
        return Err(KernelError::invalid(
            "image",
            format!("canny needs one channel, got {}", gray.channels()),
        ));
    }
    if params.sigma.is_some() {
        return Err(KernelError::invalid(
            "sigma",
            "the 8-bit Canny has no smoothing; use the float path",
        ));
    }
    for (field, v) in [("low", params.low), ("high", params.high)] {
        THRESHOLD.check(field, v)?;
    }
    let (low, high) = if params.low > params.high {
        (params.high, params.low)
    } else {
        (params.low, params.high)
    };
    let (w, h) = gray.dims();
    if w == 0 || h == 0 {
        return Image8::from_vec(w, h, 1, Vec::new());
    }
    let src = gray.data();
    let (pw, ph) = (w + 2, h + 2);
    // The suppression map on a grid with a zero frame of one pixel: 0 not an edge, 1 weak
    // candidate, 2 edge (then a seed of the hysteresis).
    let mut map = Fresh::<u8>::new(pw * ph);
    let slots = map.slots();
    let (top, rest) = slots.split_at_mut(pw);
    let (mid, bottom) = rest.split_at_mut(pw * h);
    for d in top.iter_mut().chain(bottom.iter_mut()) {
        d.write(0);
    }
    let (lo, hi) = (cut(low), cut(high));
    let seeds: Vec<Vec<usize>> = mid
        .par_chunks_mut(pw * BAND_ROWS)
        .enumerate()
        .map(|(b, mb)| {
            let y0 = b * BAND_ROWS;
            if params.l2_gradient {
                isa.run(
                    #[inline(always)]
                    || nms_band::<f32>(src, w, h, y0, mb, lo, hi),
                )
            } else {
                let int = |t: f32| t.floor().min(i32::MAX as f32) as i32;
                isa.run(
                    #[inline(always)]
                    || nms_band::<i32>(src, w, h, y0, mb, int(lo), int(hi)),
                )
            }
        })
        .collect();
    // SAFETY: the frame rows were written above and the bands cover `mid` in whole rows, every
    // sample of which `nms_band` writes.
    let mut map = unsafe { map.assume_init() };
    stop.check()?;
    let stack: Vec<usize> = seeds.into_iter().flatten().collect();
    grow_edges(&mut map, pw, stack);
    let mut out = Fresh::<u8>::new(w * h);
    out.par_chunks_mut(w * BAND_ROWS)
        .enumerate()
        .for_each(|(b, ob)| {
            for (r, o) in ob.chunks_exact_mut(w).enumerate() {
                let m = &map[(b * BAND_ROWS + r + 1) * pw + 1..][..w];
                for (d, &v) in o.iter_mut().zip(m) {
                    d.write(if v == 2 { 255 } else { 0 });
                }
            }
        });
    // SAFETY: the bands cover the `w * h` samples in whole rows, each written once.
    let out = unsafe { out.assume_init() };
    Image8::from_vec(w, h, 1, out)
}

/// The largest `f32` `m >= 0` with `m / 255 <= t` (`f32` division): for every magnitude `m`,
/// `m / 255 > t` exactly when `m > cut(t)` (the division is monotone).
fn cut(t: f32) -> f32 {
    let mut m = (t * 255.0).max(0.0);
    while m > 0.0 && m / 255.0 > t {
        m = m.next_down().max(0.0);
    }
    while m.next_up() / 255.0 <= t {
        m = m.next_up();
    }
    m
}

/// Gradient magnitudes of [`canny8`]: `i32` L1 (exact), `f32` L2 (the float path's).
trait Magnitude: Copy + Default + PartialOrd + Send + Sync {
    fn of(gx: i16, gy: i16) -> Self;
}

impl Magnitude for i32 {
    #[inline(always)]
    fn of(gx: i16, gy: i16) -> Self {
        i32::from(gx).abs() + i32::from(gy).abs()
    }
}

impl Magnitude for f32 {
    #[inline(always)]
    fn of(gx: i16, gy: i16) -> Self {
        let (a, b) = (f32::from(gx), f32::from(gy));
        (a * a + b * b).sqrt()
    }
}

/// Row buffers of [`nms_band`]: a padded magnitude row (zero at both ends) and the direction
/// codes of its pixels.
struct GradRow<M> {
    mag: Vec<M>,
    dir: Vec<u8>,
}

/// One band of [`canny8`]: map rows `y0..` (image rows, `pw = w + 2` wide with the frame
/// columns) into `mb`; returns the seeds (map indices of the edges, value 2).
#[inline(always)]
fn nms_band<M: Magnitude>(
    src: &[u8],
    w: usize,
    h: usize,
    y0: usize,
    mb: &mut [std::mem::MaybeUninit<u8>],
    lo: M,
    hi: M,
) -> Vec<usize> {
    let pw = w + 2;
    let rows = mb.len() / pw;
    let mut ring: [GradRow<M>; 3] = std::array::from_fn(|_| GradRow {
        mag: vec![M::default(); pw],
        dir: vec![0; w],
    });
    let mut vs = vec![0i16; w + 2];
    let mut vd = vec![0i16; w + 2];
    let mut gx = vec![0i16; w];
    let mut gy = vec![0i16; w];
    let mut line = vec![0u8; pw];
    let mut seeds = Vec::new();
    let slot = |r: isize| (r + 1) as usize % 3;
    // Image row `r` (or the zero frame outside) into its ring slot.
    let mut load = |r: isize, g: &mut GradRow<M>| {
        if r < 0 || r >= h as isize {
            g.mag.fill(M::default());
            return;
        }
        let y = r as usize;
        let up = &src[y.saturating_sub(1) * w..][..w];
        let mid = &src[y * w..][..w];
        let down = &src[(y + 1).min(h - 1) * w..][..w];
        sobel_columns(up, mid, down, &mut vs[1..=w], &mut vd[1..=w]);
        // Replicated columns.
        (vs[0], vd[0], vs[w + 1], vd[w + 1]) = (vs[1], vd[1], vs[w], vd[w]);
        sobel_row(&vs, &vd, &mut gx, &mut gy);
        for ((m, &a), &b) in g.mag[1..=w].iter_mut().zip(&gx).zip(&gy) {
            *m = M::of(a, b);
        }
        for ((d, &a), &b) in g.dir.iter_mut().zip(&gx).zip(&gy) {
            *d = dir_code(a, b);
        }
    };
    let first = y0 as isize - 1;
    for r in first..first + 2 {
        load(r, &mut ring[slot(r)]);
    }
    for (c, out) in (y0..y0 + rows).zip(mb.chunks_exact_mut(pw)) {
        let c = c as isize;
        load(c + 1, &mut ring[slot(c + 1)]);
        let (p, m, n) = (&ring[slot(c - 1)], &ring[slot(c)], &ring[slot(c + 1)]);
        suppress_row(&p.mag, &m.mag, &n.mag, &m.dir, lo, hi, &mut line);
        for (d, &v) in out.iter_mut().zip(&line) {
            d.write(v);
        }
        let base = (c as usize + 1) * pw;
        for (k, ch) in line.chunks(64).enumerate() {
            if ch.contains(&2) {
                seeds.extend(
                    ch.iter()
                        .enumerate()
                        .filter(|&(_, &v)| v == 2)
                        .map(|(i, _)| base + k * 64 + i),
                );
            }
        }
    }
    seeds
}

/// Direction code of [`across_edge_int`]: 0 for `(1, 0)`, 1 for `(0, 1)`, 2 for `(1, 1)`, 3 for
/// `(-1, 1)`, branch-free in `i32` (`|g| <= 1020`, so the products fit).
#[inline(always)]
fn dir_code(gx: i16, gy: i16) -> u8 {
    let (ax, ay) = (i32::from(gx).abs(), i32::from(gy).abs() << 15);
    let tg22x = ax * 13573;
    let horizontal = ay < tg22x;
    let vertical = ay > tg22x + (ax << 16);
    let anti = (i32::from(gx) ^ i32::from(gy)) < 0;
    if horizontal {
        0
    } else if vertical {
        1
    } else {
        2 + u8::from(anti)
    }
}

/// Non-maximum suppression and thresholds of one row: magnitude rows `p` (above), `m`, `n`
/// (below), padded by one zero each side, direction codes `dir`; `line` (padded as well) gets
/// 0, 1 (above `lo`, a maximum across the edge) or 2 (also above `hi`). See
/// [`is_maximum_across`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn suppress_row<M: Magnitude>(
    p: &[M],
    m: &[M],
    n: &[M],
    dir: &[u8],
    lo: M,
    hi: M,
    line: &mut [u8],
) {
    let w = dir.len();
    let (line_first, rest) = line.split_at_mut(1);
    line_first[0] = 0;
    rest[w] = 0;
    let (pl, pc, pr) = (&p[..w], &p[1..=w], &p[2..w + 2]);
    let (ml, mc, mr) = (&m[..w], &m[1..=w], &m[2..w + 2]);
    let (nl, nc, nr) = (&n[..w], &n[1..=w], &n[2..w + 2]);
    for (x, o) in rest[..w].iter_mut().enumerate() {
        let v = mc[x];
        let d = dir[x];
        let across = (v > ml[x]) & (v >= mr[x]);
        let along = (v > pc[x]) & (v >= nc[x]);
        let diag = (v > pl[x]) & (v > nr[x]);
        let anti = (v > pr[x]) & (v > nl[x]);
        let keep = ((d == 0) & across) | ((d == 1) & along) | ((d == 2) & diag) | ((d == 3) & anti);
        let keep = keep & (v > lo);
        *o = u8::from(keep) * (1 + u8::from(v > hi));
    }
}

/// Vertical Sobel parts of a row: `vs = up + 2 mid + down` (smoothing, for `I_x`) and
/// `vd = down - up` (difference, for `I_y`).
#[inline(always)]
fn sobel_columns(up: &[u8], mid: &[u8], down: &[u8], vs: &mut [i16], vd: &mut [i16]) {
    for ((((s, d), &a), &b), &c) in vs.iter_mut().zip(vd.iter_mut()).zip(up).zip(mid).zip(down) {
        let (a, b, c) = (i16::from(a), i16::from(b), i16::from(c));
        *s = a + 2 * b + c;
        *d = c - a;
    }
}

/// Horizontal Sobel parts from the padded vertical parts (`w + 2` each): `I_x = vs[x + 1] -
/// vs[x - 1]`, `I_y = vd[x - 1] + 2 vd[x] + vd[x + 1]` (in padded indices shifted by one).
#[inline(always)]
fn sobel_row(vs: &[i16], vd: &[i16], gx: &mut [i16], gy: &mut [i16]) {
    let w = gx.len();
    let (sl, sr) = (&vs[..w], &vs[2..w + 2]);
    let (dl, dm, dr) = (&vd[..w], &vd[1..w + 1], &vd[2..w + 2]);
    for (x, (a, b)) in gx.iter_mut().zip(gy.iter_mut()).enumerate() {
        *a = sr[x] - sl[x];
        *b = dl[x] + 2 * dm[x] + dr[x];
    }
}

/// [`across_edge`] of integer gradients, in exact integer arithmetic (the float version's
/// products are exact for these magnitudes, so the two agree): the reference of [`dir_code`].
#[cfg(test)]
fn across_edge_int(gx: i16, gy: i16) -> (isize, isize) {
    let (ax, ay) = (i64::from(gx).abs(), i64::from(gy).abs() * 32768);
    let tg22x = ax * 13573;
    if ay < tg22x {
        (1, 0)
    } else if ay > tg22x + ax * 2 * 32768 {
        (0, 1)
    } else if (gx < 0) != (gy < 0) {
        (-1, 1)
    } else {
        (1, 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_gives_one_thin_line() {
        // Vertical step between columns 9 and 10.
        let img = Image::from_fn(20, 12, 1, |x, _, _| if x >= 10 { 0.8 } else { 0.2 });
        let e = canny(&img, &CannyParams::default(), Stop::never()).unwrap();
        for y in 0..12 {
            let cols: Vec<usize> = (0..20).filter(|&x| e.get(x, y, 0) == 1.0).collect();
            assert_eq!(cols.len(), 1, "row {y}: {cols:?}");
            assert!(cols[0] == 9 || cols[0] == 10);
        }
    }

    #[test]
    fn flat_image_has_no_edges_and_hysteresis_links_weak_pixels() {
        let flat = Image::filled(10, 10, 1, 0.5);
        let e = canny(&flat, &CannyParams::default(), Stop::never()).unwrap();
        assert!(e.data().iter().all(|&v| v == 0.0));
        // A step whose contrast fades along the edge: the weak half survives only when connected.
        let img = Image::from_fn(16, 20, 1, |x, y, _| {
            let c = if y < 10 { 0.6 } else { 0.12 };
            if x >= 8 { 0.2 + c } else { 0.2 }
        });
        // Strong part magnitude 4*0.6*255, weak part 4*0.12*255.
        let p = CannyParams {
            low: 0.3,
            high: 2.0,
            ..Default::default()
        };
        let linked = canny(&img, &p, Stop::never()).unwrap();
        let weak_rows = (12..20)
            .filter(|&y| (0..16).any(|x| linked.get(x, y, 0) == 1.0))
            .count();
        assert_eq!(weak_rows, 8);
        // Without a strong seed nothing survives.
        let p = CannyParams {
            low: 0.3,
            high: 4.0,
            ..Default::default()
        };
        assert!(
            canny(&img, &p, Stop::never())
                .unwrap()
                .data()
                .iter()
                .all(|&v| v == 0.0)
        );
    }

    #[test]
    fn canny8_equals_the_float_path() {
        let mut x = 9u32;
        for (w, h) in [
            (1, 1),
            (2, 3),
            (200, 1),
            (3, 130),
            (37, 23),
            (130, 70),
            (64, 200),
        ] {
            let data: Vec<u8> = (0..w * h)
                .map(|i| {
                    x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    // Blocks and noise: long edges, ties and flat areas.
                    let block = if (i % w) / 9 % 2 == (i / w) / 7 % 2 {
                        200
                    } else {
                        40
                    };
                    (block + (x >> 28) as i32 * 3 - 20).clamp(0, 255) as u8
                })
                .collect();
            let img = Image8::from_vec(w, h, 1, data).unwrap();
            for (low, high, l2) in [
                (50.0, 150.0, false),
                (10.0, 30.0, true),
                (100.0, 20.0, false),
                (0.0, 0.0, false),
                (30.0, 30.0, true),
                (7.3, 81.9, false),
            ] {
                let p = CannyParams {
                    low: low / 255.0,
                    high: high / 255.0,
                    sigma: None,
                    l2_gradient: l2,
                };
                let want = canny(&img.to_f32(), &p, Stop::never()).unwrap();
                for isa in cpu::available() {
                    let got = canny8_isa(&img, &p, isa, Stop::never()).unwrap();
                    assert_eq!(got.to_f32(), want, "{w}x{h} {p:?} {isa:?}");
                }
            }
        }
        // Every gradient direction against the float test.
        for gx in -1020i16..=1020 {
            for gy in [
                -1020i16, -700, -311, -100, -41, -17, -1, 0, 1, 5, 17, 99, 412, 1020,
            ] {
                let o = across_edge_int(gx, gy);
                assert_eq!(o, across_edge(f32::from(gx), f32::from(gy)), "{gx} {gy}");
                let code = [(1, 0), (0, 1), (1, 1), (-1, 1)][usize::from(dir_code(gx, gy))];
                assert_eq!(code, o, "dir_code {gx} {gy}");
                let o = across_edge_int(gy, gx);
                assert_eq!(o, across_edge(f32::from(gy), f32::from(gx)), "{gy} {gx}");
            }
        }
        let p = CannyParams {
            sigma: Some(1.0),
            ..Default::default()
        };
        assert!(canny8(&Image8::filled(4, 4, 1, 0), &p, Stop::never()).is_err());
        let p = CannyParams::default();
        assert!(canny8(&Image8::filled(4, 4, 3, 0), &p, Stop::never()).is_err());
    }

    #[test]
    fn cut_is_the_threshold_test() {
        for t in [
            0.0f32,
            1e-9,
            0.1,
            50.0 / 255.0,
            150.0 / 255.0,
            0.3,
            1.0,
            2.0,
            7.99,
            1e6,
        ] {
            let c = cut(t);
            for m in [c, c.next_up(), c.next_down(), 1442.5, 0.7] {
                assert_eq!(m / 255.0 > t, m > c, "t {t} m {m}");
            }
            // The integer form of the L1 path.
            let ci = c.floor().min(i32::MAX as f32) as i32;
            for m in 0..2100i32 {
                assert_eq!(m as f32 / 255.0 > t, m > ci, "t {t} m {m}");
            }
        }
    }

    #[test]
    fn validation() {
        let img = Image::zeros(4, 4, 3);
        assert!(canny(&img, &CannyParams::default(), Stop::never()).is_err());
        let img = Image::zeros(4, 4, 1);
        let p = CannyParams {
            low: f32::NAN,
            ..Default::default()
        };
        assert!(
            matches!(canny(&img, &p, Stop::never()), Err(KernelError::Invalid { field, .. }) if field == "low")
        );
    }
}

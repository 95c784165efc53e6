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
/// on `255 v`, the direction test is [`across_edge`]'s in exact integer arithmetic, and the
/// magnitudes and threshold tests are the float path's `f32` expressions, so the edge map is
/// the same pixel for pixel (edges 255, others 0). Gradient, magnitude and suppression run in
/// bands of rows across both cores; the hysteresis is one pass over the seeds.
pub fn canny8(gray: &Image8, params: &CannyParams, stop: Stop<'_>) -> Result<Image8, KernelError> {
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
    // Gradients (i16: |g| <= 4 * 255) and magnitudes on a grid with a zero border of one pixel.
    let mut gx = vec![0i16; w * h];
    let mut gy = vec![0i16; w * h];
    let mut mag = vec![0f32; pw * ph];
    let l2 = params.l2_gradient;
    let isa = cpu::isa();
    gx.par_chunks_mut(w * BAND_ROWS)
        .zip(gy.par_chunks_mut(w * BAND_ROWS))
        .zip(mag[pw..pw * (h + 1)].par_chunks_mut(pw * BAND_ROWS))
        .enumerate()
        .for_each(|(b, ((gxb, gyb), mb))| {
            isa.run(
                #[inline(always)]
                || {
                    let mut vs = vec![0i16; w + 2];
                    let mut vd = vec![0i16; w + 2];
                    for (r, ((gxr, gyr), mr)) in gxb
                        .chunks_exact_mut(w)
                        .zip(gyb.chunks_exact_mut(w))
                        .zip(mb.chunks_exact_mut(pw))
                        .enumerate()
                    {
                        let y = b * BAND_ROWS + r;
                        let up = &src[y.saturating_sub(1) * w..][..w];
                        let mid = &src[y * w..][..w];
                        let down = &src[(y + 1).min(h - 1) * w..][..w];
                        sobel_columns(up, mid, down, &mut vs[1..=w], &mut vd[1..=w]);
                        // Replicated columns.
                        (vs[0], vd[0], vs[w + 1], vd[w + 1]) = (vs[1], vd[1], vs[w], vd[w]);
                        sobel_row(&vs, &vd, gxr, gyr);
                        magnitude_row(gxr, gyr, &mut mr[1..=w], l2);
                    }
                },
            )
        });
    stop.check()?;
    // Non-maximum suppression and thresholds, bands of rows in parallel: 0 not an edge,
    // 1 weak candidate, 2 edge (then a seed of the hysteresis).
    let above = |m: f32, t: f32| m / 255.0 > t;
    let mut map = vec![0u8; pw * ph];
    let seeds: Vec<Vec<usize>> = map[pw..pw * (h + 1)]
        .par_chunks_mut(pw * BAND_ROWS)
        .enumerate()
        .map(|(b, mb)| {
            let mut seeds = Vec::new();
            for (r, mrow) in mb.chunks_exact_mut(pw).enumerate() {
                let y = b * BAND_ROWS + r;
                let (gxr, gyr) = (&gx[y * w..][..w], &gy[y * w..][..w]);
                for x in 0..w {
                    let i = (y + 1) * pw + x + 1;
                    let m = mag[i];
                    if !above(m, low) {
                        continue;
                    }
                    let o = across_edge_int(gxr[x], gyr[x]);
                    let step = o.1 * pw as isize + o.0;
                    let (before, after) = (
                        mag[(i as isize - step) as usize],
                        mag[(i as isize + step) as usize],
                    );
                    if is_maximum_across(o, m, before, after) {
                        if above(m, high) {
                            mrow[x + 1] = 2;
                            seeds.push(i);
                        } else {
                            mrow[x + 1] = 1;
                        }
                    }
                }
            }
            seeds
        })
        .collect();
    stop.check()?;
    let stack: Vec<usize> = seeds.into_iter().flatten().collect();
    grow_edges(&mut map, pw, stack);
    let mut out = vec![0u8; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        let m = &map[(y + 1) * pw + 1..][..w];
        for (d, &v) in o.iter_mut().zip(m) {
            *d = if v == 2 { 255 } else { 0 };
        }
    });
    Image8::from_vec(w, h, 1, out)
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

/// The float path's magnitude of integer gradients (exact for L1).
#[inline(always)]
fn magnitude_row(gx: &[i16], gy: &[i16], m: &mut [f32], l2: bool) {
    if l2 {
        for ((m, &a), &b) in m.iter_mut().zip(gx).zip(gy) {
            let (a, b) = (f32::from(a), f32::from(b));
            *m = (a * a + b * b).sqrt();
        }
    } else {
        for ((m, &a), &b) in m.iter_mut().zip(gx).zip(gy) {
            *m = f32::from(a.abs() + b.abs());
        }
    }
}

/// [`across_edge`] of integer gradients, in exact integer arithmetic (the float version's
/// products are exact for these magnitudes, so the two agree).
#[inline]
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
        for (w, h) in [(1, 1), (2, 3), (37, 23), (130, 70), (64, 200)] {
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
            ] {
                let p = CannyParams {
                    low: low / 255.0,
                    high: high / 255.0,
                    sigma: None,
                    l2_gradient: l2,
                };
                let want = canny(&img.to_f32(), &p, Stop::never()).unwrap();
                let got = canny8(&img, &p, Stop::never()).unwrap();
                assert_eq!(got.to_f32(), want, "{w}x{h} {p:?}");
            }
        }
        // Every gradient direction against the float test.
        for gx in -1020i16..=1020 {
            for gy in [
                -1020i16, -700, -311, -100, -41, -17, -1, 0, 1, 5, 17, 99, 412, 1020,
            ] {
                let o = across_edge_int(gx, gy);
                assert_eq!(o, across_edge(f32::from(gx), f32::from(gy)), "{gx} {gy}");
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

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
use crate::kernels::filter::derivative::{DerivativeOperator, gradient};
use crate::kernels::filter::gaussian::{check_sigma, gaussian_blur};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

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
    while let Some(i) = stack.pop() {
        for off in [
            -(pw as isize) - 1,
            -(pw as isize),
            -(pw as isize) + 1,
            -1,
            1,
            pw as isize - 1,
            pw as isize,
            pw as isize + 1,
        ] {
            let j = (i as isize + off) as usize;
            if map[j] == 1 {
                map[j] = 2;
                stack.push(j);
            }
        }
    }
    Ok(Image::from_fn(w, h, 1, |x, y, _| {
        if map[(y + 1) * pw + x + 1] == 2 {
            1.0
        } else {
            0.0
        }
    }))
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

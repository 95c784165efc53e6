//! Sub-pixel translation by separable convolution with a shifted interpolation kernel.
//!
//! `out(x, y) = I(x - dx, y - dy)`: the content moves by `(+dx, +dy)` pixels (`x` right, `y`
//! down). Along each axis, with `n = floor(d)` and `f = d - n` in `[0, 1)`, the source position
//! `u = x - n - f` is interpolated from the samples around it with weights `K(u - p)`:
//!
//! - `Bilinear`: `K(t) = 1 - |t|` on 2 samples;
//! - `Cubic`: Keys' cubic convolution with `a = -0.5` (Catmull-Rom) on 4 samples;
//! - `Lanczos3`: `sinc(t) sinc(t / 3)` on 6 samples, normalised to sum 1.
//!
//! All kernels interpolate (`K(0) = 1`, `K(k) = 0` at other integers), so an integer shift is
//! an exact copy (one tap of weight 1). Samples outside the image come from the [`Padding`]
//! (`Zero` by default: uncovered areas become 0). Channels independently.

use std::f64::consts::PI;

use crate::kernels::Padding;
use crate::kernels::filter::gaussian::check_padding;
use crate::kernels::filter::separable::{Window, correlate_separable};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted shifts `dx`, `dy` (pixels).
pub const SHIFT: Range = Range::closed(-1.0e6, 1.0e6);

/// Interpolation kernel of [`translate`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// Linear, 2 taps.
    Bilinear,
    /// Keys cubic, `a = -0.5`, 4 taps.
    #[default]
    Cubic,
    /// Lanczos, 3 lobes, 6 taps.
    Lanczos3,
}

/// Settings of [`translate`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TranslateParams {
    /// Shift to the right, pixels.
    pub dx: f32,
    /// Shift downwards, pixels.
    pub dy: f32,
    /// Interpolation kernel.
    pub interpolation: Interpolation,
    /// Samples outside the image.
    pub padding: Padding,
}

fn keys(t: f64) -> f64 {
    let a = -0.5;
    let t = t.abs();
    if t < 1.0 {
        (a + 2.0) * t * t * t - (a + 3.0) * t * t + 1.0
    } else if t < 2.0 {
        a * t * t * t - 5.0 * a * t * t + 8.0 * a * t - 4.0 * a
    } else {
        0.0
    }
}

fn lanczos3(t: f64) -> f64 {
    let sinc = |x: f64| {
        if x.abs() < 1e-12 {
            1.0
        } else {
            (PI * x).sin() / (PI * x)
        }
    };
    if t.abs() < 3.0 {
        sinc(t) * sinc(t / 3.0)
    } else {
        0.0
    }
}

/// `(sx, taps)` of a 1-D shift by `d`: `out(x) = sum_i taps[i] P(x + sx + i)`.
pub fn shift_taps(d: f64, interpolation: Interpolation) -> (isize, Vec<f32>) {
    let n = d.floor();
    let f = d - n;
    let n = n as isize;
    if f == 0.0 {
        return (-n, vec![1.0]);
    }
    // Tap i sits at p = x - n - half + i; its distance to u = x - n - f is t = half - i - f.
    let (half, len): (isize, usize) = match interpolation {
        Interpolation::Bilinear => (1, 2),
        Interpolation::Cubic => (2, 4),
        Interpolation::Lanczos3 => (3, 6),
    };
    let raw: Vec<f64> = (0..len)
        .map(|i| {
            let t = (half - i as isize) as f64 - f;
            match interpolation {
                Interpolation::Bilinear => 1.0 - t.abs(),
                Interpolation::Cubic => keys(t),
                Interpolation::Lanczos3 => lanczos3(t),
            }
        })
        .collect();
    let sum: f64 = raw.iter().sum();
    (-n - half, raw.iter().map(|v| (v / sum) as f32).collect())
}

/// Shifts every channel by `(dx, dy)` pixels (see the module docs). Errors: non-finite or too
/// large `dx`/`dy`, bad padding, empty image.
pub fn translate(
    img: &Image,
    params: &TranslateParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    SHIFT.check("dx", params.dx)?;
    SHIFT.check("dy", params.dy)?;
    check_padding(params.padding)?;
    let (sx, tx) = shift_taps(f64::from(params.dx), params.interpolation);
    let (sy, ty) = shift_taps(f64::from(params.dy), params.interpolation);
    let win = Window {
        sx,
        sy,
        kw: tx.len(),
        kh: ty.len(),
        out_w: img.width(),
        out_h: img.height(),
    };
    correlate_separable(img, &tx, &ty, &win, params.padding, stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(w: usize, h: usize, c: usize) -> Image {
        Image::from_fn(w, h, c, |x, y, c| {
            (((x * 31 + y * 17 + c * 5) % 13) as f32) / 13.0
        })
    }

    const ALL: [Interpolation; 3] = [
        Interpolation::Bilinear,
        Interpolation::Cubic,
        Interpolation::Lanczos3,
    ];

    #[test]
    fn integer_shifts_are_exact_copies() {
        let img = noise(12, 9, 3);
        for interpolation in ALL {
            for (dx, dy) in [(0.0, 0.0), (3.0, -2.0), (-5.0, 4.0), (20.0, 0.0)] {
                let p = TranslateParams {
                    dx,
                    dy,
                    interpolation,
                    padding: Padding::Zero,
                };
                let out = translate(&img, &p, Stop::never()).unwrap();
                for y in 0..9 {
                    for x in 0..12 {
                        for c in 0..3 {
                            let (sx, sy) = (x as f32 - dx, y as f32 - dy);
                            let want = if (0.0..12.0).contains(&sx) && (0.0..9.0).contains(&sy) {
                                img.get(sx as usize, sy as usize, c)
                            } else {
                                0.0
                            };
                            assert_eq!(out.get(x, y, c), want);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn linear_ramps_shift_exactly() {
        // Every kernel reproduces linear functions (partition of unity + symmetric), so a ramp
        // shifted by d is the ramp minus d, away from the borders.
        let img = Image::from_fn(40, 30, 1, |x, y, _| 0.5 * x as f32 + 0.25 * y as f32);
        for interpolation in [Interpolation::Bilinear, Interpolation::Cubic] {
            let p = TranslateParams {
                dx: 1.3,
                dy: -2.6,
                interpolation,
                padding: Padding::Replicate,
            };
            let out = translate(&img, &p, Stop::never()).unwrap();
            for y in 8..22 {
                for x in 8..32 {
                    let want = 0.5 * (x as f32 - 1.3) + 0.25 * (y as f32 + 2.6);
                    assert!((out.get(x, y, 0) - want).abs() < 1e-4, "{interpolation:?}");
                }
            }
        }
    }

    #[test]
    fn half_pixel_bilinear_is_the_mean() {
        let img = noise(10, 1, 1);
        let p = TranslateParams {
            dx: 0.5,
            interpolation: Interpolation::Bilinear,
            ..Default::default()
        };
        let out = translate(&img, &p, Stop::never()).unwrap();
        for x in 1..10 {
            let want = 0.5 * (img.get(x - 1, 0, 0) + img.get(x, 0, 0));
            assert!((out.get(x, 0, 0) - want).abs() < 1e-6);
        }
    }

    #[test]
    fn smooth_signals_shift_accurately_with_lanczos() {
        let f = |x: f32| (x * 0.3).sin();
        let img = Image::from_fn(64, 1, 1, |x, _, _| f(x as f32));
        let p = TranslateParams {
            dx: 0.37,
            interpolation: Interpolation::Lanczos3,
            ..Default::default()
        };
        let out = translate(&img, &p, Stop::never()).unwrap();
        for x in 8..56 {
            assert!((out.get(x, 0, 0) - f(x as f32 - 0.37)).abs() < 5e-3);
        }
    }

    #[test]
    fn taps_sum_to_one() {
        for interpolation in ALL {
            for d in [0.1, 0.5, 0.99, -0.25, 7.75] {
                let (_, t) = shift_taps(d, interpolation);
                assert!((t.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn validation() {
        let img = Image::zeros(4, 4, 1);
        let p = TranslateParams {
            dx: f32::INFINITY,
            ..Default::default()
        };
        assert!(
            matches!(translate(&img, &p, Stop::never()), Err(KernelError::Invalid { field, .. }) if field == "dx")
        );
    }
}

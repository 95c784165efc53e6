//! Unsharp masking: `out = (1 + a) I - a (G_sigma * I) = I + a (I - G_sigma * I)`.
//!
//! `G_sigma` is [`gaussian_blur`] (OpenCV's radius rule, any [`Padding`]); `a >= 0` boosts the
//! detail the blur removes (`a = 0` returns the input). With `threshold > 0` only pixels whose
//! detail `|I - G * I|` exceeds it are sharpened (the classic mask threshold, in image units).
//! Values are not clipped. Channels independently.

use crate::kernels::Padding;
use crate::kernels::cpu;
use crate::kernels::filter::gaussian::SIGMA;
use crate::kernels::filter::gaussian::gaussian_blur;
use crate::kernels::filter::gaussian8::gaussian_blur8_post;
use crate::kernels::image8::level_to_byte;
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Accepted gain `amount`.
pub const AMOUNT: Range = Range::closed(0.0, 100.0);
/// Accepted `threshold` on |I - G*I| (image units).
pub const THRESHOLD: Range = Range::closed(0.0, 1.0e6);

/// Settings of [`unsharp_mask`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnsharpParams {
    /// Blur standard deviation in pixels, `(0, 100]`.
    pub sigma: f32,
    /// Gain `a` of the detail, `[0, 100]`.
    pub amount: f32,
    /// Minimum detail `|I - G * I|` to sharpen, `>= 0` (0: every pixel).
    pub threshold: f32,
    /// Border of the blur.
    pub padding: Padding,
}

impl Default for UnsharpParams {
    fn default() -> Self {
        UnsharpParams {
            sigma: 1.0,
            amount: 1.0,
            threshold: 0.0,
            padding: Padding::Reflect,
        }
    }
}

impl UnsharpParams {
    /// `sigma`, `amount` and `threshold` in their ranges (the field named when not).
    fn check(&self) -> Result<(), KernelError> {
        SIGMA.check("sigma", self.sigma)?;
        AMOUNT.check("amount", self.amount)?;
        THRESHOLD.check("threshold", self.threshold)?;
        Ok(())
    }
}

/// Sharpens every channel by unsharp masking (see the module docs). Errors: `sigma`, `amount`,
/// `threshold` out of range, bad padding, empty image.
pub fn unsharp_mask(
    img: &Image,
    params: &UnsharpParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    params.check()?;
    let blurred = gaussian_blur(img, params.sigma, params.padding, stop)?;
    let (a, t) = (params.amount, params.threshold);
    let mut out = blurred;
    for (o, &v) in out.data_mut().iter_mut().zip(img.data()) {
        let detail = v - *o;
        *o = if detail.abs() > t || t == 0.0 {
            v + a * detail
        } else {
            v
        };
    }
    Ok(out)
}

/// [`unsharp_mask`] of an 8-bit image as OpenCV's 8-bit unsharp (`GaussianBlur` on `u8`, then
/// the weighted sum rounded): the blur is [`gaussian_blur8`] (OpenCV's 8-bit kernel size and
/// fixed point; `sigma` at most
/// [`MAX_SIGMA8`](crate::kernels::filter::gaussian8::MAX_SIGMA8), `padding` with an 8-bit constant), then
/// per sample, in levels (`k` the input byte, `g` the blurred one, `d = k - g`),
/// `round(clamp(k + a d, 0, 255))` where `|d| > 255 threshold` (or `threshold = 0`), else `k`:
/// the float path's formula and threshold test on `k / 255`, `g / 255` scaled by 255, computed
/// in `f32` without a division (vectorised). Differs from the float path rounded by at most
/// `1 + a` levels (the blurs differ by less than one level). Vectorised, both cores.
pub fn unsharp_mask8(
    img: &Image8,
    params: &UnsharpParams,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    unsharp_mask8_isa(img, params, cpu::isa(), stop)
}

/// [`unsharp_mask8`] compiled for `isa` (every tier gives the same bytes): the weighted
/// difference is applied to each blurred row as the blur writes it (the row still in cache),
/// not in a second pass over the image.
fn unsharp_mask8_isa(
    img: &Image8,
    params: &UnsharpParams,
    isa: cpu::Isa,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    params.check()?;
    let (a, t) = (params.amount, params.threshold);
    let t255 = t * 255.0;
    let n = img.width() * img.channels();
    let src = img.data();
    let post = |y: usize, o: &mut [u8]| {
        let s = &src[y * n..(y + 1) * n];
        isa.run(
            #[inline(always)]
            || {
                for (o, &k) in o.iter_mut().zip(s) {
                    let v = f32::from(k);
                    let d = v - f32::from(*o);
                    let sharp = v + a * d;
                    // `|`, not `||`, and a select: no branch, so the loop vectorises.
                    let r = if (d.abs() > t255) | (t == 0.0) {
                        sharp
                    } else {
                        v
                    };
                    *o = level_to_byte(r);
                }
            },
        )
    };
    gaussian_blur8_post(
        img,
        params.sigma,
        params.sigma,
        params.padding,
        isa,
        Some(&post),
        stop,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::filter::gaussian::gaussian_blur;
    use crate::kernels::filter::gaussian8::gaussian_blur8;
    use crate::kernels::image8::unit_to_byte;

    #[test]
    fn unsharp8_is_blur8_then_the_formula_and_near_the_float_path() {
        let mut x = 11u32;
        for (w, h, c) in [(1, 1, 1), (37, 23, 3), (64, 9, 4), (5, 70, 1)] {
            let data = (0..w * h * c)
                .map(|i| {
                    x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    ((x >> 26) as usize * 4 + (i / c % w) * 3) as u8
                })
                .collect();
            let img = Image8::from_vec(w, h, c, data).unwrap();
            for (sigma, amount, threshold) in [(2.0, 1.0, 0.0), (0.8, 3.0, 0.02), (5.0, 0.0, 0.0)] {
                let p = UnsharpParams {
                    sigma,
                    amount,
                    threshold,
                    padding: Padding::Reflect,
                };
                let got = unsharp_mask8(&img, &p, Stop::never()).unwrap();
                for isa in cpu::available() {
                    let tier = unsharp_mask8_isa(&img, &p, isa, Stop::never()).unwrap();
                    assert_eq!(tier, got, "{isa:?} {w}x{h}x{c} {p:?}");
                }
                let blur =
                    gaussian_blur8(&img, sigma, sigma, Padding::Reflect, Stop::never()).unwrap();
                let float = unsharp_mask(&img.to_f32(), &p, Stop::never()).unwrap();
                for ((&g, (&v, &b)), &f) in got
                    .data()
                    .iter()
                    .zip(img.data().iter().zip(blur.data()))
                    .zip(float.data())
                {
                    // The formula in exact arithmetic, on levels.
                    let (vf, bf) = (f64::from(v), f64::from(b));
                    let (d, t255) = (vf - bf, f64::from(threshold) * 255.0);
                    let want = if d.abs() > t255 || threshold == 0.0 {
                        vf + f64::from(amount) * d
                    } else {
                        vf
                    };
                    let want = want.clamp(0.0, 255.0);
                    let tie = (want - want.floor() - 0.5).abs() < 1e-4;
                    let edge = threshold > 0.0 && (d.abs() - t255).abs() < 1e-3;
                    if tie || edge {
                        assert!(
                            f64::from(g) >= want.floor() - 1.0 && f64::from(g) <= want.ceil() + 1.0
                        );
                    } else {
                        assert_eq!(f64::from(g), want.round(), "{w}x{h}x{c} {p:?}: {v} {b}");
                    }
                    let diff = (i32::from(g) - i32::from(unit_to_byte(f))).abs();
                    // The thresholded test may flip where |detail| is near the threshold.
                    if threshold == 0.0 {
                        assert!(diff as f32 <= 1.0 + amount, "{w}x{h}x{c} {p:?}: {g} vs {f}");
                    }
                }
            }
        }
        let p = UnsharpParams {
            sigma: crate::kernels::filter::gaussian8::MAX_SIGMA8 * 2.0,
            ..Default::default()
        };
        assert!(unsharp_mask8(&Image8::filled(4, 4, 1, 9), &p, Stop::never()).is_err());
    }

    fn noise(w: usize, h: usize) -> Image {
        Image::from_fn(w, h, 2, |x, y, c| {
            (((x * 31 + y * 17 + c * 5) % 13) as f32) / 13.0
        })
    }

    #[test]
    fn formula_holds() {
        let img = noise(15, 11);
        let p = UnsharpParams {
            sigma: 1.2,
            amount: 0.7,
            ..Default::default()
        };
        let out = unsharp_mask(&img, &p, Stop::never()).unwrap();
        let g = gaussian_blur(&img, 1.2, Padding::Reflect, Stop::never()).unwrap();
        for ((o, i), b) in out.data().iter().zip(img.data()).zip(g.data()) {
            assert!((o - (1.7 * i - 0.7 * b)).abs() < 1e-5);
        }
    }

    #[test]
    fn constants_and_zero_amount_are_unchanged() {
        let flat = Image::filled(9, 9, 1, 0.4);
        let out = unsharp_mask(&flat, &UnsharpParams::default(), Stop::never()).unwrap();
        assert!(out.data().iter().all(|v| (v - 0.4).abs() < 1e-6));
        let img = noise(8, 8);
        let p = UnsharpParams {
            amount: 0.0,
            ..Default::default()
        };
        assert_eq!(unsharp_mask(&img, &p, Stop::never()).unwrap(), img);
        // A huge threshold leaves everything as is.
        let p = UnsharpParams {
            threshold: 10.0,
            ..Default::default()
        };
        assert_eq!(unsharp_mask(&img, &p, Stop::never()).unwrap(), img);
    }

    #[test]
    fn sharpening_raises_edge_contrast() {
        let step = Image::from_fn(20, 4, 1, |x, _, _| if x >= 10 { 1.0 } else { 0.0 });
        let out = unsharp_mask(&step, &UnsharpParams::default(), Stop::never()).unwrap();
        assert!(out.get(10, 2, 0) > 1.0 && out.get(9, 2, 0) < 0.0);
    }

    #[test]
    fn validation() {
        let img = Image::zeros(4, 4, 1);
        for (p, field) in [
            (
                UnsharpParams {
                    amount: -1.0,
                    ..Default::default()
                },
                "amount",
            ),
            (
                UnsharpParams {
                    sigma: 0.0,
                    ..Default::default()
                },
                "sigma",
            ),
            (
                UnsharpParams {
                    threshold: f32::NAN,
                    ..Default::default()
                },
                "threshold",
            ),
        ] {
            let e = unsharp_mask(&img, &p, Stop::never());
            assert!(matches!(e, Err(KernelError::Invalid { field: f, .. }) if f == field));
        }
    }
}

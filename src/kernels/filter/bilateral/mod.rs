//! Bilateral filter: exact (OpenCV's definition) and a bilateral-grid approximation.
//!
//! # Exact
//! As `cv2.bilateralFilter(src, d, sigmaColor = 255 sigma_range, sigmaSpace = sigma_space)`:
//! radius `r = diameter / 2` when a diameter is given, else `round(1.5 sigma_space)`, at least
//! 1; the window is the disk `dx^2 + dy^2 <= r^2`; borders mirror without repeating the edge
//! (`BORDER_REFLECT_101`, [`Padding::Reflect`]). With values in 8-bit units (`255 v`):
//!
//! `out(p) = sum_q w(p, q) I(q) / sum_q w(p, q)`,
//! `w(p, q) = exp(-|p - q|^2 / (2 sigma_space^2)) exp(-D(p, q)^2 / (2 (255 sigma_range)^2))`
//!
//! with `D` the absolute difference for one channel and, for colour, the L1 distance
//! `|dR| + |dG| + |dB|` (OpenCV's 3-channel rule). On 8-bit input `D` is an integer, which is
//! exactly OpenCV's quantised range table; the output is the unrounded weighted mean (OpenCV
//! rounds it to 8 bits). One- and three-channel images follow OpenCV; four channels use the
//! RGB distance and filter alpha with the same weights; two channels are filtered as two gray
//! planes. [`bilateral8`] runs the same sums on bytes and rounds them (half to even) as OpenCV;
//! the fast paths (see `exact.rs`) evaluate the weights with relative error below `3e-7`.
//!
//! # Grid (Paris & Durand 2006, Chen et al. 2007)
//! Samples are splatted trilinearly into a 3-D grid over `(x / sigma_space, y / sigma_space,
//! g / (255 sigma_range))` with `g` the gray guide (mean of the colour channels, in 8-bit
//! units), every grid cell holding the sums of the channel values and of the weights; the grid
//! is blurred by a Gaussian of one cell along each axis and sliced trilinearly at every pixel.
//! Cost `O(pixels + grid cells)`, independent of `sigma_space`. For colour the range distance is
//! the gray difference, not the RGB L1 distance, so the approximation is coarser there.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod exact;
mod grid;

use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu::{self, Isa};
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Which bilateral algorithm to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BilateralMethod {
    /// The brute-force sum over the circular window.
    #[default]
    Exact,
    /// The bilateral grid approximation.
    Grid,
}

/// Bilateral settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BilateralParams {
    /// Spatial Gaussian standard deviation, pixels (in `(0, 100]`).
    pub sigma_space: f32,
    /// Range Gaussian standard deviation in image units (1 = full scale; OpenCV's `sigmaColor`
    /// is `255` times this), in `(0, 100]`.
    pub sigma_range: f32,
    /// Window diameter (odd or even, as OpenCV `d`; radius `d / 2`); default `2 round(1.5
    /// sigma_space) + 1`. Exact method only.
    pub diameter: Option<usize>,
    /// Algorithm.
    pub method: BilateralMethod,
}

impl Default for BilateralParams {
    fn default() -> Self {
        Self {
            sigma_space: 3.0,
            sigma_range: 0.1,
            diameter: None,
            method: BilateralMethod::Exact,
        }
    }
}

/// Accepted `sigma_space` (pixels).
pub const SIGMA_SPACE: Range = Range::positive(100.0);
/// Accepted `sigma_range` (intensity units, 1 = full scale).
pub const SIGMA_RANGE: Range = Range::positive(100.0);
/// Accepted window `diameter` (pixels).
pub const DIAMETER: Range = Range::int(1, 201);

impl BilateralParams {
    fn validate(&self) -> Result<(), KernelError> {
        SIGMA_SPACE.check("sigma_space", self.sigma_space)?;
        SIGMA_RANGE.check("sigma_range", self.sigma_range)?;
        if let Some(d) = self.diameter {
            DIAMETER.check("diameter", d)?;
        }
        Ok(())
    }

    /// Window radius (OpenCV's rule).
    pub fn radius(&self) -> usize {
        let r = match self.diameter {
            Some(d) => d / 2,
            None => (1.5 * self.sigma_space).round_ties_even() as usize,
        };
        r.max(1)
    }
}

fn check(
    img_w: usize,
    img_h: usize,
    c: usize,
    params: &BilateralParams,
) -> Result<bool, KernelError> {
    params.validate()?;
    if c > 5 {
        return Err(KernelError::invalid("image", "at most 4 channels"));
    }
    Ok(img_w > 0 && img_h > 0)
}

/// Range-distance channels of a `c`-channel image run together: RGB for 3 and 4 channels,
/// the single plane for 1; `None` for the layouts filtered plane by plane.
fn distance_channels(c: usize) -> Option<usize> {
    match c {
        1 => Some(1),
        3 | 4 => Some(3),
        _ => None,
    }
}

/// The exact method on `f32` with the instruction set `isa`.
fn exact_f32(
    img: &Image,
    p: &BilateralParams,
    isa: Isa,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let Some(nd) = distance_channels(c) else {
        let outs = img
            .split()
            .iter()
            .map(|pl| exact_f32(pl, p, isa, stop))
            .collect::<Result<Vec<_>, _>>()?;
        return Image::merge(&outs);
    };
    let mut out = vec![0f32; w * h * c];
    exact::run(
        img.data(),
        (w, h),
        nd,
        p,
        isa,
        |v| v * 255.0,
        |v| v / 255.0,
        &mut out,
        stop,
    )?;
    Image::from_vec(w, h, c, out)
}

/// `v` in `[0, 255.5)` rounded half to even (as `cvRound`) to a byte: adding `1.5 * 2^23`
/// rounds in the default rounding mode and leaves the integer in the low mantissa bits, with
/// no call to `rintf` (SSE2 has no rounding instruction). A mean of bytes lies in `[0, 255]`.
#[inline]
fn round_byte(v: f32) -> u8 {
    const MAGIC: f32 = 12_582_912.0;
    (v + MAGIC).to_bits() as u8
}

/// The exact method on bytes with the instruction set `isa`.
fn exact_u8(
    img: &Image8,
    p: &BilateralParams,
    isa: Isa,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let Some(nd) = distance_channels(c) else {
        let mut out = vec![0u8; w * h * c];
        for k in 0..c {
            let plane: Vec<u8> = img.data().iter().skip(k).step_by(c).copied().collect();
            let o = exact_u8(&Image8::from_vec(w, h, 1, plane)?, p, isa, stop)?;
            for (d, &v) in out.iter_mut().skip(k).step_by(c).zip(o.data()) {
                *d = v;
            }
        }
        return Image8::from_vec(w, h, c, out);
    };
    let mut out = vec![0u8; w * h * c];
    exact::run(
        img.data(),
        (w, h),
        nd,
        p,
        isa,
        f32::from,
        round_byte,
        &mut out,
        stop,
    )?;
    Image8::from_vec(w, h, c, out)
}

/// Bilateral filter of `img` (see the module doc for the definition and conventions).
pub fn bilateral(
    img: &Image,
    params: &BilateralParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    if !check(img.width(), img.height(), img.channels(), params)? {
        return Ok(img.clone());
    }
    match params.method {
        BilateralMethod::Exact => exact_f32(img, params, cpu::isa(), stop),
        BilateralMethod::Grid => grid::grid(img, params, stop),
    }
}

/// Bilateral filter of an 8-bit image, the result rounded to bytes (half to even), as
/// `cv2.bilateralFilter` on `uint8`. The exact method pads the bytes into `f32` planes once and
/// runs the row kernels of [`bilateral`] on them (sums in `f32`, as OpenCV), rounding each
/// result; the grid method filters `img.to_f32()` and rounds.
pub fn bilateral8(
    img: &Image8,
    params: &BilateralParams,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    if !check(img.width(), img.height(), img.channels(), params)? {
        return Ok(img.clone());
    }
    match params.method {
        BilateralMethod::Exact => exact_u8(img, params, cpu::isa(), stop),
        BilateralMethod::Grid => Ok(Image8::from_f32_rounded(&grid::grid(
            &img.to_f32(),
            params,
            stop,
        )?)),
    }
}

/// Reference: the exact definition evaluated with `f64` and `exp` per weight.
pub fn bilateral_naive(img: &Image, params: &BilateralParams) -> Image {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let r = params.radius() as isize;
    let ss = f64::from(params.sigma_space);
    let sc = 255.0 * f64::from(params.sigma_range);
    let nd = match c {
        1 => 1,
        3 | 4 => 3,
        _ => 0,
    };
    let at = |x: isize, y: isize, k: usize| {
        let sx = source_index(x, w, Padding::Reflect).unwrap_or(0);
        let sy = source_index(y, h, Padding::Reflect).unwrap_or(0);
        255.0 * f64::from(img.get(sx, sy, k))
    };
    Image::from_fn(w, h, c, |x, y, ch| {
        let (x, y) = (x as isize, y as isize);
        let (mut num, mut den) = (0.0, 0.0);
        for dy in -r..=r {
            for dx in -r..=r {
                let d2 = (dx * dx + dy * dy) as f64;
                if d2.sqrt() > r as f64 {
                    continue;
                }
                let dist: f64 = if nd == 0 {
                    (at(x + dx, y + dy, ch) - at(x, y, ch)).abs()
                } else {
                    (0..nd)
                        .map(|k| (at(x + dx, y + dy, k) - at(x, y, k)).abs())
                        .sum()
                };
                let wt = (-d2 / (2.0 * ss * ss)).exp() * (-dist * dist / (2.0 * sc * sc)).exp();
                num += wt * at(x + dx, y + dy, ch);
                den += wt;
            }
        }
        (num / den / 255.0) as f32
    })
}

/// Reference for [`bilateral8`]: [`bilateral_naive`] of the bytes, rounded.
pub fn bilateral8_naive(img: &Image8, params: &BilateralParams) -> Image8 {
    Image8::from_f32_rounded(&bilateral_naive(&img.to_f32(), params))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::image::psnr;
    use crate::kernels::testutil::rng;

    fn test_image(w: usize, h: usize, c: usize, seed: u64) -> Image {
        let mut r = rng(seed);
        // Piecewise-smooth plus noise: edges make the range kernel matter.
        Image::from_fn(w, h, c, |x, y, k| {
            let base = if (x + 2 * y) % 23 < 11 { 0.2 } else { 0.75 } + 0.05 * k as f32;
            let n = (r() % 1000) as f32 / 1000.0 - 0.5;
            (((base + 0.1 * n) * 255.0).round() / 255.0).clamp(0.0, 1.0)
        })
    }

    #[test]
    fn exp2_neg_is_accurate() {
        for i in 0..4000 {
            let t = i as f32 * 0.01;
            let e = (-f64::from(t)).exp2();
            let got = f64::from(exact::exp2_neg(t));
            assert!((got - e).abs() <= 3e-7 * e + 1e-37, "{t}: {got} vs {e}");
        }
        assert!(exact::exp2_neg(1e6) < 1e-37);
        assert!((exact::exp2_neg(f32::NAN) - 1.0).abs() < 1e-6);
    }

    /// Layouts and windows covering one plane, RGB, RGBA and per-plane two channels, widths
    /// below, at and above a vector (tails), odd and even diameters and the default.
    const CASES: [(usize, usize, Option<usize>); 6] = [
        (37, 1, None),
        (37, 3, Some(7)),
        (23, 4, Some(4)),
        (37, 2, None),
        (9, 3, Some(5)),
        (16, 1, Some(3)),
    ];

    #[test]
    fn exact_matches_naive() {
        for isa in cpu::available() {
            // 70 rows: bands of 32 rows, the last one short.
            for (w, h, c, d) in
                CASES
                    .map(|(w, c, d)| (w, 21, c, d))
                    .into_iter()
                    .chain([(20, 70, 3, Some(7))])
            {
                let img = test_image(w, h, c, c as u64);
                let p = BilateralParams {
                    sigma_space: 2.0,
                    sigma_range: 0.15,
                    diameter: d,
                    method: BilateralMethod::Exact,
                };
                let got = exact_f32(&img, &p, isa, Stop::never()).unwrap();
                let want = bilateral_naive(&img, &p);
                let err = got
                    .data()
                    .iter()
                    .zip(want.data())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f32::max);
                assert!(err < 2e-5, "{isa:?} {w}x{h}x{c}: max error {err}");
            }
        }
    }

    /// Largest absolute difference and the number of differing samples.
    fn diff8(a: &Image8, b: &Image8) -> (u8, usize) {
        a.data()
            .iter()
            .zip(b.data())
            .fold((0, 0), |(m, n), (&x, &y)| {
                (m.max(x.abs_diff(y)), n + usize::from(x != y))
            })
    }

    #[test]
    fn bytes_match_naive_and_the_f32_kernel() {
        for isa in cpu::available() {
            for (w, c, d) in CASES {
                let img = test_image(w, 21, c, 10 + c as u64);
                let img8 = Image8::from_f32_exact(&img).unwrap();
                // 1e-30: every weight but the centre's vanishes.
                for sigma_range in [0.05, 0.15, 2.0, 1e-30] {
                    let p = BilateralParams {
                        sigma_space: 2.0,
                        sigma_range,
                        diameter: d,
                        method: BilateralMethod::Exact,
                    };
                    let got = exact_u8(&img8, &p, isa, Stop::never()).unwrap();
                    let f =
                        Image8::from_f32_rounded(&exact_f32(&img, &p, isa, Stop::never()).unwrap());
                    let naive = if sigma_range < 1e-20 {
                        img8.clone()
                    } else {
                        bilateral8_naive(&img8, &p)
                    };
                    for (name, want) in [("naive", naive), ("f32", f)] {
                        let (max, n) = diff8(&got, &want);
                        // Only halfway cases may round either way.
                        assert!(
                            max <= 1 && n * 200 <= got.data().len(),
                            "{isa:?} {w}x21x{c} vs {name}: {max} {n}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn bytes_round_half_to_even() {
        for (v, b) in [
            (0.0, 0),
            (2.5, 2),
            (3.5, 4),
            (3.49, 3),
            (254.5, 254),
            (255.0, 255),
        ] {
            assert_eq!(round_byte(v), b, "{v}");
        }
    }

    #[test]
    fn grid_approximates_exact() {
        for c in [1, 3] {
            let img = test_image(64, 48, c, 7);
            let p = BilateralParams {
                sigma_space: 3.0,
                sigma_range: 0.1,
                diameter: None,
                method: BilateralMethod::Exact,
            };
            let ex = bilateral(&img, &p, Stop::never()).unwrap();
            let gr = bilateral(
                &img,
                &BilateralParams {
                    method: BilateralMethod::Grid,
                    ..p
                },
                Stop::never(),
            )
            .unwrap();
            let db = psnr(&gr, &ex, 1.0).unwrap();
            assert!(db > 28.0, "{c} channels: grid PSNR {db}");
        }
    }

    #[test]
    fn constant_image_is_fixed_and_params_checked() {
        let img = Image::filled(9, 9, 3, 0.4);
        let img8 = Image8::filled(9, 9, 3, 102);
        for method in [BilateralMethod::Exact, BilateralMethod::Grid] {
            let p = BilateralParams {
                method,
                ..Default::default()
            };
            let o = bilateral(&img, &p, Stop::never()).unwrap();
            assert!(o.data().iter().all(|v| (v - 0.4).abs() < 1e-5));
            assert_eq!(bilateral8(&img8, &p, Stop::never()).unwrap(), img8);
        }
        let bad = BilateralParams {
            sigma_space: 0.0,
            ..Default::default()
        };
        assert!(bilateral(&img, &bad, Stop::never()).is_err());
        let bad = BilateralParams {
            sigma_range: f32::NAN,
            ..Default::default()
        };
        assert!(bilateral(&img, &bad, Stop::never()).is_err());
        let bad = BilateralParams {
            diameter: Some(0),
            ..Default::default()
        };
        assert!(bilateral(&img, &bad, Stop::never()).is_err());
        assert!(bilateral8(&img8, &bad, Stop::never()).is_err());
    }
}

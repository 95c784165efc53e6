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

use rayon::prelude::*;

use super::bytes;
use crate::kernels::border::source_index;
use crate::kernels::cpu;
use crate::kernels::filter::gaussian::check_padding;
use crate::kernels::filter::separable::{Window, correlate_separable};
use crate::kernels::fresh::Fresh;
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Padding, Stop};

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

/// The checks of both paths: `dx`, `dy` in [`SHIFT`], a padding the taps support.
fn check_params(params: &TranslateParams) -> Result<(), KernelError> {
    SHIFT.check("dx", params.dx)?;
    SHIFT.check("dy", params.dy)?;
    check_padding(params.padding)
}

/// Shifts every channel by `(dx, dy)` pixels (see the module docs). Errors: non-finite or too
/// large `dx`/`dy`, bad padding, empty image.
pub fn translate(
    img: &Image,
    params: &TranslateParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_params(params)?;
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

/// [`translate`] of an 8-bit image, rounded to 8 bits: the same taps ([`shift_taps`]) applied in
/// `f32` to the byte levels `k` (a column pass into one padded row, then the row pass, both on
/// contiguous samples, vectorised for the CPU's widest tier; rows over both cores), each output
/// `round(clamp(v, 0, 255))`. Equal to the float path rounded to 8 bits (`unit_to_byte`) except
/// where the exact value lies within `f32` rounding of a half level, which either may round
/// the other way: within one level everywhere (tested). Integer shifts copy exactly. Errors as
/// [`translate`], and a `constant` padding that is not an 8-bit level
/// ([`Padding::constant_u8`]).
pub fn translate8(
    img: &Image8,
    params: &TranslateParams,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    translate8_with(img, params, stop, cpu::isa())
}

/// [`translate8`] on the tier `isa` (the same bytes on every tier).
fn translate8_with(
    img: &Image8,
    params: &TranslateParams,
    stop: Stop<'_>,
    isa: cpu::Isa,
) -> Result<Image8, KernelError> {
    check_params(params)?;
    let Some(fill) = params.padding.constant_u8() else {
        return Err(KernelError::invalid(
            "padding",
            "an 8-bit translation needs a constant k / 255",
        ));
    };
    let ((w, h), cn) = (img.dims(), img.channels());
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let (sx, tx) = shift_taps(f64::from(params.dx), params.interpolation);
    let (sy, ty) = shift_taps(f64::from(params.dy), params.interpolation);
    let (kw, padding, fill) = (tx.len(), params.padding, f32::from(fill));
    let rs = w * cn;
    // Column m of the padded row (length w + kw - 1) reads image column cols[m] (None: the
    // constant). The run [lo, hi) maps to m + sx unchanged and is copied whole.
    let ext_w = w + kw - 1;
    let cols: Vec<Option<usize>> = (0..ext_w)
        .map(|m| source_index(m as isize + sx, w, padding))
        .collect();
    let lo = (-sx).clamp(0, ext_w as isize) as usize;
    let hi = (w as isize - sx).clamp(lo as isize, ext_w as isize) as usize;
    let src = img.data();
    let mut out = Fresh::new(rs * h);
    const BAND: usize = 8;
    out.par_chunks_mut(rs * BAND)
        .enumerate()
        .try_for_each_init(
            || (vec![0f32; ext_w * cn], vec![0f32; rs]),
            |(ext, acc), (band, ochunk)| {
                stop.check()?;
                for (k, orow) in ochunk.chunks_exact_mut(rs).enumerate() {
                    let y = (band * BAND + k) as isize;
                    isa.run(
                        #[inline(always)]
                        || {
                            // Column pass into the interior of `ext` (columns lo..hi).
                            if lo == hi {
                                return;
                            }
                            let mid = &mut ext[lo * cn..hi * cn];
                            let first = (lo as isize + sx) as usize * cn;
                            let len = mid.len();
                            let row = |r: usize| &src[r * rs + first..r * rs + first + len];
                            let rows = |j: usize| source_index(y + sy + j as isize, h, padding);
                            // Two taps on two image rows (the bilinear interior): one pass,
                            // the same sum `t0 a + t1 b` as the general loop's `0 + t0 a + t1 b`.
                            if let ([t0, t1], Some(a), Some(b)) = (ty.as_slice(), rows(0), rows(1))
                            {
                                for ((m, &a), &b) in mid.iter_mut().zip(row(a)).zip(row(b)) {
                                    *m = t0 * f32::from(a) + t1 * f32::from(b);
                                }
                                return;
                            }
                            mid.fill(0.0);
                            for (j, &t) in ty.iter().enumerate() {
                                match rows(j) {
                                    Some(r) => {
                                        for (a, &b) in mid.iter_mut().zip(row(r)) {
                                            *a += t * f32::from(b);
                                        }
                                    }
                                    None => {
                                        for a in mid.iter_mut() {
                                            *a += t * fill;
                                        }
                                    }
                                }
                            }
                        },
                    );
                    // The padded columns: copies of interior columns or the constant, itself
                    // through the column taps (out-of-range rows included), as the float path.
                    for m in (0..lo).chain(hi..ext_w) {
                        let col = &cols[m];
                        for c in 0..cn {
                            ext[m * cn + c] = match col {
                                Some(i) => {
                                    let mut a = 0.0;
                                    for (j, &t) in ty.iter().enumerate() {
                                        let v = match source_index(y + sy + j as isize, h, padding)
                                        {
                                            Some(r) => f32::from(src[r * rs + i * cn + c]),
                                            None => fill,
                                        };
                                        a += t * v;
                                    }
                                    a
                                }
                                None => fill,
                            };
                        }
                    }
                    // Two taps: the sum and the rounding in one pass (the same value as the
                    // general loop's `0 + t0 e0 + t1 e1`).
                    if let &[t0, t1] = tx.as_slice() {
                        bytes::two_tap_bytes(ext, cn, [t0, t1], orow, isa);
                        continue;
                    }
                    isa.run(
                        #[inline(always)]
                        || {
                            acc.fill(0.0);
                            for (i, &t) in tx.iter().enumerate() {
                                for (a, &e) in acc.iter_mut().zip(&ext[i * cn..i * cn + rs]) {
                                    *a += t * e;
                                }
                            }
                        },
                    );
                    bytes::levels_to_bytes(acc, orow, isa);
                }
                Ok::<(), KernelError>(())
            },
        )?;
    // SAFETY: the bands are whole rows of `rs` bytes, and every row was written whole (by
    // `two_tap_bytes` or `levels_to_bytes`, `rs` samples); a cancelled pass returned above.
    Image8::from_vec(w, h, cn, unsafe { out.assume_init() })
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
    fn translate8_is_the_float_path_rounded_within_one_level_at_halves() {
        use crate::kernels::image8::unit_to_byte;
        use crate::kernels::testutil::random_image8;
        let paddings = [
            Padding::Zero,
            Padding::Constant(77.0 / 255.0),
            Padding::Replicate,
            Padding::Circular,
            Padding::Reflect,
            Padding::Symmetric,
        ];
        let shifts = [
            (10.5, -7.25),
            (0.3, 0.0),
            (-2.0, 3.0),
            (-0.75, 1.6),
            (40.5, 1.0),
            (-33.2, -50.5),
        ];
        for (i, (w, h, c)) in [(1, 1, 1), (17, 13, 3), (31, 9, 4), (5, 22, 1), (70, 21, 3)]
            .into_iter()
            .enumerate()
        {
            let img = random_image8(w, h, c, 40 + i as u64);
            let f = img.to_f32();
            for interpolation in ALL {
                for padding in paddings {
                    for (dx, dy) in shifts {
                        let p = TranslateParams {
                            dx,
                            dy,
                            interpolation,
                            padding,
                        };
                        let got = translate8(&img, &p, Stop::never()).unwrap();
                        for isa in cpu::available() {
                            let other = translate8_with(&img, &p, Stop::never(), isa).unwrap();
                            assert_eq!(other, got, "{w}x{h}x{c} {p:?} {isa:?}");
                        }
                        let want = translate(&f, &p, Stop::never()).unwrap();
                        assert_eq!((got.dims(), got.channels()), ((w, h), c));
                        for (&g, &v) in got.data().iter().zip(want.data()) {
                            let r = unit_to_byte(v);
                            if g != r {
                                // Only where the exact value is (within rounding) a half level.
                                let t = v.clamp(0.0, 1.0) * 255.0;
                                assert!(
                                    g.abs_diff(r) == 1 && (t - t.floor() - 0.5).abs() < 2e-3,
                                    "{w}x{h}x{c} {p:?}: {g} vs {v}"
                                );
                            }
                        }
                    }
                }
            }
        }
        let p = TranslateParams {
            dx: 0.5,
            padding: Padding::Constant(0.5 / 255.0),
            ..Default::default()
        };
        assert!(translate8(&Image8::filled(3, 3, 1, 9), &p, Stop::never()).is_err());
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

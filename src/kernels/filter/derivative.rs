//! Image derivatives: Sobel, Scharr and Gaussian derivatives, with the gradient's magnitude,
//! orientation and directional derivative.
//!
//! Conventions (as OpenCV's `Sobel`/`Scharr`): `x` to the right, `y` down; `I_x > 0` where
//! intensity grows to the right, `I_y > 0` where it grows downwards. Filters are correlations
//! with centred 3-tap (or `2r + 1`-tap) kernels:
//!
//! | operator | `I_x` = rows `d` x columns `s` | response to the ramp `I = x` |
//! |---|---|---|
//! | Sobel | `d = [-1, 0, 1]`, `s = [1, 2, 1]` | 8 (OpenCV `Sobel(dx=1, ksize=3, scale=1)`) |
//! | Scharr | `d = [-1, 0, 1]`, `s = [3, 10, 3]` | 32 (OpenCV `Scharr(dx=1)`) |
//! | Gaussian(sigma) | `d[k] ∝ k g(k)`, `s = g` | 1 (a true derivative estimate) |
//!
//! Sobel and Scharr are unnormalised exactly as OpenCV (divide by 8 or 32 for per-pixel slopes).
//! The Gaussian derivative uses the radius of [`gaussian_radius`]; its first-order taps are
//! scaled so that a unit ramp gives exactly 1, the second-order taps (`∝ (k^2 - sigma^2) g(k)`)
//! sum to zero and give exactly 1 on `x^2 / 2`. `I_y` uses the transposed kernel.
//!
//! - magnitude `sqrt(I_x^2 + I_y^2)`;
//! - orientation `atan2(I_y, I_x)` in radians, `(-pi, pi]`, measured from `+x` towards `+y`
//!   (clockwise on screen, since `y` points down);
//! - directional derivative `I_theta = cos(theta) I_x + sin(theta) I_y` (same frame).

use crate::kernels::Padding;
use crate::kernels::border::source_index;
use crate::kernels::filter::gaussian::{
    check_padding, check_sigma, gaussian_kernel_1d, gaussian_radius,
};
use crate::kernels::filter::separable::{Window, correlate_separable};
use crate::kernels::fresh::Fresh;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted direction `theta` of a directional derivative (radians; any angle is meaningful,
/// the bound only keeps `cos` / `sin` accurate in `f32`).
pub const THETA: Range = Range::closed(-1000.0, 1000.0);

/// Which derivative filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DerivativeOperator {
    /// 3x3 Sobel (OpenCV scale).
    Sobel,
    /// 3x3 Scharr (OpenCV scale).
    Scharr,
    /// Derivative of a Gaussian of standard deviation `sigma` pixels (unit-slope normalised).
    Gaussian {
        /// Standard deviation in pixels, `(0, 100]`.
        sigma: f32,
    },
}

/// First derivatives along `x` and `y`.
#[derive(Clone, Debug, PartialEq)]
pub struct Gradient {
    /// `I_x`.
    pub gx: Image,
    /// `I_y`.
    pub gy: Image,
}

/// Second derivatives of a Gaussian-smoothed image.
#[derive(Clone, Debug, PartialEq)]
pub struct Hessian {
    /// `I_xx`.
    pub ixx: Image,
    /// `I_xy`.
    pub ixy: Image,
    /// `I_yy`.
    pub iyy: Image,
}

/// `f(a, b)` sample by sample, in parallel chunks (`f` inlined into a loop compiled for the
/// CPU's widest tier, so plain arithmetic vectorises; library calls stay calls).
fn zip_map(a: &Image, b: &Image, f: impl Fn(f32, f32) -> f32 + Sync) -> Image {
    use rayon::prelude::*;
    assert_eq!(a.data().len(), b.data().len(), "zip_map of unequal images");
    let mut data = Fresh::new(a.data().len());
    let isa = crate::kernels::cpu::isa();
    data.par_chunks_mut(1 << 15)
        .zip(
            a.data()
                .par_chunks(1 << 15)
                .zip(b.data().par_chunks(1 << 15)),
        )
        .for_each(|(o, (x, y))| {
            isa.run(
                #[inline(always)]
                || {
                    for ((o, &x), &y) in o.iter_mut().zip(x).zip(y) {
                        o.write(f(x, y));
                    }
                },
            )
        });
    // SAFETY: the chunks cover the buffer and the loop wrote every element (the inputs have its
    // length).
    let data = unsafe { data.assume_init() };
    Image::from_vec(a.width(), a.height(), a.channels(), data).expect("same size")
}

/// `atan2(y, x)` in `(-pi, pi]` without a library call (so it vectorises): the ratio of the
/// smaller to the larger magnitude in `[0, 1]`, reduced to `|t| <= tan(pi / 8)` by
/// `atan a = pi / 4 + atan((a - 1) / (a + 1))`, Cephes' `atanf` polynomial, then the octant
/// and quadrant folds. Within 5e-7 rad of the exact angle (tested); signed zeros and NaN as
/// libm (`atan2(+-0, -0) = +-pi`).
#[inline(always)]
pub fn atan2_fast(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (mn, mx) = (ax.min(ay), ax.max(ay));
    let a = if mx == 0.0 { 0.0 } else { mn / mx };
    let big = a > 0.414_213_57;
    let t = if big { (a - 1.0) / (a + 1.0) } else { a };
    let z = t * t;
    let p =
        (((8.053_744_5e-2 * z - 1.387_768_6e-1) * z + 1.997_771_1e-1) * z - 3.333_295e-1) * z * t
            + t;
    let mut r = if big { p + FRAC_PI_4 } else { p };
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x.is_sign_negative() {
        r = PI - r;
    }
    let r = r.copysign(y);
    if x.is_nan() || y.is_nan() {
        f32::NAN
    } else {
        r
    }
}

/// `hypot(x, y)` as glibc's `hypotf` computes it: the exact squares summed in `f64`, square
/// root, rounded to `f32` (so the same bits as [`f32::hypot`] there, and vectorisable).
#[inline(always)]
fn hypot_f64(x: f32, y: f32) -> f32 {
    let (x, y) = (f64::from(x), f64::from(y));
    (x * x + y * y).sqrt() as f32
}

impl Gradient {
    /// `sqrt(I_x^2 + I_y^2)`.
    pub fn magnitude(&self) -> Image {
        zip_map(&self.gx, &self.gy, hypot_f64)
    }

    /// `atan2(I_y, I_x)` in radians (`y` down), within 5e-7 rad of the exact angle
    /// ([`atan2_fast`], vectorised).
    pub fn orientation(&self) -> Image {
        zip_map(&self.gx, &self.gy, |x, y| atan2_fast(y, x))
    }

    /// `cos(theta) I_x + sin(theta) I_y`, `theta` in radians from `+x` towards `+y`.
    pub fn directional(&self, theta: f32) -> Image {
        let (s, c) = theta.sin_cos();
        zip_map(&self.gx, &self.gy, |x, y| c * x + s * y)
    }
}

/// `(derivative taps, smoothing taps)` of a first-order operator, correlation order.
pub fn derivative_taps(op: DerivativeOperator) -> Result<(Vec<f32>, Vec<f32>), KernelError> {
    Ok(match op {
        DerivativeOperator::Sobel => (vec![-1.0, 0.0, 1.0], vec![1.0, 2.0, 1.0]),
        DerivativeOperator::Scharr => (vec![-1.0, 0.0, 1.0], vec![3.0, 10.0, 3.0]),
        DerivativeOperator::Gaussian { sigma } => {
            check_sigma("sigma", sigma)?;
            let r = gaussian_radius(sigma).max(1);
            let g = gaussian_kernel_1d(sigma, r);
            (gaussian_derivative_taps(sigma, r, 1), g)
        }
    })
}

/// Correlation taps of the `order`-th (1 or 2) derivative of a Gaussian, radius `r`, normalised
/// so that `sum_k d[k] k = 1` (order 1) or `sum_k d[k] = 0` and `sum_k d[k] k^2 / 2 = 1`
/// (order 2).
pub fn gaussian_derivative_taps(sigma: f32, r: usize, order: u32) -> Vec<f32> {
    let s2 = f64::from(sigma) * f64::from(sigma);
    let ks: Vec<f64> = (0..=2 * r).map(|i| i as f64 - r as f64).collect();
    let g: Vec<f64> = ks.iter().map(|k| (-k * k / (2.0 * s2)).exp()).collect();
    let d: Vec<f64> = if order == 1 {
        let raw: Vec<f64> = ks.iter().zip(&g).map(|(k, g)| k * g).collect();
        let m: f64 = raw.iter().zip(&ks).map(|(d, k)| d * k).sum();
        raw.iter().map(|d| d / m).collect()
    } else {
        let raw: Vec<f64> = ks.iter().zip(&g).map(|(k, g)| (k * k - s2) * g).collect();
        let mean = raw.iter().sum::<f64>() / g.iter().sum::<f64>();
        let zero: Vec<f64> = raw.iter().zip(&g).map(|(d, g)| d - mean * g).collect();
        let m: f64 = zero.iter().zip(&ks).map(|(d, k)| d * k * k / 2.0).sum();
        zero.iter().map(|d| d / m).collect()
    };
    d.into_iter().map(|v| v as f32).collect()
}

fn sep(
    img: &Image,
    tx: &[f32],
    ty: &[f32],
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let win = Window::centred(img.width(), img.height(), tx.len(), ty.len());
    correlate_separable(img, tx, ty, &win, padding, stop)
}

/// `I_x` and `I_y` of every channel (see the module table), borders by `padding`
/// (`Reflect` is OpenCV's default). Errors: bad `sigma`, bad padding, empty image.
pub fn gradient(
    gray: &Image,
    op: DerivativeOperator,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Gradient, KernelError> {
    check_padding(padding)?;
    let (d, s) = derivative_taps(op)?;
    let gx = sep(gray, &d, &s, padding, stop)?;
    let gy = sep(gray, &s, &d, padding, stop)?;
    Ok(Gradient { gx, gy })
}

/// [`gradient`] with [`Gradient::magnitude`] and [`Gradient::orientation`], `(gradient,
/// magnitude, orientation)`. For Sobel and Scharr on a one-channel image the four planes come
/// from one pass over the rows (both cores; each row's three padded source rows in cache, the
/// 3x3 sums, `hypot` and [`atan2_fast`] vectorised for the CPU's widest tier): `I_x` and `I_y`
/// equal [`gradient`]'s up to `f32` rounding (the same taps, summed in another order; within
/// 1e-5 of them, tested), the magnitude and orientation are those of these `I_x`, `I_y`. Other
/// operators and colour images: the three calls.
pub fn gradient_polar(
    gray: &Image,
    op: DerivativeOperator,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<(Gradient, Image, Image), KernelError> {
    use rayon::prelude::*;
    let (w, h, c) = (gray.width(), gray.height(), gray.channels());
    let smooth = match op {
        DerivativeOperator::Sobel => Some((1.0f32, 2.0f32)),
        DerivativeOperator::Scharr => Some((3.0, 10.0)),
        DerivativeOperator::Gaussian { .. } => None,
    };
    let Some((s0, s1)) = smooth.filter(|_| c == 1 && w > 0 && h > 0) else {
        let g = gradient(gray, op, padding, stop)?;
        let (m, o) = (g.magnitude(), g.orientation());
        return Ok((g, m, o));
    };
    check_padding(padding)?;
    let n = w * h;
    let (mut gx, mut gy, mut mag, mut ori) =
        (Fresh::new(n), Fresh::new(n), Fresh::new(n), Fresh::new(n));
    let isa = crate::kernels::cpu::isa();
    const BAND: usize = 16;
    gx.par_chunks_mut(w * BAND)
        .zip(gy.par_chunks_mut(w * BAND))
        .zip(
            mag.par_chunks_mut(w * BAND)
                .zip(ori.par_chunks_mut(w * BAND)),
        )
        .enumerate()
        .try_for_each_init(
            || vec![0f32; 3 * (w + 2)],
            |ext, (band, ((bx, by), (bm, bo)))| {
                stop.check()?;
                let rows = bx.len() / w;
                // A ring of the three padded source rows: row `y - 1 + j` in slot
                // `(y - 1 + j) mod 3`, each source row extended once per band.
                let y0 = (band * BAND) as isize;
                let slot = |r: isize| (r + 1).rem_euclid(3) as usize * (w + 2);
                let load = |ext: &mut [f32], r: isize| {
                    let e = &mut ext[slot(r)..slot(r) + w + 2];
                    match source_index(r, h, padding) {
                        Some(sr) => padding.extend_row(gray.row(sr), 1, e),
                        None => e.fill(padding.constant()),
                    }
                };
                load(ext, y0 - 1);
                load(ext, y0);
                for k in 0..rows {
                    let y = y0 + k as isize;
                    load(ext, y + 1);
                    let r = k * w..(k + 1) * w;
                    let (ox, oy) = (&mut bx[r.clone()], &mut by[r.clone()]);
                    let (om, oo) = (&mut bm[r.clone()], &mut bo[r]);
                    let ext = &*ext;
                    isa.run(
                        #[inline(always)]
                        || {
                            let a = &ext[slot(y - 1)..][..w + 2];
                            let b = &ext[slot(y)..][..w + 2];
                            let cc = &ext[slot(y + 1)..][..w + 2];
                            let (a0, a1, a2) = (&a[..w], &a[1..w + 1], &a[2..w + 2]);
                            let (b0, b2) = (&b[..w], &b[2..w + 2]);
                            let (c0, c1, c2) = (&cc[..w], &cc[1..w + 1], &cc[2..w + 2]);
                            let (ox, oy, om, oo) =
                                (&mut ox[..w], &mut oy[..w], &mut om[..w], &mut oo[..w]);
                            for x in 0..w {
                                let dx = s0 * (a2[x] - a0[x])
                                    + s1 * (b2[x] - b0[x])
                                    + s0 * (c2[x] - c0[x]);
                                let dy = (s0 * c0[x] + s1 * c1[x] + s0 * c2[x])
                                    - (s0 * a0[x] + s1 * a1[x] + s0 * a2[x]);
                                ox[x].write(dx);
                                oy[x].write(dy);
                                om[x].write(hypot_f64(dx, dy));
                                oo[x].write(atan2_fast(dy, dx));
                            }
                        },
                    );
                }
                Ok::<(), KernelError>(())
            },
        )?;
    // SAFETY: the bands cover the planes and every row of every band wrote all `w` samples.
    let img = |v: Fresh<f32>| Image::from_vec(w, h, 1, unsafe { v.assume_init() });
    Ok((
        Gradient {
            gx: img(gx)?,
            gy: img(gy)?,
        },
        img(mag)?,
        img(ori)?,
    ))
}

/// Second derivatives with Gaussian derivative filters of standard deviation `sigma`:
/// `I_xx = d2 (rows) x g (columns)`, `I_xy = d1 x d1`, `I_yy = g x d2`.
pub fn hessian(
    gray: &Image,
    sigma: f32,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Hessian, KernelError> {
    check_padding(padding)?;
    check_sigma("sigma", sigma)?;
    let r = gaussian_radius(sigma).max(1);
    let g = gaussian_kernel_1d(sigma, r);
    let d1 = gaussian_derivative_taps(sigma, r, 1);
    let d2 = gaussian_derivative_taps(sigma, r, 2);
    Ok(Hessian {
        ixx: sep(gray, &d2, &g, padding, stop)?,
        ixy: sep(gray, &d1, &d1, padding, stop)?,
        iyy: sep(gray, &g, &d2, padding, stop)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::filter::separable::correlate_reference;
    use std::f32::consts::PI;

    fn ramp(w: usize, h: usize, a: f32, b: f32) -> Image {
        Image::from_fn(w, h, 1, |x, y, _| a * x as f32 + b * y as f32)
    }

    #[test]
    fn gradient_polar_is_gradient_magnitude_orientation() {
        use crate::kernels::testutil::{noise, random_image8};
        let paddings = [
            Padding::Zero,
            Padding::Constant(0.3),
            Padding::Replicate,
            Padding::Circular,
            Padding::Reflect,
            Padding::Symmetric,
        ];
        for (i, (w, h)) in [(1, 1), (2, 3), (17, 9), (40, 21), (5, 50)]
            .into_iter()
            .enumerate()
        {
            let bytes = random_image8(w, h, 1, 5 + i as u64).to_f32();
            for img in [bytes, noise(w, h, 1, 9 + i as u64)] {
                for op in [DerivativeOperator::Sobel, DerivativeOperator::Scharr] {
                    for padding in paddings {
                        let (g, m, o) = gradient_polar(&img, op, padding, Stop::never()).unwrap();
                        let want = gradient(&img, op, padding, Stop::never()).unwrap();
                        let near = |a: &Image, b: &Image, tol: f32| {
                            assert_eq!(a.dims(), b.dims());
                            for (p, q) in a.data().iter().zip(b.data()) {
                                assert!(
                                    (p - q).abs() <= tol,
                                    "{w}x{h} {op:?} {padding:?}: {p} vs {q}"
                                );
                            }
                        };
                        near(&g.gx, &want.gx, 1e-5);
                        near(&g.gy, &want.gy, 1e-5);
                        near(&m, &g.magnitude(), 0.0);
                        near(&o, &g.orientation(), 0.0);
                    }
                }
            }
        }
        // Gaussian and colour images take the three calls.
        let img = noise(9, 7, 3, 1);
        let op = DerivativeOperator::Gaussian { sigma: 1.2 };
        let (g, m, _) = gradient_polar(&img, op, Padding::Reflect, Stop::never()).unwrap();
        assert_eq!(
            g,
            gradient(&img, op, Padding::Reflect, Stop::never()).unwrap()
        );
        assert_eq!(m, g.magnitude());
    }

    #[test]
    fn ramps_give_opencv_scales() {
        let img = ramp(30, 10, 1.0, 0.0);
        for (op, scale) in [
            (DerivativeOperator::Sobel, 8.0),
            (DerivativeOperator::Scharr, 32.0),
            (DerivativeOperator::Gaussian { sigma: 1.5 }, 1.0),
        ] {
            let g = gradient(&img, op, Padding::Reflect, Stop::never()).unwrap();
            // Interior (away from the reflected border): exact slope, no y derivative.
            let r = 7;
            for y in 0..10 {
                for x in r..30 - r {
                    assert!((g.gx.get(x, y, 0) - scale).abs() < 1e-4 * scale, "{op:?}");
                }
            }
            assert!(g.gy.data().iter().all(|v| v.abs() < 1e-5));
        }
        // y grows downwards: a ramp in y gives a positive I_y, orientation +pi/2.
        let g = gradient(
            &ramp(9, 9, 0.0, 2.0),
            DerivativeOperator::Sobel,
            Padding::Replicate,
            Stop::never(),
        )
        .unwrap();
        assert_eq!(g.gy.get(4, 4, 0), 16.0);
        assert!((g.orientation().get(4, 4, 0) - PI / 2.0).abs() < 1e-6);
    }

    #[test]
    fn sobel_matches_the_2d_definition() {
        let img = Image::from_fn(11, 8, 1, |x, y, _| ((x * 7 + y * 13) % 11) as f32 / 11.0);
        let k = [-1.0, 0.0, 1.0, -2.0, 0.0, 2.0, -1.0, 0.0, 1.0];
        let win = Window::centred(11, 8, 3, 3);
        let want = correlate_reference(&img, &k, &win, Padding::Reflect);
        let g = gradient(
            &img,
            DerivativeOperator::Sobel,
            Padding::Reflect,
            Stop::never(),
        )
        .unwrap();
        for (a, b) in g.gx.data().iter().zip(want.data()) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn atan2_fast_is_within_5e7_rad() {
        let mut x = 17u32;
        let mut next = || {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let m = (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
            // Magnitudes from 1e-6 to 1e4, both signs.
            m * 10f32.powi((x % 11) as i32 - 5)
        };
        let mut worst = 0f64;
        for _ in 0..500_000 {
            let (a, b) = (next(), next());
            let want = f64::from(a).atan2(f64::from(b));
            let got = f64::from(atan2_fast(a, b));
            worst = worst.max((got - want).abs());
        }
        assert!(worst < 5e-7, "worst {worst}");
        // Integer gradients (Sobel of bytes), axes, diagonals, zeros and NaN.
        for gy in -60i32..=60 {
            for gx in -60i32..=60 {
                let (a, b) = (gy as f32 * 17.0, gx as f32 * 13.0);
                let d = f64::from(atan2_fast(a, b)) - f64::from(a).atan2(f64::from(b));
                assert!(d.abs() < 5e-7, "{a} {b}");
            }
        }
        for (y, x) in [
            (0.0, 0.0),
            (-0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (0.0, -3.0),
            (-0.0, -3.0),
            (2.0, 0.0),
            (-2.0, 0.0),
            (5.0, 5.0),
            (-5.0, -5.0),
        ] {
            assert_eq!(atan2_fast(y, x), f32::atan2(y, x), "{y} {x}");
        }
        assert!(atan2_fast(f32::NAN, 1.0).is_nan() && atan2_fast(1.0, f32::NAN).is_nan());
    }

    #[test]
    fn magnitude_is_hypot() {
        let mut x = 3u32;
        let mut next = || {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (x as i32) as f32 / 2.0f32.powi(23)
        };
        for _ in 0..200_000 {
            let (a, b) = (next(), next());
            assert_eq!(hypot_f64(a, b), a.hypot(b), "{a} {b}");
        }
        for (a, b) in [
            (0.0, 0.0),
            (3.0, 4.0),
            (-1020.0, 1020.0),
            (1e-30, 1e-30),
            (f32::MAX, 1.0),
        ] {
            assert_eq!(hypot_f64(a, b), a.hypot(b), "{a} {b}");
        }
    }

    #[test]
    fn magnitude_orientation_directional() {
        // I = 3x + 4y: the Gaussian gradient is (3, 4) inside.
        let img = ramp(40, 40, 3.0, 4.0);
        let g = gradient(
            &img,
            DerivativeOperator::Gaussian { sigma: 1.0 },
            Padding::Reflect,
            Stop::never(),
        )
        .unwrap();
        let (x, y) = (20, 20);
        assert!((g.magnitude().get(x, y, 0) - 5.0).abs() < 1e-4);
        assert!((g.orientation().get(x, y, 0) - 4f32.atan2(3.0)).abs() < 1e-5);
        let t = 0.3f32;
        let want = 3.0 * t.cos() + 4.0 * t.sin();
        assert!((g.directional(t).get(x, y, 0) - want).abs() < 1e-4);
        // Along the gradient the directional derivative is the magnitude.
        assert!((g.directional(4f32.atan2(3.0)).get(x, y, 0) - 5.0).abs() < 1e-4);
    }

    #[test]
    fn second_derivatives_of_a_quadratic() {
        // I = x^2/2 + 3xy - y^2: I_xx = 1, I_xy = 3, I_yy = -2.
        let img = Image::from_fn(48, 48, 1, |x, y, _| {
            let (x, y) = (x as f32 - 24.0, y as f32 - 24.0);
            0.5 * x * x + 3.0 * x * y - y * y
        });
        let h = hessian(&img, 1.5, Padding::Reflect, Stop::never()).unwrap();
        let (x, y) = (24, 24);
        assert!((h.ixx.get(x, y, 0) - 1.0).abs() < 1e-3);
        assert!((h.ixy.get(x, y, 0) - 3.0).abs() < 1e-3);
        assert!((h.iyy.get(x, y, 0) + 2.0).abs() < 1e-3);
    }

    #[test]
    fn bad_sigma_is_rejected() {
        let img = Image::zeros(4, 4, 1);
        let e = gradient(
            &img,
            DerivativeOperator::Gaussian { sigma: -1.0 },
            Padding::Zero,
            Stop::never(),
        );
        assert!(matches!(e, Err(KernelError::Invalid { field, .. }) if field == "sigma"));
    }
}

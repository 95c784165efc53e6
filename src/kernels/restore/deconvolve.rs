//! Non-blind deconvolution with a known point-spread function.
//!
//! Model: `y = k * x + n` where `*` is convolution with the PSF `k`, whose centre is sample
//! `(kw / 2, kh / 2)` (integer division), as for convolution kernels:
//! `(k * x)(p) = sum_q k(q) x(p - q + c)`. The convolution is computed in the Fourier domain
//! on a periodic canvas; the optical transfer function `H` is the DFT of the PSF placed with its
//! centre on the origin.
//!
//! Closed-form methods (per frequency, `Y` the DFT of the observation):
//! - `Wiener`: `X = conj(H) Y / (|H|^2 + b)` with `b` the scalar noise-to-signal power ratio
//!   (`balance`).
//! - `Tikhonov` (identity regulariser, `min ||k * x - y||^2 + b ||x||^2`): the same closed form
//!   as a scalar-NSR Wiener filter, `X = conj(H) Y / (|H|^2 + b)`.
//! - `Gradient` (`min ||k * x - y||^2 + b (||d_x x||^2 + ||d_y x||^2)`, forward differences):
//!   `X = conj(H) Y / (|H|^2 + b (|D_x|^2 + |D_y|^2))`, `|D_x(u)|^2 = 4 sin^2(pi u / W)`.
//! - `RichardsonLucy`: `x <- x . (k~ * (y / (k * x)))` (`k~` the flipped PSF), from `x = 0.5`,
//!   for `iterations` steps; `y` is clamped to `>= 0` first (the method assumes Poisson data).
//!
//! Borders: with [`EdgeTaper::Reflect`] (default) the image is placed on a larger periodic
//! canvas (at least two PSF sizes and 16 pixels more per axis, rounded up to a fast FFT size);
//! the margin holds the mirror image of the nearest border (`Symmetric` padding) blended by a
//! raised cosine toward the image mean, so the periodic canvas has no jump where it wraps and
//! the circular model does not ring. [`EdgeTaper::None`] treats the image itself as periodic
//! (like scikit-image `wiener`).

use std::sync::{Arc, Mutex, MutexGuard};

use rayon::prelude::*;

use crate::kernels::border::{Padding, source_index};
use crate::kernels::fft::{self, Complex32, Direction};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted `sigma` of [`Psf::Gaussian`] (pixels): at 100 the kernel is 601 x 601.
pub const PSF_SIGMA: Range = Range::closed(0.05, 100.0);
/// Accepted `length` of [`Psf::Motion`] (pixels).
pub const PSF_LENGTH: Range = Range::closed(1.0, 500.0);
/// Largest side (columns and rows) of a [`Psf::Kernel`].
pub const MAX_PSF_SIDE: usize = 257;
/// Accepted `balance` of the closed-form methods (the noise-to-signal ratio or regulariser
/// weight; 0 is the plain inverse filter).
pub const BALANCE: Range = Range::closed(0.0, 1e6);
/// Accepted Richardson-Lucy `iterations`.
pub const ITERATIONS: Range = Range::int(1, 10_000);

/// A point-spread function.
#[derive(Clone, Debug, PartialEq)]
pub enum Psf {
    /// Explicit kernel (one channel, odd or even size, at most [`MAX_PSF_SIDE`] a side;
    /// normalised to unit sum when used).
    Kernel(Image),
    /// Isotropic Gaussian `exp(-(x^2 + y^2) / (2 sigma^2))` on a `2 ceil(3 sigma) + 1` square.
    Gaussian {
        /// Standard deviation in pixels, in [`PSF_SIGMA`].
        sigma: f32,
    },
    /// Linear motion blur: a segment of `length` pixels centred on the kernel centre, at
    /// `angle` degrees counter-clockwise from the +x axis (y grows downwards, so 90 degrees
    /// points up), rasterised with linear interpolation.
    Motion {
        /// Segment length in pixels, in [`PSF_LENGTH`].
        length: f32,
        /// Direction in degrees.
        angle: f32,
    },
}

impl Psf {
    /// The PSF as a unit-sum one-channel kernel image.
    pub fn kernel(&self) -> Result<Image, KernelError> {
        let k = match self {
            Psf::Kernel(k) => {
                if k.channels() != 1 || k.width() == 0 || k.height() == 0 {
                    return Err(KernelError::invalid(
                        "kernel",
                        "must be a non-empty one-channel kernel",
                    ));
                }
                if k.width() > MAX_PSF_SIDE || k.height() > MAX_PSF_SIDE {
                    return Err(KernelError::invalid(
                        "kernel",
                        format!(
                            "must be at most {MAX_PSF_SIDE} x {MAX_PSF_SIDE}, got {} x {}",
                            k.width(),
                            k.height()
                        ),
                    ));
                }
                if k.data().iter().any(|v| !v.is_finite()) {
                    return Err(KernelError::invalid("kernel", "has non-finite values"));
                }
                k.clone()
            }
            Psf::Gaussian { sigma } => {
                PSF_SIGMA.check("sigma", *sigma)?;
                let r = (3.0 * sigma).ceil() as usize;
                let n = 2 * r + 1;
                let s2 = 2.0 * f64::from(*sigma).powi(2);
                Image::from_fn(n, n, 1, |x, y, _| {
                    let (dx, dy) = (x as f64 - r as f64, y as f64 - r as f64);
                    (-(dx * dx + dy * dy) / s2).exp() as f32
                })
            }
            Psf::Motion { length, angle } => {
                PSF_LENGTH.check("length", *length)?;
                if !angle.is_finite() {
                    return Err(KernelError::invalid("angle", "must be finite"));
                }
                let r = (length / 2.0).ceil() as usize + 1;
                let n = 2 * r + 1;
                let mut k = Image::zeros(n, n, 1);
                let (s, c) = f64::from(*angle).to_radians().sin_cos();
                let steps = (f64::from(*length) * 16.0).ceil() as usize + 1;
                for i in 0..steps {
                    let t = (i as f64 / (steps - 1).max(1) as f64 - 0.5) * f64::from(*length);
                    let (px, py) = (r as f64 + t * c, r as f64 - t * s);
                    let (x0, y0) = (px.floor(), py.floor());
                    let (fx, fy) = (px - x0, py - y0);
                    for (dx, dy, wgt) in [
                        (0, 0, (1.0 - fx) * (1.0 - fy)),
                        (1, 0, fx * (1.0 - fy)),
                        (0, 1, (1.0 - fx) * fy),
                        (1, 1, fx * fy),
                    ] {
                        let (x, y) = (x0 as usize + dx, y0 as usize + dy);
                        if x < n && y < n {
                            let v = k.get(x, y, 0) + wgt as f32;
                            k.set(x, y, 0, v);
                        }
                    }
                }
                k
            }
        };
        let sum: f64 = k.data().iter().map(|&v| f64::from(v)).sum();
        if sum.abs() < 1e-12 {
            return Err(KernelError::invalid("kernel", "sums to zero"));
        }
        let mut k = k;
        k.data_mut()
            .iter_mut()
            .for_each(|v| *v = (f64::from(*v) / sum) as f32);
        Ok(k)
    }
}

/// The `w x h` transfer function of `kernel`: its DFT after placing the centre
/// `(kw / 2, kh / 2)` on the origin (samples beyond the canvas wrap around).
pub fn otf(kernel: &Image, w: usize, h: usize) -> Vec<Complex32> {
    let (kw, kh) = kernel.dims();
    let (cx, cy) = (kw / 2, kh / 2);
    let mut buf = vec![Complex32::default(); w * h];
    for j in 0..kh {
        let y = (j as isize - cy as isize).rem_euclid(h as isize) as usize;
        for i in 0..kw {
            let x = (i as isize - cx as isize).rem_euclid(w as isize) as usize;
            buf[y * w + x].re += kernel.get(i, j, 0);
        }
    }
    fft::fft2(&mut buf, w, h, Direction::Forward);
    buf
}

/// The half (columns `0 ..= w/2`, [`fft::rfft2`]'s layout) of [`otf`], from one real-input
/// transform: a real kernel's transfer function is Hermitian.
pub fn otf_half(kernel: &Image, w: usize, h: usize) -> Vec<Complex32> {
    let (kw, kh) = kernel.dims();
    let (cx, cy) = (kw / 2, kh / 2);
    let mut buf = vec![0.0f32; w * h];
    for j in 0..kh {
        let y = (j as isize - cy as isize).rem_euclid(h as isize) as usize;
        for i in 0..kw {
            let x = (i as isize - cx as isize).rem_euclid(w as isize) as usize;
            buf[y * w + x] += kernel.get(i, j, 0);
        }
    }
    fft::rfft2(&buf, w, h)
}

/// `|D_x|^2 + |D_y|^2` of forward differences on a `w x h` periodic canvas.
pub fn gradient_energy(w: usize, h: usize) -> Vec<f32> {
    gradient_energy_columns(w, h, w)
}

/// Columns `0 .. cols` of every row of [`gradient_energy`] (`cols = w / 2 + 1`: the half a
/// real transform keeps).
fn gradient_energy_columns(w: usize, h: usize, cols: usize) -> Vec<f32> {
    let sx: Vec<f32> = (0..cols)
        .map(|u| 4.0 * (std::f32::consts::PI * u as f32 / w as f32).sin().powi(2))
        .collect();
    let mut out = vec![0.0; cols * h];
    for (v, row) in out.chunks_exact_mut(cols).enumerate() {
        let sy = 4.0 * (std::f32::consts::PI * v as f32 / h as f32).sin().powi(2);
        row.iter_mut().zip(&sx).for_each(|(o, &a)| *o = a + sy);
    }
    out
}

/// Border handling of [`deconvolve`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeTaper {
    /// The image is taken as periodic.
    None,
    /// Mirror margin blended to the mean (see the module documentation).
    Reflect,
}

/// Deconvolution method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeconvolveMethod {
    /// Scalar-NSR Wiener filter.
    Wiener,
    /// Identity-regularised least squares.
    Tikhonov,
    /// Gradient-regularised least squares.
    Gradient,
    /// Richardson-Lucy iterations.
    RichardsonLucy,
}

/// Settings of [`deconvolve`].
#[derive(Clone, Debug, PartialEq)]
pub struct DeconvolveParams {
    /// Method.
    pub method: DeconvolveMethod,
    /// Regularisation weight `b` of Wiener (NSR), Tikhonov and Gradient, in [`BALANCE`].
    pub balance: f32,
    /// Richardson-Lucy iterations, in [`ITERATIONS`].
    pub iterations: usize,
    /// Border handling.
    pub taper: EdgeTaper,
    /// Clip the output to [0, 1].
    pub clip: bool,
}

impl Default for DeconvolveParams {
    fn default() -> Self {
        Self {
            method: DeconvolveMethod::Wiener,
            balance: 0.01,
            iterations: 30,
            taper: EdgeTaper::Reflect,
            clip: false,
        }
    }
}

/// A plane placed on a periodic canvas (see [`EdgeTaper`]).
pub(crate) struct Canvas {
    pub w: usize,
    pub h: usize,
    pub cw: usize,
    pub ch: usize,
}

impl Canvas {
    pub(crate) fn new(w: usize, h: usize, kernel: &Image, taper: EdgeTaper) -> Self {
        match taper {
            EdgeTaper::None => Self { w, h, cw: w, ch: h },
            EdgeTaper::Reflect => {
                let m = (2 * kernel.width().max(kernel.height())).max(16);
                Self {
                    w,
                    h,
                    cw: fft::good_size(w + m),
                    ch: fft::good_size(h + m),
                }
            }
        }
    }

    /// Raised-cosine weight and mirrored source index for canvas coordinate `i` of an axis of
    /// `n` image samples on a canvas of `c`.
    fn axis(i: usize, n: usize, c: usize) -> (f32, usize) {
        if i < n {
            return (1.0, i);
        }
        let gap = c - n;
        let t = i - n; // 0 .. gap
        let (d, src) = if t < gap / 2 {
            (t + 1, n as isize + t as isize)
        } else {
            (gap - t, -((gap - t) as isize))
        };
        let half = (gap / 2 + 1) as f32;
        let wgt = 0.5 * (1.0 + (std::f32::consts::PI * d as f32 / half).cos());
        (wgt, source_index(src, n, Padding::Symmetric).unwrap_or(0))
    }

    /// The canvas: the plane at the origin, tapered mirror margins.
    pub(crate) fn embed(&self, plane: &[f32]) -> Vec<f32> {
        if self.cw == self.w && self.ch == self.h {
            return plane.to_vec();
        }
        let mean = plane.iter().map(|&v| f64::from(v)).sum::<f64>() as f32 / plane.len() as f32;
        let xs: Vec<(f32, usize)> = (0..self.cw)
            .map(|i| Self::axis(i, self.w, self.cw))
            .collect();
        let mut out = vec![0.0; self.cw * self.ch];
        out.par_chunks_mut(self.cw)
            .enumerate()
            .for_each(|(j, row)| {
                let (wy, sy) = Self::axis(j, self.h, self.ch);
                let src = &plane[sy * self.w..(sy + 1) * self.w];
                for (o, &(wx, sx)) in row.iter_mut().zip(&xs) {
                    let t = wx * wy;
                    *o = if t == 1.0 {
                        src[sx]
                    } else {
                        mean + t * (src[sx] - mean)
                    };
                }
            });
        out
    }

    /// The image part of a canvas.
    pub(crate) fn crop(&self, canvas: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.w * self.h);
        for row in canvas.chunks_exact(self.cw).take(self.h) {
            out.extend_from_slice(&row[..self.w]);
        }
        out
    }
}

fn check_params(p: &DeconvolveParams) -> Result<(), KernelError> {
    BALANCE.check("balance", p.balance)?;
    if p.method == DeconvolveMethod::RichardsonLucy {
        ITERATIONS.check("iterations", p.iterations)?;
    }
    Ok(())
}

/// Multiplies the spectrum of a real canvas by the Hermitian `g`, given as its half
/// ([`fft::rfft2`]'s layout), and returns the real canvas.
fn apply(canvas: &[f32], w: usize, h: usize, g: &[Complex32]) -> Vec<f32> {
    fft::rfft2_filter(canvas, w, h, g)
}

/// The half spectrum ([`fft::rfft2`]'s layout) of a closed-form method's filter on a
/// `cw x ch` canvas: `conj(H) / (|H|^2 + b)` (Wiener, Tikhonov) or
/// `conj(H) / (|H|^2 + b (|D_x|^2 + |D_y|^2))` (Gradient, 0 where that is 0).
fn filter_half(
    kernel: &Image,
    cw: usize,
    ch: usize,
    method: DeconvolveMethod,
    balance: f32,
) -> Vec<Complex32> {
    let hk = otf_half(kernel, cw, ch);
    match method {
        DeconvolveMethod::Gradient => hk
            .iter()
            .zip(gradient_energy_columns(cw, ch, fft::half_width(cw)))
            .map(|(z, g)| {
                let d = z.norm_sqr() + balance * g;
                if d > 0.0 {
                    z.conj() / d
                } else {
                    Complex32::default()
                }
            })
            .collect(),
        _ => hk
            .par_iter()
            .map(|z| z.conj() / (z.norm_sqr() + balance))
            .collect(),
    }
}

/// Filters [`closed_form_filter`] keeps (the most recently used first).
pub const FILTER_CACHE_ENTRIES: usize = 4;
/// Largest filter (complex values) the cache keeps: 8 Mi values, 64 MiB.
pub const FILTER_CACHE_MAX_VALUES: usize = 8 << 20;

/// What a cached filter was computed from: the kernel's samples (bits), the canvas, the
/// method and the balance (bits), so a hit is the filter [`filter_half`] would compute.
#[derive(PartialEq)]
struct FilterKey {
    kernel: (usize, usize, Vec<u32>),
    canvas: (usize, usize),
    method: DeconvolveMethod,
    balance: u32,
}

type CachedFilter = (FilterKey, Arc<Vec<Complex32>>);

fn filter_cache() -> MutexGuard<'static, Vec<CachedFilter>> {
    static CACHE: Mutex<Vec<CachedFilter>> = Mutex::new(Vec::new());
    CACHE.lock().unwrap_or_else(|e| e.into_inner())
}

/// [`filter_half`], kept in a small process-wide cache (at most [`FILTER_CACHE_ENTRIES`]
/// filters of at most [`FILTER_CACHE_MAX_VALUES`] values each, least recently used out):
/// a PSF is a plan that a service reuses request after request, and its transfer function
/// is one real 2-D FFT of the whole canvas plus a pass over it.
fn closed_form_filter(
    kernel: &Image,
    cw: usize,
    ch: usize,
    method: DeconvolveMethod,
    balance: f32,
) -> Arc<Vec<Complex32>> {
    let key = FilterKey {
        kernel: (
            kernel.width(),
            kernel.height(),
            kernel.data().iter().map(|v| v.to_bits()).collect(),
        ),
        canvas: (cw, ch),
        method,
        balance: balance.to_bits(),
    };
    {
        let mut c = filter_cache();
        if let Some(i) = c.iter().position(|(k, _)| *k == key) {
            let e = c.remove(i);
            let f = e.1.clone();
            c.insert(0, e);
            return f;
        }
    }
    let f = Arc::new(filter_half(kernel, cw, ch, method, balance));
    if f.len() <= FILTER_CACHE_MAX_VALUES {
        let mut c = filter_cache();
        if !c.iter().any(|(k, _)| *k == key) {
            c.insert(0, (key, f.clone()));
            c.truncate(FILTER_CACHE_ENTRIES);
        }
    }
    f
}

/// How many filters [`closed_form_filter`]'s cache holds now (at most
/// [`FILTER_CACHE_ENTRIES`]).
pub fn cached_filters() -> usize {
    filter_cache().len()
}

/// Deconvolves every plane of `img` by `psf` (see the module documentation).
pub fn deconvolve(
    img: &Image,
    psf: &Psf,
    params: &DeconvolveParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    check_params(params)?;
    let kernel = psf.kernel()?;
    let canvas = Canvas::new(w, h, &kernel, params.taper);
    let (cw, ch) = (canvas.cw, canvas.ch);
    // Every transfer function here is Hermitian (real kernel, even regularisers): half spectra.
    let (hk, filter) = match params.method {
        DeconvolveMethod::RichardsonLucy => (otf_half(&kernel, cw, ch), None),
        m => (
            Vec::new(),
            Some(closed_form_filter(&kernel, cw, ch, m, params.balance)),
        ),
    };
    let mut out = img.map_planes(|plane| {
        stop.check()?;
        let y = canvas.embed(plane.data());
        let x = match &filter {
            Some(g) => apply(&y, cw, ch, g.as_slice()),
            None => {
                let y: Vec<f32> = y.iter().map(|v| v.max(0.0)).collect();
                let hc: Vec<Complex32> = hk.iter().map(|z| z.conj()).collect();
                let mut x = vec![0.5f32; cw * ch];
                for _ in 0..params.iterations {
                    stop.check()?;
                    let est = apply(&x, cw, ch, &hk);
                    let ratio: Vec<f32> = y
                        .iter()
                        .zip(&est)
                        .map(|(&yv, &e)| if e > 1e-12 { yv / e } else { 0.0 })
                        .collect();
                    let corr = apply(&ratio, cw, ch, &hc);
                    x.iter_mut()
                        .zip(&corr)
                        .for_each(|(xv, c)| *xv *= c.max(0.0));
                }
                x
            }
        };
        Image::from_vec(w, h, 1, canvas.crop(&x))
    })?;
    if params.clip {
        out.data_mut()
            .iter_mut()
            .for_each(|v| *v = v.clamp(0.0, 1.0));
    }
    Ok(out)
}

/// Convolution `k * x` of a plane with a small kernel straight from the definition, with
/// `padding` outside (slow reference for tests and for making blurred inputs).
pub fn convolve_direct(plane: &Image, kernel: &Image, padding: Padding) -> Image {
    let (w, h) = plane.dims();
    let (kw, kh) = kernel.dims();
    let (cx, cy) = ((kw / 2) as isize, (kh / 2) as isize);
    Image::from_fn(w, h, 1, |x, y, _| {
        let mut acc = 0.0f64;
        for j in 0..kh {
            let sy = source_index(y as isize - j as isize + cy, h, padding);
            for i in 0..kw {
                let sx = source_index(x as isize - i as isize + cx, w, padding);
                let v = match (sx, sy) {
                    (Some(sx), Some(sy)) => plane.get(sx, sy, 0),
                    _ => padding.constant(),
                };
                acc += f64::from(kernel.get(i, j, 0)) * f64::from(v);
            }
        }
        acc as f32
    })
}

/// Estimated peak memory (bytes) of [`deconvolve`] on a `width x height` image of `channels`
/// channels, beyond the input: on the periodic canvas (`cw x ch`, the image plus tapered
/// margins rounded to FFT-friendly sizes) the OTF and the filter as half spectra (complex,
/// 8 bytes a sample over `(cw / 2 + 1) x ch`: about 4 bytes a canvas pixel each) and, for the
/// plane being restored, the canvas, its half spectrum, the transform's scratch and the result
/// (Richardson-Lucy: the clamped data, the estimate, the ratio, the correction and the conjugate
/// OTF too); beside them the split planes and the answer (f32, 4 bytes a sample each).
pub fn peak_bytes(
    width: usize,
    height: usize,
    channels: usize,
    psf: &Psf,
    params: &DeconvolveParams,
) -> u64 {
    let side = match psf {
        Psf::Kernel(k) => k.width().max(k.height()),
        Psf::Gaussian { sigma } => 2 * (3.0 * sigma.clamp(0.05, 100.0)).ceil() as usize + 1,
        Psf::Motion { length, .. } => {
            2 * ((length.clamp(1.0, 500.0) / 2.0).ceil() as usize + 1) + 1
        }
    }
    .min(MAX_PSF_SIDE);
    let (cw, ch) = match params.taper {
        EdgeTaper::None => (width, height),
        EdgeTaper::Reflect => {
            let m = (2 * side).max(16);
            (fft::good_size(width + m), fft::good_size(height + m))
        }
    };
    let canvas = (cw as u64).saturating_mul(ch as u64);
    let spectra: u64 = match params.method {
        DeconvolveMethod::RichardsonLucy => 4 + 4 + 4 + 4 + 4 + 4 + 4 + 4 + 4 + 4,
        _ => 4 + 4 + 4 + 4 + 4 + 4,
    };
    let img = (width as u64)
        .saturating_mul(height as u64)
        .saturating_mul(channels as u64);
    canvas
        .saturating_mul(spectra)
        .saturating_add(img.saturating_mul(4 * 2))
}

#[cfg(test)]
mod cache_tests {
    use super::*;
    use crate::kernels::testutil::noise;

    /// A cached filter is the one computed afresh, bit for bit; the answers with a cold and a
    /// warm cache are equal; the cache stays bounded and keys on every input.
    #[test]
    fn cached_filters_are_the_computed_ones_and_bounded() {
        let k = Psf::Gaussian { sigma: 1.3 }.kernel().unwrap();
        for method in [
            DeconvolveMethod::Wiener,
            DeconvolveMethod::Tikhonov,
            DeconvolveMethod::Gradient,
        ] {
            for (cw, ch, b) in [
                (40, 30, 0.01f32),
                (41, 30, 0.01),
                (40, 30, 0.02),
                (9, 7, 0.0),
            ] {
                let fresh = filter_half(&k, cw, ch, method, b);
                assert_eq!(*closed_form_filter(&k, cw, ch, method, b), fresh);
                assert_eq!(*closed_form_filter(&k, cw, ch, method, b), fresh);
                assert!(cached_filters() <= FILTER_CACHE_ENTRIES);
            }
        }
        // Another kernel of the same size is another key.
        let mut k2 = k.clone();
        k2.data_mut()[0] += 1e-3;
        let a = closed_form_filter(&k, 16, 16, DeconvolveMethod::Wiener, 0.01);
        let b = closed_form_filter(&k2, 16, 16, DeconvolveMethod::Wiener, 0.01);
        assert_ne!(*a, *b);
        assert_eq!(*b, filter_half(&k2, 16, 16, DeconvolveMethod::Wiener, 0.01));
        let img = noise(37, 29, 2, 3);
        let psf = Psf::Gaussian { sigma: 1.7 };
        let p = DeconvolveParams::default();
        let cold = deconvolve(&img, &psf, &p, Stop::never()).unwrap();
        let warm = deconvolve(&img, &psf, &p, Stop::never()).unwrap();
        assert_eq!(cold, warm);
    }
}

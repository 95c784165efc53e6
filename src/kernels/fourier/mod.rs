//! Fourier transforms: spectra, inverse, Fourier-domain filters, phase swap.
//!
//! Convention (normalised forward transform, so `magnitude[0, 0]` is the image mean):
//!
//! `F(u, v) = 1/(W H) sum_{x, y} X(x, y) exp(-2 pi j (u x / W + v y / H))`,
//!
//! and the inverse `X(x, y) = sum_{u, v} F(u, v) exp(+2 pi j (u x / W + v y / H))`. Index `(u, v)`
//! is stored at column `u`, row `v`; with `shift` the planes are `fftshift`ed (as NumPy: the zero
//! frequency moves to `(W / 2, H / 2)`, integer division). Multi-channel images are transformed
//! plane by plane; every output keeps the input's channel count.
//!
//! Frequencies are in **cycles per pixel**: column `u` holds `fu = u / W` for `u < ceil(W / 2)`
//! and `(u - W) / W` above (NumPy `fftfreq`), likewise rows; the radius is `sqrt(fu^2 + fv^2)`,
//! at most `sqrt(0.5)`. The Nyquist frequency is 0.5 cycles per pixel, so a cutoff given as a
//! fraction of Nyquist `c` is `c / 2` cycles per pixel.

use rayon::prelude::*;

use std::mem::MaybeUninit;

use crate::kernels::fft::{self, Complex32};
use crate::kernels::fresh::Fresh;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError};

/// The normalised 2-D DFT of one plane (`1/(WH)` forward), unshifted.
pub fn dft_plane(plane: &[f32], w: usize, h: usize) -> Vec<Complex32> {
    let mut f = fft::fft2_real(plane, w, h);
    let s = 1.0 / (w * h) as f32;
    f.iter_mut().for_each(|z| *z *= s);
    f
}

/// Inverse of [`dft_plane`] (no normalisation on the way back), real part.
pub fn idft_plane(f: Vec<Complex32>, w: usize, h: usize) -> Vec<f32> {
    let n = (w * h) as f32;
    let mut x = fft::ifft2_real(f, w, h);
    x.par_iter_mut().for_each(|v| *v *= n);
    x
}

/// Signed frequency in cycles per sample of DFT index `k` of an `n`-point transform (`fftfreq`).
#[inline]
pub fn frequency(k: usize, n: usize) -> f32 {
    if k < n.div_ceil(2) {
        k as f32 / n as f32
    } else {
        (k as f32 - n as f32) / n as f32
    }
}

/// `fftshift` of a `w x h` plane of any element type: element `(x, y)` moves to
/// `((x + w/2) mod w, (y + h/2) mod h)`.
pub fn fftshift<T: Copy + Default>(src: &[T], w: usize, h: usize) -> Vec<T> {
    roll(src, w, h, w / 2, h / 2)
}

/// `ifftshift`, the inverse of [`fftshift`] (they differ for odd sizes).
pub fn ifftshift<T: Copy + Default>(src: &[T], w: usize, h: usize) -> Vec<T> {
    roll(src, w, h, w.div_ceil(2), h.div_ceil(2))
}

fn roll<T: Copy + Default>(src: &[T], w: usize, h: usize, dx: usize, dy: usize) -> Vec<T> {
    let mut out = vec![T::default(); w * h];
    for y in 0..h {
        let ty = (y + dy) % h;
        let row = &src[y * w..(y + 1) * w];
        let dst = &mut out[ty * w..(ty + 1) * w];
        // Element x goes to (x + dx) % w: two contiguous copies.
        let split = w - dx % w.max(1);
        dst[dx % w.max(1)..].copy_from_slice(&row[..split]);
        dst[..dx % w.max(1)].copy_from_slice(&row[split..]);
    }
    out
}

fn check_nonempty(img: &Image, field: &'static str) -> Result<(), KernelError> {
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid(field, "image is empty"));
    }
    Ok(())
}

/// Settings of [`spectrum`].
#[derive(Clone, Debug, PartialEq)]
pub struct SpectrumParams {
    /// `fftshift` the outputs so the zero frequency sits at `(W/2, H/2)` (default false: DC at
    /// `[0, 0]`, NumPy's `fft2` layout).
    pub shift: bool,
    /// Also produce the display image `log(1 + W H |F|)` scaled to [0, 1] per plane (default
    /// true).
    pub log_image: bool,
    /// Also produce the phase (default true).
    pub phase: bool,
}

impl Default for SpectrumParams {
    fn default() -> Self {
        Self {
            shift: false,
            log_image: true,
            phase: true,
        }
    }
}

/// The result of [`spectrum`]: planes of the input's size and channel count.
#[derive(Clone, Debug, PartialEq)]
pub struct Spectrum {
    /// `|F(u, v)|` (normalised: `magnitude[0, 0]` is the mean when unshifted).
    pub magnitude: Image,
    /// `arg F(u, v)` in radians, in `(-pi, pi]` (`None` unless [`SpectrumParams::phase`]).
    pub phase: Option<Image>,
    /// The display image `log(1 + W H |F|) / max` per plane (all zero for an all-zero plane).
    ///
    /// `W H |F|` is the unnormalised DFT's magnitude (NumPy's `abs(fft2(x))`): with the `1/(WH)`
    /// normalisation `|F|` itself is at most the mean, so `log(1 + |F|)` would be within a few
    /// thousandths of zero everywhere and display black. Divided by its largest value (the DC
    /// term for a non-negative image) it lies in [0, 1].
    pub log_image: Option<Image>,
    /// Whether the planes are `fftshift`ed.
    pub shifted: bool,
}

/// `atan2(y, x)` in radians, branch-free so it vectorises: octant reduction to `t = min / max`
/// in [0, 1] and Abramowitz & Stegun's polynomial 4.4.49 for `atan t` (error at most 2e-8 rad
/// in exact arithmetic; within 3e-7 of `f32::atan2` in f32). Signs follow `f32::atan2`,
/// including `atan2(+-0, -x) = +-pi` and `atan2(0, 0) = 0`.
#[inline(always)]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ay > ax { (ax, ay) } else { (ay, ax) };
    let t = if hi > 0.0 { lo / hi } else { 0.0 };
    let t2 = t * t;
    let mut p = 0.002_866_225_7f32;
    p = p * t2 - 0.016_165_737;
    p = p * t2 + 0.042_909_614;
    p = p * t2 - 0.075_289_64;
    p = p * t2 + 0.106_562_64;
    p = p * t2 - 0.142_089;
    p = p * t2 + 0.199_935_51;
    p = p * t2 - 0.333_331_45;
    let mut r = t + t * t2 * p;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x.is_sign_negative() {
        r = PI - r;
    }
    r.copysign(y)
}

/// `ln(1 + x)` for `x >= 0` (or NaN), branch-free so it vectorises: Goldberg's
/// `ln(u) x / (u - 1)` with `u = 1 + x` (exactly `x` when `u == 1`), `ln u` by the exponent and
/// Cephes' `logf` polynomial on the mantissa reduced to `[sqrt(1/2), sqrt 2)`. Within 3e-7
/// relative of the exact `ln(1 + x)` on `[0, f32::MAX]` (tested on a sweep against f64);
/// `+inf` gives `+inf`.
#[inline(always)]
pub fn fast_ln_1p(x: f32) -> f32 {
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let u = 1.0 + x;
    let bits = u.to_bits();
    // u = m 2^e with m in [1/2, 1).
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let low = m < SQRT_HALF;
    e -= i32::from(low);
    m = if low { m + m - 1.0 } else { m - 1.0 };
    let fe = e as f32;
    let z = m * m;
    let mut y = 7.037_683_6e-2f32;
    y = y * m - 1.151_461e-1;
    y = y * m + 1.167_699_9e-1;
    y = y * m - 1.242_014_1e-1;
    y = y * m + 1.424_932_3e-1;
    y = y * m - 1.666_805_8e-1;
    y = y * m + 2.000_071_4e-1;
    y = y * m - 2.499_999_4e-1;
    y = y * m + 3.333_333e-1;
    y = y * m * z;
    y += -2.121_944_4e-4 * fe;
    y += -0.5 * z;
    let ln_u = m + y + 0.693_359_4 * fe;
    let d = u - 1.0;
    let r = if d == 0.0 { x } else { ln_u * (x / d) };
    if u == f32::INFINITY { u } else { r }
}

/// The planes of one channel's spectrum, written by [`spectrum_plane`].
struct PlaneSpectrum {
    magnitude: Vec<f32>,
    phase: Option<Vec<f32>>,
    log_image: Option<Vec<f32>>,
}

/// `(|z| * scale, arg z)` in place (the phase only with `PHASE`, else 0) of the columns `0 ..
/// nb` of a transformed block (column `i` at `buf[i * stride ..][..h]`), and with `LOG`
/// `ln(1 + |z|)` at the same places of `logs`; returns the bits of the largest `ln(1 + |z|)`
/// (NaN left out, 0 without `LOG`). The values are `>= +0` or NaN, whose order is their bits'
/// as integers: an integer maximum vectorises where `f32::max` does not (it would keep the
/// whole loop scalar).
#[inline(always)]
fn polar_block<const PHASE: bool, const LOG: bool>(
    buf: &mut [Complex32],
    logs: &mut [f32],
    nb: usize,
    stride: usize,
    h: usize,
    scale: f32,
) -> u32 {
    let mut top = 0u32;
    for i in 0..nb {
        let col = &mut buf[i * stride..i * stride + h];
        if LOG {
            let log = &mut logs[i * stride..i * stride + h];
            for (z, l) in col.iter_mut().zip(log.iter_mut()) {
                let r = (z.re * z.re + z.im * z.im).sqrt();
                let p = if PHASE { fast_atan2(z.im, z.re) } else { 0.0 };
                let lv = fast_ln_1p(r);
                *l = lv;
                top = top.max(if lv.is_nan() { 0 } else { lv.to_bits() });
                *z = Complex32::new(r * scale, p);
            }
        } else {
            for z in col.iter_mut() {
                let r = (z.re * z.re + z.im * z.im).sqrt();
                let p = if PHASE { fast_atan2(z.im, z.re) } else { 0.0 };
                *z = Complex32::new(r * scale, p);
            }
        }
    }
    top
}

/// `-q`, with `-pi` written as `pi` (the phase of a mirrored coefficient stays in `(-pi, pi]`).
#[inline(always)]
fn mirror_phase(q: f32) -> f32 {
    let m = -q;
    if m <= -std::f32::consts::PI {
        std::f32::consts::PI
    } else {
        m
    }
}

/// Magnitude, phase and log image of one `w x h` plane's normalised DFT.
///
/// The row pass of a real-input transform ([`fft::rfft2_rows`]) gives the half spectrum's rows;
/// its column pass ([`fft::columns_visit`]) turns each block of transformed columns `u <= w /
/// 2` into `(|F|, arg F)` before writing it back, and puts `ln(1 + W H |F|)` in a half-size
/// plane (the log image's scale, the largest of them, is known only at the end). One pass over
/// the output rows then writes the full planes from the half: columns `u <= w / 2` direct, the
/// others mirrored from `(w - u, -v)` (`F(-u, -v) = conj F(u, v)`: same magnitude, negated
/// phase), rotated by the shift. Output rows are written whole, one after another: a column
/// order would touch a page of each plane per sample.
fn spectrum_plane(
    plane: &[f32],
    w: usize,
    h: usize,
    params: &SpectrumParams,
    isa: crate::kernels::cpu::Isa,
) -> PlaneSpectrum {
    use crate::kernels::disjoint::DisjointPtr;
    use std::sync::atomic::{AtomicU32, Ordering};
    let hw = fft::half_width(w);
    let scale = 1.0 / (w * h) as f32;
    let mut half = fft::rfft2_rows(plane, w, h);
    let (dx, dy) = if params.shift { (w / 2, h / 2) } else { (0, 0) };
    let (want_phase, want_log) = (params.phase, params.log_image);
    // Written once each below, so not zeroed first.
    let mut hl = Fresh::<f32>::new(if want_log { hw * h } else { 0 });
    let pl = DisjointPtr::new(hl.slots());
    let top = AtomicU32::new(0);
    let stride = fft::column_stride(h);
    fft::columns_visit(
        &mut half,
        hw,
        h,
        fft::Direction::Forward,
        || {
            vec![
                0.0f32;
                if want_log {
                    fft::COLUMN_BLOCK * stride
                } else {
                    0
                }
            ]
        },
        |logs, x0, nb, buf| {
            let block_top = isa.run(
                #[inline(always)]
                || match (want_phase, want_log) {
                    (true, true) => polar_block::<true, true>(buf, logs, nb, stride, h, scale),
                    (true, false) => polar_block::<true, false>(buf, logs, nb, stride, h, scale),
                    (false, true) => polar_block::<false, true>(buf, logs, nb, stride, h, scale),
                    (false, false) => polar_block::<false, false>(buf, logs, nb, stride, h, scale),
                },
            );
            if want_log {
                top.fetch_max(block_top, Ordering::Relaxed);
                let l = pl.get().cast::<f32>();
                for v in 0..h {
                    for i in 0..nb {
                        // SAFETY: `(x0 + i, v)` is inside the half plane and no other block
                        // has column x0 + i.
                        unsafe { l.add(v * hw + x0 + i).write(logs[i * stride + v]) };
                    }
                }
            }
        },
    );
    // SAFETY: every `(u, v)` of the half was written by the block holding column u (or `hl`
    // is empty).
    let hl = unsafe { hl.assume_init() };
    let top = f32::from_bits(top.into_inner());
    let inv_top = if top > 0.0 { 1.0 / top } else { 1.0 };
    let mut mag = Fresh::<f32>::new(w * h);
    let mut ph = Fresh::<f32>::new(if want_phase { w * h } else { 0 });
    let mut lg = Fresh::<f32>::new(if want_log { w * h } else { 0 });
    type Row<'a> = &'a mut [MaybeUninit<f32>];
    let fill = |oy: usize, m: Row<'_>, p: Row<'_>, l: Row<'_>| {
        // Output row oy holds source row v; source column u goes to output column
        // (u + dx) mod w. Columns u <= w/2 are in the half spectrum, the others mirrored
        // from (w - u, -v).
        let v = if oy >= dy { oy - dy } else { oy + h - dy };
        let nv = if v == 0 { 0 } else { h - v };
        let (direct, mirror) = (
            &half[v * hw..v * hw + hw],
            &half[nv * hw + 1..=nv * hw + w - hw],
        );
        // Unshifted order (column u at u), then rotated right by dx.
        for (o, z) in m[..hw].iter_mut().zip(direct) {
            o.write(z.re);
        }
        for (o, z) in m[hw..].iter_mut().zip(mirror.iter().rev()) {
            o.write(z.re);
        }
        m.rotate_right(dx);
        if !p.is_empty() {
            for (o, z) in p[..hw].iter_mut().zip(direct) {
                o.write(z.im);
            }
            for (o, z) in p[hw..].iter_mut().zip(mirror.iter().rev()) {
                o.write(mirror_phase(z.im));
            }
            p.rotate_right(dx);
        }
        if !l.is_empty() {
            let (ld, lm) = (
                &hl[v * hw..v * hw + hw],
                &hl[nv * hw + 1..=nv * hw + w - hw],
            );
            for (o, &a) in l[..hw].iter_mut().zip(ld) {
                o.write(a * inv_top);
            }
            for (o, &a) in l[hw..].iter_mut().zip(lm.iter().rev()) {
                o.write(a * inv_top);
            }
            l.rotate_right(dx);
        }
    };
    // Rows of the optional planes: empty slices when a plane is not asked for.
    fn rows_of(f: &mut Fresh<f32>, w: usize, h: usize) -> Vec<&mut [MaybeUninit<f32>]> {
        if f.slots().is_empty() {
            (0..h).map(|_| Default::default()).collect()
        } else {
            f.slots().chunks_mut(w).collect()
        }
    }
    let mut prow = rows_of(&mut ph, w, h);
    let mut lrow = rows_of(&mut lg, w, h);
    mag.par_chunks_mut(w)
        .zip(prow.par_iter_mut())
        .zip(lrow.par_iter_mut())
        .enumerate()
        .for_each(|(oy, ((m, p), l))| {
            isa.run(
                #[inline(always)]
                || fill(oy, m, p, l),
            )
        });
    drop((prow, lrow));
    // SAFETY: `fill` wrote every column of every row of each plane asked for (the `hw` direct
    // columns and the `w - hw` mirrored ones; the rotation moves them), and the planes not
    // asked for are empty.
    let (magnitude, phase, log_image) =
        unsafe { (mag.assume_init(), ph.assume_init(), lg.assume_init()) };
    PlaneSpectrum {
        magnitude,
        phase: want_phase.then_some(phase),
        log_image: want_log.then_some(log_image),
    }
}

/// Magnitude and phase of the normalised DFT of every plane of `img`.
///
/// One real-input transform per plane; magnitude, phase and the log image are computed on the
/// half spectrum's columns as the column pass transforms them and written, with their mirrors
/// (`F(-u, -v) = conj F(u, v)`: same magnitude, negated phase, with `-pi` written as `pi`),
/// straight into the (shifted, when asked) output planes ([`spectrum_plane`]).
pub fn spectrum(img: &Image, params: &SpectrumParams) -> Result<Spectrum, KernelError> {
    spectrum_with(img, params, crate::kernels::cpu::isa())
}

/// [`spectrum`] with its per-coefficient arithmetic compiled for `isa` (the same values on
/// every tier).
fn spectrum_with(
    img: &Image,
    params: &SpectrumParams,
    isa: crate::kernels::cpu::Isa,
) -> Result<Spectrum, KernelError> {
    check_nonempty(img, "image")?;
    let (w, h) = img.dims();
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    let mut logs = Vec::new();
    let split;
    let planes: Vec<&[f32]> = if img.channels() == 1 {
        vec![img.data()]
    } else {
        split = img.split();
        split.iter().map(Image::data).collect()
    };
    for plane in planes {
        let s = spectrum_plane(plane, w, h, params, isa);
        mags.push(Image::from_vec(w, h, 1, s.magnitude)?);
        if let Some(p) = s.phase {
            phases.push(Image::from_vec(w, h, 1, p)?);
        }
        if let Some(l) = s.log_image {
            logs.push(Image::from_vec(w, h, 1, l)?);
        }
    }
    let merge = |mut planes: Vec<Image>| -> Result<Image, KernelError> {
        if planes.len() == 1 {
            Ok(planes.pop().expect("one plane"))
        } else {
            Image::merge(&planes)
        }
    };
    Ok(Spectrum {
        magnitude: merge(mags)?,
        phase: if params.phase {
            Some(merge(phases)?)
        } else {
            None
        },
        log_image: if params.log_image {
            Some(merge(logs)?)
        } else {
            None
        },
        shifted: params.shift,
    })
}

/// What [`inverse`] reconstructs from.
#[derive(Clone, Debug, PartialEq)]
pub enum SpectrumInput<'a> {
    /// `F = magnitude * exp(j phase)`, both of one size and channel count (one output channel
    /// per input channel).
    Polar {
        /// `|F|`.
        magnitude: &'a Image,
        /// `arg F`, radians.
        phase: &'a Image,
    },
    /// Raw complex values: channels `(re, im)` of one plane, or `2k` channels `(re_0, im_0, re_1,
    /// im_1, ...)` for `k` output planes.
    Complex(&'a Image),
}

/// Inverse of [`spectrum`]: the real part of `sum F(u,v) exp(+2 pi j (ux/W + vy/H))`.
/// `shifted` says the given planes are `fftshift`ed (they are `ifftshift`ed first).
pub fn inverse(input: SpectrumInput<'_>, shifted: bool) -> Result<Image, KernelError> {
    let planes: Vec<(usize, usize, Vec<Complex32>)> = match input {
        SpectrumInput::Polar { magnitude, phase } => {
            check_nonempty(magnitude, "magnitude")?;
            if magnitude.dims() != phase.dims() || magnitude.channels() != phase.channels() {
                return Err(KernelError::invalid(
                    "phase",
                    format!(
                        "must match magnitude's {}x{}x{}",
                        magnitude.width(),
                        magnitude.height(),
                        magnitude.channels()
                    ),
                ));
            }
            let (w, h) = magnitude.dims();
            let c = magnitude.channels();
            (0..c)
                .map(|k| {
                    let f = magnitude
                        .data()
                        .iter()
                        .skip(k)
                        .step_by(c)
                        .zip(phase.data().iter().skip(k).step_by(c))
                        .map(|(&m, &p)| Complex32::from_polar(m, p))
                        .collect();
                    (w, h, f)
                })
                .collect()
        }
        SpectrumInput::Complex(img) => {
            check_nonempty(img, "spectrum")?;
            let c = img.channels();
            if c % 2 != 0 {
                return Err(KernelError::invalid(
                    "spectrum",
                    format!("needs an even channel count (re, im pairs), got {c}"),
                ));
            }
            let (w, h) = img.dims();
            (0..c / 2)
                .map(|k| {
                    let f = img
                        .data()
                        .chunks_exact(c)
                        .map(|px| Complex32::new(px[2 * k], px[2 * k + 1]))
                        .collect();
                    (w, h, f)
                })
                .collect()
        }
    };
    let out = planes
        .into_iter()
        .map(|(w, h, f)| {
            let f = if shifted { ifftshift(&f, w, h) } else { f };
            Image::from_vec(w, h, 1, idft_plane(f, w, h))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Image::merge(&out)
}

/// The normalised DFT of every plane as `(re, im)` channel pairs (the format
/// [`SpectrumInput::Complex`] reads back).
pub fn spectrum_complex(img: &Image, shift: bool) -> Result<Image, KernelError> {
    check_nonempty(img, "image")?;
    let (w, h) = img.dims();
    let c = img.channels();
    let mut out = Image::zeros(w, h, 2 * c);
    for (k, plane) in img.split().iter().enumerate() {
        let mut f = dft_plane(plane.data(), w, h);
        if shift {
            f = fftshift(&f, w, h);
        }
        for (px, z) in out.data_mut().chunks_exact_mut(2 * c).zip(&f) {
            px[2 * k] = z.re;
            px[2 * k + 1] = z.im;
        }
    }
    Ok(out)
}

/// Transfer-function profile of the radial filters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Profile {
    /// `H = 1` where `r <= c`, else 0.
    Ideal,
    /// `H = exp(-r^2 / (2 c^2))`: the cutoff is the Gaussian's standard deviation in frequency
    /// (`H(c) = e^{-1/2}`).
    Gaussian,
    /// `H = 1 / (1 + (r / c)^(2 n))` with order `n` in [`ORDER`] (`H(c) = 1/2`).
    Butterworth(u32),
}

impl Profile {
    /// Low-pass value at radius `r` for cutoff `c` (both cycles per pixel).
    #[inline]
    fn low(self, r: f32, c: f32) -> f32 {
        match self {
            Profile::Ideal => {
                if r <= c {
                    1.0
                } else {
                    0.0
                }
            }
            Profile::Gaussian => (-(r * r) / (2.0 * c * c)).exp(),
            Profile::Butterworth(n) => 1.0 / (1.0 + (r / c).powi(2 * n as i32)),
        }
    }
}

/// Unit of the cutoffs and notch coordinates of [`FilterParams`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrequencyUnit {
    /// Cycles per pixel, in `(0, sqrt(0.5)]` for radii.
    CyclesPerPixel,
    /// Fraction of the Nyquist frequency 0.5 cycles/pixel (1.0 = Nyquist).
    Nyquist,
}

impl FrequencyUnit {
    fn to_cycles(self, v: f32) -> f32 {
        match self {
            FrequencyUnit::CyclesPerPixel => v,
            FrequencyUnit::Nyquist => 0.5 * v,
        }
    }
}

/// The transfer function of [`filter`].
#[derive(Clone, Debug, PartialEq)]
pub enum FilterKind {
    /// Keeps radii below `cutoff`.
    LowPass {
        /// Cutoff radius.
        cutoff: f32,
    },
    /// `1 - LowPass`.
    HighPass {
        /// Cutoff radius.
        cutoff: f32,
    },
    /// `HighPass(low) * LowPass(high)`: keeps `low <= r <= high`.
    BandPass {
        /// Lower edge.
        low: f32,
        /// Upper edge.
        high: f32,
    },
    /// `1 - BandPass`.
    BandStop {
        /// Lower edge.
        low: f32,
        /// Upper edge.
        high: f32,
    },
    /// Rejects discs of `radius` around every `(fu, fv)` and its mirror `(-fu, -fv)` (a real
    /// image's spectrum is Hermitian): `H = prod_k (1 - L(|f - f_k|)) (1 - L(|f + f_k|))` with
    /// `L` the low-pass profile.
    Notch {
        /// Frequencies `(fu, fv)` (horizontal, vertical), in [`FilterParams::unit`].
        points: Vec<(f32, f32)>,
        /// Reject radius, same unit.
        radius: f32,
    },
    /// An explicit transfer function, one channel of the image's size, multiplied with `F`.
    /// `centred` says it is laid out `fftshift`ed (DC at `(W/2, H/2)`).
    Mask {
        /// `H(u, v)`.
        mask: Image,
        /// Layout of `mask`.
        centred: bool,
    },
}

/// Settings of [`filter`].
#[derive(Clone, Debug, PartialEq)]
pub struct FilterParams {
    /// Transfer function.
    pub kind: FilterKind,
    /// Profile of the radial and notch filters (ignored by `Mask`).
    pub profile: Profile,
    /// Unit of cutoffs and notch coordinates.
    pub unit: FrequencyUnit,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            kind: FilterKind::LowPass { cutoff: 0.1 },
            profile: Profile::Gaussian,
            unit: FrequencyUnit::CyclesPerPixel,
        }
    }
}

/// Accepted Butterworth order `n` of [`Profile::Butterworth`].
pub const ORDER: Range = Range::int(1, 64);
/// Accepted cutoffs, band edges and notch radius (`cutoff`, `low`, `high`, `radius`), in the
/// filter's [`FrequencyUnit`]. Radii end at `sqrt(0.5)` cycles per pixel (`sqrt(2)` Nyquist),
/// so values far beyond only flatten a smooth profile further.
pub const FREQUENCY: Range = Range::positive(100.0);
/// Most notch `points` of [`FilterKind::Notch`] (each costs a pass over the spectrum).
pub const MAX_NOTCHES: usize = 64;

/// The cross-field rule of a band's edges, which a [`Range`] cannot state: `high > low`.
pub fn check_band(low: f32, high: f32) -> Result<(), KernelError> {
    if low >= high {
        return Err(KernelError::invalid(
            "high",
            format!("must exceed low ({low}), got {high}"),
        ));
    }
    Ok(())
}

/// The unshifted `w x h` transfer function `H(u, v)` of `params`.
pub fn transfer_function(
    w: usize,
    h: usize,
    params: &FilterParams,
) -> Result<Vec<f32>, KernelError> {
    transfer_columns(w, h, w, params)
}

/// Columns `0 .. cols` of every row of the `w x h` transfer function (the whole of it for
/// `cols = w`, the half a real transform keeps for `cols = w / 2 + 1`), rows in parallel.
fn transfer_columns(
    w: usize,
    h: usize,
    cols: usize,
    params: &FilterParams,
) -> Result<Vec<f32>, KernelError> {
    if let Profile::Butterworth(n) = params.profile {
        ORDER.check("order", n)?;
    }
    let p = params.profile;
    let cy = |v: f32| params.unit.to_cycles(v);
    let radial = |f: &(dyn Fn(f32) -> f32 + Sync)| -> Vec<f32> {
        let mut out = vec![0.0; cols * h];
        out.par_chunks_mut(cols).enumerate().for_each(|(v, row)| {
            let fv = frequency(v, h);
            for (u, o) in row.iter_mut().enumerate() {
                let fu = frequency(u, w);
                *o = f((fu * fu + fv * fv).sqrt());
            }
        });
        out
    };
    Ok(match &params.kind {
        FilterKind::LowPass { cutoff } => {
            FREQUENCY.check("cutoff", *cutoff)?;
            let c = cy(*cutoff);
            radial(&|r| p.low(r, c))
        }
        FilterKind::HighPass { cutoff } => {
            FREQUENCY.check("cutoff", *cutoff)?;
            let c = cy(*cutoff);
            radial(&|r| 1.0 - p.low(r, c))
        }
        FilterKind::BandPass { low, high } | FilterKind::BandStop { low, high } => {
            FREQUENCY.check("low", *low)?;
            FREQUENCY.check("high", *high)?;
            check_band(*low, *high)?;
            let (a, b) = (cy(*low), cy(*high));
            let stop = matches!(params.kind, FilterKind::BandStop { .. });
            radial(&|r| {
                let pass = if p == Profile::Ideal {
                    if (a..=b).contains(&r) { 1.0 } else { 0.0 }
                } else {
                    (1.0 - p.low(r, a)) * p.low(r, b)
                };
                if stop { 1.0 - pass } else { pass }
            })
        }
        FilterKind::Notch { points, radius } => {
            FREQUENCY.check("radius", *radius)?;
            if points.is_empty() || points.len() > MAX_NOTCHES {
                return Err(KernelError::invalid(
                    "points",
                    format!(
                        "must hold 1 to {MAX_NOTCHES} (u, v) pairs, got {}",
                        points.len()
                    ),
                ));
            }
            let rad = cy(*radius);
            let pts: Vec<(f32, f32)> = points.iter().map(|&(u, v)| (cy(u), cy(v))).collect();
            let mut out = vec![0.0; cols * h];
            out.par_chunks_mut(cols).enumerate().for_each(|(v, row)| {
                let fv = frequency(v, h);
                for (u, o) in row.iter_mut().enumerate() {
                    let fu = frequency(u, w);
                    *o = pts
                        .iter()
                        .map(|&(pu, pv)| {
                            let d1 = ((fu - pu).powi(2) + (fv - pv).powi(2)).sqrt();
                            let d2 = ((fu + pu).powi(2) + (fv + pv).powi(2)).sqrt();
                            (1.0 - p.low(d1, rad)) * (1.0 - p.low(d2, rad))
                        })
                        .product();
                }
            });
            out
        }
        FilterKind::Mask { mask, centred } => {
            if mask.dims() != (w, h) || mask.channels() != 1 {
                return Err(KernelError::invalid(
                    "mask",
                    format!(
                        "must be one channel of {w}x{h}, got {}x{}x{}",
                        mask.width(),
                        mask.height(),
                        mask.channels()
                    ),
                ));
            }
            let full = if *centred {
                ifftshift(mask.data(), w, h)
            } else {
                mask.data().to_vec()
            };
            if cols == w {
                full
            } else {
                full.chunks_exact(w)
                    .flat_map(|row| row[..cols].iter().copied())
                    .collect()
            }
        }
    })
}

/// Fourier-domain filtering: `real(IDFT(H * DFT(x)))` per plane, `H` from
/// [`transfer_function`] (the image is taken as periodic).
///
/// Radial and notch transfer functions are even (`H(-u, -v) = H(u, v)`), so `H F` is
/// Hermitian and the filter runs on the half spectrum of a real transform; a `Mask`, which
/// may be any real array, multiplies the full spectrum and the real part of its inverse is
/// kept.
pub fn filter(img: &Image, params: &FilterParams) -> Result<Image, KernelError> {
    check_nonempty(img, "image")?;
    let (w, h) = img.dims();
    if let FilterKind::Mask { .. } = params.kind {
        let tf = transfer_function(w, h, params)?;
        return img.map_planes(|plane| {
            let mut f = fft::fft2_real(plane.data(), w, h);
            f.par_iter_mut().zip(&tf).for_each(|(z, &g)| *z *= g);
            Image::from_vec(w, h, 1, fft::ifft2_real(f, w, h))
        });
    }
    let tf = transfer_columns(w, h, fft::half_width(w), params)?;
    img.map_planes(|plane| Image::from_vec(w, h, 1, fft::rfft2_filter(plane.data(), w, h, &tf)))
}

/// Swaps the Fourier phase of two images of one size: returns
/// `(IDFT(|A| e^{j arg B}), IDFT(|B| e^{j arg A}))` per plane (real parts).
pub fn phase_swap(a: &Image, b: &Image) -> Result<(Image, Image), KernelError> {
    check_nonempty(a, "image")?;
    if a.dims() != b.dims() || a.channels() != b.channels() {
        return Err(KernelError::invalid(
            "other",
            format!(
                "must match image's {}x{}x{}",
                a.width(),
                a.height(),
                a.channels()
            ),
        ));
    }
    let (w, h) = a.dims();
    let mut outs_a = Vec::new();
    let mut outs_b = Vec::new();
    for (pa, pb) in a.split().iter().zip(b.split().iter()) {
        // |A| e^{j arg B} of two Hermitian spectra is Hermitian: half spectra suffice.
        let fa = fft::rfft2(pa.data(), w, h);
        let fb = fft::rfft2(pb.data(), w, h);
        let mix = |m: &[Complex32], p: &[Complex32]| -> Vec<Complex32> {
            m.par_iter()
                .zip(p)
                .map(|(m, p)| Complex32::from_polar(m.norm(), p.im.atan2(p.re)))
                .collect()
        };
        outs_a.push(Image::from_vec(w, h, 1, fft::irfft2(mix(&fa, &fb), w, h))?);
        outs_b.push(Image::from_vec(w, h, 1, fft::irfft2(mix(&fb, &fa), w, h))?);
    }
    Ok((Image::merge(&outs_a)?, Image::merge(&outs_b)?))
}

/// Estimated peak memory (bytes) of the Fourier operations ([`filter`], [`spectrum`],
/// [`inverse`], [`phase_swap`]) on a `width x height` image of `channels` channels, beyond the
/// input: per plane a complex spectrum, its shifted copy and the transform's scratch (8 bytes a
/// sample each) and a real transfer function or magnitude (4), beside the split planes and the
/// answer (f32).
pub fn peak_bytes(width: usize, height: usize, channels: usize) -> u64 {
    let px = (width as u64).saturating_mul(height as u64);
    let samples = px.saturating_mul(channels.max(1) as u64);
    px.saturating_mul(8 * 3 + 4)
        .saturating_add(samples.saturating_mul(4 * 3))
}

#[cfg(test)]
mod tests;

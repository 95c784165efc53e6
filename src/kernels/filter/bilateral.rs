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
//! planes.
//!
//! # Grid (Paris & Durand 2006, Chen et al. 2007)
//! Samples are splatted trilinearly into a 3-D grid over `(x / sigma_space, y / sigma_space,
//! g / (255 sigma_range))` with `g` the gray guide (mean of the colour channels, in 8-bit
//! units), every grid cell holding the sums of the channel values and of the weights; the grid
//! is blurred by a Gaussian of one cell along each axis and sliced trilinearly at every pixel.
//! Cost `O(pixels + grid cells)`, independent of `sigma_space`. For colour the range distance is
//! the gray difference, not the RGB L1 distance, so the approximation is coarser there.

use rayon::prelude::*;

use super::border::{Padding, source_index};
use super::rank::{deinterleave, interleave};
use crate::kernels::{Image, KernelError, Stop};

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

/// Largest diameter accepted.
pub const MAX_DIAMETER: usize = 201;

impl BilateralParams {
    fn validate(&self) -> Result<(), KernelError> {
        if !(self.sigma_space > 0.0 && self.sigma_space <= 100.0) {
            return Err(KernelError::invalid(
                "sigma_space",
                format!("must be in (0, 100], got {}", self.sigma_space),
            ));
        }
        if !(self.sigma_range > 0.0 && self.sigma_range <= 100.0) {
            return Err(KernelError::invalid(
                "sigma_range",
                format!("must be in (0, 100], got {}", self.sigma_range),
            ));
        }
        if let Some(d) = self.diameter {
            KernelError::check_range("diameter", d, 1, MAX_DIAMETER)?;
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

/// `exp(-x)` for `x >= 0` (NaN and negative `x` give 1, large `x` about `2^-125`), relative
/// error below `1e-6`, written to vectorise without float-to-int casts: `2^-t = 2^-r 2^(r - t)`
/// with `r = round(t)` obtained by adding `1.5 * 2^23` (its low mantissa bits are `r`), and
/// `2^(r - t) = exp(u)`, `|u| <= 0.35`, by its degree-7 Taylor polynomial.
#[inline(always)]
fn exp_neg(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    let t = (x * std::f32::consts::LOG2_E).max(0.0).min(125.0);
    let m = t + MAGIC;
    let r = m - MAGIC;
    let n = m.to_bits() & 0x3f_ffff;
    let u = (r - t) * std::f32::consts::LN_2;
    let p = 1.0
        + u * (1.0
            + u * (0.5
                + u * (1.0 / 6.0
                    + u * (1.0 / 24.0
                        + u * (1.0 / 120.0 + u * (1.0 / 720.0 + u * (1.0 / 5040.0)))))));
    p * f32::from_bits((127 - n) << 23)
}

/// One tap of the spatial window: offset in the padded plane and weight.
#[derive(Clone, Copy)]
struct Tap {
    ofs: usize,
    w: f32,
}

/// Exact bilateral of `L` consecutive output pixels whose windows' top-left corners start at
/// index `tl` of the padded planes (values in 8-bit units); `centre` is the offset from a
/// window's top-left to its centre. The first `ND` planes define the range distance; all are
/// filtered with the same weights.
#[inline(always)]
fn exact_chunk<const L: usize, const NC: usize, const ND: usize>(
    planes: &[Vec<f32>],
    taps: &[Tap],
    tl: usize,
    centre: usize,
    coeff: f32,
    out: &mut [[f32; L]; NC],
) {
    let mut v0 = [[0f32; L]; NC];
    for c in 0..NC {
        let s = &planes[c][tl + centre..tl + centre + L];
        for k in 0..L {
            v0[c][k] = s[k];
        }
    }
    let mut acc = [[0f32; L]; NC];
    let mut wsum = [0f32; L];
    for t in taps {
        let o = tl + t.ofs;
        let mut vals = [[0f32; L]; NC];
        for c in 0..NC {
            let s = &planes[c][o..o + L];
            for k in 0..L {
                vals[c][k] = s[k];
            }
        }
        let mut d = [0f32; L];
        for c in 0..ND {
            for k in 0..L {
                d[k] += (vals[c][k] - v0[c][k]).abs();
            }
        }
        let mut w = [0f32; L];
        for k in 0..L {
            w[k] = t.w * exp_neg(d[k] * d[k] * coeff);
            wsum[k] += w[k];
        }
        for c in 0..NC {
            for k in 0..L {
                acc[c][k] += w[k] * vals[c][k];
            }
        }
    }
    for c in 0..NC {
        for k in 0..L {
            out[c][k] = acc[c][k] / wsum[k];
        }
    }
}

/// Exact bilateral of output row `y` (interleaved into `out_row`) from `NC` planes padded by
/// `r`, the first `ND` defining the range distance.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn exact_rows_n<const NC: usize, const ND: usize>(
    planes: &[Vec<f32>],
    w: usize,
    pw: usize,
    r: usize,
    taps: &[Tap],
    coeff: f32,
    y: usize,
    out_row: &mut [f32],
) {
    const L: usize = 8;
    let base = y * pw;
    let centre = r * pw + r;
    let mut x = 0;
    let mut tmp = [[0f32; L]; NC];
    while x + L <= w {
        exact_chunk::<L, NC, ND>(planes, taps, base + x, centre, coeff, &mut tmp);
        for k in 0..L {
            for c in 0..NC {
                out_row[(x + k) * NC + c] = tmp[c][k];
            }
        }
        x += L;
    }
    let mut one = [[0f32; 1]; NC];
    while x < w {
        exact_chunk::<1, NC, ND>(planes, taps, base + x, centre, coeff, &mut one);
        for c in 0..NC {
            out_row[x * NC + c] = one[c][0];
        }
        x += 1;
    }
}

/// Dispatches on the channel layout: one plane, RGB, or RGB + alpha.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn exact_rows(
    planes: &[Vec<f32>],
    nd: usize,
    w: usize,
    pw: usize,
    r: usize,
    taps: &[Tap],
    coeff: f32,
    y: usize,
    out_row: &mut [f32],
) {
    match (planes.len(), nd) {
        (3, 3) => exact_rows_n::<3, 3>(planes, w, pw, r, taps, coeff, y, out_row),
        (4, 3) => exact_rows_n::<4, 3>(planes, w, pw, r, taps, coeff, y, out_row),
        _ => exact_rows_n::<1, 1>(planes, w, pw, r, taps, coeff, y, out_row),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn exact_rows_avx2(
    planes: &[Vec<f32>],
    nd: usize,
    w: usize,
    pw: usize,
    r: usize,
    taps: &[Tap],
    coeff: f32,
    y: usize,
    out_row: &mut [f32],
) {
    exact_rows(planes, nd, w, pw, r, taps, coeff, y, out_row)
}

/// Exact bilateral of a group of planes filtered together (`nd` of them define the distance).
fn exact_group(
    planes: &[Vec<f32>],
    nd: usize,
    w: usize,
    h: usize,
    p: &BilateralParams,
    stop: Stop<'_>,
) -> Result<Vec<f32>, KernelError> {
    let r = p.radius();
    let (pw, ph) = (w + 2 * r, h + 2 * r);
    let padded: Vec<Vec<f32>> = planes
        .iter()
        .map(|pl| {
            let mut d = vec![0f32; pw * ph];
            for (j, row) in d.chunks_exact_mut(pw).enumerate() {
                let sy = source_index(j as isize - r as isize, h, Padding::Reflect).unwrap_or(0);
                for (i, v) in row.iter_mut().enumerate() {
                    let sx =
                        source_index(i as isize - r as isize, w, Padding::Reflect).unwrap_or(0);
                    *v = pl[sy * w + sx] * 255.0;
                }
            }
            d
        })
        .collect();
    let gs = -0.5 / (f64::from(p.sigma_space) * f64::from(p.sigma_space));
    let sc = 255.0 * f64::from(p.sigma_range);
    let coeff = (0.5 / (sc * sc)) as f32;
    let ri = r as isize;
    let mut taps = Vec::new();
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            let rr = ((dy * dy + dx * dx) as f64).sqrt();
            if rr > r as f64 {
                continue;
            }
            // Offsets relative to the window's top-left corner so they stay non-negative.
            taps.push(Tap {
                ofs: ((dy + ri) as usize) * pw + (dx + ri) as usize,
                w: (rr * rr * gs).exp() as f32,
            });
        }
    }
    let nc = planes.len();
    let mut out = vec![0f32; w * h * nc];
    #[cfg(target_arch = "x86_64")]
    let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
    out.par_chunks_mut(w * nc).enumerate().for_each(|(y, row)| {
        if stop.raised() {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { exact_rows_avx2(&padded, nd, w, pw, r, &taps, coeff, y, row) };
            return;
        }
        exact_rows(&padded, nd, w, pw, r, &taps, coeff, y, row);
    });
    stop.check()?;
    for v in &mut out {
        *v /= 255.0;
    }
    Ok(out)
}

fn exact(img: &Image, p: &BilateralParams, stop: Stop<'_>) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let planes = deinterleave(img.data(), c);
    let data = match c {
        1 => exact_group(&planes, 1, w, h, p, stop)?,
        3 | 4 => exact_group(&planes, 3, w, h, p, stop)?,
        _ => {
            let outs = planes
                .iter()
                .map(|pl| exact_group(std::slice::from_ref(pl), 1, w, h, p, stop))
                .collect::<Result<Vec<_>, _>>()?;
            interleave(outs)
        }
    };
    Image::from_vec(w, h, c, data)
}

/// Bilateral grid (see the module doc).
fn grid(img: &Image, p: &BilateralParams, stop: Stop<'_>) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let nd = if c >= 3 { 3 } else { c };
    let ss = p.sigma_space;
    let sr = 255.0 * p.sigma_range;
    let guide: Vec<f32> = img
        .data()
        .chunks_exact(c)
        .map(|px| px[..nd].iter().sum::<f32>() * 255.0 / nd as f32)
        .collect();
    let (gmin, gmax) = guide
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    const PAD: usize = 2;
    let gx = ((w - 1) as f32 / ss).ceil() as usize + 1 + 2 * PAD;
    let gy = ((h - 1) as f32 / ss).ceil() as usize + 1 + 2 * PAD;
    let gz = ((gmax - gmin) / sr).ceil() as usize + 1 + 2 * PAD;
    let cells = gx
        .checked_mul(gy)
        .and_then(|n| n.checked_mul(gz))
        .filter(|&n| n <= 64 << 20)
        .ok_or_else(|| {
            KernelError::invalid(
                "sigma_range",
                "grid too large: raise sigma_space or sigma_range",
            )
        })?;
    let nv = c + 1;
    let mut g = vec![0f32; cells * nv];
    let idx = |x: usize, y: usize, z: usize| ((y * gx + x) * gz + z) * nv;
    // Splat.
    for y in 0..h {
        let fy = y as f32 / ss + PAD as f32;
        let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
        for x in 0..w {
            let fx = x as f32 / ss + PAD as f32;
            let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
            let fz = (guide[y * w + x] - gmin) / sr + PAD as f32;
            let (z0, tz) = (fz.floor() as usize, fz - fz.floor());
            let px = &img.data()[(y * w + x) * c..(y * w + x + 1) * c];
            for (dy, wy) in [(0, 1.0 - ty), (1, ty)] {
                for (dx, wx) in [(0, 1.0 - tx), (1, tx)] {
                    for (dz, wz) in [(0, 1.0 - tz), (1, tz)] {
                        let wt = wx * wy * wz;
                        let i = idx(x0 + dx, y0 + dy, z0 + dz);
                        for (k, &v) in px.iter().enumerate() {
                            g[i + k] += wt * v;
                        }
                        g[i + c] += wt;
                    }
                }
            }
        }
    }
    stop.check()?;
    // Blur: Gaussian of one cell, 5 taps, along z, x, y.
    let k: Vec<f32> = (-2..=2)
        .map(|i: i32| (-0.5 * (i * i) as f32).exp())
        .collect();
    let ks: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / ks).collect();
    let strides = [nv, gz * nv, gx * gz * nv];
    let lens = [gz, gx, gy];
    for (&stride, &len) in strides.iter().zip(&lens) {
        let src = g.clone();
        for (i, d) in g.iter_mut().enumerate() {
            let pos = (i / stride) % len;
            let mut s = 0.0;
            for (t, &kt) in k.iter().enumerate() {
                let q = pos as isize + t as isize - 2;
                if q >= 0 && (q as usize) < len {
                    s += kt * src[(i as isize + (t as isize - 2) * stride as isize) as usize];
                }
            }
            *d = s;
        }
        stop.check()?;
    }
    // Slice.
    let mut out = vec![0f32; w * h * c];
    out.par_chunks_mut(w * c).enumerate().for_each(|(y, row)| {
        let fy = y as f32 / ss + PAD as f32;
        let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
        let mut acc = [0f32; 5];
        for x in 0..w {
            let fx = x as f32 / ss + PAD as f32;
            let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
            let fz = (guide[y * w + x] - gmin) / sr + PAD as f32;
            let (z0, tz) = (fz.floor() as usize, fz - fz.floor());
            acc[..nv].fill(0.0);
            for (dy, wy) in [(0, 1.0 - ty), (1, ty)] {
                for (dx, wx) in [(0, 1.0 - tx), (1, tx)] {
                    for (dz, wz) in [(0, 1.0 - tz), (1, tz)] {
                        let wt = wx * wy * wz;
                        let i = idx(x0 + dx, y0 + dy, z0 + dz);
                        for (a, &v) in acc[..nv].iter_mut().zip(&g[i..i + nv]) {
                            *a += wt * v;
                        }
                    }
                }
            }
            let inv = if acc[c] > 0.0 { 1.0 / acc[c] } else { 0.0 };
            for k in 0..c {
                row[x * c + k] = acc[k] * inv;
            }
        }
    });
    Image::from_vec(w, h, c, out)
}

/// Bilateral filter of `img` (see the module doc for the definition and conventions).
pub fn bilateral(
    img: &Image,
    params: &BilateralParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    params.validate()?;
    if img.width() == 0 || img.height() == 0 {
        return Ok(img.clone());
    }
    if img.channels() > 5 {
        return Err(KernelError::invalid("image", "at most 4 channels"));
    }
    match params.method {
        BilateralMethod::Exact => exact(img, params, stop),
        BilateralMethod::Grid => grid(img, params, stop),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::image::psnr;

    fn rng(seed: u64) -> impl FnMut() -> u64 {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        }
    }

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
    fn exp_neg_is_accurate() {
        for i in 0..2000 {
            let x = i as f32 * 0.01;
            let e = (-f64::from(x)).exp();
            let got = f64::from(exp_neg(x));
            assert!((got - e).abs() <= 1e-6 * e + 1e-30, "{x}: {got} vs {e}");
        }
        assert!(exp_neg(1e6) < 1e-30);
    }

    #[test]
    fn exact_matches_naive() {
        for (c, d) in [(1, None), (3, Some(7)), (4, Some(4)), (2, None)] {
            let img = test_image(37, 21, c, c as u64);
            let p = BilateralParams {
                sigma_space: 2.0,
                sigma_range: 0.15,
                diameter: d,
                method: BilateralMethod::Exact,
            };
            let got = bilateral(&img, &p, Stop::never()).unwrap();
            let want = bilateral_naive(&img, &p);
            let err = got
                .data()
                .iter()
                .zip(want.data())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(err < 2e-5, "{c} channels: max error {err}");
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
        for method in [BilateralMethod::Exact, BilateralMethod::Grid] {
            let p = BilateralParams {
                method,
                ..Default::default()
            };
            let o = bilateral(&img, &p, Stop::never()).unwrap();
            assert!(o.data().iter().all(|v| (v - 0.4).abs() < 1e-5));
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
    }
}

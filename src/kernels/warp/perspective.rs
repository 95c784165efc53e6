//! Warping by a 3x3 matrix (projective, affine or any transform of `geometry/fit`).
//!
//! `H` maps source pixel coordinates to the output frame: `[X, Y, W]^T = H [x, y, 1]^T`, output
//! position `(X / W, Y / W)` (pixel centres, `x` right, `y` down, as everywhere). Output pixel
//! `(i, j)` sits at frame position `(i + ox, j + oy)` for the `offset` `(ox, oy)`, so a panorama
//! can start left of or above the source. Each output pixel reads the source at
//! `H^-1 (i + ox, j + oy, 1)^T` (or at `H (i + ox, j + oy, 1)^T` with `inverse`, OpenCV's
//! `WARP_INVERSE_MAP`), interpolated:
//!
//! - `Nearest`: the sample at `floor(x + 0.5), floor(y + 0.5)`;
//! - `Bilinear`: `2 x 2` taps, weights `1 - |t|` (`cv2.INTER_LINEAR`);
//! - `Bicubic`: `4 x 4` taps, Keys cubic with `a = -0.75` (`cv2.INTER_CUBIC`).
//!
//! Taps outside the source come from the [`Padding`] (`zero` by default: uncovered output is
//! 0, and pixels near the source's edge blend towards 0 as `cv2.BORDER_CONSTANT` does). A
//! position where `W = 0` (the line at infinity) reads the padding's constant. Rows are
//! computed in parallel; the position is evaluated in `f64`, the taps in `f32`. The 8-bit
//! variant interpolates bytes the same way and rounds to the nearest level; its bilinear
//! interior (all four taps inside the source) runs in integers with the position (from one
//! reciprocal of `W`, within an ulp or two of the float path's) rounded to `1 / 2^11` px, so a
//! result is within `255 / 2^11 < 0.125` levels (plus the final rounding) of the exact
//! interpolation (OpenCV rounds positions to `1 / 32` px).

use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::kernels::border::source_index;
use crate::kernels::cpu::{self, Isa};
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Padding, Stop};

/// Accepted output sides (px).
pub const SIDE: Range = Range::int(1, 1 << 16);
/// Accepted offsets (px).
pub const OFFSET: Range = Range::closed(-1.0e6, 1.0e6);

/// Interpolation of [`warp_perspective`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WarpSampling {
    /// Nearest sample.
    Nearest,
    /// Bilinear, 2 x 2 taps.
    #[default]
    Bilinear,
    /// Keys bicubic (`a = -0.75`), 4 x 4 taps.
    Bicubic,
}

/// Settings of [`warp_perspective`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WarpParams {
    /// Output width (px).
    pub width: usize,
    /// Output height (px).
    pub height: usize,
    /// Frame position `(ox, oy)` of output pixel `(0, 0)`.
    pub offset: [f64; 2],
    /// Interpolation.
    pub sampling: WarpSampling,
    /// Samples outside the source.
    pub padding: Padding,
    /// The matrix maps output frame positions to the source (not source to output).
    pub inverse: bool,
}

impl WarpParams {
    /// An output of `width x height` at offset 0, bilinear, zero padding.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            offset: [0.0, 0.0],
            sampling: WarpSampling::Bilinear,
            padding: Padding::Zero,
            inverse: false,
        }
    }
}

/// Checks a 3x3 matrix: finite and invertible (`|det| > 1e-12 |H|^3`).
pub fn check_matrix3(h: &Matrix3<f64>, field: &'static str) -> Result<Matrix3<f64>, KernelError> {
    if !h.iter().all(|v| v.is_finite()) {
        return Err(KernelError::invalid(field, "entries must be finite"));
    }
    let n = h.norm();
    let det = h.determinant().abs();
    if det.is_nan() || det <= 1e-12 * n * n * n {
        return Err(KernelError::invalid(field, "must be invertible"));
    }
    h.try_inverse()
        .ok_or_else(|| KernelError::invalid(field, "must be invertible"))
}

/// The map from output pixel `(i, j, 1)` to the homogeneous source position.
pub fn source_map(h: &Matrix3<f64>, params: &WarpParams) -> Result<Matrix3<f64>, KernelError> {
    SIDE.check("width", params.width)?;
    SIDE.check("height", params.height)?;
    OFFSET.check("offset[0]", params.offset[0])?;
    OFFSET.check("offset[1]", params.offset[1])?;
    let inv = check_matrix3(h, "matrix")?;
    let t = Matrix3::new(
        1.0,
        0.0,
        params.offset[0],
        0.0,
        1.0,
        params.offset[1],
        0.0,
        0.0,
        1.0,
    );
    Ok(if params.inverse { h * t } else { inv * t })
}

/// Keys cubic weights (`a = -0.75`) for taps at offsets `-1, 0, 1, 2` of fraction `x`.
#[inline]
fn cubic_weights(x: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let c0 = ((A * (x + 1.0) - 5.0 * A) * (x + 1.0) + 8.0 * A) * (x + 1.0) - 4.0 * A;
    let c1 = ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let c2 = ((A + 2.0) * (1.0 - x) - (A + 3.0)) * (1.0 - x) * (1.0 - x) + 1.0;
    [c0, c1, c2, 1.0 - c0 - c1 - c2]
}

/// A sample type the warp reads and writes (`f32` as is, bytes as `0..=255`).
trait Sample: Copy + Send + Sync + Default {
    fn get(self) -> f32;
    fn put(v: f32) -> Self;
}

impl Sample for f32 {
    #[inline]
    fn get(self) -> f32 {
        self
    }
    #[inline]
    fn put(v: f32) -> Self {
        v
    }
}

impl Sample for u8 {
    #[inline]
    fn get(self) -> f32 {
        f32::from(self)
    }
    #[inline]
    fn put(v: f32) -> Self {
        // `as` saturates (and maps NaN to 0).
        (v + 0.5) as u8
    }
}

struct Source<'a, T> {
    data: &'a [T],
    w: usize,
    h: usize,
    c: usize,
    padding: Padding,
    /// The padding's constant in the sample's units.
    constant: f32,
}

impl<'a> Source<'a, u8> {
    /// The source of an 8-bit image. Errors: a `constant` padding that is not an 8-bit level
    /// (`k / 255`, naming `value`), an empty image.
    fn of8(img: &'a Image8, padding: Padding) -> Result<Self, KernelError> {
        let level = padding
            .constant_u8()
            .ok_or_else(|| KernelError::invalid("value", "must be an 8-bit level k / 255"))?;
        let (w, h) = img.dims();
        if w * h == 0 {
            return Err(KernelError::invalid("image", "must not be empty"));
        }
        Ok(Self {
            data: img.data(),
            w,
            h,
            c: img.channels(),
            padding,
            constant: f32::from(level),
        })
    }
}

impl<T: Sample> Source<'_, T> {
    /// Sample `(x, y, k)` with the padding (indices may lie anywhere).
    #[inline]
    fn at(&self, x: isize, y: isize, k: usize) -> f32 {
        match (
            source_index(x, self.w, self.padding),
            source_index(y, self.h, self.padding),
        ) {
            (Some(x), Some(y)) => self.data[(y * self.w + x) * self.c + k].get(),
            _ => self.constant,
        }
    }

    /// Whether a `taps x taps` block at `(x0, y0)` reads only the padding's constant.
    #[inline]
    fn all_outside(&self, x0: isize, y0: isize, taps: isize) -> bool {
        matches!(self.padding, Padding::Zero | Padding::Constant(_))
            && (x0 + taps <= 0 || y0 + taps <= 0 || x0 >= self.w as isize || y0 >= self.h as isize)
    }

    #[inline]
    fn sample(&self, sx: f64, sy: f64, sampling: WarpSampling, out: &mut [T]) {
        let c = self.c;
        if !(sx.is_finite() && sy.is_finite()) || sx.abs() > 1e9 || sy.abs() > 1e9 {
            let v = if matches!(self.padding, Padding::Zero | Padding::Constant(_)) {
                self.constant
            } else {
                // Far outside under a folding padding: the nearest representable position.
                let (x, y) = (sx.clamp(-1e9, 1e9), sy.clamp(-1e9, 1e9));
                return self.sample(
                    if x.is_nan() { 0.0 } else { x },
                    if y.is_nan() { 0.0 } else { y },
                    sampling,
                    out,
                );
            };
            out.iter_mut().for_each(|o| *o = T::put(v));
            return;
        }
        match sampling {
            WarpSampling::Nearest => {
                let (x, y) = ((sx + 0.5).floor() as isize, (sy + 0.5).floor() as isize);
                for (k, o) in out.iter_mut().enumerate() {
                    *o = T::put(self.at(x, y, k));
                }
            }
            WarpSampling::Bilinear => {
                let (fx0, fy0) = (sx.floor(), sy.floor());
                let (x0, y0) = (fx0 as isize, fy0 as isize);
                let (fx, fy) = ((sx - fx0) as f32, (sy - fy0) as f32);
                if x0 >= 0 && y0 >= 0 && x0 + 1 < self.w as isize && y0 + 1 < self.h as isize {
                    let i = (y0 as usize * self.w + x0 as usize) * c;
                    let r = self.w * c;
                    let d = self.data;
                    for (k, o) in out.iter_mut().enumerate() {
                        let (a, b) = (d[i + k].get(), d[i + c + k].get());
                        let (p, q) = (d[i + r + k].get(), d[i + r + c + k].get());
                        let top = a + fx * (b - a);
                        let bottom = p + fx * (q - p);
                        *o = T::put(top + fy * (bottom - top));
                    }
                } else if self.all_outside(x0, y0, 2) {
                    out.iter_mut().for_each(|o| *o = T::put(self.constant));
                } else {
                    for (k, o) in out.iter_mut().enumerate() {
                        let (a, b) = (self.at(x0, y0, k), self.at(x0 + 1, y0, k));
                        let (p, q) = (self.at(x0, y0 + 1, k), self.at(x0 + 1, y0 + 1, k));
                        let top = a + fx * (b - a);
                        let bottom = p + fx * (q - p);
                        *o = T::put(top + fy * (bottom - top));
                    }
                }
            }
            WarpSampling::Bicubic => {
                let (fx0, fy0) = (sx.floor(), sy.floor());
                let (x0, y0) = (fx0 as isize - 1, fy0 as isize - 1);
                if self.all_outside(x0, y0, 4) {
                    out.iter_mut().for_each(|o| *o = T::put(self.constant));
                    return;
                }
                let wx = cubic_weights((sx - fx0) as f32);
                let wy = cubic_weights((sy - fy0) as f32);
                let inside =
                    x0 >= 0 && y0 >= 0 && x0 + 3 < self.w as isize && y0 + 3 < self.h as isize;
                for (k, o) in out.iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for (dy, wy) in wy.iter().enumerate() {
                        let y = y0 + dy as isize;
                        let mut row = 0.0;
                        for (dx, wx) in wx.iter().enumerate() {
                            let x = x0 + dx as isize;
                            let v = if inside {
                                self.data[(y as usize * self.w + x as usize) * c + k].get()
                            } else {
                                self.at(x, y, k)
                            };
                            row += wx * v;
                        }
                        acc += wy * row;
                    }
                    *o = T::put(acc);
                }
            }
        }
    }
}

fn warp_into<T: Sample>(
    src: &Source<'_, T>,
    m: &Matrix3<f64>,
    params: &WarpParams,
    out: &mut [T],
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let (ow, c) = (params.width, src.c);
    out.par_chunks_mut(ow * c)
        .enumerate()
        .try_for_each(|(j, row)| {
            stop.check()?;
            let y = j as f64;
            let bx = m[(0, 1)] * y + m[(0, 2)];
            let by = m[(1, 1)] * y + m[(1, 2)];
            let bw = m[(2, 1)] * y + m[(2, 2)];
            for (i, px) in row.chunks_exact_mut(c).enumerate() {
                let x = i as f64;
                let w = m[(2, 0)] * x + bw;
                let iw = if w != 0.0 { 1.0 / w } else { f64::NAN };
                let sx = (m[(0, 0)] * x + bx) * iw;
                let sy = (m[(1, 0)] * x + by) * iw;
                src.sample(sx, sy, params.sampling, px);
            }
            Ok(())
        })
}

/// Fractional bits of the 8-bit bilinear interior's fixed-point positions and weights:
/// `255 * 2^11 * 2^11 + 2^21 < 2^32`, so a tap sum fits `u32`.
const FRAC: u32 = 11;
const ONE: u32 = 1 << FRAC;

/// Output tile of [`warp_bilinear8`]: `TILE_H` rows are one parallel task, walked in
/// `TILE_W`-pixel columns so the source taps of a tile (a band a few rows taller than the tile
/// under a rotation or shear) stay in cache instead of a whole output row's diagonal band.
const TILE_W: usize = 128;
const TILE_H: usize = 32;

/// One output span `[x0, x1)` of row `y` of [`warp_bilinear8`]: first every position in fixed
/// point (a loop the compiler vectorises, divisions included), `NONE` where a tap would leave
/// the source; then the taps. `[xmax, ymax]` is the fixed-point bound below which the 2x2 taps lie
/// inside the source.
/// The bilinear value at the fixed-point source position `(ix, iy)` (units of `1 / ONE` px, its
/// 2x2 taps inside the image of row stride `stride` bytes), each of the `C` channels rounded
/// to the nearest level: `((t (ONE - ay) + b ay) + half) >> 2 FRAC` of the two rows' blends.
#[inline(always)]
fn tap8<const C: usize>(data: &[u8], stride: usize, ix: u32, iy: u32, px: &mut [u8]) {
    let (ax, ay) = (ix & (ONE - 1), iy & (ONE - 1));
    let base = (iy >> FRAC) as usize * stride + (ix >> FRAC) as usize * C;
    let top = &data[base..base + 2 * C];
    let bottom = &data[base + stride..base + stride + 2 * C];
    for k in 0..C {
        let t = u32::from(top[k]) * (ONE - ax) + u32::from(top[k + C]) * ax;
        let b = u32::from(bottom[k]) * (ONE - ax) + u32::from(bottom[k + C]) * ax;
        px[k] = ((t * (ONE - ay) + b * ay + (1 << (2 * FRAC - 1))) >> (2 * FRAC)) as u8;
    }
}

/// Position sentinels of [`taps8`]'s tables: the pixel is computed another way.
const NONE: u32 = u32::MAX;
/// [`NONE`] for a pixel that is the padding's constant.
const CONSTANT: u32 = u32::MAX - 1;

/// Positions per step of [`taps8_avx512`].
const LANES: usize = 16;
/// Positions per step of [`taps8_avx2`].
const LANES2: usize = 8;

/// [`tap8`] of every fixed-point position `(ixs[i], iys[i])` into pixel `i` of `out` (`C`
/// channels each), or `other(i, pixel)` where `ixs[i]` is a sentinel ([`NONE`], [`CONSTANT`]).
/// A position below the sentinels must have its 2x2 taps inside the image. On the AVX-512 tier
/// (`C` of 1, 3 or 4) 16 positions at a time: the four taps' words gathered, the same integer
/// sums as [`tap8`] (pairs of taps times their 16-bit weights, `vpmaddwd`), so the bytes are
/// identical on every tier; a step with a sentinel, or whose last gathered word would pass the
/// image's end, runs per pixel.
#[inline(always)]
fn taps8<const C: usize>(
    data: &[u8],
    stride: usize,
    [ixs, iys]: [&[u32]; 2],
    out: &mut [u8],
    isa: Isa,
    mut other: impl FnMut(usize, &mut [u8]),
) {
    let n = ixs.len().min(iys.len()).min(out.len() / C);
    let mut one = |i: usize, px: &mut [u8]| {
        if ixs[i] >= CONSTANT {
            other(i, px);
        } else {
            tap8::<C>(data, stride, ixs[i], iys[i], px);
        }
    };
    let mut i = 0;
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx512 && matches!(C, 1 | 3 | 4) && data.len() < 1 << 31 {
        while i + LANES <= n {
            let px = &mut out[i * C..(i + LANES) * C];
            // SAFETY: the capped tier has the AVX-512 features; the slices hold `LANES`
            // positions and pixels.
            let done = unsafe {
                taps8_avx512::<C>(data, stride, &ixs[i..i + LANES], &iys[i..i + LANES], px)
            };
            if !done {
                for (k, px) in px.chunks_exact_mut(C).enumerate() {
                    one(i + k, px);
                }
            }
            i += LANES;
        }
    }
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx2 && matches!(C, 1 | 3 | 4) && data.len() < 1 << 31 {
        while i + LANES2 <= n {
            let px = &mut out[i * C..(i + LANES2) * C];
            // SAFETY: the capped tier has the AVX2 features; the slices hold `LANES2`
            // positions and pixels.
            let done = unsafe {
                taps8_avx2::<C>(data, stride, &ixs[i..i + LANES2], &iys[i..i + LANES2], px)
            };
            if !done {
                for (k, px) in px.chunks_exact_mut(C).enumerate() {
                    one(i + k, px);
                }
            }
            i += LANES2;
        }
    }
    let _ = isa;
    for (k, px) in out[i * C..n * C].chunks_exact_mut(C).enumerate() {
        one(i + k, px);
    }
}

/// [`LANES`] positions of [`taps8`] at once; `false` (nothing written) when one is a sentinel
/// or a gathered word would pass the end of `data`.
///
/// # Safety
/// The CPU must have the [`Isa::Avx512`] features; `ixs` and `iys` hold `LANES` positions,
/// `out` `LANES * C` bytes, `C` is 1, 3 or 4 and `data.len() < 2^31`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn taps8_avx512<const C: usize>(
    data: &[u8],
    stride: usize,
    ixs: &[u32],
    iys: &[u32],
    out: &mut [u8],
) -> bool {
    use std::arch::x86_64::*;
    debug_assert!(ixs.len() >= LANES && iys.len() >= LANES && out.len() >= LANES * C);
    // SAFETY (loads): both tables hold `LANES` u32.
    let ix = unsafe { _mm512_loadu_si512(ixs.as_ptr().cast()) };
    let iy = unsafe { _mm512_loadu_si512(iys.as_ptr().cast()) };
    if _mm512_cmplt_epu32_mask(ix, _mm512_set1_epi32(CONSTANT as i32)) != 0xFFFF {
        return false;
    }
    let frac = _mm512_set1_epi32((ONE - 1) as i32);
    let one = _mm512_set1_epi32(ONE as i32);
    let (ax, ay) = (_mm512_and_si512(ix, frac), _mm512_and_si512(iy, frac));
    let (x, y) = (_mm512_srli_epi32::<FRAC>(ix), _mm512_srli_epi32::<FRAC>(iy));
    // Positions below the sentinels have their taps inside `data`: the offsets fit `i32`.
    let vstride = _mm512_set1_epi32(stride as i32);
    let off = _mm512_add_epi32(
        _mm512_mullo_epi32(y, vstride),
        _mm512_mullo_epi32(x, _mm512_set1_epi32(C as i32)),
    );
    // The last word read starts at `off + stride + C` (`off + stride` for one channel).
    if _mm512_reduce_max_epu32(off) as usize + stride + C + 4 > data.len() {
        return false;
    }
    let p = data.as_ptr();
    let below = _mm512_add_epi32(off, vstride);
    // SAFETY (gathers): every word lies inside `data` (the check above).
    let (tl, bl) = unsafe {
        (
            _mm512_i32gather_epi32::<1>(off, p.cast()),
            _mm512_i32gather_epi32::<1>(below, p.cast()),
        )
    };
    let (tr, br) = if C == 1 {
        (_mm512_srli_epi32::<8>(tl), _mm512_srli_epi32::<8>(bl))
    } else {
        let c = _mm512_set1_epi32(C as i32);
        // SAFETY: as above.
        unsafe {
            (
                _mm512_i32gather_epi32::<1>(_mm512_add_epi32(off, c), p.cast()),
                _mm512_i32gather_epi32::<1>(_mm512_add_epi32(below, c), p.cast()),
            )
        }
    };
    // The column weights as 16-bit pairs (ONE - ax, ax), the taps as pairs (left, right).
    let wx = _mm512_or_si512(_mm512_sub_epi32(one, ax), _mm512_slli_epi32::<16>(ax));
    let wy = _mm512_sub_epi32(one, ay);
    let byte = _mm512_set1_epi32(0xFF);
    let half = _mm512_set1_epi32(1 << (2 * FRAC - 1));
    let mut res = _mm512_setzero_si512();
    for k in 0..C {
        let sh = _mm512_set1_epi32(8 * k as i32);
        let pair = |l: __m512i, r: __m512i| {
            _mm512_or_si512(
                _mm512_and_si512(_mm512_srlv_epi32(l, sh), byte),
                _mm512_slli_epi32::<16>(_mm512_and_si512(_mm512_srlv_epi32(r, sh), byte)),
            )
        };
        let t = _mm512_madd_epi16(pair(tl, tr), wx);
        let b = _mm512_madd_epi16(pair(bl, br), wx);
        let v = _mm512_add_epi32(
            _mm512_add_epi32(_mm512_mullo_epi32(t, wy), _mm512_mullo_epi32(b, ay)),
            half,
        );
        res = _mm512_or_si512(
            res,
            _mm512_sllv_epi32(_mm512_srli_epi32::<{ 2 * FRAC }>(v), sh),
        );
    }
    let o = out.as_mut_ptr();
    // SAFETY (stores): `out` holds `LANES * C` bytes, the store writes exactly those.
    unsafe {
        match C {
            1 => _mm_storeu_si128(o.cast(), _mm512_cvtepi32_epi8(res)),
            4 => _mm512_storeu_si512(o.cast(), res),
            _ => {
                // Each 128-bit lane's four pixels to 12 bytes, then the lanes side by side.
                let pack = _mm512_broadcast_i32x4(_mm_setr_epi8(
                    0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1,
                ));
                let idx = _mm512_setr_epi32(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, 0, 0, 0, 0);
                let v = _mm512_permutexvar_epi32(idx, _mm512_shuffle_epi8(res, pack));
                _mm512_mask_storeu_epi8(o.cast(), (1u64 << 48) - 1, v);
            }
        }
    }
    true
}

/// [`LANES2`] positions of [`taps8`] at once with AVX2; `false` (nothing written) when one is a
/// sentinel or a gathered word would pass the end of `data`.
///
/// The sums of [`tap8`] in 32-bit lanes: per channel `k` the two taps of a row as 16-bit pairs
/// `(left, right)` times the pairs `(ONE - ax, ax)` (`vpmaddwd`), the rows blended by
/// `t (ONE - ay) + b ay + half` and shifted by `2 FRAC`: integers without overflow, so the bytes
/// are exactly [`tap8`]'s. The taps are read as one 8-byte word per row and position (both
/// pixels of a row for 3 or 4 channels, loaded one by one), or one 4-byte word for one channel
/// (gathered eight at a time).
///
/// # Safety
/// The CPU must have the [`Isa::Avx2`] features; `ixs` and `iys` hold `LANES2` positions,
/// `out` `LANES2 * C` bytes, `C` is 1, 3 or 4 and `data.len() < 2^31`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn taps8_avx2<const C: usize>(
    data: &[u8],
    stride: usize,
    ixs: &[u32],
    iys: &[u32],
    out: &mut [u8],
) -> bool {
    use std::arch::x86_64::*;
    debug_assert!(ixs.len() >= LANES2 && iys.len() >= LANES2 && out.len() >= LANES2 * C);
    // SAFETY (loads): both tables hold `LANES2` u32.
    let ix = unsafe { _mm256_loadu_si256(ixs.as_ptr().cast()) };
    let iy = unsafe { _mm256_loadu_si256(iys.as_ptr().cast()) };
    // Every `ix <= CONSTANT - 1` (unsigned).
    let below = _mm256_cmpeq_epi32(
        _mm256_min_epu32(ix, _mm256_set1_epi32((CONSTANT - 1) as i32)),
        ix,
    );
    if _mm256_movemask_epi8(below) != -1 {
        return false;
    }
    let frac = _mm256_set1_epi32((ONE - 1) as i32);
    let one = _mm256_set1_epi32(ONE as i32);
    let (ax, ay) = (_mm256_and_si256(ix, frac), _mm256_and_si256(iy, frac));
    let (x, y) = (
        _mm256_srli_epi32::<{ FRAC as i32 }>(ix),
        _mm256_srli_epi32::<{ FRAC as i32 }>(iy),
    );
    // Positions below the sentinels have their taps inside `data`: the offsets fit `i32`.
    let vstride = _mm256_set1_epi32(stride as i32);
    let xc = match C {
        1 => x,
        3 => _mm256_add_epi32(x, _mm256_slli_epi32::<1>(x)),
        _ => _mm256_slli_epi32::<2>(x),
    };
    let off = _mm256_add_epi32(_mm256_mullo_epi32(y, vstride), xc);
    // The last word read starts at `off + stride` and is 8 bytes (4 for one channel) long:
    // every `off <= len - stride - word` (signed; a negative bound fails them all).
    let word = if C == 1 { 4 } else { 8 };
    let last = data.len() as i64 - stride as i64 - word;
    if last < 0 {
        return false;
    }
    let past = _mm256_cmpgt_epi32(off, _mm256_set1_epi32(last as i32));
    if _mm256_movemask_epi8(past) != 0 {
        return false;
    }
    let p = data.as_ptr();
    let (tl, tr, bl, br);
    if C == 1 {
        let offb = _mm256_add_epi32(off, vstride);
        // SAFETY (gathers): every word lies inside `data` (the check above).
        unsafe {
            tl = _mm256_i32gather_epi32::<1>(p.cast(), off);
            bl = _mm256_i32gather_epi32::<1>(p.cast(), offb);
        }
        (tr, br) = (_mm256_srli_epi32::<8>(tl), _mm256_srli_epi32::<8>(bl));
    } else {
        // One 8-byte word per row and position, loaded one by one (faster than `vpgatherdq`
        // on AMD Zen 3), lanes (0, 1, 4, 5) and (2, 3, 6, 7) in two vectors: `vshufps` of
        // their dwords then puts lanes back in order.
        let mut o = [0i32; LANES2];
        // SAFETY: `o` holds eight i32.
        unsafe { _mm256_storeu_si256(o.as_mut_ptr().cast(), off) };
        let s = stride as i32;
        // SAFETY (loads): every 8-byte word lies inside `data` (the check above).
        let ld = |k: i32| unsafe { p.add(k as usize).cast::<i64>().read_unaligned() };
        let (t0, t1, b0, b1) = (
            _mm256_setr_epi64x(ld(o[0]), ld(o[1]), ld(o[4]), ld(o[5])),
            _mm256_setr_epi64x(ld(o[2]), ld(o[3]), ld(o[6]), ld(o[7])),
            _mm256_setr_epi64x(ld(o[0] + s), ld(o[1] + s), ld(o[4] + s), ld(o[5] + s)),
            _mm256_setr_epi64x(ld(o[2] + s), ld(o[3] + s), ld(o[6] + s), ld(o[7] + s)),
        );
        // The low dwords of each word (left pixel), and the dwords `C` bytes in (right).
        let lo = |a: __m256i, b: __m256i| {
            _mm256_castps_si256(_mm256_shuffle_ps::<0b10_00_10_00>(
                _mm256_castsi256_ps(a),
                _mm256_castsi256_ps(b),
            ))
        };
        let right = |a: __m256i, b: __m256i| {
            if C == 3 {
                lo(_mm256_srli_epi64::<24>(a), _mm256_srli_epi64::<24>(b))
            } else {
                _mm256_castps_si256(_mm256_shuffle_ps::<0b11_01_11_01>(
                    _mm256_castsi256_ps(a),
                    _mm256_castsi256_ps(b),
                ))
            }
        };
        (tl, tr, bl, br) = (lo(t0, t1), right(t0, t1), lo(b0, b1), right(b0, b1));
    }
    // The column weights as 16-bit pairs (ONE - ax, ax), the taps as pairs (left, right).
    let wx = _mm256_or_si256(_mm256_sub_epi32(one, ax), _mm256_slli_epi32::<16>(ax));
    let wy = _mm256_sub_epi32(one, ay);
    let byte = _mm256_set1_epi32(0xFF);
    let half = _mm256_set1_epi32(1 << (2 * FRAC - 1));
    let mut res = _mm256_setzero_si256();
    macro_rules! channel {
        ($k:literal) => {
            if $k < C {
                let pair = |l: __m256i, r: __m256i| {
                    _mm256_or_si256(
                        _mm256_and_si256(_mm256_srli_epi32::<{ 8 * $k }>(l), byte),
                        _mm256_slli_epi32::<16>(_mm256_and_si256(
                            _mm256_srli_epi32::<{ 8 * $k }>(r),
                            byte,
                        )),
                    )
                };
                let t = _mm256_madd_epi16(pair(tl, tr), wx);
                let b = _mm256_madd_epi16(pair(bl, br), wx);
                let v = _mm256_add_epi32(
                    _mm256_add_epi32(_mm256_mullo_epi32(t, wy), _mm256_mullo_epi32(b, ay)),
                    half,
                );
                res = _mm256_or_si256(
                    res,
                    _mm256_slli_epi32::<{ 8 * $k }>(_mm256_srli_epi32::<{ 2 * FRAC as i32 }>(v)),
                );
            }
        };
    }
    channel!(0);
    channel!(1);
    channel!(2);
    channel!(3);
    let o = out.as_mut_ptr();
    // SAFETY (stores): `out` holds `LANES2 * C` bytes, the stores write exactly those.
    unsafe {
        match C {
            1 => {
                // Lane k's byte to byte k: the low byte of each dword, then the halves' dwords.
                let pack = _mm256_setr_epi8(
                    0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 0, 4, 8, 12, -1,
                    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
                );
                let v = _mm256_permutevar8x32_epi32(
                    _mm256_shuffle_epi8(res, pack),
                    _mm256_setr_epi32(0, 4, 0, 0, 0, 0, 0, 0),
                );
                _mm_storel_epi64(o.cast(), _mm256_castsi256_si128(v));
            }
            4 => _mm256_storeu_si256(o.cast(), res),
            _ => {
                // Each 128-bit lane's four pixels to 12 bytes, then the lanes side by side.
                let pack = _mm256_setr_epi8(
                    0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1, 0, 1, 2, 4, 5, 6, 8, 9,
                    10, 12, 13, 14, -1, -1, -1, -1,
                );
                let v = _mm256_permutevar8x32_epi32(
                    _mm256_shuffle_epi8(res, pack),
                    _mm256_setr_epi32(0, 1, 2, 4, 5, 6, 0, 0),
                );
                _mm_storeu_si128(o.cast(), _mm256_castsi256_si128(v));
                _mm_storel_epi64(o.add(16).cast(), _mm256_extracti128_si256::<1>(v));
            }
        }
    }
    true
}

#[inline(always)]
fn bilinear8_span<const C: usize>(
    src: &Source<'_, u8>,
    m: &Matrix3<f64>,
    [x0, x1]: [usize; 2],
    y: f64,
    [xmax, ymax]: [f64; 2],
    out: &mut [u8],
    isa: Isa,
) {
    let scale = f64::from(ONE);
    let stride = src.w * C;
    let (sw, sh) = (src.w as f64, src.h as f64);
    // Whether a position whose taps all miss the source reads the padding's constant.
    let constant = matches!(src.padding, Padding::Zero | Padding::Constant(_));
    let bx = m[(0, 1)] * y + m[(0, 2)];
    let by = m[(1, 1)] * y + m[(1, 2)];
    let bw = m[(2, 1)] * y + m[(2, 2)];
    let mut fxs = [0u32; TILE_W];
    let mut fys = [0u32; TILE_W];
    let n = x1 - x0;
    for (i, (fx, fy)) in fxs[..n].iter_mut().zip(&mut fys[..n]).enumerate() {
        // Output sides are at most 2^16 (`SIDE`): exact through `i32`, which converts in one
        // instruction on every tier.
        let x = f64::from((x0 + i) as i32);
        let w = m[(2, 0)] * x + bw;
        // One division: `1 / W` times each numerator (the position within an ulp or two of the
        // quotients, far below the fixed point's `1 / 2^11` px).
        let iw = 1.0 / w;
        let (rx, ry) = ((m[(0, 0)] * x + bx) * iw, (m[(1, 0)] * x + by) * iw);
        let (sx, sy) = (rx * scale + 0.5, ry * scale + 0.5);
        // NaN (w = 0) fails every comparison.
        let inside = sx >= 0.0 && sy >= 0.0 && sx < xmax && sy < ymax;
        // Both taps of a row or a column beyond the edge (`Source::all_outside`).
        let away = constant && (rx < -1.0 || ry < -1.0 || rx >= sw || ry >= sh);
        // In range whenever `inside` (below 2^16 * 2^11), so the truncation is exact.
        let (cx, cy) = if inside { (sx, sy) } else { (0.0, 0.0) };
        // SAFETY: `cx`, `cy` lie in `[0, 2^27)` (inside) or are 0: `u32` holds them.
        let (ux, uy) = unsafe { (cx.to_int_unchecked::<u32>(), cy.to_int_unchecked::<u32>()) };
        *fx = if inside {
            ux
        } else if away {
            CONSTANT
        } else {
            NONE
        };
        *fy = uy;
    }
    let fill = src.constant as u8;
    taps8::<C>(
        src.data,
        stride,
        [&fxs[..n], &fys[..n]],
        out,
        isa,
        |i, px| {
            if fxs[i] == CONSTANT {
                px.fill(fill);
                return;
            }
            let x = (x0 + i) as f64;
            let w = m[(2, 0)] * x + bw;
            let iw = if w != 0.0 { 1.0 / w } else { f64::NAN };
            let (sx, sy) = ((m[(0, 0)] * x + bx) * iw, (m[(1, 0)] * x + by) * iw);
            src.sample(sx, sy, WarpSampling::Bilinear, px);
        },
    );
}

/// Asks the cache for the source bytes an output tile `[x0, y0, x1, y1)` reads: the bounding box
/// of its mapped corners (a projective map sends the tile to a convex quadrilateral when no
/// corner crosses the line at infinity), one prefetch per 64-byte line. Without it each source
/// line's first tap stalls on memory: the taps walk across rows, which hardware prefetchers do
/// not follow. Only a hint: no effect on results, nothing on other architectures.
fn prefetch_source<const C: usize>(src: &Source<'_, u8>, m: &Matrix3<f64>, tile: [usize; 4]) {
    #[cfg(target_arch = "x86_64")]
    {
        let [x0, y0, x1, y1] = tile.map(|v| v as f64);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (x, y) in [
            (x0, y0),
            (x1 - 1.0, y0),
            (x0, y1 - 1.0),
            (x1 - 1.0, y1 - 1.0),
        ] {
            let w = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)];
            if w.is_nan() || w <= 0.0 {
                return;
            }
            let sx = (m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)]) / w;
            let sy = (m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)]) / w;
            lo = [lo[0].min(sx), lo[1].min(sy)];
            hi = [hi[0].max(sx), hi[1].max(sy)];
        }
        let (w, h) = (src.w as f64, src.h as f64);
        if !(hi[0] >= 0.0 && hi[1] >= 0.0 && lo[0] < w && lo[1] < h) {
            return;
        }
        // A box larger than a tile's worth of a sane map (a huge zoom-out) is not worth it.
        let cols = (hi[0].min(w - 1.0) - lo[0].max(0.0)) as usize + 2;
        let rows = (hi[1].min(h - 1.0) - lo[1].max(0.0)) as usize + 2;
        if cols * rows > 16 * TILE_W * TILE_H {
            return;
        }
        let (cx, cy) = (lo[0].max(0.0) as usize, lo[1].max(0.0) as usize);
        let (ex, ey) = ((cx + cols).min(src.w), (cy + rows).min(src.h));
        let stride = src.w * C;
        for y in cy..ey {
            let row = &src.data[y * stride + cx * C..y * stride + ex * C];
            for line in row.chunks(64) {
                // SAFETY: a prefetch never faults; the pointer is inside `src.data` anyway.
                unsafe {
                    std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                        line.as_ptr().cast(),
                    )
                };
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (src, m, tile);
}

/// Whether every pixel of the output tile `[x0, y0, x1, y1)` maps at least 1.5 px beyond one
/// edge of a `sw x sh` source (`x < -1.5`, `y < -1.5`, `x >= sw + 0.5` or `y >= sh + 0.5`):
/// then each one's taps all miss the source, and under a constant padding it is the padding's
/// constant (what [`bilinear8_span`] finds per pixel). Checked on the tile's corners: where `W`
/// is positive at all four, it is positive over the tile, which maps into the convex
/// quadrilateral of the corners' images, so a half-plane holding the four holds every pixel;
/// the half pixel of margin is far above the rounding of one pixel's position.
fn tile_is_away(m: &Matrix3<f64>, [x0, y0, x1, y1]: [usize; 4], sw: f64, sh: f64) -> bool {
    let [x0, y0, x1, y1] = [x0, y0, x1 - 1, y1 - 1].map(|v| v as f64);
    let mut side = [true; 4];
    for (x, y) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
        let w = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)];
        if w.is_nan() || w <= 0.0 {
            return false;
        }
        let sx = (m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)]) / w;
        let sy = (m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)]) / w;
        side[0] &= sx < -1.5;
        side[1] &= sy < -1.5;
        side[2] &= sx >= sw + 0.5;
        side[3] &= sy >= sh + 0.5;
    }
    side.iter().any(|&s| s)
}

/// The 8-bit bilinear warp with `C` channels: the interior in fixed point, every other pixel
/// (a tap on the padding, or a position past the line at infinity) through [`Source::sample`];
/// with `skip`, a tile that lies wholly beyond an edge of the source under a constant padding
/// is filled with the constant ([`tile_is_away`]: the same bytes, without the positions).
fn warp_bilinear8<const C: usize>(
    src: &Source<'_, u8>,
    m: &Matrix3<f64>,
    params: &WarpParams,
    out: &mut [u8],
    stop: Stop<'_>,
    skip: bool,
) -> Result<(), KernelError> {
    let ow = params.width;
    let skip = skip && matches!(src.padding, Padding::Zero | Padding::Constant(_));
    let fill = src.constant as u8;
    let (sw, sh) = (src.w as f64, src.h as f64);
    let scale = f64::from(ONE);
    // Rounded positions below these have their 2x2 taps inside the source.
    let (xmax, ymax) = ((src.w - 1) as f64 * scale, (src.h - 1) as f64 * scale);
    let isa = cpu::isa();
    out.par_chunks_mut(ow * C * TILE_H)
        .enumerate()
        .try_for_each(|(band, rows)| {
            stop.check()?;
            let (y0, nrows) = (band * TILE_H, rows.len() / (ow * C));
            for x0 in (0..ow).step_by(TILE_W) {
                let x1 = (x0 + TILE_W).min(ow);
                // The next tile's source lines are fetched while this one is computed.
                if x1 < ow {
                    prefetch_source::<C>(src, m, [x1, y0, (x1 + TILE_W).min(ow), y0 + nrows]);
                }
                if skip && tile_is_away(m, [x0, y0, x1, y0 + nrows], sw, sh) {
                    for row in rows.chunks_exact_mut(ow * C) {
                        row[x0 * C..x1 * C].fill(fill);
                    }
                    continue;
                }
                for (r, row) in rows.chunks_exact_mut(ow * C).enumerate() {
                    let y = (y0 + r) as f64;
                    let tile = &mut row[x0 * C..x1 * C];
                    isa.run(
                        #[inline(always)]
                        || bilinear8_span::<C>(src, m, [x0, x1], y, [xmax, ymax], tile, isa),
                    );
                }
            }
            Ok(())
        })
}

fn check_padding(p: Padding) -> Result<(), KernelError> {
    if let Padding::Constant(v) = p
        && !v.is_finite()
    {
        return Err(KernelError::invalid("value", "must be finite"));
    }
    Ok(())
}

/// Warps `img` by `h` into a `params.width x params.height` output (module docs). Errors: a
/// non-finite or singular matrix (`matrix`), sizes or offsets out of range, an empty source.
pub fn warp_perspective(
    img: &Image,
    h: &Matrix3<f64>,
    params: &WarpParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_padding(params.padding)?;
    let m = source_map(h, params)?;
    if img.pixels() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let src = Source {
        data: img.data(),
        w: img.width(),
        h: img.height(),
        c: img.channels(),
        padding: params.padding,
        constant: params.padding.constant(),
    };
    let mut out = Image::zeros(params.width, params.height, img.channels());
    warp_into(&src, &m, params, out.data_mut(), stop)?;
    Ok(out)
}

/// [`warp_perspective`] on bytes; the result rounded to the nearest level. A `constant`
/// padding must be an 8-bit level (`k / 255`).
pub fn warp_perspective8(
    img: &Image8,
    h: &Matrix3<f64>,
    params: &WarpParams,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    let m = source_map(h, params)?;
    let src = Source::of8(img, params.padding)?;
    let mut out = vec![0u8; params.width * params.height * img.channels()];
    match (params.sampling, img.channels()) {
        (WarpSampling::Bilinear, 1) => warp_bilinear8::<1>(&src, &m, params, &mut out, stop, true)?,
        (WarpSampling::Bilinear, 3) => warp_bilinear8::<3>(&src, &m, params, &mut out, stop, true)?,
        (WarpSampling::Bilinear, 4) => warp_bilinear8::<4>(&src, &m, params, &mut out, stop, true)?,
        _ => warp_into(&src, &m, params, &mut out, stop)?,
    }
    Image8::from_vec(params.width, params.height, img.channels(), out)
}

/// Resamples `img` at a table of source positions: output pixel `(i, j)` of a `width x height`
/// result reads `img` at `map[j * width + i] = [x, y]` (source pixel coordinates), interpolated
/// and padded as [`warp_perspective`] (a NaN position reads the padding's constant). The general
/// form of every warp: undistortion and rectification build their tables from a camera model
/// (OpenCV's `remap` with a float map).
pub fn remap(
    img: &Image,
    map: &[[f32; 2]],
    width: usize,
    height: usize,
    sampling: WarpSampling,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_padding(padding)?;
    check_map(map, width, height)?;
    if img.pixels() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let src = Source {
        data: img.data(),
        w: img.width(),
        h: img.height(),
        c: img.channels(),
        padding,
        constant: padding.constant(),
    };
    let c = img.channels();
    let mut out = Image::zeros(width, height, c);
    out.data_mut()
        .par_chunks_mut(width * c)
        .zip(map.par_chunks(width))
        .try_for_each(|(row, m)| {
            stop.check()?;
            for (px, p) in row.chunks_exact_mut(c).zip(m) {
                if p[0].is_nan() || p[1].is_nan() {
                    px.iter_mut().for_each(|o| *o = src.constant);
                } else {
                    src.sample(f64::from(p[0]), f64::from(p[1]), sampling, px);
                }
            }
            Ok(())
        })?;
    Ok(out)
}

/// The output size and the map of [`remap`] / [`remap8`]: one position per output pixel.
fn check_map(map: &[[f32; 2]], width: usize, height: usize) -> Result<(), KernelError> {
    SIDE.check("width", width)?;
    SIDE.check("height", height)?;
    if map.len() != width * height {
        return Err(KernelError::invalid(
            "map",
            format!(
                "must hold width x height = {} positions, got {}",
                width * height,
                map.len()
            ),
        ));
    }
    Ok(())
}

/// Rows per parallel task of [`remap8`].
const REMAP_ROWS: usize = 8;

/// [`remap`] on bytes, bilinear: the result rounded to the nearest level. A position whose 2x2
/// taps lie inside the source runs in integers at `1 / 2^11` px (the fixed point of
/// [`warp_perspective8`]'s interior, so within `255 / 2^11` levels plus the final rounding of
/// [`remap`]'s value); every other one (a tap on the padding, a NaN position) through the same
/// sampling as [`remap`]. A `constant` padding must be an 8-bit level (`k / 255`).
pub fn remap8(
    img: &Image8,
    map: &[[f32; 2]],
    width: usize,
    height: usize,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    let src = Source::of8(img, padding)?;
    check_map(map, width, height)?;
    let c = img.channels();
    let mut out = vec![0u8; width * height * c];
    let isa = cpu::isa();
    let band = |rows: &mut [u8], m: &[[f32; 2]]| remap8_band(&src, m, rows, isa);
    out.par_chunks_mut(width * c * REMAP_ROWS)
        .zip(map.par_chunks(width * REMAP_ROWS))
        .try_for_each(|(rows, m)| {
            stop.check()?;
            band(rows, m);
            Ok::<(), KernelError>(())
        })?;
    Image8::from_vec(width, height, c, out)
}

/// [`remap8`] with the positions made band by band instead of read from a table:
/// `positions(j, row)` fills row `j`'s `width` positions (the same meaning as `remap8`'s map),
/// each band of rows computing its own into a buffer just before its taps, so the table is
/// never stored whole (undistortion: the camera model per row, then the taps while the row's
/// positions are in cache).
pub fn remap8_rows(
    img: &Image8,
    width: usize,
    height: usize,
    padding: Padding,
    stop: Stop<'_>,
    positions: impl Fn(usize, &mut [[f32; 2]]) + Sync,
) -> Result<Image8, KernelError> {
    let src = Source::of8(img, padding)?;
    SIDE.check("width", width)?;
    SIDE.check("height", height)?;
    let c = img.channels();
    let isa = cpu::isa();
    let mut out = vec![0u8; width * height * c];
    out.par_chunks_mut(width * c * REMAP_ROWS)
        .enumerate()
        .try_for_each_init(
            || vec![[0f32; 2]; width],
            |map, (band, rows)| {
                stop.check()?;
                for (r, row) in rows.chunks_exact_mut(width * c).enumerate() {
                    positions(band * REMAP_ROWS + r, map);
                    remap8_band(&src, map, row, isa);
                }
                Ok::<(), KernelError>(())
            },
        )?;
    Image8::from_vec(width, height, c, out)
}

/// The positions `m` of [`remap8`] into `out`, by channel count.
#[inline]
fn remap8_band(src: &Source<'_, u8>, m: &[[f32; 2]], out: &mut [u8], isa: Isa) {
    match src.c {
        1 => remap8_span::<1>(src, m, out, isa),
        3 => remap8_span::<3>(src, m, out, isa),
        4 => remap8_span::<4>(src, m, out, isa),
        c => {
            for (px, p) in out.chunks_exact_mut(c).zip(m) {
                remap8_general(src, *p, px);
            }
        }
    }
}

/// One position of [`remap8`] through [`Source::sample`] (NaN: the padding's constant).
#[inline]
fn remap8_general(src: &Source<'_, u8>, p: [f32; 2], px: &mut [u8]) {
    if p[0].is_nan() || p[1].is_nan() {
        px.fill(src.constant as u8);
    } else {
        src.sample(f64::from(p[0]), f64::from(p[1]), WarpSampling::Bilinear, px);
    }
}

/// The positions `m` of [`remap8`] into `out` (`C` channels each), [`TILE_W`] at a time:
/// the fixed-point positions, then [`taps8`].
#[inline]
fn remap8_span<const C: usize>(src: &Source<'_, u8>, m: &[[f32; 2]], out: &mut [u8], isa: Isa) {
    let scale = f64::from(ONE);
    let (xmax, ymax) = ((src.w - 1) as f64 * scale, (src.h - 1) as f64 * scale);
    let stride = src.w * C;
    let (mut ixs, mut iys) = ([0u32; TILE_W], [0u32; TILE_W]);
    for (m, out) in m.chunks(TILE_W).zip(out.chunks_mut(TILE_W * C)) {
        for ((p, ix), iy) in m.iter().zip(&mut ixs).zip(&mut iys) {
            let (sx, sy) = (f64::from(p[0]) * scale + 0.5, f64::from(p[1]) * scale + 0.5);
            // NaN fails every comparison.
            let inside = sx >= 0.0 && sy >= 0.0 && sx < xmax && sy < ymax;
            // Below 2^16 * 2^11 when inside: the truncation is exact.
            (*ix, *iy) = if inside {
                (sx as u32, sy as u32)
            } else {
                (NONE, 0)
            };
        }
        let n = m.len();
        taps8::<C>(
            src.data,
            stride,
            [&ixs[..n], &iys[..n]],
            out,
            isa,
            |i, px| {
                remap8_general(src, m[i], px);
            },
        );
    }
}

/// The bounding box `[min_x, min_y, max_x, max_y]` of a `w x h` image's pixel centres mapped by
/// `h`, or `None` when a corner maps to or beyond the line at infinity (`W <= 0`).
pub fn mapped_bounds(h: &Matrix3<f64>, w: usize, hh: usize) -> Option<[f64; 4]> {
    let (xm, ym) = ((w.max(1) - 1) as f64, (hh.max(1) - 1) as f64);
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for (x, y) in [(0.0, 0.0), (xm, 0.0), (xm, ym), (0.0, ym)] {
        let ww = h[(2, 0)] * x + h[(2, 1)] * y + h[(2, 2)];
        if ww.is_nan() || ww <= 0.0 {
            return None;
        }
        let px = (h[(0, 0)] * x + h[(0, 1)] * y + h[(0, 2)]) / ww;
        let py = (h[(1, 0)] * x + h[(1, 1)] * y + h[(1, 2)]) / ww;
        b = [b[0].min(px), b[1].min(py), b[2].max(px), b[3].max(py)];
    }
    b.iter().all(|v| v.is_finite()).then_some(b)
}

/// Estimated peak memory (bytes) of [`warp_perspective`] into a `width x height` output of
/// `channels` channels: the output (f32) and a per-row source-coordinate map (small), with the
/// output's encoded copy counted by the caller.
pub fn peak_bytes(width: usize, height: usize, channels: usize) -> u64 {
    (width as u64)
        .saturating_mul(height as u64)
        .saturating_mul(channels.max(1) as u64)
        .saturating_mul(4)
        .saturating_add((width as u64).saturating_mul(16))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::geometry::rng::Rng;

    fn smooth(w: usize, h: usize, c: usize) -> Image {
        Image::from_fn(w, h, c, |x, y, k| {
            let (x, y) = (x as f32, y as f32);
            0.5 + 0.25 * (0.11 * x + 0.7 * k as f32).sin() * (0.07 * y).cos()
                + 0.1 * (0.05 * (x + y)).sin()
        })
    }

    fn random_h(r: &mut Rng) -> Matrix3<f64> {
        let mut u = || r.uniform() * 2.0 - 1.0;
        Matrix3::new(
            1.0 + 0.08 * u(),
            0.08 * u(),
            4.0 * u(),
            0.08 * u(),
            1.0 + 0.08 * u(),
            4.0 * u(),
            3e-4 * u(),
            3e-4 * u(),
            1.0,
        )
    }

    #[test]
    fn identity_is_an_exact_copy_for_every_sampling() {
        let img = smooth(23, 17, 3);
        for sampling in [
            WarpSampling::Nearest,
            WarpSampling::Bilinear,
            WarpSampling::Bicubic,
        ] {
            let p = WarpParams {
                sampling,
                ..WarpParams::new(23, 17)
            };
            let out = warp_perspective(&img, &Matrix3::identity(), &p, Stop::never()).unwrap();
            for (a, b) in out.data().iter().zip(img.data()) {
                assert!((a - b).abs() < 1e-6, "{sampling:?}");
            }
        }
    }

    #[test]
    fn bilinear_reproduces_ramps_under_affine_maps() {
        // A linear function of position, warped by an affine map, is the function at the
        // mapped-back position (bilinear interpolation is exact on linear functions).
        let img = Image::from_fn(60, 50, 1, |x, y, _| 0.3 * x as f32 + 0.2 * y as f32);
        let a = Matrix3::new(0.9, 0.1, 3.5, -0.05, 1.1, -2.25, 0.0, 0.0, 1.0);
        let p = WarpParams::new(60, 50);
        let out = warp_perspective(&img, &a, &p, Stop::never()).unwrap();
        let inv = a.try_inverse().unwrap();
        for y in 10..40 {
            for x in 10..50 {
                let s = inv * nalgebra::Vector3::new(x as f64, y as f64, 1.0);
                let want = 0.3 * s[0] + 0.2 * s[1];
                assert!((f64::from(out.get(x, y, 0)) - want).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn warping_by_h_then_h_inverse_is_identity() {
        let img = smooth(96, 80, 2);
        let mut r = Rng::new(17);
        for _ in 0..8 {
            let h = random_h(&mut r);
            for sampling in [WarpSampling::Bilinear, WarpSampling::Bicubic] {
                let p = WarpParams {
                    sampling,
                    ..WarpParams::new(96, 80)
                };
                let there = warp_perspective(&img, &h, &p, Stop::never()).unwrap();
                let back =
                    warp_perspective(&there, &h.try_inverse().unwrap(), &p, Stop::never()).unwrap();
                let mut worst = 0.0f32;
                for y in 12..68 {
                    for x in 12..84 {
                        for k in 0..2 {
                            worst = worst.max((back.get(x, y, k) - img.get(x, y, k)).abs());
                        }
                    }
                }
                assert!(worst < 0.01, "{sampling:?}: {worst}");
            }
        }
    }

    #[test]
    fn fixed_point_bilinear_bytes_are_within_an_eighth_level_of_the_exact_value() {
        // Noise (neighbours differing by up to 255 levels) is the worst case of the weights'
        // rounding; every channel count of the fast path and the general one (2).
        let mut r = Rng::new(7);
        for c in [1, 2, 3, 4] {
            let img8 = Image8::from_vec(
                37,
                29,
                c,
                (0..37 * 29 * c).map(|_| r.below(256) as u8).collect(),
            )
            .unwrap();
            for _ in 0..4 {
                let h = random_h(&mut r);
                let p = WarpParams::new(41, 33);
                let f = warp_perspective(&img8.to_f32(), &h, &p, Stop::never()).unwrap();
                let b = warp_perspective8(&img8, &h, &p, Stop::never()).unwrap();
                for (x, y) in f.data().iter().zip(b.data()) {
                    let err = (x * 255.0 - f32::from(*y)).abs();
                    assert!(err <= 0.5 + 255.0 / 2048.0 + 1e-3, "c {c}: {x} {y}");
                }
            }
        }
    }

    #[test]
    fn bytes_and_floats_agree_and_offsets_shift() {
        let img = smooth(40, 30, 3);
        let img8 = Image8::from_f32_rounded(&img);
        let h = Matrix3::new(1.05, 0.02, 2.0, -0.03, 0.97, 1.0, 1e-4, 2e-4, 1.0);
        for padding in [Padding::Zero, Padding::Replicate, Padding::Reflect] {
            let p = WarpParams {
                padding,
                offset: [-3.0, 2.0],
                ..WarpParams::new(45, 33)
            };
            let f = warp_perspective(&img8.to_f32(), &h, &p, Stop::never()).unwrap();
            let b = warp_perspective8(&img8, &h, &p, Stop::never()).unwrap();
            for (x, y) in f.data().iter().zip(b.data()) {
                assert!((x * 255.0 - f32::from(*y)).abs() <= 0.51, "{x} {y}");
            }
        }
        // An offset of (dx, dy) is the identity warp read dx, dy further on.
        let p = WarpParams {
            offset: [3.0, -2.0],
            ..WarpParams::new(40, 30)
        };
        let out = warp_perspective(&img, &Matrix3::identity(), &p, Stop::never()).unwrap();
        assert_eq!(out.get(5, 7, 1), img.get(8, 5, 1));
        assert_eq!(out.get(39, 0, 0), 0.0);
    }

    #[test]
    fn byte_remap_is_within_an_eighth_level_of_the_float_remap() {
        // Noise, every channel count (the fixed-point spans 1, 3, 4 and the general 2), positions
        // inside, across the edges, far outside and NaN, on every padding; a 1-pixel source.
        let mut r = Rng::new(9);
        for (sw, sh) in [(37, 29), (1, 1), (2, 5)] {
            for c in [1, 2, 3, 4] {
                let img8 = Image8::from_vec(
                    sw,
                    sh,
                    c,
                    (0..sw * sh * c).map(|_| r.below(256) as u8).collect(),
                )
                .unwrap();
                let (w, h) = (23, 19);
                let map: Vec<[f32; 2]> = (0..w * h)
                    .map(|i| {
                        if i % 37 == 5 {
                            [f32::NAN, 1.0]
                        } else {
                            let u = |r: &mut Rng, n: usize| {
                                (r.uniform() * (n as f64 + 4.0) - 2.0) as f32
                            };
                            [u(&mut r, sw), u(&mut r, sh)]
                        }
                    })
                    .collect();
                for padding in [
                    Padding::Zero,
                    Padding::Replicate,
                    Padding::Reflect,
                    Padding::Constant(51.0 / 255.0),
                ] {
                    let f = remap(
                        &img8.to_f32(),
                        &map,
                        w,
                        h,
                        WarpSampling::Bilinear,
                        padding,
                        Stop::never(),
                    )
                    .unwrap();
                    let b = remap8(&img8, &map, w, h, padding, Stop::never()).unwrap();
                    for (x, y) in f.data().iter().zip(b.data()) {
                        let err = (x * 255.0 - f32::from(*y)).abs();
                        assert!(
                            err <= 0.5 + 255.0 / 2048.0 + 1e-3,
                            "{sw}x{sh} c {c} {padding:?}: {x} {y}"
                        );
                    }
                }
            }
        }
        let img8 = Image8::from_vec(4, 4, 1, vec![0; 16]).unwrap();
        assert!(remap8(&img8, &[[0.0; 2]; 3], 2, 2, Padding::Zero, Stop::never()).is_err());
    }

    fn taps_on_every_tier<const C: usize>(r: &mut Rng) {
        for (w, h) in [(37, 29), (2, 2), (40, 3)] {
            let data: Vec<u8> = (0..w * h * C).map(|_| r.below(256) as u8).collect();
            let stride = w * C;
            let (xm, ym) = ((w as u32 - 1) * ONE, (h as u32 - 1) * ONE);
            for n in [0, 1, 15, 16, 17, 47, 128] {
                let mut ixs = Vec::new();
                let mut iys = Vec::new();
                for i in 0..n {
                    let (x, y) = match i % 9 {
                        // The bottom-right cell: the last gathered word would pass the end.
                        4 => (xm - 1, ym - 1),
                        7 if n > 20 => (NONE, 0),
                        8 if n > 20 => (CONSTANT, 0),
                        _ => (r.below(xm as usize) as u32, r.below(ym as usize) as u32),
                    };
                    ixs.push(x);
                    iys.push(y);
                }
                let mut want = vec![0u8; n * C];
                for (i, px) in want.chunks_exact_mut(C).enumerate() {
                    if ixs[i] >= CONSTANT {
                        px.fill(ixs[i] as u8 ^ i as u8);
                    } else {
                        tap8::<C>(&data, stride, ixs[i], iys[i], px);
                    }
                }
                for isa in cpu::available() {
                    let mut got = vec![7u8; n * C];
                    taps8::<C>(&data, stride, [&ixs, &iys], &mut got, isa, |i, px| {
                        px.fill(ixs[i] as u8 ^ i as u8)
                    });
                    assert_eq!(got, want, "{isa:?} {C} {w}x{h} {n}");
                }
            }
        }
    }

    #[test]
    fn vector_taps_are_the_scalar_taps_on_every_tier() {
        let mut r = Rng::new(21);
        taps_on_every_tier::<1>(&mut r);
        taps_on_every_tier::<2>(&mut r);
        taps_on_every_tier::<3>(&mut r);
        taps_on_every_tier::<4>(&mut r);
    }

    #[test]
    fn remap8_rows_is_remap8_of_the_whole_table() {
        // Positions inside, across the edges and NaN; odd sizes and a band count that does not
        // divide the height; every channel count.
        let mut r = Rng::new(5);
        for c in [1, 2, 3, 4] {
            let (sw, sh) = (29, 23);
            let img8 = Image8::from_vec(
                sw,
                sh,
                c,
                (0..sw * sh * c).map(|_| r.below(256) as u8).collect(),
            )
            .unwrap();
            for (w, h) in [(1, 1), (37, 19), (130, 3)] {
                let pos = |i: usize, j: usize| -> [f32; 2] {
                    if (i * 7 + j * 3) % 23 == 4 {
                        [f32::NAN; 2]
                    } else {
                        [
                            (i as f32 * 0.83 - 2.3) * sw as f32 / w as f32,
                            (j as f32 * 1.21 - 1.7) * sh as f32 / h as f32,
                        ]
                    }
                };
                let map: Vec<[f32; 2]> = (0..w * h).map(|k| pos(k % w, k / w)).collect();
                for padding in [Padding::Zero, Padding::Reflect] {
                    let want = remap8(&img8, &map, w, h, padding, Stop::never()).unwrap();
                    let got = remap8_rows(&img8, w, h, padding, Stop::never(), |j, row| {
                        for (i, p) in row.iter_mut().enumerate() {
                            *p = pos(i, j);
                        }
                    })
                    .unwrap();
                    assert_eq!(got.data(), want.data(), "c {c} {w}x{h} {padding:?}");
                }
            }
        }
    }

    #[test]
    fn tiles_beyond_the_source_are_the_constant_they_would_compute() {
        // Zoomed out, rotated, in perspective and shifted off the source, so that many tiles lie
        // beyond an edge and many straddle one; every channel count of the fixed point.
        let mut r = Rng::new(31);
        for c in [1, 3, 4] {
            let img8 = Image8::from_vec(
                45,
                38,
                c,
                (0..45 * 38 * c).map(|_| r.below(256) as u8).collect(),
            )
            .unwrap();
            let src = Source::of8(&img8, Padding::Constant(51.0 / 255.0)).unwrap();
            for k in 0..6 {
                let a = 0.4 * r.uniform() - 0.2;
                let s = 0.15 + 0.3 * r.uniform();
                let h = Matrix3::new(
                    s * a.cos(),
                    -s * a.sin(),
                    40.0 * r.uniform() - 10.0 + 60.0 * k as f64,
                    s * a.sin(),
                    s * a.cos(),
                    30.0 * r.uniform() - 5.0,
                    2e-4 * (r.uniform() - 0.5),
                    1e-3 * (r.uniform() - 0.5),
                    1.0,
                );
                let p = WarpParams::new(300, 70);
                let m = source_map(&h, &p).unwrap();
                let n = 300 * 70 * c;
                let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
                let run = |out: &mut [u8], skip| match c {
                    1 => warp_bilinear8::<1>(&src, &m, &p, out, Stop::never(), skip),
                    3 => warp_bilinear8::<3>(&src, &m, &p, out, Stop::never(), skip),
                    _ => warp_bilinear8::<4>(&src, &m, &p, out, Stop::never(), skip),
                };
                run(&mut a, true).unwrap();
                run(&mut b, false).unwrap();
                assert_eq!(a, b, "c {c} {k}");
                assert!(a.contains(&51), "c {c} {k}: no padding in the output");
            }
        }
    }

    #[test]
    fn bad_matrices_are_refused() {
        let img = smooth(8, 8, 1);
        let p = WarpParams::new(8, 8);
        assert!(warp_perspective(&img, &Matrix3::zeros(), &p, Stop::never()).is_err());
        let mut nan = Matrix3::identity();
        nan[(0, 1)] = f64::NAN;
        assert!(warp_perspective(&img, &nan, &p, Stop::never()).is_err());
        // A matrix sending part of the output to infinity is fine: those pixels are the padding.
        let h = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.2, 0.0, 1.0);
        let out = warp_perspective(&img, &h, &WarpParams::new(30, 8), Stop::never()).unwrap();
        assert!(out.data().iter().all(|v| v.is_finite()));
    }
}

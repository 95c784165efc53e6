//! Pixelwise operations: gray conversion, look-up tables, colour sharpening, brightness /
//! contrast / gamma; and the exact 8-bit detection the order filters use.
//!
//! # 8-bit data
//! Images decoded from 8-bit files hold `k / 255` as `f32`. A buffer is *exactly 8-bit* when
//! every sample `v` satisfies `|255 v - k| <= 1e-4` for an integer `k` in `[0, 255]`
//! ([`to_u8_exact`]); `k / 255` computed in `f32` is within `1.6e-5` of the original, so any
//! 8-bit source passes, while generic float data (noise, filtered results) fails on its first
//! few samples. Kernels whose answer is one of the input values (rank filters, morphology) or
//! that are defined on 8-bit levels (histogram equalisation, LUTs) then run on `u8` and convert
//! back with [`from_u8`] (`k as f32 / 255.0`, the same value the decoder produced).

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::kernels::cpu;
use crate::kernels::fresh::Fresh;
use crate::kernels::image8::{Image8, unit_to_byte};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError};

pub use crate::kernels::image8::{
    U8_TOLERANCE, bytes_to_unit as from_u8, unit_to_bytes_exact as to_u8_exact,
};

/// Weights of the three colour channels in [`grayscale`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum GrayWeights {
    /// `(R + G + B) / 3` (the course's gray, [`Image::to_gray_mean`]).
    #[default]
    Mean,
    /// Rec. 601 luma: `0.299 R + 0.587 G + 0.114 B` (OpenCV `COLOR_RGB2GRAY`).
    Rec601,
    /// Rec. 709 luma: `0.2126 R + 0.7152 G + 0.0722 B`.
    Rec709,
}

impl GrayWeights {
    /// `(w_r, w_g, w_b)`, summing to 1.
    pub fn weights(self) -> [f32; 3] {
        match self {
            GrayWeights::Mean => [1.0 / 3.0; 3],
            GrayWeights::Rec601 => [0.299, 0.587, 0.114],
            GrayWeights::Rec709 => [0.2126, 0.7152, 0.0722],
        }
    }
}

/// One-channel intensity `w_r R + w_g G + w_b B` of an RGB(A) image (channels 0, 1, 2 are R,
/// G, B; alpha ignored). A one-channel image is returned unchanged; two channels are refused.
pub fn grayscale(img: &Image, weights: GrayWeights) -> Result<Image, KernelError> {
    let c = img.channels();
    match c {
        1 => Ok(img.clone()),
        3 | 4 => {
            if weights == GrayWeights::Mean {
                return Ok(img.to_gray_mean());
            }
            let [wr, wg, wb] = weights.weights();
            let data = img
                .data()
                .chunks_exact(c)
                .map(|p| wr * p[0] + wg * p[1] + wb * p[2])
                .collect();
            Image::from_vec(img.width(), img.height(), 1, data)
        }
        _ => Err(KernelError::invalid(
            "image",
            format!("grayscale needs 1, 3 or 4 channels, got {c}"),
        )),
    }
}

/// Pixels per parallel band of the 8-bit pixelwise kernels.
const BAND8: usize = 1 << 16;

/// [`grayscale`] of an 8-bit RGB(A) image, rounded to 8 bits, in integers: `mean` is
/// `(R + G + B + 1) / 3` (exactly the float path rounded: a third is never a half), the lumas
/// `(W_r R + W_g G + W_b B + 2^22) >> 23` with `W = round(2^23 w)` (`W_g` completing the sum to
/// `2^23`, so gray stays gray). The lumas equal the float path rounded to 8 bits except where
/// `255 v` lies within 2e-4 of a half level (the weights' quantisation, below 6.1e-5 levels, and
/// the float path's own rounding decide those): within one level everywhere (tested).
/// Vectorised for the CPU's widest tier and split over both cores. A one-channel image is
/// returned unchanged.
pub fn grayscale8(img: &Image8, weights: GrayWeights) -> Result<Image8, KernelError> {
    grayscale8_with(img, weights, cpu::isa())
}

fn grayscale8_with(
    img: &Image8,
    weights: GrayWeights,
    isa: cpu::Isa,
) -> Result<Image8, KernelError> {
    let c = img.channels();
    if c == 1 {
        return Ok(img.clone());
    }
    if c != 3 && c != 4 {
        return Err(KernelError::invalid(
            "image",
            format!("grayscale needs 1, 3 or 4 channels, got {c}"),
        ));
    }
    let (w, h) = img.dims();
    let mut out = Fresh::new(w * h);
    out.par_chunks_mut(BAND8)
        .zip(img.data().par_chunks(BAND8 * c))
        .for_each(|(o, s)| {
            #[cfg(target_arch = "x86_64")]
            if c == 3 {
                match isa.capped() {
                    // SAFETY: `capped` never exceeds the detected tier, which has the features.
                    cpu::Isa::Avx512 => return unsafe { gray3_avx512(o, s, weights) },
                    // SAFETY: as above.
                    cpu::Isa::Avx2 => return unsafe { gray3_avx2(o, s, weights) },
                    cpu::Isa::Scalar => {}
                }
            }
            isa.run(
                #[inline(always)]
                || gray_run(o, s, c, weights),
            )
        });
    // SAFETY: band `i` of the output (`BAND8` pixels, fewer at the end) and of the input
    // (`BAND8 * c` samples) hold the same pixels, and `gray_run` writes one byte a pixel.
    Image8::from_vec(w, h, 1, unsafe { out.assume_init() })
}

/// The 23-bit fixed-point weights `[W_r, W_g, W_b]` of a luma, summing to `2^23`.
fn fixed_weights(weights: GrayWeights) -> [u32; 3] {
    let [wr, _, wb] = weights
        .weights()
        .map(|w| (f64::from(w) * f64::from(1u32 << 23)).round() as u32);
    [wr, (1 << 23) - wr - wb, wb]
}

/// The gray bytes of `s` (`c` = 3 or 4 channels) into `o` (every byte of `o` when `s` holds
/// `o.len()` pixels).
#[inline(always)]
fn gray_run(o: &mut [MaybeUninit<u8>], s: &[u8], c: usize, weights: GrayWeights) {
    #[inline(always)]
    fn mean(p: &[u8]) -> u8 {
        let s = u16::from(p[0]) + u16::from(p[1]) + u16::from(p[2]);
        ((s + 1) / 3) as u8
    }
    #[inline(always)]
    fn luma(p: &[u8], [wr, wg, wb]: [u32; 3]) -> u8 {
        let v = wr * u32::from(p[0]) + wg * u32::from(p[1]) + wb * u32::from(p[2]) + (1 << 22);
        (v >> 23) as u8
    }
    if weights == GrayWeights::Mean {
        if c == 3 {
            for (d, p) in o.iter_mut().zip(s.chunks_exact(3)) {
                d.write(mean(p));
            }
        } else {
            for (d, p) in o.iter_mut().zip(s.chunks_exact(4)) {
                d.write(mean(p));
            }
        }
        return;
    }
    let w = fixed_weights(weights);
    if c == 3 {
        for (d, p) in o.iter_mut().zip(s.chunks_exact(3)) {
            d.write(luma(p, w));
        }
    } else {
        for (d, p) in o.iter_mut().zip(s.chunks_exact(4)) {
            d.write(luma(p, w));
        }
    }
}

/// The gray values of 32-bit lanes holding one pixel's `R`, `G`, `B` each (as [`gray_run`]):
/// the luma `(W_r R + W_g G + W_b B + 2^22) >> 23` in exact 32-bit products, the mean
/// `(R + G + B + 1) / 3` as `((R + G + B + 1) * 43691) >> 17` (exact for sums below 2^15).
#[cfg(target_arch = "x86_64")]
macro_rules! gray_lanes {
    ($r:expr, $g:expr, $b:expr, $mean:expr, $wr:expr, $wg:expr, $wb:expr,
     $add:ident, $mul:ident, $set1:ident, $srli:ident) => {{
        if $mean {
            let s = $add($add($r, $g), $add($b, $set1(1)));
            $srli::<17>($mul(s, $set1(43691)))
        } else {
            let v = $add(
                $add($mul($r, $wr), $mul($g, $wg)),
                $add($mul($b, $wb), $set1(1 << 22)),
            );
            $srli::<23>(v)
        }
    }};
}

/// [`gray_run`] of RGB bytes with AVX-512 F/BW: 16 pixels a step (a masked 48-byte load, a
/// dword permute giving each 128-bit lane its 4 pixels' 12 bytes, byte shuffles to `R`, `G`,
/// `B` lanes, [`gray_lanes!`], a narrowing store), the tail by [`gray_run`]. The same bytes.
///
/// # Safety
/// The CPU must have the [`cpu::Isa::Avx512`] features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn gray3_avx512(o: &mut [MaybeUninit<u8>], s: &[u8], weights: GrayWeights) {
    use std::arch::x86_64::*;
    let n = o.len().min(s.len() / 3);
    let mean = weights == GrayWeights::Mean;
    let [wr, wg, wb] = fixed_weights(weights).map(|v| _mm512_set1_epi32(v as i32));
    let perm = _mm512_setr_epi32(0, 1, 2, 0, 3, 4, 5, 0, 6, 7, 8, 0, 9, 10, 11, 0);
    let z = -1i8;
    let pick = |k: i8| {
        _mm512_broadcast_i32x4(_mm_setr_epi8(
            k,
            z,
            z,
            z,
            k + 3,
            z,
            z,
            z,
            k + 6,
            z,
            z,
            z,
            k + 9,
            z,
            z,
            z,
        ))
    };
    let (pr, pg, pb) = (pick(0), pick(1), pick(2));
    let mut i = 0;
    // SAFETY: the masked load reads bytes `3 i .. 3 i + 48` of `s` (pixels `i .. i + 16 <= n`),
    // the store writes bytes `i .. i + 16` of `o`.
    unsafe {
        while i + 16 <= n {
            let px = _mm512_maskz_loadu_epi8(0xffff_ffff_ffff, s.as_ptr().add(3 * i).cast());
            let px = _mm512_permutexvar_epi32(perm, px);
            let (r, g, b) = (
                _mm512_shuffle_epi8(px, pr),
                _mm512_shuffle_epi8(px, pg),
                _mm512_shuffle_epi8(px, pb),
            );
            let v = gray_lanes!(
                r,
                g,
                b,
                mean,
                wr,
                wg,
                wb,
                _mm512_add_epi32,
                _mm512_mullo_epi32,
                _mm512_set1_epi32,
                _mm512_srli_epi32
            );
            _mm_storeu_si128(o.as_mut_ptr().add(i).cast(), _mm512_cvtepi32_epi8(v));
            i += 16;
        }
    }
    gray_run(&mut o[i..n], &s[3 * i..3 * n], 3, weights);
}

/// [`gray3_avx512`] with AVX2: 32 pixels a step, as four quarters of 8 pixels (each quarter
/// two unaligned 16-byte loads, of pixels 0-3 and 4-7, into the two 128-bit lanes, byte
/// shuffles to `R`, `G`, `B` dwords, [`gray_lanes!`]), the four quarters packed to bytes
/// (two `packus` and a dword permute back to pixel order) and stored as one 32-byte vector;
/// then 8 pixels a step the same way while the 16-byte loads stay inside `s`, the tail by
/// [`gray_run`]. The same bytes (the same integer lanes; every value is at most 255, so the
/// saturating packs are exact).
///
/// # Safety
/// The CPU must have the [`cpu::Isa::Avx2`] features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn gray3_avx2(o: &mut [MaybeUninit<u8>], s: &[u8], weights: GrayWeights) {
    use std::arch::x86_64::*;
    let n = o.len().min(s.len() / 3);
    let mean = weights == GrayWeights::Mean;
    let [wr, wg, wb] = fixed_weights(weights).map(|v| _mm256_set1_epi32(v as i32));
    let z = -1i8;
    let pick = |k: i8| {
        _mm256_broadcastsi128_si256(_mm_setr_epi8(
            k,
            z,
            z,
            z,
            k + 3,
            z,
            z,
            z,
            k + 6,
            z,
            z,
            z,
            k + 9,
            z,
            z,
            z,
        ))
    };
    let (pr, pg, pb) = (pick(0), pick(1), pick(2));
    let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
    // The gray dwords of pixels `j .. j + 8` (lane 0: `j .. j + 4`, lane 1: `j + 4 .. j + 8`).
    // Called only where bytes `3 j .. 3 j + 28` are inside `s`.
    let eight = |j: usize| {
        debug_assert!(3 * j + 28 <= s.len());
        // SAFETY: the two 16-byte loads read bytes `3 j .. 3 j + 28`, inside `s` (above).
        let px = unsafe {
            let p = s.as_ptr().add(3 * j);
            _mm256_loadu2_m128i(p.add(12).cast(), p.cast())
        };
        let (r, g, b) = (
            _mm256_shuffle_epi8(px, pr),
            _mm256_shuffle_epi8(px, pg),
            _mm256_shuffle_epi8(px, pb),
        );
        gray_lanes!(
            r,
            g,
            b,
            mean,
            wr,
            wg,
            wb,
            _mm256_add_epi32,
            _mm256_mullo_epi32,
            _mm256_set1_epi32,
            _mm256_srli_epi32
        )
    };
    let mut i = 0;
    // SAFETY: the loads read bytes `3 i .. 3 i + 100 <= s.len()` (the last quarter's second
    // load is bytes `3 i + 84 .. 3 i + 100`), the store writes bytes `i .. i + 32 <= n` of `o`.
    unsafe {
        while i + 32 <= n && 3 * i + 100 <= s.len() {
            let (v0, v1, v2, v3) = (eight(i), eight(i + 8), eight(i + 16), eight(i + 24));
            // Lane 0: pixels 0-3, 8-11, 16-19, 24-27; lane 1: 4-7, 12-15, 20-23, 28-31.
            let p = _mm256_packus_epi16(_mm256_packus_epi32(v0, v1), _mm256_packus_epi32(v2, v3));
            let p = _mm256_permutevar8x32_epi32(p, order);
            _mm256_storeu_si256(o.as_mut_ptr().add(i).cast(), p);
            i += 32;
        }
    }
    // SAFETY: the loads read bytes `3 i .. 3 i + 28 <= s.len()`, the store writes bytes
    // `i .. i + 8 <= n` of `o`.
    unsafe {
        while i + 8 <= n && 3 * i + 28 <= s.len() {
            let v = eight(i);
            let p = _mm256_packus_epi16(_mm256_packus_epi32(v, v), _mm256_setzero_si256());
            let p = _mm256_permutevar8x32_epi32(p, order);
            _mm_storel_epi64(o.as_mut_ptr().add(i).cast(), _mm256_castsi256_si128(p));
            i += 8;
        }
    }
    gray_run(&mut o[i..n], &s[3 * i..3 * n], 3, weights);
}

/// [`lut`] in per-channel mode on an 8-bit image, rounded to 8 bits: every byte through the
/// 256-entry table `unit_to_byte(curve.eval(k / 255))`, so the bytes equal what the float
/// path's 8-bit PNG holds. `None` for the intensity mode of a colour image (no 8-bit path).
pub fn lut8(img: &Image8, curve: &Curve, mode: LutMode) -> Option<Result<Image8, KernelError>> {
    if mode == LutMode::Intensity && img.channels() >= 3 {
        return None;
    }
    if let Err(e) = curve.validate() {
        return Some(Err(e));
    }
    let table: [u8; 256] = std::array::from_fn(|k| unit_to_byte(curve.eval(k as f32 / 255.0)));
    let mut out = Fresh::new(img.data().len());
    out.par_chunks_mut(BAND8 * 4)
        .zip(img.data().par_chunks(BAND8 * 4))
        .for_each(|(o, s)| lut_bytes(&table, s, o));
    let (w, h) = img.dims();
    // SAFETY: the output's bands have the input's lengths and `lut_bytes` writes all of each.
    let out = unsafe { out.assume_init() };
    Some(Image8::from_vec(w, h, img.channels(), out))
}

/// `dst[i] = table[src[i]]` for `i < min(src.len(), dst.len())` (all of `dst` when the lengths
/// are equal): 64 bytes an instruction pair with AVX-512 VBMI (two 128-byte halves of the table
/// by `vpermi2b`, chosen by the index's top bit), else byte by byte; the same bytes either way.
pub(crate) fn lut_bytes(table: &[u8; 256], src: &[u8], dst: &mut [MaybeUninit<u8>]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512vbmi") && cpu::isa() >= cpu::Isa::Avx512 {
        // SAFETY: the features were detected just above.
        unsafe { lut_bytes_vbmi(table, src, dst) };
        return;
    }
    lut_bytes_scalar(table, src, dst);
}

fn lut_bytes_scalar(table: &[u8; 256], src: &[u8], dst: &mut [MaybeUninit<u8>]) {
    for (d, &k) in dst.iter_mut().zip(src) {
        d.write(table[usize::from(k)]);
    }
}

/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
unsafe fn lut_bytes_vbmi(table: &[u8; 256], src: &[u8], dst: &mut [MaybeUninit<u8>]) {
    use std::arch::x86_64::*;
    let n = src.len().min(dst.len());
    // SAFETY: every load and store below covers bytes inside `table`, `src[..n]`, `dst[..n]`.
    unsafe {
        let t = table.as_ptr().cast::<__m512i>();
        let (t0, t1, t2, t3) = (
            _mm512_loadu_si512(t.cast()),
            _mm512_loadu_si512(t.add(1).cast()),
            _mm512_loadu_si512(t.add(2).cast()),
            _mm512_loadu_si512(t.add(3).cast()),
        );
        let mut i = 0;
        while i + 64 <= n {
            let k = _mm512_loadu_si512(src.as_ptr().add(i).cast());
            // Indices' low 7 bits pick within a half; bit 7 picks the half.
            let lo = _mm512_permutex2var_epi8(t0, k, t1);
            let hi = _mm512_permutex2var_epi8(t2, k, t3);
            let r = _mm512_mask_blend_epi8(_mm512_movepi8_mask(k), lo, hi);
            _mm512_storeu_si512(dst.as_mut_ptr().add(i).cast(), r);
            i += 64;
        }
        lut_bytes_scalar(table, &src[i..n], &mut dst[i..n]);
    }
}

/// A tone curve for [`lut`].
#[derive(Clone, Debug, PartialEq)]
pub enum Curve {
    /// 256 output values indexed by the 8-bit level `round(255 v)` (inputs clamped to
    /// `[0, 1]` first); outputs are in the image's units (so an identity table is `k / 255`).
    Table(Vec<f32>),
    /// Piecewise-linear through control points `(x, y)` with strictly increasing `x`;
    /// constant beyond the first and last point.
    Points(Vec<(f32, f32)>),
}

/// Which samples a [`lut`] maps.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum LutMode {
    /// Every channel independently through the same curve.
    #[default]
    PerChannel,
    /// The intensity `I = mean(R, G, B)` goes through the curve and every colour channel is
    /// scaled by `f(I) / I` (hue kept); for gray images the same as `PerChannel`.
    Intensity,
}

impl Curve {
    fn validate(&self) -> Result<(), KernelError> {
        match self {
            Curve::Table(t) => {
                if t.len() != TABLE_LEN {
                    return Err(KernelError::invalid(
                        "table",
                        format!("must hold 256 entries, got {}", t.len()),
                    ));
                }
                if t.iter().any(|v| !v.is_finite()) {
                    return Err(KernelError::invalid("table", "entries must be finite"));
                }
            }
            Curve::Points(p) => {
                if p.is_empty() || p.len() > MAX_POINTS {
                    return Err(KernelError::invalid(
                        "points",
                        format!("must hold 1 to {MAX_POINTS} points, got {}", p.len()),
                    ));
                }
                if p.iter().any(|(x, y)| !x.is_finite() || !y.is_finite()) {
                    return Err(KernelError::invalid("points", "must be finite"));
                }
                if p.windows(2).any(|w| w[1].0 <= w[0].0) {
                    return Err(KernelError::invalid(
                        "points",
                        "x must be strictly increasing",
                    ));
                }
            }
        }
        Ok(())
    }

    /// The curve at `v` (NaN stays NaN).
    pub fn eval(&self, v: f32) -> f32 {
        if v.is_nan() {
            return v;
        }
        match self {
            Curve::Table(t) => t[(v.clamp(0.0, 1.0) * 255.0).round() as usize],
            Curve::Points(p) => {
                let (x0, y0) = p[0];
                if v <= x0 {
                    return y0;
                }
                let k = p.partition_point(|&(x, _)| x < v);
                if k >= p.len() {
                    return p[p.len() - 1].1;
                }
                let (xa, ya) = p[k - 1];
                let (xb, yb) = p[k];
                ya + (yb - ya) * (v - xa) / (xb - xa)
            }
        }
    }
}

/// Applies a tone curve (see [`Curve`], [`LutMode`]). Exactly-8-bit inputs in per-channel
/// mode go through a 256-entry table built from the curve (the same values, one look-up each).
pub fn lut(img: &Image, curve: &Curve, mode: LutMode) -> Result<Image, KernelError> {
    curve.validate()?;
    let c = img.channels();
    if mode == LutMode::Intensity && c >= 3 {
        let mut out = img.clone();
        for p in out.data_mut().chunks_exact_mut(c) {
            let i = (p[0] + p[1] + p[2]) / 3.0;
            let f = curve.eval(i);
            if i > 0.0 {
                let s = f / i;
                for v in &mut p[..3] {
                    *v *= s;
                }
            } else {
                for v in &mut p[..3] {
                    *v = f;
                }
            }
        }
        return Ok(out);
    }
    if let Some(levels) = to_u8_exact(img.data()) {
        let table: Vec<f32> = (0..256).map(|k| curve.eval(k as f32 / 255.0)).collect();
        let data = levels.iter().map(|&k| table[k as usize]).collect();
        return Image::from_vec(img.width(), img.height(), c, data);
    }
    let mut out = img.clone();
    out.data_mut()
        .par_chunks_mut(1 << 14)
        .for_each(|ch| ch.iter_mut().for_each(|v| *v = curve.eval(*v)));
    Ok(out)
}

/// Accepted colour-sharpen `amount`.
pub const SHARPEN_AMOUNT: Range = Range::closed(-10.0, 10.0);
/// Accepted tone `gamma`.
pub const GAMMA: Range = Range::closed(0.01, 100.0);
/// Accepted tone `contrast` (negative inverts about mid-gray).
pub const CONTRAST: Range = Range::closed(-100.0, 100.0);
/// Accepted tone `brightness`.
pub const BRIGHTNESS: Range = Range::closed(-10.0, 10.0);
/// Entries of a LUT table (one per 8-bit level).
pub const TABLE_LEN: usize = 256;
/// Most control points of a LUT curve.
pub const MAX_POINTS: usize = 4096;

/// `I + amount (I - gray)` per colour channel, `gray` the mean of R, G, B: pushes colours away
/// from (amount > 0) or towards (amount < 0, -1 gives gray) their gray. No clamping.
/// Alpha and one-channel images are left unchanged.
pub fn color_sharpen(img: &Image, amount: f32) -> Result<Image, KernelError> {
    SHARPEN_AMOUNT.check("amount", amount)?;
    let c = img.channels();
    let mut out = img.clone();
    if c < 3 {
        return Ok(out);
    }
    for p in out.data_mut().chunks_exact_mut(c) {
        let g = (p[0] + p[1] + p[2]) / 3.0;
        for v in &mut p[..3] {
            *v += amount * (*v - g);
        }
    }
    Ok(out)
}

/// Brightness / contrast / gamma.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToneParams {
    /// Added after the contrast stretch.
    pub brightness: f32,
    /// Multiplies the distance from mid-gray 0.5.
    pub contrast: f32,
    /// Exponent applied first, to the clamped-to-`[0, 1]` value.
    pub gamma: f32,
}

impl Default for ToneParams {
    fn default() -> Self {
        Self {
            brightness: 0.0,
            contrast: 1.0,
            gamma: 1.0,
        }
    }
}

/// `out = contrast (clamp(v, 0, 1)^gamma - 0.5) + 0.5 + brightness` per sample (every channel;
/// the output is not clamped).
pub fn tone(img: &Image, params: &ToneParams) -> Result<Image, KernelError> {
    GAMMA.check("gamma", params.gamma)?;
    CONTRAST.check("contrast", params.contrast)?;
    BRIGHTNESS.check("brightness", params.brightness)?;
    let ToneParams {
        brightness: b,
        contrast: k,
        gamma: g,
    } = *params;
    let f = move |v: f32| {
        let x = v.clamp(0.0, 1.0);
        let x = if g == 1.0 { x } else { x.powf(g) };
        k * (x - 0.5) + 0.5 + b
    };
    if let Some(levels) = to_u8_exact(img.data()) {
        let table: Vec<f32> = (0..256).map(|k| f(k as f32 / 255.0)).collect();
        let data = levels.iter().map(|&k| table[k as usize]).collect();
        return Image::from_vec(img.width(), img.height(), img.channels(), data);
    }
    let mut out = img.clone();
    out.data_mut()
        .par_chunks_mut(1 << 14)
        .for_each(|ch| ch.iter_mut().for_each(|v| *v = f(*v)));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn u8_detection_round_trips() {
        let levels: Vec<u8> = (0..=255).collect();
        let f = from_u8(&levels);
        assert_eq!(to_u8_exact(&f).unwrap(), levels);
        assert!(to_u8_exact(&[0.5]).is_none());
        assert!(to_u8_exact(&[-1.0 / 255.0]).is_none());
        assert!(to_u8_exact(&[256.0 / 255.0]).is_none());
        assert!(to_u8_exact(&[f32::NAN]).is_none());
    }

    fn bytes(w: usize, h: usize, c: usize, seed: u32) -> Image8 {
        let mut x = seed;
        let data = (0..w * h * c)
            .map(|_| {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (x >> 24) as u8
            })
            .collect();
        Image8::from_vec(w, h, c, data).unwrap()
    }

    #[test]
    fn lut_bytes_vector_path_is_the_table() {
        let table: [u8; 256] = std::array::from_fn(|k| (k as u8).wrapping_mul(37) ^ 0x5a);
        let src: Vec<u8> = (0..1000u32).map(|i| (i * 7919 % 256) as u8).collect();
        for n in [0, 1, 63, 64, 65, 200, 1000] {
            let mut got = Fresh::new(n);
            lut_bytes(&table, &src[..n], got.slots());
            // SAFETY: `lut_bytes` wrote all `n` bytes (`src[..n]` has `n`).
            let got = unsafe { got.assume_init() };
            let want: Vec<u8> = src[..n].iter().map(|&k| table[usize::from(k)]).collect();
            assert_eq!(got, want, "{n}");
        }
    }

    #[test]
    fn grayscale8_is_the_float_path_rounded_but_at_halves_on_every_isa() {
        for (w, h) in [(1, 1), (37, 23), (300, 251)] {
            for c in [1, 3, 4] {
                let img = bytes(w, h, c, (w * 31 + c) as u32);
                for weights in [GrayWeights::Mean, GrayWeights::Rec601, GrayWeights::Rec709] {
                    let want =
                        Image8::from_f32_rounded(&grayscale(&img.to_f32(), weights).unwrap());
                    let float = grayscale(&img.to_f32(), weights).unwrap();
                    for isa in cpu::available() {
                        let got = grayscale8_with(&img, weights, isa).unwrap();
                        assert_eq!(got.dims(), want.dims());
                        for ((&g, &r), &v) in got.data().iter().zip(want.data()).zip(float.data()) {
                            if g != r {
                                // Only the lumas, only at a half level.
                                let t = v * 255.0;
                                assert!(
                                    weights != GrayWeights::Mean
                                        && g.abs_diff(r) == 1
                                        && (t - t.floor() - 0.5).abs() < 2e-4,
                                    "{w}x{h}x{c} {weights:?} {isa:?}: {g} vs {v}"
                                );
                            }
                        }
                    }
                }
            }
        }
        // Every level of every channel at once: all 2^24 colours would be slow; the diagonal
        // and its neighbours cover the rounding ties of each weight.
        let data: Vec<u8> = (0..=255u8)
            .flat_map(|k| [k, k, k, k, k.wrapping_add(1), k, k, k, k.wrapping_add(1)])
            .collect();
        let img = Image8::from_vec(256 * 3, 1, 3, data).unwrap();
        for weights in [GrayWeights::Mean, GrayWeights::Rec601, GrayWeights::Rec709] {
            let want = Image8::from_f32_rounded(&grayscale(&img.to_f32(), weights).unwrap());
            assert_eq!(grayscale8(&img, weights).unwrap(), want);
        }
        assert!(grayscale8(&Image8::filled(2, 2, 2, 0), GrayWeights::Mean).is_err());
    }

    #[test]
    fn grayscale8_vector_paths_equal_the_scalar_on_every_colour() {
        // All 2^24 colours, in rows of 4096 pixels plus odd lengths for the vector tails.
        let all: Vec<u8> = (0..1u32 << 24)
            .flat_map(|v| [(v >> 16) as u8, (v >> 8) as u8, v as u8])
            .collect();
        let img = Image8::from_vec(4096, 4096, 3, all).unwrap();
        for weights in [GrayWeights::Mean, GrayWeights::Rec601, GrayWeights::Rec709] {
            let want = grayscale8_with(&img, weights, cpu::Isa::Scalar).unwrap();
            for isa in cpu::available() {
                assert_eq!(
                    grayscale8_with(&img, weights, isa).unwrap(),
                    want,
                    "{isa:?}"
                );
            }
            for (w, h) in [(1, 1), (7, 3), (15, 2), (17, 5), (33, 9), (40, 1), (71, 1)] {
                let small =
                    Image8::from_vec(w, h, 3, img.data()[5000..5000 + 3 * w * h].to_vec()).unwrap();
                let want = grayscale8_with(&small, weights, cpu::Isa::Scalar).unwrap();
                for isa in cpu::available() {
                    let got = grayscale8_with(&small, weights, isa).unwrap();
                    assert_eq!(got, want, "{w}x{h} {weights:?} {isa:?}");
                }
            }
        }
    }

    #[test]
    fn lut8_equals_the_float_path_rounded() {
        let table: Vec<f32> = (0..256).map(|k| ((k as f32) / 255.0).powf(0.45)).collect();
        let curves = [
            Curve::Table(table),
            Curve::Points(vec![(0.0, 0.1), (0.3, 0.8), (1.0, 0.9)]),
            Curve::Points(vec![(0.5, 2.0)]),
        ];
        for (w, h, c) in [(1, 1, 1), (33, 17, 3), (64, 5, 4), (257, 259, 1)] {
            let img = bytes(w, h, c, 7);
            for curve in &curves {
                for mode in [LutMode::PerChannel, LutMode::Intensity] {
                    let got = lut8(&img, curve, mode);
                    if mode == LutMode::Intensity && c >= 3 {
                        assert!(got.is_none());
                        continue;
                    }
                    let want = Image8::from_f32_rounded(&lut(&img.to_f32(), curve, mode).unwrap());
                    assert_eq!(got.unwrap().unwrap(), want, "{w}x{h}x{c} {mode:?}");
                }
            }
        }
        let bad = Curve::Table(vec![0.0; 3]);
        assert!(
            lut8(&bytes(2, 2, 1, 1), &bad, LutMode::PerChannel)
                .unwrap()
                .is_err()
        );
    }

    #[test]
    fn gray_weights() {
        let img = Image::from_vec(1, 1, 3, vec![1.0, 0.0, 0.0]).unwrap();
        assert!((grayscale(&img, GrayWeights::Rec601).unwrap().get(0, 0, 0) - 0.299).abs() < 1e-6);
        assert!((grayscale(&img, GrayWeights::Rec709).unwrap().get(0, 0, 0) - 0.2126).abs() < 1e-6);
        assert!(
            (grayscale(&img, GrayWeights::Mean).unwrap().get(0, 0, 0) - 1.0 / 3.0).abs() < 1e-6
        );
        assert!(grayscale(&Image::zeros(1, 1, 2), GrayWeights::Mean).is_err());
    }

    #[test]
    fn lut_points_and_table_agree() {
        let img = Image::from_fn(16, 16, 3, |x, y, c| {
            ((x * 16 + y + c * 7) % 256) as f32 / 255.0
        });
        let pts = Curve::Points(vec![(0.0, 0.0), (0.5, 0.8), (1.0, 1.0)]);
        let table = Curve::Table((0..256).map(|k| pts.eval(k as f32 / 255.0)).collect());
        let a = lut(&img, &pts, LutMode::PerChannel).unwrap();
        let b = lut(&img, &table, LutMode::PerChannel).unwrap();
        assert_eq!(a, b);
        assert!((pts.eval(0.25) - 0.4).abs() < 1e-6);
        assert_eq!(pts.eval(-1.0), 0.0);
        assert_eq!(pts.eval(2.0), 1.0);
        // The float path (not 8-bit) evaluates the same curve.
        let g = Image::from_fn(4, 1, 1, |x, _, _| 0.1 + 0.2 * x as f32);
        let o = lut(&g, &pts, LutMode::PerChannel).unwrap();
        assert!((o.get(1, 0, 0) - 0.48).abs() < 1e-6);
        assert!(lut(&g, &Curve::Table(vec![0.0; 3]), LutMode::PerChannel).is_err());
        assert!(
            lut(
                &g,
                &Curve::Points(vec![(0.5, 0.0), (0.5, 1.0)]),
                LutMode::PerChannel
            )
            .is_err()
        );
    }

    #[test]
    fn intensity_lut_keeps_ratios() {
        let img = Image::from_vec(1, 1, 3, vec![0.2, 0.4, 0.6]).unwrap();
        let o = lut(
            &img,
            &Curve::Points(vec![(0.0, 0.0), (1.0, 0.5)]),
            LutMode::Intensity,
        )
        .unwrap();
        assert!((o.get(0, 0, 0) - 0.1).abs() < 1e-6);
        assert!((o.get(0, 0, 2) - 0.3).abs() < 1e-6);
    }

    #[test]
    fn sharpen_and_tone() {
        let img = Image::from_vec(1, 1, 3, vec![0.2, 0.4, 0.6]).unwrap();
        let s = color_sharpen(&img, 1.0).unwrap();
        assert!((s.get(0, 0, 0) - 0.0).abs() < 1e-6 && (s.get(0, 0, 2) - 0.8).abs() < 1e-6);
        let g = color_sharpen(&img, -1.0).unwrap();
        assert!((g.get(0, 0, 0) - 0.4).abs() < 1e-6);
        let t = tone(
            &Image::from_vec(2, 1, 1, vec![0.25, 0.3]).unwrap(),
            &ToneParams {
                brightness: 0.1,
                contrast: 2.0,
                gamma: 2.0,
            },
        )
        .unwrap();
        assert!((t.get(0, 0, 0) - (2.0 * (0.0625 - 0.5) + 0.6)).abs() < 1e-6);
        assert!((t.get(1, 0, 0) - (2.0 * (0.09 - 0.5) + 0.6)).abs() < 1e-5);
        assert!(
            tone(
                &img,
                &ToneParams {
                    gamma: 0.0,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}

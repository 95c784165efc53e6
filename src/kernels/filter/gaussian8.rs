//! Gaussian blur of 8-bit images in 16-bit fixed point.
//!
//! The kernel is OpenCV's for 8-bit images: `ksize = round(6 sigma + 1) | 1` taps (radius about
//! `3 sigma`, [`gaussian_radius8`]) of the sampled, normalised Gaussian, which
//! `cv2.GaussianBlur(img_u8, (0, 0), sigma)` uses too. The float path
//! ([`super::gaussian::gaussian_blur_xy`], radius about `4 sigma`) differs from it by the
//! truncated tail, below one 8-bit level.
//!
//! # Arithmetic
//! Taps are quantised to 16-bit fractions `K_j ≈ 65536 g_j` with `K_0 + 2 sum_j K_j = 65536`
//! exactly. Intermediate samples are 9.7 fixed point (a byte `b` is `128 b`). Each pass folds the
//! symmetric taps, `acc = mulhi(128 c, K_0) + sum_j mulhi(128 (a_j + b_j), K_j)` vertically on
//! bytes and `mulhi(c, K_0) + sum_j mulhi(a_j + b_j, K_j)` horizontally on the 9.7 row, where
//! `mulhi(u, v) = floor(u v / 65536)`; no sum can exceed 16 bits. Every product drops less than
//! one unit (1/128 of a level), on average half; the output is
//! `min(255, (acc + 64 + (n_v + n_h) / 2) >> 7)` with `n_v`, `n_h` the products per pass, so
//! it lies within `0.5 + (n_v + n_h) / 256` levels of the exact filter (0.58 for sigma 3), and a
//! constant image stays constant while `n_v + n_h <= 126` ([`MAX_SIGMA8`]).
//!
//! # Layout
//! Each output row is computed from `2 r_y + 1` source rows (vertical pass into a padded 9.7
//! row, whose `r_x` border pixels follow `padding`), then the horizontal pass writes the bytes:
//! the image is read once and written once, the intermediates stay in cache. Rows are split
//! across threads; AVX2 / AVX-512 versions of the same code are chosen at run time
//! ([`crate::kernels::cpu`]; the arithmetic is integer, so every tier gives identical bytes).

use rayon::prelude::*;

use super::gaussian::{check_sigma, gaussian_kernel_1d};
use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu::{self, Isa};
use crate::kernels::fresh::Fresh;
use crate::kernels::{Image8, KernelError, Stop};
use std::mem::MaybeUninit;

/// Fractional bits of the intermediate samples.
const FRAC: u32 = 7;

/// Largest `sigma` of the 8-bit path: radius `round(6 sigma + 1) | 1` stays within the 63
/// products a pass the rounding bound allows (see the module doc). Larger blurs go through the
/// float path.
pub const MAX_SIGMA8: f32 = 20.0;

/// Radius of OpenCV's 8-bit Gaussian: `(round_half_even(6 sigma + 1) | 1 - 1) / 2`.
pub fn gaussian_radius8(sigma: f32) -> usize {
    if sigma.is_nan() || sigma <= 0.0 {
        return 0;
    }
    let ksize = (f64::from(sigma) * 6.0 + 1.0).round_ties_even().min(1.0e9) as usize | 1;
    (ksize - 1) / 2
}

/// Half of a symmetric kernel in 0.16 fixed point: `half[0]` the centre tap, `half[j]` the taps
/// at `±j`; `half[0] + 2 sum_j half[j] = 65536`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FixedKernel {
    half: Vec<u16>,
}

impl FixedKernel {
    /// Quantises a symmetric, non-negative kernel summing to 1 (length `2r + 1`, `r <= 62`,
    /// centre tap below 1). Field `kernel` in errors.
    pub fn from_symmetric(taps: &[f32]) -> Result<Self, KernelError> {
        let n = taps.len();
        if n.is_multiple_of(2) || n > 125 {
            return Err(KernelError::invalid(
                "kernel",
                format!("needs an odd length of at most 125 taps, got {n}"),
            ));
        }
        let r = n / 2;
        let sym = (0..=r).all(|j| (taps[r - j] - taps[r + j]).abs() <= 1e-6 && taps[r + j] >= 0.0);
        let sum: f64 = taps.iter().map(|&t| f64::from(t)).sum();
        if !sym || (sum - 1.0).abs() > 1e-4 {
            return Err(KernelError::invalid(
                "kernel",
                "must be symmetric, non-negative and sum to 1",
            ));
        }
        let mut half: Vec<u16> = (0..=r)
            .map(|j| {
                let v = (f64::from(taps[r + j]) / sum * 65536.0).round();
                v.clamp(0.0, 65535.0) as u16
            })
            .collect();
        let sides: u32 = half[1..].iter().map(|&k| 2 * u32::from(k)).sum();
        let centre = 65536u32.checked_sub(sides).filter(|&c| c < 65536);
        match centre {
            Some(c) if n > 1 => half[0] = c as u16,
            _ => {
                return Err(KernelError::invalid(
                    "kernel",
                    "the centre tap must lie in (0, 1): a single tap is the identity",
                ));
            }
        }
        Ok(Self { half })
    }

    /// The quantised Gaussian of OpenCV's 8-bit rule, or `None` for the identity (radius 0, or
    /// side taps that all quantise to 0, as for `sigma = 0.1`).
    pub fn gaussian(sigma: f32) -> Option<Self> {
        // A sampled Gaussian is symmetric, non-negative and normalised: the only refusal left
        // is the identity.
        Self::from_symmetric(&gaussian_kernel_1d(sigma, gaussian_radius8(sigma))).ok()
    }

    /// Radius `r`.
    pub fn radius(&self) -> usize {
        self.half.len() - 1
    }

    /// The taps `K_0, K_1, ..., K_r` (units of 1/65536).
    pub fn half(&self) -> &[u16] {
        &self.half
    }
}

/// `floor(a b / 65536)`: one `pmulhuw` once vectorised.
#[inline(always)]
fn mulhi(a: u16, b: u16) -> u16 {
    ((u32::from(a) * u32::from(b)) >> 16) as u16
}

/// Samples per block of the passes (a few vector registers of accumulators).
const BLOCK: usize = 64;

/// Vertical pass over samples `x0..x0 + N` of the rows `rows` (`2r + 1` of them, centre in the
/// middle), 9.7 fixed point into `out[..N]`.
#[inline(always)]
fn vertical_block<const N: usize>(rows: &[&[u8]], k: &[u16], x0: usize, out: &mut [u16]) {
    let r = k.len() - 1;
    let mut acc = [0u16; N];
    let c = &rows[r][x0..x0 + N];
    for i in 0..N {
        acc[i] = mulhi(u16::from(c[i]) << FRAC, k[0]);
    }
    for j in 1..=r {
        let a = &rows[r - j][x0..x0 + N];
        let b = &rows[r + j][x0..x0 + N];
        let kj = k[j];
        for i in 0..N {
            let s = (u16::from(a[i]) + u16::from(b[i])) << FRAC;
            acc[i] = acc[i].wrapping_add(mulhi(s, kj));
        }
    }
    out[..N].copy_from_slice(&acc);
}

/// Horizontal pass writing bytes `x0..x0 + N` of `out` from the padded 9.7 row `buf` (sample
/// `x` of the image at `buf[x + r c]`), `c` interleaved channels.
#[inline(always)]
fn horizontal_block<const N: usize>(
    buf: &[u16],
    c: usize,
    k: &[u16],
    bias: u16,
    x0: usize,
    out: &mut [u8],
) {
    let r = k.len() - 1;
    let mut acc = [0u16; N];
    let ctr = &buf[x0 + r * c..x0 + r * c + N];
    for i in 0..N {
        acc[i] = mulhi(ctr[i], k[0]);
    }
    for j in 1..=r {
        let a = &buf[x0 + (r - j) * c..x0 + (r - j) * c + N];
        let b = &buf[x0 + (r + j) * c..x0 + (r + j) * c + N];
        let kj = k[j];
        for i in 0..N {
            acc[i] = acc[i].wrapping_add(mulhi(a[i] + b[i], kj));
        }
    }
    let o = &mut out[x0..x0 + N];
    for i in 0..N {
        o[i] = ((acc[i] + bias) >> FRAC).min(255) as u8;
    }
}

/// [`vertical_block`] over samples `0..` in steps of 32 with AVX-512 BW (`vpmulhuw` on 16-bit
/// lanes; the same integer arithmetic, so the same samples); returns the samples done, a
/// multiple of 32 at most `n`.
///
/// # Safety
/// The CPU must have the [`Isa::Avx512`] features; every row of `rows` (`2 r + 1` of them) and
/// `out` must hold at least `n` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn vertical_avx512(rows: &[&[u8]], k: &[u16], n: usize, out: &mut [u16]) -> usize {
    use std::arch::x86_64::*;
    let r = k.len() - 1;
    debug_assert!(rows.len() == 2 * r + 1 && rows.iter().all(|s| s.len() >= n) && out.len() >= n);
    let full = n / 32 * 32;
    let mut x0 = 0;
    // SAFETY: every load reads 32 bytes of a row at `x0 + 32 <= n`, every store 32 samples of
    // `out` below `n`.
    unsafe {
        while x0 < full {
            let c = _mm512_cvtepu8_epi16(_mm256_loadu_si256(rows[r].as_ptr().add(x0).cast()));
            let k0 = _mm512_set1_epi16(k[0] as i16);
            let mut acc = _mm512_mulhi_epu16(_mm512_slli_epi16::<FRAC>(c), k0);
            for j in 1..=r {
                let a =
                    _mm512_cvtepu8_epi16(_mm256_loadu_si256(rows[r - j].as_ptr().add(x0).cast()));
                let b =
                    _mm512_cvtepu8_epi16(_mm256_loadu_si256(rows[r + j].as_ptr().add(x0).cast()));
                let sum = _mm512_slli_epi16::<FRAC>(_mm512_add_epi16(a, b));
                let kj = _mm512_set1_epi16(k[j] as i16);
                acc = _mm512_add_epi16(acc, _mm512_mulhi_epu16(sum, kj));
            }
            _mm512_storeu_si512(out.as_mut_ptr().add(x0).cast(), acc);
            x0 += 32;
        }
    }
    full
}

/// [`horizontal_block`] over bytes `0..` in steps of 32 with AVX-512 BW (the same integer
/// arithmetic; `vpmovuswb` saturates as `min(255)`); returns the bytes done, a multiple of 32
/// at most `n`.
///
/// # Safety
/// The CPU must have the [`Isa::Avx512`] features; `buf` must hold `n + 2 r c` samples and
/// `out` at least `n` bytes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn horizontal_avx512(
    buf: &[u16],
    c: usize,
    k: &[u16],
    bias: u16,
    n: usize,
    out: &mut [u8],
) -> usize {
    use std::arch::x86_64::*;
    let r = k.len() - 1;
    debug_assert!(buf.len() >= n + 2 * r * c && out.len() >= n);
    let full = n / 32 * 32;
    let mut x0 = 0;
    let p = buf.as_ptr();
    // SAFETY: every load reads 32 samples of `buf` ending at most at `x0 + 32 + 2 r c <= n + 2 r
    // c`, every store 32 bytes of `out` below `n`.
    unsafe {
        let bias = _mm512_set1_epi16(bias as i16);
        while x0 < full {
            let ctr = _mm512_loadu_si512(p.add(x0 + r * c).cast());
            let mut acc = _mm512_mulhi_epu16(ctr, _mm512_set1_epi16(k[0] as i16));
            for (j, &kj) in k.iter().enumerate().skip(1) {
                let a = _mm512_loadu_si512(p.add(x0 + (r - j) * c).cast());
                let b = _mm512_loadu_si512(p.add(x0 + (r + j) * c).cast());
                let kj = _mm512_set1_epi16(kj as i16);
                acc = _mm512_add_epi16(acc, _mm512_mulhi_epu16(_mm512_add_epi16(a, b), kj));
            }
            let v = _mm512_srli_epi16::<FRAC>(_mm512_add_epi16(acc, bias));
            _mm256_storeu_si256(out.as_mut_ptr().add(x0).cast(), _mm512_cvtusepi16_epi8(v));
            x0 += 32;
        }
    }
    full
}

/// [`vertical_avx512`] with AVX2: 16 samples a step (`vpmulhuw` on 16-bit lanes, the same
/// integer arithmetic, so the same samples); returns the samples done, a multiple of 16 at
/// most `n`.
///
/// # Safety
/// The CPU must have the [`Isa::Avx2`] features; every row of `rows` (`2 r + 1` of them) and
/// `out` must hold at least `n` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn vertical_avx2(rows: &[&[u8]], k: &[u16], n: usize, out: &mut [u16]) -> usize {
    use std::arch::x86_64::*;
    let r = k.len() - 1;
    debug_assert!(rows.len() == 2 * r + 1 && rows.iter().all(|s| s.len() >= n) && out.len() >= n);
    let full = n / 16 * 16;
    let mut x0 = 0;
    // SAFETY: every load reads 16 bytes of a row at `x0 + 16 <= n`, every store 16 samples of
    // `out` below `n`.
    unsafe {
        while x0 < full {
            let c = _mm256_cvtepu8_epi16(_mm_loadu_si128(rows[r].as_ptr().add(x0).cast()));
            let k0 = _mm256_set1_epi16(k[0] as i16);
            let mut acc = _mm256_mulhi_epu16(_mm256_slli_epi16::<{ FRAC as i32 }>(c), k0);
            for j in 1..=r {
                let a = _mm256_cvtepu8_epi16(_mm_loadu_si128(rows[r - j].as_ptr().add(x0).cast()));
                let b = _mm256_cvtepu8_epi16(_mm_loadu_si128(rows[r + j].as_ptr().add(x0).cast()));
                let sum = _mm256_slli_epi16::<{ FRAC as i32 }>(_mm256_add_epi16(a, b));
                let kj = _mm256_set1_epi16(k[j] as i16);
                acc = _mm256_add_epi16(acc, _mm256_mulhi_epu16(sum, kj));
            }
            _mm256_storeu_si256(out.as_mut_ptr().add(x0).cast(), acc);
            x0 += 16;
        }
    }
    full
}

/// [`horizontal_avx512`] with AVX2: 32 bytes a step as two vectors of 16 samples (the same
/// integer arithmetic; `vpackuswb` of the shifted sums, which are below `2^15`, saturates as
/// `min(255)`, and a qword permute restores the byte order); returns the bytes done, a
/// multiple of 32 at most `n`.
///
/// # Safety
/// The CPU must have the [`Isa::Avx2`] features; `buf` must hold `n + 2 r c` samples and
/// `out` at least `n` bytes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn horizontal_avx2(
    buf: &[u16],
    c: usize,
    k: &[u16],
    bias: u16,
    n: usize,
    out: &mut [u8],
) -> usize {
    use std::arch::x86_64::*;
    let r = k.len() - 1;
    debug_assert!(buf.len() >= n + 2 * r * c && out.len() >= n);
    let full = n / 32 * 32;
    let mut x0 = 0;
    let p = buf.as_ptr();
    // SAFETY: every load reads 16 samples of `buf` ending at most at `x0 + 32 + 2 r c <= n + 2 r
    // c`, every store 32 bytes of `out` below `n`.
    unsafe {
        let bias = _mm256_set1_epi16(bias as i16);
        let sixteen = |x: usize| {
            let ctr = _mm256_loadu_si256(p.add(x + r * c).cast());
            let mut acc = _mm256_mulhi_epu16(ctr, _mm256_set1_epi16(k[0] as i16));
            for (j, &kj) in k.iter().enumerate().skip(1) {
                let a = _mm256_loadu_si256(p.add(x + (r - j) * c).cast());
                let b = _mm256_loadu_si256(p.add(x + (r + j) * c).cast());
                let kj = _mm256_set1_epi16(kj as i16);
                acc = _mm256_add_epi16(acc, _mm256_mulhi_epu16(_mm256_add_epi16(a, b), kj));
            }
            _mm256_srli_epi16::<{ FRAC as i32 }>(_mm256_add_epi16(acc, bias))
        };
        while x0 < full {
            let (lo, hi) = (sixteen(x0), sixteen(x0 + 16));
            // Lanes: bytes 0-7 of lo, 0-7 of hi, 8-15 of lo, 8-15 of hi.
            let v = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packus_epi16(lo, hi));
            _mm256_storeu_si256(out.as_mut_ptr().add(x0).cast(), v);
            x0 += 32;
        }
    }
    full
}

/// The identity kernel `[65536]` cannot be stored in 16 bits; a pass with radius 0 copies.
const IDENTITY: &[u16] = &[];

/// Everything a band of rows needs.
struct Setup<'a> {
    src: &'a Image8,
    kx: &'a [u16],
    ky: &'a [u16],
    padding: Padding,
    fill: u8,
    /// A source row of `fill` for constant rows outside the image.
    fill_row: Vec<u8>,
    bias: u16,
    /// The tier the band runs (its explicit AVX-512 passes when `Avx512` is available).
    isa: Isa,
}

/// Whether `isa` asks for, and this CPU runs, the explicit AVX-512 passes.
#[inline(always)]
fn wide(isa: Isa) -> bool {
    cfg!(target_arch = "x86_64") && isa.capped() >= Isa::Avx512
}

/// Whether `isa` runs as the AVX2 tier here (the explicit AVX2 passes).
#[inline(always)]
fn avx2(isa: Isa) -> bool {
    cfg!(target_arch = "x86_64") && isa.capped() == Isa::Avx2
}

/// A per-row step after the filter: `(image row y, the filtered row)`, the row updated in place
/// while in cache (unsharp masking's weighted difference).
pub(crate) type RowPost<'a> = dyn Fn(usize, &mut [u8]) + Sync + 'a;

/// Blurs output rows `y0..` into `out` (whole rows, every byte written once), each row through
/// `post` when given.
#[inline(always)]
fn band(s: &Setup<'_>, y0: usize, out: &mut [MaybeUninit<u8>], post: Option<&RowPost<'_>>) {
    let (w, c) = (s.src.width(), s.src.channels());
    let n = w * c;
    let (rx, ry) = (s.kx.len().saturating_sub(1), s.ky.len().saturating_sub(1));
    let mut buf = vec![0u16; n + 2 * rx * c];
    let mut rows: Vec<&[u8]> = Vec::with_capacity(2 * ry + 1);
    let mut line = vec![0u8; n];
    for (dy, dst) in out.chunks_exact_mut(n).enumerate() {
        let y = y0 + dy;
        row_into(s, y, &mut rows, &mut buf, &mut line);
        if let Some(p) = post {
            p(y, &mut line);
        }
        for (d, &v) in dst.iter_mut().zip(&line) {
            d.write(v);
        }
    }
}

/// Output row `y` into `orow` (`rows`, `buf`: the band's scratch).
#[inline(always)]
fn row_into<'a>(
    s: &'a Setup<'_>,
    y: usize,
    rows: &mut Vec<&'a [u8]>,
    buf: &mut [u16],
    orow: &mut [u8],
) {
    let (w, h, c) = (s.src.width(), s.src.height(), s.src.channels());
    let n = w * c;
    let (rx, ry) = (s.kx.len().saturating_sub(1), s.ky.len().saturating_sub(1));
    {
        rows.clear();
        for j in 0..=2 * ry {
            let sy = source_index(y as isize + j as isize - ry as isize, h, s.padding);
            rows.push(sy.map_or(&s.fill_row[..], |sy| s.src.row(sy)));
        }
        // Vertical pass into buf[rx c .. rx c + n].
        let mid = &mut buf[rx * c..rx * c + n];
        if s.ky.is_empty() {
            for (d, &v) in mid.iter_mut().zip(rows[0]) {
                *d = u16::from(v) << FRAC;
            }
        } else {
            #[allow(unused_mut)]
            let mut done = 0;
            #[cfg(target_arch = "x86_64")]
            if wide(s.isa) {
                // SAFETY: the tier's features were detected (`capped`); the rows and `mid` hold
                // `n` samples.
                done = unsafe { vertical_avx512(rows, s.ky, n, mid) };
            } else if avx2(s.isa) {
                // SAFETY: as above, for the AVX2 tier.
                done = unsafe { vertical_avx2(rows, s.ky, n, mid) };
            }
            let full = done + (n - done) / BLOCK * BLOCK;
            for x0 in (done..full).step_by(BLOCK) {
                vertical_block::<BLOCK>(rows, s.ky, x0, &mut mid[x0..]);
            }
            for x0 in full..n {
                vertical_block::<1>(rows, s.ky, x0, &mut mid[x0..]);
            }
        }
        if s.kx.is_empty() {
            for (o, &v) in orow.iter_mut().zip(mid.iter()) {
                *o = ((v + (1 << (FRAC - 1))) >> FRAC).min(255) as u8;
            }
            return;
        }
        // Border pixels of the padded row.
        let fill = u16::from(s.fill) << FRAC;
        for i in 0..2 * rx {
            let (p, dst) = if i < rx {
                (i as isize - rx as isize, i)
            } else {
                ((w + i - rx) as isize, w + i)
            };
            match source_index(p, w, s.padding) {
                Some(sx) => buf.copy_within((rx + sx) * c..(rx + sx + 1) * c, dst * c),
                None => buf[dst * c..(dst + 1) * c].fill(fill),
            }
        }
        #[allow(unused_mut)]
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if wide(s.isa) {
            // SAFETY: the tier's features were detected (`capped`); `buf` holds `n + 2 rx c`
            // samples and `orow` `n` bytes.
            done = unsafe { horizontal_avx512(buf, c, s.kx, s.bias, n, orow) };
        } else if avx2(s.isa) {
            // SAFETY: as above, for the AVX2 tier.
            done = unsafe { horizontal_avx2(buf, c, s.kx, s.bias, n, orow) };
        }
        let full = done + (n - done) / BLOCK * BLOCK;
        for x0 in (done..full).step_by(BLOCK) {
            horizontal_block::<BLOCK>(buf, c, s.kx, s.bias, x0, orow);
        }
        for x0 in full..n {
            horizontal_block::<1>(buf, c, s.kx, s.bias, x0, orow);
        }
    }
}

/// Separable filtering of every channel of `img` by the symmetric fixed-point kernels `kx`
/// (along rows) and `ky` (along columns), `None` meaning the identity; borders by `padding`,
/// whose constant must be an 8-bit level (field `value`).
pub fn symmetric_filter8(
    img: &Image8,
    kx: Option<&FixedKernel>,
    ky: Option<&FixedKernel>,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    filter_with(img, kx, ky, padding, cpu::isa(), None, stop)
}

/// [`symmetric_filter8`] compiled for `isa`, each output row through `post` when given.
pub(crate) fn filter_with(
    img: &Image8,
    kx: Option<&FixedKernel>,
    ky: Option<&FixedKernel>,
    padding: Padding,
    isa: Isa,
    post: Option<&RowPost<'_>>,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    let fill = padding
        .constant_u8()
        .ok_or_else(|| KernelError::invalid("value", "must be an 8-bit level k / 255"))?;
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let n = w * c;
    if n == 0 || h == 0 {
        return Ok(img.clone());
    }
    let kx = kx.map_or(IDENTITY, |k| k.half());
    let ky = ky.map_or(IDENTITY, |k| k.half());
    let products = (kx.len() + ky.len()) as u16;
    let s = Setup {
        src: img,
        kx,
        ky,
        padding,
        fill,
        fill_row: vec![fill; n],
        bias: (1 << (FRAC - 1)) + products / 2,
        isa,
    };
    let mut out = Fresh::<u8>::new(n * h);
    // Bands of rows small enough to balance two cores, large enough to amortise the setup.
    let rows = (h / 64).clamp(1, 16);
    out.par_chunks_mut(rows * n)
        .enumerate()
        .for_each(|(b, chunk)| {
            if stop.raised() {
                return;
            }
            let y0 = b * rows;
            isa.run(
                #[inline(always)]
                || band(&s, y0, chunk, post),
            );
        });
    // A stopped band may have skipped its rows: the buffer is claimed only when none was.
    stop.check()?;
    // SAFETY: not stopped, so every band ran `band`, which writes each byte of its rows.
    Image8::from_vec(w, h, c, unsafe { out.assume_init() })
}

/// Gaussian blur of every channel of an 8-bit image, standard deviations `sigma_x` along rows
/// and `sigma_y` along columns (each in `(0, MAX_SIGMA8]`), OpenCV's 8-bit radius, borders by
/// `padding` (its constant an 8-bit level). Within `0.5 + (n_v + n_h) / 256` levels of the exact
/// filter with the same taps (module doc).
pub fn gaussian_blur8(
    img: &Image8,
    sigma_x: f32,
    sigma_y: f32,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    gaussian_blur8_post(img, sigma_x, sigma_y, padding, cpu::isa(), None, stop)
}

/// [`gaussian_blur8`] compiled for `isa`, each blurred row through `post` when given.
pub(crate) fn gaussian_blur8_post(
    img: &Image8,
    sigma_x: f32,
    sigma_y: f32,
    padding: Padding,
    isa: Isa,
    post: Option<&RowPost<'_>>,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    check_sigma("sigma", sigma_x)?;
    check_sigma("sigma_y", sigma_y)?;
    for (field, s) in [("sigma", sigma_x), ("sigma_y", sigma_y)] {
        if s > MAX_SIGMA8 {
            return Err(KernelError::invalid(
                field,
                format!("the 8-bit path takes sigma up to {MAX_SIGMA8}, got {s}"),
            ));
        }
    }
    let kx = FixedKernel::gaussian(sigma_x);
    let ky = FixedKernel::gaussian(sigma_y);
    filter_with(img, kx.as_ref(), ky.as_ref(), padding, isa, post, stop)
}

/// Reference: the same taps (as real numbers `K_j / 65536`) applied in `f64` with the borders of
/// [`source_index`], rounded once at the end.
pub fn symmetric_filter8_naive(
    img: &Image8,
    kx: Option<&FixedKernel>,
    ky: Option<&FixedKernel>,
    padding: Padding,
) -> Vec<f64> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let fill = f64::from(padding.constant_u8().unwrap_or(0));
    let taps = |k: Option<&FixedKernel>| -> Vec<f64> {
        let Some(k) = k else { return vec![1.0] };
        let r = k.radius();
        (0..=2 * r)
            .map(|i| f64::from(k.half()[i.abs_diff(r)]) / 65536.0)
            .collect()
    };
    let (tx, ty) = (taps(kx), taps(ky));
    let (rx, ry) = (tx.len() / 2, ty.len() / 2);
    let sample = |x: isize, y: isize, ch: usize| -> f64 {
        match (source_index(x, w, padding), source_index(y, h, padding)) {
            (Some(sx), Some(sy)) => f64::from(img.data()[(sy * w + sx) * c + ch]),
            _ => fill,
        }
    };
    let mut out = vec![0f64; w * h * c];
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let mut acc = 0.0;
                for (j, &ky) in ty.iter().enumerate() {
                    for (i, &kx) in tx.iter().enumerate() {
                        let sx = x as isize + i as isize - rx as isize;
                        let sy = y as isize + j as isize - ry as isize;
                        acc += kx * ky * sample(sx, sy, ch);
                    }
                }
                out[(y * w + x) * c + ch] = acc;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::random_image8 as random;
    use proptest::prelude::*;

    #[test]
    fn radius_follows_opencv_8bit_rule() {
        // cv2.getGaussianKernel sizes for CV_8U: sigma 1 -> 7, 3 -> 19, 0.8 -> 5, 0.1 -> 1.
        assert_eq!(gaussian_radius8(1.0), 3);
        assert_eq!(gaussian_radius8(3.0), 9);
        assert_eq!(gaussian_radius8(0.8), 3);
        assert_eq!(gaussian_radius8(0.1), 1);
        assert!(FixedKernel::gaussian(0.1).is_none());
        assert_eq!(FixedKernel::gaussian(0.3).unwrap().radius(), 1);
        let k = FixedKernel::gaussian(3.0).unwrap();
        let total: u32 =
            u32::from(k.half()[0]) + k.half()[1..].iter().map(|&v| 2 * u32::from(v)).sum::<u32>();
        assert_eq!(total, 65536);
    }

    #[test]
    fn matches_the_exact_filter_within_the_bound_on_every_padding_and_isa() {
        let paddings = [
            Padding::Reflect,
            Padding::Replicate,
            Padding::Symmetric,
            Padding::Circular,
            Padding::Zero,
            Padding::Constant(200.0 / 255.0),
        ];
        for (case, &(w, h, c, sx, sy)) in [
            (37, 23, 1, 1.0, 1.0),
            (70, 41, 3, 3.0, 2.0),
            (5, 3, 3, 2.0, 0.1),
            (130, 9, 4, 0.7, 1.5),
            (1, 6, 1, 1.2, 1.2),
        ]
        .iter()
        .enumerate()
        {
            let img = random(w, h, c, case as u64 + 1);
            let kx = FixedKernel::gaussian(sx);
            let ky = FixedKernel::gaussian(sy);
            let products = kx.as_ref().map_or(0, |k| k.radius() + 1)
                + ky.as_ref().map_or(0, |k| k.radius() + 1);
            let bound = 0.5 + products as f64 / 256.0 + 1e-9;
            for &p in &paddings {
                let exact = symmetric_filter8_naive(&img, kx.as_ref(), ky.as_ref(), p);
                let mut first: Option<Image8> = None;
                for isa in cpu::available() {
                    let got =
                        filter_with(&img, kx.as_ref(), ky.as_ref(), p, isa, None, Stop::never())
                            .unwrap();
                    for (i, (&g, &e)) in got.data().iter().zip(&exact).enumerate() {
                        assert!(
                            (f64::from(g) - e).abs() <= bound,
                            "case {case} {p:?} {isa:?} sample {i}: {g} vs {e}"
                        );
                    }
                    match &first {
                        None => first = Some(got),
                        Some(f) => assert_eq!(f, &got, "{isa:?} differs from portable"),
                    }
                }
            }
        }
    }

    #[test]
    fn a_raised_stop_cancels_without_claiming_the_output() {
        let flag = std::sync::atomic::AtomicBool::new(true);
        let img = random(40, 30, 3, 7);
        let got = gaussian_blur8(&img, 2.0, 2.0, Padding::Reflect, Stop::new(&flag));
        assert_eq!(got, Err(KernelError::Cancelled));
    }

    #[test]
    fn parameters_are_checked() {
        let img = random(8, 8, 1, 3);
        assert!(gaussian_blur8(&img, 0.0, 1.0, Padding::Reflect, Stop::never()).is_err());
        assert!(gaussian_blur8(&img, 1.0, 25.0, Padding::Reflect, Stop::never()).is_err());
        let e = gaussian_blur8(&img, 1.0, 1.0, Padding::Constant(0.5), Stop::never());
        assert!(matches!(e, Err(KernelError::Invalid { field, .. }) if field == "value"));
        assert!(FixedKernel::from_symmetric(&[1.0]).is_err());
        assert!(FixedKernel::from_symmetric(&[0.2, 0.5, 0.3]).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn constants_stay_constant_and_blur_stays_in_range(
            w in 1usize..40, h in 1usize..40, c in 1usize..4, v in 0u8..=255,
            sigma in 0.3f32..MAX_SIGMA8, seed in 0u64..100,
        ) {
            let flat = Image8::filled(w, h, c, v);
            let out = gaussian_blur8(&flat, sigma, sigma * 0.7, Padding::Replicate, Stop::never()).unwrap();
            prop_assert!(out.data().iter().all(|&o| o == v));
            let img = random(w, h, c, seed);
            let (lo, hi) = img.data().iter().fold((255u8, 0u8), |(l, h), &x| (l.min(x), h.max(x)));
            let out = gaussian_blur8(&img, sigma, sigma, Padding::Reflect, Stop::never()).unwrap();
            prop_assert!(out.data().iter().all(|&o| o >= lo && o <= hi));
        }
    }
}

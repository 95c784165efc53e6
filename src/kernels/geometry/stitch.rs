//! Panoramas: two or more overlapping images, in order, registered pairwise and blended into
//! one frame.
//!
//! 1. Each neighbour pair `(i, i + 1)` is registered by [`match_images`] (homography, RANSAC):
//!    `H_i` maps image `i` to image `i + 1`.
//! 2. The reference is image `r = (n - 1) / 2` (the first of two); every image is mapped into
//!    its frame by chaining: `H_{i->r} = H_{r-1} ... H_i` for `i < r`, the inverses for `i > r`.
//! 3. The panorama covers the union of the mapped images' corners, from
//!    `floor(min)` to `ceil(max)`; its pixel `(u, v)` is reference position `(u + ox, v + oy)`.
//! 4. Feather blending: every image, premultiplied by its weight, is warped bilinearly (zero
//!    outside) together with its weight map `w(x, y) = min(x + 1, y + 1, W - x, H - y)` (the distance to its border, so the
//!    weights fall to 0 at each image's edge and seams fade out); the panorama is
//!    `sum w_i I_i / sum w_i` where some weight is positive, 0 elsewhere. The warps are not
//!    materialised: each panorama row samples every image whose footprint it crosses into a
//!    row of accumulators (rows in parallel; per row only the columns of the image's footprint
//!    quadrilateral, and the reference image, an integer shift, without interpolation), in the
//!    order of operations of
//!    [`crate::kernels::warp::warp_perspective`] (so the `f32` panorama is exactly that of the
//!    warped planes). [`stitch8`] does the same on bytes (the sums in levels), rounding the
//!    panorama to the nearest level; its features are found on the bytes
//!    ([`crate::kernels::features::orb::detect_and_describe8`], as `/v1/geometry/match` does
//!    for 8-bit files) and refined on the same `f32` gray images as [`stitch`], so its
//!    homographies are as accurate as [`stitch`]'s, not equal to them.
//!
//! Registration uses the features of [`ImageMatchParams`] with [`FEATURES`] ORB features per
//! image (the matching route's default is 4000), each image's found once and all images' in
//! parallel. Since the refinement refits robustly on the re-measured matches (see
//! [`super::image_match`]), the error on graf 1 -> 3 ([`stitch8`], mean transfer error of the
//! corners and centre against the ground truth) falls smoothly with the count: 1.47 px with 500
//! features, 1.68 with 1000, 0.72 with 1500, 0.95 with 2000, 1.04 with 2500, 0.96 with 4000
//! (OpenCV's ORB + RANSAC: 1.18). 2000 keeps a margin over the 1000-1500 knee for pairs harder
//! than this one at half the matching cost of 4000 features (the brute-force match grows with
//! the square of the count).

use std::borrow::Cow;
use std::mem::MaybeUninit;

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::image_match::{ImageMatchParams, match_features};
use crate::kernels::cpu::Isa;
use crate::kernels::features::orb::detect_and_describe8;
use crate::kernels::features::{Features, detect_and_describe};
use crate::kernels::fresh::Fresh;
use crate::kernels::image8::level_to_byte;
use crate::kernels::warp::WarpParams;
use crate::kernels::warp::perspective::{mapped_bounds, source_map};
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Most images a panorama takes.
pub const MAX_IMAGES: usize = 16;

/// ORB features per image of the default registration (module docs).
pub const FEATURES: usize = 2000;

/// Settings of [`stitch`].
#[derive(Clone, Debug, PartialEq)]
pub struct StitchParams {
    /// Pairwise registration (homography by RANSAC).
    pub matching: ImageMatchParams,
    /// Largest panorama (`width * height`).
    pub max_pixels: u64,
}

impl Default for StitchParams {
    fn default() -> Self {
        let mut matching = ImageMatchParams::default();
        matching.features.max_features = FEATURES;
        Self {
            matching,
            max_pixels: 1 << 26,
        }
    }
}

/// What [`stitch`] (`I = Image`) or [`stitch8`] (`I = Image8`) made.
#[derive(Clone, Debug, PartialEq)]
pub struct Panorama<I = Image> {
    /// The blended panorama (the channels of the inputs).
    pub image: I,
    /// Per input, the homography from its pixels to panorama pixels.
    pub homographies: Vec<Matrix3<f64>>,
    /// Inliers of each neighbour registration.
    pub inliers: Vec<usize>,
}

fn translation(dx: f64, dy: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0)
}

/// The number of images and their common channel count, or the error naming the field.
fn check_inputs(channels: impl ExactSizeIterator<Item = usize>) -> Result<usize, KernelError> {
    let n = channels.len();
    if !(2..=MAX_IMAGES).contains(&n) {
        return Err(KernelError::invalid(
            "images",
            format!("must hold 2 to {MAX_IMAGES} images, got {n}"),
        ));
    }
    let mut c = 0;
    for (i, ci) in channels.enumerate() {
        if i == 0 {
            c = ci;
        } else if ci != c {
            return Err(KernelError::invalid(
                format!("images[{i}]"),
                format!("must have the {c} channels of images[0]"),
            ));
        }
    }
    Ok(c)
}

/// Steps 1-2 of the module docs on the gray images: per input, the homography into the
/// reference frame, and the inliers of each neighbour registration. `features(i)` finds image
/// `i`'s features (ORB); all images' are found in parallel, once each.
fn register(
    grays: &[Cow<'_, Image>],
    features: impl Fn(usize) -> Result<Features, KernelError> + Sync,
    params: &StitchParams,
    stop: Stop<'_>,
) -> Result<(Vec<Matrix3<f64>>, Vec<usize>), KernelError> {
    let n = grays.len();
    let feats = (0..n).into_par_iter().map(&features).collect::<Vec<_>>();
    let feats = feats
        .into_iter()
        .enumerate()
        .map(|(i, f)| {
            f.map_err(|e| match e {
                KernelError::Invalid { message, .. } => {
                    KernelError::invalid(format!("images[{i}]"), message)
                }
                e => e,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut pair = Vec::with_capacity(n - 1);
    let mut inliers = Vec::with_capacity(n - 1);
    for i in 0..n - 1 {
        let m = match_features(
            &grays[i],
            &grays[i + 1],
            &feats[i],
            &feats[i + 1],
            &params.matching,
            stop,
        )
        .map_err(|e| match e {
            KernelError::Invalid { message, .. } => KernelError::invalid(
                format!("images[{}]", i + 1),
                format!("cannot be registered to images[{i}]: {message}"),
            ),
            e => e,
        })?;
        inliers.push(m.fit.inliers.len());
        pair.push(m.fit.matrix);
    }
    let r = (n - 1) / 2;
    let mut to_ref = vec![Matrix3::identity(); n];
    for i in (0..r).rev() {
        to_ref[i] = to_ref[i + 1] * pair[i];
    }
    for i in r + 1..n {
        let inv = pair[i - 1].try_inverse().ok_or_else(|| {
            KernelError::invalid(format!("images[{i}]"), "its homography is singular")
        })?;
        to_ref[i] = to_ref[i - 1] * inv;
    }
    Ok((to_ref, inliers))
}

/// The panorama's frame (step 3): reference position of pixel `(0, 0)` and the size.
#[derive(Clone, Copy, Debug)]
struct Canvas {
    ox: f64,
    oy: f64,
    w: usize,
    h: usize,
}

fn canvas(
    to_ref: &[Matrix3<f64>],
    dims: &[(usize, usize)],
    max_pixels: u64,
) -> Result<Canvas, KernelError> {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for (i, (h, &(iw, ih))) in to_ref.iter().zip(dims).enumerate() {
        let m = mapped_bounds(h, iw, ih).ok_or_else(|| {
            KernelError::invalid(
                format!("images[{i}]"),
                "maps beyond the horizon of the reference view (too wide a panorama for one plane)",
            )
        })?;
        b = [
            b[0].min(m[0]),
            b[1].min(m[1]),
            b[2].max(m[2]),
            b[3].max(m[3]),
        ];
    }
    // Bounds within 0.01 px of a whole pixel snap to it (registration noise would otherwise add
    // a row or column of slivers).
    let (ox, oy) = ((b[0] + 0.01).floor(), (b[1] + 0.01).floor());
    let (w, h) = (
        ((b[2] - 0.01).ceil() - ox) as u64 + 1,
        ((b[3] - 0.01).ceil() - oy) as u64 + 1,
    );
    if w.saturating_mul(h) > max_pixels || w > 1 << 16 || h > 1 << 16 {
        return Err(KernelError::invalid(
            "images",
            format!("the panorama would be {w} x {h}, over the limit of {max_pixels} pixels"),
        ));
    }
    Ok(Canvas {
        ox,
        oy,
        w: w as usize,
        h: h as usize,
    })
}

/// Gray `f32` image of bytes, exactly [`Image::to_gray_mean`] of [`Image8::to_f32`].
fn gray8(img: &Image8) -> Image {
    let c = img.channels();
    let k = c.min(3);
    // `f32::from(v) / 255.0` of every byte, looked up instead of divided.
    let unit: [f32; 256] = std::array::from_fn(|v| v as f32 / 255.0);
    let mut data = vec![0f32; img.width() * img.height()];
    data.par_chunks_mut(8192)
        .zip(img.data().par_chunks(c * 8192))
        .for_each(|(out, px)| {
            for (o, px) in out.iter_mut().zip(px.chunks_exact(c)) {
                *o = px[..k].iter().map(|&v| unit[usize::from(v)]).sum::<f32>() / k as f32;
            }
        });
    Image::from_vec(img.width(), img.height(), 1, data).expect("same dimensions")
}

fn gray(img: &Image) -> Cow<'_, Image> {
    if img.channels() == 1 {
        Cow::Borrowed(img)
    } else {
        Cow::Owned(img.to_gray_mean())
    }
}

/// Stitches `images` (in order, each overlapping the next) into one panorama (module docs).
/// Errors: fewer than 2 or more than [`MAX_IMAGES`] images, different channel counts, a pair
/// that cannot be registered (naming `images[i]`), a panorama over `max_pixels` or one that
/// reaches the line at infinity.
pub fn stitch(
    images: &[Image],
    params: &StitchParams,
    stop: Stop<'_>,
) -> Result<Panorama, KernelError> {
    let c = check_inputs(images.iter().map(Image::channels))?;
    let grays: Vec<Cow<'_, Image>> = images.par_iter().map(gray).collect();
    let orb = &params.matching.features;
    let features = |i: usize| detect_and_describe(&grays[i], orb, stop);
    let (to_ref, inliers) = register(&grays, features, params, stop)?;
    drop(grays);
    let dims: Vec<(usize, usize)> = images.iter().map(Image::dims).collect();
    let cv = canvas(&to_ref, &dims, params.max_pixels)?;
    let data: Vec<&[f32]> = images.iter().map(Image::data).collect();
    let out = blend::<f32, f32>(Isa::Avx512, &data, &dims, c, &to_ref, cv, stop)?;
    Ok(Panorama {
        image: Image::from_vec(cv.w, cv.h, c, out)?,
        homographies: to_pano(&to_ref, cv),
        inliers,
    })
}

/// [`stitch`] on bytes: the features found on the bytes (ORB's 8-bit pipeline), refined on the
/// gray image of `k / 255` levels as in [`stitch`], the same blend with the sums in levels, the
/// panorama rounded to the nearest level.
pub fn stitch8(
    images: &[Image8],
    params: &StitchParams,
    stop: Stop<'_>,
) -> Result<Panorama<Image8>, KernelError> {
    let c = check_inputs(images.iter().map(Image8::channels))?;
    let grays: Vec<Cow<'_, Image>> = images.par_iter().map(|im| Cow::Owned(gray8(im))).collect();
    let orb = &params.matching.features;
    let features = |i: usize| detect_and_describe8(&images[i], orb, stop);
    let (to_ref, inliers) = register(&grays, features, params, stop)?;
    drop(grays);
    let dims: Vec<(usize, usize)> = images.iter().map(Image8::dims).collect();
    let cv = canvas(&to_ref, &dims, params.max_pixels)?;
    let data: Vec<&[u8]> = images.iter().map(Image8::data).collect();
    let out = blend::<u8, u8>(Isa::Avx512, &data, &dims, c, &to_ref, cv, stop)?;
    Ok(Panorama {
        image: Image8::from_vec(cv.w, cv.h, c, out)?,
        homographies: to_pano(&to_ref, cv),
        inliers,
    })
}

fn to_pano(to_ref: &[Matrix3<f64>], cv: Canvas) -> Vec<Matrix3<f64>> {
    let t = translation(-cv.ox, -cv.oy);
    to_ref.iter().map(|m| t * m).collect()
}

/// A sample the blend reads: `f32` as is, a byte as its level `0..=255`.
trait Texel: Copy + Send + Sync {
    fn value(self) -> f32;
    /// The values of `data[idx[l]]` on the lanes of `mask`, 0 on the others (AVX-512).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and VL; every masked-in `idx[l]` indexes `data`, and
    /// `data.len() >= 4`.
    #[cfg(target_arch = "x86_64")]
    unsafe fn gather8(
        data: &[Self],
        idx: std::arch::x86_64::__m256i,
        mask: u8,
    ) -> std::arch::x86_64::__m256;
    /// The values of channels `0..C` of the pixels at sample indices `idx[l]` on the lanes of
    /// `mask` (all bits set; the others are 0) into `out[..C]`, `C <= 4` (AVX2).
    ///
    /// # Safety
    /// The CPU must have AVX2; for every masked-in lane `idx[l] + C <= data.len()`, and
    /// `data.len() >= 4`.
    #[cfg(target_arch = "x86_64")]
    unsafe fn gather_px_avx2<const C: usize>(
        data: &[Self],
        idx: std::arch::x86_64::__m256i,
        mask: std::arch::x86_64::__m256i,
        out: &mut [std::arch::x86_64::__m256; 4],
    );
}

impl Texel for f32 {
    #[inline(always)]
    fn value(self) -> f32 {
        self
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn gather8(
        data: &[f32],
        idx: std::arch::x86_64::__m256i,
        mask: u8,
    ) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        // SAFETY: the caller's contract (the CPU has the features, masked-in lanes index
        // `data`).
        unsafe { _mm256_mmask_i32gather_ps::<4>(_mm256_setzero_ps(), mask, idx, data.as_ptr()) }
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn gather_px_avx2<const C: usize>(
        data: &[f32],
        idx: std::arch::x86_64::__m256i,
        mask: std::arch::x86_64::__m256i,
        out: &mut [std::arch::x86_64::__m256; 4],
    ) {
        use std::arch::x86_64::*;
        // SAFETY: the caller's contract (the CPU has AVX2, masked-in lanes index `data` up to
        // `idx + C - 1`).
        unsafe {
            let mask = _mm256_castsi256_ps(mask);
            for (k, o) in out.iter_mut().enumerate().take(C) {
                let idx = _mm256_add_epi32(idx, _mm256_set1_epi32(k as i32));
                *o = _mm256_mask_i32gather_ps::<4>(_mm256_setzero_ps(), data.as_ptr(), idx, mask);
            }
        }
    }
}

impl Texel for u8 {
    #[inline(always)]
    fn value(self) -> f32 {
        f32::from(self)
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn gather8(
        data: &[u8],
        idx: std::arch::x86_64::__m256i,
        mask: u8,
    ) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        // SAFETY: the caller's contract: the CPU has the features, and masked-in lanes read
        // `data[start..start + 4]`, within `data`.
        unsafe {
            // Four bytes from `min(idx, len - 4)`, so no read passes the end; the wanted byte
            // is then `idx - start` bytes in.
            let last = _mm256_set1_epi32(data.len() as i32 - 4);
            let start = _mm256_min_epi32(idx, last);
            let shift = _mm256_slli_epi32::<3>(_mm256_sub_epi32(idx, start));
            let word = _mm256_mmask_i32gather_epi32::<1>(
                _mm256_setzero_si256(),
                mask,
                start,
                data.as_ptr().cast(),
            );
            let byte = _mm256_and_si256(_mm256_srlv_epi32(word, shift), _mm256_set1_epi32(0xff));
            _mm256_cvtepi32_ps(byte)
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn gather_px_avx2<const C: usize>(
        data: &[u8],
        idx: std::arch::x86_64::__m256i,
        mask: std::arch::x86_64::__m256i,
        out: &mut [std::arch::x86_64::__m256; 4],
    ) {
        use std::arch::x86_64::*;
        // SAFETY: the caller's contract: the CPU has AVX2, and masked-in lanes read
        // `data[start..start + 4]`, within `data` (`start <= len - 4`).
        unsafe {
            // One word of four bytes per pixel, from `start = min(idx, len - 4)` so no read
            // passes the end; channel `k` is then `idx - start + k <= 3` bytes in
            // (`idx + C <= len`).
            let last = _mm256_set1_epi32(data.len() as i32 - 4);
            let start = _mm256_min_epi32(idx, last);
            let shift = _mm256_slli_epi32::<3>(_mm256_sub_epi32(idx, start));
            let word = _mm256_mask_i32gather_epi32::<1>(
                _mm256_setzero_si256(),
                data.as_ptr().cast(),
                start,
                mask,
            );
            let ff = _mm256_set1_epi32(0xff);
            for (k, o) in out.iter_mut().enumerate().take(C) {
                let sh = _mm256_add_epi32(shift, _mm256_set1_epi32(8 * k as i32));
                *o = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srlv_epi32(word, sh), ff));
            }
        }
    }
}

/// A panorama sample the blend writes: `f32` as is, a byte rounded to the nearest level.
trait Output: Copy + Send + Sync {
    fn put(v: f32) -> Self;
}

impl Output for f32 {
    #[inline(always)]
    fn put(v: f32) -> Self {
        v
    }
}

impl Output for u8 {
    #[inline(always)]
    fn put(v: f32) -> Self {
        level_to_byte(v)
    }
}

/// Rows of the panorama one parallel task blends.
const BAND: usize = 8;

/// One input as the blend sees it.
struct Layer<'a, T> {
    data: &'a [T],
    w: usize,
    h: usize,
    /// Panorama pixel `(i, j, 1)` to the homogeneous source position.
    map: Matrix3<f64>,
    /// Panorama columns and rows `[x0, x1) x [y0, y1)` outside which the image adds nothing.
    cols: [usize; 2],
    rows: [usize; 2],
    /// The corners of the grown source rectangle `[-1, w] x [-1, h]` in panorama pixels, in
    /// order around it (`None` when it reaches the line at infinity): each row's columns are
    /// cut to this convex quadrilateral ([`row_span`]).
    quad: Option<[[f64; 2]; 4]>,
    /// `(tx, ty)` when `map` is exactly the integer translation `(i, j) -> (i + tx, j + ty)`
    /// (the reference image): every tap then falls on a pixel ([`accumulate_shifted`]).
    shift: Option<(isize, isize)>,
}

/// The corners of `[-1, w] x [-1, h]` mapped by `to_ref` into panorama pixels, `None` when one
/// maps onto or behind the line at infinity (then the whole rectangle is in front, so its image
/// is the convex quadrilateral of these corners).
fn quad(to_ref: &Matrix3<f64>, w: usize, h: usize, cv: Canvas) -> Option<[[f64; 2]; 4]> {
    let (xm, ym) = (w as f64, h as f64);
    let mut q = [[0.0; 2]; 4];
    for (k, (x, y)) in [(-1.0, -1.0), (xm, -1.0), (xm, ym), (-1.0, ym)]
        .into_iter()
        .enumerate()
    {
        let m = to_ref;
        let ww = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)];
        if ww.is_nan() || ww <= 0.0 {
            return None;
        }
        let px = (m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)]) / ww - cv.ox;
        let py = (m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)]) / ww - cv.oy;
        if !(px.is_finite() && py.is_finite()) {
            return None;
        }
        q[k] = [px, py];
    }
    Some(q)
}

/// The columns of panorama row `y` within `cols` that the convex quadrilateral `q` can touch:
/// its extent over the strip `[y - 1, y + 1]` (its vertices in the strip and its edges'
/// crossings of the strip's lines), grown by 1 px on the left and 2 on the right. A pixel whose
/// source position lies in the grown rectangle is within rounding error of `q`, so the margins
/// keep every pixel that adds anything.
fn row_span(q: &[[f64; 2]; 4], y: usize, cols: [usize; 2]) -> [usize; 2] {
    let (lo, hi) = (y as f64 - 1.0, y as f64 + 1.0);
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    for k in 0..4 {
        let (p, r) = (q[k], q[(k + 1) % 4]);
        if p[1] >= lo && p[1] <= hi {
            (x0, x1) = (x0.min(p[0]), x1.max(p[0]));
        }
        for l in [lo, hi] {
            if (p[1] - l) * (r[1] - l) < 0.0 {
                let x = p[0] + (l - p[1]) / (r[1] - p[1]) * (r[0] - p[0]);
                (x0, x1) = (x0.min(x), x1.max(x));
            }
        }
    }
    if !(x0 <= x1) {
        return [0, 0];
    }
    let a = (x0.floor() - 1.0).max(cols[0] as f64);
    let b = (x1.ceil() + 2.0).min(cols[1] as f64);
    if a >= b {
        [0, 0]
    } else {
        [a as usize, b as usize]
    }
}

/// `(tx, ty)` when `m` is exactly `(i, j) -> (i + tx, j + ty)` with whole `tx`, `ty`.
fn integer_shift(m: &Matrix3<f64>) -> Option<(isize, isize)> {
    let exact = m[(0, 0)] == 1.0
        && m[(1, 1)] == 1.0
        && m[(2, 2)] == 1.0
        && m[(0, 1)] == 0.0
        && m[(1, 0)] == 0.0
        && m[(2, 0)] == 0.0
        && m[(2, 1)] == 0.0;
    let whole = |v: f64| v.fract() == 0.0 && v.abs() < 1e9;
    (exact && whole(m[(0, 2)]) && whole(m[(1, 2)]))
        .then(|| (m[(0, 2)] as isize, m[(1, 2)] as isize))
}

/// The panorama rows and columns a `w x h` image mapped by `to_ref` can touch: the box of its
/// footprint grown by the bilinear support (source positions in `(-1, w) x (-1, h)`), the whole
/// canvas when that box reaches the line at infinity.
fn footprint(to_ref: &Matrix3<f64>, w: usize, h: usize, cv: Canvas) -> ([usize; 2], [usize; 2]) {
    let whole = ([0, cv.w], [0, cv.h]);
    // The grown rectangle's corners are the centres of a (w + 2) x (h + 2) image at (-1, -1).
    let grown = to_ref * translation(-1.0, -1.0);
    let Some(b) = mapped_bounds(&grown, w + 2, h + 2) else {
        return whole;
    };
    let span = |lo: f64, hi: f64, o: f64, n: usize| {
        let a = (lo - o).floor().max(0.0);
        let b = ((hi - o).ceil() + 1.0).min(n as f64);
        if a >= b {
            [0, 0]
        } else {
            [a as usize, b as usize]
        }
    };
    (span(b[0], b[2], cv.ox, cv.w), span(b[1], b[3], cv.oy, cv.h))
}

/// Step 4 of the module docs into a `cv.w x cv.h` panorama of `c` channels: every output pixel
/// sums, over the inputs, the bilinear sample (zero padding) of the input premultiplied by its
/// weight `w(x, y) = min(x + 1, y + 1, W - x, H - y)` and of the weight itself, then divides.
/// Exactly what warping the `c + 1`-channel premultiplied image with
/// [`crate::kernels::warp::warp_perspective`] (bilinear, zero padding) and accumulating does, in
/// the same order of operations, without the warped planes: panorama rows in parallel, each
/// blended in a row of accumulators.
#[allow(clippy::too_many_arguments)]
fn blend<T: Texel, O: Output>(
    isa: Isa,
    images: &[&[T]],
    dims: &[(usize, usize)],
    c: usize,
    to_ref: &[Matrix3<f64>],
    cv: Canvas,
    stop: Stop<'_>,
) -> Result<Vec<O>, KernelError> {
    let wp = WarpParams {
        offset: [cv.ox, cv.oy],
        ..WarpParams::new(cv.w, cv.h)
    };
    let layers = images
        .iter()
        .zip(dims)
        .zip(to_ref)
        .map(|((&data, &(w, h)), m)| {
            let (cols, rows) = footprint(m, w, h, cv);
            let map = source_map(m, &wp)?;
            Ok(Layer {
                data,
                w,
                h,
                map,
                cols,
                rows,
                quad: quad(m, w, h, cv),
                shift: integer_shift(&map),
            })
        })
        .collect::<Result<Vec<_>, KernelError>>()?;
    let w = cv.w;
    let mut out = Fresh::<O>::new(w * cv.h * c);
    out.par_chunks_mut(w * c * BAND)
        .enumerate()
        .try_for_each_init(
            || (vec![0f32; w * c], vec![0f32; w]),
            |(acc, wsum), (band, rows)| {
                stop.check()?;
                for (r, row) in rows.chunks_exact_mut(w * c).enumerate() {
                    let y = band * BAND + r;
                    isa.run(
                        #[inline(always)]
                        || match c {
                            1 => blend_row::<T, O>(isa, &layers, 1, y, acc, wsum, row),
                            3 => blend_row::<T, O>(isa, &layers, 3, y, acc, wsum, row),
                            4 => blend_row::<T, O>(isa, &layers, 4, y, acc, wsum, row),
                            _ => blend_row::<T, O>(isa, &layers, c, y, acc, wsum, row),
                        },
                    );
                }
                Ok(())
            },
        )?;
    // SAFETY: the bands cover the panorama and `blend_row` writes every sample of its row.
    Ok(unsafe { out.assume_init() })
}

/// Panorama row `y` of [`blend`] (`c` a constant after inlining).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn blend_row<T: Texel, O: Output>(
    isa: Isa,
    layers: &[Layer<'_, T>],
    c: usize,
    y: usize,
    acc: &mut [f32],
    wsum: &mut [f32],
    row: &mut [MaybeUninit<O>],
) {
    acc.fill(0.0);
    wsum.fill(0.0);
    for l in layers {
        if !(l.rows[0]..l.rows[1]).contains(&y) {
            continue;
        }
        let cols = l.quad.as_ref().map_or(l.cols, |q| row_span(q, y, l.cols));
        match l.shift {
            Some(t) => accumulate_shifted(l, t, c, y, cols, acc, wsum),
            #[cfg(target_arch = "x86_64")]
            None if isa.capped() == Isa::Avx512 => {
                // SAFETY: the CPU has the AVX-512 tier (`capped`).
                unsafe { accumulate_avx512(l, c, y, cols, acc, wsum) }
            }
            #[cfg(target_arch = "x86_64")]
            None if isa.capped() == Isa::Avx2 && c <= 4 => {
                // SAFETY: the CPU has the AVX2 tier (`capped`).
                unsafe {
                    match c {
                        1 => accumulate_avx2::<T, 1>(l, y, cols, acc, wsum),
                        2 => accumulate_avx2::<T, 2>(l, y, cols, acc, wsum),
                        3 => accumulate_avx2::<T, 3>(l, y, cols, acc, wsum),
                        _ => accumulate_avx2::<T, 4>(l, y, cols, acc, wsum),
                    }
                }
            }
            None => accumulate(l, c, y, cols, acc, wsum),
        }
    }
    for ((px, a), &s) in row
        .chunks_exact_mut(c)
        .zip(acc.chunks_exact(c))
        .zip(wsum.iter())
    {
        for (o, &v) in px.iter_mut().zip(a) {
            o.write(O::put(if s > 0.0 { v / s } else { 0.0 }));
        }
    }
}

/// Adds layer `l`'s premultiplied bilinear samples and weights to panorama row `y`'s
/// accumulators (as [`crate::kernels::warp::warp_perspective`]'s bilinear sampling computes
/// them: position in `f64`, fractions and lerps `a + t (b - a)` in `f32`).
#[inline(always)]
fn accumulate<T: Texel>(
    l: &Layer<'_, T>,
    c: usize,
    y: usize,
    cols: [usize; 2],
    acc: &mut [f32],
    wsum: &mut [f32],
) {
    let m = &l.map;
    let yf = y as f64;
    let bx = m[(0, 1)] * yf + m[(0, 2)];
    let by = m[(1, 1)] * yf + m[(1, 2)];
    let bw = m[(2, 1)] * yf + m[(2, 2)];
    let (sw, sh) = (l.w as isize, l.h as isize);
    let weight = |x: isize, y: isize| -> f32 {
        if x < 0 || y < 0 || x >= sw || y >= sh {
            0.0
        } else {
            (x + 1).min(y + 1).min(sw - x).min(sh - y) as f32
        }
    };
    let stride = l.w * c;
    for i in cols[0]..cols[1] {
        let x = i as f64;
        let w = m[(2, 0)] * x + bw;
        let iw = if w != 0.0 { 1.0 / w } else { f64::NAN };
        let sx = (m[(0, 0)] * x + bx) * iw;
        let sy = (m[(1, 0)] * x + by) * iw;
        if !(sx.is_finite() && sy.is_finite()) || sx.abs() > 1e9 || sy.abs() > 1e9 {
            continue;
        }
        let (fx0, fy0) = (sx.floor(), sy.floor());
        let (x0, y0) = (fx0 as isize, fy0 as isize);
        if x0 + 2 <= 0 || y0 + 2 <= 0 || x0 >= sw || y0 >= sh {
            continue;
        }
        let (fx, fy) = ((sx - fx0) as f32, (sy - fy0) as f32);
        let (wa, wb) = (weight(x0, y0), weight(x0 + 1, y0));
        let (wp, wq) = (weight(x0, y0 + 1), weight(x0 + 1, y0 + 1));
        let top = wa + fx * (wb - wa);
        let bottom = wp + fx * (wq - wp);
        let wv = top + fy * (bottom - top);
        // A tap outside the image has weight 0 (the zero padding of the premultiplied image).
        if !(wv > 0.0) {
            continue;
        }
        wsum[i] += wv;
        let a = &mut acc[i * c..i * c + c];
        if x0 >= 0 && y0 >= 0 && x0 + 1 < sw && y0 + 1 < sh {
            let base = y0 as usize * stride + x0 as usize * c;
            let (t, b) = (
                &l.data[base..base + 2 * c],
                &l.data[base + stride..base + stride + 2 * c],
            );
            for k in 0..c {
                let (pa, pb) = (wa * t[k].value(), wb * t[c + k].value());
                let (pp, pq) = (wp * b[k].value(), wq * b[c + k].value());
                let top = pa + fx * (pb - pa);
                let bottom = pp + fx * (pq - pp);
                a[k] += top + fy * (bottom - top);
            }
        } else {
            let tap = |x: isize, y: isize, wt: f32, k: usize| -> f32 {
                if wt > 0.0 {
                    wt * l.data[y as usize * stride + x as usize * c + k].value()
                } else {
                    0.0
                }
            };
            for (k, a) in a.iter_mut().enumerate() {
                let (pa, pb) = (tap(x0, y0, wa, k), tap(x0 + 1, y0, wb, k));
                let (pp, pq) = (tap(x0, y0 + 1, wp, k), tap(x0 + 1, y0 + 1, wq, k));
                let top = pa + fx * (pb - pa);
                let bottom = pp + fx * (pq - pp);
                *a += top + fy * (bottom - top);
            }
        }
    }
}

/// [`accumulate`] eight columns at a time with AVX-512 (positions in `f64` lanes, fractions,
/// weights and lerps in `f32` lanes, taps gathered), every operation the scalar one (no fused
/// multiply-adds), so the sums are [`accumulate`]'s bit for bit; lanes that add nothing add
/// `+0` to sums that are never `-0`. The last `len % 8` columns, and images under 4 samples, go
/// to [`accumulate`].
///
/// # Safety
/// The CPU must have the [`Isa::Avx512`] features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
unsafe fn accumulate_avx512<T: Texel>(
    l: &Layer<'_, T>,
    c: usize,
    y: usize,
    cols: [usize; 2],
    acc: &mut [f32],
    wsum: &mut [f32],
) {
    use std::arch::x86_64::*;
    if l.data.len() < 4 || l.data.len() > i32::MAX as usize || cols[1] <= cols[0] {
        return accumulate(l, c, y, cols, acc, wsum);
    }
    let m = &l.map;
    let yf = y as f64;
    let bx = _mm512_set1_pd(m[(0, 1)] * yf + m[(0, 2)]);
    let by = _mm512_set1_pd(m[(1, 1)] * yf + m[(1, 2)]);
    let bw = _mm512_set1_pd(m[(2, 1)] * yf + m[(2, 2)]);
    let (m00, m10, m20) = (
        _mm512_set1_pd(m[(0, 0)]),
        _mm512_set1_pd(m[(1, 0)]),
        _mm512_set1_pd(m[(2, 0)]),
    );
    let (sw, sh) = (l.w as i32, l.h as i32);
    let (vsw, vsh) = (_mm256_set1_epi32(sw), _mm256_set1_epi32(sh));
    let one_i = _mm256_set1_epi32(1);
    let zero_i = _mm256_setzero_si256();
    let big = _mm512_set1_pd(1e9);
    let one = _mm512_set1_pd(1.0);
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    // `weight` of the scalar code on eight taps: 0 outside the image, else the distance to its
    // border plus one.
    let weight = |x: __m256i, y: __m256i| -> (__m256, u8) {
        let inside = _mm256_cmpge_epi32_mask(x, zero_i)
            & _mm256_cmpge_epi32_mask(y, zero_i)
            & _mm256_cmplt_epi32_mask(x, vsw)
            & _mm256_cmplt_epi32_mask(y, vsh);
        let d = _mm256_min_epi32(
            _mm256_min_epi32(_mm256_add_epi32(x, one_i), _mm256_add_epi32(y, one_i)),
            _mm256_min_epi32(_mm256_sub_epi32(vsw, x), _mm256_sub_epi32(vsh, y)),
        );
        (_mm256_maskz_cvtepi32_ps(inside, d), inside)
    };
    let lerp =
        |a: __m256, b: __m256, t: __m256| _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)));
    let stride = _mm256_set1_epi32((l.w * c) as i32);
    let vc = _mm256_set1_epi32(c as i32);
    let n8 = (cols[1] - cols[0]) / 8 * 8;
    let mut res = [[0f32; 8]; 4];
    let mut i = cols[0];
    while i < cols[0] + n8 {
        let ii = _mm256_add_epi32(_mm256_set1_epi32(i as i32), lanes);
        let x = _mm512_cvtepi32_pd(ii);
        let w = _mm512_add_pd(_mm512_mul_pd(m20, x), bw);
        let iw = _mm512_div_pd(one, w);
        let sx = _mm512_mul_pd(_mm512_add_pd(_mm512_mul_pd(m00, x), bx), iw);
        let sy = _mm512_mul_pd(_mm512_add_pd(_mm512_mul_pd(m10, x), by), iw);
        // Finite and within 1e9 (NaN fails the comparison).
        let ok = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(sx), big)
            & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(sy), big);
        let fx0 = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(sx);
        let fy0 = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(sy);
        let x0 = _mm512_maskz_cvttpd_epi32(ok, fx0);
        let y0 = _mm512_maskz_cvttpd_epi32(ok, fy0);
        let two = _mm256_set1_epi32(2);
        let ok = ok
            & _mm256_cmpgt_epi32_mask(_mm256_add_epi32(x0, two), zero_i)
            & _mm256_cmpgt_epi32_mask(_mm256_add_epi32(y0, two), zero_i)
            & _mm256_cmplt_epi32_mask(x0, vsw)
            & _mm256_cmplt_epi32_mask(y0, vsh);
        if ok == 0 {
            i += 8;
            continue;
        }
        let fx = _mm512_cvtpd_ps(_mm512_sub_pd(sx, fx0));
        let fy = _mm512_cvtpd_ps(_mm512_sub_pd(sy, fy0));
        let (x1, y1) = (_mm256_add_epi32(x0, one_i), _mm256_add_epi32(y0, one_i));
        let (wa, ka) = weight(x0, y0);
        let (wb, kb) = weight(x1, y0);
        let (wp, kp) = weight(x0, y1);
        let (wq, kq) = weight(x1, y1);
        let top = lerp(wa, wb, fx);
        let bottom = lerp(wp, wq, fx);
        let wv = lerp(top, bottom, fy);
        let add = ok & _mm256_cmp_ps_mask::<_CMP_GT_OQ>(wv, _mm256_setzero_ps());
        if add != 0 {
            let ws8 = &mut wsum[i..i + 8];
            // SAFETY: `ws8` is eight floats.
            unsafe {
                let ws = _mm256_loadu_ps(ws8.as_ptr());
                _mm256_storeu_ps(ws8.as_mut_ptr(), _mm256_mask_add_ps(ws, add, ws, wv));
            }
            let base = _mm256_add_epi32(_mm256_mullo_epi32(y0, stride), _mm256_mullo_epi32(x0, vc));
            let below = _mm256_add_epi32(base, stride);
            for k in 0..c {
                let kk = _mm256_set1_epi32(k as i32);
                let (ia, ip) = (_mm256_add_epi32(base, kk), _mm256_add_epi32(below, kk));
                let (ib, iq) = (_mm256_add_epi32(ia, vc), _mm256_add_epi32(ip, vc));
                // SAFETY: a tap of positive weight is inside the image.
                let (va, vb, vp, vq) = unsafe {
                    (
                        T::gather8(l.data, ia, add & ka),
                        T::gather8(l.data, ib, add & kb),
                        T::gather8(l.data, ip, add & kp),
                        T::gather8(l.data, iq, add & kq),
                    )
                };
                let (pa, pb) = (_mm256_mul_ps(wa, va), _mm256_mul_ps(wb, vb));
                let (pp, pq) = (_mm256_mul_ps(wp, vp), _mm256_mul_ps(wq, vq));
                let v = lerp(lerp(pa, pb, fx), lerp(pp, pq, fx), fy);
                let v = _mm256_maskz_mov_ps(add, v);
                if c <= 4 {
                    // SAFETY: `res[k]` is eight floats.
                    unsafe { _mm256_storeu_ps(res[k].as_mut_ptr(), v) };
                } else {
                    let mut r = [0f32; 8];
                    // SAFETY: `r` is eight floats.
                    unsafe { _mm256_storeu_ps(r.as_mut_ptr(), v) };
                    for (n, &r) in r.iter().enumerate() {
                        acc[(i + n) * c + k] += r;
                    }
                }
            }
            if c <= 4 {
                for n in 0..8 {
                    for k in 0..c {
                        acc[(i + n) * c + k] += res[k][n];
                    }
                }
            }
        }
        i += 8;
    }
    accumulate(l, c, y, [cols[0] + n8, cols[1]], acc, wsum);
}

/// [`accumulate`] eight columns at a time with AVX2 for `C <= 4` channels: the operations of
/// [`accumulate_avx512`] (positions in two vectors of four `f64` lanes, fractions, weights and
/// lerps in eight `f32` lanes, each operation the scalar one, no fused multiply-adds), so the
/// sums are [`accumulate`]'s bit for bit. A tap's channels are gathered together
/// ([`Texel::gather_px_avx2`]: one 4-byte word per pixel for bytes). Lanes that add nothing add
/// `+0` to sums that are never `-0`. The last `len % 8` columns, and images under 4 samples, go
/// to [`accumulate`].
///
/// # Safety
/// The CPU must have the [`Isa::Avx2`] features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn accumulate_avx2<T: Texel, const C: usize>(
    l: &Layer<'_, T>,
    y: usize,
    cols: [usize; 2],
    acc: &mut [f32],
    wsum: &mut [f32],
) {
    use std::arch::x86_64::*;
    if l.data.len() < 4 || l.data.len() > i32::MAX as usize || cols[1] <= cols[0] {
        return accumulate(l, C, y, cols, acc, wsum);
    }
    let m = &l.map;
    let yf = y as f64;
    let bx = _mm256_set1_pd(m[(0, 1)] * yf + m[(0, 2)]);
    let by = _mm256_set1_pd(m[(1, 1)] * yf + m[(1, 2)]);
    let bw = _mm256_set1_pd(m[(2, 1)] * yf + m[(2, 2)]);
    let (m00, m10, m20) = (
        _mm256_set1_pd(m[(0, 0)]),
        _mm256_set1_pd(m[(1, 0)]),
        _mm256_set1_pd(m[(2, 0)]),
    );
    let (sw, sh) = (l.w as i32, l.h as i32);
    let (vsw, vsh) = (_mm256_set1_epi32(sw), _mm256_set1_epi32(sh));
    let one_i = _mm256_set1_epi32(1);
    let minus_one = _mm256_set1_epi32(-1);
    let big = _mm256_set1_pd(1e9);
    let one = _mm256_set1_pd(1.0);
    let abs = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    // The position of four columns `x` (f64 lanes): `(sx, sy, ok)`, `ok` all ones where both
    // lie within 1e9 (finite; NaN fails the comparison).
    let position = |x: __m256d| {
        let w = _mm256_add_pd(_mm256_mul_pd(m20, x), bw);
        let iw = _mm256_div_pd(one, w);
        let sx = _mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(m00, x), bx), iw);
        let sy = _mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(m10, x), by), iw);
        let ok = _mm256_and_pd(
            _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_and_pd(sx, abs), big),
            _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_and_pd(sy, abs), big),
        );
        (sx, sy, ok)
    };
    // Two sets of four 64-bit lanes to eight 32-bit lanes (the low halves, in order).
    let narrow = |lo: __m256d, hi: __m256d| {
        let v = _mm256_shuffle_ps::<0b10_00_10_00>(_mm256_castpd_ps(lo), _mm256_castpd_ps(hi));
        _mm256_castpd_si256(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(v)))
    };
    // `weight` of the scalar code on eight taps: 0 outside the image, else the distance to its
    // border plus one; and the lanes inside (all bits set).
    let weight = |x: __m256i, y: __m256i| -> (__m256, __m256i) {
        let inside = _mm256_and_si256(
            _mm256_and_si256(
                _mm256_cmpgt_epi32(x, minus_one),
                _mm256_cmpgt_epi32(y, minus_one),
            ),
            _mm256_and_si256(_mm256_cmpgt_epi32(vsw, x), _mm256_cmpgt_epi32(vsh, y)),
        );
        let d = _mm256_min_epi32(
            _mm256_min_epi32(_mm256_add_epi32(x, one_i), _mm256_add_epi32(y, one_i)),
            _mm256_min_epi32(_mm256_sub_epi32(vsw, x), _mm256_sub_epi32(vsh, y)),
        );
        let wt = _mm256_and_ps(_mm256_cvtepi32_ps(d), _mm256_castsi256_ps(inside));
        (wt, inside)
    };
    let lerp =
        |a: __m256, b: __m256, t: __m256| _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)));
    let stride = _mm256_set1_epi32((l.w * C) as i32);
    let vc = _mm256_set1_epi32(C as i32);
    let n8 = (cols[1] - cols[0]) / 8 * 8;
    let zero = _mm256_setzero_ps();
    let mut i = cols[0];
    while i < cols[0] + n8 {
        let ii = _mm256_add_epi32(_mm256_set1_epi32(i as i32), lanes);
        let (xl, xh) = (
            _mm256_cvtepi32_pd(_mm256_castsi256_si128(ii)),
            _mm256_cvtepi32_pd(_mm256_extracti128_si256::<1>(ii)),
        );
        let (sxl, syl, okl) = position(xl);
        let (sxh, syh, okh) = position(xh);
        let ok = narrow(okl, okh);
        if _mm256_movemask_epi8(ok) == 0 {
            i += 8;
            continue;
        }
        let (fxl, fyl) = (_mm256_floor_pd(sxl), _mm256_floor_pd(syl));
        let (fxh, fyh) = (_mm256_floor_pd(sxh), _mm256_floor_pd(syh));
        // Within 1e9 on the lanes of `ok`: exact in `i32`; the others are masked to 0.
        let x0 = _mm256_and_si256(
            ok,
            _mm256_set_m128i(_mm256_cvttpd_epi32(fxh), _mm256_cvttpd_epi32(fxl)),
        );
        let y0 = _mm256_and_si256(
            ok,
            _mm256_set_m128i(_mm256_cvttpd_epi32(fyh), _mm256_cvttpd_epi32(fyl)),
        );
        let two = _mm256_set1_epi32(2);
        let zero_i = _mm256_setzero_si256();
        let ok = _mm256_and_si256(
            _mm256_and_si256(
                ok,
                _mm256_and_si256(
                    _mm256_cmpgt_epi32(_mm256_add_epi32(x0, two), zero_i),
                    _mm256_cmpgt_epi32(_mm256_add_epi32(y0, two), zero_i),
                ),
            ),
            _mm256_and_si256(_mm256_cmpgt_epi32(vsw, x0), _mm256_cmpgt_epi32(vsh, y0)),
        );
        if _mm256_movemask_epi8(ok) == 0 {
            i += 8;
            continue;
        }
        let fx = _mm256_set_m128(
            _mm256_cvtpd_ps(_mm256_sub_pd(sxh, fxh)),
            _mm256_cvtpd_ps(_mm256_sub_pd(sxl, fxl)),
        );
        let fy = _mm256_set_m128(
            _mm256_cvtpd_ps(_mm256_sub_pd(syh, fyh)),
            _mm256_cvtpd_ps(_mm256_sub_pd(syl, fyl)),
        );
        let (x1, y1) = (_mm256_add_epi32(x0, one_i), _mm256_add_epi32(y0, one_i));
        let (wa, ka) = weight(x0, y0);
        let (wb, kb) = weight(x1, y0);
        let (wp, kp) = weight(x0, y1);
        let (wq, kq) = weight(x1, y1);
        let top = lerp(wa, wb, fx);
        let bottom = lerp(wp, wq, fx);
        let wv = lerp(top, bottom, fy);
        let add = _mm256_and_si256(
            ok,
            _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(wv, zero)),
        );
        if _mm256_movemask_epi8(add) == 0 {
            i += 8;
            continue;
        }
        let addf = _mm256_castsi256_ps(add);
        let ws8 = &mut wsum[i..i + 8];
        // SAFETY: `ws8` is eight floats.
        unsafe {
            let ws = _mm256_loadu_ps(ws8.as_ptr());
            _mm256_storeu_ps(ws8.as_mut_ptr(), _mm256_add_ps(ws, _mm256_and_ps(wv, addf)));
        }
        let base = _mm256_add_epi32(_mm256_mullo_epi32(y0, stride), _mm256_mullo_epi32(x0, vc));
        let below = _mm256_add_epi32(base, stride);
        let (ib, iq) = (_mm256_add_epi32(base, vc), _mm256_add_epi32(below, vc));
        let mut va = [zero; 4];
        let mut vb = [zero; 4];
        let mut vp = [zero; 4];
        let mut vq = [zero; 4];
        // SAFETY: a tap of positive weight is inside the image (its `C` samples in `data`),
        // and `data.len() >= 4`.
        unsafe {
            T::gather_px_avx2::<C>(l.data, base, _mm256_and_si256(add, ka), &mut va);
            T::gather_px_avx2::<C>(l.data, ib, _mm256_and_si256(add, kb), &mut vb);
            T::gather_px_avx2::<C>(l.data, below, _mm256_and_si256(add, kp), &mut vp);
            T::gather_px_avx2::<C>(l.data, iq, _mm256_and_si256(add, kq), &mut vq);
        }
        let mut res = [zero; 4];
        for (k, r) in res.iter_mut().enumerate().take(C) {
            let (pa, pb) = (_mm256_mul_ps(wa, va[k]), _mm256_mul_ps(wb, vb[k]));
            let (pp, pq) = (_mm256_mul_ps(wp, vp[k]), _mm256_mul_ps(wq, vq[k]));
            let v = lerp(lerp(pa, pb, fx), lerp(pp, pq, fx), fy);
            *r = _mm256_and_ps(v, addf);
        }
        let a = &mut acc[i * C..(i + 8) * C];
        // SAFETY: `a` is `8 C` floats; each store writes floats of it.
        unsafe {
            match C {
                1 => {
                    let s = _mm256_add_ps(_mm256_loadu_ps(a.as_ptr()), res[0]);
                    _mm256_storeu_ps(a.as_mut_ptr(), s);
                }
                4 => {
                    // 4 x 8 to 8 x 4 (pixel-major): the transpose of two 4 x 4 blocks.
                    let t0 = _mm256_unpacklo_ps(res[0], res[1]);
                    let t1 = _mm256_unpackhi_ps(res[0], res[1]);
                    let t2 = _mm256_unpacklo_ps(res[2], res[3]);
                    let t3 = _mm256_unpackhi_ps(res[2], res[3]);
                    let p0 = _mm256_shuffle_ps::<0b01_00_01_00>(t0, t2);
                    let p1 = _mm256_shuffle_ps::<0b11_10_11_10>(t0, t2);
                    let p2 = _mm256_shuffle_ps::<0b01_00_01_00>(t1, t3);
                    let p3 = _mm256_shuffle_ps::<0b11_10_11_10>(t1, t3);
                    // Pixels (0, 4), (1, 5), (2, 6), (3, 7) per vector: reorder to 0..7.
                    let px = [
                        _mm256_permute2f128_ps::<0x20>(p0, p1),
                        _mm256_permute2f128_ps::<0x20>(p2, p3),
                        _mm256_permute2f128_ps::<0x31>(p0, p1),
                        _mm256_permute2f128_ps::<0x31>(p2, p3),
                    ];
                    for (n, v) in px.iter().enumerate() {
                        let q = a.as_mut_ptr().add(8 * n);
                        _mm256_storeu_ps(q, _mm256_add_ps(_mm256_loadu_ps(q), *v));
                    }
                }
                _ => {
                    let mut r = [[0f32; 8]; 4];
                    for (r, v) in r.iter_mut().zip(&res).take(C) {
                        _mm256_storeu_ps(r.as_mut_ptr(), *v);
                    }
                    for n in 0..8 {
                        for k in 0..C {
                            a[n * C + k] += r[k][n];
                        }
                    }
                }
            }
        }
        i += 8;
    }
    accumulate(l, C, y, [cols[0] + n8, cols[1]], acc, wsum);
}

/// [`accumulate`] for a layer whose map is the integer translation `t`: every position falls
/// on a pixel, so both fractions are 0 and [`accumulate`]'s lerps return their first terms
/// exactly (`a + 0 (b - a) = a` for finite `a`, `b`); a pixel adds its weight
/// `w = min(x + 1, y + 1, W - x, H - y)` and `w` times its samples, the same sums bit for bit.
#[inline(always)]
fn accumulate_shifted<T: Texel>(
    l: &Layer<'_, T>,
    (tx, ty): (isize, isize),
    c: usize,
    y: usize,
    cols: [usize; 2],
    acc: &mut [f32],
    wsum: &mut [f32],
) {
    let (sw, sh) = (l.w as isize, l.h as isize);
    let sy = y as isize + ty;
    if sy < 0 || sy >= sh {
        return;
    }
    // Columns whose source column `i + tx` is in `[0, sw)`.
    let i0 = (-tx).max(cols[0] as isize).max(0) as usize;
    let i1 = (sw - tx).min(cols[1] as isize);
    if i1 <= i0 as isize {
        return;
    }
    let i1 = i1 as usize;
    let wy = (sy + 1).min(sh - sy);
    let x0 = (i0 as isize + tx) as usize;
    let src = &l.data[sy as usize * l.w * c + x0 * c..][..(i1 - i0) * c];
    let (acc, wsum) = (&mut acc[i0 * c..i1 * c], &mut wsum[i0..i1]);
    for (n, ((a, s), px)) in acc
        .chunks_exact_mut(c)
        .zip(wsum.iter_mut())
        .zip(src.chunks_exact(c))
        .enumerate()
    {
        let x = (x0 + n) as isize;
        let wt = (x + 1).min(sw - x).min(wy) as f32;
        *s += wt;
        for (a, v) in a.iter_mut().zip(px) {
            *a += wt * v.value();
        }
    }
}

/// Estimated peak memory (bytes) of [`stitch`] on images of the given `(width, height)` and
/// `channels` channels. The panorama's size is only known after registration; overlapping
/// neighbours make it at most about the sum of the inputs, so it is taken as that sum (capped
/// at `max_pixels`): the panorama (f32 `channels`) and its weight and accumulator planes (4 + 4
/// x channels), plus per input its gray copy, pyramid and features (about 4 f32 planes).
pub fn peak_bytes(sizes: &[(usize, usize)], channels: usize, max_pixels: u64) -> u64 {
    let c = channels.max(1) as u64;
    let inputs = sizes.iter().fold(0u64, |a, &(w, h)| {
        a.saturating_add((w as u64).saturating_mul(h as u64))
    });
    let pano = inputs.min(max_pixels);
    pano.saturating_mul(4 + 8 * c)
        .saturating_add(inputs.saturating_mul(16))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Padding;
    use crate::kernels::cpu;
    use crate::kernels::geometry::rng::Rng;
    use crate::kernels::warp::{WarpSampling, warp_perspective};

    /// The blend as it was first written: each image premultiplied by its weight, warped with
    /// its weight plane by `warp_perspective` (bilinear, zero padding), summed and divided.
    fn reference(images: &[Image], to_ref: &[Matrix3<f64>], cv: Canvas) -> Vec<f32> {
        let c = images[0].channels();
        let (w, h) = (cv.w, cv.h);
        let wp = WarpParams {
            offset: [cv.ox, cv.oy],
            sampling: WarpSampling::Bilinear,
            padding: Padding::Zero,
            ..WarpParams::new(w, h)
        };
        let mut acc = vec![0.0f32; w * h * c];
        let mut wsum = vec![0.0f32; w * h];
        for (hm, im) in to_ref.iter().zip(images) {
            let (iw, ih) = im.dims();
            let weight = |x: usize, y: usize| (x + 1).min(y + 1).min(iw - x).min(ih - y) as f32;
            let weighted = Image::from_fn(iw, ih, c + 1, |x, y, k| {
                if k < c {
                    weight(x, y) * im.get(x, y, k)
                } else {
                    weight(x, y)
                }
            });
            let warped = warp_perspective(&weighted, hm, &wp, Stop::never()).unwrap();
            for (p, px) in warped.data().chunks_exact(c + 1).enumerate() {
                if px[c] > 0.0 {
                    wsum[p] += px[c];
                    for k in 0..c {
                        acc[p * c + k] += px[k];
                    }
                }
            }
        }
        for (p, &s) in wsum.iter().enumerate() {
            for k in 0..c {
                acc[p * c + k] = if s > 0.0 { acc[p * c + k] / s } else { 0.0 };
            }
        }
        acc
    }

    /// The panorama's weight sums: each image's weight plane warped (bilinear, zero
    /// padding), the positive values summed.
    fn weight_sums(images: &[Image], to_ref: &[Matrix3<f64>], cv: Canvas) -> Vec<f32> {
        let wp = WarpParams {
            offset: [cv.ox, cv.oy],
            ..WarpParams::new(cv.w, cv.h)
        };
        let mut wsum = vec![0.0f32; cv.w * cv.h];
        for (hm, im) in to_ref.iter().zip(images) {
            let (iw, ih) = im.dims();
            let weight = Image::from_fn(iw, ih, 1, |x, y, _| {
                (x + 1).min(y + 1).min(iw - x).min(ih - y) as f32
            });
            let warped = warp_perspective(&weight, hm, &wp, Stop::never()).unwrap();
            for (s, &v) in wsum.iter_mut().zip(warped.data()) {
                if v > 0.0 {
                    *s += v;
                }
            }
        }
        wsum
    }

    /// Random byte images of the given sizes and `c` channels, with mappings into a common
    /// frame (image 0 the reference; the others shifted, rotated, scaled, in perspective).
    fn scene(
        sizes: &[(usize, usize)],
        c: usize,
        seed: u64,
    ) -> (Vec<Image8>, Vec<Matrix3<f64>>, Canvas) {
        let mut r = Rng::new(seed);
        let images: Vec<Image8> = sizes
            .iter()
            .map(|&(w, h)| {
                let data = (0..w * h * c).map(|_| r.below(256) as u8).collect();
                Image8::from_vec(w, h, c, data).unwrap()
            })
            .collect();
        let to_ref: Vec<Matrix3<f64>> = sizes
            .iter()
            .enumerate()
            .map(|(i, &(w, _))| {
                if i == 0 {
                    return Matrix3::identity();
                }
                let a = 0.3 * (r.uniform() - 0.5);
                let s = 0.8 + 0.4 * r.uniform();
                Matrix3::new(
                    s * a.cos(),
                    -s * a.sin(),
                    0.6 * w as f64 + 3.3 * r.uniform(),
                    s * a.sin(),
                    s * a.cos(),
                    5.0 * (r.uniform() - 0.5),
                    2e-4 * (r.uniform() - 0.5),
                    2e-4 * (r.uniform() - 0.5),
                    1.0,
                )
            })
            .collect();
        let cv = canvas(&to_ref, sizes, u64::MAX).unwrap();
        (images, to_ref, cv)
    }

    const SIZES: &[&[(usize, usize)]] = &[
        &[(37, 29), (41, 23)],
        &[(64, 48), (61, 50), (59, 47)],
        &[(1, 1), (2, 3)],
        &[(5, 1), (1, 7)],
        &[(17, 19), (3, 2), (23, 13)],
        &[(97, 61), (90, 70)],
    ];

    #[test]
    fn the_f32_blend_is_the_warped_premultiplied_images_exactly_on_every_tier() {
        for (s, sizes) in SIZES.iter().enumerate() {
            for c in [1, 2, 3, 4, 5] {
                let (images, to_ref, cv) = scene(sizes, c, 7 + s as u64);
                let images: Vec<Image> = images.iter().map(Image8::to_f32).collect();
                let want = reference(&images, &to_ref, cv);
                let data: Vec<&[f32]> = images.iter().map(Image::data).collect();
                let dims: Vec<_> = images.iter().map(Image::dims).collect();
                for isa in cpu::available() {
                    let got = blend::<f32, f32>(isa, &data, &dims, c, &to_ref, cv, Stop::never())
                        .unwrap();
                    assert_eq!(got.len(), want.len());
                    let bad = got
                        .iter()
                        .zip(&want)
                        .position(|(g, w)| g.to_bits() != w.to_bits());
                    assert!(bad.is_none(), "{sizes:?} c {c} {isa:?}: sample {bad:?}");
                }
            }
        }
    }

    #[test]
    fn the_byte_blend_is_the_f32_blend_rounded_on_every_tier() {
        for (s, sizes) in SIZES.iter().enumerate() {
            for c in [1, 3, 4] {
                let (images, to_ref, cv) = scene(sizes, c, 70 + s as u64);
                let floats: Vec<Image> = images.iter().map(Image8::to_f32).collect();
                let want = reference(&floats, &to_ref, cv);
                let data: Vec<&[u8]> = images.iter().map(Image8::data).collect();
                let dims: Vec<_> = images.iter().map(Image8::dims).collect();
                let wsum = weight_sums(&floats, &to_ref, cv);
                for isa in cpu::available() {
                    let got =
                        blend::<u8, u8>(isa, &data, &dims, c, &to_ref, cv, Stop::never()).unwrap();
                    for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
                        // The same sums in levels instead of units: equal up to f32 rounding,
                        // which can only tip a value lying on a half level. Not where the
                        // weights sum to almost nothing (a position within a hair of an edge's
                        // outer tap): there the lerp `a + t (b - a)` of weights 1 and 0 leaves
                        // a tiny sum with a large relative rounding error in either path.
                        if wsum[i / c] < 1e-2 {
                            continue;
                        }
                        let exact = 255.0 * w;
                        assert!(
                            (f32::from(g) - exact).abs() <= 0.5 + 1e-3,
                            "{sizes:?} c {c} {isa:?}: sample {i}: {g} vs {exact}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_gray_of_bytes_is_the_gray_of_their_floats() {
        for c in [1, 2, 3, 4] {
            let (images, _, _) = scene(&[(13, 11), (5, 4)], c, 3);
            for im in &images {
                assert_eq!(gray8(im), im.to_f32().to_gray_mean());
            }
        }
    }

    #[test]
    fn footprints_hold_every_pixel_an_image_touches() {
        let (images, to_ref, cv) = scene(&[(40, 30), (35, 33)], 1, 5);
        let wp = WarpParams {
            offset: [cv.ox, cv.oy],
            ..WarpParams::new(cv.w, cv.h)
        };
        for (im, m) in images.iter().zip(&to_ref) {
            let (cols, rows) = footprint(m, im.width(), im.height(), cv);
            let s = source_map(m, &wp).unwrap();
            for j in 0..cv.h {
                for i in 0..cv.w {
                    let v = s * nalgebra::Vector3::new(i as f64, j as f64, 1.0);
                    let (x, y) = (v[0] / v[2], v[1] / v[2]);
                    let touches =
                        x > -1.0 && y > -1.0 && x < im.width() as f64 && y < im.height() as f64;
                    if touches {
                        assert!(
                            (cols[0]..cols[1]).contains(&i) && (rows[0]..rows[1]).contains(&j),
                            "({i}, {j}) outside {cols:?} x {rows:?}"
                        );
                    }
                }
            }
        }
    }
}

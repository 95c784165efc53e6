//! Oriented multi-scale corners with steered binary descriptors (ORB-style: Rublee et al.,
//! "ORB: an efficient alternative to SIFT or SURF", ICCV 2011).
//!
//! 1. A pyramid of `levels` images, each `1 / scale_factor` the size of the one before (area
//!    resampling, pixel-centre aligned: level `l` pixel `x_l` is base position
//!    `(x_l + 0.5) s_l - 0.5` with `s_l = w_0 / w_l`).
//! 2. Per level, corners by FAST-9 (threshold `fast_threshold`) or Harris, 3 x 3 non-maximum
//!    suppression, at least [`BORDER`] px from the edges; the level's share of `max_features`
//!    (proportional to its area, as OpenCV) is kept: the best `2 n_l` by detector score, then
//!    the best `n_l` by the Harris response (7 x 7 window, `k = 0.04`).
//! 3. Sub-pixel position: a parabola through the Harris response at `x - 1, x, x + 1` (and in
//!    `y`), the offset clamped to half a pixel.
//! 4. Orientation: the angle of the intensity centroid `atan2(m01, m10)` over the disc of
//!    radius 15 px around the corner (in the level image).
//! 5. Descriptor: 256 intensity comparisons `I(p_i) < I(q_i)` on the level image smoothed by a
//!    Gaussian of sigma 2, at point pairs of a fixed pattern (seeded Gaussian pairs, sigma
//!    31/5, within radius 13, as BRIEF's "G II") rotated by the orientation (steered BRIEF); 256
//!    bits in four `u64`, compared by Hamming distance.
//!
//! Angles are radians, `x` right, `y` down, measured from `+x` towards `+y`.

use std::sync::OnceLock;

use rayon::prelude::*;

use super::fast::{Corner, fast_corners};
use super::fast8::{fast_corners8, fast_threshold8};
use super::harris::{harris_at, harris_at8, harris_corners};
use crate::kernels::cpu::Isa;
use crate::kernels::filter::gaussian::gaussian_blur;
use crate::kernels::filter::gaussian8::gaussian_blur8;
use crate::kernels::filter::pixelwise::{GrayWeights, grayscale8};
use crate::kernels::geometry::rng::Rng;
use crate::kernels::range::Range;
use crate::kernels::warp::{Interpolation, resize, resize8};
use crate::kernels::{Image, Image8, KernelError, Padding, Stop};

/// Distance of every corner from the level's edges (px): the orientation disc and the
/// rotated pattern fit inside.
pub const BORDER: usize = 16;
/// Radius of the orientation disc (px).
const PATCH_RADIUS: isize = 15;
/// Accepted feature budgets.
pub const MAX_FEATURES: Range = Range::int(1, 20_000);
/// Accepted pyramid depths.
pub const LEVELS: Range = Range::int(1, 16);
/// Accepted scale factors between levels.
pub const SCALE_FACTOR: Range = Range::closed(1.05, 2.0);

/// A 256-bit binary descriptor.
pub type Descriptor = [u64; 4];

/// Corner detectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Detector {
    /// FAST-9, ranked by Harris (ORB).
    #[default]
    Fast,
    /// Harris maxima.
    Harris,
}

/// Settings of [`detect_and_describe`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbParams {
    /// Most features over all levels.
    pub max_features: usize,
    /// Pyramid levels.
    pub levels: usize,
    /// Size ratio between levels.
    pub scale_factor: f64,
    /// FAST threshold (intensity units, `20 / 255` by default as OpenCV).
    pub fast_threshold: f32,
    /// Corner detector.
    pub detector: Detector,
    /// Harris quality for `Detector::Harris` (fraction of the level's largest response).
    pub harris_quality: f32,
    /// Sub-pixel refinement of positions.
    pub subpixel: bool,
}

impl Default for OrbParams {
    fn default() -> Self {
        Self {
            max_features: 500,
            levels: 8,
            scale_factor: 1.2,
            fast_threshold: 20.0 / 255.0,
            detector: Detector::Fast,
            harris_quality: 0.001,
            subpixel: true,
        }
    }
}

/// An oriented keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column in the input image (px, pixel centres).
    pub x: f64,
    /// Row in the input image.
    pub y: f64,
    /// Orientation, radians in `(-pi, pi]`.
    pub angle: f32,
    /// Harris response at the level (ranking only).
    pub response: f32,
    /// Pyramid level.
    pub level: usize,
    /// `w_0 / w_level`: the level's scale relative to the input.
    pub scale: f32,
}

/// Keypoints and their descriptors (same order).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Features {
    /// The keypoints, strongest first within each level, levels in order.
    pub keypoints: Vec<Keypoint>,
    /// One descriptor per keypoint.
    pub descriptors: Vec<Descriptor>,
}

/// The comparison pattern: 256 pairs `(px, py, qx, qy)`, seeded, within radius 13, at least 2
/// px apart.
fn pattern() -> &'static [[i8; 4]; 256] {
    static P: OnceLock<[[i8; 4]; 256]> = OnceLock::new();
    P.get_or_init(|| {
        let mut r = Rng::new(0x0b1e_f00d);
        let sigma = 31.0 / 5.0;
        let point = |r: &mut Rng| loop {
            let (x, y) = ((r.normal() * sigma).round(), (r.normal() * sigma).round());
            if x * x + y * y <= 169.0 {
                return (x as i8, y as i8);
            }
        };
        let mut out = [[0i8; 4]; 256];
        for o in out.iter_mut() {
            loop {
                let (p, q) = (point(&mut r), point(&mut r));
                let (dx, dy) = (i32::from(p.0 - q.0), i32::from(p.1 - q.1));
                if dx * dx + dy * dy >= 4 {
                    *o = [p.0, p.1, q.0, q.1];
                    break;
                }
            }
        }
        out
    })
}

/// Half-widths of the orientation disc per row offset `dy` in `-15..=15`.
fn disc() -> &'static [isize; 31] {
    static D: OnceLock<[isize; 31]> = OnceLock::new();
    D.get_or_init(|| {
        let r2 = (PATCH_RADIUS * PATCH_RADIUS + PATCH_RADIUS) as f64;
        std::array::from_fn(|i| {
            let dy = i as isize - PATCH_RADIUS;
            (r2 - (dy * dy) as f64).max(0.0).sqrt().floor() as isize
        })
    })
}

/// Intensity-centroid orientation at `(x, y)` of the level image `d` (width `w`).
#[inline(always)]
fn orientation(d: &[f32], w: usize, x: usize, y: usize) -> f32 {
    let (mut m01, mut m10) = (0.0f32, 0.0f32);
    for (i, &half) in disc().iter().enumerate() {
        let dy = i as isize - PATCH_RADIUS;
        let row = (y as isize + dy) as usize * w;
        for dx in -half..=half {
            let v = d[row + (x as isize + dx) as usize];
            m10 += dx as f32 * v;
            m01 += dy as f32 * v;
        }
    }
    m01.atan2(m10)
}

/// One weight per disc row and column of [`disc_weights`].
type DiscWeights = [[i32; 32]; 31];

/// Per row offset `dy = i - 15` of the orientation disc, per column `j < 32` (`dx = j - 15`;
/// `j = 31` is outside): the weights `dx` and 1 inside the disc, 0 outside.
fn disc_weights() -> &'static (DiscWeights, DiscWeights) {
    static D: OnceLock<(DiscWeights, DiscWeights)> = OnceLock::new();
    D.get_or_init(|| {
        let (mut wx, mut w1) = ([[0i32; 32]; 31], [[0i32; 32]; 31]);
        for (i, &half) in disc().iter().enumerate() {
            for j in 0..32 {
                let dx = j as isize - PATCH_RADIUS;
                if dx.abs() <= half {
                    wx[i][j] = dx as i32;
                    w1[i][j] = 1;
                }
            }
        }
        (wx, w1)
    })
}

/// [`orientation`] of an 8-bit level: the moments are exact integer sums (levels), each disc
/// row read as 32 bytes `x - 15..=x + 16` (weights 0 outside the disc) for
/// [`Isa::run`]'s vectors; the angle is `atan2(m01, m10)` of those integers in `f32`.
#[inline(always)]
fn orientation8(d: &[u8], w: usize, x: usize, y: usize) -> f32 {
    let (wx, w1) = disc_weights();
    let (mut m01, mut m10) = (0i32, 0i32);
    for i in 0..31 {
        let row = &d[(y + i - PATCH_RADIUS as usize) * w + x - PATCH_RADIUS as usize..][..32];
        let (mut a, mut b) = (0i32, 0i32);
        for j in 0..32 {
            let v = i32::from(row[j]);
            a += wx[i][j] * v;
            b += w1[i][j] * v;
        }
        m10 += a;
        m01 += (i as i32 - PATCH_RADIUS as i32) * b;
    }
    (m01 as f32).atan2(m10 as f32)
}

/// The pattern's points as floats, `p_0, q_0, p_1, q_1, ...` (x and y apart).
fn pattern_points() -> &'static ([f32; 512], [f32; 512]) {
    static P: OnceLock<([f32; 512], [f32; 512])> = OnceLock::new();
    P.get_or_init(|| {
        let p = pattern();
        (
            std::array::from_fn(|k| f32::from(p[k / 2][2 * (k % 2)])),
            std::array::from_fn(|k| f32::from(p[k / 2][2 * (k % 2) + 1])),
        )
    })
}

/// Steered BRIEF descriptor at `(x, y)` of the smoothed level `s` (width `w`), pattern rotated
/// by `angle`: point `(px, py)` reads `(x + round(c px - s py), y + round(s px + c py))` with
/// `(s, c) = sin_cos(angle)` (rounding half away from zero). The 512 rotated offsets are
/// computed first (a loop the compiler vectorises under [`Isa::run`]), then compared.
#[inline(always)]
fn describe<T: Copy + PartialOrd>(s: &[T], w: usize, x: usize, y: usize, angle: f32) -> Descriptor {
    let (sn, cs) = angle.sin_cos();
    let (pxs, pys) = pattern_points();
    let mut off = [0i32; 512];
    let wi = w as i32;
    for ((o, &px), &py) in off.iter_mut().zip(pxs).zip(pys) {
        let rx = (cs * px - sn * py).round() as i32;
        let ry = (sn * px + cs * py).round() as i32;
        *o = ry * wi + rx;
    }
    let base = (y * w + x) as isize;
    let at = |k: usize| s[(base + off[k] as isize) as usize];
    let mut out = [0u64; 4];
    for (i, word) in out.iter_mut().enumerate() {
        for b in 0..64 {
            let k = 2 * (64 * i + b);
            *word |= u64::from(at(k) < at(k + 1)) << b;
        }
    }
    out
}

/// The parabola vertex offset through `(l, c, r)` at `-1, 0, 1`, clamped to `[-0.5, 0.5]`
/// (0 when `c` is not a strict maximum).
fn vertex(l: f32, c: f32, r: f32) -> f64 {
    let den = l - 2.0 * c + r;
    if den < 0.0 {
        f64::from((0.5 * (l - r) / den).clamp(-0.5, 0.5))
    } else {
        0.0
    }
}

/// A pyramid level of either sample type: the stages of [`level_features`] that read it.
trait Level: Sync + Send + Sized {
    /// The level smoothed for the descriptor.
    type Smooth: Sync + Send;
    /// Columns and rows.
    fn dims(&self) -> (usize, usize);
    /// Candidate corners (detector score), at least [`BORDER`] px from the edges.
    fn corners(&self, params: &OrbParams, stop: Stop<'_>) -> Result<Vec<Corner>, KernelError>;
    /// The 7 x 7 Harris response (`k = 0.04`, unit intensity) at `(x, y)`.
    fn harris(&self, x: usize, y: usize) -> f32;
    /// The intensity-centroid orientation at `(x, y)`.
    fn orientation(&self, x: usize, y: usize) -> f32;
    /// The level smoothed by a Gaussian of sigma 2.
    fn smooth(&self, stop: Stop<'_>) -> Result<Self::Smooth, KernelError>;
    /// The steered descriptor at `(x, y)` of the smoothed level.
    fn describe(s: &Self::Smooth, w: usize, x: usize, y: usize, angle: f32) -> Descriptor;
}

impl Level for Image {
    type Smooth = Image;
    fn dims(&self) -> (usize, usize) {
        Image::dims(self)
    }
    fn corners(&self, params: &OrbParams, stop: Stop<'_>) -> Result<Vec<Corner>, KernelError> {
        match params.detector {
            Detector::Fast => fast_corners(self, params.fast_threshold, BORDER, stop),
            Detector::Harris => harris_corners(self, 7, 0.04, params.harris_quality, BORDER, stop),
        }
    }
    #[inline(always)]
    fn harris(&self, x: usize, y: usize) -> f32 {
        harris_at(self.data(), self.width(), x, y, 7, 0.04)
    }
    #[inline(always)]
    fn orientation(&self, x: usize, y: usize) -> f32 {
        orientation(self.data(), self.width(), x, y)
    }
    fn smooth(&self, stop: Stop<'_>) -> Result<Image, KernelError> {
        gaussian_blur(self, 2.0, Padding::Reflect, stop)
    }
    #[inline(always)]
    fn describe(s: &Image, w: usize, x: usize, y: usize, angle: f32) -> Descriptor {
        describe(s.data(), w, x, y, angle)
    }
}

impl Level for Image8 {
    type Smooth = Image8;
    fn dims(&self) -> (usize, usize) {
        Image8::dims(self)
    }
    fn corners(&self, params: &OrbParams, stop: Stop<'_>) -> Result<Vec<Corner>, KernelError> {
        match params.detector {
            Detector::Fast => {
                fast_corners8(self, fast_threshold8(params.fast_threshold), BORDER, stop)
            }
            Detector::Harris => {
                harris_corners(&self.to_f32(), 7, 0.04, params.harris_quality, BORDER, stop)
            }
        }
    }
    #[inline(always)]
    fn harris(&self, x: usize, y: usize) -> f32 {
        harris_at8(self.data(), self.width(), x, y, 0.04)
    }
    #[inline(always)]
    fn orientation(&self, x: usize, y: usize) -> f32 {
        orientation8(self.data(), self.width(), x, y)
    }
    fn smooth(&self, stop: Stop<'_>) -> Result<Image8, KernelError> {
        gaussian_blur8(self, 2.0, 2.0, Padding::Reflect, stop)
    }
    #[inline(always)]
    fn describe(s: &Image8, w: usize, x: usize, y: usize, angle: f32) -> Descriptor {
        describe(s.data(), w, x, y, angle)
    }
}

/// The features of one pyramid level (the smoothing runs beside the detection).
fn level_features<L: Level>(
    level: &L,
    l: usize,
    scale: (f64, f64),
    budget: usize,
    params: &OrbParams,
    stop: Stop<'_>,
) -> Result<Features, KernelError> {
    let (w, h) = level.dims();
    if budget == 0 || w <= 2 * BORDER + 1 || h <= 2 * BORDER + 1 {
        return Ok(Features::default());
    }
    let (ranked, smooth) = rayon::join(
        || -> Result<Vec<(Corner, f32)>, KernelError> {
            let mut corners = level.corners(params, stop)?;
            if corners.len() > 2 * budget {
                corners.select_nth_unstable_by(2 * budget, |a, b| b.score.total_cmp(&a.score));
                corners.truncate(2 * budget);
            }
            let mut ranked: Vec<(Corner, f32)> = corners
                .par_chunks(64)
                .flat_map_iter(|cs| {
                    Isa::Avx2.run(
                        #[inline(always)]
                        || {
                            cs.iter()
                                .map(|c| (*c, level.harris(c.x, c.y)))
                                .collect::<Vec<_>>()
                        },
                    )
                })
                .collect();
            ranked.sort_by(|a, b| {
                b.1.total_cmp(&a.1)
                    .then((a.0.y, a.0.x).cmp(&(b.0.y, b.0.x)))
            });
            ranked.truncate(budget);
            Ok(ranked)
        },
        || level.smooth(stop),
    );
    let (ranked, smooth) = (ranked?, smooth?);
    let out: Vec<(Keypoint, Descriptor)> = ranked
        .par_iter()
        .map(|&(c, response)| {
            Isa::Avx2.run(
                #[inline(always)]
                || keypoint(level, &smooth, w, c, response, (l, scale), params.subpixel),
            )
        })
        .collect();
    let (keypoints, descriptors) = out.into_iter().unzip();
    Ok(Features {
        keypoints,
        descriptors,
    })
}

/// The keypoint and descriptor of corner `c` of level `l` (smoothed `s`, width `w`) with
/// Harris `response` (see [`level_features`]).
#[inline(always)]
fn keypoint<L: Level>(
    level: &L,
    s: &L::Smooth,
    w: usize,
    c: Corner,
    response: f32,
    (l, scale): (usize, (f64, f64)),
    subpixel: bool,
) -> (Keypoint, Descriptor) {
    let (mut fx, mut fy) = (c.x as f64, c.y as f64);
    if subpixel {
        let hr = |x: usize, y: usize| level.harris(x, y);
        fx += vertex(hr(c.x - 1, c.y), response, hr(c.x + 1, c.y));
        fy += vertex(hr(c.x, c.y - 1), response, hr(c.x, c.y + 1));
    }
    let angle = level.orientation(c.x, c.y);
    let kp = Keypoint {
        x: (fx + 0.5) * scale.0 - 0.5,
        y: (fy + 0.5) * scale.1 - 0.5,
        angle,
        response,
        level: l,
        scale: scale.0 as f32,
    };
    (kp, L::describe(s, w, c.x, c.y, angle))
}

/// Checks the settings of [`detect_and_describe`].
pub fn check_params(params: &OrbParams) -> Result<(), KernelError> {
    MAX_FEATURES.check("max_features", params.max_features)?;
    LEVELS.check("levels", params.levels)?;
    SCALE_FACTOR.check("scale_factor", params.scale_factor)?;
    super::fast::FAST_THRESHOLD.check("fast_threshold", params.fast_threshold)?;
    Range::closed(0.0, 1.0).check("harris_quality", params.harris_quality)?;
    Ok(())
}

/// Oriented keypoints and steered BRIEF descriptors of `img` (its channel mean when it has
/// several); see the module docs.
pub fn detect_and_describe(
    img: &Image,
    params: &OrbParams,
    stop: Stop<'_>,
) -> Result<Features, KernelError> {
    check_params(params)?;
    if img.pixels() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let gray = img.to_gray_mean();
    if gray.data().iter().any(|v| !v.is_finite()) {
        return Err(KernelError::invalid("image", "samples must be finite"));
    }
    let levels = pyramid(gray, params, |prev, w, h| {
        resize(prev, w, h, Interpolation::Area, stop)
    })?;
    features_of_levels(&levels, params, stop)
}

/// The channel mean of an 8-bit image rounded to bytes (the first three channels, as
/// [`Image::to_gray_mean`]; the image itself when it has one).
pub fn gray_mean8(img: &Image8) -> Result<Image8, KernelError> {
    match img.channels() {
        1 | 3 | 4 => grayscale8(img, GrayWeights::Mean),
        c => {
            let k = c.min(3);
            let data = img
                .data()
                .chunks_exact(c)
                .map(|px| {
                    let s: usize = px[..k].iter().map(|&v| usize::from(v)).sum();
                    ((s + k / 2) / k) as u8
                })
                .collect();
            Image8::from_vec(img.width(), img.height(), 1, data)
        }
    }
}

/// [`detect_and_describe`] of an 8-bit image, every stage on bytes: the channel mean rounded to
/// bytes ([`gray_mean8`]), the pyramid by 8-bit area resampling (each level rounded to bytes),
/// FAST-9 on bytes with the threshold in whole levels (`floor(255 t)`, see
/// [`fast_threshold8`]), the Harris ranking and refinement from integer Sobel sums
/// ([`harris_at8`]), the intensity centroid in integers, the descriptor on the level blurred by
/// the 8-bit Gaussian of sigma 2 ([`gaussian_blur8`]). Positions, angles and responses are in
/// the same units as the float path's; the answers differ from it by the pyramid's and the
/// blur's rounding only (equal quality: the graf tests hold on both).
pub fn detect_and_describe8(
    img: &Image8,
    params: &OrbParams,
    stop: Stop<'_>,
) -> Result<Features, KernelError> {
    check_params(params)?;
    if img.width() * img.height() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let gray = gray_mean8(img)?;
    let levels = pyramid(gray, params, |prev, w, h| {
        resize8(prev, w, h, Interpolation::Area, stop)
    })?;
    features_of_levels(&levels, params, stop)
}

/// The pyramid of `gray`, each level from the one before by `down(prev, w, h)`, until a level
/// would be too small for a corner.
fn pyramid<L: Level>(
    gray: L,
    params: &OrbParams,
    down: impl Fn(&L, usize, usize) -> Result<L, KernelError>,
) -> Result<Vec<L>, KernelError> {
    let (w0, h0) = gray.dims();
    let mut levels = vec![gray];
    for _ in 1..params.levels {
        let prev = levels.last().expect("level 0 exists");
        let f = params.scale_factor.powi(levels.len() as i32);
        let (w, h) = (
            (w0 as f64 / f).round() as usize,
            (h0 as f64 / f).round() as usize,
        );
        if w <= 2 * BORDER + 1 || h <= 2 * BORDER + 1 {
            break;
        }
        let next = down(prev, w, h)?;
        levels.push(next);
    }
    Ok(levels)
}

/// The features of every level, each its share of the budget (proportional to area, OpenCV's
/// split), levels in parallel.
fn features_of_levels<L: Level>(
    levels: &[L],
    params: &OrbParams,
    stop: Stop<'_>,
) -> Result<Features, KernelError> {
    let f = 1.0 / params.scale_factor;
    let n = params.max_features as f64;
    let first = n * (1.0 - f) / (1.0 - f.powi(levels.len() as i32));
    let mut budgets: Vec<usize> = (0..levels.len())
        .map(|l| (first * f.powi(l as i32)).round() as usize)
        .collect();
    let used: usize = budgets[..budgets.len() - 1].iter().sum();
    if let Some(last) = budgets.last_mut() {
        *last = params.max_features.saturating_sub(used);
    }
    let (w0, h0) = levels[0].dims();
    let (w0, h0) = (w0 as f64, h0 as f64);
    let per: Vec<Features> = levels
        .par_iter()
        .enumerate()
        .map(|(l, img)| {
            let (w, h) = img.dims();
            let scale = (w0 / w as f64, h0 / h as f64);
            level_features(img, l, scale, budgets[l], params, stop)
        })
        .collect::<Result<_, _>>()?;
    let mut out = Features::default();
    for f in per {
        out.keypoints.extend(f.keypoints);
        out.descriptors.extend(f.descriptors);
    }
    Ok(out)
}

/// Hamming distance of two descriptors.
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::noise;

    fn textured(w: usize, h: usize) -> Image {
        let n = noise(w / 4 + 1, h / 4 + 1, 1, 5);
        let up = resize(&n, w, h, Interpolation::Bicubic, Stop::never()).unwrap();
        gaussian_blur(&up, 0.7, Padding::Reflect, Stop::never()).unwrap()
    }

    #[test]
    fn pattern_within_radius_and_budget_respected() {
        for p in pattern() {
            for (x, y) in [(p[0], p[1]), (p[2], p[3])] {
                assert!(i32::from(x).pow(2) + i32::from(y).pow(2) <= 169);
            }
        }
        let img = textured(240, 200);
        let f = detect_and_describe(
            &img,
            &OrbParams {
                max_features: 300,
                ..OrbParams::default()
            },
            Stop::never(),
        )
        .unwrap();
        assert!(
            f.keypoints.len() > 150 && f.keypoints.len() <= 300,
            "{}",
            f.keypoints.len()
        );
        assert_eq!(f.keypoints.len(), f.descriptors.len());
        for k in &f.keypoints {
            assert!(k.x >= 0.0 && k.y >= 0.0 && k.x < 240.0 && k.y < 200.0);
        }
    }

    #[test]
    fn orientation_follows_rotation_and_descriptors_are_steered() {
        // A patch and the same patch rotated by 90 degrees (x, y) -> (h - 1 - y, x): the
        // orientation turns by pi / 2 and the steered descriptor stays close.
        let img = textured(120, 120);
        let rot = Image::from_fn(120, 120, 1, |x, y, _| img.get(y, 119 - x, 0));
        let (d, dr) = (img.data(), rot.data());
        let (x, y) = (60usize, 50usize);
        // (x, y) in img is (119 - y, x) in rot.
        let (xr, yr) = (119 - y, x);
        let a = orientation(d, 120, x, y);
        let b = orientation(dr, 120, xr, yr);
        let mut diff = (b - a - std::f32::consts::FRAC_PI_2).rem_euclid(2.0 * std::f32::consts::PI);
        if diff > std::f32::consts::PI {
            diff -= 2.0 * std::f32::consts::PI;
        }
        assert!(diff.abs() < 1e-3, "{a} {b}");
        let s = gaussian_blur(&img, 2.0, Padding::Reflect, Stop::never()).unwrap();
        let sr = gaussian_blur(&rot, 2.0, Padding::Reflect, Stop::never()).unwrap();
        let da = describe(s.data(), 120, x, y, a);
        let db = describe(sr.data(), 120, xr, yr, b);
        let other = describe(s.data(), 120, 30, 80, a);
        assert!(hamming(&da, &db) < 40, "{}", hamming(&da, &db));
        assert!(hamming(&da, &other) > 80, "{}", hamming(&da, &other));
    }

    /// The descriptor by its definition, one rotated pair at a time.
    fn describe_reference(s: &[f32], w: usize, x: usize, y: usize, angle: f32) -> Descriptor {
        let (sn, cs) = angle.sin_cos();
        let mut out = [0u64; 4];
        let at = |px: i8, py: i8| {
            let (px, py) = (f32::from(px), f32::from(py));
            let rx = (cs * px - sn * py).round() as isize;
            let ry = (sn * px + cs * py).round() as isize;
            s[(y as isize + ry) as usize * w + (x as isize + rx) as usize]
        };
        for (i, p) in pattern().iter().enumerate() {
            if at(p[0], p[1]) < at(p[2], p[3]) {
                out[i / 64] |= 1 << (i % 64);
            }
        }
        out
    }

    #[test]
    fn descriptor_equals_its_definition_on_every_tier() {
        let img = textured(61, 47);
        let (d, w) = (img.data(), 61);
        let mut r = Rng::new(4);
        for isa in crate::kernels::cpu::available() {
            for _ in 0..200 {
                let (x, y) = (14 + r.below(33), 14 + r.below(19));
                // Multiples of pi / 4 too, where rotated points land on exact halves.
                let angle = if r.below(4) == 0 {
                    (r.below(8) as f32 - 4.0) * std::f32::consts::FRAC_PI_4
                } else {
                    (r.uniform() as f32 * 2.0 - 1.0) * std::f32::consts::PI
                };
                let want = describe_reference(d, w, x, y, angle);
                assert_eq!(isa.run(|| describe(d, w, x, y, angle)), want, "{isa:?}");
            }
        }
    }

    fn bytes(img: &Image) -> Image8 {
        Image8::from_f32_rounded(img)
    }

    #[test]
    fn byte_orientation_equals_its_integer_definition_on_every_tier() {
        let mut r = Rng::new(11);
        // Noise at full range and a smooth texture, the smallest level a corner fits in
        // (33 x 33) and an odd size.
        for (w, h) in [(33, 33), (61, 47)] {
            let noise = Image8::from_vec(w, h, 1, (0..w * h).map(|_| r.below(256) as u8).collect())
                .unwrap();
            for img in [noise, bytes(&textured(w, h))] {
                let d = img.data();
                for isa in crate::kernels::cpu::available() {
                    for y in BORDER..h - BORDER {
                        for x in BORDER..w - BORDER {
                            let (mut m01, mut m10) = (0i64, 0i64);
                            for dy in -15i64..=15 {
                                for dx in -15i64..=15 {
                                    if dx * dx + dy * dy <= 15 * 15 + 15 {
                                        let v = i64::from(
                                            d[(y as i64 + dy) as usize * w
                                                + (x as i64 + dx) as usize],
                                        );
                                        m10 += dx * v;
                                        m01 += dy * v;
                                    }
                                }
                            }
                            let want = (m01 as f32).atan2(m10 as f32);
                            let got = isa.run(|| orientation8(d, w, x, y));
                            assert_eq!(got, want, "{isa:?} {w}x{h} ({x}, {y})");
                        }
                    }
                }
            }
        }
        // The float path on the same samples agrees up to its rounding.
        let img = bytes(&textured(61, 47));
        let f = img.to_f32();
        for (x, y) in [(16, 16), (30, 20), (44, 30)] {
            let (a, b) = (
                orientation8(img.data(), 61, x, y),
                orientation(f.data(), 61, x, y),
            );
            assert!((a - b).abs() < 1e-4, "{a} {b}");
        }
    }

    #[test]
    fn byte_descriptor_equals_its_definition_on_every_tier() {
        let img = bytes(&textured(61, 47));
        let f = img.to_f32();
        let mut r = Rng::new(5);
        for isa in crate::kernels::cpu::available() {
            for _ in 0..200 {
                let (x, y) = (14 + r.below(33), 14 + r.below(19));
                let angle = (r.uniform() as f32 * 2.0 - 1.0) * std::f32::consts::PI;
                // Bytes `k` and floats `k / 255` compare alike.
                let want = describe_reference(f.data(), 61, x, y, angle);
                assert_eq!(
                    isa.run(|| describe(img.data(), 61, x, y, angle)),
                    want,
                    "{isa:?}"
                );
            }
        }
    }

    #[test]
    fn byte_path_finds_the_float_paths_features() {
        // The same image as bytes and as floats: most keypoints coincide (within a pixel), with
        // close angles and descriptors; channels are averaged alike.
        let img = bytes(&textured(240, 200));
        let rgb = Image8::from_vec(
            240,
            200,
            3,
            img.data().iter().flat_map(|&v| [v, v, v]).collect(),
        )
        .unwrap();
        let params = OrbParams {
            max_features: 300,
            ..OrbParams::default()
        };
        let a = detect_and_describe8(&img, &params, Stop::never()).unwrap();
        assert_eq!(
            detect_and_describe8(&rgb, &params, Stop::never()).unwrap(),
            a
        );
        let b = detect_and_describe(&img.to_f32(), &params, Stop::never()).unwrap();
        assert!(a.keypoints.len() > 150 && a.keypoints.len() <= 300);
        assert_eq!(a.keypoints.len(), a.descriptors.len());
        let mut same = 0;
        for (k, d) in a.keypoints.iter().zip(&a.descriptors) {
            let twin = b.keypoints.iter().zip(&b.descriptors).find(|(q, _)| {
                q.level == k.level && (q.x - k.x).abs() < 1.0 && (q.y - k.y).abs() < 1.0
            });
            if let Some((q, e)) = twin
                && (q.angle - k.angle).abs() < 0.1
                && hamming(d, e) < 40
            {
                same += 1;
            }
        }
        assert!(
            same * 10 >= a.keypoints.len() * 7,
            "{same} of {}",
            a.keypoints.len()
        );
    }

    #[test]
    fn byte_path_on_flat_tiny_and_odd_images() {
        let p = OrbParams::default();
        let f = detect_and_describe8(&Image8::filled(100, 80, 1, 128), &p, Stop::never()).unwrap();
        assert!(f.keypoints.is_empty());
        for (w, h, c) in [(1, 1, 1), (5, 5, 3), (33, 34, 2), (34, 33, 4)] {
            let f = detect_and_describe8(&Image8::filled(w, h, c, 9), &p, Stop::never()).unwrap();
            assert!(f.keypoints.is_empty());
        }
        assert!(detect_and_describe8(&Image8::filled(0, 0, 1, 0), &p, Stop::never()).is_err());
        // The smallest level corners fit in, noise, odd sizes, the Harris detector too.
        let mut r = Rng::new(3);
        for (w, h) in [(34, 34), (67, 41)] {
            let img = Image8::from_vec(w, h, 1, (0..w * h).map(|_| r.below(256) as u8).collect())
                .unwrap();
            for detector in [Detector::Fast, Detector::Harris] {
                let q = OrbParams { detector, ..p };
                let f = detect_and_describe8(&img, &q, Stop::never()).unwrap();
                assert!(!f.keypoints.is_empty(), "{w}x{h} {detector:?}");
                for k in &f.keypoints {
                    assert!(k.x >= 0.0 && k.y >= 0.0 && k.x < w as f64 && k.y < h as f64);
                }
            }
        }
    }

    #[test]
    fn flat_and_tiny_images_have_no_features() {
        let f = detect_and_describe(
            &Image::filled(100, 80, 1, 0.5),
            &OrbParams::default(),
            Stop::never(),
        )
        .unwrap();
        assert!(f.keypoints.is_empty());
        let f = detect_and_describe(
            &Image::filled(5, 5, 3, 0.5),
            &OrbParams::default(),
            Stop::never(),
        )
        .unwrap();
        assert!(f.keypoints.is_empty());
    }
}

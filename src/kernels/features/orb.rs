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
use super::harris::{harris_at, harris_corners};
use crate::kernels::cpu::Isa;
use crate::kernels::filter::gaussian::gaussian_blur;
use crate::kernels::geometry::rng::Rng;
use crate::kernels::range::Range;
use crate::kernels::warp::{Interpolation, resize};
use crate::kernels::{Image, KernelError, Padding, Stop};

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
fn describe(s: &[f32], w: usize, x: usize, y: usize, angle: f32) -> Descriptor {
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

/// The features of one pyramid level.
fn level_features(
    level: &Image,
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
    let mut corners: Vec<Corner> = match params.detector {
        Detector::Fast => fast_corners(level, params.fast_threshold, BORDER, stop)?,
        Detector::Harris => harris_corners(level, 7, 0.04, params.harris_quality, BORDER, stop)?,
    };
    let d = level.data();
    if corners.len() > 2 * budget {
        corners.select_nth_unstable_by(2 * budget, |a, b| b.score.total_cmp(&a.score));
        corners.truncate(2 * budget);
    }
    let mut ranked: Vec<(Corner, f32)> = corners
        .par_iter()
        .map(|c| (*c, harris_at(d, w, c.x, c.y, 7, 0.04)))
        .collect();
    ranked.sort_by(|a, b| {
        b.1.total_cmp(&a.1)
            .then((a.0.y, a.0.x).cmp(&(b.0.y, b.0.x)))
    });
    ranked.truncate(budget);
    let smooth = gaussian_blur(level, 2.0, Padding::Reflect, stop)?;
    let s = smooth.data();
    let out: Vec<(Keypoint, Descriptor)> = ranked
        .par_iter()
        .map(|&(c, response)| {
            Isa::Avx2.run(
                #[inline(always)]
                || keypoint(d, s, w, c, response, (l, scale), params.subpixel),
            )
        })
        .collect();
    let (keypoints, descriptors) = out.into_iter().unzip();
    Ok(Features {
        keypoints,
        descriptors,
    })
}

/// The keypoint and descriptor of corner `c` of level `l` (image `d`, smoothed `s`, width `w`)
/// with Harris `response` (see [`level_features`]).
#[inline(always)]
fn keypoint(
    d: &[f32],
    s: &[f32],
    w: usize,
    c: Corner,
    response: f32,
    (l, scale): (usize, (f64, f64)),
    subpixel: bool,
) -> (Keypoint, Descriptor) {
    let (mut fx, mut fy) = (c.x as f64, c.y as f64);
    if subpixel {
        let hr = |x: usize, y: usize| harris_at(d, w, x, y, 7, 0.04);
        fx += vertex(hr(c.x - 1, c.y), response, hr(c.x + 1, c.y));
        fy += vertex(hr(c.x, c.y - 1), response, hr(c.x, c.y + 1));
    }
    let angle = orientation(d, w, c.x, c.y);
    let kp = Keypoint {
        x: (fx + 0.5) * scale.0 - 0.5,
        y: (fy + 0.5) * scale.1 - 0.5,
        angle,
        response,
        level: l,
        scale: scale.0 as f32,
    };
    (kp, describe(s, w, c.x, c.y, angle))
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
    // Pyramid, each level from the one before.
    let mut levels = vec![gray];
    for _ in 1..params.levels {
        let prev = levels.last().expect("level 0 exists");
        let f = params.scale_factor.powi(levels.len() as i32);
        let (w, h) = (
            (levels[0].width() as f64 / f).round() as usize,
            (levels[0].height() as f64 / f).round() as usize,
        );
        if w <= 2 * BORDER + 1 || h <= 2 * BORDER + 1 {
            break;
        }
        let next = resize(prev, w, h, Interpolation::Area, stop)?;
        levels.push(next);
    }
    // Budget per level, proportional to area (OpenCV's split).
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
    let (w0, h0) = (levels[0].width() as f64, levels[0].height() as f64);
    let per: Vec<Features> = levels
        .par_iter()
        .enumerate()
        .map(|(l, img)| {
            let scale = (w0 / img.width() as f64, h0 / img.height() as f64);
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

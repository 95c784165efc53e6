//! Lambertian photometric stereo with per-pixel light selection, and light calibration from a
//! chrome ball.
//!
//! # Model
//! Under `k` distant lights of unit directions `l_i` (rows of `L`, the frame of
//! [`super`]: x right, y up, z towards the camera) and unit intensity, a Lambertian pixel of
//! albedo `rho` and unit normal `n` reads `I_i = rho max(0, l_i . n)`. Where every used light is
//! in front of the surface, `I = L b` with `b = rho n`, and the least-squares estimate over the
//! usable lights `S` is
//!
//! `b = argmin sum_{i in S} (l_i . b - I_i)^2 = (L_S^T L_S)^-1 L_S^T I_S`,
//!
//! `rho = |b|`, `n = b / |b|`.
//!
//! # Light selection
//! Per pixel, image `i` is usable when its sample is finite and `shadow <= I_i <= saturation`:
//! samples below `shadow` are taken as (attached or cast) shadow, where `max(0, .)` clipped the
//! model; samples above `saturation` as clipped by the sensor. A pixel with fewer than 3 usable
//! lights, or whose usable lights are (nearly) coplanar (`sigma_min / sigma_max` of `L_S` below
//! [`MIN_CONDITION`]), is invalid: NaN normal and albedo. Pixels outside the mask are invalid too.
//!
//! Specular highlights lie above the Lambertian fit: with `outlier > 0`, the sample furthest
//! above the fit is dropped while its residual exceeds `outlier * rho`, and the rest refitted
//! (keeping at least half of the usable lights and at least 3).
//!
//! # Robust refinement
//! With `robust_scale = c > 0`, the fit over the remaining lights is then refined by
//! iteratively reweighted least squares with Cauchy weights
//!
//! `b <- argmin sum_{i in S} w_i (l_i . b - I_i)^2`, `w_i = 1 / (1 + (r_i / (c rho))^2)`,
//! `r_i = I_i - l_i . b`, `rho = |b|` of the previous iterate,
//!
//! (at most [`IRLS_ITERATIONS`] rounds, stopping when `b` moves by less than `1e-6 rho`). It
//! minimises `sum log(1 + (r_i / (c rho))^2)`, which grows only logarithmically for samples that
//! the Lambertian model does not explain (dark or bright: near-terminator "wrap", cast shadow
//! above `shadow`, gloss, dirt), so that a few such lights no longer tilt the normal, while on
//! Lambertian samples (`|r_i| << c rho`) it is the plain least squares. The weights never reach
//! 0, so the weighted system keeps the rank of `L_S`.
//!
//! The pseudo-inverse `(L_S^T L_S)^-1 L_S^T` depends only on the subset `S`: it is computed once
//! per distinct subset (a bitmask of at most [`MAX_IMAGES`] lights) and cached per worker, so a
//! pixel costs one 3 x k product; the all-lights solver is built before the rows run.

use std::collections::HashMap;

use nalgebra::{Matrix3, SymmetricEigen};
use rayon::prelude::*;

use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Fewest images (lights).
pub const MIN_IMAGES: usize = 3;
/// Most images (lights): subsets are 64-bit masks.
pub const MAX_IMAGES: usize = 64;
/// Accepted length of a light direction; a light inside is normalised, one outside refused.
pub const LIGHT_NORM: Range = Range::closed(0.99, 1.01);
/// Accepted `shadow` threshold (samples below it are excluded; 0 keeps every sample >= 0).
pub const SHADOW: Range = Range::closed(0.0, 1e6);
/// Accepted `saturation` threshold (samples above it are excluded).
pub const SATURATION: Range = Range::positive(1e6);
/// Accepted `outlier` threshold, relative to the albedo (0 = no outlier rejection).
pub const OUTLIER: Range = Range::closed(0.0, 10.0);
/// Accepted `robust_scale`, relative to the albedo (0 = no robust refinement).
pub const ROBUST_SCALE: Range = Range::closed(0.0, 10.0);
/// Most rounds of the Cauchy reweighting (see the module documentation).
pub const IRLS_ITERATIONS: usize = 10;
/// Smallest `sigma_min / sigma_max` of a light matrix that counts as full rank.
pub const MIN_CONDITION: f64 = 1e-3;

/// Settings of [`photometric_stereo`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhotometricParams {
    /// Samples below this are shadow and excluded, in [`SHADOW`] (default 0.02, about 5 levels
    /// of an 8-bit image).
    pub shadow: f32,
    /// Samples above this are saturated and excluded, in [`SATURATION`] (default 0.99: an
    /// 8-bit image's top 2 levels).
    pub saturation: f32,
    /// Outlier (specular highlight) rejection, in [`OUTLIER`]: while the sample furthest above
    /// the fit exceeds it by more than `outlier * rho`, drop it and refit, keeping at least half
    /// of the usable lights and at least 3 (0 = off; default 0.05).
    pub outlier: f32,
    /// Scale `c` of the Cauchy reweighting, relative to the albedo, in [`ROBUST_SCALE`]: after
    /// light selection and outlier rejection, the fit is refined by iteratively reweighted least
    /// squares with weights `1 / (1 + (r_i / (c rho))^2)` (see the module documentation; 0 = off;
    /// default 0.02, i.e. residuals beyond 2 % of the albedo count less and less).
    pub robust_scale: f32,
}

impl Default for PhotometricParams {
    fn default() -> Self {
        Self {
            shadow: 0.02,
            saturation: 0.99,
            outlier: 0.05,
            robust_scale: 0.02,
        }
    }
}

/// The Cauchy-reweighted refinement of `b` over the lights in `used` (see the module
/// documentation): `samples[i]` lit by `lights[i]`, scale `c` relative to `|b|`.
fn cauchy_refine(
    lights: &[[f64; 3]],
    samples: &[f32],
    used: impl Fn(usize) -> bool,
    c: f64,
    mut b: [f64; 3],
) -> [f64; 3] {
    for _ in 0..IRLS_ITERATIONS {
        let rho = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        let scale = c * rho;
        if !scale.is_finite() || scale <= 0.0 {
            break;
        }
        let mut a = Matrix3::<f64>::zeros();
        let mut rhs = nalgebra::Vector3::<f64>::zeros();
        for (i, l) in lights.iter().enumerate() {
            if !used(i) {
                continue;
            }
            let v = f64::from(samples[i]);
            let r = (v - (l[0] * b[0] + l[1] * b[1] + l[2] * b[2])) / scale;
            let w = 1.0 / (1.0 + r * r);
            let lv = nalgebra::Vector3::new(l[0], l[1], l[2]);
            a += w * lv * lv.transpose();
            rhs += (w * v) * lv;
        }
        let Some(ch) = a.cholesky() else { break };
        let nb = ch.solve(&rhs);
        let step =
            ((nb[0] - b[0]).powi(2) + (nb[1] - b[1]).powi(2) + (nb[2] - b[2]).powi(2)).sqrt();
        if !(nb[0].is_finite() && nb[1].is_finite() && nb[2].is_finite()) {
            break;
        }
        b = [nb[0], nb[1], nb[2]];
        if step <= 1e-6 * rho {
            break;
        }
    }
    b
}

/// The result of [`photometric_stereo`].
#[derive(Clone, Debug, PartialEq)]
pub struct PhotometricStereo {
    /// Unit normals, 3 channels `(x, y, z)` in the frame of [`super`]; NaN where invalid.
    pub normals: Image,
    /// Albedo `rho = |b|` (in the images' units for unit-intensity lights); NaN where invalid.
    pub albedo: Image,
    /// Whether each pixel (row-major) got a normal.
    pub valid: Vec<bool>,
}

/// Singular-value ratio `sigma_min / sigma_max` of the matrix whose Gram matrix is `a`.
fn condition(a: &Matrix3<f64>) -> f64 {
    let e = SymmetricEigen::new(*a).eigenvalues;
    let (lo, hi) = e.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    if hi <= 0.0 || !lo.is_finite() {
        return 0.0;
    }
    (lo.max(0.0) / hi).sqrt()
}

/// Validates light directions: finite, length in [`LIGHT_NORM`] (then normalised), not coplanar.
/// Errors name `lights[i]` or `lights`.
pub fn check_lights(lights: &[[f32; 3]]) -> Result<Vec<[f64; 3]>, KernelError> {
    let mut out = Vec::with_capacity(lights.len());
    for (i, l) in lights.iter().enumerate() {
        let v = l.map(f64::from);
        if v.iter().any(|c| !c.is_finite()) {
            return Err(KernelError::invalid(
                format!("lights[{i}]"),
                "must be finite",
            ));
        }
        let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if !LIGHT_NORM.contains(norm) {
            return Err(KernelError::invalid(
                format!("lights[{i}]"),
                format!("must be a unit vector (length in {LIGHT_NORM}), got length {norm:.6}"),
            ));
        }
        out.push(v.map(|c| c / norm));
    }
    if out.len() >= 3 {
        let c = condition(&gram(&out, u64::MAX));
        if c < MIN_CONDITION {
            return Err(KernelError::invalid(
                "lights",
                format!(
                    "are coplanar (rank-deficient): sigma_min / sigma_max of the light matrix is {c:.2e}, below {MIN_CONDITION:e}; normals cannot be recovered"
                ),
            ));
        }
    }
    Ok(out)
}

/// `L_S^T L_S` over the lights whose bit is set in `subset`.
fn gram(lights: &[[f64; 3]], subset: u64) -> Matrix3<f64> {
    let mut a = Matrix3::zeros();
    for (i, l) in lights.iter().enumerate() {
        if subset >> i & 1 == 1 {
            for r in 0..3 {
                for c in 0..3 {
                    a[(r, c)] += l[r] * l[c];
                }
            }
        }
    }
    a
}

/// The columns of `(L_S^T L_S)^-1 L_S^T` (zero for lights outside `S`), or `None` when `S` has
/// fewer than 3 lights or is ill-conditioned.
fn solver(lights: &[[f64; 3]], subset: u64) -> Option<Vec<[f32; 3]>> {
    if subset.count_ones() < 3 {
        return None;
    }
    let a = gram(lights, subset);
    if condition(&a) < MIN_CONDITION {
        return None;
    }
    let inv = a.try_inverse()?;
    Some(
        lights
            .iter()
            .enumerate()
            .map(|(i, l)| {
                if subset >> i & 1 == 1 {
                    let v = inv * nalgebra::Vector3::new(l[0], l[1], l[2]);
                    [v[0] as f32, v[1] as f32, v[2] as f32]
                } else {
                    [0.0; 3]
                }
            })
            .collect(),
    )
}

/// Checks a list of images for [`photometric_stereo`]-like kernels: count in
/// [`MIN_IMAGES`]..=[`MAX_IMAGES`], one channel, one size. Returns `(w, h)`.
pub fn check_images(images: &[Image]) -> Result<(usize, usize), KernelError> {
    if images.len() < MIN_IMAGES || images.len() > MAX_IMAGES {
        return Err(KernelError::invalid(
            "images",
            format!(
                "must hold {MIN_IMAGES} to {MAX_IMAGES} images, got {}",
                images.len()
            ),
        ));
    }
    let (w, h) = images[0].dims();
    for (i, img) in images.iter().enumerate() {
        if img.dims() != (w, h) {
            return Err(KernelError::invalid(
                format!("images[{i}]"),
                format!(
                    "must be the size of images[0] ({w} x {h}), got {} x {}",
                    img.width(),
                    img.height()
                ),
            ));
        }
        if img.channels() != 1 {
            return Err(KernelError::invalid(
                format!("images[{i}]"),
                format!("must have 1 channel, got {}", img.channels()),
            ));
        }
    }
    Ok((w, h))
}

/// Photometric stereo (see the module documentation): `images[i]` (one channel each, one size)
/// lit by `lights[i]`; `mask` (row-major, `true` = object) limits the pixels solved.
pub fn photometric_stereo(
    images: &[Image],
    lights: &[[f32; 3]],
    mask: Option<&[bool]>,
    params: &PhotometricParams,
    stop: Stop<'_>,
) -> Result<PhotometricStereo, KernelError> {
    let (w, h) = check_images(images)?;
    if lights.len() != images.len() {
        return Err(KernelError::invalid(
            "lights",
            format!(
                "must hold one direction per image ({}), got {}",
                images.len(),
                lights.len()
            ),
        ));
    }
    let lights = check_lights(lights)?;
    SHADOW.check("shadow", params.shadow)?;
    SATURATION.check("saturation", params.saturation)?;
    OUTLIER.check("outlier", params.outlier)?;
    ROBUST_SCALE.check("robust_scale", params.robust_scale)?;
    if params.shadow >= params.saturation {
        return Err(KernelError::invalid(
            "shadow",
            format!(
                "must be below saturation ({}), got {}",
                params.saturation, params.shadow
            ),
        ));
    }
    if let Some(m) = mask
        && m.len() != w * h
    {
        return Err(KernelError::invalid(
            "mask",
            format!("must be {w} x {h}, holds {} pixels", m.len()),
        ));
    }
    let k = images.len();
    let all = if k == 64 { u64::MAX } else { (1u64 << k) - 1 };
    let full = solver(&lights, all);
    let (lo, hi) = (params.shadow, params.saturation);
    let lights_f32: Vec<[f32; 3]> = lights.iter().map(|l| l.map(|c| c as f32)).collect();
    let mut normals = Image::filled(w, h, 3, f32::NAN);
    let mut albedo = Image::filled(w, h, 1, f32::NAN);
    normals
        .data_mut()
        .par_chunks_mut(3 * w)
        .zip(albedo.data_mut().par_chunks_mut(w))
        .enumerate()
        .try_for_each_init(
            HashMap::<u64, Option<Vec<[f32; 3]>>>::new,
            |cache, (y, (nrow, arow))| {
                stop.check()?;
                let mut samples = vec![0.0f32; k];
                for x in 0..w {
                    let p = y * w + x;
                    if mask.is_some_and(|m| !m[p]) {
                        continue;
                    }
                    let mut bits = 0u64;
                    for (i, img) in images.iter().enumerate() {
                        let v = img.data()[p];
                        samples[i] = v;
                        if v >= lo && v <= hi {
                            bits |= 1 << i;
                        }
                    }
                    let solve = |bits: u64, cache: &mut HashMap<u64, Option<Vec<[f32; 3]>>>| {
                        let cols = if bits == all {
                            full.as_deref()
                        } else {
                            cache
                                .entry(bits)
                                .or_insert_with(|| solver(&lights, bits))
                                .as_deref()
                        }?;
                        let mut b = [0.0f32; 3];
                        for (i, c) in cols.iter().enumerate() {
                            if bits >> i & 1 == 1 {
                                let v = samples[i];
                                b[0] += c[0] * v;
                                b[1] += c[1] * v;
                                b[2] += c[2] * v;
                            }
                        }
                        Some(b)
                    };
                    let Some(mut b) = solve(bits, cache) else {
                        continue;
                    };
                    // Outliers (specular highlights): drop the sample furthest above the fit
                    // while it exceeds `outlier * rho` and enough lights remain.
                    if params.outlier > 0.0 {
                        let keep = (bits.count_ones() as usize).div_ceil(2).max(3);
                        while (bits.count_ones() as usize) > keep {
                            let rho = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
                            let mut worst = (params.outlier * rho, usize::MAX);
                            for (i, l) in lights_f32.iter().enumerate() {
                                if bits >> i & 1 == 1 {
                                    let r = samples[i] - (b[0] * l[0] + b[1] * l[1] + b[2] * l[2]);
                                    if r > worst.0 {
                                        worst = (r, i);
                                    }
                                }
                            }
                            if worst.1 == usize::MAX {
                                break;
                            }
                            let fewer = bits & !(1u64 << worst.1);
                            match solve(fewer, cache) {
                                Some(nb) => {
                                    bits = fewer;
                                    b = nb;
                                }
                                None => break,
                            }
                        }
                    }
                    if params.robust_scale > 0.0 {
                        let nb = cauchy_refine(
                            &lights,
                            &samples,
                            |i| bits >> i & 1 == 1,
                            f64::from(params.robust_scale),
                            b.map(f64::from),
                        );
                        b = nb.map(|c| c as f32);
                    }
                    let rho = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
                    if rho > 0.0 && rho.is_finite() {
                        nrow[3 * x..3 * x + 3].copy_from_slice(&b.map(|c| c / rho));
                        arow[x] = rho;
                    }
                }
                Ok::<(), KernelError>(())
            },
        )?;
    let valid = albedo.data().iter().map(|v| v.is_finite()).collect();
    Ok(PhotometricStereo {
        normals,
        albedo,
        valid,
    })
}

/// The slow reference of [`photometric_stereo`]: per pixel, the usable lights' normal equations
/// formed and solved from scratch (no cache), for tests.
pub fn photometric_stereo_reference(
    images: &[Image],
    lights: &[[f32; 3]],
    params: &PhotometricParams,
) -> (Vec<[f64; 3]>, Vec<f64>) {
    let (w, h) = images[0].dims();
    let lights: Vec<[f64; 3]> = lights
        .iter()
        .map(|l| {
            let v = l.map(f64::from);
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|c| c / n)
        })
        .collect();
    let mut normals = vec![[f64::NAN; 3]; w * h];
    let mut albedo = vec![f64::NAN; w * h];
    // The normal equations over the lights in `used`, solved from scratch.
    let fit = |p: usize, used: &[bool]| -> Option<nalgebra::Vector3<f64>> {
        let mut a = Matrix3::<f64>::zeros();
        let mut rhs = nalgebra::Vector3::<f64>::zeros();
        for ((img, l), &u) in images.iter().zip(&lights).zip(used) {
            if u {
                let lv = nalgebra::Vector3::new(l[0], l[1], l[2]);
                a += lv * lv.transpose();
                rhs += lv * f64::from(img.data()[p]);
            }
        }
        if used.iter().filter(|&&u| u).count() < 3 || condition(&a) < MIN_CONDITION {
            return None;
        }
        a.try_inverse().map(|i| i * rhs)
    };
    for p in 0..w * h {
        let mut used: Vec<bool> = images
            .iter()
            .map(|img| {
                let v = img.data()[p];
                v >= params.shadow && v <= params.saturation
            })
            .collect();
        let Some(mut b) = fit(p, &used) else { continue };
        let keep = used.iter().filter(|&&u| u).count().div_ceil(2).max(3);
        while params.outlier > 0.0 && used.iter().filter(|&&u| u).count() > keep {
            let residual = |i: usize| {
                let l = lights[i];
                f64::from(images[i].data()[p]) - (b[0] * l[0] + b[1] * l[1] + b[2] * l[2])
            };
            let worst = (0..lights.len())
                .filter(|&i| used[i])
                .max_by(|&i, &j| residual(i).total_cmp(&residual(j)));
            let Some(i) = worst else { break };
            // Compared as the fast path does, in f32.
            if (residual(i) as f32) <= params.outlier * b.norm() as f32 {
                break;
            }
            used[i] = false;
            match fit(p, &used) {
                Some(nb) => b = nb,
                None => {
                    used[i] = true;
                    break;
                }
            }
        }
        // Cauchy IRLS, formed from scratch each round.
        if params.robust_scale > 0.0 {
            let c = f64::from(params.robust_scale);
            for _ in 0..IRLS_ITERATIONS {
                let rho = b.norm();
                let mut a = Matrix3::<f64>::zeros();
                let mut rhs = nalgebra::Vector3::<f64>::zeros();
                for (i, l) in lights.iter().enumerate() {
                    if used[i] {
                        let lv = nalgebra::Vector3::new(l[0], l[1], l[2]);
                        let v = f64::from(images[i].data()[p]);
                        let u = (v - lv.dot(&b)) / (c * rho);
                        let w = 1.0 / (1.0 + u * u);
                        a += w * lv * lv.transpose();
                        rhs += w * v * lv;
                    }
                }
                let Some(nb) = a.try_inverse().map(|i| i * rhs) else {
                    break;
                };
                let step = (nb - b).norm();
                b = nb;
                if step <= 1e-6 * rho {
                    break;
                }
            }
        }
        let rho = b.norm();
        if rho > 0.0 {
            normals[p] = [b[0] / rho, b[1] / rho, b[2] / rho];
            albedo[p] = rho;
        }
    }
    (normals, albedo)
}

/// A mirror sphere in an image: centre `(x, y)` in pixel coordinates (x right, y down, origin
/// the centre of the top-left pixel) and radius in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChromeBall {
    /// Centre `[x, y]`, pixels.
    pub center: [f64; 2],
    /// Radius, pixels.
    pub radius: f64,
}

/// Accepted chrome-ball radius in pixels.
pub const BALL_RADIUS: Range = Range::above(2.0, 1e5);
/// Accepted `highlight` fraction: pixels of the ball at least this fraction of its brightest
/// sample form the highlight.
pub const HIGHLIGHT: Range = Range::above(0.0, 1.0);

impl ChromeBall {
    /// The disc that best matches a binary mask: its centroid and the radius of a disc of the
    /// same area, `sqrt(area / pi)`.
    pub fn from_mask(mask: &[bool], w: usize) -> Result<Self, KernelError> {
        let (mut n, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
        for (p, &m) in mask.iter().enumerate() {
            if m {
                n += 1.0;
                sx += (p % w) as f64;
                sy += (p / w) as f64;
            }
        }
        if n < 16.0 {
            return Err(KernelError::invalid(
                "mask",
                format!("holds {n} pixels: too few for a chrome ball"),
            ));
        }
        Ok(Self {
            center: [sx / n, sy / n],
            radius: (n / std::f64::consts::PI).sqrt(),
        })
    }
}

/// Light directions from images of a mirror (chrome) ball, one per image.
///
/// In each image the highlight is the set of pixels inside the ball (within 0.98 of its radius)
/// at least `highlight` times the brightest such sample; its intensity-weighted centroid
/// `(u, v)` gives the sphere normal `n = ((u - cx)/r, -(v - cy)/r, sqrt(1 - ...))` (y up), and
/// the light is the mirror reflection of the viewing direction `v = (0, 0, 1)` about it,
/// `l = 2 (n . v) n - v = (2 n_z n_x, 2 n_z n_y, 2 n_z^2 - 1)`.
pub fn calibrate_lights(
    images: &[Image],
    ball: &ChromeBall,
    highlight: f32,
) -> Result<Vec<[f64; 3]>, KernelError> {
    let (w, h) = check_images(images)?;
    HIGHLIGHT.check("highlight", highlight)?;
    BALL_RADIUS.check("radius", ball.radius)?;
    let [cx, cy] = ball.center;
    if !(cx.is_finite() && cy.is_finite()) {
        return Err(KernelError::invalid("center", "must be finite"));
    }
    let r = ball.radius;
    let x0 = (cx - r).floor().max(0.0) as usize;
    let y0 = (cy - r).floor().max(0.0) as usize;
    let x1 = ((cx + r).ceil().max(0.0) as usize).min(w.saturating_sub(1));
    let y1 = ((cy + r).ceil().max(0.0) as usize).min(h.saturating_sub(1));
    if x0 > x1 || y0 > y1 || cx + r < 0.0 || cy + r < 0.0 {
        return Err(KernelError::invalid(
            "center",
            format!("the ball lies outside the {w} x {h} images"),
        ));
    }
    let inside = |x: usize, y: usize| {
        let (dx, dy) = (x as f64 - cx, y as f64 - cy);
        dx * dx + dy * dy <= (0.98 * r) * (0.98 * r)
    };
    images
        .iter()
        .enumerate()
        .map(|(i, img)| {
            let mut peak = f32::NEG_INFINITY;
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let v = img.get(x, y, 0);
                    if inside(x, y) && v.is_finite() {
                        peak = peak.max(v);
                    }
                }
            }
            if peak.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                return Err(KernelError::invalid(
                    format!("images[{i}]"),
                    "has no highlight on the ball (no positive sample inside it)",
                ));
            }
            let t = highlight * peak;
            let (mut sw, mut su, mut sv) = (0.0f64, 0.0f64, 0.0f64);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let v = img.get(x, y, 0);
                    if inside(x, y) && v >= t {
                        let wt = f64::from(v);
                        sw += wt;
                        su += wt * x as f64;
                        sv += wt * y as f64;
                    }
                }
            }
            let nx = (su / sw - cx) / r;
            let ny = -(sv / sw - cy) / r;
            let nz = (1.0 - nx * nx - ny * ny).max(0.0).sqrt();
            let l = [2.0 * nz * nx, 2.0 * nz * ny, 2.0 * nz * nz - 1.0];
            let norm = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            Ok(l.map(|c| c / norm))
        })
        .collect()
}

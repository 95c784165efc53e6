//! Two images registered by their features: detect and describe both (ORB-style, see
//! [`crate::kernels::features::orb`]), match descriptors (ratio test, cross-check), fit the
//! model robustly ([`fit`]); for a homography, re-measure every inlier by patch alignment
//! ([`super::refine`]) and refit on the refined positions (two rounds).
//!
//! `a` is the source and `b` the destination: the matrix maps positions of `a` to `b`
//! (`b ~ H a`, or `b^T F a = 0`).

use nalgebra::Matrix3;

use super::refine::{RefineParams, refine_matches};
use super::{FitParams, FitResult, Model, Point, fit};
use crate::kernels::features::orb::{detect_and_describe8, gray_mean8};
use crate::kernels::features::{
    Features, MatchParams, OrbParams, detect_and_describe, match_descriptors,
};
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Settings of [`match_images`].
#[derive(Clone, Debug, PartialEq)]
pub struct ImageMatchParams {
    /// Detection and description (default 4000 features).
    pub features: OrbParams,
    /// Descriptor matching.
    pub matching: MatchParams,
    /// The robust fit (default homography, RANSAC, 3 px).
    pub fit: FitParams,
    /// Sub-pixel refinement of a homography's inliers (`None`: the matched keypoints as found).
    pub refine: Option<RefineParams>,
}

impl Default for ImageMatchParams {
    fn default() -> Self {
        Self {
            features: OrbParams {
                max_features: 4000,
                ..OrbParams::default()
            },
            matching: MatchParams::default(),
            fit: FitParams::default(),
            refine: Some(RefineParams::default()),
        }
    }
}

/// What [`match_images`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageMatch {
    /// Keypoints found in `a`.
    pub keypoints_a: usize,
    /// Keypoints found in `b`.
    pub keypoints_b: usize,
    /// Matched positions `(in a, in b)` after the ratio test and cross-check.
    pub matches: Vec<(Point, Point)>,
    /// The robust fit on `matches` (its inliers index `matches`).
    pub fit: FitResult,
}

/// Registers `a` to `b` (module docs). Errors name `image_a` / `image_b`: no features, too few
/// matches for the model, no consensus.
pub fn match_images(
    a: &Image,
    b: &Image,
    params: &ImageMatchParams,
    stop: Stop<'_>,
) -> Result<ImageMatch, KernelError> {
    let (fa, fb) = rayon::join(
        || detect_and_describe(a, &params.features, stop),
        || detect_and_describe(b, &params.features, stop),
    );
    match_features(a, b, &fa?, &fb?, params, stop)
}

/// [`match_images`] of two 8-bit images: the features found on bytes
/// ([`detect_and_describe8`]), the refinement on their channel means as floats (`k / 255`).
pub fn match_images8(
    a: &Image8,
    b: &Image8,
    params: &ImageMatchParams,
    stop: Stop<'_>,
) -> Result<ImageMatch, KernelError> {
    let (ga, gb) = rayon::join(|| gray_mean8(a), || gray_mean8(b));
    let (ga, gb) = (ga?, gb?);
    let (fa, fb) = rayon::join(
        || detect_and_describe8(&ga, &params.features, stop),
        || detect_and_describe8(&gb, &params.features, stop),
    );
    let (fa, fb) = (fa?, fb?);
    match_features(&ga.to_f32(), &gb.to_f32(), &fa, &fb, params, stop)
}

/// [`match_images`] from features already found (`fa` in `a`, `fb` in `b`, by any detector of
/// the same kind): matching, robust fit and refinement (`params.features` is not used).
pub fn match_features(
    a: &Image,
    b: &Image,
    fa: &Features,
    fb: &Features,
    params: &ImageMatchParams,
    stop: Stop<'_>,
) -> Result<ImageMatch, KernelError> {
    for (f, field) in [(fa, "image_a"), (fb, "image_b")] {
        if f.keypoints.is_empty() {
            return Err(KernelError::invalid(
                field,
                "no features found (a flat or tiny image)",
            ));
        }
    }
    stop.check()?;
    let m = match_descriptors(&fa.descriptors, &fb.descriptors, &params.matching);
    let matches: Vec<(Point, Point)> = m
        .iter()
        .map(|m| {
            let (p, q) = (fa.keypoints[m.a], fb.keypoints[m.b]);
            ([p.x, p.y], [q.x, q.y])
        })
        .collect();
    let need = params.fit.model.min_points();
    if matches.len() < need.max(params.fit.min_inliers.unwrap_or(0)) {
        return Err(KernelError::invalid(
            "image_b",
            format!(
                "only {} matches between image_a and image_b, the {} needs {need}",
                matches.len(),
                params.fit.model.name()
            ),
        ));
    }
    let src: Vec<Point> = matches.iter().map(|m| m.0).collect();
    let dst: Vec<Point> = matches.iter().map(|m| m.1).collect();
    let fit = fit(&src, &dst, &params.fit, stop).map_err(|e| match e {
        KernelError::Invalid { message, .. } => KernelError::invalid(
            "image_b",
            format!(
                "no {} between image_a and image_b: {message}",
                params.fit.model.name()
            ),
        ),
        e => e,
    })?;
    let fit = match params.refine {
        Some(r) if params.fit.model == Model::Homography => {
            refine_fit(a, b, &matches, fit, &params.fit, &r, stop)?
        }
        _ => fit,
    };
    Ok(ImageMatch {
        keypoints_a: fa.keypoints.len(),
        keypoints_b: fb.keypoints.len(),
        matches,
        fit,
    })
}

/// Rounds of re-measurement and refit in [`refine_fit`].
const REFINE_ROUNDS: usize = 2;

/// RANSAC threshold of [`refine_fit`]'s refits on re-measured matches, px (at most the fit's
/// own): about five times the re-measured positions' error on real pairs (0.2-0.3 px), so a
/// correct match is kept and a match the first fit admitted only through its slack is not.
const REFINED_THRESHOLD: f64 = 1.5;

/// The homography `fit` re-estimated from the matches re-measured in `b` ([`super::refine`]).
///
/// Each round re-measures every match (not only the fit's inliers: a match rejected by a
/// slightly wrong matrix comes back) under the current matrix: the position in `a` is kept, its
/// image in `b` measured by patch alignment. The matrix is then refitted robustly on the
/// re-measured matches: RANSAC (the fit's seed and confidence) with the threshold
/// [`REFINED_THRESHOLD`], then least squares and Levenberg-Marquardt on its inliers (see
/// [`fit`]). The fit on the matches as found needs a threshold wide enough for their
/// quantisation (half a pyramid level's pixel), which can also admit a few wrong matches
/// that tilt its matrix by pixels; the re-measured correct matches agree to a fraction of a
/// pixel, so the tight refit sets the wrong ones aside instead of trimming around a tilted
/// matrix (which kept the wrong matches and cut correct ones: graf 1 -> 3 drifted from 3.8 to
/// 7 px at some feature counts). Inliers are then the matches (as found) within the fit's
/// threshold of the final matrix, `rms` the transfer error of the re-measured matches kept.
/// The fit is returned unchanged when no refit reaches `max(8, inliers / 4)` matches.
fn refine_fit(
    a: &Image,
    b: &Image,
    matches: &[(Point, Point)],
    fit: FitResult,
    params: &FitParams,
    refine: &RefineParams,
    stop: Stop<'_>,
) -> Result<FitResult, KernelError> {
    let gray = |img: &Image| {
        if img.channels() == 1 {
            img.clone()
        } else {
            img.to_gray_mean()
        }
    };
    let (ga, gb) = rayon::join(|| gray(a), || gray(b));
    let src: Vec<Point> = matches.iter().map(|m| m.0).collect();
    let refit = FitParams {
        robust: super::Robust::Ransac,
        threshold: REFINED_THRESHOLD.min(params.threshold),
        min_inliers: Some(8.max(fit.inliers.len() / 4)),
        refine: true,
        ..params.clone()
    };
    let (mut matrix, mut rms) = (fit.matrix, None);
    for _ in 0..REFINE_ROUNDS {
        stop.check()?;
        let refined = refine_matches(&ga, &gb, &matrix, &src, refine);
        let (s, d): (Vec<Point>, Vec<Point>) = src
            .iter()
            .zip(&refined)
            .filter_map(|(p, q)| q.map(|q| (*p, q)))
            .unzip();
        let next = match super::fit(&s, &d, &refit, stop) {
            Ok(next) => next,
            Err(KernelError::Cancelled) => return Err(KernelError::Cancelled),
            Err(_) => break,
        };
        rms = Some(next.rms);
        if next.matrix == matrix {
            break;
        }
        matrix = next.matrix;
    }
    let Some(rms) = rms else {
        return Ok(fit);
    };
    let inliers = matches
        .iter()
        .enumerate()
        .filter(|(_, (p, q))| {
            transfer(&matrix, *p)
                .is_some_and(|t| (t[0] - q[0]).hypot(t[1] - q[1]) < params.threshold)
        })
        .map(|(i, _)| i)
        .collect();
    Ok(FitResult {
        matrix,
        inliers,
        rms,
        iterations: fit.iterations,
    })
}

/// `a` and `b` side by side (RGB; `b` to the right of `a`), each match drawn as a line: inliers
/// green, the others red.
pub fn draw_matches(a: &Image, b: &Image, matches: &[(Point, Point)], inliers: &[usize]) -> Image {
    let rgb = |img: &Image, x: usize, y: usize, c: usize| {
        let k = img.channels();
        img.get(x, y, if k >= 3 { c } else { 0 })
    };
    let (wa, w, h) = (a.width(), a.width() + b.width(), a.height().max(b.height()));
    let mut out = Image::zeros(w, h, 3);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let v = if x < wa {
                    if y < a.height() { rgb(a, x, y, c) } else { 0.0 }
                } else if y < b.height() {
                    rgb(b, x - wa, y, c)
                } else {
                    0.0
                };
                out.set(x, y, c, v);
            }
        }
    }
    let mut is_in = vec![false; matches.len()];
    for &i in inliers {
        if i < is_in.len() {
            is_in[i] = true;
        }
    }
    // Outliers first, so inliers are drawn on top.
    for pass in [false, true] {
        for (m, &inl) in matches.iter().zip(&is_in) {
            if inl != pass {
                continue;
            }
            let color = if inl {
                [0.1, 1.0, 0.2]
            } else {
                [1.0, 0.15, 0.1]
            };
            let (p, q) = (m.0, [m.1[0] + wa as f64, m.1[1]]);
            let n = ((q[0] - p[0]).abs().max((q[1] - p[1]).abs()).ceil() as usize).max(1);
            for s in 0..=n {
                let t = s as f64 / n as f64;
                let (x, y) = (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]));
                let (x, y) = (x.round(), y.round());
                if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                    for (c, v) in color.iter().enumerate() {
                        out.set(x as usize, y as usize, c, *v);
                    }
                }
            }
        }
    }
    out
}

/// The matrix mapping `a` to `b` applied to `p` (convenience for callers).
pub fn transfer(h: &Matrix3<f64>, p: Point) -> Option<Point> {
    super::normalize::apply_homography(h, p)
}

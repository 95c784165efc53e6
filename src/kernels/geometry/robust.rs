//! Robust model fitting: [`fit`], the one entry point of the geometry family.
//!
//! - `Robust::None`: least squares on every match ([`estimate`]).
//! - `Robust::Ransac` (Fischler-Bolles): minimal samples drawn by a seeded generator, each model
//!   scored by its number of matches within `threshold` px.
//! - `Robust::Msac` (Torr-Zisserman): the same samples, scored by the truncated quadratic
//!   `sum min(e^2, threshold^2)`, which prefers the tighter of two models with equal support.
//! - `Robust::Lmeds` (Rousseeuw): scored by the median squared error, no threshold needed;
//!   inliers are then the matches within `2.5 sigma`, `sigma = 1.4826 (1 + 5 / (n - s))
//!   sqrt(median)`.
//!
//! The number of samples adapts (Hartley-Zisserman 4.7): after a best model with inlier ratio
//! `w`, `N = log(1 - confidence) / log(1 - w^s)` for samples of `s` matches, capped at
//! `max_iterations`. The best model is refitted on its inliers by least squares (with the
//! Levenberg-Marquardt refinement for homographies), the inliers recomputed and the refit
//! repeated while they change (up to 5 times). Fewer than `min_inliers` inliers is
//! [`FitError::NoConsensus`].
//!
//! Homographies then get an iteratively reweighted Levenberg-Marquardt refinement on every
//! match (Cauchy weights of scale `threshold / 2`, zero beyond `2 threshold`), so the answer does
//! not depend on which borderline matches fell inside the threshold.
//!
//! Errors are transfer errors `|M src - dst|` for transforms and Sampson distances for
//! `F` and `E` (through `F = K^-T E K^-1`), both in pixels; `rms` is over the inliers.

use nalgebra::Matrix3;

use super::epipolar::{
    fit_essential, fit_fundamental, fundamental_from_essential, sampson_distance,
};
use super::normalize::hartley;
use super::rng::Rng;
use super::transform::{
    check_not_collinear, fit_affine, fit_homography, fit_rigid, fit_translation,
    refine_homography_irls, transfer_error,
};
use super::{FitError, Model, Point, check_matches};
use crate::kernels::range::Range;
use crate::kernels::{KernelError, Stop};

/// Accepted inlier thresholds (px).
pub const THRESHOLD: Range = Range::positive(1.0e4);
/// Accepted confidences.
pub const CONFIDENCE: Range = Range {
    min: 0.0,
    max: 1.0,
    min_open: true,
    max_open: true,
    integer: false,
};
/// Accepted iteration caps.
pub const MAX_ITERATIONS: Range = Range::int(1, 100_000);
/// Most matches a fit takes.
pub const MAX_MATCHES: usize = 100_000;

/// How outliers are handled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Robust {
    /// Least squares on every match.
    None,
    /// RANSAC: inlier count.
    #[default]
    Ransac,
    /// MSAC: truncated quadratic cost.
    Msac,
    /// Least median of squares.
    Lmeds,
}

/// Settings of [`fit`].
#[derive(Clone, Debug, PartialEq)]
pub struct FitParams {
    /// The model.
    pub model: Model,
    /// Outlier handling.
    pub robust: Robust,
    /// Inlier threshold, px (RANSAC, MSAC).
    pub threshold: f64,
    /// Probability that at least one sample is outlier-free when the search stops.
    pub confidence: f64,
    /// Most samples drawn.
    pub max_iterations: usize,
    /// Seed of the sample generator.
    pub seed: u64,
    /// Fewest inliers a robust answer needs; `None`: `max(s + 1, ceil(n / 10))` capped at `n`
    /// (`s` the sample size).
    pub min_inliers: Option<usize>,
    /// Levenberg-Marquardt refinement of homographies fitted on more than 4 matches.
    pub refine: bool,
    /// Camera intrinsics (essential matrices only).
    pub k: Option<Matrix3<f64>>,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            model: Model::Homography,
            robust: Robust::Ransac,
            threshold: 3.0,
            confidence: 0.995,
            max_iterations: 2000,
            seed: 0,
            min_inliers: None,
            refine: true,
            k: None,
        }
    }
}

/// What [`fit`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct FitResult {
    /// The model's matrix (transforms with `m22 = 1` where possible; `F` and `E` of unit norm).
    pub matrix: Matrix3<f64>,
    /// Indices of the inliers, ascending (every match without a robust method).
    pub inliers: Vec<usize>,
    /// Root mean square error over the inliers, px.
    pub rms: f64,
    /// Samples drawn (0 without a robust method).
    pub iterations: usize,
}

/// The least-squares model of `params.model` on the given matches (no outlier handling).
pub fn estimate(
    src: &[Point],
    dst: &[Point],
    params: &FitParams,
) -> Result<Matrix3<f64>, FitError> {
    estimate_with(src, dst, params, params.refine)
}

fn estimate_with(
    src: &[Point],
    dst: &[Point],
    params: &FitParams,
    refine: bool,
) -> Result<Matrix3<f64>, FitError> {
    match params.model {
        Model::Translation => fit_translation(src, dst),
        Model::Euclidean => fit_rigid(src, dst, false),
        Model::Similarity => fit_rigid(src, dst, true),
        Model::Affine => fit_affine(src, dst),
        Model::Homography => fit_homography(src, dst, refine),
        Model::Fundamental => fit_fundamental(src, dst),
        Model::Essential => fit_essential(src, dst, &k_of(params)?),
    }
}

fn k_of(params: &FitParams) -> Result<Matrix3<f64>, FitError> {
    params.k.ok_or_else(|| FitError::Degenerate {
        field: "K",
        reason: "the essential model needs the camera matrix K".into(),
    })
}

/// The error (px) of every match under `m`: transfer error, or Sampson distance for `F`/`E`.
pub fn residuals(
    m: &Matrix3<f64>,
    src: &[Point],
    dst: &[Point],
    params: &FitParams,
) -> Result<Vec<f64>, FitError> {
    let mut out = vec![0.0; src.len()];
    residuals_into(m, src, dst, params, &mut out)?;
    Ok(out)
}

fn residuals_into(
    m: &Matrix3<f64>,
    src: &[Point],
    dst: &[Point],
    params: &FitParams,
    out: &mut [f64],
) -> Result<(), FitError> {
    match params.model {
        Model::Fundamental | Model::Essential => {
            let f = if params.model == Model::Essential {
                fundamental_from_essential(m, &k_of(params)?)?
            } else {
                *m
            };
            for ((o, s), d) in out.iter_mut().zip(src).zip(dst) {
                *o = sampson_distance(&f, *s, *d);
            }
        }
        _ => {
            for ((o, s), d) in out.iter_mut().zip(src).zip(dst) {
                *o = transfer_error(m, *s, *d);
            }
        }
    }
    Ok(())
}

fn rms_of(errors: &[f64], idx: &[usize]) -> f64 {
    if idx.is_empty() {
        return 0.0;
    }
    (idx.iter().map(|&i| errors[i] * errors[i]).sum::<f64>() / idx.len() as f64).sqrt()
}

/// Samples needed for `confidence` when a fraction `w` of the matches are inliers.
fn needed_iterations(w: f64, s: usize, confidence: f64, cap: usize) -> usize {
    let ws = w.powi(s as i32);
    if ws >= 1.0 {
        return 1;
    }
    if ws <= 0.0 {
        return cap;
    }
    let n = (1.0 - confidence).ln() / (1.0 - ws).ln();
    if n.is_finite() && n >= 0.0 {
        (n.ceil() as usize).clamp(1, cap)
    } else {
        cap
    }
}

fn median_of(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// The LMedS inlier bound from the median squared error of `n` matches and sample size `s`.
fn lmeds_bound(median_sq: f64, n: usize, s: usize) -> f64 {
    let sigma = 1.4826 * (1.0 + 5.0 / (n.saturating_sub(s).max(1)) as f64) * median_sq.sqrt();
    (2.5 * sigma).max(1e-9)
}

/// Whole-set degeneracy, named by list: coincident points (every model but translation),
/// collinear points (models of more than 4 dof).
fn check_spread(src: &[Point], dst: &[Point], model: Model) -> Result<(), FitError> {
    match model {
        Model::Translation => Ok(()),
        Model::Euclidean | Model::Similarity => {
            hartley(src, "src")?;
            hartley(dst, "dst").map(|_| ())
        }
        _ => {
            check_not_collinear(src, "src")?;
            check_not_collinear(dst, "dst")
        }
    }
}

/// The robust score of a model from its errors (lower is better).
struct Scorer {
    robust: Robust,
    t: f64,
    n: usize,
    s: usize,
    scratch: Vec<f64>,
}

impl Scorer {
    /// `(score, inlier bound)`: RANSAC minus the inlier count, MSAC the truncated quadratic
    /// cost, LMedS the median squared error (its bound from the median).
    fn score(&mut self, errors: &[f64]) -> (f64, f64) {
        let t = self.t;
        match self.robust {
            Robust::Ransac | Robust::None => {
                (-(errors.iter().filter(|&&e| e <= t).count() as f64), t)
            }
            Robust::Msac => {
                let t2 = t * t;
                (errors.iter().map(|e| (e * e).min(t2)).sum(), t)
            }
            Robust::Lmeds => {
                for (o, e) in self.scratch.iter_mut().zip(errors) {
                    *o = e * e;
                }
                let med = median_of(&mut self.scratch);
                (med, lmeds_bound(med, self.n, self.s))
            }
        }
    }

    /// The indices of the matches within the bound.
    fn inliers(&mut self, errors: &[f64]) -> Vec<usize> {
        let (_, bound) = self.score(errors);
        (0..errors.len()).filter(|&i| errors[i] <= bound).collect()
    }
}

/// Fits `params.model` to the matches `src[i] -> dst[i]` (see the module docs). Errors: shape
/// problems, degenerate configurations and no consensus as [`FitError`]s (wrapped), out-of-range
/// settings, and [`KernelError::Cancelled`] when `stop` is raised during the search.
pub fn fit(
    src: &[Point],
    dst: &[Point],
    params: &FitParams,
    stop: Stop<'_>,
) -> Result<FitResult, KernelError> {
    THRESHOLD.check("threshold", params.threshold)?;
    CONFIDENCE.check("confidence", params.confidence)?;
    MAX_ITERATIONS.check("max_iterations", params.max_iterations)?;
    if src.len() > MAX_MATCHES {
        return Err(KernelError::invalid(
            "src",
            format!("must hold at most {MAX_MATCHES} points, got {}", src.len()),
        ));
    }
    search(src, dst, params, stop).map_err(FitError::into_kernel)
}

fn search(
    src: &[Point],
    dst: &[Point],
    params: &FitParams,
    stop: Stop<'_>,
) -> Result<FitResult, FitError> {
    check_matches(src, dst, params.model)?;
    check_spread(src, dst, params.model)?;
    let n = src.len();
    let s = params.model.min_points();
    if params.robust == Robust::None || n == s {
        let m = estimate(src, dst, params)?;
        let e = residuals(&m, src, dst, params)?;
        let all: Vec<usize> = (0..n).collect();
        let rms = rms_of(&e, &all);
        if !rms.is_finite() {
            return Err(FitError::Degenerate {
                field: "src",
                reason: "the fitted model maps a point to infinity".into(),
            });
        }
        return Ok(FitResult {
            matrix: m,
            rms,
            inliers: all,
            iterations: 0,
        });
    }
    let needed = params
        .min_inliers
        .unwrap_or_else(|| (s + 1).max(n.div_ceil(10)))
        .min(n);
    let mut scorer = Scorer {
        robust: params.robust,
        t: params.threshold,
        n,
        s,
        scratch: vec![0.0; n],
    };
    let mut rng = Rng::new(params.seed);
    let mut perm: Vec<usize> = (0..n).collect();
    let mut sample = Vec::with_capacity(s);
    let (mut ss, mut sd) = (Vec::with_capacity(s), Vec::with_capacity(s));
    let mut errors = vec![0.0; n];
    let mut best: Option<(f64, Matrix3<f64>)> = None;
    let mut cap = params.max_iterations;
    let mut it = 0;
    while it < cap {
        if it % 64 == 0 && stop.raised() {
            return Err(FitError::Cancelled);
        }
        it += 1;
        rng.sample_into(&mut perm, s, &mut sample);
        ss.clear();
        sd.clear();
        ss.extend(sample.iter().map(|&i| src[i]));
        sd.extend(sample.iter().map(|&i| dst[i]));
        let Ok(m) = estimate_with(&ss, &sd, params, false) else {
            continue;
        };
        residuals_into(&m, src, dst, params, &mut errors)?;
        let (score, bound) = scorer.score(&errors);
        if score.is_finite() && best.as_ref().is_none_or(|(b, _)| score < *b) {
            best = Some((score, m));
            // LMedS tolerates up to half outliers: it plans for exactly that.
            let w = match params.robust {
                Robust::Lmeds => 0.5,
                _ => errors.iter().filter(|&&e| e <= bound).count() as f64 / n as f64,
            };
            cap =
                cap.min(needed_iterations(w, s, params.confidence, params.max_iterations).max(it));
        }
    }
    let Some((mut score, mut model)) = best else {
        return Err(FitError::Degenerate {
            field: "src",
            reason: format!(
                "no sample of {s} matches determined a {}",
                params.model.name()
            ),
        });
    };
    residuals_into(&model, src, dst, params, &mut errors)?;
    let mut inliers = scorer.inliers(&errors);
    // Refit on the inliers while that does not make the robust score worse (LMedS: always, the
    // reweighted least-squares step of Rousseeuw's procedure).
    let mut e2 = vec![0.0; n];
    for _ in 0..5 {
        if inliers.len() < s {
            break;
        }
        let is: Vec<Point> = inliers.iter().map(|&i| src[i]).collect();
        let id: Vec<Point> = inliers.iter().map(|&i| dst[i]).collect();
        let Ok(m) = estimate(&is, &id, params) else {
            break;
        };
        residuals_into(&m, src, dst, params, &mut e2)?;
        let (sc, _) = scorer.score(&e2);
        if !(sc <= score || params.robust == Robust::Lmeds) {
            break;
        }
        let next = scorer.inliers(&e2);
        let same = next == inliers;
        model = m;
        score = sc;
        inliers = next;
        std::mem::swap(&mut errors, &mut e2);
        if same {
            break;
        }
    }
    // Homographies: a final iteratively reweighted refinement on every match (Cauchy weights of
    // scale threshold / 2, none beyond twice the threshold), kept when it loses no inlier
    // count below the consensus.
    if params.model == Model::Homography && params.refine && params.robust != Robust::Lmeds {
        let t = params.threshold;
        if let Ok(m) = refine_homography_irls(model, src, dst, 0.5 * t, 2.0 * t, 4) {
            residuals_into(&m, src, dst, params, &mut e2)?;
            let next = scorer.inliers(&e2);
            if next.len() >= needed.max(s) {
                model = m;
                inliers = next;
                std::mem::swap(&mut errors, &mut e2);
            }
        }
    }
    if inliers.len() < needed {
        return Err(FitError::NoConsensus {
            inliers: inliers.len(),
            needed,
        });
    }
    Ok(FitResult {
        matrix: model,
        rms: rms_of(&errors, &inliers),
        inliers,
        iterations: it,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::geometry::epipolar::epipolar_distance;
    use crate::kernels::geometry::epipolar::tests::two_views;
    use crate::kernels::geometry::normalize::apply_homography;

    fn params(model: Model, robust: Robust) -> FitParams {
        FitParams {
            model,
            robust,
            ..FitParams::default()
        }
    }

    /// 300 matches of a 640 x 480 frame under `h`, 0.5 px noise, 40 % replaced by uniform
    /// outliers: `(src, dst, is_inlier)`.
    fn noisy_homography(h: &Matrix3<f64>, seed: u64) -> (Vec<Point>, Vec<Point>, Vec<bool>) {
        let mut r = Rng::new(seed);
        let (mut src, mut dst, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..300 {
            let p = [r.uniform() * 640.0, r.uniform() * 480.0];
            let q = apply_homography(h, p).unwrap();
            let outlier = i % 5 < 2;
            src.push(p);
            if outlier {
                dst.push([r.uniform() * 700.0 - 30.0, r.uniform() * 540.0 - 30.0]);
            } else {
                dst.push([q[0] + 0.5 * r.normal(), q[1] + 0.5 * r.normal()]);
            }
            truth.push(!outlier);
        }
        (src, dst, truth)
    }

    fn corner_error(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        [[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]]
            .iter()
            .map(|&c| {
                let (p, q) = (
                    apply_homography(a, c).unwrap(),
                    apply_homography(b, c).unwrap(),
                );
                (p[0] - q[0]).hypot(p[1] - q[1])
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn homography_under_noise_and_outliers() {
        let h = Matrix3::new(0.85, 0.12, 30.0, -0.08, 0.95, 12.0, 1.5e-4, -2e-4, 1.0);
        for robust in [Robust::Ransac, Robust::Msac, Robust::Lmeds] {
            let (src, dst, truth) = noisy_homography(&h, 5);
            let p = FitParams {
                seed: 1,
                ..params(Model::Homography, robust)
            };
            let r = fit(&src, &dst, &p, Stop::never()).unwrap();
            let err = corner_error(&r.matrix, &h);
            let true_in = truth.iter().filter(|&&t| t).count();
            let found = r.inliers.iter().filter(|&&i| truth[i]).count();
            let recall = found as f64 / true_in as f64;
            println!(
                "{robust:?}: corner error {err:.3} px, recall {recall:.3}, {} inliers, rms {:.3}, {} samples",
                r.inliers.len(),
                r.rms,
                r.iterations
            );
            assert!(err < 1.0, "{robust:?}: corner error {err}");
            assert!(recall >= 0.95, "{robust:?}: recall {recall}");
        }
    }

    #[test]
    fn fundamental_under_noise_and_outliers() {
        let (_, _, _, src0, dst0) = two_views(400, 3);
        let mut r = Rng::new(9);
        let (mut src, mut dst, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for (i, (s, d)) in src0.iter().zip(&dst0).enumerate() {
            let outlier = i % 4 == 0;
            src.push([s[0] + 0.3 * r.normal(), s[1] + 0.3 * r.normal()]);
            if outlier {
                dst.push([r.uniform() * 640.0, r.uniform() * 480.0]);
            } else {
                dst.push([d[0] + 0.3 * r.normal(), d[1] + 0.3 * r.normal()]);
            }
            truth.push(!outlier);
        }
        for robust in [Robust::Ransac, Robust::Msac] {
            let p = FitParams {
                threshold: 1.0,
                ..params(Model::Fundamental, robust)
            };
            let f = fit(&src, &dst, &p, Stop::never()).unwrap();
            let mut d: Vec<f64> = (0..src.len())
                .filter(|&i| truth[i])
                .map(|i| epipolar_distance(&f.matrix, src[i], dst[i]))
                .collect();
            let med = median_of(&mut d);
            println!(
                "{robust:?}: median epipolar distance of true matches {med:.3} px, {} inliers, {} samples",
                f.inliers.len(),
                f.iterations
            );
            assert!(med < 0.5, "{med}");
        }
    }

    #[test]
    fn exact_recovery_through_fit_for_every_model() {
        let h = Matrix3::new(1.1, 0.2, 5., -0.3, 0.9, 17., 1e-4, 2e-4, 1.);
        let src: Vec<Point> = (0..30)
            .map(|i| [(i * 53 % 600) as f64 + 0.5, (i * 97 % 450) as f64 + 0.25])
            .collect();
        let dst: Vec<Point> = src
            .iter()
            .map(|&p| apply_homography(&h, p).unwrap())
            .collect();
        for robust in [Robust::None, Robust::Ransac] {
            let r = fit(
                &src,
                &dst,
                &params(Model::Homography, robust),
                Stop::never(),
            )
            .unwrap();
            assert!((r.matrix - h).norm() < 1e-9 * h.norm());
            assert_eq!(r.inliers.len(), 30);
            assert!(r.rms < 1e-8);
        }
        let (k, _, _, s2, d2) = two_views(40, 2);
        for model in [Model::Fundamental, Model::Essential] {
            let p = FitParams {
                k: Some(k),
                ..params(model, Robust::Ransac)
            };
            let r = fit(&s2, &d2, &p, Stop::never()).unwrap();
            assert_eq!(r.inliers.len(), 40, "{model:?}");
            assert!(r.rms < 1e-6, "{model:?} {}", r.rms);
        }
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        let p = params(Model::Homography, Robust::Ransac);
        let pts: Vec<Point> = (0..10).map(|i| [i as f64, (i * i) as f64]).collect();
        let field = |e: KernelError| match e {
            KernelError::Invalid { field, .. } => field.into_owned(),
            e => panic!("{e:?}"),
        };
        assert_eq!(
            field(fit(&pts[..3], &pts[..3], &p, Stop::never()).unwrap_err()),
            "src"
        );
        assert_eq!(
            field(fit(&pts, &pts[..9], &p, Stop::never()).unwrap_err()),
            "dst"
        );
        let line: Vec<Point> = (0..10).map(|i| [i as f64, 3.0 * i as f64]).collect();
        let pn = params(Model::Homography, Robust::None);
        assert_eq!(
            field(fit(&line, &pts, &pn, Stop::never()).unwrap_err()),
            "src"
        );
        let mut nan = pts.clone();
        nan[4][1] = f64::NAN;
        assert_eq!(
            field(fit(&nan, &pts, &p, Stop::never()).unwrap_err()),
            "src[4]"
        );
        // Random matches: no consensus.
        let mut r = Rng::new(1);
        let a: Vec<Point> = (0..100)
            .map(|_| [r.uniform() * 1000.0, r.uniform() * 1000.0])
            .collect();
        let b: Vec<Point> = (0..100)
            .map(|_| [r.uniform() * 1000.0, r.uniform() * 1000.0])
            .collect();
        let e = fit(&a, &b, &p, Stop::never()).unwrap_err();
        assert!(e.to_string().contains("no consensus"), "{e}");
        // The same seed gives the same answer.
        let (s, d, _) = noisy_homography(&Matrix3::identity(), 2);
        let r1 = fit(&s, &d, &p, Stop::never()).unwrap();
        let r2 = fit(&s, &d, &p, Stop::never()).unwrap();
        assert_eq!(r1, r2);
    }

    #[test]
    fn adaptive_iterations() {
        assert_eq!(needed_iterations(1.0, 4, 0.99, 1000), 1);
        // w = 0.5, s = 4, p = 0.99: log(0.01) / log(1 - 1/16) = 71.4.
        assert_eq!(needed_iterations(0.5, 4, 0.99, 1000), 72);
        assert_eq!(needed_iterations(0.0, 4, 0.99, 1000), 1000);
    }
}

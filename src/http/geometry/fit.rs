//! `POST /v1/geometry/fit`.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::geometry::robust::{CONFIDENCE, MAX_ITERATIONS, MAX_MATCHES, THRESHOLD};
use crate::kernels::geometry::{FitParams, Model, Point, Robust, fit};
use crate::kernels::range::Range;

/// Models of `geometry/fit`.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FitModelName {
    /// `dst = src + t`.
    Translation,
    /// Rotation + translation.
    Euclidean,
    /// Rotation + uniform scale + translation.
    Similarity,
    /// Linear map + translation.
    Affine,
    /// Projective map (normalised DLT, then Levenberg-Marquardt on the transfer error).
    Homography,
    /// Fundamental matrix, `dst^T F src = 0` (normalised eight-point, rank 2).
    Fundamental,
    /// Essential matrix for the camera matrix `K` (eight-point on `K^-1` points, singular
    /// values `(1, 1, 0)/sqrt 2`).
    Essential,
}

impl From<FitModelName> for Model {
    fn from(m: FitModelName) -> Self {
        match m {
            FitModelName::Translation => Model::Translation,
            FitModelName::Euclidean => Model::Euclidean,
            FitModelName::Similarity => Model::Similarity,
            FitModelName::Affine => Model::Affine,
            FitModelName::Homography => Model::Homography,
            FitModelName::Fundamental => Model::Fundamental,
            FitModelName::Essential => Model::Essential,
        }
    }
}

/// Outlier handling of `geometry/fit`.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FitRobustName {
    /// Least squares on every match (default).
    None,
    /// RANSAC: the sample with the most matches within `threshold`.
    Ransac,
    /// MSAC: the sample with the lowest truncated quadratic cost.
    Msac,
    /// Least median of squares (no threshold; inliers within 2.5 robust sigmas).
    Lmeds,
}

impl From<FitRobustName> for Robust {
    fn from(r: FitRobustName) -> Self {
        match r {
            FitRobustName::None => Robust::None,
            FitRobustName::Ransac => Robust::Ransac,
            FitRobustName::Msac => Robust::Msac,
            FitRobustName::Lmeds => Robust::Lmeds,
        }
    }
}

/// Fit request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryFitRequest {
    /// Points `[x, y]` in the first image (pixels, (0, 0) the centre of the top-left pixel).
    pub src: Vec<[f64; 2]>,
    /// The matching points in the second image, as many as `src`.
    pub dst: Vec<[f64; 2]>,
    /// The model; it needs at least 1 (translation), 2 (euclidean, similarity), 3 (affine),
    /// 4 (homography) or 8 (fundamental, essential) matches.
    pub model: FitModelName,
    /// Outlier handling (default `none`).
    #[serde(default)]
    pub robust: Option<FitRobustName>,
    /// Inlier threshold in px (default 3, as OpenCV): transfer error `|M src - dst|`, or the
    /// Sampson distance for `fundamental` / `essential`.
    #[serde(default)]
    pub threshold: Option<f64>,
    /// Robust search: stop when an outlier-free sample was drawn with this probability
    /// (default 0.995).
    #[serde(default)]
    pub confidence: Option<f64>,
    /// Robust search: most samples drawn (default 2000).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Seed of the sample generator (default 0): the same request gives the same answer.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Robust search: fewest inliers of an answer (default `max(s + 1, ceil(n / 10))` capped
    /// at n, for samples of s matches out of n); fewer is a 422 naming `src` ("no consensus").
    #[serde(default)]
    pub min_inliers: Option<usize>,
    /// Refine homographies fitted on more than 4 matches by Levenberg-Marquardt on the transfer
    /// error (default true).
    #[serde(default)]
    pub refine: Option<bool>,
    /// Camera matrix `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` of both views, for `essential`.
    #[serde(default, rename = "K")]
    pub k: Option<[[f64; 3]; 3]>,
}

/// Fit answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryFitResponse {
    /// The 3x3 matrix, rows: `dst ~ matrix [x, y, 1]^T` (scaled to `m22 = 1` where possible), or
    /// `F` / `E` (unit Frobenius norm) with `dst^T F src = 0`.
    pub matrix: [[f64; 3]; 3],
    /// Indices of the inliers, ascending (every index with `robust: none`).
    pub inliers: Vec<usize>,
    /// Root mean square error over the inliers, px (transfer error, or Sampson distance).
    pub rms: f64,
    /// Samples drawn by the robust search (0 with `robust: none`).
    pub iterations: usize,
}

/// Rows of a 3x3 matrix.
pub fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))
}

/// The matrix of wire rows.
pub fn from_rows(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| r[i][j])
}

/// The operation.
pub struct Fit;

impl Operation for Fit {
    type Request = GeometryFitRequest;
    type Response = GeometryFitResponse;
    const PATH: &'static str = "/v1/geometry/fit";
    const SUMMARY: &'static str = "Fit a transform, homography, fundamental or essential matrix to point matches (least squares, RANSAC, MSAC, LMedS)";
    const DESCRIPTION: &'static str = "Transforms are fitted in closed form (translation, euclidean and similarity: Umeyama) or by least squares on Hartley-normalised points (affine; homography by the normalised DLT, exact on 4 points, then Levenberg-Marquardt on the transfer error); `fundamental` by the normalised eight-point algorithm with rank 2 enforced, `essential` the same on K^-1 points with singular values (1, 1, 0)/sqrt 2. Robust methods draw minimal samples from a seeded generator, adapt the number of samples to the inlier ratio (N = log(1 - confidence) / log(1 - w^s)) and refit on the inliers. Degenerate input is a 422 naming the field: fewer matches than the model needs or coincident / collinear points (`src` or `dst`), src and dst of different lengths (`dst`), a robust search without consensus (`src`, fewer than `min_inliers` inliers), `essential` without `K`.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({
            "src": [[10.0, 10.0], [200.0, 15.0], [210.0, 180.0], [12.0, 170.0], [100.0, 90.0], [60.0, 140.0]],
            "dst": [[22.0, 31.0], [214.0, 29.5], [229.0, 201.0], [30.5, 196.0], [118.6, 112.4], [77.9, 163.3]],
            "model": "homography",
            "robust": "ransac",
            "threshold": 3.0
        })
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GeometryFitRequest>()]
    }

    fn run(req: GeometryFitRequest, ctx: &mut OpCtx<'_>) -> Result<GeometryFitResponse, ApiError> {
        GeometryFitRequest::SRC.check_len(req.src.len())?;
        GeometryFitRequest::DST.check_len(req.dst.len())?;
        let d = FitParams::default();
        let params = FitParams {
            model: req.model.into(),
            robust: req.robust.map_or(Robust::None, Robust::from),
            threshold: GeometryFitRequest::THRESHOLD.check(req.threshold.unwrap_or(d.threshold))?,
            confidence: GeometryFitRequest::CONFIDENCE
                .check(req.confidence.unwrap_or(d.confidence))?,
            max_iterations: GeometryFitRequest::MAX_ITERATIONS
                .check(req.max_iterations.unwrap_or(d.max_iterations))?,
            seed: req.seed.unwrap_or(d.seed),
            min_inliers: GeometryFitRequest::MIN_INLIERS.check_opt(req.min_inliers)?,
            refine: req.refine.unwrap_or(d.refine),
            k: req.k.as_ref().map(from_rows),
        };
        let src: &[Point] = &req.src;
        let dst: &[Point] = &req.dst;
        let r = ctx.kernel(|stop| fit(src, dst, &params, stop))?;
        Ok(GeometryFitResponse {
            matrix: rows(&r.matrix),
            inliers: r.inliers,
            rms: r.rms,
            iterations: r.iterations,
        })
    }
}

impl GeometryFitRequest {
    const SRC: FieldLimit = FieldLimit::items("src", 1, MAX_MATCHES);
    const DST: FieldLimit = FieldLimit::items("dst", 1, MAX_MATCHES);
    const THRESHOLD: FieldLimit = FieldLimit::number("threshold", THRESHOLD);
    const CONFIDENCE: FieldLimit = FieldLimit::number("confidence", CONFIDENCE);
    const MAX_ITERATIONS: FieldLimit = FieldLimit::number("max_iterations", MAX_ITERATIONS);
    const MIN_INLIERS: FieldLimit =
        FieldLimit::number("min_inliers", Range::int(1, MAX_MATCHES as i64));
}

impl Limited for GeometryFitRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::SRC,
        Self::DST,
        Self::THRESHOLD,
        Self::CONFIDENCE,
        Self::MAX_ITERATIONS,
        Self::MIN_INLIERS,
    ];
}

//! `POST /v1/geometry/match`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::geometry::features::{
    FAST_THRESHOLD_LIMIT, FeatureDetectorName, LEVELS_LIMIT, MAX_FEATURES_LIMIT,
    SCALE_FACTOR_LIMIT, orb_params,
};
use crate::http::geometry::fit::{FitRobustName, rows};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::features::MatchParams;
use crate::kernels::features::matching::RATIO;
use crate::kernels::geometry::image_match::{
    ImageMatchParams, draw_matches, match_images, match_images8,
};
use crate::kernels::geometry::refine::RefineParams;
use crate::kernels::geometry::robust::{CONFIDENCE, MAX_ITERATIONS, THRESHOLD};
use crate::kernels::geometry::{FitParams, Model, Robust};

/// Models of `geometry/match`.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum MatchModelName {
    /// Projective map `b ~ H a` (default).
    Homography,
    /// Fundamental matrix `b^T F a = 0` (a 3-D scene seen from two viewpoints).
    Fundamental,
    /// Affine map.
    Affine,
    /// Rotation, uniform scale and translation.
    Similarity,
}

/// Match request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryMatchRequest {
    /// The first image (source of the matrix).
    pub image_a: ImageInput,
    /// The second image (destination).
    pub image_b: ImageInput,
    /// The model fitted to the matches (default `homography`).
    #[serde(default)]
    pub model: Option<MatchModelName>,
    /// Most keypoints per image (default 4000).
    #[serde(default)]
    pub max_features: Option<usize>,
    /// Corner detector (default `fast`).
    #[serde(default)]
    pub detector: Option<FeatureDetectorName>,
    /// Pyramid levels (default 8).
    #[serde(default)]
    pub levels: Option<usize>,
    /// Size ratio between pyramid levels (default 1.2).
    #[serde(default)]
    pub scale_factor: Option<f64>,
    /// FAST threshold in intensity units of [0, 1] (default 20/255).
    #[serde(default)]
    pub fast_threshold: Option<f32>,
    /// Lowe's ratio: a match is kept when its Hamming distance is below `ratio` times the
    /// second nearest's (default 0.8).
    #[serde(default)]
    pub ratio: Option<f32>,
    /// Keep only mutual nearest neighbours (default true).
    #[serde(default)]
    pub cross_check: Option<bool>,
    /// Outlier handling (default `ransac`).
    #[serde(default)]
    pub robust: Option<FitRobustName>,
    /// Inlier threshold, px (default 3): transfer error, or Sampson distance for `fundamental`.
    #[serde(default)]
    pub threshold: Option<f64>,
    /// Robust search confidence (default 0.995).
    #[serde(default)]
    pub confidence: Option<f64>,
    /// Most robust samples (default 2000).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Seed of the sample generator (default 0).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Re-measure a homography's inliers to sub-pixel precision by aligning a patch of
    /// `image_a`, resampled through the matrix, in `image_b` (gain and bias allowed), then refit
    /// on the refined positions (default true; only for `homography`).
    #[serde(default)]
    pub refine: Option<bool>,
    /// Also return `picture`: the two images side by side with the matches drawn (inliers
    /// green, others red; default false).
    #[serde(default)]
    pub picture: Option<bool>,
}

/// Match answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryMatchResponse {
    /// The fitted 3x3 matrix, rows: `b ~ matrix a` (or `b^T F a = 0`).
    pub matrix: [[f64; 3]; 3],
    /// Every match kept by the ratio test and cross-check: `[xa, ya, xb, yb]` (px).
    pub matches: Vec<[f64; 4]>,
    /// Indices into `matches` of the inliers of `matrix`.
    pub inliers: Vec<usize>,
    /// Root mean square error of the inliers, px.
    pub rms: f64,
    /// Keypoints found in `image_a`.
    pub keypoints_a: usize,
    /// Keypoints found in `image_b`.
    pub keypoints_b: usize,
    /// The matches drawn (with `picture`; default `png`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picture: Option<ImageOutput>,
}

/// The operation.
pub struct Match;

impl Operation for Match {
    type Request = GeometryMatchRequest;
    type Response = GeometryMatchResponse;
    const PATH: &'static str = "/v1/geometry/match";
    const SUMMARY: &'static str = "Register two images: ORB-style features, Hamming matching with ratio test and cross-check, robust fit";
    const DESCRIPTION: &'static str = "Features as `geometry/features` (4000 by default), brute-force Hamming matching with Lowe's ratio test and a cross-check, then the model fitted by RANSAC (as `geometry/fit`, with the homography refined by Levenberg-Marquardt on its inliers); with `refine` (default) a homography's inliers are then re-measured to sub-pixel precision by patch alignment under the matrix and the matrix refitted, twice. An image without features, fewer matches than the model needs or no consensus is a 422 naming `image_a` / `image_b`.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image_a": examples::pair_a(), "image_b": examples::pair_b(), "model": "homography", "max_features": 300})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GeometryMatchRequest>()]
    }

    fn run(
        req: GeometryMatchRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<GeometryMatchResponse, ApiError> {
        let features = orb_params(
            req.max_features,
            req.detector,
            req.levels,
            req.scale_factor,
            req.fast_threshold,
            4000,
        )?;
        let d = FitParams::default();
        let params = ImageMatchParams {
            features,
            matching: MatchParams {
                ratio: GeometryMatchRequest::RATIO.check(req.ratio.unwrap_or(0.8))?,
                cross_check: req.cross_check.unwrap_or(true),
                ..MatchParams::default()
            },
            fit: FitParams {
                model: match req.model {
                    None | Some(MatchModelName::Homography) => Model::Homography,
                    Some(MatchModelName::Fundamental) => Model::Fundamental,
                    Some(MatchModelName::Affine) => Model::Affine,
                    Some(MatchModelName::Similarity) => Model::Similarity,
                },
                robust: req.robust.map_or(Robust::Ransac, Robust::from),
                threshold: GeometryMatchRequest::THRESHOLD
                    .check(req.threshold.unwrap_or(d.threshold))?,
                confidence: GeometryMatchRequest::CONFIDENCE
                    .check(req.confidence.unwrap_or(d.confidence))?,
                max_iterations: GeometryMatchRequest::MAX_ITERATIONS
                    .check(req.max_iterations.unwrap_or(d.max_iterations))?,
                seed: req.seed.unwrap_or(0),
                ..d
            },
            refine: req.refine.unwrap_or(true).then(RefineParams::default),
        };
        // 8-bit files are matched on bytes (`match_images8`), others on floats.
        let a = ctx.decode_any("image_a", &req.image_a)?;
        let b = ctx.decode_any("image_b", &req.image_b)?;
        let m = match (a.as_u8(), b.as_u8()) {
            (Some(a8), Some(b8)) => ctx.kernel(|stop| match_images8(a8, b8, &params, stop))?,
            _ => {
                let (a, b) = (a.to_f32(), b.to_f32());
                ctx.kernel(|stop| match_images(&a, &b, &params, stop))?
            }
        };
        let picture = if req.picture.unwrap_or(false) {
            let (a, b) = (a.to_f32(), b.to_f32());
            let pic = ctx.kernel(|_| Ok(draw_matches(&a, &b, &m.matches, &m.fit.inliers)))?;
            Some(ctx.image("picture", &pic, ImageKind::Unit)?)
        } else {
            None
        };
        Ok(GeometryMatchResponse {
            matrix: rows(&m.fit.matrix),
            matches: m
                .matches
                .iter()
                .map(|(p, q)| [p[0], p[1], q[0], q[1]])
                .collect(),
            inliers: m.fit.inliers,
            rms: m.fit.rms,
            keypoints_a: m.keypoints_a,
            keypoints_b: m.keypoints_b,
            picture,
        })
    }
}

impl GeometryMatchRequest {
    const RATIO: FieldLimit = FieldLimit::number("ratio", RATIO);
    const THRESHOLD: FieldLimit = FieldLimit::number("threshold", THRESHOLD);
    const CONFIDENCE: FieldLimit = FieldLimit::number("confidence", CONFIDENCE);
    const MAX_ITERATIONS: FieldLimit = FieldLimit::number("max_iterations", MAX_ITERATIONS);
}

impl Limited for GeometryMatchRequest {
    const LIMITS: &'static [FieldLimit] = &[
        MAX_FEATURES_LIMIT,
        LEVELS_LIMIT,
        SCALE_FACTOR_LIMIT,
        FAST_THRESHOLD_LIMIT,
        Self::RATIO,
        Self::THRESHOLD,
        Self::CONFIDENCE,
        Self::MAX_ITERATIONS,
    ];
}

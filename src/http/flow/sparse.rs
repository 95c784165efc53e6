//! `POST /v1/flow/sparse` and `POST /v1/flow/features`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::flow::lk::{
    BLOCK_SIZE, ITERATIONS, LEVELS, MAX_CORNERS, MAX_POINTS, MIN_DISTANCE, MIN_EIGEN,
    QUALITY_LEVEL, RIDGE, WINDOW,
};
use crate::kernels::flow::{FeatureParams, SparseLkParams, good_features, sparse_lk};

/// Sparse-flow request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SparseRequest {
    /// First frame.
    pub frame1: ImageInput,
    /// Second frame, the size of `frame1`.
    pub frame2: ImageInput,
    /// Points `[x, y]` in frame1 (pixels, (0, 0) the centre of the top-left pixel).
    pub points: Vec<[f32; 2]>,
    /// Odd window side (default 21).
    #[serde(default)]
    pub window: Option<usize>,
    /// Pyramid levels (default 3).
    #[serde(default)]
    pub levels: Option<usize>,
    /// Gauss-Newton iterations per level (default 30).
    #[serde(default)]
    pub iterations: Option<usize>,
    /// Ridge added to the 2x2 normal matrix (8-bit units squared, default 0).
    #[serde(default)]
    pub ridge: Option<f32>,
    /// Reject points whose normal matrix's smallest eigenvalue is below this (default 0.5).
    #[serde(default)]
    pub min_eigen: Option<f32>,
}

/// Sparse-flow answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct SparseResponse {
    /// Where each point is in frame2 (the input point where `status` is false).
    pub points: Vec<[f32; 2]>,
    /// Whether each point was tracked.
    pub status: Vec<bool>,
    /// Mean absolute residual over the window per point (8-bit units).
    pub error: Vec<f32>,
}

/// The sparse operation.
pub struct Sparse;

impl Operation for Sparse {
    type Request = SparseRequest;
    type Response = SparseResponse;
    const PATH: &'static str = "/v1/flow/sparse";
    const SUMMARY: &'static str = "Pyramidal Lucas-Kanade tracking of given points";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"frame1": examples::frame1(), "frame2": examples::frame2(), "points": [[12.0, 10.0], [20.5, 14.0]], "window": 7, "levels": 2})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<SparseRequest>()]
    }

    fn run(req: SparseRequest, ctx: &mut OpCtx<'_>) -> Result<SparseResponse, ApiError> {
        SparseRequest::POINTS.check_len(req.points.len())?;
        if let Some(i) = req
            .points
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(ApiError::invalid(&format!("points[{i}]"), "must be finite"));
        }
        let d = SparseLkParams::default();
        let params = SparseLkParams {
            window: SparseRequest::WINDOW.check(req.window.unwrap_or(d.window))?,
            levels: SparseRequest::LEVELS.check(req.levels.unwrap_or(d.levels))?,
            iterations: SparseRequest::ITERATIONS.check(req.iterations.unwrap_or(d.iterations))?,
            ridge: SparseRequest::RIDGE.check(req.ridge.unwrap_or(d.ridge))?,
            min_eigen: SparseRequest::MIN_EIGEN.check(req.min_eigen.unwrap_or(d.min_eigen))?,
            ..d
        };
        // The window's oddness.
        params.validate()?;
        let f1 = ctx.decode("frame1", &req.frame1)?;
        let f2 = ctx.decode("frame2", &req.frame2)?;
        if f1.dims() != f2.dims() {
            return Err(ApiError::invalid("frame2", "must be the size of frame1"));
        }
        let tracks = ctx.kernel(|stop| sparse_lk(&f1, &f2, &req.points, &params, stop))?;
        Ok(SparseResponse {
            points: tracks.iter().map(|t| t.position).collect(),
            status: tracks.iter().map(|t| t.found).collect(),
            error: tracks.iter().map(|t| t.error).collect(),
        })
    }
}

/// Corner-picking request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FeaturesRequest {
    /// The image.
    pub image: ImageInput,
    /// At most this many corners (default 500).
    #[serde(default)]
    pub max_corners: Option<usize>,
    /// Keep corners scoring at least this fraction of the best (default 0.01).
    #[serde(default)]
    pub quality_level: Option<f32>,
    /// Minimum distance between corners in pixels (default 7).
    #[serde(default)]
    pub min_distance: Option<f32>,
    /// Odd side of the structure-tensor window (default 3).
    #[serde(default)]
    pub block_size: Option<usize>,
}

/// Corner-picking answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct FeaturesResponse {
    /// Corners `[x, y]`, strongest first.
    pub points: Vec<[f32; 2]>,
}

/// Good features to track.
pub struct Features;

impl Operation for Features {
    type Request = FeaturesRequest;
    type Response = FeaturesResponse;
    const PATH: &'static str = "/v1/flow/features";
    const SUMMARY: &'static str = "Shi-Tomasi good features to track (cv2.goodFeaturesToTrack)";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "max_corners": 20, "quality_level": 0.01, "min_distance": 3})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<FeaturesRequest>()]
    }

    fn run(req: FeaturesRequest, ctx: &mut OpCtx<'_>) -> Result<FeaturesResponse, ApiError> {
        let d = FeatureParams::default();
        let params = FeatureParams {
            max_corners: FeaturesRequest::MAX_CORNERS
                .check(req.max_corners.unwrap_or(d.max_corners))?,
            quality_level: FeaturesRequest::QUALITY_LEVEL
                .check(req.quality_level.unwrap_or(d.quality_level))?,
            min_distance: FeaturesRequest::MIN_DISTANCE
                .check(req.min_distance.unwrap_or(d.min_distance))?,
            block_size: FeaturesRequest::BLOCK_SIZE
                .check(req.block_size.unwrap_or(d.block_size))?,
        };
        let img = ctx.decode("image", &req.image)?;
        let points = ctx.kernel(|_| good_features(&img, &params))?;
        Ok(FeaturesResponse { points })
    }
}

impl SparseRequest {
    const POINTS: FieldLimit = FieldLimit::items("points", 1, MAX_POINTS);
    const WINDOW: FieldLimit = FieldLimit::number("window", WINDOW);
    const LEVELS: FieldLimit = FieldLimit::number("levels", LEVELS);
    const ITERATIONS: FieldLimit = FieldLimit::number("iterations", ITERATIONS);
    const RIDGE: FieldLimit = FieldLimit::number("ridge", RIDGE);
    const MIN_EIGEN: FieldLimit = FieldLimit::number("min_eigen", MIN_EIGEN);
}

impl Limited for SparseRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::POINTS,
        Self::WINDOW,
        Self::LEVELS,
        Self::ITERATIONS,
        Self::RIDGE,
        Self::MIN_EIGEN,
    ];
}

impl FeaturesRequest {
    const MAX_CORNERS: FieldLimit = FieldLimit::number("max_corners", MAX_CORNERS);
    const QUALITY_LEVEL: FieldLimit = FieldLimit::number("quality_level", QUALITY_LEVEL);
    const MIN_DISTANCE: FieldLimit = FieldLimit::number("min_distance", MIN_DISTANCE);
    const BLOCK_SIZE: FieldLimit = FieldLimit::number("block_size", BLOCK_SIZE);
}

impl Limited for FeaturesRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::MAX_CORNERS,
        Self::QUALITY_LEVEL,
        Self::MIN_DISTANCE,
        Self::BLOCK_SIZE,
    ];
}

//! `POST /v1/filter/hough-circles`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::features::hough::circles;
use crate::kernels::features::hough::{HoughCirclesParams, draw_circles_overlay, hough_circles};

/// Hough circles request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HoughCirclesRequest {
    /// Gray image (several channels are averaged).
    pub image: ImageInput,
    /// Smallest radius, px, in [1, 4096] (default 5).
    #[serde(default)]
    pub min_radius: Option<f32>,
    /// Largest radius, px, in [min_radius, 4096] (default 100).
    #[serde(default)]
    pub max_radius: Option<f32>,
    /// Smallest distance between centres, px, >= 0 (default 10).
    #[serde(default)]
    pub min_dist: Option<f32>,
    /// Centre votes (3x3-summed) and rim edge pixels a circle needs, >= 1 (default 30).
    #[serde(default)]
    pub threshold: Option<u32>,
    /// Sobel magnitude (image units per px) an edge needs, > 0 (default 0.1).
    #[serde(default)]
    pub edge_threshold: Option<f32>,
    /// Fraction of the circumference the rim pixels must cover, in [0, 2] (default 0.4).
    #[serde(default)]
    pub min_coverage: Option<f32>,
    /// At most this many circles, in [1, 10000] (default 100).
    #[serde(default)]
    pub max_circles: Option<usize>,
    /// Also return an RGB overlay (circles green, centres red). Default false.
    #[serde(default)]
    pub overlay: Option<bool>,
}

/// One circle (px, origin at the top-left pixel centre).
#[derive(Debug, Serialize, ToSchema)]
pub struct CircleOut {
    /// Centre column.
    pub x: f32,
    /// Centre row.
    pub y: f32,
    /// Radius.
    pub radius: f32,
    /// Supporting edge pixels.
    pub votes: u32,
}

/// Hough circles answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct HoughCirclesResponse {
    /// Circles, strongest candidate first.
    pub circles: Vec<CircleOut>,
    /// The overlay when asked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlay: Option<ImageOutput>,
}

/// The operation.
pub struct HoughCirclesOp;

impl Operation for HoughCirclesOp {
    type Request = HoughCirclesRequest;
    type Response = HoughCirclesResponse;
    const PATH: &'static str = "/v1/filter/hough-circles";
    const SUMMARY: &'static str = "Gradient Hough transform for circles (HOUGH_GRADIENT scheme)";
    const DESCRIPTION: &'static str = "Sobel gradients, edge pixels vote along their gradient for centres at radii in [min_radius, max_radius]; centres by peak picking, radius by a coverage histogram, refined by a least-squares circle fit; min_dist between centres.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::shapes(), "min_radius": 6, "max_radius": 12, "min_dist": 10})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<HoughCirclesRequest>()]
    }

    fn run(
        req: HoughCirclesRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<HoughCirclesResponse, ApiError> {
        let d = HoughCirclesParams::default();
        let p = HoughCirclesParams {
            min_radius: req.min_radius.unwrap_or(d.min_radius),
            max_radius: req.max_radius.unwrap_or(d.max_radius),
            min_dist: req.min_dist.unwrap_or(d.min_dist),
            threshold: req.threshold.unwrap_or(d.threshold),
            edge_threshold: req.edge_threshold.unwrap_or(d.edge_threshold),
            min_coverage: req.min_coverage.unwrap_or(d.min_coverage),
            max_circles: req.max_circles.unwrap_or(d.max_circles),
        };
        p.validate()?;
        let img = ctx.decode("image", &req.image)?;
        let found = ctx.kernel(|stop| hough_circles(&img, &p, stop))?;
        let overlay = if req.overlay.unwrap_or(false) {
            let o = draw_circles_overlay(&img, &found);
            Some(ctx.image("overlay", &o, ImageKind::Unit)?)
        } else {
            None
        };
        let circles = found
            .iter()
            .map(|c| CircleOut {
                x: c.x,
                y: c.y,
                radius: c.radius,
                votes: c.votes,
            })
            .collect();
        Ok(HoughCirclesResponse { circles, overlay })
    }
}

impl Limited for HoughCirclesRequest {
    const LIMITS: &'static [FieldLimit] = &[
        FieldLimit::number("min_radius", circles::RADIUS),
        FieldLimit::number("max_radius", circles::RADIUS),
        FieldLimit::number("min_dist", circles::MIN_DIST),
        FieldLimit::number("threshold", circles::VOTES),
        FieldLimit::number("edge_threshold", circles::CIRCLE_EDGE_THRESHOLD),
        FieldLimit::number("min_coverage", circles::MIN_COVERAGE),
        FieldLimit::number("max_circles", circles::MAX_CIRCLES),
    ];
}

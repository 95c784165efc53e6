//! `POST /v1/segment/flood-fill`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::segment::{connectivity, mask_image};
use crate::kernels::image8::AnyImage;
use crate::kernels::segment::components::TOLERANCE;
use crate::kernels::segment::{Connectivity, FloodParams, FloodRange, flood_fill, flood_fill8};

/// What the tolerance is measured from.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FloodFillRangeName {
    /// From the neighbour already in the region (OpenCV's default; default here).
    Floating,
    /// From the seed's value (`cv2.FLOODFILL_FIXED_RANGE`).
    Fixed,
}

/// Flood-fill request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FloodFillRequest {
    /// The image (any number of channels; every channel must be within the tolerance).
    pub image: ImageInput,
    /// Seed pixel `[x, y]` (rounded to the nearest pixel; inside the image).
    pub seed: [f64; 2],
    /// Largest difference below and above the reference, image units (default 0); `lower`
    /// and `upper` override either side (OpenCV's `loDiff`, `upDiff`).
    #[serde(default)]
    pub tolerance: Option<f32>,
    /// Largest step below the reference (default `tolerance`).
    #[serde(default)]
    pub lower: Option<f32>,
    /// Largest step above the reference (default `tolerance`).
    #[serde(default)]
    pub upper: Option<f32>,
    /// Neighbourhood, 4 or 8 (default 4, as cv2.floodFill).
    #[serde(default)]
    pub connectivity: Option<u32>,
    /// `floating` (default) or `fixed`.
    #[serde(default)]
    pub range: Option<FloodFillRangeName>,
}

impl FloodFillRequest {
    const TOLERANCE: FieldLimit = FieldLimit::number("tolerance", TOLERANCE);
    const LOWER: FieldLimit = FieldLimit::number("lower", TOLERANCE);
    const UPPER: FieldLimit = FieldLimit::number("upper", TOLERANCE);
}

impl Limited for FloodFillRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::TOLERANCE, Self::LOWER, Self::UPPER];
}

/// Flood-fill answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct FloodFillResponse {
    /// 1 inside the filled region, 0 elsewhere (default `png`).
    pub mask: ImageOutput,
    /// Pixels filled.
    pub area: u64,
    /// Bounding box `[x, y, width, height]` (cv2's `rect`).
    pub bbox: [usize; 4],
    /// Mean `[x, y]` of the filled pixels.
    pub centroid: [f64; 2],
}

/// The operation.
pub struct FloodFillOp;

impl Operation for FloodFillOp {
    type Request = FloodFillRequest;
    type Response = FloodFillResponse;
    const PATH: &'static str = "/v1/segment/flood-fill";
    const SUMMARY: &'static str =
        "Flood fill from a seed with a fixed or floating tolerance (cv2.floodFill's region)";
    const DESCRIPTION: &'static str = "The region is every pixel reachable from the seed through 4- or 8-neighbours p -> q with ref - lower <= I(q) <= ref + upper in every channel, ref = I(seed) (fixed) or I(p) (floating). A seed outside the image is a 422 naming `seed`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "seed": [8, 8], "tolerance": 0.05, "connectivity": 4, "range": "floating"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<FloodFillRequest>()]
    }

    fn run(req: FloodFillRequest, ctx: &mut OpCtx<'_>) -> Result<FloodFillResponse, ApiError> {
        let tol = FloodFillRequest::TOLERANCE.check(req.tolerance.unwrap_or(0.0))?;
        let lower = FloodFillRequest::LOWER.check(req.lower.unwrap_or(tol))?;
        let upper = FloodFillRequest::UPPER.check(req.upper.unwrap_or(tol))?;
        let conn = connectivity("connectivity", req.connectivity, Connectivity::Four)?;
        let [sx, sy] = req.seed;
        if !(sx.is_finite() && sy.is_finite()) {
            return Err(ApiError::invalid("seed", "must be finite"));
        }
        let img = ctx.decode_any("image", &req.image)?;
        let (w, h) = (img.width(), img.height());
        let (x, y) = (sx.round(), sy.round());
        if !(x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64) {
            return Err(ApiError::invalid(
                "seed",
                format!("[{sx}, {sy}] lies outside the {w} x {h} image"),
            ));
        }
        let params = FloodParams {
            seed: (x as usize, y as usize),
            lower,
            upper,
            connectivity: conn,
            range: match req.range {
                None | Some(FloodFillRangeName::Floating) => FloodRange::Floating,
                Some(FloodFillRangeName::Fixed) => FloodRange::Fixed,
            },
        };
        // An 8-bit file fills on its bytes: the same region as on its `f32` samples.
        let fill = match img {
            AnyImage::U8(img) => ctx.kernel(|stop| flood_fill8(&img, &params, stop))?,
            AnyImage::F32(img) => ctx.kernel(|stop| flood_fill(&img, &params, stop))?,
        };
        let mask = mask_image(&fill.mask, w, h)?;
        let s = fill.stats;
        Ok(FloodFillResponse {
            mask: ctx.main_image("mask", &mask, ImageKind::Unit)?,
            area: s.area,
            bbox: [s.left, s.top, s.width, s.height],
            centroid: s.centroid,
        })
    }
}

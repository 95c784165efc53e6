//! `POST /v1/segment/components`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::segment::{connectivity, label_image};
use crate::kernels::image8::AnyImage;
use crate::kernels::range::Range;
use crate::kernels::segment::components::{Labels, connected_components_above, threshold_level8};
use crate::kernels::segment::{
    Connectivity, connected_components, threshold_mask, threshold_mask8,
};

/// Accepted `threshold`.
pub const THRESHOLD: Range = Range::closed(-1e6, 1e6);

/// Connected-components request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ComponentsRequest {
    /// The image: a pixel is foreground when its value (the mean of R, G, B for colour) is
    /// above `threshold`.
    pub image: ImageInput,
    /// Foreground is `value > threshold` (default 0: every non-zero pixel, as OpenCV).
    #[serde(default)]
    pub threshold: Option<f32>,
    /// Neighbourhood, 4 or 8 (default 8, as cv2.connectedComponents).
    #[serde(default)]
    pub connectivity: Option<u32>,
}

impl ComponentsRequest {
    const THRESHOLD: FieldLimit = FieldLimit::number("threshold", THRESHOLD);
}

impl Limited for ComponentsRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::THRESHOLD];
}

/// One component.
#[derive(Debug, Serialize, ToSchema)]
pub struct ComponentInfo {
    /// Its label in `labels`.
    pub label: usize,
    /// Pixels.
    pub area: u64,
    /// Bounding box `[x, y, width, height]` (cv2's CC_STAT_LEFT, TOP, WIDTH, HEIGHT).
    pub bbox: [usize; 4],
    /// Mean `[x, y]` of its pixels.
    pub centroid: [f64; 2],
}

/// Connected-components answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct ComponentsResponse {
    /// 0 on the background, `1..=count` on the components, numbered as
    /// cv2.connectedComponents numbers them (default `png16`, the label itself; `raw` for more
    /// than 65535 components).
    pub labels: ImageOutput,
    /// Number of components, the background not counted (cv2 returns `count + 1`).
    pub count: usize,
    /// Area, bounding box and centroid of each component, by label.
    pub components: Vec<ComponentInfo>,
}

/// The operation.
pub struct ComponentsOp;

impl Operation for ComponentsOp {
    type Request = ComponentsRequest;
    type Response = ComponentsResponse;
    const PATH: &'static str = "/v1/segment/components";
    const SUMMARY: &'static str = "Connected components (4/8) with area, bounding box and centroid, labelled as cv2.connectedComponents";
    const DESCRIPTION: &'static str = "Labels the pixels above `threshold` (default: the non-zero ones). Numbering is OpenCV's: with 8-connectivity in raster order of each component's first 2x2 block (its block-based scan), with 4-connectivity in raster order of each component's first pixel; checked pixel for pixel against cv2.connectedComponents.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::shapes(), "connectivity": 8})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<ComponentsRequest>()]
    }

    fn run(req: ComponentsRequest, ctx: &mut OpCtx<'_>) -> Result<ComponentsResponse, ApiError> {
        let t = ComponentsRequest::THRESHOLD.check(req.threshold.unwrap_or(0.0))?;
        let conn = connectivity("connectivity", req.connectivity, Connectivity::Eight)?;
        let img = ctx.decode_any("image", &req.image)?;
        let (w, h) = (img.width(), img.height());
        let cc = ctx.kernel(|stop| {
            let mask = match &img {
                // One 8-bit channel: the runs are found on the bytes themselves (the same mask,
                // `byte >= level`, never made).
                AnyImage::U8(img) if img.channels() == 1 => {
                    if let Ok(level @ 1..=255) = u8::try_from(threshold_level8(t)) {
                        return connected_components_above(img.data(), w, h, level, conn, stop);
                    }
                    threshold_mask8(img, t)
                }
                AnyImage::U8(img) => threshold_mask8(img, t),
                AnyImage::F32(img) => threshold_mask(img, t),
            };
            connected_components(&mask, w, h, conn, stop)
        })?;
        let labels = match &cc.labels {
            Labels::U32(l) => label_image(ctx, l, w, h)?,
            Labels::U16(l) => label_image(ctx, l, w, h)?,
        };
        let components = cc
            .stats
            .iter()
            .enumerate()
            .map(|(k, s)| ComponentInfo {
                label: k + 1,
                area: s.area,
                bbox: [s.left, s.top, s.width, s.height],
                centroid: s.centroid,
            })
            .collect();
        Ok(ComponentsResponse {
            labels: ctx.main_image("labels", &labels, ImageKind::Labels)?,
            count: cc.count,
            components,
        })
    }
}

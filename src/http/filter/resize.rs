//! `POST /v1/filter/resize`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::kernels::filter::resize::{Interpolation, MAX_SIDE, resize};

/// Interpolation names (cv2's INTER_NEAREST / LINEAR / CUBIC / AREA).
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum InterpolationName {
    /// Nearest neighbour, src = floor(x_dst * scale) (cv2.INTER_NEAREST).
    Nearest,
    /// Bilinear, pixel-centre aligned (cv2.INTER_LINEAR).
    Bilinear,
    /// Bicubic, a = -0.75 (cv2.INTER_CUBIC).
    Bicubic,
    /// Pixel-area mean when shrinking (cv2.INTER_AREA).
    Area,
}

/// Resize request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ResizeRequest {
    /// The image (every channel is resampled).
    pub image: ImageInput,
    /// Output width in pixels, in [1, 65536].
    pub width: usize,
    /// Output height in pixels, in [1, 65536].
    pub height: usize,
    /// Interpolation (default `bilinear`).
    #[serde(default)]
    pub interpolation: Option<InterpolationName>,
}

/// Resize answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct ResizeResponse {
    /// The resized image (default encoding `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Resize;

impl Operation for Resize {
    type Request = ResizeRequest;
    type Response = ResizeResponse;
    const PATH: &'static str = "/v1/filter/resize";
    const SUMMARY: &'static str =
        "Resize: nearest, bilinear, bicubic, area (cv2.resize conventions)";
    const DESCRIPTION: &'static str = "Separable resampling with OpenCV's pixel-centre alignment x_src = (x_dst + 0.5) * scale - 0.5 (nearest: floor(x_dst * scale)); bicubic a = -0.75; area averages the footprint when shrinking. Matches cv2.resize on float input within 1e-5.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "width": 12, "height": 9, "interpolation": "area"})
    }

    fn run(req: ResizeRequest, ctx: &mut OpCtx<'_>) -> Result<ResizeResponse, ApiError> {
        ApiError::check_range("width", req.width, 1, MAX_SIDE)?;
        ApiError::check_range("height", req.height, 1, MAX_SIDE)?;
        let interp = match req.interpolation.unwrap_or(InterpolationName::Bilinear) {
            InterpolationName::Nearest => Interpolation::Nearest,
            InterpolationName::Bilinear => Interpolation::Bilinear,
            InterpolationName::Bicubic => Interpolation::Bicubic,
            InterpolationName::Area => Interpolation::Area,
        };
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|stop| resize(&img, req.width, req.height, interp, stop))?;
        Ok(ResizeResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

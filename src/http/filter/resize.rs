//! `POST /v1/filter/resize`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::with_image::WithImage;
use crate::kernels::warp::resize::{Interpolation, SIDE, resize, resize8};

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

/// Resize parameters (the request beside `image`; every channel is resampled).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ResizeOptions {
    /// Output width in pixels (`width * height` at most the service's pixel limit).
    pub width: usize,
    /// Output height in pixels.
    pub height: usize,
    /// Interpolation (default `bilinear`).
    #[serde(default)]
    pub interpolation: Option<InterpolationName>,
}

/// Resize request: the image and [`ResizeOptions`].
pub type ResizeRequest = WithImage<ResizeOptions>;

impl ResizeOptions {
    const WIDTH: FieldLimit = FieldLimit::number("width", SIDE);
    const HEIGHT: FieldLimit = FieldLimit::number("height", SIDE);

    fn validate(&self, max_pixels: u64) -> Result<(usize, usize, Interpolation), ApiError> {
        let w = Self::WIDTH.check(self.width)?;
        let h = Self::HEIGHT.check(self.height)?;
        if (w as u64) * (h as u64) > max_pixels {
            return Err(ApiError::too_large(
                "width",
                format!("{w} x {h} exceeds the limit of {max_pixels} pixels"),
            ));
        }
        let interp = match self.interpolation.unwrap_or(InterpolationName::Bilinear) {
            InterpolationName::Nearest => Interpolation::Nearest,
            InterpolationName::Bilinear => Interpolation::Bilinear,
            InterpolationName::Bicubic => Interpolation::Bicubic,
            InterpolationName::Area => Interpolation::Area,
        };
        Ok((w, h, interp))
    }
}

impl Limited for ResizeOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::WIDTH, Self::HEIGHT];
}

impl FilterStep for ResizeOptions {
    fn plan(&self, max_pixels: u64) -> Result<StepPlan, ApiError> {
        let (w, h, i) = self.validate(max_pixels)?;
        Ok(StepPlan::unit(move |img, stop| resize(img, w, h, i, stop)))
    }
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

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<ResizeRequest>(), limits::of::<ResizeOptions>()]
    }

    fn run(req: ResizeRequest, ctx: &mut OpCtx<'_>) -> Result<ResizeResponse, ApiError> {
        let (w, h, interp) = req.params.validate(ctx.max_pixels())?;
        // 8-bit in and out: the float arithmetic on the bytes (the same bytes as the float
        // path's PNG), a quarter of the memory traffic.
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit);
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| resize8(img, w, h, interp, stop),
            |img, stop| resize(img, w, h, interp, stop),
        )?;
        Ok(ResizeResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

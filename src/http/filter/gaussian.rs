//! `POST /v1/filter/gaussian`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::http::with_image::WithImage;
use crate::kernels::Padding;
use crate::kernels::filter::gaussian::{SIGMA, gaussian_blur_xy};
use crate::kernels::filter::gaussian8::{MAX_SIGMA8, gaussian_blur8};

/// Gaussian blur parameters (the request beside `image`; a pipeline step as they are).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GaussianOptions {
    /// Standard deviation in pixels. The kernel radius is OpenCV's rule for float images,
    /// about 4 sigma.
    pub sigma: f32,
    /// Standard deviation along columns when it differs from `sigma` (which is then along rows).
    #[serde(default)]
    pub sigma_y: Option<f32>,
    /// Border handling (default `reflect`, OpenCV's BORDER_REFLECT_101 as GaussianBlur).
    #[serde(default)]
    pub padding: Option<PaddingName>,
    /// The constant outside the image with `padding: constant` (default 0).
    #[serde(default)]
    pub value: Option<f32>,
}

/// Gaussian blur request: the image (every channel is blurred) and [`GaussianOptions`].
pub type GaussianRequest = WithImage<GaussianOptions>;

/// Validated Gaussian parameters.
#[derive(Debug, Clone, Copy)]
struct Blur {
    sigma: f32,
    sigma_y: f32,
    padding: Padding,
}

impl GaussianOptions {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
    const SIGMA_Y: FieldLimit = FieldLimit::number("sigma_y", SIGMA);

    fn validate(&self) -> Result<Blur, ApiError> {
        let padding = padding(self.padding, self.value, PaddingName::Reflect)?;
        let sigma = Self::SIGMA.check(self.sigma)?;
        let sigma_y = Self::SIGMA_Y.check(self.sigma_y.unwrap_or(sigma))?;
        Ok(Blur {
            sigma,
            sigma_y,
            padding,
        })
    }
}

impl Limited for GaussianOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA, Self::SIGMA_Y];
}

impl FilterStep for GaussianOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let b = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| {
            gaussian_blur_xy(img, b.sigma, b.sigma_y, b.padding, stop)
        }))
    }
}

/// Gaussian blur answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GaussianResponse {
    /// The blurred image (default encoding `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Gaussian;

impl Operation for Gaussian {
    type Request = GaussianRequest;
    type Response = GaussianResponse;
    const PATH: &'static str = "/v1/filter/gaussian";
    const SUMMARY: &'static str = "Gaussian blur (separable), any padding";
    const DESCRIPTION: &'static str = "Separable Gaussian with normalised taps, like cv2.GaussianBlur(ksize=(0,0), borderType=BORDER_REFLECT_101) within 1/255. An 8-bit file whose answer is an 8-bit PNG (sigma up to 20) is filtered in 16-bit fixed point with OpenCV's 8-bit kernel size round(6 sigma + 1) | 1; otherwise in f32 with OpenCV's float size round(8 sigma + 1) | 1. The two differ by the truncated tail, below one level.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "sigma": 3.0, "padding": "reflect"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<GaussianRequest>(),
            limits::of::<GaussianOptions>(),
        ]
    }

    fn run(req: GaussianRequest, ctx: &mut OpCtx<'_>) -> Result<GaussianResponse, ApiError> {
        let b = req.params.validate()?;
        // 8-bit in and 8-bit out: the fixed-point kernel (OpenCV's 8-bit taps); else float.
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit)
            && b.padding.constant_is_8bit()
            && b.sigma.max(b.sigma_y) <= MAX_SIGMA8;
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| gaussian_blur8(img, b.sigma, b.sigma_y, b.padding, stop),
            |img, stop| gaussian_blur_xy(img, b.sigma, b.sigma_y, b.padding, stop),
        )?;
        Ok(GaussianResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

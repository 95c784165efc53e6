//! `POST /v1/filter/unsharp` and `POST /v1/filter/translate`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::http::with_image::WithImage;
use crate::kernels::filter::gaussian::SIGMA;
use crate::kernels::filter::gaussian8::MAX_SIGMA8;
use crate::kernels::filter::unsharp::{
    AMOUNT, THRESHOLD, UnsharpParams, unsharp_mask, unsharp_mask8,
};
use crate::kernels::warp::translate::{
    Interpolation, SHIFT, TranslateParams, translate, translate8,
};

/// Unsharp-mask parameters (the request beside `image`; every channel is sharpened).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UnsharpOptions {
    /// Blur standard deviation in pixels.
    pub sigma: f32,
    /// Gain `a` in (1 + a) I - a G*I (default 1).
    #[serde(default)]
    pub amount: Option<f32>,
    /// Only sharpen where |I - G*I| is at least this (default 0).
    #[serde(default)]
    pub threshold: Option<f32>,
}

/// Unsharp-mask request: the image and [`UnsharpOptions`].
pub type UnsharpRequest = WithImage<UnsharpOptions>;

impl UnsharpOptions {
    fn validate(&self) -> Result<UnsharpParams, ApiError> {
        Ok(UnsharpParams {
            sigma: Self::SIGMA.check(self.sigma)?,
            amount: Self::AMOUNT.check(self.amount.unwrap_or(1.0))?,
            threshold: Self::THRESHOLD.check(self.threshold.unwrap_or(0.0))?,
            ..UnsharpParams::default()
        })
    }
}

impl FilterStep for UnsharpOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let p = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| unsharp_mask(img, &p, stop)))
    }
}

/// An image answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct FilteredImage {
    /// The result (default `png`).
    pub image: ImageOutput,
}

/// The unsharp operation.
pub struct Unsharp;

impl Operation for Unsharp {
    type Request = UnsharpRequest;
    type Response = FilteredImage;
    const PATH: &'static str = "/v1/filter/unsharp";
    const SUMMARY: &'static str = "Unsharp masking: (1 + a) I - a G*I";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "sigma": 2.0, "amount": 1.5})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<UnsharpRequest>(),
            limits::of::<UnsharpOptions>(),
        ]
    }

    fn run(req: UnsharpRequest, ctx: &mut OpCtx<'_>) -> Result<FilteredImage, ApiError> {
        let params = req.params.validate()?;
        // 8-bit in and out: OpenCV's 8-bit unsharp (the fixed-point Gaussian, then the sum).
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit)
            && params.padding.constant_is_8bit()
            && params.sigma <= MAX_SIGMA8;
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| unsharp_mask8(img, &params, stop),
            |img, stop| unsharp_mask(img, &params, stop),
        )?;
        Ok(FilteredImage {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

/// Interpolation kernels for sub-pixel shifts.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ShiftInterpolation {
    /// 2 taps.
    Bilinear,
    /// Keys cubic (a = -0.5), 4 taps (default).
    Cubic,
    /// Lanczos, 3 lobes, 6 taps.
    Lanczos3,
}

/// Translation request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TranslateRequest {
    /// The image (every channel).
    pub image: ImageInput,
    /// Shift to the right in pixels (|dx| <= 1e6).
    pub dx: f32,
    /// Shift downwards in pixels.
    pub dy: f32,
    /// `cubic` (default), `bilinear`, `lanczos3`. Integer shifts are exact copies.
    #[serde(default)]
    pub interpolation: Option<ShiftInterpolation>,
    /// What comes in from outside (default `zero`).
    #[serde(default)]
    pub padding: Option<PaddingName>,
    /// The constant with `padding: constant`.
    #[serde(default)]
    pub value: Option<f32>,
}

/// The translate operation.
pub struct Translate;

impl Operation for Translate {
    type Request = TranslateRequest;
    type Response = FilteredImage;
    const PATH: &'static str = "/v1/filter/translate";
    const SUMMARY: &'static str =
        "Sub-pixel shift by convolution with a shifted interpolation kernel";
    const DESCRIPTION: &'static str = "out(x, y) = in(x - dx, y - dy), separable: a row pass and a column pass with the interpolation kernel's taps at the fractional offset.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "dx": 3.25, "dy": -1.5, "interpolation": "lanczos3"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<TranslateRequest>()]
    }

    fn run(req: TranslateRequest, ctx: &mut OpCtx<'_>) -> Result<FilteredImage, ApiError> {
        TranslateRequest::DX.check(req.dx)?;
        TranslateRequest::DY.check(req.dy)?;
        let padding = padding(req.padding, req.value, PaddingName::Zero)?;
        let interpolation = match req.interpolation.unwrap_or(ShiftInterpolation::Cubic) {
            ShiftInterpolation::Bilinear => Interpolation::Bilinear,
            ShiftInterpolation::Cubic => Interpolation::Cubic,
            ShiftInterpolation::Lanczos3 => Interpolation::Lanczos3,
        };
        let params = TranslateParams {
            dx: req.dx,
            dy: req.dy,
            interpolation,
            padding,
        };
        // 8-bit in and out: the taps on the bytes (within one level of the float path).
        let eight_bit =
            ctx.main_output_is_8bit(ImageKind::Unit) && params.padding.constant_is_8bit();
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| translate8(img, &params, stop),
            |img, stop| translate(img, &params, stop),
        )?;
        Ok(FilteredImage {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

impl UnsharpOptions {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
    const AMOUNT: FieldLimit = FieldLimit::number("amount", AMOUNT);
    const THRESHOLD: FieldLimit = FieldLimit::number("threshold", THRESHOLD);
}

impl Limited for UnsharpOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA, Self::AMOUNT, Self::THRESHOLD];
}

impl TranslateRequest {
    const DX: FieldLimit = FieldLimit::number("dx", SHIFT);
    const DY: FieldLimit = FieldLimit::number("dy", SHIFT);
}

impl Limited for TranslateRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::DX, Self::DY];
}

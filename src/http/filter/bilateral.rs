//! `POST /v1/filter/bilateral`.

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
use crate::kernels::filter::bilateral::{
    BilateralMethod, BilateralParams, DIAMETER, SIGMA_RANGE, SIGMA_SPACE, bilateral, bilateral8,
};

/// Bilateral algorithm by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum BilateralMethodName {
    /// Brute-force sum over the circular window (cv2.bilateralFilter).
    Exact,
    /// Bilateral grid approximation (cost independent of sigma_space).
    Grid,
}

/// Bilateral parameters (the request beside `image`: gray, RGB (range distance = L1 over
/// R, G, B as OpenCV) or RGBA).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BilateralOptions {
    /// Spatial standard deviation in pixels.
    pub sigma_space: f32,
    /// Range standard deviation in image units (1 = full scale; cv2's sigmaColor / 255).
    pub sigma_range: f32,
    /// Window diameter (default 2 round(1.5 sigma_space) + 1, rounding half to even as
    /// OpenCV: d = 9 for sigma_space 3); exact method only.
    #[serde(default)]
    pub diameter: Option<usize>,
    /// `exact` (default) or `grid`.
    #[serde(default)]
    pub method: Option<BilateralMethodName>,
}

/// Bilateral request: the image and [`BilateralOptions`].
pub type BilateralRequest = WithImage<BilateralOptions>;

impl BilateralOptions {
    fn validate(&self) -> Result<BilateralParams, ApiError> {
        Self::SIGMA_SPACE.check(self.sigma_space)?;
        Self::SIGMA_RANGE.check(self.sigma_range)?;
        if let Some(d) = self.diameter {
            Self::DIAMETER.check(d)?;
        }
        Ok(BilateralParams {
            sigma_space: self.sigma_space,
            sigma_range: self.sigma_range,
            diameter: self.diameter,
            method: match self.method.unwrap_or(BilateralMethodName::Exact) {
                BilateralMethodName::Exact => BilateralMethod::Exact,
                BilateralMethodName::Grid => BilateralMethod::Grid,
            },
        })
    }
}

impl FilterStep for BilateralOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let p = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| bilateral(img, &p, stop)))
    }
}

/// Bilateral answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct BilateralResponse {
    /// The filtered image (default encoding `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Bilateral;

impl Operation for Bilateral {
    type Request = BilateralRequest;
    type Response = BilateralResponse;
    const PATH: &'static str = "/v1/filter/bilateral";
    const SUMMARY: &'static str = "Edge-preserving bilateral filter, exact or bilateral grid";
    const DESCRIPTION: &'static str = "Exact: cv2.bilateralFilter's definition (circular window, BORDER_REFLECT_101, L1 colour distance); on 8-bit input it rounds to OpenCV's output. Grid: Paris-Durand/Chen bilateral grid on the gray guide.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "sigma_space": 3.0, "sigma_range": 0.1})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<BilateralRequest>(),
            limits::of::<BilateralOptions>(),
        ]
    }

    fn run(req: BilateralRequest, ctx: &mut OpCtx<'_>) -> Result<BilateralResponse, ApiError> {
        let params = req.params.validate()?;
        // An 8-bit input whose answer is an 8-bit PNG runs on the bytes and rounds there (the
        // PNG would round the f32 result the same way up to halfway cases).
        let bytes_out =
            params.method == BilateralMethod::Exact && ctx.main_output_is_8bit(ImageKind::Unit);
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            bytes_out,
            |img, stop| bilateral8(img, &params, stop),
            |img, stop| bilateral(img, &params, stop),
        )?;
        Ok(BilateralResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

impl BilateralOptions {
    const SIGMA_SPACE: FieldLimit = FieldLimit::number("sigma_space", SIGMA_SPACE);
    const SIGMA_RANGE: FieldLimit = FieldLimit::number("sigma_range", SIGMA_RANGE);
    const DIAMETER: FieldLimit = FieldLimit::number("diameter", DIAMETER);
}

impl Limited for BilateralOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA_SPACE, Self::SIGMA_RANGE, Self::DIAMETER];
}

//! `POST /v1/filter/equalize`: histogram equalisation and CLAHE.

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
use crate::kernels::filter::equalize::{
    CLIP_LIMIT, ClaheParams, EqualizeParams, TILES, equalize, equalize8,
};

/// Equalisation parameters (the request beside `image`; colour images are equalised
/// channel by channel).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EqualizeOptions {
    /// Use CLAHE instead of global equalisation (default false).
    #[serde(default)]
    pub clahe: Option<bool>,
    /// CLAHE clip limit relative to a uniform histogram (0: no clipping; default 40 as
    /// cv2.createCLAHE).
    #[serde(default)]
    pub clip_limit: Option<f32>,
    /// CLAHE tiles across (default 8; at most the image width).
    #[serde(default)]
    pub tiles_x: Option<usize>,
    /// CLAHE tiles down (default 8; at most the image height).
    #[serde(default)]
    pub tiles_y: Option<usize>,
}

/// Equalisation request: the image and [`EqualizeOptions`].
pub type EqualizeRequest = WithImage<EqualizeOptions>;

impl EqualizeOptions {
    fn validate(&self) -> Result<EqualizeParams, ApiError> {
        let clahe = self.clahe.unwrap_or(false);
        if !clahe {
            for (field, set) in [
                ("clip_limit", self.clip_limit.is_some()),
                ("tiles_x", self.tiles_x.is_some()),
                ("tiles_y", self.tiles_y.is_some()),
            ] {
                if set {
                    return Err(ApiError::invalid(field, "applies only with clahe: true"));
                }
            }
        }
        let d = ClaheParams::default();
        let p = ClaheParams {
            clip_limit: self.clip_limit.unwrap_or(d.clip_limit),
            tiles_x: self.tiles_x.unwrap_or(d.tiles_x),
            tiles_y: self.tiles_y.unwrap_or(d.tiles_y),
        };
        Self::CLIP_LIMIT.check(p.clip_limit)?;
        Self::TILES_X.check(p.tiles_x)?;
        Self::TILES_Y.check(p.tiles_y)?;
        let params = EqualizeParams {
            clahe: clahe.then_some(p),
        };
        Ok(params)
    }
}

impl FilterStep for EqualizeOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let p = self.validate()?;
        Ok(StepPlan::unit(move |img, _| equalize(img, &p)))
    }
}

/// Equalisation answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct EqualizeResponse {
    /// The equalised image (default encoding `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Equalize;

impl Operation for Equalize {
    type Request = EqualizeRequest;
    type Response = EqualizeResponse;
    const PATH: &'static str = "/v1/filter/equalize";
    const SUMMARY: &'static str =
        "Histogram equalisation (cv2.equalizeHist) or CLAHE (cv2.createCLAHE)";
    const DESCRIPTION: &'static str = "Global: OpenCV's equalizeHist map on 8-bit levels (float input: one bin per distinct value). CLAHE: OpenCV's algorithm (clip, redistribute, bilinear tile interpolation) on 8-bit levels. Both bit-exact with OpenCV on 8-bit input.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "clahe": true, "clip_limit": 2.0})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<EqualizeRequest>(),
            limits::of::<EqualizeOptions>(),
        ]
    }

    fn run(req: EqualizeRequest, ctx: &mut OpCtx<'_>) -> Result<EqualizeResponse, ApiError> {
        let params = req.params.validate()?;
        // 8-bit in and out: the byte kernel (the same levels the float path computes).
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit);
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, _| equalize8(img, &params),
            |img, _| equalize(img, &params),
        )?;
        Ok(EqualizeResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

impl EqualizeOptions {
    const CLIP_LIMIT: FieldLimit = FieldLimit::number("clip_limit", CLIP_LIMIT);
    const TILES_X: FieldLimit = FieldLimit::number("tiles_x", TILES);
    const TILES_Y: FieldLimit = FieldLimit::number("tiles_y", TILES);
}

impl Limited for EqualizeOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::CLIP_LIMIT, Self::TILES_X, Self::TILES_Y];
}

//! Pixelwise routes: `grayscale`, `lut`, `color-sharpen`, `tone`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::sharpen::FilteredImage;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited, exactly_one};
use crate::http::op::{OpCtx, Operation};
use crate::http::with_image::WithImage;
use crate::kernels::filter::pixelwise::grayscale8;
use crate::kernels::filter::pixelwise::{
    BRIGHTNESS, CONTRAST, Curve, GAMMA, LutMode, MAX_POINTS, SHARPEN_AMOUNT, TABLE_LEN, ToneParams,
    color_sharpen, lut, lut8, tone,
};
use crate::kernels::filter::{GrayWeights, grayscale};

/// Gray weights.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Weights {
    /// (R + G + B) / 3, the course's gray (default).
    Mean,
    /// Rec. 601 luma 0.299 R + 0.587 G + 0.114 B (OpenCV's RGB2GRAY).
    Rec601,
    /// Rec. 709 luma 0.2126 R + 0.7152 G + 0.0722 B.
    Rec709,
}

/// Grayscale parameters (the request beside `image`, an RGB(A) or gray image).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GrayscaleOptions {
    /// `mean` (default), `rec601`, `rec709`.
    #[serde(default)]
    pub weights: Option<Weights>,
}

/// Grayscale request: the image and [`GrayscaleOptions`].
pub type GrayscaleRequest = WithImage<GrayscaleOptions>;

impl GrayscaleOptions {
    fn validate(&self) -> GrayWeights {
        match self.weights.unwrap_or(Weights::Mean) {
            Weights::Mean => GrayWeights::Mean,
            Weights::Rec601 => GrayWeights::Rec601,
            Weights::Rec709 => GrayWeights::Rec709,
        }
    }
}

impl FilterStep for GrayscaleOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let w = self.validate();
        Ok(StepPlan::unit(move |img, _| grayscale(img, w)))
    }
}

/// The grayscale operation.
pub struct Grayscale;

impl Operation for Grayscale {
    type Request = GrayscaleRequest;
    type Response = FilteredImage;
    const PATH: &'static str = "/v1/filter/grayscale";
    const SUMMARY: &'static str = "One channel: mean of R, G, B, or Rec. 601 / 709 luma";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "weights": "rec601"})
    }

    fn run(req: GrayscaleRequest, ctx: &mut OpCtx<'_>) -> Result<FilteredImage, ApiError> {
        let w = req.params.validate();
        // 8-bit in and 8-bit out: the byte kernel (the same bytes as the float path's PNG).
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit);
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, _| grayscale8(img, w),
            |img, _| grayscale(img, w),
        )?;
        Ok(FilteredImage {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

/// What a LUT maps.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum LutModeName {
    /// Every channel through the curve (default).
    PerChannel,
    /// The intensity mean(R, G, B) through the curve, colour scaled by f(I)/I (hue kept).
    Intensity,
}

/// LUT request: exactly one of `table` or `points`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LutRequest {
    /// The image.
    pub image: ImageInput,
    /// 256 outputs indexed by the 8-bit level round(255 v).
    #[serde(default)]
    pub table: Option<Vec<f32>>,
    /// Control points [x, y] with increasing x: piecewise-linear, constant beyond the ends.
    #[serde(default)]
    pub points: Option<Vec<[f32; 2]>>,
    /// `per-channel` (default) or `intensity`.
    #[serde(default)]
    pub mode: Option<LutModeName>,
}

/// The LUT operation.
pub struct Lut;

impl Operation for Lut {
    type Request = LutRequest;
    type Response = FilteredImage;
    const PATH: &'static str = "/v1/filter/lut";
    const SUMMARY: &'static str =
        "Tone curve: a 256-entry table or piecewise-linear control points";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "points": [[0, 0], [0.5, 0.7], [1, 1]], "mode": "intensity"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<LutRequest>()]
    }

    fn run(req: LutRequest, ctx: &mut OpCtx<'_>) -> Result<FilteredImage, ApiError> {
        exactly_one(&[
            ("table", req.table.is_some()),
            ("points", req.points.is_some()),
        ])?;
        let curve = match (req.table, req.points) {
            (Some(t), _) => {
                LutRequest::TABLE.check_len(t.len())?;
                Curve::Table(t)
            }
            (_, p) => {
                let p = p.unwrap_or_default();
                LutRequest::POINTS.check_len(p.len())?;
                Curve::Points(p.into_iter().map(|[x, y]| (x, y)).collect())
            }
        };
        let mode = match req.mode.unwrap_or(LutModeName::PerChannel) {
            LutModeName::PerChannel => LutMode::PerChannel,
            LutModeName::Intensity => LutMode::Intensity,
        };
        let img = ctx.decode_any("image", &req.image)?;
        // Per-channel on 8-bit in and out: one byte table (the same bytes as the float path's
        // PNG); the intensity mode of a colour image stays in float.
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit)
            && (mode == LutMode::PerChannel || img.channels() < 3);
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, _| lut8(img, &curve, mode).expect("per-channel or gray"),
            |img, _| lut(img, &curve, mode),
        )?;
        Ok(FilteredImage {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

/// Colour-sharpen request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ColorSharpenRequest {
    /// An RGB image.
    pub image: ImageInput,
    /// I + amount (I - gray): positive saturates, negative desaturates.
    pub amount: f32,
}

/// The colour-sharpen operation.
pub struct ColorSharpen;

impl Operation for ColorSharpen {
    type Request = ColorSharpenRequest;
    type Response = FilteredImage;
    const PATH: &'static str = "/v1/filter/color-sharpen";
    const SUMMARY: &'static str = "Add or subtract amount x (image - gray)";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "amount": 0.5})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<ColorSharpenRequest>()]
    }

    fn run(req: ColorSharpenRequest, ctx: &mut OpCtx<'_>) -> Result<FilteredImage, ApiError> {
        ColorSharpenRequest::AMOUNT.check(req.amount)?;
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|_| color_sharpen(&img, req.amount))?;
        Ok(FilteredImage {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

/// Tone request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ToneRequest {
    /// The image.
    pub image: ImageInput,
    /// Added last (default 0).
    #[serde(default)]
    pub brightness: Option<f32>,
    /// Multiplies the distance from 0.5 (default 1; negative inverts).
    #[serde(default)]
    pub contrast: Option<f32>,
    /// Exponent applied first to the clamped value, (0, 100] (default 1).
    #[serde(default)]
    pub gamma: Option<f32>,
}

/// The tone operation.
pub struct Tone;

impl Operation for Tone {
    type Request = ToneRequest;
    type Response = FilteredImage;
    const PATH: &'static str = "/v1/filter/tone";
    const SUMMARY: &'static str = "Gamma, contrast and brightness: c (v^gamma - 0.5) + 0.5 + b";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "gamma": 0.8, "contrast": 1.2, "brightness": 0.05})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<ToneRequest>()]
    }

    fn run(req: ToneRequest, ctx: &mut OpCtx<'_>) -> Result<FilteredImage, ApiError> {
        let d = ToneParams::default();
        let p = ToneParams {
            brightness: req.brightness.unwrap_or(d.brightness),
            contrast: req.contrast.unwrap_or(d.contrast),
            gamma: req.gamma.unwrap_or(d.gamma),
        };
        ToneRequest::BRIGHTNESS.check(p.brightness)?;
        ToneRequest::CONTRAST.check(p.contrast)?;
        ToneRequest::GAMMA.check(p.gamma)?;
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|_| tone(&img, &p))?;
        Ok(FilteredImage {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

impl LutRequest {
    const TABLE: FieldLimit = FieldLimit::items("table", TABLE_LEN, TABLE_LEN);
    const POINTS: FieldLimit = FieldLimit::items("points", 1, MAX_POINTS);
}

impl Limited for LutRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::TABLE, Self::POINTS];
    const ONE_OF: &'static [&'static [&'static str]] = &[&["table", "points"]];
}

impl ColorSharpenRequest {
    const AMOUNT: FieldLimit = FieldLimit::number("amount", SHARPEN_AMOUNT);
}

impl Limited for ColorSharpenRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::AMOUNT];
}

impl ToneRequest {
    const BRIGHTNESS: FieldLimit = FieldLimit::number("brightness", BRIGHTNESS);
    const CONTRAST: FieldLimit = FieldLimit::number("contrast", CONTRAST);
    const GAMMA: FieldLimit = FieldLimit::number("gamma", GAMMA);
}

impl Limited for ToneRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::BRIGHTNESS, Self::CONTRAST, Self::GAMMA];
}

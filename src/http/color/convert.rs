//! `POST /v1/color/convert`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::kernels::color::{ColorSpace, convert_fast};

/// A colour space.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SpaceName {
    /// Gamma-encoded sRGB in [0, 1].
    Rgb,
    /// CIE XYZ (D65), as skimage rgb2xyz.
    Xyz,
    /// Y'UV, as skimage rgb2yuv.
    Yuv,
    /// rg chromaticity and intensity (r, g, L) = (R/L, G/L, R+G+B), API.md's `rg`; `rgl` is
    /// accepted as another name for it.
    #[serde(alias = "rgl")]
    Rg,
    /// Hue in [0, 1), saturation, value, as skimage rgb2hsv.
    Hsv,
    /// CIE L*a*b* (D65), as skimage rgb2lab (L in [0, 100]).
    Lab,
}

impl From<SpaceName> for ColorSpace {
    fn from(s: SpaceName) -> Self {
        match s {
            SpaceName::Rgb => ColorSpace::Rgb,
            SpaceName::Xyz => ColorSpace::Xyz,
            SpaceName::Yuv => ColorSpace::Yuv,
            SpaceName::Rg => ColorSpace::Rgl,
            SpaceName::Hsv => ColorSpace::Hsv,
            SpaceName::Lab => ColorSpace::Lab,
        }
    }
}

/// Conversion request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ConvertRequest {
    /// A 3-channel image in `from` (send `raw`/`pfm` for spaces outside [0, 1]).
    pub image: ImageInput,
    /// Space of the input (default `rgb`).
    #[serde(default)]
    pub from: Option<SpaceName>,
    /// Space of the output.
    pub to: SpaceName,
}

/// Conversion answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConvertResponse {
    /// The converted image (default `png` for rgb, else `raw`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Convert;

impl Operation for Convert {
    type Request = ConvertRequest;
    type Response = ConvertResponse;
    const PATH: &'static str = "/v1/color/convert";
    const SUMMARY: &'static str =
        "Colour-space conversion: RGB, XYZ, YUV, rg chromaticity (rg), HSV, Lab";
    const DESCRIPTION: &'static str = "Formulas of scikit-image (rgb2xyz, rgb2lab D65, rgb2hsv, rgb2yuv) within 1e-3 (Lab 0.02); every pair through sRGB, no clipping, round trips within 1e-4.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "from": "rgb", "to": "lab"})
    }

    fn run(req: ConvertRequest, ctx: &mut OpCtx<'_>) -> Result<ConvertResponse, ApiError> {
        let from = req.from.unwrap_or(SpaceName::Rgb);
        let img = ctx.decode("image", &req.image)?;
        if img.channels() != 3 {
            return Err(ApiError::invalid(
                "image",
                format!("needs 3 channels, got {}", img.channels()),
            ));
        }
        let out = ctx.kernel(|_| convert_fast(&img, from.into(), req.to.into()))?;
        let kind = if req.to == SpaceName::Rgb {
            ImageKind::Unit
        } else {
            ImageKind::Field
        };
        Ok(ConvertResponse {
            image: ctx.main_image("image", &out, kind)?,
        })
    }
}

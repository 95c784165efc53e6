//! `POST /v1/color/constancy`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::color::{ConstancyParams, IlluminantEstimate, PERCENTILE, TARGET, constancy};

/// Illuminant estimator.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ConstancyMethodName {
    /// Mean colour.
    GrayWorld,
    /// Per-channel `percentile` (100 = max-RGB).
    WhitePatch,
}

/// Colour-constancy request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ConstancyRequest {
    /// A 3-channel image.
    pub image: ImageInput,
    /// Estimator (default `gray-world`).
    #[serde(default)]
    pub method: Option<ConstancyMethodName>,
    /// `white-patch` percentile (default 99).
    #[serde(default)]
    pub percentile: Option<f32>,
    /// Target illuminant `[r, g, b]`, any scale (default neutral [1, 1, 1]).
    #[serde(default)]
    pub target: Option<[f32; 3]>,
    /// Clip the corrected image to [0, 1] (default true).
    #[serde(default)]
    pub clip: Option<bool>,
}

/// Colour-constancy answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConstancyResponse {
    /// The von Kries corrected image (default `png`).
    pub image: ImageOutput,
    /// The illuminant estimate (r, g, b), normalised to unit sum.
    pub illuminant: [f32; 3],
}

/// The operation.
pub struct Constancy;

impl Operation for Constancy {
    type Request = ConstancyRequest;
    type Response = ConstancyResponse;
    const PATH: &'static str = "/v1/color/constancy";
    const SUMMARY: &'static str =
        "Colour constancy: gray world or white patch, von Kries correction";
    const DESCRIPTION: &'static str = "Estimates the illuminant e (unit sum) and scales channel c by t_c / e_c toward the unit-sum target t.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "method": "white-patch", "percentile": 99})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<ConstancyRequest>()]
    }

    fn run(req: ConstancyRequest, ctx: &mut OpCtx<'_>) -> Result<ConstancyResponse, ApiError> {
        let method = match req.method.unwrap_or(ConstancyMethodName::GrayWorld) {
            ConstancyMethodName::GrayWorld => {
                if req.percentile.is_some() {
                    return Err(ApiError::invalid(
                        "percentile",
                        "applies only with method \"white-patch\"",
                    ));
                }
                IlluminantEstimate::GrayWorld
            }
            ConstancyMethodName::WhitePatch => IlluminantEstimate::WhitePatch {
                percentile: ConstancyRequest::PERCENTILE.check(req.percentile.unwrap_or(99.0))?,
            },
        };
        let target = req.target.unwrap_or([1.0; 3]);
        ConstancyRequest::TARGET.check_each(&target)?;
        let params = ConstancyParams {
            method,
            target,
            clip: req.clip.unwrap_or(true),
        };
        let img = ctx.decode("image", &req.image)?;
        if img.channels() != 3 {
            return Err(ApiError::invalid(
                "image",
                format!("needs 3 channels, got {}", img.channels()),
            ));
        }
        let (out, est) = ctx.kernel(|_| constancy(&img, &params))?;
        Ok(ConstancyResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
            illuminant: est,
        })
    }
}

impl ConstancyRequest {
    const PERCENTILE: FieldLimit = FieldLimit::number("percentile", PERCENTILE);
    const TARGET: FieldLimit = FieldLimit::each("target", TARGET, 3, 3);
}

impl Limited for ConstancyRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::PERCENTILE, Self::TARGET];
}

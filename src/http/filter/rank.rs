//! `POST /v1/filter/rank`: median, minimum, maximum over a footprint.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::footprint::{
    FOOTPRINT_FORMS, FOOTPRINT_LIMITS, FootprintShapeName, FootprintSpec, footprint,
};
use crate::http::codec::{ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::http::with_image::WithImage;
use crate::kernels::Padding;
use crate::kernels::filter::footprint::Footprint;
use crate::kernels::filter::rank::{RankOp, rank_filter, rank_filter8};

/// Rank operation by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum RankOpName {
    /// The sample of rank `count / 2` (the middle one for odd counts).
    Median,
    /// The smallest sample.
    Min,
    /// The largest sample.
    Max,
}

/// Rank filter parameters (the request beside `image`; every channel is filtered).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RankOptions {
    /// `median` (default), `min` or `max`.
    #[serde(default)]
    pub op: Option<RankOpName>,
    /// The footprint `{"shape": "square" | "cross" | "disk", "size": n}`. Alternatives (give one
    /// form): `size` alone (the square), `shape` with `size`, or `mask`; default the 3 x 3 square.
    #[serde(default)]
    pub footprint: Option<FootprintSpec>,
    /// Footprint shape with `size`, instead of `footprint` (default `square`).
    #[serde(default)]
    pub shape: Option<FootprintShapeName>,
    /// Odd footprint side (default 3), instead of `footprint`.
    #[serde(default)]
    pub size: Option<usize>,
    /// A custom footprint instead of `footprint` or shape/size: rows of 0/1, anchored at its centre.
    #[serde(default)]
    pub mask: Option<Vec<Vec<u8>>>,
    /// Border handling (default `replicate`, as cv2.medianBlur).
    #[serde(default)]
    pub padding: Option<PaddingName>,
    /// The constant outside the image with `padding: constant` (default 0).
    #[serde(default)]
    pub value: Option<f32>,
}

/// Rank filter request: the image and [`RankOptions`].
pub type RankRequest = WithImage<RankOptions>;

impl RankOptions {
    fn validate(&self) -> Result<(RankOp, Footprint, Padding), ApiError> {
        let fp = footprint(
            self.footprint.as_ref(),
            self.shape,
            self.size,
            self.mask.as_deref(),
        )?;
        let padding = padding(self.padding, self.value, PaddingName::Replicate)?;
        let op = match self.op.unwrap_or(RankOpName::Median) {
            RankOpName::Median => RankOp::Median,
            RankOpName::Min => RankOp::Min,
            RankOpName::Max => RankOp::Max,
        };
        Ok((op, fp, padding))
    }
}

impl Limited for RankOptions {
    const LIMITS: &'static [FieldLimit] = FOOTPRINT_LIMITS;
    const AT_MOST_ONE: &'static [&'static [&'static str]] = FOOTPRINT_FORMS;
}

impl FilterStep for RankOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let (op, fp, padding) = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| {
            rank_filter(img, op, &fp, padding, stop)
        }))
    }
}

/// Rank filter answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct RankResponse {
    /// The filtered image (default encoding `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Rank;

impl Operation for Rank {
    type Request = RankRequest;
    type Response = RankResponse;
    const PATH: &'static str = "/v1/filter/rank";
    const SUMMARY: &'static str = "Median / min / max filter over a square, cross, disk or mask";
    const DESCRIPTION: &'static str = "Order statistic over the footprint. 8-bit inputs run on 8-bit kernels (sorting networks for 3x3/5x5 medians, constant-time histogram median for larger squares, van Herk/Gil-Werman min/max): bit-exact with cv2.medianBlur and cv2.erode/dilate (square) on 8-bit data.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "op": "median", "size": 5})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<RankRequest>(),
            limits::of::<RankOptions>(),
            limits::of::<FootprintSpec>(),
        ]
    }

    fn run(req: RankRequest, ctx: &mut OpCtx<'_>) -> Result<RankResponse, ApiError> {
        let (op, fp, padding) = req.params.validate()?;
        // 8-bit input stays 8-bit (the answer is one of the input values) unless a constant
        // border is not an 8-bit level.
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            padding.constant_is_8bit(),
            |img, stop| rank_filter8(img, op, &fp, padding, stop),
            |img, stop| rank_filter(img, op, &fp, padding, stop),
        )?;
        Ok(RankResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

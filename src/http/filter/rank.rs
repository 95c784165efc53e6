//! `POST /v1/filter/rank`: median, minimum, maximum over a footprint.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::footprint::{FootprintShapeName, FootprintSpec, footprint};
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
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

/// Rank filter request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RankRequest {
    /// The image (every channel is filtered).
    pub image: ImageInput,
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
    /// Odd footprint side in [1, 255] (default 3), instead of `footprint`.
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
        json!({"image": {"data": "<base64 PNG>"}, "op": "median", "size": 5})
    }

    fn run(req: RankRequest, ctx: &mut OpCtx<'_>) -> Result<RankResponse, ApiError> {
        let fp = footprint(
            req.footprint.as_ref(),
            req.shape,
            req.size,
            req.mask.as_deref(),
        )?;
        let padding = padding(req.padding, req.value, PaddingName::Replicate)?;
        let op = match req.op.unwrap_or(RankOpName::Median) {
            RankOpName::Median => RankOp::Median,
            RankOpName::Min => RankOp::Min,
            RankOpName::Max => RankOp::Max,
        };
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

//! `POST /v1/filter/rank`: median, minimum, maximum over a footprint.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::kernels::filter::footprint::{Footprint, FootprintShape, MAX_FOOTPRINT};
use crate::kernels::filter::rank::{RankOp, rank_filter, rank_filter8};

/// Footprint shape by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FootprintShapeName {
    /// Every offset of a `size x size` square.
    Square,
    /// The centre row and column of the square.
    Cross,
    /// Every offset within radius `(size - 1) / 2` (scikit-image `disk`).
    Disk,
}

/// The footprint fields shared by `rank` and `morphology`.
pub fn footprint(
    shape: Option<FootprintShapeName>,
    size: Option<usize>,
    mask: Option<&[Vec<u8>]>,
) -> Result<Footprint, ApiError> {
    if let Some(rows) = mask {
        if shape.is_some() || size.is_some() {
            return Err(ApiError::invalid(
                "mask",
                "give either mask or shape/size, not both",
            ));
        }
        let h = rows.len();
        let w = rows.first().map_or(0, Vec::len);
        if h == 0 || w == 0 || h > MAX_FOOTPRINT || w > MAX_FOOTPRINT {
            return Err(ApiError::invalid(
                "mask",
                format!("must be 1 to {MAX_FOOTPRINT} rows of 1 to {MAX_FOOTPRINT} columns"),
            ));
        }
        if rows.iter().any(|r| r.len() != w) {
            return Err(ApiError::invalid("mask", "rows must have equal lengths"));
        }
        if rows.iter().flatten().any(|&v| v > 1) {
            return Err(ApiError::invalid("mask", "cells must be 0 or 1"));
        }
        let cells = rows.iter().flatten().map(|&v| v == 1).collect();
        return Footprint::from_mask(w, h, cells, None)
            .map_err(|e| ApiError::invalid("mask", e.to_string()));
    }
    let size = size.unwrap_or(3);
    if size.is_multiple_of(2) || !(1..=MAX_FOOTPRINT).contains(&size) {
        return Err(ApiError::invalid(
            "size",
            format!("must be an odd integer in [1, {MAX_FOOTPRINT}], got {size}"),
        ));
    }
    let shape = match shape.unwrap_or(FootprintShapeName::Square) {
        FootprintShapeName::Square => FootprintShape::Square,
        FootprintShapeName::Cross => FootprintShape::Cross,
        FootprintShapeName::Disk => FootprintShape::Disk,
    };
    Footprint::new(shape, size).map_err(|e| ApiError::invalid("size", e.to_string()))
}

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
    /// Footprint shape (default `square`).
    #[serde(default)]
    pub shape: Option<FootprintShapeName>,
    /// Odd footprint side in [1, 255] (default 3).
    #[serde(default)]
    pub size: Option<usize>,
    /// A custom footprint instead of shape/size: rows of 0/1, anchored at its centre.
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
        json!({"image": examples::gray(), "op": "median", "size": 5})
    }

    fn run(req: RankRequest, ctx: &mut OpCtx<'_>) -> Result<RankResponse, ApiError> {
        let fp = footprint(req.shape, req.size, req.mask.as_deref())?;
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

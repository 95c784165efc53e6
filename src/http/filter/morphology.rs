//! `POST /v1/filter/morphology`: erode, dilate, open, close.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::rank::{FootprintShapeName, footprint};
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::kernels::filter::morphology::{MAX_ITERATIONS, MorphOp, morphology, morphology8};

/// Morphological operation by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum MorphOpName {
    /// Minimum over the footprint.
    Erode,
    /// Maximum over the reflected footprint.
    Dilate,
    /// Erode then dilate.
    Open,
    /// Dilate then erode.
    Close,
}

/// Morphology request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MorphologyRequest {
    /// The image, gray or binary (0/1); every channel is processed.
    pub image: ImageInput,
    /// The operation.
    pub op: MorphOpName,
    /// Footprint shape (default `square`).
    #[serde(default)]
    pub shape: Option<FootprintShapeName>,
    /// Odd footprint side in [1, 255] (default 3).
    #[serde(default)]
    pub size: Option<usize>,
    /// A custom footprint instead of shape/size: rows of 0/1, anchored at its centre.
    #[serde(default)]
    pub mask: Option<Vec<Vec<u8>>>,
    /// Repetitions in [1, 100] (default 1); open/close do all erosions then all dilations.
    #[serde(default)]
    pub iterations: Option<usize>,
}

/// Morphology answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct MorphologyResponse {
    /// The result (default encoding `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Morphology;

impl Operation for Morphology {
    type Request = MorphologyRequest;
    type Response = MorphologyResponse;
    const PATH: &'static str = "/v1/filter/morphology";
    const SUMMARY: &'static str =
        "Erode / dilate / open / close with a square, cross, disk or mask";
    const DESCRIPTION: &'static str = "Pixels outside the image are absent (OpenCV's default border). Bit-exact with cv2.erode/dilate/morphologyEx on 8-bit data for symmetric footprints (dilation uses the reflected footprint).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "op": "open", "shape": "disk", "size": 7})
    }

    fn run(req: MorphologyRequest, ctx: &mut OpCtx<'_>) -> Result<MorphologyResponse, ApiError> {
        let fp = footprint(req.shape, req.size, req.mask.as_deref())?;
        let iterations = req.iterations.unwrap_or(1);
        ApiError::check_range("iterations", iterations, 1, MAX_ITERATIONS)?;
        let op = match req.op {
            MorphOpName::Erode => MorphOp::Erode,
            MorphOpName::Dilate => MorphOp::Dilate,
            MorphOpName::Open => MorphOp::Open,
            MorphOpName::Close => MorphOp::Close,
        };
        let img = ctx.decode_any("image", &req.image)?;
        let out = ctx.kernel_u8_or_f32(
            img,
            true,
            |img, stop| morphology8(img, op, &fp, iterations, stop),
            |img, stop| morphology(img, op, &fp, iterations, stop),
        )?;
        Ok(MorphologyResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

//! `POST /v1/filter/morphology`: erode, dilate, open, close.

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
use crate::http::with_image::WithImage;
use crate::kernels::filter::footprint::Footprint;
use crate::kernels::filter::morphology::{ITERATIONS, MorphOp, morphology, morphology8};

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

/// Morphology parameters (the request beside `image`, gray or binary 0/1; every channel is
/// processed).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MorphologyOptions {
    /// The operation.
    pub op: MorphOpName,
    /// The footprint `{"shape": "square" | "cross" | "disk", "size": n}` (default the 3 x 3
    /// square). The flat `shape` / `size` and `mask` are alternatives: give one form.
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
    /// Repetitions (default 1); open/close do all erosions then all dilations.
    #[serde(default)]
    pub iterations: Option<usize>,
}

/// Morphology request: the image and [`MorphologyOptions`].
pub type MorphologyRequest = WithImage<MorphologyOptions>;

impl MorphologyOptions {
    const ITERATIONS: FieldLimit = FieldLimit::number("iterations", ITERATIONS);

    fn validate(&self) -> Result<(MorphOp, Footprint, usize), ApiError> {
        let fp = footprint(
            self.footprint.as_ref(),
            self.shape,
            self.size,
            self.mask.as_deref(),
        )?;
        let iterations = Self::ITERATIONS.check(self.iterations.unwrap_or(1))?;
        let op = match self.op {
            MorphOpName::Erode => MorphOp::Erode,
            MorphOpName::Dilate => MorphOp::Dilate,
            MorphOpName::Open => MorphOp::Open,
            MorphOpName::Close => MorphOp::Close,
        };
        Ok((op, fp, iterations))
    }
}

impl Limited for MorphologyOptions {
    const LIMITS: &'static [FieldLimit] =
        &[FOOTPRINT_LIMITS[0], FOOTPRINT_LIMITS[1], Self::ITERATIONS];
    const AT_MOST_ONE: &'static [&'static [&'static str]] = FOOTPRINT_FORMS;
}

impl FilterStep for MorphologyOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let (op, fp, it) = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| {
            morphology(img, op, &fp, it, stop)
        }))
    }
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
        json!({"image": examples::gray(), "op": "open", "footprint": {"shape": "disk", "size": 7}})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<MorphologyRequest>(),
            limits::of::<MorphologyOptions>(),
            limits::of::<FootprintSpec>(),
        ]
    }

    fn run(req: MorphologyRequest, ctx: &mut OpCtx<'_>) -> Result<MorphologyResponse, ApiError> {
        let (op, fp, iterations) = req.params.validate()?;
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

//! `POST /v1/segment/superpixel-filter`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::segment::label_image;
use crate::kernels::segment::slic::{COMPACTNESS, SEGMENTS};
use crate::kernels::segment::{SlicParams, SuperpixelFit, slic, superpixel_filter};

/// The model fitted within each superpixel.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SuperpixelFilterMethodName {
    /// The mean of the channel's finite samples (default).
    Mean,
    /// The least-squares plane `a x + b y + c` through them (slanted disparity, smooth flow).
    Plane,
}

/// Superpixel-filter request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SuperpixelFilterRequest {
    /// The values to filter: any number of channels (NaN samples are ignored and filled).
    pub image: ImageInput,
    /// Gray or RGB image the superpixels are computed on, the size of `image` (default
    /// `image` itself, which must then be gray or RGB).
    #[serde(default)]
    pub guide: Option<ImageInput>,
    /// Requested number of superpixels (default 100).
    #[serde(default)]
    pub segments: Option<usize>,
    /// SLIC compactness (default 10).
    #[serde(default)]
    pub compactness: Option<f32>,
    /// `mean` (default) or `plane`.
    #[serde(default)]
    pub method: Option<SuperpixelFilterMethodName>,
}

impl SuperpixelFilterRequest {
    const SEGMENTS: FieldLimit = FieldLimit::number("segments", SEGMENTS);
    const COMPACTNESS: FieldLimit = FieldLimit::number("compactness", COMPACTNESS);
}

impl Limited for SuperpixelFilterRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::SEGMENTS, Self::COMPACTNESS];
}

/// Superpixel-filter answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct SuperpixelFilterResponse {
    /// The filtered values, the channels of `image` (default `raw`; a superpixel with no
    /// finite sample of a channel is NaN there).
    pub image: ImageOutput,
    /// The superpixels used (default `png16`).
    pub labels: ImageOutput,
    /// Number of superpixels.
    pub count: usize,
}

/// The operation.
pub struct SuperpixelFilterOp;

impl Operation for SuperpixelFilterOp {
    type Request = SuperpixelFilterRequest;
    type Response = SuperpixelFilterResponse;
    const PATH: &'static str = "/v1/segment/superpixel-filter";
    const SUMMARY: &'static str = "Mean or plane fit of every channel within each SLIC superpixel (edge-aware smoothing, disparity/flow cleaning)";
    const DESCRIPTION: &'static str = "SLIC superpixels of `guide` (default `image`), then each channel of `image` replaced within each superpixel by the mean of its finite samples or by their least-squares plane in (x, y) (fewer than 3 or collinear samples: the mean). The main image is `image`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "segments": 8, "method": "mean"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<SuperpixelFilterRequest>()]
    }

    fn run(
        req: SuperpixelFilterRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<SuperpixelFilterResponse, ApiError> {
        let d = SlicParams::default();
        let params = SlicParams {
            segments: SuperpixelFilterRequest::SEGMENTS
                .check(req.segments.unwrap_or(d.segments))?,
            compactness: SuperpixelFilterRequest::COMPACTNESS
                .check(req.compactness.unwrap_or(d.compactness))?,
            ..d
        };
        let fit = match req.method {
            None | Some(SuperpixelFilterMethodName::Mean) => SuperpixelFit::Mean,
            Some(SuperpixelFilterMethodName::Plane) => SuperpixelFit::Plane,
        };
        let img = ctx.decode("image", &req.image)?;
        let guide = match &req.guide {
            Some(g) => {
                let g = ctx.decode("guide", g)?;
                if g.dims() != img.dims() {
                    return Err(ApiError::invalid(
                        "guide",
                        format!(
                            "must be the size of image ({} x {}), got {} x {}",
                            img.width(),
                            img.height(),
                            g.width(),
                            g.height()
                        ),
                    ));
                }
                Some(g)
            }
            None => None,
        };
        let g = guide.as_ref().unwrap_or(&img);
        if g.channels() != 1 && g.channels() != 3 {
            let field = if guide.is_some() { "guide" } else { "image" };
            return Err(ApiError::invalid(
                field,
                format!(
                    "superpixels need a gray or RGB guide, got {} channels (send `guide`)",
                    g.channels()
                ),
            ));
        }
        params.validate(g.pixels())?;
        let (sp, out) = ctx.kernel(|stop| {
            let sp = slic(g, None, &params, stop)?;
            let out = superpixel_filter(&img, &sp.labels, fit, stop)?;
            Ok((sp, out))
        })?;
        let labels = label_image(ctx, &sp.labels, sp.width, sp.height)?;
        Ok(SuperpixelFilterResponse {
            image: ctx.main_image("image", &out, ImageKind::Field)?,
            labels: ctx.image("labels", &labels, ImageKind::Labels)?,
            count: sp.count,
        })
    }
}

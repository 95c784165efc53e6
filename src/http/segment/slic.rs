//! `POST /v1/segment/slic`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::http::segment::label_image;
use crate::kernels::segment::slic::peak_bytes as slic_peak_bytes;
use crate::kernels::segment::slic::{
    COMPACTNESS, FEATURE_WEIGHT, MAX_ITERATIONS, MIN_SIZE_FACTOR, SEGMENTS, TOLERANCE,
};
use crate::kernels::segment::{SlicParams, overlay, slic};

/// SLIC request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SlicRequest {
    /// Gray or RGB image (sRGB in [0, 1]; clustered in CIE-Lab, gray as R = G = B).
    pub image: ImageInput,
    /// Requested number of superpixels (at most the number of pixels); the count returned
    /// lands near it (the seed grid has about this many cells; orphans are merged).
    pub segments: usize,
    /// Weight of position against colour, Lab units per grid step (default 10, scikit-image's
    /// `compactness`): larger gives more regular superpixels.
    #[serde(default)]
    pub compactness: Option<f32>,
    /// Most assignment/update rounds (default 10).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Stop when no centre moved more than this many pixels (default 0.25).
    #[serde(default)]
    pub tolerance: Option<f32>,
    /// A cluster's main piece smaller than this fraction of `pixels / segments` is merged into
    /// a neighbour (default 0.05).
    #[serde(default)]
    pub min_size_factor: Option<f32>,
    /// Move the grid seeds to the lowest gradient of their 3 x 3 neighbourhood (default true).
    #[serde(default)]
    pub perturb_seeds: Option<bool>,
    /// Extra feature channels of the image's size (disparity, flow, a mask), appended to the
    /// Lab colour after multiplying by `feature_weight`.
    #[serde(default)]
    pub features: Option<ImageInput>,
    /// Multiplier of `features` (default 1: a feature unit counts as one Lab unit).
    #[serde(default)]
    pub feature_weight: Option<f32>,
    /// Also return `overlay`: the image with superpixel boundaries in yellow (default false).
    #[serde(default)]
    pub overlay: Option<bool>,
}

impl SlicRequest {
    const SEGMENTS: FieldLimit = FieldLimit::number("segments", SEGMENTS);
    const COMPACTNESS: FieldLimit = FieldLimit::number("compactness", COMPACTNESS);
    const MAX_ITERATIONS: FieldLimit = FieldLimit::number("max_iterations", MAX_ITERATIONS);
    const TOLERANCE: FieldLimit = FieldLimit::number("tolerance", TOLERANCE);
    const MIN_SIZE_FACTOR: FieldLimit = FieldLimit::number("min_size_factor", MIN_SIZE_FACTOR);
    const FEATURE_WEIGHT: FieldLimit = FieldLimit::number("feature_weight", FEATURE_WEIGHT);

    fn params(&self) -> Result<SlicParams, ApiError> {
        let d = SlicParams::default();
        Ok(SlicParams {
            segments: Self::SEGMENTS.check(self.segments)?,
            compactness: Self::COMPACTNESS.check(self.compactness.unwrap_or(d.compactness))?,
            max_iterations: Self::MAX_ITERATIONS
                .check(self.max_iterations.unwrap_or(d.max_iterations))?,
            tolerance: Self::TOLERANCE.check(self.tolerance.unwrap_or(d.tolerance))?,
            min_size_factor: Self::MIN_SIZE_FACTOR
                .check(self.min_size_factor.unwrap_or(d.min_size_factor))?,
            perturb_seeds: self.perturb_seeds.unwrap_or(d.perturb_seeds),
            feature_weight: Self::FEATURE_WEIGHT
                .check(self.feature_weight.unwrap_or(d.feature_weight))?,
        })
    }
}

impl Limited for SlicRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::SEGMENTS,
        Self::COMPACTNESS,
        Self::MAX_ITERATIONS,
        Self::TOLERANCE,
        Self::MIN_SIZE_FACTOR,
        Self::FEATURE_WEIGHT,
    ];
}

/// SLIC answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct SlicResponse {
    /// Superpixel label of each pixel, `0..count` in raster order of each superpixel's first
    /// pixel; every superpixel is one 4-connected region (default `png16`, the label itself).
    pub labels: ImageOutput,
    /// Number of superpixels.
    pub count: usize,
    /// Assignment/update rounds run.
    pub iterations: usize,
    /// Mean of the input image's channels over each superpixel (`count` rows, in the image's
    /// units).
    pub means: Vec<Vec<f32>>,
    /// Mean `[x, y]` of each superpixel's pixels.
    pub centroids: Vec<[f32; 2]>,
    /// Pixels of each superpixel.
    pub areas: Vec<u32>,
    /// The image with superpixel boundaries (pixels whose right or lower neighbour has another
    /// label) in yellow, RGB (with `overlay: true`; default `png`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlay: Option<ImageOutput>,
}

/// The operation.
pub struct Slic;

impl Operation for Slic {
    type Request = SlicRequest;
    type Response = SlicResponse;
    const PATH: &'static str = "/v1/segment/slic";
    const SUMMARY: &'static str =
        "SLIC superpixels in CIE-Lab + xy, connected, with means, centroids and a boundary overlay";
    const DESCRIPTION: &'static str = "Achanta et al.'s SLIC: D = |lab_p - lab_k|^2 + (compactness / S)^2 |xy_p - xy_k|^2 with S = sqrt(pixels / centres); grid seeds moved to the lowest 3x3 gradient, 2S x 2S windows, iterations until no centre moves more than `tolerance` px (at most `max_iterations`), then orphan pieces merged into the most similar touching superpixel so every superpixel is one 4-connected region. More segments than pixels is a 422 naming `segments`. The main image is `labels` (png16 holds the label itself).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "segments": 8, "compactness": 10.0})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<SlicRequest>()]
    }

    /// The kernel's own estimate ([`crate::kernels::segment::slic::peak_bytes`]) plus the inputs
    /// and the answer (labels, overlay).
    fn peak_bytes(_req: &SlicRequest, inputs: &Inputs) -> u64 {
        let Some(i) = inputs.get("image") else {
            return inputs.default_peak_bytes();
        };
        let (w, h, c) = usize3(i);
        let f = inputs.get("features").map_or(0, |f| usize3(f).2);
        slic_peak_bytes(w, h, c, f).saturating_add(io_bytes(inputs, i.pixels() * 4))
    }

    fn run(req: SlicRequest, ctx: &mut OpCtx<'_>) -> Result<SlicResponse, ApiError> {
        let params = req.params()?;
        let img = ctx.decode("image", &req.image)?;
        params.validate(img.pixels())?;
        let features = match &req.features {
            Some(f) => Some(ctx.decode("features", f)?),
            None => None,
        };
        let sp = ctx.kernel(|stop| slic(&img, features.as_ref(), &params, stop))?;
        let picture = if req.overlay.unwrap_or(false) {
            let o = ctx.kernel(|_| overlay(&img, &sp.labels, [1.0, 1.0, 0.0]))?;
            Some(ctx.image("overlay", &o, ImageKind::Unit)?)
        } else {
            None
        };
        let labels = label_image(ctx, &sp.labels, sp.width, sp.height)?;
        Ok(SlicResponse {
            labels: ctx.main_image("labels", &labels, ImageKind::Labels)?,
            count: sp.count,
            iterations: sp.iterations,
            means: sp.means,
            centroids: sp.centroids,
            areas: sp.areas,
            overlay: picture,
        })
    }
}

//! `POST /v1/geometry/stitch`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::geometry::features::MAX_FEATURES_LIMIT;
use crate::http::geometry::fit::rows;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::geometry::image_match::ImageMatchParams;
use crate::kernels::geometry::robust::THRESHOLD;
use crate::kernels::geometry::stitch::peak_bytes as stitch_peak_bytes;
use crate::kernels::geometry::stitch::{FEATURES, MAX_IMAGES, StitchParams, stitch, stitch8};
use crate::kernels::{AnyImage, Image8};

/// Stitch request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryStitchRequest {
    /// Two or more overlapping images in order (each overlaps the next), with the same
    /// channels.
    pub images: Vec<ImageInput>,
    /// Most keypoints per image for the registration (default 2000).
    #[serde(default)]
    pub max_features: Option<usize>,
    /// RANSAC inlier threshold, px (default 3).
    #[serde(default)]
    pub threshold: Option<f64>,
    /// Seed of the RANSAC sample generator (default 0).
    #[serde(default)]
    pub seed: Option<u64>,
}

/// Stitch answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryStitchResponse {
    /// The panorama in the frame of image `(n - 1) / 2`, feather-blended (default `png`); pixels
    /// no image covers are 0.
    pub image: ImageOutput,
    /// Per input, the homography (rows) from its pixels to panorama pixels.
    pub homographies: Vec<[[f64; 3]; 3]>,
    /// RANSAC inliers of each neighbour registration (`images[i]` to `images[i + 1]`).
    pub inliers: Vec<usize>,
}

/// The operation.
pub struct Stitch;

impl Operation for Stitch {
    type Request = GeometryStitchRequest;
    type Response = GeometryStitchResponse;
    const PATH: &'static str = "/v1/geometry/stitch";
    const SUMMARY: &'static str =
        "Panorama of overlapping images: pairwise matching, chained homographies, feather blending";
    const DESCRIPTION: &'static str = "Each neighbour pair is registered as `geometry/match` does (homography by RANSAC); the homographies are chained into the frame of the middle image ((n - 1) / 2), every image is warped bilinearly into the union of their footprints and blended with weights equal to each pixel's distance to its image's border (feathering). A pair that cannot be registered is a 422 naming `images[i]`; a panorama over the pixel limit a 422 naming `images`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"images": [examples::pair_a(), examples::pair_b()], "max_features": 300})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GeometryStitchRequest>()]
    }

    /// The panorama's memory ([`crate::kernels::geometry::stitch::peak_bytes`], at most the
    /// sum of the inputs) plus the inputs and the encoded answer.
    fn peak_bytes(_req: &GeometryStitchRequest, inputs: &Inputs) -> u64 {
        let sizes: Vec<(usize, usize)> = inputs
            .images()
            .iter()
            .map(|(_, d)| (usize3(*d).0, usize3(*d).1))
            .collect();
        let c = inputs.largest().channels as usize;
        let pano = inputs
            .images()
            .iter()
            .map(|(_, d)| d.samples())
            .sum::<u64>();
        stitch_peak_bytes(&sizes, c, u64::MAX).saturating_add(io_bytes(inputs, pano))
    }

    fn run(
        req: GeometryStitchRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<GeometryStitchResponse, ApiError> {
        GeometryStitchRequest::IMAGES.check_len(req.images.len())?;
        let mut matching = ImageMatchParams::default();
        matching.features.max_features =
            MAX_FEATURES_LIMIT.check(req.max_features.unwrap_or(FEATURES))?;
        matching.fit.threshold =
            GeometryStitchRequest::THRESHOLD.check(req.threshold.unwrap_or(3.0))?;
        matching.fit.seed = req.seed.unwrap_or(0);
        let params = StitchParams {
            matching,
            max_pixels: ctx.max_pixels(),
        };
        let images = req
            .images
            .iter()
            .enumerate()
            .map(|(i, im)| ctx.decode_any(&format!("images[{i}]"), im))
            .collect::<Result<Vec<_>, _>>()?;
        // 8-bit files answered as an 8-bit PNG are stitched on their bytes (the same
        // homographies, the panorama rounded to levels as the PNG would round it).
        let bytes = ctx.main_output_is_8bit(ImageKind::Unit)
            && images.iter().all(|im| im.as_u8().is_some());
        let (image, homographies, inliers) = if bytes {
            let images: Vec<Image8> = images
                .into_iter()
                .filter_map(|im| match im {
                    AnyImage::U8(im) => Some(im),
                    AnyImage::F32(_) => None,
                })
                .collect();
            let p = ctx.kernel(|stop| stitch8(&images, &params, stop))?;
            (AnyImage::U8(p.image), p.homographies, p.inliers)
        } else {
            let images: Vec<_> = images.into_iter().map(AnyImage::into_f32).collect();
            let p = ctx.kernel(|stop| stitch(&images, &params, stop))?;
            (AnyImage::F32(p.image), p.homographies, p.inliers)
        };
        Ok(GeometryStitchResponse {
            image: ctx.main_image_any("image", &image, ImageKind::Unit)?,
            homographies: homographies.iter().map(rows).collect(),
            inliers,
        })
    }
}

impl GeometryStitchRequest {
    const IMAGES: FieldLimit = FieldLimit::items("images", 2, MAX_IMAGES);
    const THRESHOLD: FieldLimit = FieldLimit::number("threshold", THRESHOLD);
}

impl Limited for GeometryStitchRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::IMAGES, MAX_FEATURES_LIMIT, Self::THRESHOLD];
}

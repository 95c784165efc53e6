//! `POST /v1/geometry/features`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::with_image::WithImage;
use crate::kernels::features::fast::FAST_THRESHOLD;
use crate::kernels::features::orb::detect_and_describe8;
use crate::kernels::features::orb::{LEVELS, MAX_FEATURES, SCALE_FACTOR};
use crate::kernels::features::{Detector, Keypoint, OrbParams, detect_and_describe};
use crate::kernels::image8::AnyImage;

/// Corner detectors of `geometry/features` and `geometry/match`.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureDetectorName {
    /// FAST-9 corners ranked by the Harris response (ORB; default).
    Fast,
    /// Harris maxima.
    Harris,
}

/// Features request options (beside `image`, whose channel mean is used).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryFeaturesOptions {
    /// Most keypoints over all pyramid levels (default 500).
    #[serde(default)]
    pub max_features: Option<usize>,
    /// Corner detector (default `fast`).
    #[serde(default)]
    pub detector: Option<FeatureDetectorName>,
    /// Pyramid levels (default 8).
    #[serde(default)]
    pub levels: Option<usize>,
    /// Size ratio between pyramid levels (default 1.2).
    #[serde(default)]
    pub scale_factor: Option<f64>,
    /// FAST threshold in intensity units of [0, 1] (default 20/255, OpenCV's 20 levels).
    #[serde(default)]
    pub fast_threshold: Option<f32>,
    /// Also return the descriptors (default true).
    #[serde(default)]
    pub descriptors: Option<bool>,
}

/// Features request: the image and [`GeometryFeaturesOptions`].
pub type GeometryFeaturesRequest = WithImage<GeometryFeaturesOptions>;

/// `max_features` of every feature route.
pub const MAX_FEATURES_LIMIT: FieldLimit = FieldLimit::number("max_features", MAX_FEATURES);
/// `levels` of every feature route.
pub const LEVELS_LIMIT: FieldLimit = FieldLimit::number("levels", LEVELS);
/// `scale_factor` of every feature route.
pub const SCALE_FACTOR_LIMIT: FieldLimit = FieldLimit::number("scale_factor", SCALE_FACTOR);
/// `fast_threshold` of every feature route.
pub const FAST_THRESHOLD_LIMIT: FieldLimit = FieldLimit::number("fast_threshold", FAST_THRESHOLD);

/// The detection settings of a feature route's fields, `max_features` defaulting to
/// `default_max`.
pub fn orb_params(
    max_features: Option<usize>,
    detector: Option<FeatureDetectorName>,
    levels: Option<usize>,
    scale_factor: Option<f64>,
    fast_threshold: Option<f32>,
    default_max: usize,
) -> Result<OrbParams, ApiError> {
    let d = OrbParams::default();
    Ok(OrbParams {
        max_features: MAX_FEATURES_LIMIT.check(max_features.unwrap_or(default_max))?,
        levels: LEVELS_LIMIT.check(levels.unwrap_or(d.levels))?,
        scale_factor: SCALE_FACTOR_LIMIT.check(scale_factor.unwrap_or(d.scale_factor))?,
        fast_threshold: FAST_THRESHOLD_LIMIT.check(fast_threshold.unwrap_or(d.fast_threshold))?,
        detector: match detector {
            Some(FeatureDetectorName::Harris) => Detector::Harris,
            _ => Detector::Fast,
        },
        ..d
    })
}

impl Limited for GeometryFeaturesOptions {
    const LIMITS: &'static [FieldLimit] = &[
        MAX_FEATURES_LIMIT,
        LEVELS_LIMIT,
        SCALE_FACTOR_LIMIT,
        FAST_THRESHOLD_LIMIT,
    ];
}

/// One keypoint.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryKeypoint {
    /// Column (px, pixel centres, sub-pixel).
    pub x: f64,
    /// Row (px).
    pub y: f64,
    /// Orientation in radians, from +x towards +y (down), in (-pi, pi].
    pub angle: f32,
    /// Harris response at its level (for ranking).
    pub response: f32,
    /// Pyramid level.
    pub level: usize,
    /// The level's scale relative to the image (1.2^level by default).
    pub scale: f32,
}

impl From<&Keypoint> for GeometryKeypoint {
    fn from(k: &Keypoint) -> Self {
        Self {
            x: k.x,
            y: k.y,
            angle: k.angle,
            response: k.response,
            level: k.level,
            scale: k.scale,
        }
    }
}

/// Features answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryFeaturesResponse {
    /// The keypoints, level by level, strongest first within a level.
    pub keypoints: Vec<GeometryKeypoint>,
    /// 256-bit steered BRIEF descriptors, one per keypoint, as 64 hex digits (bit i of the
    /// descriptor is bit i % 8 of byte i / 8); compare by Hamming distance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub descriptors: Option<Vec<String>>,
}

/// The operation.
pub struct Features;

impl Operation for Features {
    type Request = GeometryFeaturesRequest;
    type Response = GeometryFeaturesResponse;
    const PATH: &'static str = "/v1/geometry/features";
    const SUMMARY: &'static str =
        "Oriented FAST or Harris corners over a pyramid with steered BRIEF descriptors (ORB-style)";
    const DESCRIPTION: &'static str = "Pyramid of `levels` (area resampling by `scale_factor`); per level FAST-9 (or Harris) corners with 3 x 3 non-maximum suppression, 16 px from the edges, the level's share of `max_features` kept by Harris response; sub-pixel positions from a parabola through the Harris response; orientation from the intensity centroid over a disc of radius 15; 256 comparisons of a seeded Gaussian pattern rotated by the orientation, on the level smoothed by a Gaussian of sigma 2. An image with no corners answers an empty list.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::pair_a(), "max_features": 50})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<GeometryFeaturesRequest>(),
            limits::of::<GeometryFeaturesOptions>(),
        ]
    }

    fn run(
        req: GeometryFeaturesRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<GeometryFeaturesResponse, ApiError> {
        let o = &req.params;
        let params = orb_params(
            o.max_features,
            o.detector,
            o.levels,
            o.scale_factor,
            o.fast_threshold,
            OrbParams::default().max_features,
        )?;
        // 8-bit files are processed on bytes (`detect_and_describe8`), others on floats.
        let img = ctx.decode_any("image", &req.image)?;
        let f = match img {
            AnyImage::U8(img) => ctx.kernel(|stop| detect_and_describe8(&img, &params, stop))?,
            AnyImage::F32(img) => ctx.kernel(|stop| detect_and_describe(&img, &params, stop))?,
        };
        let descriptors = o.descriptors.unwrap_or(true).then(|| {
            f.descriptors
                .iter()
                .map(|d| {
                    const HEX: &[u8; 16] = b"0123456789abcdef";
                    let mut s = String::with_capacity(64);
                    for b in d.iter().flat_map(|w| w.to_le_bytes()) {
                        s.push(char::from(HEX[usize::from(b >> 4)]));
                        s.push(char::from(HEX[usize::from(b & 15)]));
                    }
                    s
                })
                .collect()
        });
        Ok(GeometryFeaturesResponse {
            keypoints: f.keypoints.iter().map(GeometryKeypoint::from).collect(),
            descriptors,
        })
    }
}

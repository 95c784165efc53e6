//! `POST /v1/shading/calibrate-lights`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{decode_gray_stack, decode_mask};
use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited, exactly_one};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::shading::photometric::{BALL_RADIUS, HIGHLIGHT, MAX_IMAGES, MIN_IMAGES};
use crate::kernels::shading::{ChromeBall, calibrate_lights};

/// Light calibration request: images of a mirror ball, one per light, and where the ball is.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateLightsRequest {
    /// 3 to 64 images of a chrome (mirror) ball, one per light, all of one size.
    pub images: Vec<ImageInput>,
    /// The ball's mask (mean of channels > 0.5): its centroid and the radius of a disc of its
    /// area locate the ball. Give this or `center` and `radius`.
    #[serde(default)]
    pub mask: Option<ImageInput>,
    /// The ball's centre `[x, y]` in pixels (x right, y down, origin the top-left pixel's
    /// centre), with `radius`.
    #[serde(default)]
    pub center: Option<[f64; 2]>,
    /// The ball's radius in pixels, with `center`.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Pixels of the ball at least this fraction of its brightest sample form the highlight
    /// (default 0.9).
    #[serde(default)]
    pub highlight: Option<f32>,
}

/// Light calibration answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateLightsResponse {
    /// One unit direction `[x, y, z]` per image (x right, y up, z towards the camera): the
    /// mirror reflection of the view direction (0, 0, 1) about the sphere normal at the
    /// highlight's intensity-weighted centroid; `photometric-stereo`'s `lights`.
    pub lights: Vec<[f64; 3]>,
    /// The ball's centre `[x, y]` used, pixels.
    pub center: [f64; 2],
    /// The ball's radius used, pixels.
    pub radius: f64,
}

/// The operation.
pub struct CalibrateLights;

impl Operation for CalibrateLights {
    type Request = CalibrateLightsRequest;
    type Response = CalibrateLightsResponse;
    const PATH: &'static str = "/v1/shading/calibrate-lights";
    const SUMMARY: &'static str = "Distant light directions from images of a chrome ball (highlight centroid, mirror reflection)";
    const DESCRIPTION: &'static str = "Orthographic viewer along +z. Per image, the highlight (ball pixels within 0.98 of the radius at least `highlight` x the brightest) gives the sphere normal n at its centroid, and the light l = 2 n_z n - (0, 0, 1).";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        // A tiny "mirror ball": one bright spot per image where the normal bisects the light
        // and the view.
        let spots = [(7.5f32, 7.5f32), (10.0, 6.0), (5.0, 4.5)];
        let images: Vec<serde_json::Value> = spots
            .iter()
            .map(|&(u, v)| {
                examples::raw(16, 16, 1, move |x, y, _| {
                    let d2 = (x as f32 - u).powi(2) + (y as f32 - v).powi(2);
                    0.05 + 0.9 * (-d2).exp()
                })
            })
            .collect();
        json!({"images": images, "center": [7.5, 7.5], "radius": 7.0})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateLightsRequest>()]
    }

    fn run(
        req: CalibrateLightsRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateLightsResponse, ApiError> {
        type R = CalibrateLightsRequest;
        R::IMAGES.check_len(req.images.len())?;
        let highlight = R::HIGHLIGHT.check(req.highlight.unwrap_or(0.9))?;
        exactly_one(&[
            ("mask", req.mask.is_some()),
            ("center", req.center.is_some()),
        ])?;
        if let Some(r) = req.radius {
            R::RADIUS.check(r)?;
        }
        match (&req.center, req.radius) {
            (Some(_), None) => return Err(ApiError::invalid("radius", "is required with center")),
            (None, Some(_)) => {
                return Err(ApiError::invalid(
                    "radius",
                    "goes with center, not with mask",
                ));
            }
            _ => {}
        }
        if let Some(c) = req.center
            && !(c[0].is_finite() && c[1].is_finite())
        {
            return Err(ApiError::invalid("center", "must be finite"));
        }
        let images = decode_gray_stack(ctx, &req.images)?;
        let ball = match (&req.mask, req.center, req.radius) {
            (Some(m), _, _) => {
                let (w, h) = images[0].dims();
                let mask = decode_mask(ctx, m, (w, h))?;
                ChromeBall::from_mask(&mask, w)?
            }
            (None, Some(center), Some(radius)) => ChromeBall { center, radius },
            _ => {
                return Err(ApiError::invalid(
                    "center",
                    "give mask, or center and radius",
                ));
            }
        };
        let lights = ctx.kernel(|_| calibrate_lights(&images, &ball, highlight))?;
        Ok(CalibrateLightsResponse {
            lights,
            center: ball.center,
            radius: ball.radius,
        })
    }
}

impl CalibrateLightsRequest {
    const IMAGES: FieldLimit = FieldLimit::items("images", MIN_IMAGES, MAX_IMAGES);
    const RADIUS: FieldLimit = FieldLimit::number("radius", BALL_RADIUS);
    const HIGHLIGHT: FieldLimit = FieldLimit::number("highlight", HIGHLIGHT);
}

impl Limited for CalibrateLightsRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::IMAGES, Self::RADIUS, Self::HIGHLIGHT];
    const ONE_OF: &'static [&'static [&'static str]] = &[&["mask", "center"]];
}

//! `POST /v1/calibrate/focal-from-vanishing`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{IMAGE_SIZE_LIMIT, image_size};
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::geometry::vanishing::focal_from_orthogonal;

/// Focal-from-vanishing request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateFocalRequest {
    /// Two finite vanishing points `[x, y]` (px) of orthogonal scene directions.
    pub vanishing_points: Vec<[f64; 2]>,
    /// The principal point `[cx, cy]` (px; default the centre of `image_size`).
    #[serde(default)]
    pub principal_point: Option<[f64; 2]>,
    /// `[width, height]` of the image (its centre `((w - 1) / 2, (h - 1) / 2)` is the default
    /// principal point); one of the two is required.
    #[serde(default)]
    pub image_size: Option<[usize; 2]>,
}

/// Focal-from-vanishing answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateFocalResponse {
    /// The focal length, px: `f = sqrt(-(v1 - p) . (v2 - p))`.
    pub focal: f64,
    /// `[[f, 0, cx], [0, f, cy], [0, 0, 1]]` (square pixels, no skew).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
}

/// The operation.
pub struct FocalFromVanishing;

impl Operation for FocalFromVanishing {
    type Request = CalibrateFocalRequest;
    type Response = CalibrateFocalResponse;
    const PATH: &'static str = "/v1/calibrate/focal-from-vanishing";
    const SUMMARY: &'static str = "Focal length from two vanishing points of orthogonal directions";
    const DESCRIPTION: &'static str = "With square pixels and no skew, the directions K^-1 v1 and K^-1 v2 of two orthogonal scene directions are orthogonal: (v1 - p) . (v2 - p) + f^2 = 0, so f = sqrt(-(v1 - p) . (v2 - p)) for the principal point p. Vanishing points that do not give a positive f^2 (not orthogonal directions for any focal length at p) are a 422 naming `vanishing_points`. `/v1/geometry/vanishing` finds vanishing points from segments.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"vanishing_points": [[1020.0, 250.0], [-150.0, 230.0]], "image_size": [640, 480]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateFocalRequest>()]
    }

    fn run(
        req: CalibrateFocalRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateFocalResponse, ApiError> {
        CalibrateFocalRequest::VANISHING_POINTS.check_len(req.vanishing_points.len())?;
        for (i, v) in req.vanishing_points.iter().enumerate() {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(ApiError::invalid(
                    &format!("vanishing_points[{i}]"),
                    "must be finite (a vanishing point at infinity gives no focal length)",
                ));
            }
        }
        let p = match (req.principal_point, req.image_size) {
            (Some(p), _) => {
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(ApiError::invalid("principal_point", "must be finite"));
                }
                if let Some(s) = req.image_size {
                    image_size("image_size", s)?;
                }
                p
            }
            (None, Some(s)) => {
                let s = image_size("image_size", s)?;
                [(s[0] as f64 - 1.0) / 2.0, (s[1] as f64 - 1.0) / 2.0]
            }
            (None, None) => {
                return Err(ApiError::invalid(
                    "principal_point",
                    "give principal_point or image_size",
                ));
            }
        };
        let (v1, v2) = (req.vanishing_points[0], req.vanishing_points[1]);
        let f = ctx.kernel(|_| Ok(focal_from_orthogonal(v1, v2, p)))?;
        let f = f.ok_or_else(|| {
            ApiError::invalid(
                "vanishing_points",
                "-(v1 - p) . (v2 - p) is not positive: these cannot be vanishing points of orthogonal directions seen from the principal point",
            )
        })?;
        Ok(CalibrateFocalResponse {
            focal: f,
            k: [[f, 0.0, p[0]], [0.0, f, p[1]], [0.0, 0.0, 1.0]],
        })
    }
}

impl CalibrateFocalRequest {
    const VANISHING_POINTS: FieldLimit = FieldLimit::items("vanishing_points", 2, 2);
}

impl Limited for CalibrateFocalRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::VANISHING_POINTS, IMAGE_SIZE_LIMIT];
}

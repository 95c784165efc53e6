//! `POST /v1/geometry/vanishing`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::geometry::FitError;
use crate::kernels::geometry::vanishing::{MAX_SEGMENTS, focal_from_orthogonal, vanishing_point};

/// Vanishing-point request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryVanishingRequest {
    /// Families of image segments `[x1, y1, x2, y2]` (px), each the images of parallel scene
    /// lines; at least 2 segments per family.
    pub families: Vec<Vec<[f64; 4]>>,
    /// Principal point `[cx, cy]` for the focal length (default the image centre, from
    /// `image_size` or `image`).
    #[serde(default)]
    pub principal_point: Option<[f64; 2]>,
    /// `[width, height]` of the image, for the default principal point `((w - 1) / 2, (h - 1) / 2)`.
    #[serde(default)]
    pub image_size: Option<[usize; 2]>,
    /// The image itself, only for its size (as `image_size`).
    #[serde(default)]
    pub image: Option<ImageInput>,
    /// The two families whose scene directions are orthogonal, for the focal length (default
    /// `[0, 1]` when there are two or more families).
    #[serde(default)]
    pub orthogonal: Option<[usize; 2]>,
}

/// One family's vanishing point.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryVanishingPoint {
    /// `[x, y]` (px), or null when the point is at infinity (parallel image lines).
    pub point: Option<[f64; 2]>,
    /// Homogeneous `[x, y, w]`, unit norm, `w >= 0` (`w = 0`: at infinity in direction `[x, y]`).
    pub homogeneous: [f64; 3],
    /// Root mean square angle (radians) between each segment and the direction from its
    /// midpoint to the vanishing point.
    pub rms_angle: f64,
}

/// Vanishing-point answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryVanishingResponse {
    /// One per family, in order.
    pub vanishing_points: Vec<GeometryVanishingPoint>,
    /// Focal length (px) from the orthogonal pair: `sqrt(-(v1 - p) . (v2 - p))`; null without a
    /// principal point, with a point at infinity, or when the product is not negative.
    pub focal: Option<f64>,
    /// The principal point used, if any.
    pub principal_point: Option<[f64; 2]>,
}

/// The operation.
pub struct Vanishing;

impl Operation for Vanishing {
    type Request = GeometryVanishingRequest;
    type Response = GeometryVanishingResponse;
    const PATH: &'static str = "/v1/geometry/vanishing";
    const SUMMARY: &'static str = "Vanishing points of line families (l1 x l2, least squares) and the focal length of two orthogonal ones";
    const DESCRIPTION: &'static str = "Each segment gives the homogeneous line p x q; a family's vanishing point minimises the sum of squared point-line distances (the smallest eigenvector of sum l l^T, Hartley-conditioned), which for two lines is l1 x l2. From two vanishing points of orthogonal scene directions and the principal point p (square pixels, no skew), f^2 = -(v1 - p) . (v2 - p). A family of fewer than 2 segments, or all on one line, is a 422 naming `families`.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({
            "families": [
                [[100.0, 300.0, 400.0, 250.0], [120.0, 420.0, 420.0, 330.0], [90.0, 200.0, 380.0, 176.0]],
                [[500.0, 300.0, 300.0, 250.0], [520.0, 420.0, 320.0, 330.0]]
            ],
            "image_size": [640, 480]
        })
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GeometryVanishingRequest>()]
    }

    fn run(
        req: GeometryVanishingRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<GeometryVanishingResponse, ApiError> {
        GeometryVanishingRequest::FAMILIES.check_len(req.families.len())?;
        for (i, f) in req.families.iter().enumerate() {
            if f.len() > MAX_SEGMENTS {
                return Err(ApiError::invalid(
                    &format!("families[{i}]"),
                    format!("must hold at most {MAX_SEGMENTS} segments, got {}", f.len()),
                ));
            }
        }
        let pair = req.orthogonal.unwrap_or([0, 1]);
        if req.orthogonal.is_some() {
            let n = req.families.len();
            if pair[0] >= n || pair[1] >= n || pair[0] == pair[1] {
                return Err(ApiError::invalid(
                    "orthogonal",
                    format!("must name two different families of 0..{n}, got {pair:?}"),
                ));
            }
        }
        if let Some(p) = req.principal_point
            && !(p[0].is_finite() && p[1].is_finite())
        {
            return Err(ApiError::invalid("principal_point", "must be finite"));
        }
        let size = match (&req.image_size, &req.image) {
            (Some(s), _) => Some(*s),
            (None, Some(img)) => {
                let im = ctx.decode("image", img)?;
                Some([im.width(), im.height()])
            }
            (None, None) => None,
        };
        let principal = req.principal_point.or_else(|| {
            size.map(|[w, h]| [(w.max(1) - 1) as f64 / 2.0, (h.max(1) - 1) as f64 / 2.0])
        });
        let vps = ctx.kernel(|_| {
            req.families
                .iter()
                .enumerate()
                .map(|(i, f)| vanishing_point(f, &format!("families[{i}]")))
                .collect::<Result<Vec<_>, FitError>>()
                .map_err(FitError::into_kernel)
        })?;
        let focal = match (principal, vps.get(pair[0]), vps.get(pair[1])) {
            (Some(p), Some(a), Some(b)) => match (a.point, b.point) {
                (Some(v1), Some(v2)) => focal_from_orthogonal(v1, v2, p),
                _ => None,
            },
            _ => None,
        };
        Ok(GeometryVanishingResponse {
            vanishing_points: vps
                .iter()
                .map(|v| GeometryVanishingPoint {
                    point: v.point,
                    homogeneous: v.homogeneous,
                    rms_angle: v.rms_angle,
                })
                .collect(),
            focal,
            principal_point: principal,
        })
    }
}

impl GeometryVanishingRequest {
    const FAMILIES: FieldLimit = FieldLimit::items("families", 1, 64);
}

impl Limited for GeometryVanishingRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::FAMILIES];
}

//! `POST /v1/calibrate/dlt`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{rows3, rows34};
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::dlt::{MIN_POINTS, calibrate_dlt};

/// Most correspondences of one DLT request.
pub const MAX_POINTS: usize = 100_000;

/// DLT request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateDltRequest {
    /// World points `[X, Y, Z]` (any unit), at least 6 and not all on one plane.
    pub world: Vec<[f64; 3]>,
    /// Their pixels `[x, y]` ((0, 0) the centre of the top-left pixel), as many as `world`.
    pub image: Vec<[f64; 2]>,
}

/// DLT answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateDltResponse {
    /// The 3x4 projection matrix (rows), `[x, y, 1] ~ P [X, Y, Z, 1]`, scaled so `P = K [R | t]`.
    #[serde(rename = "P")]
    pub p: [[f64; 4]; 3],
    /// Intrinsics `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` (upper triangular, positive diagonal).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// World-to-camera rotation (`x_cam = R X + t`, det +1).
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// World-to-camera translation (world units).
    pub t: [f64; 3],
    /// Root mean square reprojection error, px: `sqrt(sum |proj(X_i) - x_i|^2 / N)`.
    pub rms: f64,
}

/// The operation.
pub struct Dlt;

impl Operation for Dlt {
    type Request = CalibrateDltRequest;
    type Response = CalibrateDltResponse;
    const PATH: &'static str = "/v1/calibrate/dlt";
    const SUMMARY: &'static str = "Projection matrix from 3-D/2-D correspondences (normalised DLT + LM), factored into K, R, t";
    const DESCRIPTION: &'static str = "P is the smallest singular vector of the normalised DLT system (world points centred and scaled to mean distance sqrt 3, pixels Hartley-normalised), refined by Levenberg-Marquardt on the reprojection error, then factored by RQ decomposition into K (upper triangular, positive diagonal, K[2][2] = 1), a rotation R (det +1) and t, with P = K [R | t] (x_cam = R X + t, API.md). Degenerate input is a 422 naming the field: fewer than 6 correspondences or coplanar world points (`world`), lengths that differ (`image`), non-finite coordinates (`world[i]`, `image[i]`).";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        // The cube's corners and its face centres seen by P = [[500, 0, 320, 100], [0, 500, 240,
        // 50], [0, 0, 1, 5]].
        let world: [[f64; 3]; 8] = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 1.0, 0.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
            [1.0, 1.0, 1.0],
        ];
        let image: Vec<[f64; 2]> = world
            .iter()
            .map(|x| {
                let w = x[2] + 5.0;
                let u = (500.0 * x[0] + 320.0 * x[2] + 100.0) / w;
                let v = (500.0 * x[1] + 240.0 * x[2] + 50.0) / w;
                [(u * 1e6).round() / 1e6, (v * 1e6).round() / 1e6]
            })
            .collect();
        json!({"world": world, "image": image})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateDltRequest>()]
    }

    fn run(
        req: CalibrateDltRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateDltResponse, ApiError> {
        CalibrateDltRequest::WORLD.check_len(req.world.len())?;
        if req.image.len() != req.world.len() {
            return Err(ApiError::invalid(
                "image",
                format!(
                    "must hold as many points as world ({}), got {}",
                    req.world.len(),
                    req.image.len()
                ),
            ));
        }
        let r = ctx.kernel(|_| calibrate_dlt(&req.world, &req.image))?;
        Ok(CalibrateDltResponse {
            p: rows34(&r.p),
            k: rows3(&r.k),
            r: rows3(&r.r),
            t: [r.t[0], r.t[1], r.t[2]],
            rms: r.rms,
        })
    }
}

impl CalibrateDltRequest {
    const WORLD: FieldLimit = FieldLimit::items("world", MIN_POINTS, MAX_POINTS);
    const IMAGE: FieldLimit = FieldLimit::items("image", MIN_POINTS, MAX_POINTS);
}

impl Limited for CalibrateDltRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::WORLD, Self::IMAGE];
}

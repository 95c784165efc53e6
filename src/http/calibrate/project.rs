//! `POST /v1/calibrate/project`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{DIST_LIMIT, K_LIMIT, camera_matrix, distortion, rotation, vector3};
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::camera::project_point;

/// Most points of one request.
pub const MAX_POINTS: usize = 1_000_000;

/// Projection request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateProjectRequest {
    /// World points `[X, Y, Z]`.
    pub world: Vec<[f64; 3]>,
    /// Camera matrix `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Distortion `[k1, k2, p1, p2, k3]` (default zeros; missing trailing terms 0).
    #[serde(default)]
    pub dist: Option<Vec<f64>>,
    /// World-to-camera rotation (`x_cam = R X + t`; default identity).
    #[serde(default, rename = "R")]
    pub r: Option<[[f64; 3]; 3]>,
    /// World-to-camera translation (default zeros).
    #[serde(default)]
    pub t: Option<[f64; 3]>,
}

/// Projection answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateProjectResponse {
    /// Each point's pixel `[x, y]`, or `null` for a point on or behind the camera plane
    /// (`Z_cam <= 0`).
    pub image: Vec<Option<[f64; 2]>>,
}

/// The operation.
pub struct Project;

impl Operation for Project {
    type Request = CalibrateProjectRequest;
    type Response = CalibrateProjectResponse;
    const PATH: &'static str = "/v1/calibrate/project";
    const SUMMARY: &'static str =
        "Project world points through a camera with OpenCV's distortion model";
    const DESCRIPTION: &'static str = "x_cam = R X + t; (x, y) = (X_c / Z_c, Y_c / Z_c); with r^2 = x^2 + y^2, x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2), y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y; pixel = (fx x_d + s y_d + cx, fy y_d + cy), as OpenCV's projectPoints.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"world": [[0.0, 0.0, 5.0], [1.0, -0.5, 4.0], [-1.0, 1.0, 6.0]],
            "K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
            "dist": [-0.2, 0.05, 0.0, 0.0, 0.0]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateProjectRequest>()]
    }

    fn run(
        req: CalibrateProjectRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateProjectResponse, ApiError> {
        CalibrateProjectRequest::WORLD.check_len(req.world.len())?;
        let k = camera_matrix("K", &req.k)?;
        let d = distortion("dist", req.dist.as_ref())?;
        let r = match &req.r {
            Some(r) => rotation("R", r)?,
            None => nalgebra::Matrix3::identity(),
        };
        let t = match &req.t {
            Some(t) => vector3("t", t)?,
            None => nalgebra::Vector3::zeros(),
        };
        if let Some(i) = req
            .world
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(ApiError::invalid(
                &format!("world[{i}]"),
                "coordinates must be finite",
            ));
        }
        let image: Vec<Option<[f64; 2]>> = ctx.kernel(|_| {
            Ok(req
                .world
                .iter()
                .map(|x| project_point(x, &k, &d, &r, &t))
                .collect())
        })?;
        Ok(CalibrateProjectResponse { image })
    }
}

impl CalibrateProjectRequest {
    const WORLD: FieldLimit = FieldLimit::items("world", 1, MAX_POINTS);
}

impl Limited for CalibrateProjectRequest {
    const LIMITS: &'static [FieldLimit] =
        &[Self::WORLD, K_LIMIT, DIST_LIMIT, FieldLimit::square("R", 3)];
}

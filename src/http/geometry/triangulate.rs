//! `POST /v1/geometry/triangulate`.

use nalgebra::Matrix3x4;
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::geometry::robust::MAX_MATCHES;
use crate::kernels::geometry::triangulate::{TriangulationMethod, triangulate};
use crate::kernels::geometry::{FitError, Point};

/// Methods of `geometry/triangulate`.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TriangulateMethodName {
    /// Linear DLT (default).
    Linear,
    /// Midpoint of the closest approach of the two rays (finite cameras).
    Midpoint,
}

/// Triangulation request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryTriangulateRequest {
    /// First camera's 3x4 projection matrix, rows (`x ~ P1 X`).
    #[serde(rename = "P1")]
    pub p1: [[f64; 4]; 3],
    /// Second camera's 3x4 projection matrix.
    #[serde(rename = "P2")]
    pub p2: [[f64; 4]; 3],
    /// Points `[x, y]` in the first view (px).
    pub points1: Vec<[f64; 2]>,
    /// The matching points in the second view, as many as `points1`.
    pub points2: Vec<[f64; 2]>,
    /// `linear` (default) or `midpoint`.
    #[serde(default)]
    pub method: Option<TriangulateMethodName>,
}

/// Triangulation answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryTriangulateResponse {
    /// `[X, Y, Z]` per match (the cameras' world frame), null for a point at infinity.
    pub points: Vec<Option<[f64; 3]>>,
    /// Mean reprojection error over both views per match (px), null at infinity.
    pub reprojection_error: Vec<Option<f64>>,
}

/// The operation.
pub struct Triangulate;

fn camera(r: &[[f64; 4]; 3]) -> Matrix3x4<f64> {
    Matrix3x4::from_fn(|i, j| r[i][j])
}

impl Operation for Triangulate {
    type Request = GeometryTriangulateRequest;
    type Response = GeometryTriangulateResponse;
    const PATH: &'static str = "/v1/geometry/triangulate";
    const SUMMARY: &'static str =
        "3-D points from two projection matrices and matched points (linear DLT or midpoint)";
    const DESCRIPTION: &'static str = "Linear: the smallest singular vector of the four equations x P^3 - P^1, y P^3 - P^2 of both views (rows normalised). Midpoint: halfway along the shortest segment between the back-projected rays. A camera that is not finite or not of rank 3 is a 422 naming `P1` / `P2`; lists of different lengths name `points2`.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({
            "P1": [[800.0, 0.0, 320.0, 0.0], [0.0, 800.0, 240.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
            "P2": [[800.0, 0.0, 320.0, -800.0], [0.0, 800.0, 240.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
            "points1": [[400.0, 280.0], [240.0, 200.0]],
            "points2": [[320.0, 280.0], [160.0, 200.0]],
            "method": "linear"
        })
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GeometryTriangulateRequest>()]
    }

    fn run(
        req: GeometryTriangulateRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<GeometryTriangulateResponse, ApiError> {
        GeometryTriangulateRequest::POINTS1.check_len(req.points1.len())?;
        GeometryTriangulateRequest::POINTS2.check_len(req.points2.len())?;
        let method = match req.method {
            Some(TriangulateMethodName::Midpoint) => TriangulationMethod::Midpoint,
            _ => TriangulationMethod::Linear,
        };
        let (p1, p2) = (camera(&req.p1), camera(&req.p2));
        let a: &[Point] = &req.points1;
        let b: &[Point] = &req.points2;
        let t = ctx.kernel(|_| {
            triangulate(&p1, &p2, a, b, method).map_err(|e| match e {
                FitError::LengthMismatch { src, dst } => crate::kernels::KernelError::invalid(
                    "points2",
                    format!("must hold as many points as points1 ({src}), got {dst}"),
                ),
                e => e.into_kernel(),
            })
        })?;
        Ok(GeometryTriangulateResponse {
            points: t.iter().map(|p| p.point).collect(),
            reprojection_error: t.iter().map(|p| p.reprojection_error).collect(),
        })
    }
}

impl GeometryTriangulateRequest {
    const POINTS1: FieldLimit = FieldLimit::items("points1", 1, MAX_MATCHES);
    const POINTS2: FieldLimit = FieldLimit::items("points2", 1, MAX_MATCHES);
}

impl Limited for GeometryTriangulateRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::POINTS1, Self::POINTS2];
}

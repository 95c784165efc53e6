//! `POST /v1/stereo/depth`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::stereo::{
    BASELINE, DOFFS, FOCAL, Intrinsics, MAX_DEPTH, depth_from_disparity, point_cloud_ply,
};

/// Depth request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DepthRequest {
    /// Disparity in pixels (1 channel; NaN or <= 0 invalid), e.g. `/v1/stereo/disparity`'s raw output.
    pub disparity: ImageInput,
    /// Focal length in pixels.
    pub focal: f64,
    /// Baseline, in the unit wanted for depth.
    pub baseline: f64,
    /// Difference of the principal points' x between the views (pixels, default 0): depth =
    /// focal * baseline / (d + doffs).
    #[serde(default)]
    pub doffs: Option<f64>,
    /// `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` (`fx`, `fy` in the range of `focal`): also return
    /// a PLY point cloud (x right, y down, z forward, camera frame).
    #[serde(default, rename = "K")]
    #[schema(rename = "K")]
    pub k: Option<[[f64; 3]; 3]>,
    /// Colours for the point cloud (the left image).
    #[serde(default)]
    pub image: Option<ImageInput>,
    /// Points farther than this are left out of the cloud (default: no limit).
    #[serde(default)]
    pub max_depth: Option<f64>,
}

/// Depth answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct DepthResponse {
    /// Depth = focal * baseline / (d + doffs), NaN where invalid (default `raw`).
    pub depth: ImageOutput,
    /// ASCII PLY point cloud, when `K` was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ply: Option<String>,
}

/// The operation.
pub struct Depth;

impl Operation for Depth {
    type Request = DepthRequest;
    type Response = DepthResponse;
    const PATH: &'static str = "/v1/stereo/depth";
    const SUMMARY: &'static str = "Depth from disparity (f * B / d), optionally a PLY point cloud";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"disparity": examples::raw(8, 6, 1, |x, _, _| 10.0 + x as f32), "focal": 3740.0, "baseline": 0.16})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<DepthRequest>()]
    }

    fn run(req: DepthRequest, ctx: &mut OpCtx<'_>) -> Result<DepthResponse, ApiError> {
        DepthRequest::FOCAL.check(req.focal)?;
        DepthRequest::BASELINE.check(req.baseline)?;
        let doffs = DepthRequest::DOFFS.check(req.doffs.unwrap_or(0.0))?;
        let max_depth = match req.max_depth {
            Some(m) => DepthRequest::MAX_DEPTH.check(m)?,
            None => f64::INFINITY,
        };
        if let Some(k) = &req.k {
            // Entries of a matrix: the document cannot give them ranges of their own.
            FOCAL.check("K[0][0]", k[0][0])?;
            FOCAL.check("K[1][1]", k[1][1])?;
        }
        if req.image.is_some() && req.k.is_none() {
            return Err(ApiError::invalid(
                "image",
                "colours the point cloud: give K too",
            ));
        }
        let disp = ctx.decode("disparity", &req.disparity)?;
        if disp.channels() != 1 {
            return Err(ApiError::invalid(
                "disparity",
                format!("must have 1 channel, got {}", disp.channels()),
            ));
        }
        let colour = req
            .image
            .as_ref()
            .map(|i| ctx.decode("image", i))
            .transpose()?;
        if let Some(c) = &colour
            && c.dims() != disp.dims()
        {
            return Err(ApiError::invalid("image", "must be the size of disparity"));
        }
        let depth = ctx.kernel(|_| depth_from_disparity(&disp, req.focal, req.baseline, doffs))?;
        let ply = match req.k {
            None => None,
            Some(k) => {
                let intr = Intrinsics {
                    fx: k[0][0],
                    fy: k[1][1],
                    cx: k[0][2],
                    cy: k[1][2],
                };
                Some(ctx.kernel(|_| {
                    point_cloud_ply(
                        &disp,
                        colour.as_ref(),
                        &intr,
                        req.baseline,
                        doffs,
                        max_depth,
                    )
                })?)
            }
        };
        Ok(DepthResponse {
            depth: ctx.main_image("depth", &depth, ImageKind::Field)?,
            ply,
        })
    }
}

impl DepthRequest {
    const FOCAL: FieldLimit = FieldLimit::number("focal", FOCAL);
    const BASELINE: FieldLimit = FieldLimit::number("baseline", BASELINE);
    const DOFFS: FieldLimit = FieldLimit::number("doffs", DOFFS);
    const MAX_DEPTH: FieldLimit = FieldLimit::number("max_depth", MAX_DEPTH);
    const K: FieldLimit = FieldLimit::square("K", 3);
}

impl Limited for DepthRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::FOCAL,
        Self::BASELINE,
        Self::DOFFS,
        Self::MAX_DEPTH,
        Self::K,
    ];
}

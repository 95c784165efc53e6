//! `POST /v1/filter/hough-lines`.

use std::f32::consts::PI;

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::kernels::features::hough::{HoughLinesParams, draw_lines_overlay, hough_lines};

/// Hough lines request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HoughLinesRequest {
    /// Edge map (or gray image): a pixel is an edge when its channel mean is above
    /// `edge_threshold`.
    pub image: ImageInput,
    /// Rho resolution in px, in [0.1, 100] (default 1).
    #[serde(default)]
    pub rho: Option<f32>,
    /// Theta resolution in rad, in [0.0001, pi/2] (default pi/180).
    #[serde(default)]
    pub theta: Option<f32>,
    /// A line needs more than this many votes (default 50, as cv2.HoughLines's threshold).
    #[serde(default)]
    pub threshold: Option<u32>,
    /// At most this many lines, in [1, 10000] (default 100).
    #[serde(default)]
    pub max_lines: Option<usize>,
    /// Edge level (default 0.5).
    #[serde(default)]
    pub edge_threshold: Option<f32>,
    /// Suppression radius in rho, px, >= 0 (default 5; 0 = OpenCV's 4-neighbour peaks only).
    #[serde(default)]
    pub nms_rho: Option<f32>,
    /// Suppression radius in theta, rad, in [0, pi] (default 3 degrees).
    #[serde(default)]
    pub nms_theta: Option<f32>,
    /// Also return the accumulator (rho cells x theta cells, raw floats). Default false.
    #[serde(default)]
    pub accumulator: Option<bool>,
    /// Also return an RGB overlay with the lines in red. Default false.
    #[serde(default)]
    pub overlay: Option<bool>,
}

/// One line `x cos(theta) + y sin(theta) = rho`, origin at the top-left pixel centre.
#[derive(Debug, Serialize, ToSchema)]
pub struct LineOut {
    /// Signed distance, px.
    pub rho: f32,
    /// Normal angle in [0, pi), rad.
    pub theta: f32,
    /// Votes.
    pub votes: u32,
}

/// Hough lines answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct HoughLinesResponse {
    /// Lines, strongest first.
    pub lines: Vec<LineOut>,
    /// The vote accumulator when asked (width = rho cells, height = theta cells).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accumulator: Option<ImageOutput>,
    /// The overlay when asked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlay: Option<ImageOutput>,
}

/// The operation.
pub struct HoughLinesOp;

impl Operation for HoughLinesOp {
    type Request = HoughLinesRequest;
    type Response = HoughLinesResponse;
    const PATH: &'static str = "/v1/filter/hough-lines";
    const SUMMARY: &'static str = "Standard Hough transform for lines (cv2.HoughLines conventions)";
    const DESCRIPTION: &'static str = "Rho/theta accumulator over edge pixels; OpenCV's 4-neighbour peaks with votes > threshold, then non-maximum suppression in (rho, theta) across the theta seam. With nms 0 the lines equal cv2.HoughLines.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::shapes(), "threshold": 20, "overlay": true})
    }

    fn run(req: HoughLinesRequest, ctx: &mut OpCtx<'_>) -> Result<HoughLinesResponse, ApiError> {
        let d = HoughLinesParams::default();
        let p = HoughLinesParams {
            rho: req.rho.unwrap_or(d.rho),
            theta: req.theta.unwrap_or(d.theta),
            threshold: req.threshold.unwrap_or(d.threshold),
            max_lines: req.max_lines.unwrap_or(d.max_lines),
            edge_threshold: req.edge_threshold.unwrap_or(d.edge_threshold),
            nms_rho: req.nms_rho.unwrap_or(d.nms_rho),
            nms_theta: req.nms_theta.unwrap_or(d.nms_theta),
            return_accumulator: req.accumulator.unwrap_or(false),
        };
        ApiError::check_range("rho", p.rho, 0.1, 100.0)?;
        ApiError::check_range("theta", p.theta, 1e-4, PI / 2.0)?;
        ApiError::check_range("max_lines", p.max_lines, 1, 10_000)?;
        ApiError::check_range("edge_threshold", p.edge_threshold, f32::MIN, f32::MAX)?;
        ApiError::check_range("nms_rho", p.nms_rho, 0.0, 1e6)?;
        ApiError::check_range("nms_theta", p.nms_theta, 0.0, PI)?;
        let img = ctx.decode("image", &req.image)?;
        let r = ctx.kernel(|stop| hough_lines(&img, &p, stop))?;
        let accumulator = match &r.accumulator {
            Some(a) => Some(ctx.image("accumulator", a, ImageKind::Field)?),
            None => None,
        };
        let overlay = if req.overlay.unwrap_or(false) {
            let o = draw_lines_overlay(&img, &r.lines);
            Some(ctx.image("overlay", &o, ImageKind::Unit)?)
        } else {
            None
        };
        let lines = r
            .lines
            .iter()
            .map(|l| LineOut {
                rho: l.rho,
                theta: l.theta,
                votes: l.votes,
            })
            .collect();
        Ok(HoughLinesResponse {
            lines,
            accumulator,
            overlay,
        })
    }
}

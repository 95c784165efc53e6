//! `POST /v1/filter/hough-lines`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::features::edges::{CannyParams, canny};
use crate::kernels::features::hough::lines;
use crate::kernels::features::hough::{HoughLinesParams, draw_lines_overlay, hough_lines};
use crate::kernels::filter::{GrayWeights, grayscale};

/// How the image becomes the edge map that votes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum HoughEdgesName {
    /// `threshold` when the image is an edge map (every sample 0 or 1, e.g. a 0/255 PNG) or when
    /// `edge_threshold` is given, else `canny` (the default).
    Auto,
    /// A pixel is an edge when its channel mean is above `edge_threshold`.
    Threshold,
    /// Canny edges of the gray image (channel mean) with OpenCV's usual thresholds 50 and 150 on
    /// 8-bit levels and aperture 3, as `/v1/filter/edges` by default (cv2.Canny(gray, 50, 150)).
    Canny,
}

/// Hough lines request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HoughLinesRequest {
    /// An edge map (0/1, e.g. from `/v1/filter/edges`) or a gray (or colour) image, whose
    /// Canny edges vote; see `edges`.
    pub image: ImageInput,
    /// How the image becomes an edge map (default `auto`: an edge map votes as it is, any other
    /// image through Canny).
    #[serde(default)]
    pub edges: Option<HoughEdgesName>,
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
    /// Edge level with `edges: threshold` (default 0.5).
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
    const DESCRIPTION: &'static str = "Rho/theta accumulator over edge pixels (an edge map as it is; a gray or colour image through Canny 50/150 first, see `edges`); OpenCV's 4-neighbour peaks with votes > threshold, then non-maximum suppression in (rho, theta) across the theta seam. With nms 0 the lines equal cv2.HoughLines.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::shapes(), "threshold": 20, "overlay": true})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<HoughLinesRequest>()]
    }

    /// The default estimate plus the `u32` accumulator (`theta cells x rho cells`, sized from
    /// the image header and the clamped `rho`/`theta`) and, when asked for, its `f32` copy and
    /// encoded answer (about 4/3 of the floats again).
    fn peak_bytes(req: &HoughLinesRequest, inputs: &Inputs) -> u64 {
        let base = inputs.default_peak_bytes();
        let Some(i) = inputs.get("image") else {
            return base;
        };
        let d = HoughLinesParams::default();
        let clamp = |v: Option<f32>, r: crate::kernels::range::Range, def: f32| {
            let v = v.unwrap_or(def);
            if v.is_finite() {
                v.clamp(r.min as f32, r.max as f32)
            } else {
                def
            }
        };
        let rho = clamp(req.rho, lines::RHO, d.rho);
        let theta = clamp(req.theta, lines::THETA, d.theta);
        let (w, h) = (
            usize::try_from(i.width)
                .unwrap_or(usize::MAX / 4)
                .min(1 << 30),
            usize::try_from(i.height)
                .unwrap_or(usize::MAX / 4)
                .min(1 << 30),
        );
        let (na, nr) = lines::accumulator_size(w, h, rho, theta);
        let cells = (na as u64).saturating_mul(nr as u64);
        let per_cell = if req.accumulator.unwrap_or(false) {
            4 + 4 + 6
        } else {
            4
        };
        base.saturating_add(cells.saturating_mul(per_cell))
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
        p.validate()?;
        let edges = req.edges.unwrap_or(HoughEdgesName::Auto);
        if req.edge_threshold.is_some() && edges == HoughEdgesName::Canny {
            return Err(ApiError::invalid(
                "edge_threshold",
                "applies only with edges \"threshold\" (or \"auto\")",
            ));
        }
        let img = ctx.decode("image", &req.image)?;
        // The accumulator's size is known now: refuse an oversized one before Canny runs.
        lines::check_accumulator(img.width(), img.height(), p.rho, p.theta)?;
        let canny_first = match edges {
            HoughEdgesName::Threshold => false,
            HoughEdgesName::Canny => true,
            HoughEdgesName::Auto => {
                req.edge_threshold.is_none() && img.data().iter().any(|&v| v != 0.0 && v != 1.0)
            }
        };
        let r = ctx.kernel(|stop| {
            if canny_first {
                let gray = if img.channels() == 1 {
                    img.clone()
                } else {
                    grayscale(&img, GrayWeights::Mean)?
                };
                let p = HoughLinesParams {
                    edge_threshold: 0.5,
                    ..p
                };
                hough_lines(&canny(&gray, &CannyParams::default(), stop)?, &p, stop)
            } else {
                hough_lines(&img, &p, stop)
            }
        })?;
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

impl Limited for HoughLinesRequest {
    const LIMITS: &'static [FieldLimit] = &[
        FieldLimit::number("rho", lines::RHO),
        FieldLimit::number("theta", lines::THETA),
        FieldLimit::number("max_lines", lines::MAX_LINES),
        FieldLimit::number("threshold", lines::THRESHOLD),
        FieldLimit::number("edge_threshold", lines::EDGE_THRESHOLD),
        FieldLimit::number("nms_rho", lines::NMS_RHO),
        FieldLimit::number("nms_theta", lines::NMS_THETA),
    ];
}

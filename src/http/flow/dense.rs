//! `POST /v1/flow/dense`, `/v1/flow/warp`, `/v1/flow/evaluate`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{B64, ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::Image;
use crate::kernels::flow::dense::{HS_ALPHA, LEVELS, LK_WINDOW, peak_bytes as flow_peak_bytes};
use crate::kernels::flow::warp::TIME;
use crate::kernels::flow::{
    AccurateParams, DenseFlowParams, DenseLkParams, DenseMethod, DisParams, HornSchunckParams,
    dense_flow, evaluate, interpolate_frame, warp_back, write_flo,
};
use base64::Engine as _;

/// Dense methods.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FlowMethodName {
    /// Coarse-to-fine robust (Charbonnier) variational flow with non-local median filtering
    /// (Classic+NL recipe; default, most accurate).
    Accurate,
    /// Dense inverse search (Kroeger et al. 2016, DIS's medium operating point: 8x8 patches,
    /// inverse-compositional search coarse-to-fine, densification, variational refinement):
    /// mean endpoint error 0.325 px on the six Middlebury sequences (OpenCV DIS medium 0.332).
    Fast,
    /// Horn-Schunck with coarse-to-fine warping (`alpha`).
    HornSchunck,
    /// Windowed Lucas-Kanade at every pixel, pyramidal (`window`).
    LucasKanade,
}

/// Dense-flow request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DenseRequest {
    /// First frame (gray or RGB).
    pub frame1: ImageInput,
    /// Second frame, the size of `frame1`.
    pub frame2: ImageInput,
    /// Method (default `accurate`).
    #[serde(default)]
    pub method: Option<FlowMethodName>,
    /// `horn-schunck`: smoothness weight (intensities in 8-bit units; default 100).
    #[serde(default)]
    pub alpha: Option<f32>,
    /// `lucas-kanade`: odd window side (default 15).
    #[serde(default)]
    pub window: Option<usize>,
    /// `horn-schunck` / `lucas-kanade`: pyramid levels (default 5 for horn-schunck, 4 for
    /// lucas-kanade).
    #[serde(default)]
    pub levels: Option<usize>,
    /// Also return `picture`: the Middlebury colour-wheel picture that `Accept: image/png`
    /// answers with.
    #[serde(default)]
    pub visualize: Option<bool>,
    /// Also return the flow as a Middlebury `.flo` file (base64).
    #[serde(default)]
    pub flo: Option<bool>,
}

/// Dense-flow answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct DenseResponse {
    /// The flow, 2 channels (u, v) in pixels (default `raw`; `pfm` is refused: it holds 1 or 3 channels).
    pub flow: ImageOutput,
    /// Middlebury colour-wheel picture (with `visualize`; default `png`): hue from the direction,
    /// saturation from the magnitude over the largest one; unknown black.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picture: Option<ImageOutput>,
    /// Base64 `.flo` file (with `flo`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flo: Option<String>,
}

fn same_size(a: &Image, b: &Image, field: &str) -> Result<(), ApiError> {
    if a.dims() != b.dims() {
        return Err(ApiError::invalid(
            field,
            format!(
                "must be the size of frame1 ({} x {}), got {} x {}",
                a.width(),
                a.height(),
                b.width(),
                b.height()
            ),
        ));
    }
    Ok(())
}

/// The dense operation.
pub struct Dense;

impl Operation for Dense {
    type Request = DenseRequest;
    type Response = DenseResponse;
    const PATH: &'static str = "/v1/flow/dense";
    const SUMMARY: &'static str = "Dense optical flow: accurate (Classic+NL-style), fast (dense inverse search), Horn-Schunck, Lucas-Kanade";
    const DESCRIPTION: &'static str = "frame1(x, y) matches frame2(x + u, y + v). On the Middlebury training sequences the default method's mean endpoint error is 0.20 px (OpenCV DIS medium: 0.33). The main image is `flow`: `Accept: image/png` draws it on the Middlebury colour wheel (normalised by the largest magnitude).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"frame1": examples::frame1(), "frame2": examples::frame2(), "visualize": true})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<DenseRequest>()]
    }

    /// The kernel's own estimate ([`crate::kernels::flow::dense::peak_bytes`]: pyramids,
    /// linearisation and flow planes) plus both frames and the 2-channel answer.
    fn peak_bytes(req: &DenseRequest, inputs: &Inputs) -> u64 {
        let Some(f) = inputs.get("frame1") else {
            return inputs.default_peak_bytes();
        };
        let method = match req.method.unwrap_or(FlowMethodName::Accurate) {
            FlowMethodName::Accurate => DenseMethod::Accurate(AccurateParams::default()),
            FlowMethodName::Fast => DenseMethod::Dis(DisParams::default()),
            FlowMethodName::HornSchunck => DenseMethod::HornSchunck(HornSchunckParams::default()),
            FlowMethodName::LucasKanade => DenseMethod::LucasKanade(DenseLkParams::default()),
        };
        let (w, h, c) = usize3(f);
        flow_peak_bytes(w, h, c, &DenseFlowParams { method })
            .saturating_add(io_bytes(inputs, f.pixels() * 2 * 2))
    }

    fn run(req: DenseRequest, ctx: &mut OpCtx<'_>) -> Result<DenseResponse, ApiError> {
        let method_name = req.method.unwrap_or(FlowMethodName::Accurate);
        if req.alpha.is_some() && method_name != FlowMethodName::HornSchunck {
            return Err(ApiError::invalid(
                "alpha",
                "applies only with method \"horn-schunck\"",
            ));
        }
        if req.window.is_some() && method_name != FlowMethodName::LucasKanade {
            return Err(ApiError::invalid(
                "window",
                "applies only with method \"lucas-kanade\"",
            ));
        }
        if req.levels.is_some()
            && matches!(method_name, FlowMethodName::Accurate | FlowMethodName::Fast)
        {
            return Err(ApiError::invalid(
                "levels",
                "applies to horn-schunck and lucas-kanade",
            ));
        }
        let method = match method_name {
            FlowMethodName::Accurate => DenseMethod::Accurate(AccurateParams::default()),
            FlowMethodName::Fast => DenseMethod::Dis(DisParams::default()),
            FlowMethodName::HornSchunck => {
                let d = HornSchunckParams::default();
                DenseMethod::HornSchunck(HornSchunckParams {
                    alpha: DenseRequest::ALPHA.check(req.alpha.unwrap_or(d.alpha))?,
                    levels: DenseRequest::LEVELS.check(req.levels.unwrap_or(d.levels))?,
                    ..d
                })
            }
            FlowMethodName::LucasKanade => {
                let d = DenseLkParams::default();
                let p = DenseLkParams {
                    window: DenseRequest::WINDOW.check(req.window.unwrap_or(d.window))?,
                    levels: DenseRequest::LEVELS.check(req.levels.unwrap_or(d.levels))?,
                    ..d
                };
                if p.window.is_multiple_of(2) {
                    return Err(ApiError::invalid(
                        "window",
                        format!("must be odd, got {}", p.window),
                    ));
                }
                DenseMethod::LucasKanade(p)
            }
        };
        let f1 = ctx.decode("frame1", &req.frame1)?;
        let f2 = ctx.decode("frame2", &req.frame2)?;
        same_size(&f1, &f2, "frame2")?;
        let params = DenseFlowParams { method };
        let flow = ctx.kernel(|stop| dense_flow(&f1, &f2, &params, stop))?;
        let picture = if req.visualize.unwrap_or(false) {
            let pic = ctx.kernel(|_| Ok(ImageKind::Flow.picture(&flow)))?;
            Some(ctx.image("picture", &pic, ImageKind::Unit)?)
        } else {
            None
        };
        let flo = req
            .flo
            .unwrap_or(false)
            .then(|| B64.encode(write_flo(&flow)));
        Ok(DenseResponse {
            flow: ctx.main_image("flow", &flow, ImageKind::Flow)?,
            picture,
            flo,
        })
    }
}

/// Warp request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WarpRequest {
    /// The frame to warp back (frame2).
    pub frame2: ImageInput,
    /// The flow from frame1 to frame2 (2 channels, raw or `.flo`), the size of `frame2`.
    pub flow: ImageInput,
    /// With `frame1` and `t`: the in-between frame at time t (0 = frame1, 1 = frame2)
    /// instead of frame2 warped back.
    #[serde(default)]
    pub frame1: Option<ImageInput>,
    /// Interpolation time for morphing (requires `frame1`).
    #[serde(default)]
    pub t: Option<f32>,
}

/// Warp answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct WarpResponse {
    /// frame2(x + u, y + v) (bilinear), or the in-between frame (default `png`).
    pub image: ImageOutput,
}

/// The warp operation.
pub struct Warp;

impl Operation for Warp {
    type Request = WarpRequest;
    type Response = WarpResponse;
    const PATH: &'static str = "/v1/flow/warp";
    const SUMMARY: &'static str = "Warp frame2 back by a flow, or interpolate an in-between frame";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"frame2": examples::frame2(), "flow": examples::raw(32, 24, 2, |_, _, c| if c == 0 { 0.5 } else { -0.25 })})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<WarpRequest>()]
    }

    fn run(req: WarpRequest, ctx: &mut OpCtx<'_>) -> Result<WarpResponse, ApiError> {
        if req.frame1.is_some() != req.t.is_some() {
            return Err(ApiError::invalid("t", "frame1 and t go together"));
        }
        if let Some(t) = req.t {
            WarpRequest::T.check(t)?;
        }
        let f2 = ctx.decode("frame2", &req.frame2)?;
        let flow = ctx.decode("flow", &req.flow)?;
        if flow.channels() != 2 {
            return Err(ApiError::invalid(
                "flow",
                format!("must have 2 channels (u, v), got {}", flow.channels()),
            ));
        }
        if flow.dims() != f2.dims() {
            return Err(ApiError::invalid("flow", "must be the size of frame2"));
        }
        let out = match (&req.frame1, req.t) {
            (Some(f1), Some(t)) => {
                let f1 = ctx.decode("frame1", f1)?;
                same_size(&f1, &f2, "frame2")?;
                ctx.kernel(|_| interpolate_frame(&f1, &f2, &flow, t))?
            }
            _ => ctx.kernel(|_| warp_back(&f2, &flow))?,
        };
        Ok(WarpResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

/// Evaluation request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EvaluateRequest {
    /// The estimated flow (2 channels, raw or `.flo`).
    pub flow: ImageInput,
    /// The ground truth (2 channels, raw or `.flo`); components with |value| > 1e9 are unknown.
    pub gt: ImageInput,
}

/// Evaluation answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct EvaluateResponse {
    /// Mean endpoint error over known pixels (pixels).
    pub epe: f64,
    /// Mean angular error (degrees, Baker et al.'s definition with the third component 1).
    pub aae: f64,
    /// Fraction of known pixels with endpoint error above 1 pixel.
    pub bad_1px: f64,
    /// Pixels with known ground truth.
    pub known: usize,
}

/// The evaluate operation.
pub struct Evaluate;

impl Operation for Evaluate {
    type Request = EvaluateRequest;
    type Response = EvaluateResponse;
    const PATH: &'static str = "/v1/flow/evaluate";
    const SUMMARY: &'static str = "Endpoint and angular error of a flow against a ground truth";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"flow": examples::raw(8, 6, 2, |x, _, c| if c == 0 { 0.1 * x as f32 } else { 0.0 }), "gt": examples::raw(8, 6, 2, |x, y, c| if c == 0 { 0.1 * x as f32 } else { 0.01 * y as f32 })})
    }

    fn run(req: EvaluateRequest, ctx: &mut OpCtx<'_>) -> Result<EvaluateResponse, ApiError> {
        let flow = ctx.decode("flow", &req.flow)?;
        let gt = ctx.decode("gt", &req.gt)?;
        for (name, f) in [("flow", &flow), ("gt", &gt)] {
            if f.channels() != 2 {
                return Err(ApiError::invalid(
                    name,
                    format!("must have 2 channels (u, v), got {}", f.channels()),
                ));
            }
        }
        if flow.dims() != gt.dims() {
            return Err(ApiError::invalid("gt", "must be the size of flow"));
        }
        let e = ctx.kernel(|_| Ok(evaluate(&flow, &gt)))?;
        Ok(EvaluateResponse {
            epe: e.epe,
            aae: e.aae_deg,
            bad_1px: e.bad_1px,
            known: e.known,
        })
    }
}

impl DenseRequest {
    const ALPHA: FieldLimit = FieldLimit::number("alpha", HS_ALPHA);
    const WINDOW: FieldLimit = FieldLimit::number("window", LK_WINDOW);
    const LEVELS: FieldLimit = FieldLimit::number("levels", LEVELS);
}

impl Limited for DenseRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::ALPHA, Self::WINDOW, Self::LEVELS];
}

impl WarpRequest {
    const T: FieldLimit = FieldLimit::number("t", TIME);
}

impl Limited for WarpRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::T];
}

//! `POST /v1/filter/derivative` and `POST /v1/filter/edges`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, check_positive, padding};
use crate::kernels::Image;
use crate::kernels::filter::derivative::{DerivativeOperator, THETA, gradient};
use crate::kernels::filter::edges::{CannyParams, canny};
use crate::kernels::filter::gaussian::SIGMA;
use crate::kernels::filter::{GrayWeights, grayscale};

/// Derivative filters.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum OperatorName {
    /// 3x3 Sobel (OpenCV scale: a unit ramp gives 8).
    Sobel,
    /// 3x3 Scharr (OpenCV scale: a unit ramp gives 32).
    Scharr,
    /// Derivative of a Gaussian of `sigma` (a unit ramp gives 1).
    Gaussian,
}

/// Derivative request. Colour images are first converted to gray (mean of R, G, B).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DerivativeRequest {
    /// The image.
    pub image: ImageInput,
    /// `sobel` (default), `scharr` or `gaussian`.
    #[serde(default)]
    pub operator: Option<OperatorName>,
    /// Standard deviation in pixels for `gaussian`, (0, 100] (default 1).
    #[serde(default)]
    pub sigma: Option<f32>,
    /// Also return the directional derivative cos(theta) I_x + sin(theta) I_y (radians; y down).
    #[serde(default)]
    pub theta: Option<f32>,
    /// Border handling (default `reflect`).
    #[serde(default)]
    pub padding: Option<PaddingName>,
}

/// Derivative answer (all `raw` f32 by default).
#[derive(Debug, Serialize, ToSchema)]
pub struct DerivativeResponse {
    /// I_x: positive where intensity grows to the right.
    pub x: ImageOutput,
    /// I_y: positive where intensity grows downwards.
    pub y: ImageOutput,
    /// sqrt(I_x^2 + I_y^2).
    pub magnitude: ImageOutput,
    /// atan2(I_y, I_x) in radians, (-pi, pi], y down.
    pub orientation: ImageOutput,
    /// The directional derivative, when `theta` was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub directional: Option<ImageOutput>,
}

fn gray(img: &Image) -> Result<Image, crate::kernels::KernelError> {
    if img.channels() == 1 {
        Ok(img.clone())
    } else {
        grayscale(img, GrayWeights::Mean)
    }
}

/// The derivative operation.
pub struct Derivative;

impl Operation for Derivative {
    type Request = DerivativeRequest;
    type Response = DerivativeResponse;
    const PATH: &'static str = "/v1/filter/derivative";
    const SUMMARY: &'static str =
        "Image derivatives: Sobel, Scharr, Gaussian; magnitude, orientation, directional";
    const DESCRIPTION: &'static str = "First derivatives of the gray image (mean of R, G, B) with OpenCV's Sobel/Scharr conventions, or a unit-slope Gaussian derivative.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "operator": "gaussian", "sigma": 1.5, "theta": 0.785})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<DerivativeRequest>()]
    }

    fn run(req: DerivativeRequest, ctx: &mut OpCtx<'_>) -> Result<DerivativeResponse, ApiError> {
        let padding = padding(req.padding, None, PaddingName::Reflect)?;
        let op = match req.operator.unwrap_or(OperatorName::Sobel) {
            OperatorName::Sobel => DerivativeOperator::Sobel,
            OperatorName::Scharr => DerivativeOperator::Scharr,
            OperatorName::Gaussian => {
                let sigma = DerivativeRequest::SIGMA.check(req.sigma.unwrap_or(1.0))?;
                DerivativeOperator::Gaussian { sigma }
            }
        };
        if req.sigma.is_some() && !matches!(op, DerivativeOperator::Gaussian { .. }) {
            return Err(ApiError::invalid(
                "sigma",
                "applies only with operator \"gaussian\"",
            ));
        }
        if let Some(t) = req.theta {
            DerivativeRequest::THETA.check(t)?;
        }
        let img = ctx.decode("image", &req.image)?;
        let (g, mag, ori, dir) = ctx.kernel(|stop| {
            let g = gradient(&gray(&img)?, op, padding, stop)?;
            let (m, o) = (g.magnitude(), g.orientation());
            let d = req.theta.map(|t| g.directional(t));
            Ok((g, m, o, d))
        })?;
        Ok(DerivativeResponse {
            x: ctx.image("x", &g.gx, ImageKind::Field)?,
            y: ctx.image("y", &g.gy, ImageKind::Field)?,
            magnitude: ctx.image("magnitude", &mag, ImageKind::Field)?,
            orientation: ctx.image("orientation", &ori, ImageKind::Field)?,
            directional: dir
                .map(|d| ctx.image("directional", &d, ImageKind::Field))
                .transpose()?,
        })
    }
}

/// Canny request. Colour images are first converted to gray (mean of R, G, B).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EdgesRequest {
    /// The image.
    pub image: ImageInput,
    /// Lower hysteresis threshold on the Sobel magnitude, in image units (OpenCV's threshold /
    /// 255; default 50/255).
    #[serde(default)]
    pub low: Option<f32>,
    /// Upper threshold (default 150/255); at least `low`.
    #[serde(default)]
    pub high: Option<f32>,
    /// Gaussian pre-smoothing in pixels, (0, 100] (default: none, as OpenCV).
    #[serde(default)]
    pub sigma: Option<f32>,
    /// L2 gradient magnitude instead of L1 (OpenCV's `L2gradient`).
    #[serde(default)]
    pub l2_gradient: Option<bool>,
}

/// Canny answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct EdgesResponse {
    /// Edge map: 1 on edges, 0 elsewhere (default `png`).
    pub image: ImageOutput,
}

/// The Canny operation.
pub struct Edges;

impl Operation for Edges {
    type Request = EdgesRequest;
    type Response = EdgesResponse;
    const PATH: &'static str = "/v1/filter/edges";
    const SUMMARY: &'static str =
        "Canny edges: Sobel gradient, non-maximum suppression, hysteresis";
    const DESCRIPTION: &'static str =
        "Follows cv2.Canny (aperture 3): on the sample image it agrees with OpenCV on every pixel.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "low": 0.2, "high": 0.6})
    }

    fn run(req: EdgesRequest, ctx: &mut OpCtx<'_>) -> Result<EdgesResponse, ApiError> {
        let d = CannyParams::default();
        let low = req.low.unwrap_or(d.low);
        let high = req.high.unwrap_or(d.high);
        ApiError::check_range("low", low, 0.0, 1.0e6)?;
        ApiError::check_range("high", high, low, 1.0e6)?;
        if let Some(s) = req.sigma {
            check_positive("sigma", s, 100.0)?;
        }
        let params = CannyParams {
            low,
            high,
            sigma: req.sigma,
            l2_gradient: req.l2_gradient.unwrap_or(false),
        };
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|stop| canny(&gray(&img)?, &params, stop))?;
        Ok(EdgesResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

impl DerivativeRequest {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
    const THETA: FieldLimit = FieldLimit::number("theta", THETA);
}

impl Limited for DerivativeRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA, Self::THETA];
}

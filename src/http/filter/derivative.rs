//! `POST /v1/filter/derivative` and `POST /v1/filter/edges`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::http::with_image::WithImage;
use crate::kernels::Image;
use crate::kernels::Padding;
use crate::kernels::features::edges::{CannyParams, THRESHOLD, canny, canny8};
use crate::kernels::filter::derivative::{DerivativeOperator, THETA, gradient_polar};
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

/// Which derivative image is the main one: the body of an `Accept: image/png` answer and
/// what a pipeline step passes on.
#[derive(Debug, Clone, Copy, Default, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum DerivativeOutput {
    /// sqrt(I_x^2 + I_y^2) (default).
    #[default]
    Magnitude,
    /// I_x.
    X,
    /// I_y.
    Y,
    /// atan2(I_y, I_x).
    Orientation,
    /// cos(theta) I_x + sin(theta) I_y (needs `theta`).
    Directional,
}

/// Derivative parameters (the request beside `image`; colour images are first converted to
/// gray, the mean of R, G, B).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DerivativeOptions {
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
    /// The main output (default `magnitude`); the JSON answer carries every output.
    #[serde(default)]
    pub output: Option<DerivativeOutput>,
}

/// Derivative request: the image and [`DerivativeOptions`].
pub type DerivativeRequest = WithImage<DerivativeOptions>;

/// Validated derivative parameters.
#[derive(Debug, Clone, Copy)]
struct Plan {
    op: DerivativeOperator,
    padding: Padding,
    theta: Option<f32>,
    output: DerivativeOutput,
}

impl DerivativeOptions {
    fn validate(&self) -> Result<Plan, ApiError> {
        let padding = padding(self.padding, None, PaddingName::Reflect)?;
        let op = match self.operator.unwrap_or(OperatorName::Sobel) {
            OperatorName::Sobel => DerivativeOperator::Sobel,
            OperatorName::Scharr => DerivativeOperator::Scharr,
            OperatorName::Gaussian => DerivativeOperator::Gaussian {
                sigma: Self::SIGMA.check(self.sigma.unwrap_or(1.0))?,
            },
        };
        if self.sigma.is_some() && !matches!(op, DerivativeOperator::Gaussian { .. }) {
            return Err(ApiError::invalid(
                "sigma",
                "applies only with operator \"gaussian\"",
            ));
        }
        if let Some(t) = self.theta {
            Self::THETA.check(t)?;
        }
        let output = self.output.unwrap_or_default();
        if output == DerivativeOutput::Directional && self.theta.is_none() {
            return Err(ApiError::invalid("output", "directional needs theta"));
        }
        Ok(Plan {
            op,
            padding,
            theta: self.theta,
            output,
        })
    }
}

impl FilterStep for DerivativeOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let p = self.validate()?;
        Ok(StepPlan::field(move |img, stop| {
            // The route's kernel, so a step and its route give the same bits.
            let (g, m, o) = gradient_polar(&*gray(img)?, p.op, p.padding, stop)?;
            Ok(match p.output {
                DerivativeOutput::X => g.gx,
                DerivativeOutput::Y => g.gy,
                DerivativeOutput::Magnitude => m,
                DerivativeOutput::Orientation => o,
                DerivativeOutput::Directional => g.directional(p.theta.unwrap_or(0.0)),
            })
        }))
    }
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

fn gray(img: &Image) -> Result<std::borrow::Cow<'_, Image>, crate::kernels::KernelError> {
    if img.channels() == 1 {
        Ok(std::borrow::Cow::Borrowed(img))
    } else {
        grayscale(img, GrayWeights::Mean).map(std::borrow::Cow::Owned)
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
    const DESCRIPTION: &'static str = "First derivatives of the gray image (mean of R, G, B) with OpenCV's Sobel/Scharr conventions, or a unit-slope Gaussian derivative. `output` names the main image (`Accept: image/png` returns it as a picture).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "operator": "gaussian", "sigma": 1.5, "theta": 0.785})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<DerivativeRequest>(),
            limits::of::<DerivativeOptions>(),
        ]
    }

    fn run(req: DerivativeRequest, ctx: &mut OpCtx<'_>) -> Result<DerivativeResponse, ApiError> {
        let p = req.params.validate()?;
        let img = ctx.decode("image", &req.image)?;
        let (g, mag, ori, dir) = ctx.kernel(|stop| {
            let (g, m, o) = gradient_polar(&*gray(&img)?, p.op, p.padding, stop)?;
            let d = p.theta.map(|t| g.directional(t));
            Ok((g, m, o, d))
        })?;
        // The main output first (with `Accept: image/png` it becomes the body).
        let mut encode = |name: &str, img: &Image, main: bool| {
            if main {
                ctx.main_image(name, img, ImageKind::Field)
            } else {
                ctx.image(name, img, ImageKind::Field)
            }
        };
        use DerivativeOutput as O;
        Ok(DerivativeResponse {
            magnitude: encode("magnitude", &mag, p.output == O::Magnitude)?,
            x: encode("x", &g.gx, p.output == O::X)?,
            y: encode("y", &g.gy, p.output == O::Y)?,
            orientation: encode("orientation", &ori, p.output == O::Orientation)?,
            directional: dir
                .map(|d| encode("directional", &d, p.output == O::Directional))
                .transpose()?,
        })
    }
}

/// Canny request. Colour images are first converted to gray (mean of R, G, B).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EdgesOptions {
    /// Lower hysteresis threshold on the Sobel magnitude, in image units (OpenCV's threshold /
    /// 255; default 50/255).
    #[serde(default)]
    pub low: Option<f32>,
    /// Upper threshold (default 150/255); at least `low`.
    #[serde(default)]
    pub high: Option<f32>,
    /// Gaussian pre-smoothing in pixels (default: none, as OpenCV).
    #[serde(default)]
    pub sigma: Option<f32>,
    /// L2 gradient magnitude instead of L1 (OpenCV's `L2gradient`).
    #[serde(default)]
    pub l2_gradient: Option<bool>,
}

/// Canny request: the image and [`EdgesOptions`].
pub type EdgesRequest = WithImage<EdgesOptions>;

impl EdgesOptions {
    fn validate(&self) -> Result<CannyParams, ApiError> {
        let d = CannyParams::default();
        let low = Self::LOW.check(self.low.unwrap_or(d.low))?;
        let high = Self::HIGH.check(self.high.unwrap_or(d.high))?;
        if high < low {
            return Err(ApiError::invalid(
                "high",
                format!("must be at least low ({low}), got {high}"),
            ));
        }
        if let Some(s) = self.sigma {
            Self::SIGMA.check(s)?;
        }
        Ok(CannyParams {
            low,
            high,
            sigma: self.sigma,
            l2_gradient: self.l2_gradient.unwrap_or(false),
        })
    }
}

impl FilterStep for EdgesOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let p = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| {
            canny(&*gray(img)?, &p, stop)
        }))
    }
}

impl EdgesOptions {
    const LOW: FieldLimit = FieldLimit::number("low", THRESHOLD);
    const HIGH: FieldLimit = FieldLimit::number("high", THRESHOLD);
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
}

impl Limited for EdgesOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::LOW, Self::HIGH, Self::SIGMA];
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

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<EdgesRequest>(), limits::of::<EdgesOptions>()]
    }

    fn run(req: EdgesRequest, ctx: &mut OpCtx<'_>) -> Result<EdgesResponse, ApiError> {
        let params = req.params.validate()?;
        let img = ctx.decode_any("image", &req.image)?;
        // An 8-bit gray file answered as an 8-bit PNG, unsmoothed: the integer kernel (the
        // same edge map).
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit)
            && params.sigma.is_none()
            && img.channels() == 1;
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| canny8(img, &params, stop),
            |img, stop| canny(&*gray(img)?, &params, stop),
        )?;
        Ok(EdgesResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

impl DerivativeOptions {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
    const THETA: FieldLimit = FieldLimit::number("theta", THETA);
}

impl Limited for DerivativeOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA, Self::THETA];
}

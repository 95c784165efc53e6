//! `POST /v1/pipeline`: several filter steps on one image in one job.
//!
//! The image is decoded once, every step runs on the previous step's `f32` result (no
//! re-encoding, no 8-bit rounding in between), and only the final image is encoded. Every step is
//! parsed and range-checked before the image is decoded; errors name the step
//! (`steps[2].sigma`).

use std::time::Instant;

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::morphology::MorphOpName;
use super::rank::{FootprintShapeName, RankOpName};
use super::resize::InterpolationName;
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, check_matrix, check_positive, padding};
use crate::kernels::filter::convolve::{ConvolveParams, Kernel2, Mode, convolve};
use crate::kernels::filter::derivative::{DerivativeOperator, gradient};
use crate::kernels::filter::edges::{CannyParams, canny};
use crate::kernels::filter::gaussian::gaussian_blur;
use crate::kernels::filter::unsharp::{UnsharpParams, unsharp_mask};
use crate::kernels::filter::{
    BilateralMethod, BilateralParams, ClaheParams, EqualizeParams, Footprint, FootprintShape,
    GrayWeights, Interpolation, MorphOp, Padding, RankOp, bilateral, equalize, grayscale,
    morphology, rank_filter, resize,
};
use crate::kernels::{Image, KernelError, Stop};

/// Most steps in one pipeline.
pub const MAX_STEPS: usize = 32;

/// Gray weights by name.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum WeightsName {
    /// (R + G + B) / 3.
    Mean,
    /// Rec. 601 luma (OpenCV's RGB2GRAY).
    Rec601,
    /// Rec. 709 luma.
    Rec709,
}

/// Derivative filter by name.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum DerivativeName {
    /// 3x3 Sobel.
    Sobel,
    /// 3x3 Scharr.
    Scharr,
    /// Derivative of a Gaussian (`sigma`).
    Gaussian,
}

/// Which derivative image a `derivative` step passes on.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum DerivativeOutput {
    /// sqrt(I_x^2 + I_y^2).
    Magnitude,
    /// I_x (positive where intensity grows to the right).
    X,
    /// I_y (positive where intensity grows downwards).
    Y,
}

/// One step; `op` names it, the other fields are its parameters.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(tag = "op", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Step {
    /// One channel: weighted sum of R, G, B (default the mean).
    Grayscale {
        /// `mean` (default), `rec601`, `rec709`.
        #[serde(default)]
        weights: Option<WeightsName>,
    },
    /// Gaussian blur (padding default `reflect`).
    Gaussian {
        /// Standard deviation in pixels, (0, 100].
        sigma: f32,
        /// Border handling.
        #[serde(default)]
        padding: Option<PaddingName>,
    },
    /// Unsharp masking: (1 + amount) I - amount G*I.
    Unsharp {
        /// Blur standard deviation in pixels, (0, 100].
        sigma: f32,
        /// Gain, [0, 100] (default 1).
        #[serde(default)]
        amount: Option<f32>,
    },
    /// True convolution, `same` size (padding default `reflect`).
    Convolve {
        /// Kernel rows (at most 255 x 255).
        kernel: Vec<Vec<f32>>,
        /// Border handling.
        #[serde(default)]
        padding: Option<PaddingName>,
    },
    /// A derivative image of the (gray) input.
    Derivative {
        /// `sobel` (default), `scharr`, `gaussian`.
        #[serde(default)]
        operator: Option<DerivativeName>,
        /// Standard deviation for `gaussian`, (0, 100].
        #[serde(default)]
        sigma: Option<f32>,
        /// `magnitude` (default), `x`, `y`.
        #[serde(default)]
        output: Option<DerivativeOutput>,
    },
    /// Canny edges (0 or 1) of the (gray) input.
    Edges {
        /// Lower hysteresis threshold on the Sobel magnitude (input units; default 50/255).
        #[serde(default)]
        low: Option<f32>,
        /// Upper threshold (default 150/255).
        #[serde(default)]
        high: Option<f32>,
        /// Gaussian pre-smoothing in pixels (default none).
        #[serde(default)]
        sigma: Option<f32>,
    },
    /// Median, min or max over an n x n square (replicate borders).
    Rank {
        /// `median`, `min`, `max`.
        filter: RankOpName,
        /// Odd window side, 1 to 255.
        size: usize,
    },
    /// Erode, dilate, open or close.
    Morphology {
        /// `erode`, `dilate`, `open`, `close`.
        operation: MorphOpName,
        /// `square` (default), `cross`, `disk`.
        #[serde(default)]
        shape: Option<FootprintShapeName>,
        /// Footprint side, 1 to 255.
        size: usize,
        /// Repetitions, 1 to 100 (default 1).
        #[serde(default)]
        iterations: Option<usize>,
    },
    /// Edge-preserving bilateral filter.
    Bilateral {
        /// Spatial standard deviation in pixels, (0, 100].
        sigma_space: f32,
        /// Range standard deviation in intensity units, (0, 100].
        sigma_range: f32,
        /// Use the bilateral grid approximation.
        #[serde(default)]
        fast: Option<bool>,
    },
    /// Histogram equalisation (CLAHE when `clip_limit` is given).
    Equalize {
        /// CLAHE clip limit relative to a uniform histogram, (0, 1000].
        #[serde(default)]
        clip_limit: Option<f32>,
    },
    /// Resample to `width` x `height`.
    Resize {
        /// Columns, 1 to 65536.
        width: usize,
        /// Rows, 1 to 65536.
        height: usize,
        /// `bilinear` (default), `nearest`, `bicubic`, `area`.
        #[serde(default)]
        interpolation: Option<InterpolationName>,
    },
}

impl Step {
    fn name(&self) -> &'static str {
        match self {
            Step::Grayscale { .. } => "grayscale",
            Step::Gaussian { .. } => "gaussian",
            Step::Unsharp { .. } => "unsharp",
            Step::Convolve { .. } => "convolve",
            Step::Derivative { .. } => "derivative",
            Step::Edges { .. } => "edges",
            Step::Rank { .. } => "rank",
            Step::Morphology { .. } => "morphology",
            Step::Bilateral { .. } => "bilateral",
            Step::Equalize { .. } => "equalize",
            Step::Resize { .. } => "resize",
        }
    }
}

/// A validated step, ready to run.
enum Plan {
    Gray(GrayWeights),
    Gaussian(f32, Padding),
    Unsharp(UnsharpParams),
    Convolve(Kernel2, Padding),
    Derivative(DerivativeOperator, DerivativeOutput),
    Edges(CannyParams),
    Rank(RankOp, Footprint),
    Morph(MorphOp, Footprint, usize),
    Bilateral(BilateralParams),
    Equalize(EqualizeParams),
    Resize(usize, usize, Interpolation),
}

fn footprint(field: &str, shape: FootprintShape, size: usize) -> Result<Footprint, ApiError> {
    ApiError::check_range(field, size, 1, 255)?;
    Footprint::new(shape, size).map_err(|e| ApiError::invalid(field, e.to_string()))
}

/// Checks one step's parameters (`at` is its field prefix, `steps[i]`).
fn plan(step: &Step, at: &str, max_pixels: u64) -> Result<Plan, ApiError> {
    let f = |name: &str| format!("{at}.{name}");
    Ok(match step {
        Step::Grayscale { weights } => Plan::Gray(match weights.unwrap_or(WeightsName::Mean) {
            WeightsName::Mean => GrayWeights::Mean,
            WeightsName::Rec601 => GrayWeights::Rec601,
            WeightsName::Rec709 => GrayWeights::Rec709,
        }),
        Step::Gaussian { sigma, padding: p } => Plan::Gaussian(
            check_positive(&f("sigma"), *sigma, 100.0)?,
            padding(*p, None, PaddingName::Reflect).map_err(|e| prefix(e, at))?,
        ),
        Step::Unsharp { sigma, amount } => {
            let amount = amount.unwrap_or(1.0);
            ApiError::check_range(&f("amount"), amount, 0.0, 100.0)?;
            Plan::Unsharp(UnsharpParams {
                sigma: check_positive(&f("sigma"), *sigma, 100.0)?,
                amount,
                ..UnsharpParams::default()
            })
        }
        Step::Convolve { kernel, padding: p } => {
            check_matrix(&f("kernel"), kernel, 255)?;
            let k = Kernel2::from_rows(kernel).map_err(|e| prefix(e.into(), at))?;
            Plan::Convolve(
                k,
                padding(*p, None, PaddingName::Reflect).map_err(|e| prefix(e, at))?,
            )
        }
        Step::Derivative {
            operator,
            sigma,
            output,
        } => {
            let op = match operator.unwrap_or(DerivativeName::Sobel) {
                DerivativeName::Sobel => DerivativeOperator::Sobel,
                DerivativeName::Scharr => DerivativeOperator::Scharr,
                DerivativeName::Gaussian => DerivativeOperator::Gaussian {
                    sigma: check_positive(&f("sigma"), sigma.unwrap_or(1.0), 100.0)?,
                },
            };
            if sigma.is_some() && !matches!(op, DerivativeOperator::Gaussian { .. }) {
                return Err(ApiError::invalid(
                    &f("sigma"),
                    "applies only with operator \"gaussian\"",
                ));
            }
            Plan::Derivative(op, output.unwrap_or(DerivativeOutput::Magnitude))
        }
        Step::Edges { low, high, sigma } => {
            let d = CannyParams::default();
            let (low, high) = (low.unwrap_or(d.low), high.unwrap_or(d.high));
            ApiError::check_range(&f("low"), low, 0.0, 1e6)?;
            ApiError::check_range(&f("high"), high, low, 1e6)?;
            let sigma = sigma
                .map(|s| check_positive(&f("sigma"), s, 100.0))
                .transpose()?;
            Plan::Edges(CannyParams {
                low,
                high,
                sigma,
                ..d
            })
        }
        Step::Rank { filter, size } => {
            if size % 2 == 0 {
                return Err(ApiError::invalid(
                    &f("size"),
                    format!("must be odd, got {size}"),
                ));
            }
            let op = match filter {
                RankOpName::Median => RankOp::Median,
                RankOpName::Min => RankOp::Min,
                RankOpName::Max => RankOp::Max,
            };
            Plan::Rank(op, footprint(&f("size"), FootprintShape::Square, *size)?)
        }
        Step::Morphology {
            operation,
            shape,
            size,
            iterations,
        } => {
            let iterations = iterations.unwrap_or(1);
            ApiError::check_range(&f("iterations"), iterations, 1, 100)?;
            let shape = match shape.unwrap_or(FootprintShapeName::Square) {
                FootprintShapeName::Square => FootprintShape::Square,
                FootprintShapeName::Cross => FootprintShape::Cross,
                FootprintShapeName::Disk => FootprintShape::Disk,
            };
            let op = match operation {
                MorphOpName::Erode => MorphOp::Erode,
                MorphOpName::Dilate => MorphOp::Dilate,
                MorphOpName::Open => MorphOp::Open,
                MorphOpName::Close => MorphOp::Close,
            };
            Plan::Morph(op, footprint(&f("size"), shape, *size)?, iterations)
        }
        Step::Bilateral {
            sigma_space,
            sigma_range,
            fast,
        } => {
            let p = BilateralParams {
                sigma_space: check_positive(&f("sigma_space"), *sigma_space, 100.0)?,
                sigma_range: check_positive(&f("sigma_range"), *sigma_range, 100.0)?,
                diameter: None,
                method: if fast.unwrap_or(false) {
                    BilateralMethod::Grid
                } else {
                    BilateralMethod::Exact
                },
            };
            Plan::Bilateral(p)
        }
        Step::Equalize { clip_limit } => Plan::Equalize(EqualizeParams {
            clahe: clip_limit
                .map(|c| {
                    check_positive(&f("clip_limit"), c, 1000.0).map(|clip_limit| ClaheParams {
                        clip_limit,
                        ..ClaheParams::default()
                    })
                })
                .transpose()?,
        }),
        Step::Resize {
            width,
            height,
            interpolation,
        } => {
            ApiError::check_range(&f("width"), *width, 1, 1 << 16)?;
            ApiError::check_range(&f("height"), *height, 1, 1 << 16)?;
            let n = (*width as u64) * (*height as u64);
            if n > max_pixels {
                return Err(ApiError::too_large(
                    &f("width"),
                    format!("{width} x {height} exceeds the limit of {max_pixels} pixels"),
                ));
            }
            Plan::Resize(
                *width,
                *height,
                match interpolation.unwrap_or(InterpolationName::Bilinear) {
                    InterpolationName::Nearest => Interpolation::Nearest,
                    InterpolationName::Bilinear => Interpolation::Bilinear,
                    InterpolationName::Bicubic => Interpolation::Bicubic,
                    InterpolationName::Area => Interpolation::Area,
                },
            )
        }
    })
}

/// Renames an error's fields into the step's namespace (`sigma` -> `steps[1].sigma`).
fn prefix(mut e: ApiError, at: &str) -> ApiError {
    for fe in &mut e.errors {
        fe.field = format!("{at}.{}", fe.field);
    }
    if let Some(fe) = e.errors.first() {
        e.detail = format!("{}: {}", fe.field, fe.message);
    }
    e
}

fn run_plan(img: &Image, p: &Plan, stop: Stop<'_>) -> Result<Image, KernelError> {
    let gray = |img: &Image| {
        if img.channels() == 1 {
            Ok(img.clone())
        } else {
            grayscale(img, GrayWeights::Mean)
        }
    };
    match p {
        Plan::Gray(w) => grayscale(img, *w),
        Plan::Gaussian(s, pad) => gaussian_blur(img, *s, *pad, stop),
        Plan::Unsharp(u) => unsharp_mask(img, u, stop),
        Plan::Convolve(k, pad) => convolve(
            img,
            k,
            &ConvolveParams {
                mode: Mode::Same,
                padding: *pad,
                ..ConvolveParams::default()
            },
            stop,
        ),
        Plan::Derivative(op, out) => {
            let g = gradient(&gray(img)?, *op, Padding::Reflect, stop)?;
            Ok(match out {
                DerivativeOutput::X => g.gx,
                DerivativeOutput::Y => g.gy,
                DerivativeOutput::Magnitude => {
                    let mut m = g.gx;
                    for (a, b) in m.data_mut().iter_mut().zip(g.gy.data()) {
                        *a = a.hypot(*b);
                    }
                    m
                }
            })
        }
        Plan::Edges(c) => canny(&gray(img)?, c, stop),
        Plan::Rank(op, fp) => rank_filter(img, *op, fp, Padding::Replicate, stop),
        Plan::Morph(op, fp, it) => morphology(img, *op, fp, *it, stop),
        Plan::Bilateral(b) => bilateral(img, b, stop),
        Plan::Equalize(e) => equalize(img, e),
        Plan::Resize(w, h, i) => resize(img, *w, *h, *i, stop),
    }
}

/// Pipeline request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PipelineRequest {
    /// The input image.
    pub image: ImageInput,
    /// Steps in order, 1 to 32.
    pub steps: Vec<Step>,
}

/// Time spent in one step.
#[derive(Debug, Serialize, ToSchema)]
pub struct StepTiming {
    /// The step's `op`.
    pub op: &'static str,
    /// Kernel milliseconds.
    pub ms: f64,
}

/// Pipeline answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct PipelineResponse {
    /// The final image (default `png`; `raw` after a signed derivative step).
    pub image: ImageOutput,
    /// Per-step kernel times.
    pub steps: Vec<StepTiming>,
}

/// The operation.
pub struct Pipeline;

impl Operation for Pipeline {
    type Request = PipelineRequest;
    type Response = PipelineResponse;
    const PATH: &'static str = "/v1/pipeline";
    const SUMMARY: &'static str =
        "Several filter steps on one image in one job, without re-encoding between steps";
    const DESCRIPTION: &'static str = "Steps: grayscale, gaussian, unsharp, convolve, derivative, edges, rank, morphology, bilateral, equalize, resize. Every step is validated before the image is decoded; errors name the step as `steps[i].field`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "steps": [{"op": "grayscale"}, {"op": "gaussian", "sigma": 1.4}, {"op": "edges", "low": 0.1, "high": 0.3}]})
    }

    fn run(req: PipelineRequest, ctx: &mut OpCtx<'_>) -> Result<PipelineResponse, ApiError> {
        if req.steps.is_empty() || req.steps.len() > MAX_STEPS {
            return Err(ApiError::invalid(
                "steps",
                format!("must hold 1 to {MAX_STEPS} steps, got {}", req.steps.len()),
            ));
        }
        let plans = req
            .steps
            .iter()
            .enumerate()
            .map(|(i, s)| plan(s, &format!("steps[{i}]"), ctx.max_pixels()))
            .collect::<Result<Vec<_>, _>>()?;
        let mut img = ctx.decode("image", &req.image)?;
        let mut timings = Vec::with_capacity(plans.len());
        let mut kind = ImageKind::Unit;
        for (i, (step, p)) in req.steps.iter().zip(&plans).enumerate() {
            let t = Instant::now();
            img = ctx
                .kernel(|stop| run_plan(&img, p, stop))
                .map_err(|e| prefix(e, &format!("steps[{i}]")))?;
            timings.push(StepTiming {
                op: step.name(),
                ms: t.elapsed().as_secs_f64() * 1e3,
            });
            kind = if matches!(p, Plan::Derivative(..)) {
                ImageKind::Field
            } else {
                ImageKind::Unit
            };
        }
        Ok(PipelineResponse {
            image: ctx.main_image("image", &img, kind)?,
            steps: timings,
        })
    }
}

//! `POST /v1/pipeline`: several filter steps on one image in one job.
//!
//! A step is `{"<route>": {...}}`: the name of a filter route and exactly the parameters that
//! route takes beside its `image` (its `*Options` type), validated by the same code
//! ([`FilterStep::plan`]). The image is decoded once, every step runs on the previous step's
//! `f32` result (no re-encoding, no 8-bit rounding in between), and only the final image is
//! encoded. Every step is validated before the image is decoded; errors name the step
//! (`steps[2].gaussian.sigma`).

use std::time::Instant;

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::bilateral::BilateralOptions;
use super::convolve::ConvolveOptions;
use super::derivative::{DerivativeOptions, EdgesOptions};
use super::equalize::EqualizeOptions;
use super::gaussian::GaussianOptions;
use super::morphology::MorphologyOptions;
use super::pixelwise::GrayscaleOptions;
use super::rank::RankOptions;
use super::resize::ResizeOptions;
use super::sharpen::UnsharpOptions;
use super::step::{FilterStep, StepPlan};
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};

/// Most steps in one pipeline.
pub const MAX_STEPS: usize = 32;

/// One step: `{"<route>": {<that route's parameters>}}`, e.g. `{"gaussian": {"sigma": 2}}`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Step {
    /// `/v1/filter/grayscale`.
    Grayscale(GrayscaleOptions),
    /// `/v1/filter/gaussian`.
    Gaussian(GaussianOptions),
    /// `/v1/filter/unsharp`.
    Unsharp(UnsharpOptions),
    /// `/v1/filter/convolve`.
    Convolve(ConvolveOptions),
    /// `/v1/filter/derivative`: passes on its `output` (default the magnitude).
    Derivative(DerivativeOptions),
    /// `/v1/filter/edges`.
    Edges(EdgesOptions),
    /// `/v1/filter/rank`.
    Rank(RankOptions),
    /// `/v1/filter/morphology`.
    Morphology(MorphologyOptions),
    /// `/v1/filter/bilateral`.
    Bilateral(BilateralOptions),
    /// `/v1/filter/equalize`.
    Equalize(EqualizeOptions),
    /// `/v1/filter/resize`.
    Resize(ResizeOptions),
}

impl Step {
    /// The step's name (its key) and its parameters.
    fn parts(&self) -> (&'static str, &dyn FilterStep) {
        match self {
            Step::Grayscale(p) => ("grayscale", p),
            Step::Gaussian(p) => ("gaussian", p),
            Step::Unsharp(p) => ("unsharp", p),
            Step::Convolve(p) => ("convolve", p),
            Step::Derivative(p) => ("derivative", p),
            Step::Edges(p) => ("edges", p),
            Step::Rank(p) => ("rank", p),
            Step::Morphology(p) => ("morphology", p),
            Step::Bilateral(p) => ("bilateral", p),
            Step::Equalize(p) => ("equalize", p),
            Step::Resize(p) => ("resize", p),
        }
    }
}

/// Renames an error's fields into the step's namespace (`sigma` -> `steps[1].gaussian.sigma`).
fn prefix(mut e: ApiError, at: &str) -> ApiError {
    for fe in &mut e.errors {
        fe.field = format!("{at}.{}", fe.field);
    }
    if let Some(fe) = e.errors.first() {
        e.detail = format!("{}: {}", fe.field, fe.message);
    }
    e
}

/// Pipeline request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PipelineRequest {
    /// The input image.
    pub image: ImageInput,
    /// Steps in order.
    pub steps: Vec<Step>,
}

/// Time spent in one step.
#[derive(Debug, Serialize, ToSchema)]
pub struct StepTiming {
    /// The step's route name.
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
    const DESCRIPTION: &'static str = "A step is `{\"<route>\": {...}}` with the name of a filter route (grayscale, gaussian, unsharp, convolve, derivative, edges, rank, morphology, bilateral, equalize, resize) and exactly the parameters that route takes beside `image`, validated by the same code; each step computes what its route computes on a float image. Every step is validated before the image is decoded; errors name the step as `steps[i].<route>.field`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "steps": [{"grayscale": {}}, {"gaussian": {"sigma": 1.4}}, {"edges": {"low": 0.1, "high": 0.3}}]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<PipelineRequest>()]
    }

    fn run(req: PipelineRequest, ctx: &mut OpCtx<'_>) -> Result<PipelineResponse, ApiError> {
        PipelineRequest::STEPS.check_len(req.steps.len())?;
        let plans = req
            .steps
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (name, params) = s.parts();
                let plan = params
                    .plan(ctx.max_pixels())
                    .map_err(|e| prefix(e, &format!("steps[{i}].{name}")))?;
                Ok((name, plan))
            })
            .collect::<Result<Vec<(&str, StepPlan)>, ApiError>>()?;
        let mut img = ctx.decode("image", &req.image)?;
        let mut timings = Vec::with_capacity(plans.len());
        let mut kind = ImageKind::Unit;
        for (i, (name, p)) in plans.iter().enumerate() {
            let t = Instant::now();
            img = ctx
                .kernel(|stop| p.run(&img, stop))
                .map_err(|e| prefix(e, &format!("steps[{i}].{name}")))?;
            timings.push(StepTiming {
                op: name,
                ms: t.elapsed().as_secs_f64() * 1e3,
            });
            kind = p.kind;
        }
        Ok(PipelineResponse {
            image: ctx.main_image("image", &img, kind)?,
            steps: timings,
        })
    }
}

impl PipelineRequest {
    const STEPS: FieldLimit = FieldLimit::items("steps", 1, MAX_STEPS);
}

impl Limited for PipelineRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::STEPS];
}

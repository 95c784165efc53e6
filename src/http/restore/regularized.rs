//! `POST /v1/restore/regularized`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{PsfObject, PsfSpec};
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::restore::regularized::peak_bytes as regularized_peak_bytes;
use crate::kernels::restore::regularized::{LAMBDA, MAX_ITERATIONS, TOLERANCE};
use crate::kernels::restore::{RegularizedParams, Regularizer, restore_regularized};

/// Regulariser.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum RegularizerName {
    /// Gradient energy (forward differences, no wrap-around).
    Gradient,
    /// `||x||^2`.
    Identity,
}

/// Regularised restoration request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RegularizedRequest {
    /// The observation (every channel).
    pub image: ImageInput,
    /// Per-pixel weights >= 0 (0 = missing: inpainting), one channel or one per image channel,
    /// the image's size; PNG masks decode to 0 / 1 (default all ones).
    #[serde(default)]
    pub weights: Option<ImageInput>,
    /// Blur operator `A`: kernel rows or a PSF object, as `/v1/restore/deconvolve`'s `psf`
    /// (default none: identity, pure denoising/inpainting).
    #[serde(default)]
    pub psf: Option<PsfSpec>,
    /// Regularisation weight (default 0.01; must be > 0 where some weights are 0 or with a
    /// PSF).
    #[serde(default)]
    pub lambda: Option<f32>,
    /// Regulariser (default `gradient`).
    #[serde(default)]
    pub regularizer: Option<RegularizerName>,
    /// CG iteration cap (default 500).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Relative residual at which CG stops (default 1e-4).
    #[serde(default)]
    pub tolerance: Option<f32>,
}

/// Regularised restoration answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct RegularizedResponse {
    /// The restored image (default `png`).
    pub image: ImageOutput,
    /// CG iterations run (maximum over channels).
    pub iterations: usize,
    /// Final relative residual ||b - M x|| / ||b|| (maximum over channels).
    pub residual: f32,
    /// Whether every channel reached `tolerance`.
    pub converged: bool,
}

/// The operation.
pub struct RestoreRegularized;

impl Operation for RestoreRegularized {
    type Request = RegularizedRequest;
    type Response = RegularizedResponse;
    const PATH: &'static str = "/v1/restore/regularized";
    const SUMMARY: &'static str =
        "Weighted regularised least squares by conjugate gradients (deblurring, inpainting)";
    const DESCRIPTION: &'static str = "Minimises sum w (y - A x)^2 + lambda R(x), R = gradient energy or ||x||^2, A = convolution by the PSF (FFT on a zero-weight padded canvas), by matrix-free CG.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "weights": examples::raw(16, 16, 1, |x, y, _| if (5..9).contains(&x) && (5..9).contains(&y) { 0.0 } else { 1.0 }), "lambda": 0.05, "regularizer": "gradient"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<RegularizedRequest>(),
            limits::of::<PsfObject>(),
        ]
    }

    /// The kernel's own estimate ([`crate::kernels::restore::regularized::peak_bytes`]) plus
    /// the inputs and the answer.
    fn peak_bytes(req: &RegularizedRequest, inputs: &Inputs) -> u64 {
        let Some(i) = inputs.get("image") else {
            return inputs.default_peak_bytes();
        };
        let (w, h, c) = usize3(i);
        regularized_peak_bytes(w, h, c, req.psf.is_some())
            .saturating_add(io_bytes(inputs, i.samples()))
    }

    fn run(req: RegularizedRequest, ctx: &mut OpCtx<'_>) -> Result<RegularizedResponse, ApiError> {
        let psf = req.psf.as_ref().map(|p| p.to_psf()).transpose()?;
        let lambda = RegularizedRequest::LAMBDA.check(req.lambda.unwrap_or(0.01))?;
        let max_iterations =
            RegularizedRequest::MAX_ITERATIONS.check(req.max_iterations.unwrap_or(500))?;
        let tolerance = RegularizedRequest::TOLERANCE.check(req.tolerance.unwrap_or(1e-4))?;
        let params = RegularizedParams {
            lambda,
            regularizer: match req.regularizer.unwrap_or(RegularizerName::Gradient) {
                RegularizerName::Gradient => Regularizer::Gradient,
                RegularizerName::Identity => Regularizer::Identity,
            },
            max_iterations,
            tolerance,
        };
        let img = ctx.decode("image", &req.image)?;
        let weights = match &req.weights {
            Some(w) => {
                let w = ctx.decode("weights", w)?;
                if w.dims() != img.dims() {
                    return Err(ApiError::invalid(
                        "weights",
                        format!(
                            "must be the size of image ({}x{}), got {}x{}",
                            img.width(),
                            img.height(),
                            w.width(),
                            w.height()
                        ),
                    ));
                }
                Some(w)
            }
            None => None,
        };
        let r = ctx.kernel(|stop| {
            restore_regularized(&img, weights.as_ref(), psf.as_ref(), &params, stop)
        })?;
        Ok(RegularizedResponse {
            image: ctx.main_image("image", &r.image, ImageKind::Unit)?,
            iterations: r.iterations,
            residual: r.residual,
            converged: r.converged,
        })
    }
}

impl RegularizedRequest {
    const LAMBDA: FieldLimit = FieldLimit::number("lambda", LAMBDA);
    const MAX_ITERATIONS: FieldLimit = FieldLimit::number("max_iterations", MAX_ITERATIONS);
    const TOLERANCE: FieldLimit = FieldLimit::number("tolerance", TOLERANCE);
}

impl Limited for RegularizedRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::LAMBDA, Self::MAX_ITERATIONS, Self::TOLERANCE];
}

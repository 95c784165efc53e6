//! `POST /v1/restore/deconvolve`.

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
use crate::kernels::restore::deconvolve::{BALANCE, ITERATIONS};
use crate::kernels::restore::deconvolve::{Psf, peak_bytes as deconvolve_peak_bytes};
use crate::kernels::restore::{DeconvolveMethod, DeconvolveParams, EdgeTaper, deconvolve};

/// Deconvolution method.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum DeconvolveMethodName {
    /// `conj(H) Y / (|H|^2 + balance)`.
    Wiener,
    /// Identity regulariser (same closed form as a scalar-NSR Wiener filter).
    Tikhonov,
    /// `conj(H) Y / (|H|^2 + balance (|Dx|^2 + |Dy|^2))`.
    Gradient,
    /// Richardson-Lucy iterations.
    RichardsonLucy,
}

/// Border handling.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum TaperName {
    /// Mirror margin blended toward the mean, so the periodic model does not ring.
    Reflect,
    /// The image is taken as periodic.
    None,
}

/// Deconvolution request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DeconvolveRequest {
    /// The blurred image (every channel).
    pub image: ImageInput,
    /// The known PSF: kernel rows `[[...], ...]`, or `{"kind": "gaussian", "sigma"}`,
    /// `{"kind": "motion", "length", "angle"}`, `{"kind": "kernel", "kernel": rows}`.
    pub psf: PsfSpec,
    /// Method (default `wiener`).
    #[serde(default)]
    pub method: Option<DeconvolveMethodName>,
    /// Regularisation weight of wiener/tikhonov/gradient (default 0.01).
    #[serde(default)]
    pub balance: Option<f32>,
    /// Richardson-Lucy iterations (default 30).
    #[serde(default)]
    pub iterations: Option<usize>,
    /// Border handling (default `reflect`).
    #[serde(default)]
    pub taper: Option<TaperName>,
    /// Clip the result to [0, 1] (default false).
    #[serde(default)]
    pub clip: Option<bool>,
}

/// Deconvolution answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct DeconvolveResponse {
    /// The restored image (default `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Deconvolve;

impl Operation for Deconvolve {
    type Request = DeconvolveRequest;
    type Response = DeconvolveResponse;
    const PATH: &'static str = "/v1/restore/deconvolve";
    const SUMMARY: &'static str =
        "Non-blind deconvolution: Wiener, Tikhonov, gradient-regularised, Richardson-Lucy";
    const DESCRIPTION: &'static str = "Known PSF (kernel rows, or an object: gaussian, motion or explicit kernel; centre at (kw/2, kh/2), normalised to unit sum). Closed forms in the Fourier domain on an edge-tapered periodic canvas.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "psf": {"kind": "gaussian", "sigma": 2.0}, "method": "wiener", "balance": 0.01})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<DeconvolveRequest>(), limits::of::<PsfObject>()]
    }

    /// The kernel's own estimate ([`crate::kernels::restore::deconvolve::peak_bytes`]: OTF,
    /// filter, canvas spectra) plus the input and the answer.
    fn peak_bytes(req: &DeconvolveRequest, inputs: &Inputs) -> u64 {
        let Some(i) = inputs.get("image") else {
            return inputs.default_peak_bytes();
        };
        // An invalid PSF is refused by `run`; any small one gives the estimate meanwhile.
        let psf = req.psf.to_psf().unwrap_or(Psf::Gaussian { sigma: 1.0 });
        let params = DeconvolveParams {
            method: match req.method.unwrap_or(DeconvolveMethodName::Wiener) {
                DeconvolveMethodName::Wiener => DeconvolveMethod::Wiener,
                DeconvolveMethodName::Tikhonov => DeconvolveMethod::Tikhonov,
                DeconvolveMethodName::Gradient => DeconvolveMethod::Gradient,
                DeconvolveMethodName::RichardsonLucy => DeconvolveMethod::RichardsonLucy,
            },
            taper: match req.taper.unwrap_or(TaperName::Reflect) {
                TaperName::Reflect => EdgeTaper::Reflect,
                TaperName::None => EdgeTaper::None,
            },
            ..DeconvolveParams::default()
        };
        let (w, h, c) = usize3(i);
        deconvolve_peak_bytes(w, h, c, &psf, &params).saturating_add(io_bytes(inputs, i.samples()))
    }

    fn run(req: DeconvolveRequest, ctx: &mut OpCtx<'_>) -> Result<DeconvolveResponse, ApiError> {
        let psf = req.psf.to_psf()?;
        let method = match req.method.unwrap_or(DeconvolveMethodName::Wiener) {
            DeconvolveMethodName::Wiener => DeconvolveMethod::Wiener,
            DeconvolveMethodName::Tikhonov => DeconvolveMethod::Tikhonov,
            DeconvolveMethodName::Gradient => DeconvolveMethod::Gradient,
            DeconvolveMethodName::RichardsonLucy => DeconvolveMethod::RichardsonLucy,
        };
        let balance = DeconvolveRequest::BALANCE.check(req.balance.unwrap_or(0.01))?;
        if req.iterations.is_some() && method != DeconvolveMethod::RichardsonLucy {
            return Err(ApiError::invalid(
                "iterations",
                "applies only with method \"richardson-lucy\"",
            ));
        }
        let iterations = DeconvolveRequest::ITERATIONS.check(req.iterations.unwrap_or(30))?;
        let params = DeconvolveParams {
            method,
            balance,
            iterations,
            taper: match req.taper.unwrap_or(TaperName::Reflect) {
                TaperName::Reflect => EdgeTaper::Reflect,
                TaperName::None => EdgeTaper::None,
            },
            clip: req.clip.unwrap_or(false),
        };
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|stop| deconvolve(&img, &psf, &params, stop))?;
        Ok(DeconvolveResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

impl DeconvolveRequest {
    const BALANCE: FieldLimit = FieldLimit::number("balance", BALANCE);
    const ITERATIONS: FieldLimit = FieldLimit::number("iterations", ITERATIONS);
}

impl Limited for DeconvolveRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::BALANCE, Self::ITERATIONS];
}

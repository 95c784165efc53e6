//! `POST /v1/fourier/spectrum`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{OpCtx, Operation};
use crate::kernels::fourier::{SpectrumParams, spectrum};

/// Spectrum request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SpectrumRequest {
    /// The image (every channel is transformed).
    pub image: ImageInput,
    /// `fftshift` the outputs so the zero frequency is at (W/2, H/2) (default true).
    #[serde(default)]
    pub shift: Option<bool>,
}

/// Spectrum answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct SpectrumResponse {
    /// Display image `log(1 + |F|)` scaled to [0, 1] per channel (default `png`).
    pub log_image: ImageOutput,
    /// `|F(u, v)|` with `F = 1/(WH) sum x exp(-2 pi j (ux/W + vy/H))`, so the DC term is the
    /// mean (default `raw`).
    pub magnitude: ImageOutput,
    /// `arg F` in radians, (-pi, pi] (default `raw`).
    pub phase: ImageOutput,
    /// Whether the planes are `fftshift`ed.
    pub shifted: bool,
}

/// The operation.
pub struct Spectrum;

impl Operation for Spectrum {
    type Request = SpectrumRequest;
    type Response = SpectrumResponse;
    const PATH: &'static str = "/v1/fourier/spectrum";
    const SUMMARY: &'static str = "Fourier magnitude, phase and log display image";
    const DESCRIPTION: &'static str = "Normalised 2-D DFT F = fft2(x) / (W H) per channel (within 1e-4 of numpy); magnitude[0,0] is the mean when unshifted. Frequencies in cycles per pixel, column u = u/W (numpy fftfreq).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "shift": true})
    }

    fn run(req: SpectrumRequest, ctx: &mut OpCtx<'_>) -> Result<SpectrumResponse, ApiError> {
        let params = SpectrumParams {
            shift: req.shift.unwrap_or(true),
            log_image: true,
        };
        let img = ctx.decode("image", &req.image)?;
        let s = ctx.kernel(|_| spectrum(&img, &params))?;
        let log = s.log_image.as_ref().expect("log image requested");
        Ok(SpectrumResponse {
            log_image: ctx.main_image("log_image", log, ImageKind::Unit)?,
            magnitude: ctx.image("magnitude", &s.magnitude, ImageKind::Field)?,
            phase: ctx.image("phase", &s.phase, ImageKind::Field)?,
            shifted: s.shifted,
        })
    }
}

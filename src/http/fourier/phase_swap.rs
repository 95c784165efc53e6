//! `POST /v1/fourier/phase-swap`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::fourier::peak_bytes as fourier_peak_bytes;
use crate::kernels::fourier::phase_swap;

/// Phase-swap request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PhaseSwapRequest {
    /// First image.
    pub image: ImageInput,
    /// Second image, same size and channels.
    pub other: ImageInput,
}

/// Phase-swap answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct PhaseSwapResponse {
    /// Magnitude of `image` with the phase of `other` (default `png`).
    pub image: ImageOutput,
    /// Magnitude of `other` with the phase of `image` (default `png`).
    pub other: ImageOutput,
}

/// The operation.
pub struct PhaseSwap;

impl Operation for PhaseSwap {
    type Request = PhaseSwapRequest;
    type Response = PhaseSwapResponse;
    const PATH: &'static str = "/v1/fourier/phase-swap";
    const SUMMARY: &'static str = "Swap Fourier phases between two images";
    const DESCRIPTION: &'static str =
        "Returns IDFT(|A| e^{j arg B}) and IDFT(|B| e^{j arg A}) per channel (real parts).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "other": examples::texture()})
    }

    /// The Fourier estimate ([`crate::kernels::fourier::peak_bytes`]: spectra, shifted copies,
    /// transfer function) on the largest input, plus the inputs and the answer.
    fn peak_bytes(_req: &Self::Request, inputs: &Inputs) -> u64 {
        let l = inputs.largest();
        let (w, h, c) = usize3(l);
        fourier_peak_bytes(w, h, c).saturating_add(io_bytes(inputs, l.samples() * 2))
    }

    fn run(req: PhaseSwapRequest, ctx: &mut OpCtx<'_>) -> Result<PhaseSwapResponse, ApiError> {
        let a = ctx.decode("image", &req.image)?;
        let b = ctx.decode("other", &req.other)?;
        if a.dims() != b.dims() || a.channels() != b.channels() {
            return Err(ApiError::invalid(
                "other",
                format!(
                    "must be the size of image ({}x{}x{}), got {}x{}x{}",
                    a.width(),
                    a.height(),
                    a.channels(),
                    b.width(),
                    b.height(),
                    b.channels()
                ),
            ));
        }
        let (ab, ba) = ctx.kernel(|_| phase_swap(&a, &b))?;
        Ok(PhaseSwapResponse {
            image: ctx.main_image("image", &ab, ImageKind::Unit)?,
            other: ctx.image("other", &ba, ImageKind::Unit)?,
        })
    }
}

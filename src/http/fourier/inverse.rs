//! `POST /v1/fourier/inverse`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::fourier::peak_bytes as fourier_peak_bytes;
use crate::kernels::fourier::{SpectrumInput, inverse};

/// Inverse-transform request: either `magnitude` + `phase`, or `spectrum`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InverseRequest {
    /// `|F|` as returned by `/v1/fourier/spectrum` (send `raw` or `pfm` to keep precision).
    #[serde(default)]
    pub magnitude: Option<ImageInput>,
    /// `arg F` in radians, same size and channels as `magnitude`.
    #[serde(default)]
    pub phase: Option<ImageInput>,
    /// Raw complex spectrum: channels (re, im) per plane (2k channels for k planes).
    #[serde(default)]
    pub spectrum: Option<ImageInput>,
    /// The planes are `fftshift`ed (default false, as `/v1/fourier/spectrum` returns them by
    /// default: DC at [0, 0]).
    #[serde(default)]
    pub shifted: Option<bool>,
}

/// Inverse-transform answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct InverseResponse {
    /// `real(sum F exp(+2 pi j (ux/W + vy/H)))` per plane (default `png`; ask `raw` for floats).
    pub image: ImageOutput,
}

/// The operation.
pub struct Inverse;

impl Operation for Inverse {
    type Request = InverseRequest;
    type Response = InverseResponse;
    const PATH: &'static str = "/v1/fourier/inverse";
    const SUMMARY: &'static str = "Inverse DFT from magnitude + phase or a raw complex spectrum";
    const DESCRIPTION: &'static str = "Undoes /v1/fourier/spectrum (same normalisation: the inverse has no 1/(WH) factor); round trip within 1e-5 with raw encodings.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"magnitude": examples::raw(8, 8, 1, |x, y, _| if (x, y) == (4, 4) { 0.5 } else { 0.01 }), "phase": examples::raw(8, 8, 1, |x, y, _| 0.1 * (x as f32 - y as f32)), "shifted": true, "encoding": "raw"})
    }

    /// The Fourier estimate ([`crate::kernels::fourier::peak_bytes`]: spectra, shifted copies,
    /// transfer function) on the largest input, plus the inputs and the answer.
    fn peak_bytes(_req: &Self::Request, inputs: &Inputs) -> u64 {
        let l = inputs.largest();
        let (w, h, c) = usize3(l);
        fourier_peak_bytes(w, h, c).saturating_add(io_bytes(inputs, l.samples() * 2))
    }

    fn run(req: InverseRequest, ctx: &mut OpCtx<'_>) -> Result<InverseResponse, ApiError> {
        let shifted = req.shifted.unwrap_or(false);
        let out = match (&req.magnitude, &req.phase, &req.spectrum) {
            (Some(m), Some(p), None) => {
                let m = ctx.decode("magnitude", m)?;
                let p = ctx.decode("phase", p)?;
                ctx.kernel(|_| {
                    inverse(
                        SpectrumInput::Polar {
                            magnitude: &m,
                            phase: &p,
                        },
                        shifted,
                    )
                })?
            }
            (None, None, Some(s)) => {
                let s = ctx.decode("spectrum", s)?;
                ctx.kernel(|_| inverse(SpectrumInput::Complex(&s), shifted))?
            }
            (None, None, None) => {
                return Err(ApiError::invalid(
                    "spectrum",
                    "give either magnitude and phase, or spectrum",
                ));
            }
            (_, _, Some(_)) => {
                return Err(ApiError::invalid(
                    "spectrum",
                    "cannot be combined with magnitude/phase",
                ));
            }
            (None, _, None) => {
                return Err(ApiError::invalid("magnitude", "is required with phase"));
            }
            (_, None, None) => {
                return Err(ApiError::invalid("phase", "is required with magnitude"));
            }
        };
        Ok(InverseResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

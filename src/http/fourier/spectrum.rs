//! `POST /v1/fourier/spectrum`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::fourier::peak_bytes as fourier_peak_bytes;
use crate::kernels::fourier::{SpectrumParams, spectrum};

/// Spectrum request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SpectrumRequest {
    /// The image (every channel is transformed).
    pub image: ImageInput,
    /// `fftshift` the outputs so the zero frequency is at (W/2, H/2) (default false: DC at
    /// [0, 0], NumPy's `fft2` layout).
    #[serde(default)]
    pub shift: Option<bool>,
    /// Also return `log_image`, the log-magnitude picture for display (default true). With
    /// `false` it is left out and `Accept: image/png` answers with `magnitude` as a picture.
    #[serde(default)]
    pub log: Option<bool>,
    /// Which planes to return (default all: `magnitude`, `phase` and, unless `log: false`,
    /// `log_image`). Planes left out are neither computed when avoidable nor encoded; a 1024 x
    /// 1024 raw plane costs about as much to encode as the transform. The main image is the
    /// first present of `log_image`, `magnitude`, `phase`.
    #[serde(default)]
    pub outputs: Option<Vec<SpectrumOutput>>,
}

/// A plane of the spectrum answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SpectrumOutput {
    /// `magnitude`.
    Magnitude,
    /// `phase`.
    Phase,
    /// `log_image` (also needs `log` not `false`).
    LogImage,
}

/// Spectrum answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct SpectrumResponse {
    /// Display image `log(1 + W H |F|)` divided by its maximum per channel, in [0, 1] (default
    /// `png`; the main image). `W H |F|` is the unnormalised magnitude, NumPy's
    /// `abs(fft2(x))`: `log(1 + |F|)` of the normalised one would be nearly black. Absent with
    /// `log: false`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_image: Option<ImageOutput>,
    /// `|F(u, v)|` with `F = 1/(WH) sum x exp(-2 pi j (ux/W + vy/H))`, so the DC term is the
    /// mean (default `raw`). Absent when `outputs` leaves it out.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub magnitude: Option<ImageOutput>,
    /// `arg F` in radians, (-pi, pi] (default `raw`). Absent when `outputs` leaves it out.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase: Option<ImageOutput>,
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
    const DESCRIPTION: &'static str = "Normalised 2-D DFT F = fft2(x) / (W H) per channel (within 1e-4 of numpy); by default DC is at [0, 0], so magnitude[0,0] is the mean; `shift: true` moves it to (W/2, H/2). Frequencies in cycles per pixel, column u = u/W (numpy fftfreq). The main image is `log_image`, log(1 + W H |F|) over its maximum per channel; with `log: false` it is `magnitude`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "shift": true, "log": true})
    }

    /// The Fourier estimate ([`crate::kernels::fourier::peak_bytes`]: spectra, shifted copies,
    /// transfer function) on the largest input, plus the inputs and the answer.
    fn peak_bytes(_req: &Self::Request, inputs: &Inputs) -> u64 {
        let l = inputs.largest();
        let (w, h, c) = usize3(l);
        fourier_peak_bytes(w, h, c).saturating_add(io_bytes(inputs, l.samples() * 2))
    }

    fn run(req: SpectrumRequest, ctx: &mut OpCtx<'_>) -> Result<SpectrumResponse, ApiError> {
        let wants = |o: SpectrumOutput| req.outputs.as_ref().is_none_or(|l| l.contains(&o));
        if req.outputs.as_ref().is_some_and(|l| l.is_empty()) {
            return Err(ApiError::invalid(
                "outputs",
                "must name at least one of magnitude, phase, log_image",
            ));
        }
        let log = req.log.unwrap_or(true);
        if !log
            && req
                .outputs
                .as_ref()
                .is_some_and(|l| l == &[SpectrumOutput::LogImage])
        {
            return Err(ApiError::invalid(
                "outputs",
                "asks only for log_image, which log: false leaves out",
            ));
        }
        let params = SpectrumParams {
            shift: req.shift.unwrap_or(false),
            log_image: log && wants(SpectrumOutput::LogImage),
            phase: wants(SpectrumOutput::Phase),
        };
        let img = ctx.decode("image", &req.image)?;
        let s = ctx.kernel(|_| spectrum(&img, &params))?;
        let mut main_left = true;
        let mut out = |ctx: &mut OpCtx<'_>, field: &str, img: &crate::kernels::Image, kind| {
            if std::mem::take(&mut main_left) {
                ctx.main_image(field, img, kind)
            } else {
                ctx.image(field, img, kind)
            }
        };
        let log_image = match &s.log_image {
            Some(l) => Some(out(ctx, "log_image", l, ImageKind::Unit)?),
            None => None,
        };
        let magnitude = if wants(SpectrumOutput::Magnitude) {
            Some(out(ctx, "magnitude", &s.magnitude, ImageKind::Field)?)
        } else {
            None
        };
        let phase = match &s.phase {
            Some(p) => Some(out(ctx, "phase", p, ImageKind::Field)?),
            None => None,
        };
        Ok(SpectrumResponse {
            log_image,
            magnitude,
            phase,
            shifted: s.shifted,
        })
    }
}

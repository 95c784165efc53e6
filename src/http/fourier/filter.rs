//! `POST /v1/fourier/filter`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::fourier::peak_bytes as fourier_peak_bytes;
use crate::kernels::fourier::{
    FREQUENCY, FilterKind, FilterParams, FrequencyUnit, MAX_NOTCHES, ORDER, Profile, check_band,
    filter,
};

/// Transfer function.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FourierFilterKind {
    /// Keeps radii below `cutoff`.
    Lowpass,
    /// `1 - lowpass(cutoff)`.
    Highpass,
    /// Keeps `low <= r <= high`.
    Bandpass,
    /// `1 - bandpass`.
    Bandstop,
    /// Rejects discs of `radius` around each of `points` and its mirror.
    Notch,
    /// Multiplies by the `mask` image.
    Mask,
}

/// Radial profile.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FourierFilterProfile {
    /// Hard cut.
    Ideal,
    /// `exp(-r^2 / (2 c^2))`.
    Gaussian,
    /// `1 / (1 + (r/c)^(2 order))`.
    Butterworth,
}

/// Unit of cutoffs, notch points and radius.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FourierFilterUnit {
    /// Cycles per pixel (Nyquist = 0.5).
    CyclesPerPixel,
    /// Fraction of Nyquist (1 = 0.5 cycles per pixel).
    Nyquist,
}

/// Fourier filter request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FilterRequest {
    /// The image (every channel is filtered; the image is taken as periodic).
    pub image: ImageInput,
    /// Transfer function.
    pub kind: FourierFilterKind,
    /// Profile of radial and notch filters (default `gaussian`).
    #[serde(default)]
    pub profile: Option<FourierFilterProfile>,
    /// Butterworth order (default 2).
    #[serde(default)]
    pub order: Option<u32>,
    /// Unit of frequencies (default `cycles-per-pixel`).
    #[serde(default)]
    pub unit: Option<FourierFilterUnit>,
    /// Cutoff radius of `lowpass`/`highpass`.
    #[serde(default)]
    pub cutoff: Option<f32>,
    /// Lower edge of `bandpass`/`bandstop`.
    #[serde(default)]
    pub low: Option<f32>,
    /// Upper edge of `bandpass`/`bandstop` (> low).
    #[serde(default)]
    pub high: Option<f32>,
    /// Notch frequencies `[fu, fv]` (horizontal, vertical).
    #[serde(default)]
    pub points: Option<Vec<[f32; 2]>>,
    /// Notch radius.
    #[serde(default)]
    pub radius: Option<f32>,
    /// `mask` transfer function: one channel of the image's size.
    #[serde(default)]
    pub mask: Option<ImageInput>,
    /// The mask is laid out `fftshift`ed, DC at (W/2, H/2) (default true).
    #[serde(default)]
    pub mask_centred: Option<bool>,
}

/// Fourier filter answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct FilterResponse {
    /// The filtered image (default `png`; `raw` keeps negative values of high-pass output).
    pub image: ImageOutput,
}

/// The operation.
pub struct Filter;

fn need(field: &'static str, v: Option<f32>) -> Result<f32, ApiError> {
    v.ok_or_else(|| ApiError::invalid(field, "is required for this kind"))
}

impl Operation for Filter {
    type Request = FilterRequest;
    type Response = FilterResponse;
    const PATH: &'static str = "/v1/fourier/filter";
    const SUMMARY: &'static str =
        "Fourier-domain low/high/band-pass (ideal, Gaussian, Butterworth), notch or custom mask";
    const DESCRIPTION: &'static str = "real(IDFT(H . DFT(x))) per channel. Radius r = sqrt(fu^2 + fv^2) in cycles per pixel (numpy fftfreq), or as a fraction of Nyquist with unit=nyquist. Gaussian cutoff = the frequency-domain standard deviation; Butterworth H(c) = 1/2. A field the kind does not use (cutoff, low/high, points/radius, mask/mask_centred) is refused with a 422.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "kind": "lowpass", "profile": "butterworth", "order": 2, "cutoff": 0.1})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<FilterRequest>()]
    }

    /// The Fourier estimate ([`crate::kernels::fourier::peak_bytes`]: spectra, shifted copies,
    /// transfer function) on the largest input, plus the inputs and the answer.
    fn peak_bytes(_req: &Self::Request, inputs: &Inputs) -> u64 {
        let l = inputs.largest();
        let (w, h, c) = usize3(l);
        fourier_peak_bytes(w, h, c).saturating_add(io_bytes(inputs, l.samples() * 2))
    }

    fn run(req: FilterRequest, ctx: &mut OpCtx<'_>) -> Result<FilterResponse, ApiError> {
        // Every given number is checked, also those this kind or profile does not use.
        FilterRequest::ORDER.check_opt(req.order)?;
        for (limit, v) in [
            (FilterRequest::CUTOFF, req.cutoff),
            (FilterRequest::LOW, req.low),
            (FilterRequest::HIGH, req.high),
            (FilterRequest::RADIUS, req.radius),
        ] {
            limit.check_opt(v)?;
        }
        if let Some(p) = &req.points {
            FilterRequest::POINTS.check_len(p.len())?;
        }
        let profile = match req.profile.unwrap_or(FourierFilterProfile::Gaussian) {
            FourierFilterProfile::Ideal => Profile::Ideal,
            FourierFilterProfile::Gaussian => Profile::Gaussian,
            FourierFilterProfile::Butterworth => Profile::Butterworth(req.order.unwrap_or(2)),
        };
        if req.order.is_some() && !matches!(profile, Profile::Butterworth(_)) {
            return Err(ApiError::invalid(
                "order",
                "applies only to profile \"butterworth\"",
            ));
        }
        let unit = match req.unit.unwrap_or(FourierFilterUnit::CyclesPerPixel) {
            FourierFilterUnit::CyclesPerPixel => FrequencyUnit::CyclesPerPixel,
            FourierFilterUnit::Nyquist => FrequencyUnit::Nyquist,
        };
        // A field the kind does not use is refused, not ignored: a client that sends it
        // believes it has an effect.
        use FourierFilterKind as K;
        for (field, given, kinds, named) in [
            (
                "cutoff",
                req.cutoff.is_some(),
                &[K::Lowpass, K::Highpass][..],
                "lowpass, highpass",
            ),
            (
                "low",
                req.low.is_some(),
                &[K::Bandpass, K::Bandstop][..],
                "bandpass, bandstop",
            ),
            (
                "high",
                req.high.is_some(),
                &[K::Bandpass, K::Bandstop][..],
                "bandpass, bandstop",
            ),
            ("points", req.points.is_some(), &[K::Notch][..], "notch"),
            ("radius", req.radius.is_some(), &[K::Notch][..], "notch"),
            ("mask", req.mask.is_some(), &[K::Mask][..], "mask"),
            (
                "mask_centred",
                req.mask_centred.is_some(),
                &[K::Mask][..],
                "mask",
            ),
        ] {
            if given && !kinds.contains(&req.kind) {
                return Err(ApiError::invalid(
                    field,
                    format!("applies only to kind {named}"),
                ));
            }
        }
        let kind = match req.kind {
            FourierFilterKind::Lowpass => FilterKind::LowPass {
                cutoff: need("cutoff", req.cutoff)?,
            },
            FourierFilterKind::Highpass => FilterKind::HighPass {
                cutoff: need("cutoff", req.cutoff)?,
            },
            FourierFilterKind::Bandpass | FourierFilterKind::Bandstop => {
                let (low, high) = (need("low", req.low)?, need("high", req.high)?);
                // Cross-field: the band's edges in order.
                check_band(low, high)?;
                if req.kind == FourierFilterKind::Bandpass {
                    FilterKind::BandPass { low, high }
                } else {
                    FilterKind::BandStop { low, high }
                }
            }
            FourierFilterKind::Notch => {
                let points = req
                    .points
                    .clone()
                    .ok_or_else(|| ApiError::invalid("points", "is required for kind notch"))?;
                if points.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(ApiError::invalid("points", "must be finite"));
                }
                FilterKind::Notch {
                    points: points.iter().map(|p| (p[0], p[1])).collect(),
                    radius: need("radius", req.radius)?,
                }
            }
            FourierFilterKind::Mask => {
                let m = req
                    .mask
                    .as_ref()
                    .ok_or_else(|| ApiError::invalid("mask", "is required for kind mask"))?;
                let mask = ctx.decode("mask", m)?;
                FilterKind::Mask {
                    mask,
                    centred: req.mask_centred.unwrap_or(true),
                }
            }
        };
        let params = FilterParams {
            kind,
            profile,
            unit,
        };
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|_| filter(&img, &params))?;
        Ok(FilterResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

impl FilterRequest {
    const ORDER: FieldLimit = FieldLimit::number("order", ORDER);
    const CUTOFF: FieldLimit = FieldLimit::number("cutoff", FREQUENCY);
    const LOW: FieldLimit = FieldLimit::number("low", FREQUENCY);
    const HIGH: FieldLimit = FieldLimit::number("high", FREQUENCY);
    const RADIUS: FieldLimit = FieldLimit::number("radius", FREQUENCY);
    const POINTS: FieldLimit = FieldLimit::items("points", 1, MAX_NOTCHES);
}

impl Limited for FilterRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::ORDER,
        Self::CUTOFF,
        Self::LOW,
        Self::HIGH,
        Self::RADIUS,
        Self::POINTS,
    ];
}

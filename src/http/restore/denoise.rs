//! `POST /v1/restore/denoise`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::Image;
use crate::kernels::filter::bilateral::{SIGMA_RANGE, SIGMA_SPACE};
use crate::kernels::filter::{BilateralMethod, BilateralParams, bilateral};
use crate::kernels::restore::denoise::{LEVELS, RADIUS, SIGMA, estimate_sigma};
use crate::kernels::restore::{
    DenoiseMethod, DenoiseParams, Shrink, Thresholding, Wavelet, denoise,
};

/// Denoising method.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum DenoiseMethodName {
    /// Gaussian pixel prior, closed-form MAP with local mean/variance (local Wiener).
    Prior,
    /// Wavelet shrinkage (scikit-image denoise_wavelet).
    Wavelet,
    /// Bilateral filter (`sigma_space`; range sigma `sigma_range`, default 2 x the noise sigma).
    Bilateral,
    /// The built-in `denoise` CNN (DnCNN-style residual network, blind over sigma 0 to 0.2;
    /// each channel denoised as a gray image; the mean over the rotations its metadata
    /// declares (4: 0, 90, 180, 270 degrees), as `/v1/infer/denoise`). Takes no other option than `clip`.
    Cnn,
}

/// Wavelet family.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum WaveletName {
    /// Haar.
    Haar,
    /// Haar (Daubechies 1).
    Db1,
    /// Daubechies 2.
    Db2,
    /// Daubechies 3.
    Db3,
    /// Daubechies 4.
    Db4,
}

/// Threshold rule.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ShrinkName {
    /// One threshold per subband, sigma^2 / sqrt(max(var(d) - sigma^2, eps)).
    Bayes,
    /// Universal threshold sigma sqrt(2 ln N).
    Visu,
}

/// Soft or hard thresholding.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ThresholdingName {
    /// sign(d) max(|d| - T, 0).
    Soft,
    /// d where |d| > T.
    Hard,
}

/// Denoising request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DenoiseRequest {
    /// The noisy image (every channel, each with its own noise estimate).
    pub image: ImageInput,
    /// Method.
    pub method: DenoiseMethodName,
    /// Noise standard deviation in sample units (default: MAD / 0.6745 of the finest diagonal
    /// wavelet subband).
    #[serde(default)]
    pub sigma: Option<f32>,
    /// `prior`: window radius in pixels (0 = global statistics; default 3).
    #[serde(default)]
    pub radius: Option<usize>,
    /// `wavelet`: family (default `db1`).
    #[serde(default)]
    pub wavelet: Option<WaveletName>,
    /// `wavelet`: levels, at most the wavelet's max_level of the image (default scikit-image's
    /// max(max_level - 3, 1)).
    #[serde(default)]
    pub levels: Option<usize>,
    /// `wavelet`: threshold rule (default `bayes`).
    #[serde(default)]
    pub shrink: Option<ShrinkName>,
    /// `wavelet`: soft or hard (default `soft`).
    #[serde(default)]
    pub thresholding: Option<ThresholdingName>,
    /// `bilateral`: spatial standard deviation in pixels (default 3).
    #[serde(default)]
    pub sigma_space: Option<f32>,
    /// `bilateral`: range standard deviation in sample units (default 2 x sigma).
    #[serde(default)]
    pub sigma_range: Option<f32>,
    /// Clip to [0, 1] (inputs without negative samples) or [-1, 1] (default true).
    #[serde(default)]
    pub clip: Option<bool>,
}

/// Denoising answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct DenoiseResponse {
    /// The denoised image (default `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Denoise;

impl Operation for Denoise {
    type Request = DenoiseRequest;
    type Response = DenoiseResponse;
    const PATH: &'static str = "/v1/restore/denoise";
    const SUMMARY: &'static str =
        "Gaussian-noise denoising: pixel prior (MAP), wavelet shrinkage, bilateral or a CNN";
    const DESCRIPTION: &'static str = "wavelet: PyWavelets-symmetric DWT (Haar, db2-db4), BayesShrink or VisuShrink, as skimage.restoration.denoise_wavelet. prior: x = (sp^2 y + s^2 mu) / (sp^2 + s^2) with local mean/variance. cnn: the built-in `denoise` model (DnCNN-style, predicts the noise; blind over sigma 0 to 0.2, trained by training/train.py), self-ensembled as its metadata declares (mean of its answers to the 4 rotations of the image, each turned back).";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "method": "wavelet", "sigma": 0.05})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<DenoiseRequest>()]
    }

    fn run(req: DenoiseRequest, ctx: &mut OpCtx<'_>) -> Result<DenoiseResponse, ApiError> {
        // Every given number is checked, also those this method does not use.
        DenoiseRequest::SIGMA.check_opt(req.sigma)?;
        DenoiseRequest::RADIUS.check_opt(req.radius)?;
        DenoiseRequest::LEVELS.check_opt(req.levels)?;
        DenoiseRequest::SIGMA_SPACE.check_opt(req.sigma_space)?;
        DenoiseRequest::SIGMA_RANGE.check_opt(req.sigma_range)?;
        if req.method != DenoiseMethodName::Bilateral {
            for (field, given) in [
                ("sigma_space", req.sigma_space.is_some()),
                ("sigma_range", req.sigma_range.is_some()),
            ] {
                if given {
                    return Err(ApiError::invalid(
                        field,
                        "applies only to method \"bilateral\"",
                    ));
                }
            }
        }
        if req.method == DenoiseMethodName::Bilateral {
            return run_bilateral(&req, ctx);
        }
        if req.method == DenoiseMethodName::Cnn {
            return run_cnn(&req, ctx);
        }
        let wavelet_only = req.wavelet.is_some()
            || req.levels.is_some()
            || req.shrink.is_some()
            || req.thresholding.is_some();
        let method = match req.method {
            DenoiseMethodName::Prior => {
                if wavelet_only {
                    return Err(ApiError::invalid(
                        "method",
                        "wavelet, levels, shrink and thresholding apply only to method \"wavelet\"",
                    ));
                }
                DenoiseMethod::Prior {
                    radius: req.radius.unwrap_or(3),
                }
            }
            DenoiseMethodName::Bilateral | DenoiseMethodName::Cnn => {
                unreachable!("handled above")
            }
            DenoiseMethodName::Wavelet => {
                if req.radius.is_some() {
                    return Err(ApiError::invalid(
                        "radius",
                        "applies only to method \"prior\"",
                    ));
                }
                DenoiseMethod::Wavelet {
                    wavelet: match req.wavelet.unwrap_or(WaveletName::Db1) {
                        WaveletName::Haar | WaveletName::Db1 => Wavelet::Haar,
                        WaveletName::Db2 => Wavelet::Db2,
                        WaveletName::Db3 => Wavelet::Db3,
                        WaveletName::Db4 => Wavelet::Db4,
                    },
                    levels: req.levels,
                    shrink: match req.shrink.unwrap_or(ShrinkName::Bayes) {
                        ShrinkName::Bayes => Shrink::Bayes,
                        ShrinkName::Visu => Shrink::Visu,
                    },
                    thresholding: match req.thresholding.unwrap_or(ThresholdingName::Soft) {
                        ThresholdingName::Soft => Thresholding::Soft,
                        ThresholdingName::Hard => Thresholding::Hard,
                    },
                }
            }
        };
        let params = DenoiseParams {
            method,
            sigma: req.sigma,
            clip: req.clip.unwrap_or(true),
        };
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|stop| denoise(&img, &params, stop))?;
        Ok(DenoiseResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

/// `method: bilateral`: the exact bilateral filter with the range sigma tied to the noise level.
fn run_bilateral(req: &DenoiseRequest, ctx: &mut OpCtx<'_>) -> Result<DenoiseResponse, ApiError> {
    if req.wavelet.is_some()
        || req.levels.is_some()
        || req.shrink.is_some()
        || req.thresholding.is_some()
        || req.radius.is_some()
    {
        return Err(ApiError::invalid(
            "method",
            "wavelet, levels, shrink, thresholding and radius do not apply to method \"bilateral\"",
        ));
    }
    let sigma_space = req.sigma_space.unwrap_or(3.0);
    let img = ctx.decode("image", &req.image)?;
    let out = ctx.kernel(|stop| {
        let noise = match req.sigma {
            Some(s) => s,
            None => estimate_sigma(&img.to_gray_mean())?,
        };
        // The default follows the noise, kept inside the kernel's range (an estimate is unbounded).
        let sigma_range = req
            .sigma_range
            .unwrap_or((2.0 * noise).max(1e-3).min(SIGMA_RANGE.max as f32));
        let p = BilateralParams {
            sigma_space,
            sigma_range,
            diameter: None,
            method: BilateralMethod::Exact,
        };
        let out = bilateral(&img, &p, stop)?;
        Ok(if req.clip.unwrap_or(true) {
            clip_unit(out)
        } else {
            out
        })
    })?;
    Ok(DenoiseResponse {
        image: ctx.main_image("image", &out, ImageKind::Unit)?,
    })
}

/// `method: cnn`: the built-in `denoise` model on each channel (a gray image each).
fn run_cnn(req: &DenoiseRequest, ctx: &mut OpCtx<'_>) -> Result<DenoiseResponse, ApiError> {
    for (field, given) in [
        ("sigma", req.sigma.is_some()),
        ("radius", req.radius.is_some()),
        ("wavelet", req.wavelet.is_some()),
        ("levels", req.levels.is_some()),
        ("shrink", req.shrink.is_some()),
        ("thresholding", req.thresholding.is_some()),
    ] {
        if given {
            return Err(ApiError::invalid(
                field,
                "does not apply to method \"cnn\" (a blind denoiser: it needs no sigma)",
            ));
        }
    }
    let model = ctx.model("denoise").ok_or_else(|| {
        ApiError::new(
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            "the denoise model is not loaded",
        )
    })?;
    let img = ctx.decode("image", &req.image)?;
    let meta = model
        .meta()
        .cloned()
        .ok_or_else(|| ApiError::invalid("method", "the denoise model has no metadata"))?;
    let mut planes = Vec::with_capacity(img.channels());
    for plane in img.split() {
        let out = crate::http::infer::run_image_model(&model, &plane, ctx)?;
        planes.push(
            crate::infer::image::from_tensor(&out, &meta.preprocessing)
                .map_err(crate::http::infer::infer_error)?,
        );
    }
    let out = Image::merge(&planes).map_err(|e| ApiError::invalid("image", e.to_string()))?;
    let out = if req.clip.unwrap_or(true) {
        clip_unit(out)
    } else {
        out
    };
    Ok(DenoiseResponse {
        image: ctx.main_image("image", &out, ImageKind::Unit)?,
    })
}

fn clip_unit(mut img: Image) -> Image {
    let lo = if img.data().iter().any(|v| *v < 0.0) {
        -1.0
    } else {
        0.0
    };
    for v in img.data_mut() {
        *v = v.clamp(lo, 1.0);
    }
    img
}

impl DenoiseRequest {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
    const RADIUS: FieldLimit = FieldLimit::number("radius", RADIUS);
    const LEVELS: FieldLimit = FieldLimit::number("levels", LEVELS);
    const SIGMA_SPACE: FieldLimit = FieldLimit::number("sigma_space", SIGMA_SPACE);
    const SIGMA_RANGE: FieldLimit = FieldLimit::number("sigma_range", SIGMA_RANGE);
}

impl Limited for DenoiseRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::SIGMA,
        Self::RADIUS,
        Self::LEVELS,
        Self::SIGMA_SPACE,
        Self::SIGMA_RANGE,
    ];
}

//! `POST /v1/filter/pyramid` and `POST /v1/filter/pyramid/reconstruct`: Gaussian, Laplacian and
//! Haar-wavelet pyramids, and their exact inverses.
//!
//! Gaussian and Laplacian levels follow `cv2.pyrDown` / `cv2.pyrUp` (5-tap binomial,
//! BORDER_REFLECT_101, level k+1 is `ceil(w/2) x ceil(h/2)`); the Laplacian's last level is the
//! coarsest Gaussian level. The Haar pyramid is the 2-D DWT with PyWavelets' `symmetric`
//! extension, per channel; each detail level records the size of its input so the inverse is
//! exact for odd sizes too.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{Encoding, ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::AnyImage;
use crate::kernels::restore::{Wavelet, WaveletLevel, WaveletPyramid, dwt2, idwt2};
use crate::kernels::warp::pyramid::peak_bytes as pyramid_peak_bytes;
use crate::kernels::warp::pyramid::{LEVELS, MAX_LEVELS};
use crate::kernels::warp::{
    gaussian_pyramid, gaussian_pyramid8, laplacian_pyramid, reconstruct_laplacian,
};
use crate::kernels::{Image, KernelError};

/// Pyramid kinds.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PyramidKind {
    /// Blur and halve (cv2.pyrDown).
    Gaussian,
    /// G_k - pyrUp(G_{k+1}); last level G_n. Exactly invertible.
    Laplacian,
    /// Haar wavelet: approximation and horizontal / vertical / diagonal details per level.
    Haar,
}

/// Pyramid request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PyramidRequest {
    /// The image (every channel).
    pub image: ImageInput,
    /// `gaussian`, `laplacian` or `haar`.
    pub kind: PyramidKind,
    /// Gaussian / Laplacian: number of images, 1 to 16 (default 4). Haar: decomposition
    /// levels, 1 to 16 (default 3).
    #[serde(default)]
    pub levels: Option<usize>,
}

/// One Haar detail level.
#[derive(Debug, Serialize, ToSchema)]
pub struct HaarLevelOutput {
    /// Columns of this level's input.
    pub width: usize,
    /// Rows of this level's input.
    pub height: usize,
    /// Low-pass along x, high-pass along y.
    pub horizontal: ImageOutput,
    /// High-pass along x, low-pass along y.
    pub vertical: ImageOutput,
    /// High-pass along both.
    pub diagonal: ImageOutput,
}

/// Pyramid answer: `levels` for Gaussian / Laplacian (finest first), `approx` and `details`
/// (finest first) for Haar.
#[derive(Debug, Serialize, ToSchema)]
pub struct PyramidResponse {
    /// The pyramid kind.
    pub kind: PyramidKind,
    /// Gaussian (default `png`) or Laplacian (default `raw`) levels, finest first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub levels: Option<Vec<ImageOutput>>,
    /// Haar: the coarsest approximation (default `raw`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub approx: Option<ImageOutput>,
    /// Haar: detail levels, finest first (default `raw`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub details: Option<Vec<HaarLevelOutput>>,
}

fn levels_or(field: &str, v: Option<usize>, default: usize) -> Result<usize, ApiError> {
    let l = v.unwrap_or(default);
    Ok(LEVELS.check(field.to_string(), l)?)
}

/// Refuses Gaussian and Laplacian levels past the one where the image is 1 x 1: a `w x h` image
/// halves (`(n + 1) / 2`) to 1 x 1 after `ceil(log2(max(w, h)))` steps, so it has at most that
/// many levels plus one.
fn useful_levels(levels: usize, w: usize, h: usize) -> Result<(), ApiError> {
    let most = (usize::BITS - (w.max(h).max(1) - 1).leading_zeros()) as usize + 1;
    if levels > most {
        return Err(ApiError::invalid(
            "levels",
            format!(
                "a {w} x {h} image is 1 x 1 after {} halvings, so it has at most {most} levels, got {levels}",
                most - 1
            ),
        ));
    }
    Ok(())
}

/// Per-channel Haar decomposition, subbands merged back into multi-channel images.
fn haar(img: &Image, levels: usize) -> Result<(Image, Vec<WaveletLevel>), KernelError> {
    let planes = img
        .split()
        .iter()
        .map(|p| dwt2(p, Wavelet::Haar, levels))
        .collect::<Result<Vec<_>, _>>()?;
    let merge = |f: &dyn Fn(&WaveletPyramid) -> Image| {
        Image::merge(&planes.iter().map(f).collect::<Vec<_>>())
    };
    let approx = merge(&|p| p.approx.clone())?;
    let n = planes[0].levels.len();
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let l0 = &planes[0].levels[k];
        out.push(WaveletLevel {
            width: l0.width,
            height: l0.height,
            horizontal: merge(&|p| p.levels[k].horizontal.clone())?,
            vertical: merge(&|p| p.levels[k].vertical.clone())?,
            diagonal: merge(&|p| p.levels[k].diagonal.clone())?,
        });
    }
    Ok((approx, out))
}

/// The pyramid operation.
pub struct Pyramid;

impl Operation for Pyramid {
    type Request = PyramidRequest;
    type Response = PyramidResponse;
    const PATH: &'static str = "/v1/filter/pyramid";
    const SUMMARY: &'static str = "Gaussian, Laplacian or Haar-wavelet pyramid";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "kind": "laplacian", "levels": 3})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<PyramidRequest>()]
    }

    /// The pyramid's levels ([`crate::kernels::warp::pyramid::peak_bytes`]) plus the input and
    /// the answer (every level, 4/3 of the input).
    fn peak_bytes(req: &PyramidRequest, inputs: &Inputs) -> u64 {
        let Some(i) = inputs.get("image") else {
            return inputs.default_peak_bytes();
        };
        let (w, h, c) = usize3(i);
        let levels = req.levels.unwrap_or(4).clamp(1, MAX_LEVELS);
        pyramid_peak_bytes(w, h, c, levels).saturating_add(io_bytes(inputs, i.samples() * 4 / 3))
    }

    fn run(req: PyramidRequest, ctx: &mut OpCtx<'_>) -> Result<PyramidResponse, ApiError> {
        let levels = levels_or(
            "levels",
            req.levels,
            if req.kind == PyramidKind::Haar { 3 } else { 4 },
        )?;
        let img = ctx.decode_any("image", &req.image)?;
        if req.kind != PyramidKind::Haar {
            useful_levels(levels, img.width(), img.height())?;
        }
        // An 8-bit Gaussian pyramid sent as 8-bit PNGs: cv2.pyrDown's integer kernel.
        if req.kind == PyramidKind::Gaussian
            && ctx.encoding_for(ImageKind::Unit) == Encoding::Png
            && let AnyImage::U8(img8) = img
        {
            let pyr = ctx.kernel(|_| gaussian_pyramid8(img8, levels))?;
            let outs = pyr
                .into_iter()
                .enumerate()
                .map(|(i, l)| ctx.image_any(&format!("levels[{i}]"), &l.into(), ImageKind::Unit))
                .collect::<Result<Vec<_>, _>>()?;
            return Ok(PyramidResponse {
                kind: req.kind,
                levels: Some(outs),
                approx: None,
                details: None,
            });
        }
        let img = img.into_f32();
        match req.kind {
            PyramidKind::Gaussian | PyramidKind::Laplacian => {
                let (pyr, kind) = if req.kind == PyramidKind::Gaussian {
                    (
                        ctx.kernel(|_| gaussian_pyramid(&img, levels))?,
                        ImageKind::Unit,
                    )
                } else {
                    (
                        ctx.kernel(|_| laplacian_pyramid(&img, levels))?,
                        ImageKind::Field,
                    )
                };
                let outs = pyr
                    .iter()
                    .enumerate()
                    .map(|(i, l)| ctx.image(&format!("levels[{i}]"), l, kind))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok(PyramidResponse {
                    kind: req.kind,
                    levels: Some(outs),
                    approx: None,
                    details: None,
                })
            }
            PyramidKind::Haar => {
                let (approx, details) = ctx.kernel(|_| haar(&img, levels))?;
                let approx = ctx.image("approx", &approx, ImageKind::Field)?;
                let details = details
                    .iter()
                    .enumerate()
                    .map(|(i, l)| {
                        Ok(HaarLevelOutput {
                            width: l.width,
                            height: l.height,
                            horizontal: ctx.image(
                                &format!("details[{i}].horizontal"),
                                &l.horizontal,
                                ImageKind::Field,
                            )?,
                            vertical: ctx.image(
                                &format!("details[{i}].vertical"),
                                &l.vertical,
                                ImageKind::Field,
                            )?,
                            diagonal: ctx.image(
                                &format!("details[{i}].diagonal"),
                                &l.diagonal,
                                ImageKind::Field,
                            )?,
                        })
                    })
                    .collect::<Result<Vec<_>, ApiError>>()?;
                Ok(PyramidResponse {
                    kind: req.kind,
                    levels: None,
                    approx: Some(approx),
                    details: Some(details),
                })
            }
        }
    }
}

/// One Haar detail level, as input.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HaarLevelInput {
    /// Columns of this level's input (as the pyramid answer gave it); at most the pixel limit.
    #[schema(maximum = 33554432)]
    pub width: usize,
    /// Rows of this level's input; at most the pixel limit.
    #[schema(maximum = 33554432)]
    pub height: usize,
    /// Horizontal detail.
    pub horizontal: ImageInput,
    /// Vertical detail.
    pub vertical: ImageInput,
    /// Diagonal detail.
    pub diagonal: ImageInput,
}

/// Reconstruction request: `levels` for Laplacian, `approx` + `details` for Haar.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReconstructRequest {
    /// `laplacian` or `haar`.
    pub kind: PyramidKind,
    /// Laplacian levels, finest first (send them `raw` or `pfm`: they are signed).
    #[serde(default)]
    pub levels: Option<Vec<ImageInput>>,
    /// Haar approximation.
    #[serde(default)]
    pub approx: Option<ImageInput>,
    /// Haar details, finest first.
    #[serde(default)]
    pub details: Option<Vec<HaarLevelInput>>,
}

/// Reconstruction answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct ReconstructResponse {
    /// The reconstructed image (default `png`; ask for `raw` to check exactness).
    pub image: ImageOutput,
}

/// The inverse operation.
pub struct Reconstruct;

impl Operation for Reconstruct {
    type Request = ReconstructRequest;
    type Response = ReconstructResponse;
    const PATH: &'static str = "/v1/filter/pyramid/reconstruct";
    const SUMMARY: &'static str = "Exact inverse of a Laplacian or Haar pyramid";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"kind": "laplacian", "levels": [examples::raw(8, 8, 1, |x, y, _| 0.01 * (x as f32 - y as f32)), examples::raw(4, 4, 1, |_, _, _| 0.5)]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<ReconstructRequest>()]
    }

    fn run(req: ReconstructRequest, ctx: &mut OpCtx<'_>) -> Result<ReconstructResponse, ApiError> {
        let out = match req.kind {
            PyramidKind::Gaussian => {
                return Err(ApiError::invalid(
                    "kind",
                    "a Gaussian pyramid has no exact inverse: use laplacian or haar",
                ));
            }
            PyramidKind::Laplacian => {
                if req.approx.is_some() || req.details.is_some() {
                    return Err(ApiError::invalid(
                        "approx",
                        "approx and details go with kind \"haar\"",
                    ));
                }
                let levels = req.levels.ok_or_else(|| {
                    ApiError::invalid("levels", "required with kind \"laplacian\"")
                })?;
                ReconstructRequest::LEVELS.check_len(levels.len())?;
                let imgs = levels
                    .iter()
                    .enumerate()
                    .map(|(i, l)| ctx.decode(&format!("levels[{i}]"), l))
                    .collect::<Result<Vec<_>, _>>()?;
                ctx.kernel(|_| reconstruct_laplacian(&imgs))?
            }
            PyramidKind::Haar => {
                if req.levels.is_some() {
                    return Err(ApiError::invalid(
                        "levels",
                        "levels go with kind \"laplacian\"",
                    ));
                }
                let approx = req
                    .approx
                    .ok_or_else(|| ApiError::invalid("approx", "required with kind \"haar\""))?;
                let details = req
                    .details
                    .ok_or_else(|| ApiError::invalid("details", "required with kind \"haar\""))?;
                ReconstructRequest::DETAILS.check_len(details.len())?;
                let approx = ctx.decode("approx", &approx)?;
                let mut levels = Vec::with_capacity(details.len());
                for (i, d) in details.iter().enumerate() {
                    let at = |n: &str| format!("details[{i}].{n}");
                    let level = WaveletLevel {
                        width: d.width,
                        height: d.height,
                        horizontal: ctx.decode(&at("horizontal"), &d.horizontal)?,
                        vertical: ctx.decode(&at("vertical"), &d.vertical)?,
                        diagonal: ctx.decode(&at("diagonal"), &d.diagonal)?,
                    };
                    let max = ctx.max_pixels();
                    if level.width as u64 > max
                        || level.height as u64 > max
                        || (level.width as u64) * (level.height as u64) > max
                    {
                        return Err(ApiError::too_large(&at("width"), "exceeds the pixel limit"));
                    }
                    for (name, band) in [
                        ("horizontal", &level.horizontal),
                        ("vertical", &level.vertical),
                        ("diagonal", &level.diagonal),
                    ] {
                        if band.channels() != approx.channels() {
                            return Err(ApiError::invalid(
                                &at(name),
                                format!(
                                    "has {} channels; approx has {}",
                                    band.channels(),
                                    approx.channels()
                                ),
                            ));
                        }
                    }
                    levels.push(level);
                }
                ctx.kernel(|_| {
                    let c = approx.channels();
                    let planes = (0..c)
                        .map(|k| {
                            let p = WaveletPyramid {
                                wavelet: Wavelet::Haar,
                                approx: approx.channel(k),
                                levels: levels
                                    .iter()
                                    .map(|l| WaveletLevel {
                                        width: l.width,
                                        height: l.height,
                                        horizontal: l.horizontal.channel(k),
                                        vertical: l.vertical.channel(k),
                                        diagonal: l.diagonal.channel(k),
                                    })
                                    .collect(),
                            };
                            idwt2(&p)
                        })
                        .collect::<Result<Vec<_>, _>>()?;
                    Image::merge(&planes)
                })?
            }
        };
        Ok(ReconstructResponse {
            image: ctx.main_image("image", &out, ImageKind::Unit)?,
        })
    }
}

impl Limited for PyramidRequest {
    const LIMITS: &'static [FieldLimit] = &[FieldLimit::number("levels", LEVELS)];
}

impl ReconstructRequest {
    const LEVELS: FieldLimit = FieldLimit::items("levels", 1, MAX_LEVELS);
    const DETAILS: FieldLimit = FieldLimit::items("details", 1, MAX_LEVELS);
}

impl Limited for ReconstructRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::LEVELS, Self::DETAILS];
}

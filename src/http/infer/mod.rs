//! Learned models: `/v1/infer/{model}` (image in, labels or an image out) and the Open
//! Inference Protocol under `/v2` ([`v2`]). Both run on the worker pool with the service's
//! deadline; the engine is [`crate::infer`].

pub mod v2;

use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, OpEntry, Operation, PathParam, entry};
use crate::infer::{self, InferError, ModelKind, TOP_K};
use crate::kernels::Image;

/// The family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![entry::<InferImage>()]
}

/// Image inference request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InferImageRequest {
    /// The image; the model's metadata says how it becomes the input tensor (colour, resize,
    /// scale, mean, std).
    pub image: ImageInput,
    /// Classification models: how many of the best labels to answer (default 5, at most the
    /// number of labels).
    #[serde(default)]
    pub k: Option<usize>,
}

/// One label and its score.
#[derive(Debug, Serialize, ToSchema)]
pub struct InferLabelScore {
    /// The label (from the model's metadata; the class index when it has none).
    pub label: String,
    /// The model's score (a probability for softmax outputs).
    pub score: f32,
}

/// Image inference answer: `top` for classification models, `image` for image-to-image models.
#[derive(Debug, Serialize, ToSchema)]
pub struct InferImageResponse {
    /// The model that answered.
    pub model: String,
    /// Classification: the `k` best labels, best first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub top: Option<Vec<InferLabelScore>>,
    /// Image-to-image: the output image (default `png`; `raw`/`pfm` keep values outside [0, 1]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image: Option<ImageOutput>,
}

impl InferImageRequest {
    const K: FieldLimit = FieldLimit::number("k", TOP_K);
}

impl Limited for InferImageRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::K];
}

/// The answer to an engine error: 422 naming `image` for a tensor the model refuses.
pub fn infer_error(e: InferError) -> ApiError {
    match e {
        InferError::Engine(m) => ApiError::invalid("image", m),
        e => ApiError::invalid("image", e.to_string()),
    }
}

/// Runs an image model on one image (preprocessing, plan, postprocessing): the raw output
/// tensor of the metadata's output. With `self_ensemble: n > 1` in the metadata, the mean over
/// k < n of the output of transform k of the input tensor brought back by the inverse
/// transform ([`infer::image::dihedral`]), the n runs over the cores; the deadline is checked
/// before each run.
pub fn run_image_model(
    model: &infer::Model,
    img: &Image,
    ctx: &mut OpCtx<'_>,
) -> Result<infer::HostTensor, ApiError> {
    let meta = model.meta().ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!(
                "model {:?} has no metadata ({0}.json beside {0}.onnx): use /v2/models/{0}/infer",
                model.name()
            ),
        )
    })?;
    let input_name = meta
        .input
        .clone()
        .unwrap_or_else(|| model.inputs()[0].name.clone());
    let out_index = match &meta.output {
        Some(n) => model.output_index(n).map_err(infer_error)?,
        None => 0,
    };
    let tensor = ctx.kernel(|stop| infer::image::to_tensor(img, &meta.preprocessing, stop))?;
    let n = meta.self_ensemble;
    let stop = ctx.stop();
    let run = |x: infer::HostTensor| -> Result<infer::HostTensor, ApiError> {
        let inputs = model
            .check_inputs(vec![(input_name.clone(), x)])
            .map_err(infer_error)?;
        stop.check()?;
        let mut out = model.run(&inputs).map_err(infer_error)?;
        Ok(out.swap_remove(out_index))
    };
    if n <= 1 {
        return ctx.kernel(|_| Ok(run(tensor)))?;
    }
    ctx.kernel(|_| Ok(infer::image::self_ensemble(&tensor, n, run, infer_error)))?
}

/// `POST /v1/infer/{model}`.
pub struct InferImage;

impl Operation for InferImage {
    type Request = InferImageRequest;
    type Response = InferImageResponse;
    const PATH: &'static str = "/v1/infer/{model}";
    const SUMMARY: &'static str =
        "Run a model on an image: classification (top-k labels) or image-to-image";
    const DESCRIPTION: &'static str = "The model's metadata (`<name>.json` beside `<name>.onnx`) declares its kind and preprocessing: colour (gray = mean of R, G, B, or RGB), an optional resize to the input size (area or bilinear), then per channel (x * scale - mean) / std, as a [1, C, H, W] FP32 tensor; an image model's `self_ensemble: n` (1, 2, 4, 8) answers the mean over the first n flips/rotations of the input of the model's answer turned back (n runs). Built-in models: `digits` (8x8 handwritten digits, bright ink on a dark background; any size is resized by area) and `denoise` (blind gray Gaussian denoiser, sigma up to 0.2, self-ensemble of 4: its 4 rotations). Models from `--models DIR` are served here too when they have metadata, and on `/v2/models/{name}/infer` in any case.";
    const MAIN_IMAGE: bool = true;
    const PATH_PARAMS: &'static [PathParam] = &[PathParam {
        name: "model",
        description: "Model name: `digits`, `denoise`, or a model from `--models DIR`",
        example: "digits",
    }];

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "k": 3})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<InferImageRequest>()]
    }

    fn run(req: InferImageRequest, ctx: &mut OpCtx<'_>) -> Result<InferImageResponse, ApiError> {
        let k = InferImageRequest::K.check_opt(req.k)?;
        let name = ctx.path_param("model").unwrap_or_default().to_string();
        let model = ctx.model(&name).ok_or_else(|| {
            ApiError::new(
                StatusCode::NOT_FOUND,
                format!("no model named {name:?}; GET /v2/models/<name> describes a model"),
            )
        })?;
        let kind = model.meta().map(|m| m.kind);
        if kind == Some(ModelKind::Image) && k.is_some() {
            return Err(ApiError::invalid(
                "k",
                format!("applies only to classification models; {name:?} is image-to-image"),
            ));
        }
        let img = ctx.decode("image", &req.image)?;
        let out = run_image_model(&model, &img, ctx)?;
        let meta = model.meta().expect("run_image_model checked the metadata");
        match meta.kind {
            ModelKind::Classification => {
                let infer::TensorData::Fp32(scores) = &out.data else {
                    return Err(ApiError::new(
                        StatusCode::INTERNAL_SERVER_ERROR,
                        format!(
                            "model {name:?} gave {} scores; classification needs FP32",
                            out.data.datatype()
                        ),
                    ));
                };
                let mut order: Vec<usize> = (0..scores.len()).collect();
                order.sort_by(|a, b| scores[*b].total_cmp(&scores[*a]));
                let top = order
                    .into_iter()
                    .take(k.unwrap_or(5))
                    .map(|i| InferLabelScore {
                        label: meta.labels.get(i).cloned().unwrap_or_else(|| i.to_string()),
                        score: scores[i],
                    })
                    .collect();
                Ok(InferImageResponse {
                    model: name,
                    top: Some(top),
                    image: None,
                })
            }
            ModelKind::Image => {
                let img =
                    infer::image::from_tensor(&out, &meta.preprocessing).map_err(infer_error)?;
                Ok(InferImageResponse {
                    model: name,
                    top: None,
                    image: Some(ctx.main_image("image", &img, ImageKind::Unit)?),
                })
            }
        }
    }
}

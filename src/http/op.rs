//! The one way an operation is served: `POST /v1/<family>/<op>` with a JSON body.
//!
//! An operation implements [`Operation`]: its request and response types (serde + utoipa
//! schema), its path and summary, and a synchronous [`Operation::run`] that is executed on a
//! pool worker, never on the async runtime. `run` gets an [`OpCtx`] that decodes input images
//! (timed as `decode`, with the pixel limit), runs kernels (timed as `kernel`, with the job's
//! stop flag) and encodes output images (timed as `encode`, honouring the request's top-level
//! `encoding` and an `Accept: image/png` / `image/x-portable-floatmap` binary answer).
//!
//! JSON parsing also happens on the worker: the body is parsed into an object, the top-level
//! `encoding` is taken out, and the rest is deserialised strictly (unknown fields are a 422 that
//! names the field; syntax errors a 400).

use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, RawPathParamsRejection};
use axum::extract::{RawPathParams, RawQuery, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodRouter, post};
use serde::Serialize;
use serde::de::DeserializeOwned;
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::Schema;
use utoipa::{PartialSchema, ToSchema};

use crate::http::AppState;
use crate::http::binary::{BODY_FILE, BinarySpec};
use crate::http::codec::{self, DecodeLimits, Encoding, ImageInput, ImageKind, ImageOutput};
pub use crate::http::cost::{ImageDims, Inputs};
use crate::http::error::ApiError;
use crate::http::limits::ComponentLimits;
use crate::http::middleware::RequestId;
use crate::jobs::{BudgetError, JobContext, JobError, MemoryGrant, SubmitError};
use crate::kernels::{AnyImage, Image, Image8, KernelError, Stop};

/// A served operation.
pub trait Operation: 'static {
    /// The JSON body (strict: `#[serde(deny_unknown_fields)]`). The top-level `encoding` field
    /// is handled by the framework and must not be declared here.
    type Request: DeserializeOwned + ToSchema + Send + 'static;
    /// The JSON answer.
    type Response: Serialize + ToSchema + Send + 'static;
    /// `/v1/<family>/<op>`.
    const PATH: &'static str;
    /// One line for `/v1/ops` and the OpenAPI summary.
    const SUMMARY: &'static str;
    /// Longer description for the OpenAPI document (conventions, defaults).
    const DESCRIPTION: &'static str = "";
    /// Whether the answer has one main image that `Accept: image/png` returns as the body.
    const MAIN_IMAGE: bool;
    /// The `{name}` segments of [`Operation::PATH`] ([`OpCtx::path_param`] reads them); the
    /// document states each with its example (which the example request uses).
    const PATH_PARAMS: &'static [PathParam] = &[];
    /// An example request body for the OpenAPI document and `/v1/ops`; it must run as written
    /// (images from [`crate::http::examples`]); a test sends it.
    fn example() -> serde_json::Value;
    /// The limits of the request's fields, per component schema ([`crate::http::limits::of`]): the document
    /// states them as JSON Schema keywords, `run` checks them with the same constants.
    fn limits() -> Vec<ComponentLimits> {
        Vec::new()
    }
    /// The job's estimated peak memory in bytes, from the request and its input images' sizes
    /// (read from their headers before anything is decoded; [`Inputs`]). The pool admits the
    /// job against `--max-job-bytes` and the `--max-memory` budget with it.
    ///
    /// The default is conservative for a filter: [`Inputs::default_peak_bytes`] (8 f32 copies of
    /// the input samples). Operations with larger working sets (cost volumes, FFT buffers,
    /// pyramids, graphs, panoramas) state theirs with the kernel's own `peak_bytes`. The request
    /// is not validated yet: clamp parameters into their documented ranges, so an out-of-range
    /// value is refused by `run`, naming its field.
    fn peak_bytes(_req: &Self::Request, inputs: &Inputs) -> u64 {
        inputs.default_peak_bytes()
    }
    /// Validates, computes and encodes, on a pool worker.
    fn run(req: Self::Request, ctx: &mut OpCtx<'_>) -> Result<Self::Response, ApiError>;
}

/// A `{name}` segment of an operation's path.
#[derive(Debug, Clone, Copy)]
pub struct PathParam {
    /// The name between the braces.
    pub name: &'static str,
    /// What it selects.
    pub description: &'static str,
    /// A value the example request runs with.
    pub example: &'static str,
}

/// Milliseconds spent in each phase of a request.
#[derive(Debug, Clone, Copy, Default)]
pub struct Timings {
    /// Waiting for a worker.
    pub queue: f64,
    /// JSON parsing, base64 and image decoding.
    pub decode: f64,
    /// Kernels alone.
    pub kernel: f64,
    /// Image encoding and JSON serialisation.
    pub encode: f64,
}

impl Timings {
    /// The `Server-Timing` header value.
    pub fn header(&self) -> String {
        format!(
            "queue;dur={:.3}, decode;dur={:.3}, kernel;dur={:.3}, encode;dur={:.3}",
            self.queue, self.decode, self.kernel, self.encode
        )
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// What [`Operation::run`] uses to decode, compute and encode.
pub struct OpCtx<'a> {
    stop: Stop<'a>,
    limits: DecodeLimits,
    /// The request's top-level `encoding`, if any.
    encoding: Option<Encoding>,
    /// The binary answer asked for by `Accept`, if any.
    binary: Option<Encoding>,
    /// `Accept: image/x-portable-anymap`: the binary answer `binary` (`png` or `png16`) is
    /// written as an uncompressed PNM file instead ([`codec::encode_pnm_any`]).
    binary_pnm: bool,
    binary_body: Option<(Vec<u8>, &'static str)>,
    /// The file of a binary image body ([`crate::http::binary`]): the `image` field.
    body_file: Option<Bytes>,
    timings: Timings,
    /// The path's `{name}` segments, percent-decoded.
    params: Vec<(String, String)>,
    models: std::sync::Arc<crate::infer::Registry>,
    /// A dry run ([`dry_run`]): the first kernel call stops the operation instead of running.
    dry_run: bool,
    /// Whether a dry run got as far as its first kernel.
    reached_kernel: bool,
}

impl<'a> OpCtx<'a> {
    /// The value of the path segment `{name}` ([`Operation::PATH_PARAMS`]).
    pub fn path_param(&self, name: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// The served model called `name`.
    pub fn model(&self, name: &str) -> Option<std::sync::Arc<crate::infer::Model>> {
        self.models.get(name).cloned()
    }

    /// The largest image (`width * height`) a request may bring or make.
    pub fn max_pixels(&self) -> u64 {
        self.limits.max_pixels
    }

    /// The job's stop flag (pass it to kernels that take one).
    pub fn stop(&self) -> Stop<'a> {
        self.stop
    }

    /// Decodes the image field `field`.
    pub fn decode(&mut self, field: &str, input: &ImageInput) -> Result<Image, ApiError> {
        self.decode_any(field, input).map(AnyImage::into_f32)
    }

    /// Decodes a wire image, or the body's file for the `image` of a binary body.
    fn decode_input(&self, field: &str, input: &ImageInput) -> Result<AnyImage, ApiError> {
        if let (Some(file), Some(BODY_FILE)) = (&self.body_file, input.data.as_deref()) {
            return codec::decode_file_any(field, file, self.limits);
        }
        codec::decode_image_any(field, input, self.limits)
    }

    /// Runs kernel code, timing it as `kernel`.
    pub fn kernel<T>(
        &mut self,
        f: impl FnOnce(Stop<'a>) -> Result<T, KernelError>,
    ) -> Result<T, ApiError> {
        self.stop.check()?;
        if self.dry_run {
            self.reached_kernel = true;
            return Err(KernelError::Cancelled.into());
        }
        let t = Instant::now();
        // The job runs on its worker's compute pool with the worker's thread at index 0
        // (`jobs`): the kernel's first split wakes the pool's other threads while this one
        // starts on its half. (A `rayon::broadcast` here, needed when kernels were handed to
        // the global pool, now only made this thread wait for the others' wake-up: grayscale
        // 1.31-1.54 -> 1.16-1.19 ms, min 7 0.74-0.87 -> 0.63-0.64 ms, through the service.)
        let r = f(self.stop);
        self.timings.kernel += ms(t.elapsed());
        Ok(r?)
    }

    /// Runs an 8-bit kernel `k8` on an 8-bit image when `use_u8` allows it, else the float kernel
    /// `k32` (on the image converted to `f32`), timing either as `kernel`.
    pub fn kernel_u8_or_f32(
        &mut self,
        img: AnyImage,
        use_u8: bool,
        k8: impl FnOnce(&Image8, Stop<'a>) -> Result<Image8, KernelError>,
        k32: impl FnOnce(&Image, Stop<'a>) -> Result<Image, KernelError>,
    ) -> Result<AnyImage, ApiError> {
        Ok(match img {
            AnyImage::U8(img) if use_u8 => self.kernel(|stop| k8(&img, stop))?.into(),
            img => {
                let img = img.into_f32();
                self.kernel(|stop| k32(&img, stop))?.into()
            }
        })
    }

    /// The encoding an output of `kind` gets: the request's `encoding`, else the kind's default.
    pub fn encoding_for(&self, kind: ImageKind) -> Encoding {
        self.encoding.unwrap_or(kind.default_encoding())
    }

    /// Decodes the image field `field`, keeping an 8-bit file as bytes (for kernels with an
    /// 8-bit path; [`AnyImage::into_f32`] gives the float image).
    pub fn decode_any(&mut self, field: &str, input: &ImageInput) -> Result<AnyImage, ApiError> {
        self.stop.check()?;
        let t = Instant::now();
        let r = self.decode_input(field, input);
        self.timings.decode += ms(t.elapsed());
        r
    }

    /// Whether the main image of `kind` will be sent as an 8-bit PNG: then a kernel that rounds
    /// its result to bytes loses nothing.
    pub fn main_output_is_8bit(&self, kind: ImageKind) -> bool {
        self.main_encoding(kind) == Encoding::Png && !self.main_is_picture(kind)
    }

    /// Whether the main image of `kind` goes out as a picture ([`ImageKind::picture`]): a float
    /// field answered as `Accept: image/png`, unless the request asked for `png16` (then the
    /// kind's `png16` scale, e.g. KITTI's `d * 256` for disparity).
    fn main_is_picture(&self, kind: ImageKind) -> bool {
        self.binary == Some(Encoding::Png)
            && kind.is_float_field()
            && self.main_encoding(kind) == Encoding::Png
    }

    /// Encodes a secondary output image.
    pub fn image(
        &mut self,
        field: &str,
        img: &Image,
        kind: ImageKind,
    ) -> Result<ImageOutput, ApiError> {
        let t = Instant::now();
        let r = codec::encode_image(field, img, self.encoding_for(kind), kind);
        self.timings.encode += ms(t.elapsed());
        r
    }

    /// [`OpCtx::image`] for an 8-bit or float image.
    pub fn image_any(
        &mut self,
        field: &str,
        img: &AnyImage,
        kind: ImageKind,
    ) -> Result<ImageOutput, ApiError> {
        let t = Instant::now();
        let r = codec::encode_image_any(field, img, self.encoding_for(kind), kind);
        self.timings.encode += ms(t.elapsed());
        r
    }

    /// The encoding of the main image: a binary `Accept` (which honours an explicit `png16`),
    /// else the request's `encoding`, else the kind's default.
    fn main_encoding(&self, kind: ImageKind) -> Encoding {
        match (self.binary, self.encoding) {
            (None, _) => self.encoding_for(kind),
            (Some(Encoding::Png), Some(Encoding::Png16)) => Encoding::Png16,
            (Some(Encoding::Png), _) if kind == ImageKind::Labels => Encoding::Png16,
            (Some(b), _) => b,
        }
    }

    /// Encodes the operation's main image. With a binary `Accept`, the file becomes the body of
    /// the answer and the returned object carries no data; a float field asked for as
    /// `image/png` is drawn as a picture ([`ImageKind::picture`]), never clamped.
    pub fn main_image(
        &mut self,
        field: &str,
        img: &Image,
        kind: ImageKind,
    ) -> Result<ImageOutput, ApiError> {
        if self.binary.is_none() {
            return self.image(field, img, kind);
        }
        let enc = self.main_encoding(kind);
        let t = Instant::now();
        let dims = |i: &Image| (i.width(), i.height(), i.channels());
        let pnm = self.binary_pnm;
        let file = |img: &Image, kind| {
            if pnm {
                codec::encode_pnm(field, img, enc, kind)
            } else {
                codec::encode_bytes(field, img, enc, kind)
            }
        };
        let r = if self.main_is_picture(kind) {
            let pic = kind.picture(img);
            file(&pic, ImageKind::Unit).map(|b| (b, dims(&pic)))
        } else {
            file(img, kind).map(|b| (b, dims(img)))
        };
        self.timings.encode += ms(t.elapsed());
        let (bytes, dims) = r?;
        Ok(self.binary_answer(bytes, enc, dims))
    }

    /// [`OpCtx::main_image`] for an 8-bit or float image.
    pub fn main_image_any(
        &mut self,
        field: &str,
        img: &AnyImage,
        kind: ImageKind,
    ) -> Result<ImageOutput, ApiError> {
        if self.main_is_picture(kind) {
            return match img {
                AnyImage::F32(i) => self.main_image(field, i, kind),
                AnyImage::U8(i) => self.main_image(field, &i.to_f32(), kind),
            };
        }
        let enc = self.main_encoding(kind);
        let t = Instant::now();
        let r = if self.binary.is_none() {
            codec::encode_image_any(field, img, enc, kind)
        } else if self.binary_pnm {
            codec::encode_pnm_any(field, img, enc, kind).map(|bytes| {
                self.binary_answer(bytes, enc, (img.width(), img.height(), img.channels()))
            })
        } else {
            codec::encode_bytes_any(field, img, enc, kind).map(|bytes| {
                self.binary_answer(bytes, enc, (img.width(), img.height(), img.channels()))
            })
        };
        self.timings.encode += ms(t.elapsed());
        r
    }

    /// Keeps `bytes` as the body of a binary answer; the JSON object carries no data.
    fn binary_answer(
        &mut self,
        bytes: Vec<u8>,
        enc: Encoding,
        (width, height, channels): (usize, usize, usize),
    ) -> ImageOutput {
        let media_type = if self.binary_pnm {
            codec::PNM_MEDIA_TYPE
        } else {
            enc.media_type()
        };
        self.binary_body = Some((bytes, media_type));
        ImageOutput {
            width,
            height,
            channels,
            encoding: enc,
            data: String::new(),
        }
    }
}

/// Settings of a request's job, captured before it is queued.
#[derive(Clone)]
struct JobSettings {
    limits: DecodeLimits,
    binary: Option<Encoding>,
    binary_pnm: bool,
    app: AppState,
    params: Vec<(String, String)>,
    models: std::sync::Arc<crate::infer::Registry>,
}

/// The finished job: the answer's body or error, and its timings.
struct JobOutcome {
    result: Result<(Vec<u8>, &'static str), ApiError>,
    timings: Timings,
}

/// A parsed body: the request, its top-level `encoding`, its input images' sizes.
type Parsed<R> = (R, Option<Encoding>, Inputs);

fn parse_body<O: Operation>(body: &[u8], max_pixels: u64) -> Result<Parsed<O::Request>, ApiError> {
    let map: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(body).map_err(|e| {
            if e.classify() == serde_json::error::Category::Data {
                ApiError::invalid("body", "the body must be a JSON object")
            } else {
                ApiError::bad_request("body", format!("malformed JSON: {e}"))
            }
        })?;
    parse_map::<O>(map, max_pixels)
}

fn parse_map<O: Operation>(
    mut map: serde_json::Map<String, serde_json::Value>,
    max_pixels: u64,
) -> Result<Parsed<O::Request>, ApiError> {
    let encoding =
        match map.remove("encoding") {
            None | Some(serde_json::Value::Null) => None,
            Some(v) => Some(serde_json::from_value::<Encoding>(v).map_err(|_| {
                ApiError::invalid("encoding", "must be one of png, png16, pfm, raw")
            })?),
        };
    let mut body = serde_json::Value::Object(map);
    integral_floats_to_integers(&mut body);
    let inputs = Inputs::from_body(&body, max_pixels);
    let req = serde_path_to_error::deserialize(body)?;
    Ok((req, encoding, inputs))
}

/// How long before its deadline a job stops waiting for memory, so its 503 reaches the client
/// before the deadline's 504 would.
const MEMORY_WAIT_MARGIN: Duration = Duration::from_millis(250);

/// Admits a job of `estimate` bytes: 422 over `--max-job-bytes` (or over the whole
/// `--max-memory`), else its share of the budget, waiting for running jobs up to shortly before
/// its deadline (then 503 with `Retry-After`).
fn admit<'j>(
    estimate: u64,
    job: &JobContext<'j>,
    settings: &JobSettings,
) -> Result<MemoryGrant<'j>, ApiError> {
    use crate::http::cost::human_bytes;
    let cfg = settings.app.config();
    let over = |flag: &str, limit: u64| {
        ApiError::invalid(
            "body",
            format!(
                "the job's estimated peak memory, {} ({estimate} bytes), exceeds {flag} = {} ({limit} bytes); send a smaller image or lighter parameters",
                human_bytes(estimate),
                human_bytes(limit)
            ),
        )
    };
    if estimate > cfg.max_job_bytes {
        return Err(over("--max-job-bytes", cfg.max_job_bytes));
    }
    let until = job
        .deadline
        .checked_sub(MEMORY_WAIT_MARGIN)
        .unwrap_or(job.deadline);
    match job.memory.acquire(estimate, until, job.stop) {
        Ok(g) => Ok(g),
        Err(BudgetError::TooLarge) => Err(over("--max-memory", job.memory.limit())),
        Err(BudgetError::Busy | BudgetError::Cancelled) => {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                format!(
                    "the running jobs hold the memory budget (--max-memory = {}) and this job's estimated {} did not fit before its deadline; retry later",
                    human_bytes(job.memory.limit()),
                    human_bytes(estimate)
                ),
            );
            e.retry_after = Some(1);
            Err(e)
        }
    }
}

/// Rewrites every number written with a zero fraction (`3.0`) as the integer it is, so integer
/// fields take it: JSON Schema counts `3.0` as an `integer`, serde refuses a float for `u32`.
/// Float fields read the integer back as the same value; `-0.0` and numbers beyond 64 bits stay
/// floats (out of every integer field's range anyway).
fn integral_floats_to_integers(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Number(n) if n.is_f64() => {
            let f = n.as_f64().unwrap_or(f64::NAN);
            // `u64::MAX as f64` is 2^64 and `i64::MIN as f64` is -2^63, both exact: inside these
            // bounds the casts are exact.
            if f.fract() == 0.0 && !(f == 0.0 && f.is_sign_negative()) {
                if (0.0..u64::MAX as f64).contains(&f) {
                    *n = (f as u64).into();
                } else if (i64::MIN as f64..0.0).contains(&f) {
                    *n = (f as i64).into();
                }
            }
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(integral_floats_to_integers),
        serde_json::Value::Object(map) => map.values_mut().for_each(integral_floats_to_integers),
        _ => {}
    }
}

/// A request's body as the job gets it.
enum JobBody {
    /// A JSON body.
    Json(Bytes),
    /// A binary image body: the file and the query's fields ([`crate::http::binary`]).
    File {
        file: Bytes,
        fields: serde_json::Map<String, serde_json::Value>,
    },
}

fn new_ctx<'a>(stop: Stop<'a>, settings: &JobSettings, queued: Duration) -> OpCtx<'a> {
    OpCtx {
        stop,
        limits: settings.limits,
        encoding: None,
        binary: settings.binary,
        binary_pnm: settings.binary_pnm,
        binary_body: None,
        body_file: None,
        timings: Timings {
            queue: ms(queued),
            ..Timings::default()
        },
        params: settings.params.clone(),
        models: settings.models.clone(),
        dry_run: false,
        reached_kernel: false,
    }
}

/// Parses a job's body (timed as `decode`) and estimates its peak memory: the request and the
/// estimate, before anything is admitted or decoded.
fn prepare<O: Operation>(
    body: JobBody,
    ctx: &mut OpCtx<'_>,
) -> Result<(O::Request, u64), ApiError> {
    let t = Instant::now();
    let max_pixels = ctx.limits.max_pixels;
    // The request keeps the body's strings (base64 images), or the file, while it runs.
    let (parsed, body_len) = match body {
        JobBody::Json(body) => (parse_body::<O>(&body, max_pixels), body.len() as u64),
        JobBody::File { file, fields } => {
            let parsed = parse_map::<O>(fields, max_pixels).map(|(req, enc, mut inputs)| {
                inputs.extend(Inputs::from_file("image", &file, max_pixels));
                (req, enc, inputs)
            });
            let len = file.len() as u64;
            ctx.body_file = Some(file);
            (parsed, len)
        }
    };
    ctx.timings.decode += ms(t.elapsed());
    let (req, encoding, inputs) = parsed?;
    ctx.encoding = encoding;
    let estimate = O::peak_bytes(&req, &inputs).saturating_add(body_len);
    Ok((req, estimate))
}

fn run_job<O: Operation>(body: JobBody, job: &JobContext<'_>, settings: JobSettings) -> JobOutcome {
    let mut ctx = new_ctx(job.stop, &settings, job.queued);
    let result = prepare::<O>(body, &mut ctx).and_then(|(req, estimate)| {
        settings.app.metrics().observe_estimate(O::PATH, estimate);
        let _grant = admit(estimate, job, &settings)?;
        let resp = O::run(req, &mut ctx)?;
        if let Some(binary) = ctx.binary_body.take() {
            return Ok(binary);
        }
        let t = Instant::now();
        let json = serde_json::to_vec(&resp).map_err(|e| {
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("serialising the answer: {e}"),
            )
        });
        ctx.timings.encode += ms(t.elapsed());
        Ok((json?, "application/json"))
    });
    JobOutcome {
        result,
        timings: ctx.timings,
    }
}

/// A body for [`OpEntry::dry_run`].
#[derive(Debug, Clone, Copy)]
pub enum DryBody<'b> {
    /// A JSON body.
    Json(&'b [u8]),
    /// A binary image body: the query string and the file ([`crate::http::binary`]).
    File {
        /// The query string, without `?`.
        query: &'b str,
        /// The image file.
        file: &'b [u8],
    },
}

/// How far a dry run got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DryRun {
    /// Parsed, estimated, validated and decoded; stopped at the first kernel call.
    ReachedKernel {
        /// The job's estimated peak memory in bytes.
        estimate: u64,
    },
    /// The operation finished without a kernel call (its answer is discarded).
    Finished {
        /// The job's estimated peak memory in bytes.
        estimate: u64,
    },
}

/// Serves a body the way a worker does — content parsing, the query string of a binary body,
/// the memory estimate and its `max_job_bytes` refusal, the operation's validation and image
/// decoding — but stops at the first kernel call instead of computing (the fuzz targets under
/// `fuzz/` run every body through this). `Err` is the answer the server would send.
fn dry_run<O: Operation>(
    spec: Option<&BinarySpec>,
    body: DryBody<'_>,
    limits: DecodeLimits,
    max_job_bytes: u64,
    models: &std::sync::Arc<crate::infer::Registry>,
) -> Result<DryRun, ApiError> {
    let body = match (body, spec) {
        (DryBody::Json(b), _) => JobBody::Json(Bytes::copy_from_slice(b)),
        (DryBody::File { query, file }, Some(spec)) => JobBody::File {
            file: Bytes::copy_from_slice(file),
            fields: spec.body(query)?,
        },
        (DryBody::File { .. }, None) => {
            return Err(ApiError::field(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "content-type",
                "this operation takes no binary body",
            ));
        }
    };
    let params = O::PATH_PARAMS
        .iter()
        .map(|p| (p.name.to_string(), p.example.to_string()))
        .collect();
    let mut ctx = OpCtx {
        stop: Stop::never(),
        limits,
        encoding: None,
        binary: None,
        binary_pnm: false,
        binary_body: None,
        body_file: None,
        timings: Timings::default(),
        params,
        models: models.clone(),
        dry_run: true,
        reached_kernel: false,
    };
    let (req, estimate) = prepare::<O>(body, &mut ctx)?;
    if estimate > max_job_bytes {
        return Err(ApiError::invalid("body", "over --max-job-bytes"));
    }
    match O::run(req, &mut ctx) {
        Ok(_) => Ok(DryRun::Finished { estimate }),
        Err(_) if ctx.reached_kernel => Ok(DryRun::ReachedKernel { estimate }),
        Err(e) => Err(e),
    }
}

/// The binary encoding an `Accept` header asks for, when the operation has a main image, and
/// whether it is an uncompressed PNM file (`image/x-portable-anymap`, `-pixmap`, `-graymap`:
/// the 8-bit, or with `encoding: png16` 16-bit, samples a PNG would hold).
fn binary_from_accept(headers: &HeaderMap) -> Option<(Encoding, bool)> {
    let accept = headers.get(header::ACCEPT)?.to_str().ok()?;
    accept
        .split(',')
        .map(|s| s.split(';').next().unwrap_or("").trim())
        .find_map(|m| match m {
            "image/png" => Some((Encoding::Png, false)),
            "image/x-portable-floatmap" => Some((Encoding::Pfm, false)),
            "image/x-portable-anymap" | "image/x-portable-pixmap" | "image/x-portable-graymap" => {
                Some((Encoding::Png, true))
            }
            _ => None,
        })
}

/// Refuses a body declared as something other than JSON (`application/json` or a `+json`
/// type) or, for an operation that takes one (`binary`), an image file; a body without
/// `Content-Type` is read as JSON. Returns whether the body is an image file.
fn check_content_type(headers: &HeaderMap, binary: bool) -> Result<bool, ApiError> {
    let Some(value) = headers.get(header::CONTENT_TYPE) else {
        return Ok(false);
    };
    let essence = value
        .to_str()
        .ok()
        .and_then(|v| v.split(';').next())
        .map(|m| m.trim().to_ascii_lowercase());
    match essence.as_deref() {
        Some(m)
            if m == "application/json"
                || (m.starts_with("application/") && m.ends_with("+json")) =>
        {
            Ok(false)
        }
        Some(m) if binary && crate::http::binary::is_image_type(m) => Ok(true),
        _ => Err(ApiError::field(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "content-type",
            format!(
                "the body must be JSON (Content-Type: application/json){}, got {:?}",
                if binary {
                    " or an image file (image/png, image/jpeg, image/x-portable-anymap, image/x-pfm)"
                } else {
                    ""
                },
                String::from_utf8_lossy(value.as_bytes())
            ),
        )),
    }
}

/// The answer to a body the HTTP layer could not read.
pub fn body_rejection(rej: BytesRejection, limit: usize) -> ApiError {
    let mut source = std::error::Error::source(&rej);
    while let Some(e) = source {
        if let Some(t) = e.downcast_ref::<crate::http::serve::BodyTimeout>() {
            return ApiError::field(StatusCode::REQUEST_TIMEOUT, "body", t.to_string());
        }
        source = e.source();
    }
    if rej.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::too_large(
            "body",
            format!("the body exceeds the limit of {limit} bytes"),
        )
    } else {
        ApiError::bad_request("body", rej.body_text())
    }
}

async fn handle<O: Operation>(
    spec: Option<std::sync::Arc<BinarySpec>>,
    State(app): State<AppState>,
    request_id: Option<axum::Extension<RequestId>>,
    params: Result<RawPathParams, RawPathParamsRejection>,
    headers: HeaderMap,
    RawQuery(query): RawQuery,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let id = request_id.map(|r| r.0.0.clone()).unwrap_or_default();
    let fail = |e: ApiError, t: Timings| with_timing(e.with_request_id(&id).into_response(), t);
    let is_file = match check_content_type(&headers, spec.is_some()) {
        Ok(f) => f,
        Err(e) => return fail(e, Timings::default()),
    };
    let body = match body {
        Ok(b) => b,
        Err(rej) => {
            return fail(
                body_rejection(rej, app.config().max_body_bytes),
                Timings::default(),
            );
        }
    };
    let body = match (is_file, &spec) {
        (true, Some(spec)) => match spec.body(query.as_deref().unwrap_or("")) {
            Ok(fields) => JobBody::File { file: body, fields },
            Err(e) => return fail(e, Timings::default()),
        },
        _ => JobBody::Json(body),
    };
    let binary = if O::MAIN_IMAGE {
        binary_from_accept(&headers)
    } else {
        None
    };
    let settings = JobSettings {
        limits: DecodeLimits {
            max_pixels: app.config().max_pixels,
        },
        binary: binary.map(|(e, _)| e),
        binary_pnm: binary.is_some_and(|(_, pnm)| pnm),
        app: app.clone(),
        params: params
            .map(|p| {
                p.iter()
                    .map(|(k, v)| (k.to_string(), v.to_string()))
                    .collect()
            })
            .unwrap_or_default(),
        models: app.models().clone(),
    };
    let submitted = app.pool().submit(app.config().deadline, move |job| {
        run_job::<O>(body, job, settings)
    });
    let handle = match submitted {
        Ok(h) => h,
        Err(SubmitError::QueueFull) => {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "all workers are busy and the queue is full; retry later",
            );
            e.retry_after = Some(1);
            return fail(e, Timings::default());
        }
        Err(SubmitError::Closed) => {
            return fail(
                ApiError::new(
                    StatusCode::SERVICE_UNAVAILABLE,
                    "the service is shutting down",
                ),
                Timings::default(),
            );
        }
    };
    match handle.wait().await {
        Ok(JobOutcome {
            result: Ok((bytes, content_type)),
            timings,
        }) => {
            let mut resp = (StatusCode::OK, bytes).into_response();
            resp.headers_mut()
                .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
            with_timing(resp, timings)
        }
        Ok(JobOutcome {
            result: Err(e),
            timings,
        }) => fail(e, timings),
        Err(JobError::DeadlineExceeded) => fail(
            ApiError::new(
                StatusCode::GATEWAY_TIMEOUT,
                format!(
                    "the job ran past its deadline of {} ms and was cancelled",
                    app.config().deadline.as_millis()
                ),
            ),
            Timings::default(),
        ),
        Err(JobError::Panicked(msg)) => {
            tracing::error!(request_id = %id, route = O::PATH, panic = %msg, "kernel panicked");
            fail(
                ApiError::new(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    format!(
                        "internal error while computing; quote request id {id} when reporting it"
                    ),
                ),
                Timings::default(),
            )
        }
    }
}

fn with_timing(mut resp: Response, t: Timings) -> Response {
    if let Ok(v) = HeaderValue::from_str(&t.header()) {
        resp.headers_mut().insert("server-timing", v);
    }
    resp
}

/// Everything the router and the OpenAPI document need to know about one operation.
pub struct OpEntry {
    /// `/v1/<family>/<op>`.
    pub path: &'static str,
    /// One-line summary.
    pub summary: &'static str,
    /// Longer description.
    pub description: &'static str,
    /// Whether `Accept: image/png` returns the main image as the body.
    pub main_image: bool,
    /// The path's `{name}` segments.
    pub path_params: &'static [PathParam],
    /// The request schema's component name.
    pub request_name: String,
    /// The response schema's component name.
    pub response_name: String,
    /// Every component schema the two types need (themselves included).
    pub schemas: Vec<(String, RefOr<Schema>)>,
    /// An example body.
    pub example: serde_json::Value,
    /// Field limits per component schema.
    pub limits: Vec<ComponentLimits>,
    /// Whether a binary image body is accepted ([`crate::http::binary`]).
    pub binary_body: bool,
    /// The axum method router.
    pub route: MethodRouter<AppState>,
    /// Serves a body without running kernels: `(body, limits, max_job_bytes, models)`
    /// ([`DryBody`], [`DryRun`]); the fuzz targets call it.
    #[allow(clippy::type_complexity)]
    pub dry_run: std::sync::Arc<
        dyn Fn(
                DryBody<'_>,
                DecodeLimits,
                u64,
                &std::sync::Arc<crate::infer::Registry>,
            ) -> Result<DryRun, ApiError>
            + Send
            + Sync,
    >,
}

impl OpEntry {
    /// The path the example runs at: `path` with each `{name}` replaced by its parameter's
    /// documented example (`path` itself when it has none).
    pub fn example_path(&self) -> String {
        self.path_params.iter().fold(self.path.to_string(), |p, q| {
            p.replace(&format!("{{{}}}", q.name), q.example)
        })
    }
}

/// The entry of operation `O`.
pub fn entry<O: Operation>() -> OpEntry {
    let mut schemas = vec![
        (O::Request::name().into_owned(), O::Request::schema()),
        (O::Response::name().into_owned(), O::Response::schema()),
    ];
    O::Request::schemas(&mut schemas);
    O::Response::schemas(&mut schemas);
    let components: serde_json::Map<String, serde_json::Value> = schemas
        .iter()
        .filter_map(|(n, s)| Some((n.clone(), serde_json::to_value(s).ok()?)))
        .collect();
    let spec = components
        .get(O::Request::name().as_ref())
        .and_then(|r| BinarySpec::of(r, &components))
        .map(std::sync::Arc::new);
    let binary_body = spec.is_some();
    let dry_spec = spec.clone();
    OpEntry {
        path: O::PATH,
        summary: O::SUMMARY,
        description: O::DESCRIPTION,
        main_image: O::MAIN_IMAGE,
        path_params: O::PATH_PARAMS,
        request_name: O::Request::name().into_owned(),
        response_name: O::Response::name().into_owned(),
        schemas,
        example: O::example(),
        limits: O::limits(),
        binary_body,
        route: post(
            move |state: State<AppState>,
                  id: Option<axum::Extension<RequestId>>,
                  params: Result<RawPathParams, RawPathParamsRejection>,
                  headers: HeaderMap,
                  query: RawQuery,
                  body: Result<Bytes, BytesRejection>| {
                handle::<O>(spec.clone(), state, id, params, headers, query, body)
            },
        ),
        dry_run: std::sync::Arc::new(move |body, limits, max_job_bytes, models| {
            dry_run::<O>(dry_spec.as_deref(), body, limits, max_job_bytes, models)
        }),
    }
}

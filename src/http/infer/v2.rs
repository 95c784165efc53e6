//! The Open Inference Protocol (KServe v2) over HTTP, with Triton's binary tensor extension.
//!
//! Routes ([`ROUTES`]): `GET /v2` (server metadata), `GET /v2/models` (every model's metadata), `GET /v2/health/live`,
//! `GET /v2/health/ready` (503 while draining), `GET /v2/models/{name}` (model metadata: inputs
//! and outputs with name, datatype, shape; `-1` is a free dimension), `GET
//! /v2/models/{name}/ready`, `POST /v2/models/{name}/infer`. Errors are `{"error": "..."}`:
//! 400 for a malformed request or a shape / datatype mismatch (the message states the expected
//! and the received shape or datatype), 404 for an unknown model, 503 when the queue is full,
//! 504 past the deadline.
//!
//! Inference request: `{"id"?, "parameters"?, "inputs": [{"name", "shape", "datatype",
//! "parameters"?, "data"?}], "outputs"?: [{"name", "parameters"?}]}`. JSON `data` is the
//! row-major elements, flat or nested. Binary extension: the header
//! `Inference-Header-Content-Length: N` says the first N bytes of the body are the JSON; an input
//! with `parameters.binary_data_size: S` takes the next S bytes after it (inputs in order),
//! little-endian, row-major. Outputs asked for with `parameters.binary_data: true` (or all
//! outputs with the request's `parameters.binary_data_output: true`) come back the same way:
//! the answer's JSON then carries `parameters.binary_data_size` instead of `data`, the raw
//! bytes follow it, the answer has `Inference-Header-Content-Length` and is
//! `application/octet-stream`. The answer echoes the request `id`.

use std::time::Instant;

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::Deserialize;
use serde_json::{Map, Value, json};

use crate::http::AppState;
use crate::http::op::{Timings, body_rejection};
use crate::infer::{DataType, HostTensor, InferError, MAX_ELEMENTS, Model, TensorData, TensorSpec};
use crate::jobs::{JobError, SubmitError};

/// The header that gives the length of the JSON part of a binary request or answer.
pub const HEADER_LENGTH: &str = "inference-header-content-length";

/// The `/v2` routes: path, method, one line.
pub const ROUTES: &[(&str, &str, &str)] = &[
    (
        "/v2",
        "get",
        "Open Inference Protocol: server metadata (name, version, extensions)",
    ),
    (
        "/v2/health/live",
        "get",
        "Open Inference Protocol: 200 while the process lives",
    ),
    (
        "/v2/health/ready",
        "get",
        "Open Inference Protocol: 200 once the models are loaded, 503 while draining",
    ),
    (
        "/v2/models",
        "get",
        "The models served: each one's metadata (an index beside the protocol's per-model routes)",
    ),
    (
        "/v2/models/{name}",
        "get",
        "Open Inference Protocol: model metadata (inputs and outputs: name, datatype, shape)",
    ),
    (
        "/v2/models/{name}/ready",
        "get",
        "Open Inference Protocol: 200 when the model is loaded",
    ),
    (
        "/v2/models/{name}/infer",
        "post",
        "Open Inference Protocol: run a model on JSON or binary tensors",
    ),
];

/// Adds the `/v2` routes.
pub fn routes(router: Router<AppState>) -> Router<AppState> {
    router
        .route("/v2", get(server_meta))
        .route(
            "/v2/health/live",
            get(|| async { ok_json(json!({"live": true})) }),
        )
        .route("/v2/health/ready", get(server_ready))
        .route("/v2/models", get(model_index))
        .route("/v2/models/{name}", get(model_meta))
        .route("/v2/models/{name}/ready", get(model_ready))
        .route("/v2/models/{name}/infer", post(infer))
}

/// A protocol error: status and `{"error": message}`.
#[derive(Debug, Clone, PartialEq)]
pub struct V2Error {
    /// HTTP status.
    pub status: StatusCode,
    /// The message.
    pub message: String,
}

impl V2Error {
    fn bad(message: impl Into<String>) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            message: message.into(),
        }
    }
}

impl IntoResponse for V2Error {
    fn into_response(self) -> Response {
        let mut r = (self.status, ok_json(json!({"error": self.message}))).into_response();
        if self.status == StatusCode::SERVICE_UNAVAILABLE {
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        r
    }
}

impl From<InferError> for V2Error {
    fn from(e: InferError) -> Self {
        V2Error::bad(e.to_string())
    }
}

fn ok_json(v: Value) -> Response {
    let mut r = serde_json::to_vec(&v).unwrap_or_default().into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    r
}

fn unknown_model(name: &str) -> V2Error {
    V2Error {
        status: StatusCode::NOT_FOUND,
        message: format!("unknown model {name:?}"),
    }
}

async fn server_meta() -> Response {
    ok_json(json!({
        "name": "fovea",
        "version": env!("CARGO_PKG_VERSION"),
        "extensions": ["binary_tensor_data"]
    }))
}

async fn server_ready(State(app): State<AppState>) -> Response {
    if app.draining() {
        V2Error {
            status: StatusCode::SERVICE_UNAVAILABLE,
            message: "draining".into(),
        }
        .into_response()
    } else {
        ok_json(json!({"ready": true}))
    }
}

fn spec_json(s: &TensorSpec) -> Value {
    json!({"name": s.name, "datatype": s.datatype.name(), "shape": s.shape})
}

/// The model metadata object of the protocol.
pub fn model_metadata(m: &Model) -> Value {
    json!({
        "name": m.name(),
        "versions": ["1"],
        "platform": "onnx",
        "inputs": m.inputs().iter().map(spec_json).collect::<Vec<_>>(),
        "outputs": m.outputs().iter().map(spec_json).collect::<Vec<_>>(),
    })
}

/// `{"models": [metadata of each model, by name]}`.
async fn model_index(State(app): State<AppState>) -> Response {
    let mut models: Vec<&std::sync::Arc<Model>> = app.models().iter().collect();
    models.sort_by(|a, b| a.name().cmp(b.name()));
    ok_json(json!({"models": models.into_iter().map(|m| model_metadata(m)).collect::<Vec<_>>()}))
}

async fn model_meta(State(app): State<AppState>, Path(name): Path<String>) -> Response {
    match app.models().get(&name) {
        Some(m) => ok_json(model_metadata(m)),
        None => unknown_model(&name).into_response(),
    }
}

async fn model_ready(State(app): State<AppState>, Path(name): Path<String>) -> Response {
    match app.models().get(&name) {
        Some(_) => ok_json(json!({"name": name, "ready": true})),
        None => unknown_model(&name).into_response(),
    }
}

#[derive(Deserialize)]
struct InferRequest {
    #[serde(default)]
    id: Option<String>,
    #[serde(default)]
    parameters: Option<Map<String, Value>>,
    inputs: Vec<InputTensor>,
    #[serde(default)]
    outputs: Option<Vec<RequestedOutput>>,
}

#[derive(Deserialize)]
struct InputTensor {
    name: String,
    shape: Vec<i64>,
    datatype: String,
    #[serde(default)]
    parameters: Option<Map<String, Value>>,
    #[serde(default)]
    data: Option<Value>,
}

#[derive(Deserialize)]
struct RequestedOutput {
    name: String,
    #[serde(default)]
    parameters: Option<Map<String, Value>>,
}

fn param<'a>(p: &'a Option<Map<String, Value>>, key: &str) -> Option<&'a Value> {
    p.as_ref().and_then(|m| m.get(key))
}

fn flatten<'a>(v: &'a Value, out: &mut Vec<&'a Value>) {
    match v {
        Value::Array(items) => items.iter().for_each(|i| flatten(i, out)),
        other => out.push(other),
    }
}

/// JSON elements as a tensor of `dt`.
fn from_json(name: &str, dt: DataType, data: &Value) -> Result<TensorData, V2Error> {
    let mut flat = Vec::new();
    flatten(data, &mut flat);
    let bad = |i: usize| V2Error::bad(format!("input {name:?}: element {i} is not a {dt} value"));
    fn ints<T: TryFrom<i64>>(
        flat: &[&Value],
        bad: impl Fn(usize) -> V2Error,
    ) -> Result<Vec<T>, V2Error> {
        flat.iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_i64()
                    .and_then(|x| T::try_from(x).ok())
                    .ok_or_else(|| bad(i))
            })
            .collect()
    }
    Ok(match dt {
        DataType::Fp32 => TensorData::Fp32(
            flat.iter()
                .enumerate()
                .map(|(i, v)| v.as_f64().map(|x| x as f32).ok_or_else(|| bad(i)))
                .collect::<Result<_, _>>()?,
        ),
        DataType::Fp64 => TensorData::Fp64(
            flat.iter()
                .enumerate()
                .map(|(i, v)| v.as_f64().ok_or_else(|| bad(i)))
                .collect::<Result<_, _>>()?,
        ),
        DataType::Bool => TensorData::Bool(
            flat.iter()
                .enumerate()
                .map(|(i, v)| v.as_bool().ok_or_else(|| bad(i)))
                .collect::<Result<_, _>>()?,
        ),
        DataType::Uint8 => TensorData::Uint8(ints(&flat, bad)?),
        DataType::Int8 => TensorData::Int8(ints(&flat, bad)?),
        DataType::Int32 => TensorData::Int32(ints(&flat, bad)?),
        DataType::Int64 => TensorData::Int64(ints(&flat, bad)?),
    })
}

fn to_json(d: &TensorData) -> Value {
    match d {
        TensorData::Bool(v) => json!(v),
        TensorData::Uint8(v) => json!(v),
        TensorData::Int8(v) => json!(v),
        TensorData::Int32(v) => json!(v),
        TensorData::Int64(v) => json!(v),
        // Non-finite floats have no JSON form: they become null.
        TensorData::Fp32(v) => Value::Array(
            v.iter()
                .map(|x| {
                    serde_json::Number::from_f64(f64::from(*x)).map_or(Value::Null, Value::Number)
                })
                .collect(),
        ),
        TensorData::Fp64(v) => Value::Array(
            v.iter()
                .map(|x| serde_json::Number::from_f64(*x).map_or(Value::Null, Value::Number))
                .collect(),
        ),
    }
}

/// The body's JSON part and binary rest, split by `Inference-Header-Content-Length`.
fn split_body<'a>(headers: &HeaderMap, body: &'a [u8]) -> Result<(&'a [u8], &'a [u8]), V2Error> {
    let Some(v) = headers.get(HEADER_LENGTH) else {
        return Ok((body, &[]));
    };
    let n: usize = v
        .to_str()
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .ok_or_else(|| {
            V2Error::bad("Inference-Header-Content-Length must be a whole number of bytes")
        })?;
    if n > body.len() {
        return Err(V2Error::bad(format!(
            "Inference-Header-Content-Length is {n} but the body has {} bytes",
            body.len()
        )));
    }
    Ok(body.split_at(n))
}

/// What a finished inference sends: the JSON header and the binary outputs after it.
struct InferAnswer {
    json: Vec<u8>,
    binary: Option<Vec<u8>>,
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Parses, checks, runs and encodes one inference request (on a pool worker).
fn run_infer(
    model: &Model,
    headers: &HeaderMap,
    body: &[u8],
    t: &mut Timings,
) -> Result<InferAnswer, V2Error> {
    let start = Instant::now();
    let (head, mut rest) = split_body(headers, body)?;
    let req: InferRequest = serde_json::from_slice(head)
        .map_err(|e| V2Error::bad(format!("malformed inference request: {e}")))?;
    let mut inputs = Vec::with_capacity(req.inputs.len());
    for i in &req.inputs {
        let dt = DataType::from_name(&i.datatype).ok_or_else(|| {
            V2Error::bad(format!(
                "input {:?}: datatype {:?} is not supported (supported: {})",
                i.name,
                i.datatype,
                DataType::ALL.map(|d| d.name()).join(", ")
            ))
        })?;
        let shape: Vec<usize> = i
            .shape
            .iter()
            .map(|d| usize::try_from(*d))
            .collect::<Result<_, _>>()
            .map_err(|_| {
                V2Error::bad(format!(
                    "input {:?}: shape {:?} has a negative dimension",
                    i.name, i.shape
                ))
            })?;
        // Datatype, shape and size first: a mismatch is reported before any data is read.
        if let Some(spec) = model.inputs().iter().find(|s| s.name == i.name) {
            if dt != spec.datatype {
                return Err(InferError::Datatype {
                    name: i.name.clone(),
                    expected: spec.datatype,
                    received: dt,
                }
                .into());
            }
            if !shape_fits(spec, &shape) {
                return Err(InferError::Shape {
                    name: i.name.clone(),
                    expected: spec.shape.clone(),
                    received: shape,
                }
                .into());
            }
        }
        let elements = shape
            .iter()
            .try_fold(1usize, |a, d| a.checked_mul(*d))
            .filter(|n| *n <= MAX_ELEMENTS)
            .ok_or_else(|| {
                V2Error::bad(format!(
                    "input {:?}: shape {:?} exceeds the limit of {MAX_ELEMENTS} elements",
                    i.name, shape
                ))
            })?;
        let data = match (param(&i.parameters, "binary_data_size"), &i.data) {
            (Some(size), _) => {
                let size = size
                    .as_u64()
                    .and_then(|s| usize::try_from(s).ok())
                    .ok_or_else(|| {
                        V2Error::bad(format!(
                            "input {:?}: binary_data_size must be a whole number",
                            i.name
                        ))
                    })?;
                if size > rest.len() {
                    return Err(V2Error::bad(format!(
                        "input {:?}: binary_data_size {size} exceeds the {} bytes left in the body",
                        i.name,
                        rest.len()
                    )));
                }
                let (mine, after) = rest.split_at(size);
                rest = after;
                TensorData::from_le_bytes(dt, mine).ok_or_else(|| {
                    V2Error::bad(format!(
                        "input {:?}: {size} bytes are not a whole number of {dt} elements",
                        i.name
                    ))
                })?
            }
            (None, Some(data)) => from_json(&i.name, dt, data)?,
            (None, None) => {
                return Err(V2Error::bad(format!(
                    "input {:?} has neither data nor parameters.binary_data_size",
                    i.name
                )));
            }
        };
        if data.len() != elements {
            return Err(V2Error::bad(format!(
                "input {:?}: shape {:?} needs {elements} elements, received {}",
                i.name,
                shape,
                data.len()
            )));
        }
        inputs.push((i.name.clone(), HostTensor { shape, data }));
    }
    if !rest.is_empty() {
        return Err(V2Error::bad(format!(
            "{} bytes after the inputs' binary data",
            rest.len()
        )));
    }
    let all_binary = param(&req.parameters, "binary_data_output")
        .and_then(Value::as_bool)
        .unwrap_or(false);
    let wanted: Vec<(usize, bool)> = match &req.outputs {
        Some(outs) if !outs.is_empty() => outs
            .iter()
            .map(|o| {
                let binary = param(&o.parameters, "binary_data")
                    .and_then(Value::as_bool)
                    .unwrap_or(all_binary);
                model.output_index(&o.name).map(|i| (i, binary))
            })
            .collect::<Result<_, _>>()?,
        _ => (0..model.outputs().len())
            .map(|i| (i, all_binary))
            .collect(),
    };
    let checked = model.check_inputs(inputs)?;
    t.decode += ms(start.elapsed());
    let k = Instant::now();
    let outputs = model.run(&checked)?;
    t.kernel += ms(k.elapsed());
    let e = Instant::now();
    let mut binary = Vec::new();
    let mut any_binary = false;
    let outs: Vec<Value> = wanted
        .iter()
        .map(|(i, as_binary)| {
            let spec = &model.outputs()[*i];
            let o = &outputs[*i];
            let mut v =
                json!({"name": spec.name, "datatype": o.data.datatype().name(), "shape": o.shape});
            if *as_binary {
                let bytes = o.data.to_le_bytes();
                v["parameters"] = json!({"binary_data_size": bytes.len()});
                binary.extend_from_slice(&bytes);
                any_binary = true;
            } else {
                v["data"] = to_json(&o.data);
            }
            v
        })
        .collect();
    let mut answer = json!({"model_name": model.name(), "model_version": "1", "outputs": outs});
    if let Some(id) = req.id {
        answer["id"] = Value::String(id);
    }
    let json = serde_json::to_vec(&answer).map_err(|e| V2Error {
        status: StatusCode::INTERNAL_SERVER_ERROR,
        message: format!("serialising the answer: {e}"),
    })?;
    t.encode += ms(e.elapsed());
    Ok(InferAnswer {
        json,
        binary: any_binary.then_some(binary),
    })
}

fn shape_fits(spec: &TensorSpec, shape: &[usize]) -> bool {
    shape.len() == spec.shape.len()
        && spec
            .shape
            .iter()
            .zip(shape)
            .all(|(e, g)| if *e < 0 { *g >= 1 } else { *e as usize == *g })
}

async fn infer(
    State(app): State<AppState>,
    Path(name): Path<String>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let Some(model) = app.models().get(&name).cloned() else {
        return unknown_model(&name).into_response();
    };
    let body = match body {
        Ok(b) => b,
        Err(rej) => {
            let e = body_rejection(rej, app.config().max_body_bytes);
            return V2Error {
                status: e.status,
                message: e.detail,
            }
            .into_response();
        }
    };
    let submitted = app.pool().submit(app.config().deadline, move |job| {
        let mut t = Timings {
            queue: ms(job.queued),
            ..Timings::default()
        };
        let r = run_infer(&model, &headers, &body, &mut t);
        (r, t)
    });
    let handle = match submitted {
        Ok(h) => h,
        Err(SubmitError::QueueFull) => {
            return V2Error {
                status: StatusCode::SERVICE_UNAVAILABLE,
                message: "all workers are busy and the queue is full; retry later".into(),
            }
            .into_response();
        }
        Err(SubmitError::Closed) => {
            return V2Error {
                status: StatusCode::SERVICE_UNAVAILABLE,
                message: "the service is shutting down".into(),
            }
            .into_response();
        }
    };
    let (result, timings) = match handle.wait().await {
        Ok(v) => v,
        Err(JobError::DeadlineExceeded) => {
            return V2Error {
                status: StatusCode::GATEWAY_TIMEOUT,
                message: format!(
                    "the job ran past its deadline of {} ms and was cancelled",
                    app.config().deadline.as_millis()
                ),
            }
            .into_response();
        }
        Err(JobError::Panicked(msg)) => {
            tracing::error!(model = %name, panic = %msg, "inference panicked");
            return V2Error {
                status: StatusCode::INTERNAL_SERVER_ERROR,
                message: "internal error while running the model".into(),
            }
            .into_response();
        }
    };
    let mut resp = match result {
        Ok(InferAnswer { json, binary: None }) => ok_json_bytes(json),
        Ok(InferAnswer {
            json,
            binary: Some(bin),
        }) => {
            let n = json.len();
            let mut body = json;
            body.extend_from_slice(&bin);
            let mut r = body.into_response();
            r.headers_mut().insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/octet-stream"),
            );
            r.headers_mut()
                .insert(HEADER_LENGTH, HeaderValue::from(n as u64));
            r
        }
        Err(e) => e.into_response(),
    };
    if let Ok(v) = HeaderValue::from_str(&timings.header()) {
        resp.headers_mut().insert("server-timing", v);
    }
    resp
}

fn ok_json_bytes(body: Vec<u8>) -> Response {
    let mut r = body.into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    r
}

fn error_answer(description: &str) -> Value {
    json!({"description": description, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/V2Error"}}}})
}

fn problem(description: &str) -> Value {
    json!({"description": description, "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}})
}

/// The component schemas of the `/v2` routes.
pub fn document_schemas() -> Vec<(String, Value)> {
    let tensor_meta = json!({
        "type": "object",
        "required": ["name", "datatype", "shape"],
        "properties": {
            "name": {"type": "string"},
            "datatype": {"type": "string", "description": "BOOL, UINT8, INT8, INT32, INT64, FP32 or FP64"},
            "shape": {"type": "array", "items": {"type": "integer"}, "description": "-1 for a free dimension"}
        }
    });
    vec![
        (
            "V2Error".into(),
            json!({
                "type": "object", "required": ["error"],
                "properties": {"error": {"type": "string", "description": "What went wrong (for a mismatch: the expected and the received shape or datatype)"}}
            }),
        ),
        ("V2TensorMetadata".into(), tensor_meta),
        (
            "V2ServerMetadata".into(),
            json!({
                "type": "object", "required": ["name", "version", "extensions"],
                "properties": {"name": {"type": "string"}, "version": {"type": "string"}, "extensions": {"type": "array", "items": {"type": "string"}}}
            }),
        ),
        (
            "V2ModelMetadata".into(),
            json!({
                "type": "object", "required": ["name", "versions", "platform", "inputs", "outputs"],
                "properties": {
                    "name": {"type": "string"},
                    "versions": {"type": "array", "items": {"type": "string"}},
                    "platform": {"type": "string"},
                    "inputs": {"type": "array", "items": {"$ref": "#/components/schemas/V2TensorMetadata"}},
                    "outputs": {"type": "array", "items": {"$ref": "#/components/schemas/V2TensorMetadata"}}
                }
            }),
        ),
        (
            "V2InferInput".into(),
            json!({
                "type": "object", "required": ["name", "shape", "datatype"],
                "properties": {
                    "name": {"type": "string"},
                    "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
                    "datatype": {"type": "string", "description": "BOOL, UINT8, INT8, INT32, INT64, FP32 or FP64 (the model's)"},
                    "parameters": {"type": "object", "description": "`binary_data_size`: the input's bytes follow the JSON (binary extension)"},
                    "data": {"type": "array", "description": "Row-major elements, flat or nested (absent with binary_data_size)"}
                }
            }),
        ),
        (
            "V2InferRequestedOutput".into(),
            json!({
                "type": "object", "required": ["name"],
                "properties": {
                    "name": {"type": "string"},
                    "parameters": {"type": "object", "description": "`binary_data: true`: this output's bytes follow the JSON of the answer"}
                }
            }),
        ),
        (
            "V2InferRequest".into(),
            json!({
                "type": "object", "required": ["inputs"],
                "properties": {
                    "id": {"type": "string", "description": "Echoed in the answer"},
                    "parameters": {"type": "object", "description": "`binary_data_output: true`: every output in binary"},
                    "inputs": {"type": "array", "items": {"$ref": "#/components/schemas/V2InferInput"}},
                    "outputs": {"type": "array", "items": {"$ref": "#/components/schemas/V2InferRequestedOutput"}, "description": "The outputs to answer (default: all)"}
                }
            }),
        ),
        (
            "V2InferOutput".into(),
            json!({
                "type": "object", "required": ["name", "shape", "datatype"],
                "properties": {
                    "name": {"type": "string"},
                    "shape": {"type": "array", "items": {"type": "integer"}},
                    "datatype": {"type": "string"},
                    "parameters": {"type": "object", "description": "`binary_data_size` when the output is in binary after the JSON"},
                    "data": {"type": "array", "description": "Row-major elements (non-finite floats are null)"}
                }
            }),
        ),
        (
            "V2InferResponse".into(),
            json!({
                "type": "object", "required": ["model_name", "outputs"],
                "properties": {
                    "model_name": {"type": "string"},
                    "model_version": {"type": "string"},
                    "id": {"type": "string"},
                    "outputs": {"type": "array", "items": {"$ref": "#/components/schemas/V2InferOutput"}}
                }
            }),
        ),
    ]
}

/// The `/v2` path items of the document.
pub fn document_paths() -> Vec<(String, Value)> {
    let name_param = json!([{
        "name": "name", "in": "path", "required": true,
        "description": "Model name: `digits`, `denoise`, or a model from `--models DIR`",
        "schema": {"type": "string"}, "example": "digits"
    }]);
    let keyed = |mut op: Value| {
        op["security"] = json!([{}, {"bearer": []}]);
        op["responses"]["401"] =
            problem("The service has API keys and the request sent none or an unknown one");
        op["responses"]["429"] = problem("The API key's rate limit is reached");
        op
    };
    let ok = |desc: &str, schema: Value| json!({"description": desc, "content": {"application/json": {"schema": schema}}});
    let sref = |n: &str| json!({"$ref": format!("#/components/schemas/{n}")});
    let flag = |key: &str| json!({"type": "object", "required": [key], "properties": {key: {"type": "boolean"}}});
    let example = json!({
        "id": "example-1",
        "inputs": [{"name": "input", "shape": [1, 1, 8, 8], "datatype": "FP32", "data": [
            0.0, 0.0, 0.3125, 0.8125, 0.5625, 0.0625, 0.0, 0.0,
            0.0, 0.0, 0.8125, 0.9375, 0.625, 0.9375, 0.3125, 0.0,
            0.0, 0.1875, 0.9375, 0.125, 0.0, 0.6875, 0.5, 0.0,
            0.0, 0.25, 0.75, 0.0, 0.0, 0.5, 0.5, 0.0,
            0.0, 0.3125, 0.5, 0.0, 0.0, 0.5625, 0.5, 0.0,
            0.0, 0.25, 0.6875, 0.0, 0.0625, 0.75, 0.4375, 0.0,
            0.0, 0.125, 0.875, 0.3125, 0.625, 0.75, 0.0, 0.0,
            0.0, 0.0, 0.375, 0.8125, 0.625, 0.0, 0.0, 0.0]}],
        "outputs": [{"name": "probabilities"}]
    });
    let mut out = Vec::new();
    for (path, method, summary) in ROUTES {
        let op = match *path {
            "/v2" => keyed(
                json!({"responses": {"200": ok("Server metadata", sref("V2ServerMetadata"))}}),
            ),
            "/v2/health/live" => json!({"responses": {"200": ok("Live", flag("live"))}}),
            "/v2/health/ready" => json!({"responses": {
                "200": ok("Ready", flag("ready")),
                "503": error_answer("Draining")
            }}),
            "/v2/models" => json!({"responses": {"200": ok("Every model served, by name", json!({
                "type": "object", "required": ["models"],
                "properties": {"models": {"type": "array", "items": sref("V2ModelMetadata")}}
            }))}}),
            "/v2/models/{name}" => keyed(json!({"parameters": name_param, "responses": {
                "200": ok("Model metadata", sref("V2ModelMetadata")),
                "404": error_answer("Unknown model")
            }})),
            "/v2/models/{name}/ready" => keyed(json!({"parameters": name_param, "responses": {
                "200": ok("The model is loaded", json!({"type": "object", "required": ["name", "ready"], "properties": {"name": {"type": "string"}, "ready": {"type": "boolean"}}})),
                "404": error_answer("Unknown model")
            }})),
            "/v2/models/{name}/infer" => {
                let mut params = name_param.clone();
                params.as_array_mut().expect("array").push(json!({
                    "name": "Inference-Header-Content-Length", "in": "header", "required": false,
                    "description": "Binary tensor extension: the body's first N bytes are the JSON request, the inputs' binary data follows",
                    "schema": {"type": "integer", "minimum": 0}
                }));
                keyed(json!({
                    "description": "Open Inference Protocol inference with Triton's binary tensor extension. JSON `data` is row-major (flat or nested). With the header `Inference-Header-Content-Length: N` the first N bytes are the JSON request and each input with `parameters.binary_data_size: S` takes the next S bytes (little-endian, row-major). Outputs requested with `parameters.binary_data: true` (or all, with the request's `parameters.binary_data_output: true`) are sent the same way: the answer is `application/octet-stream`, its `Inference-Header-Content-Length` gives the JSON's length and each such output carries `parameters.binary_data_size`. Runs on the worker pool with the service's deadline.",
                    "parameters": params,
                    "requestBody": {"required": true, "content": {"application/json": {"schema": sref("V2InferRequest"), "example": example}}},
                    "responses": {
                        "200": {
                            "description": "Outputs (JSON, or JSON then binary outputs)",
                            "headers": {
                                "Server-Timing": {"$ref": "#/components/headers/ServerTiming"},
                                "Inference-Header-Content-Length": {"schema": {"type": "integer"}, "description": "Length of the JSON part when binary outputs follow it"}
                            },
                            "content": {
                                "application/json": {"schema": sref("V2InferResponse")},
                                "application/octet-stream": {"schema": {"type": "string", "contentMediaType": "application/octet-stream"}}
                            }
                        },
                        "400": error_answer("Malformed request, or a shape or datatype that does not match the model's (the message states both)"),
                        "404": error_answer("Unknown model"),
                        "408": error_answer("The body did not arrive within the body read timeout"),
                        "413": error_answer("Body over the size limit"),
                        "503": error_answer("The job queue is full"),
                        "504": error_answer("The job ran past its deadline")
                    }
                }))
            }
            other => unreachable!("no document for {other}"),
        };
        let mut op = op;
        op["summary"] = json!(summary);
        op["tags"] = json!(["v2"]);
        op["operationId"] = json!(format!("{method}{}", path.replace(['/', '{', '}'], "_")));
        out.push((path.to_string(), json!({ *method: op })));
    }
    out
}

//! The inference engine: ONNX models loaded with `tract-onnx`, optimised once into a runnable
//! plan that every pool worker shares (`Arc`), and the tensors that go in and out.
//!
//! - [`Model::from_onnx`] parses the graph, reads its inputs and outputs (names, datatypes,
//!   shapes; a symbolic dimension such as a free batch is `-1` in [`TensorSpec::shape`]), then
//!   declutters and optimises it into a runnable plan that keeps symbolic dimensions symbolic,
//!   so one plan runs any batch (and, for fully convolutional models, any image size).
//! - Plans per concrete shape ([`PlanCache`]): a symbolic plan resolves its symbols and sizes
//!   its ops at every run, which costs more than the whole of a small model's arithmetic. So
//!   the second time a model sees the same input shapes, it binds the symbols to those sizes in
//!   the decluttered graph, optimises that into a concrete plan and keeps it (at most
//!   [`PLAN_CACHE`] shapes per model, the least recently used dropped); later runs of that shape
//!   use it. Run states (tract's per-run scratch) are kept idle beside each plan and reused
//!   rather than rebuilt per call. A shape seen once runs on the symbolic plan, so a stream of
//!   one-off image sizes never pays for optimisation.
//! - [`Model::run`] checks every input against the declared datatype and shape (concrete
//!   dimensions must match, symbolic ones take any size >= 1) before anything runs; a mismatch
//!   is an [`InferError`] that states the expected and the received shape or datatype.
//! - [`Registry`]: the built-in models ([`builtins`], embedded from the repository's `models/`
//!   folder, optimised once per process) plus `DIR/<name>.onnx` from `--models DIR`, each with
//!   optional `DIR/<name>.json` metadata ([`ModelMeta`]: kind, labels, preprocessing) used by
//!   `/v1/infer/{model}`.
//!
//! Like the kernels this layer knows nothing of HTTP; a run is one synchronous call on a pool
//! worker. tract does not poll a stop flag inside a run, so a model's cost bounds how late a
//! deadline is noticed (the built-ins take milliseconds).
//!
//! Tests: `tests/infer_models.rs` (tract within 1e-4 of onnxruntime on a reference model, the
//! input checks, the built-in models' recorded metrics).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex, OnceLock};

use serde::{Deserialize, Serialize};
use tract_onnx::prelude::*;

use crate::kernels::range::Range;

pub mod image;

/// `/v1/infer` `k`: how many of the best labels are answered.
pub const TOP_K: Range = Range::int(1, 1000);

/// Largest number of elements in one input tensor (checked before decoding or running).
pub const MAX_ELEMENTS: usize = 1 << 26;

/// Concrete plans kept per model (one per distinct list of input shapes).
pub const PLAN_CACHE: usize = 8;

/// Idle run states kept per plan (about the number of workers running one model at once).
const IDLE_STATES: usize = 4;

/// Shapes remembered as seen once (a second sighting builds a concrete plan).
const SEEN_ONCE: usize = 32;

/// A tensor datatype, spelled as the Open Inference Protocol spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// `BOOL` (one byte, 0 or 1).
    Bool,
    /// `UINT8`.
    Uint8,
    /// `INT8`.
    Int8,
    /// `INT32`.
    Int32,
    /// `INT64`.
    Int64,
    /// `FP32`.
    Fp32,
    /// `FP64`.
    Fp64,
}

impl DataType {
    /// Every supported datatype.
    pub const ALL: [DataType; 7] = [
        DataType::Bool,
        DataType::Uint8,
        DataType::Int8,
        DataType::Int32,
        DataType::Int64,
        DataType::Fp32,
        DataType::Fp64,
    ];

    /// The protocol's name (`FP32`, ...).
    pub fn name(self) -> &'static str {
        match self {
            DataType::Bool => "BOOL",
            DataType::Uint8 => "UINT8",
            DataType::Int8 => "INT8",
            DataType::Int32 => "INT32",
            DataType::Int64 => "INT64",
            DataType::Fp32 => "FP32",
            DataType::Fp64 => "FP64",
        }
    }

    /// The datatype called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.name() == name)
    }

    /// Bytes per element in the binary tensor encoding (little-endian, row-major).
    pub fn size(self) -> usize {
        match self {
            DataType::Bool | DataType::Uint8 | DataType::Int8 => 1,
            DataType::Int32 | DataType::Fp32 => 4,
            DataType::Int64 | DataType::Fp64 => 8,
        }
    }

    fn from_datum(dt: DatumType) -> Option<Self> {
        Some(match dt {
            DatumType::Bool => DataType::Bool,
            DatumType::U8 => DataType::Uint8,
            DatumType::I8 => DataType::Int8,
            DatumType::I32 => DataType::Int32,
            DatumType::I64 => DataType::Int64,
            DatumType::F32 => DataType::Fp32,
            DatumType::F64 => DataType::Fp64,
            _ => return None,
        })
    }
}

impl std::fmt::Display for DataType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The elements of a tensor, row-major.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    /// `BOOL`.
    Bool(Vec<bool>),
    /// `UINT8`.
    Uint8(Vec<u8>),
    /// `INT8`.
    Int8(Vec<i8>),
    /// `INT32`.
    Int32(Vec<i32>),
    /// `INT64`.
    Int64(Vec<i64>),
    /// `FP32`.
    Fp32(Vec<f32>),
    /// `FP64`.
    Fp64(Vec<f64>),
}

impl TensorData {
    /// The datatype.
    pub fn datatype(&self) -> DataType {
        match self {
            TensorData::Bool(_) => DataType::Bool,
            TensorData::Uint8(_) => DataType::Uint8,
            TensorData::Int8(_) => DataType::Int8,
            TensorData::Int32(_) => DataType::Int32,
            TensorData::Int64(_) => DataType::Int64,
            TensorData::Fp32(_) => DataType::Fp32,
            TensorData::Fp64(_) => DataType::Fp64,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            TensorData::Bool(v) => v.len(),
            TensorData::Uint8(v) => v.len(),
            TensorData::Int8(v) => v.len(),
            TensorData::Int32(v) => v.len(),
            TensorData::Int64(v) => v.len(),
            TensorData::Fp32(v) => v.len(),
            TensorData::Fp64(v) => v.len(),
        }
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Little-endian bytes (the binary tensor extension's layout).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        fn cat<T: Copy, const N: usize>(v: &[T], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
            let mut out = Vec::with_capacity(v.len() * N);
            for x in v {
                out.extend_from_slice(&f(*x));
            }
            out
        }
        match self {
            TensorData::Bool(v) => v.iter().map(|b| u8::from(*b)).collect(),
            TensorData::Uint8(v) => v.clone(),
            TensorData::Int8(v) => v.iter().map(|x| *x as u8).collect(),
            TensorData::Int32(v) => cat(v, i32::to_le_bytes),
            TensorData::Int64(v) => cat(v, i64::to_le_bytes),
            TensorData::Fp32(v) => cat(v, f32::to_le_bytes),
            TensorData::Fp64(v) => cat(v, f64::to_le_bytes),
        }
    }

    /// Reads `bytes` (little-endian, `dt.size()` bytes per element); `None` when the length is
    /// not a multiple of the element size or a `BOOL` byte is neither 0 nor 1.
    pub fn from_le_bytes(dt: DataType, bytes: &[u8]) -> Option<Self> {
        if !bytes.len().is_multiple_of(dt.size()) {
            return None;
        }
        fn split<T, const N: usize>(b: &[u8], f: impl Fn([u8; N]) -> T) -> Vec<T> {
            b.chunks_exact(N)
                .map(|c| f(c.try_into().expect("chunk of N bytes")))
                .collect()
        }
        Some(match dt {
            DataType::Bool => TensorData::Bool(
                bytes
                    .iter()
                    .map(|b| match b {
                        0 => Some(false),
                        1 => Some(true),
                        _ => None,
                    })
                    .collect::<Option<_>>()?,
            ),
            DataType::Uint8 => TensorData::Uint8(bytes.to_vec()),
            DataType::Int8 => TensorData::Int8(bytes.iter().map(|b| *b as i8).collect()),
            DataType::Int32 => TensorData::Int32(split(bytes, i32::from_le_bytes)),
            DataType::Int64 => TensorData::Int64(split(bytes, i64::from_le_bytes)),
            DataType::Fp32 => TensorData::Fp32(split(bytes, f32::from_le_bytes)),
            DataType::Fp64 => TensorData::Fp64(split(bytes, f64::from_le_bytes)),
        })
    }
}

/// A tensor on the host: shape and row-major elements.
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    /// Dimensions.
    pub shape: Vec<usize>,
    /// Elements (`shape.iter().product()` of them).
    pub data: TensorData,
}

impl HostTensor {
    fn to_tract(&self) -> TractResult<Tensor> {
        let s = &self.shape;
        Ok(match &self.data {
            TensorData::Bool(v) => Tensor::from_shape(s, v)?,
            TensorData::Uint8(v) => Tensor::from_shape(s, v)?,
            TensorData::Int8(v) => Tensor::from_shape(s, v)?,
            TensorData::Int32(v) => Tensor::from_shape(s, v)?,
            TensorData::Int64(v) => Tensor::from_shape(s, v)?,
            TensorData::Fp32(v) => Tensor::from_shape(s, v)?,
            TensorData::Fp64(v) => Tensor::from_shape(s, v)?,
        })
    }

    fn from_tract(t: &Tensor) -> Result<Self, InferError> {
        fn elements<D: Datum + Clone>(t: &Tensor) -> TractResult<Vec<D>> {
            Ok(t.try_as_plain_ram()?.as_slice::<D>()?.to_vec())
        }
        let shape = t.shape().to_vec();
        let unsupported = || {
            InferError::Engine(format!(
                "the model produced a {:?} tensor, which this server does not send",
                t.datum_type()
            ))
        };
        let dt = DataType::from_datum(t.datum_type()).ok_or_else(unsupported)?;
        let map = |e: TractError| InferError::Engine(e.to_string());
        let data = match dt {
            DataType::Bool => TensorData::Bool(elements::<bool>(t).map_err(map)?),
            DataType::Uint8 => TensorData::Uint8(elements::<u8>(t).map_err(map)?),
            DataType::Int8 => TensorData::Int8(elements::<i8>(t).map_err(map)?),
            DataType::Int32 => TensorData::Int32(elements::<i32>(t).map_err(map)?),
            DataType::Int64 => TensorData::Int64(elements::<i64>(t).map_err(map)?),
            DataType::Fp32 => TensorData::Fp32(elements::<f32>(t).map_err(map)?),
            DataType::Fp64 => TensorData::Fp64(elements::<f64>(t).map_err(map)?),
        };
        Ok(HostTensor { shape, data })
    }
}

/// A model input or output as the graph declares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// Name in the graph.
    pub name: String,
    /// Datatype.
    pub datatype: DataType,
    /// Dimensions; `-1` for a symbolic one (any size).
    pub shape: Vec<i64>,
}

/// Why a model could not be loaded or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InferError {
    /// The file is not a model this engine can load.
    #[error("cannot load the model: {0}")]
    Load(String),
    /// An input the model does not have.
    #[error("the model has no input named {name:?}; its inputs are {expected:?}")]
    UnknownInput {
        /// The name given.
        name: String,
        /// The model's inputs.
        expected: Vec<String>,
    },
    /// An input given twice.
    #[error("input {0:?} is given twice")]
    DuplicateInput(String),
    /// A model input that was not given.
    #[error("input {0:?} is missing")]
    MissingInput(String),
    /// An output the model does not have.
    #[error("the model has no output named {name:?}; its outputs are {expected:?}")]
    UnknownOutput {
        /// The name asked for.
        name: String,
        /// The model's outputs.
        expected: Vec<String>,
    },
    /// Datatype mismatch.
    #[error("input {name:?}: expected datatype {expected}, received {received}")]
    Datatype {
        /// The input.
        name: String,
        /// Declared.
        expected: DataType,
        /// Given.
        received: DataType,
    },
    /// Shape mismatch (`-1` in `expected` is a free dimension).
    #[error("input {name:?}: expected shape {expected:?}, received {received:?}")]
    Shape {
        /// The input.
        name: String,
        /// Declared.
        expected: Vec<i64>,
        /// Given.
        received: Vec<usize>,
    },
    /// Too many elements.
    #[error("input {name:?}: {elements} elements exceed the limit of {limit}")]
    TooLarge {
        /// The input.
        name: String,
        /// Given.
        elements: usize,
        /// [`MAX_ELEMENTS`].
        limit: usize,
    },
    /// The engine refused the input or failed while running.
    #[error("the model could not run on this input: {0}")]
    Engine(String),
}

/// What `/v1/infer/{model}` does with a model: classification or image-to-image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// Output: one score per label (`top: [{label, score}]`).
    Classification,
    /// Output: an image `[1, C, H, W]`.
    Image,
}

/// How an image is resampled to the model's input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ResizeRule {
    /// Pixel-area averaging (OpenCV INTER_AREA; linear when growing).
    #[default]
    Area,
    /// Bilinear (OpenCV INTER_LINEAR).
    Bilinear,
}

/// Colour handling before the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ColorRule {
    /// One channel: the mean of R, G, B.
    Gray,
    /// Three channels R, G, B (a gray image is repeated).
    Rgb,
}

/// The preprocessing `/v1/infer/{model}` applies, in order: colour, resize to
/// `width x height` (when given; otherwise the image keeps its size), then per channel
/// `x' = (x * scale - mean[c]) / std[c]` (x in the API's 0..1 units), laid out as `[1, C, H, W]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocessing {
    /// Target width (pixels).
    #[serde(default)]
    pub width: Option<usize>,
    /// Target height (pixels).
    #[serde(default)]
    pub height: Option<usize>,
    /// Resampling rule (default `area`).
    #[serde(default)]
    pub resize: ResizeRule,
    /// Colour rule.
    pub color: ColorRule,
    /// Multiplier of the 0..1 samples (e.g. 255 for models trained on bytes; default 1).
    #[serde(default = "one")]
    pub scale: f32,
    /// Per-channel mean subtracted after scaling (one value: every channel; default 0).
    #[serde(default)]
    pub mean: Vec<f32>,
    /// Per-channel divisor (one value: every channel; default 1).
    #[serde(default)]
    pub std: Vec<f32>,
}

fn one() -> f32 {
    1.0
}

/// `<name>.json` beside a model: what `/v1/infer/{model}` needs to know.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
pub struct ModelMeta {
    /// Classification or image-to-image.
    pub kind: ModelKind,
    /// One line.
    #[serde(default)]
    pub description: String,
    /// The image input's name (default: the first input).
    #[serde(default)]
    pub input: Option<String>,
    /// The output used (default: the first output).
    #[serde(default)]
    pub output: Option<String>,
    /// Preprocessing.
    pub preprocessing: Preprocessing,
    /// Class names, one per score (classification; default "0", "1", ...).
    #[serde(default)]
    pub labels: Vec<String>,
    /// Image models: geometric self-ensemble over the first `n` of the eight symmetries of the
    /// pixel grid ([`image::DIHEDRAL`]; 1, 2, 4 or 8; default 1 = the model alone).
    /// `/v1/infer/{model}` then answers the mean of `T_k^-1(f(T_k(x)))` for k < n, which costs
    /// n runs. Needs a fully convolutional model (free height and width, no resize);
    /// `/v2/models/{name}/infer` always runs the model alone.
    #[serde(default = "one_usize", skip_serializing_if = "is_one")]
    pub self_ensemble: usize,
}

fn one_usize() -> usize {
    1
}

fn is_one(n: &usize) -> bool {
    *n == 1
}

/// A loaded model: its declared tensors and the optimised plans shared by every worker.
pub struct Model {
    name: String,
    inputs: Vec<TensorSpec>,
    outputs: Vec<TensorSpec>,
    meta: Option<ModelMeta>,
    /// The graph after decluttering, symbols unbound: what concrete plans are made from.
    decluttered: TypedModel,
    /// Each input dimension's symbol when the dimension is a bare symbol (bindable from a
    /// shape), `None` for a concrete dimension; `None` overall when some dimension is an
    /// expression of symbols (such models always run the symbolic plan).
    symbols: Option<Vec<Vec<Option<Symbol>>>>,
    plan: Arc<TypedRunnableModel>,
    cache: Mutex<PlanCache>,
}

/// A plan and the run states it lends out.
struct Planned {
    plan: Arc<TypedRunnableModel>,
    idle: Vec<TypedSimpleState>,
}

impl Planned {
    fn new(plan: Arc<TypedRunnableModel>) -> Self {
        Self {
            plan,
            idle: Vec::new(),
        }
    }
}

/// A model's plans by input shapes: the symbolic plan's idle states, the concrete plans (most
/// recently used last), and the shapes seen once.
pub struct PlanCache {
    symbolic: Planned,
    concrete: Vec<(Vec<Vec<usize>>, Planned)>,
    seen: Vec<Vec<Vec<usize>>>,
    built: usize,
    /// Set when binding the symbols failed once: the model then keeps to the symbolic plan.
    refused: bool,
}

/// Which plan a run used (for tests and diagnostics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanKind {
    /// The symbolic plan.
    Symbolic,
    /// A plan made for these input shapes.
    Concrete,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("name", &self.name)
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .finish_non_exhaustive()
    }
}

fn spec_of(name: String, fact: &TypedFact) -> Result<TensorSpec, InferError> {
    let datatype = DataType::from_datum(fact.datum_type).ok_or_else(|| {
        InferError::Load(format!(
            "tensor {name:?} has datatype {:?}, which this server does not support",
            fact.datum_type
        ))
    })?;
    let shape = fact
        .shape
        .iter()
        .map(|d| d.to_i64().unwrap_or(-1))
        .collect();
    Ok(TensorSpec {
        name,
        datatype,
        shape,
    })
}

impl Model {
    /// Parses, optimises and plans an ONNX model.
    pub fn from_onnx(
        name: &str,
        bytes: &[u8],
        meta: Option<ModelMeta>,
    ) -> Result<Self, InferError> {
        let load = |e: TractError| InferError::Load(format!("{e:#}"));
        let onnx = tract_onnx::onnx();
        let proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(load)?;
        let graph = proto
            .graph
            .as_ref()
            .ok_or_else(|| InferError::Load("the file has no graph".into()))?;
        let initializers: std::collections::HashSet<&str> =
            graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let input_names: Vec<String> = graph
            .input
            .iter()
            .filter(|i| !initializers.contains(i.name.as_str()))
            .map(|i| i.name.clone())
            .collect();
        let output_names: Vec<String> = graph.output.iter().map(|o| o.name.clone()).collect();
        let decluttered = onnx
            .model_for_proto_model(&proto)
            .and_then(|m| m.into_typed())
            .and_then(|m| m.into_decluttered())
            .map_err(load)?;
        let symbols = decluttered
            .inputs
            .iter()
            .map(|o| {
                let fact = decluttered.outlet_fact(*o)?;
                Ok(fact
                    .shape
                    .iter()
                    .map(|d| match d {
                        TDim::Val(_) => Some(None),
                        TDim::Sym(s) => Some(Some(s.clone())),
                        _ => None,
                    })
                    .collect::<Option<Vec<_>>>())
            })
            .collect::<TractResult<Vec<_>>>()
            .map_err(load)?
            .into_iter()
            .collect::<Option<Vec<_>>>();
        let typed = decluttered.clone().into_optimized().map_err(load)?;
        if typed.inputs.len() != input_names.len() || typed.outputs.len() != output_names.len() {
            return Err(InferError::Load(
                "the optimised graph's inputs or outputs differ from the file's".into(),
            ));
        }
        let inputs = input_names
            .into_iter()
            .zip(&typed.inputs)
            .map(|(n, o)| spec_of(n, typed.outlet_fact(*o).map_err(load)?))
            .collect::<Result<Vec<_>, _>>()?;
        let outputs = output_names
            .into_iter()
            .zip(&typed.outputs)
            .map(|(n, o)| spec_of(n, typed.outlet_fact(*o).map_err(load)?))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(m) = &meta {
            check_meta(name, m, &inputs, &outputs)?;
        }
        let plan = typed.into_runnable().map_err(load)?;
        Ok(Self {
            name: name.to_string(),
            inputs,
            outputs,
            meta,
            decluttered,
            symbols,
            cache: Mutex::new(PlanCache {
                symbolic: Planned::new(plan.clone()),
                concrete: Vec::new(),
                seen: Vec::new(),
                built: 0,
                refused: false,
            }),
            plan,
        })
    }

    /// The plan for inputs of these shapes, concretised for them (the symbols bound to their
    /// sizes before optimisation).
    fn concrete_plan(&self, shapes: &[Vec<usize>]) -> TractResult<Arc<TypedRunnableModel>> {
        let Some(symbols) = &self.symbols else {
            return Err(TractError::msg(
                "the model's input dimensions are not all bare symbols",
            ));
        };
        let mut subs = std::collections::HashMap::new();
        for (syms, shape) in symbols.iter().zip(shapes) {
            for (s, d) in syms.iter().zip(shape) {
                if let Some(s) = s {
                    let v = TDim::Val(*d as i64);
                    if subs
                        .insert(s.clone(), v.clone())
                        .is_some_and(|old| old != v)
                    {
                        return Err(TractError::msg(format!("symbol {s} takes two sizes")));
                    }
                }
            }
        }
        self.decluttered
            .set_symbols(&subs)?
            .into_optimized()?
            .into_runnable()
    }

    /// Takes the plan (and an idle state) for `shapes`, building a concrete plan on the second
    /// sighting of shapes that have none.
    fn checkout(
        &self,
        shapes: &[Vec<usize>],
    ) -> (PlanKind, Arc<TypedRunnableModel>, Option<TypedSimpleState>) {
        let concretisable = self
            .symbols
            .as_ref()
            .is_some_and(|s| s.iter().flatten().any(|d| d.is_some()));
        let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if concretisable && !c.refused {
            if let Some(i) = c.concrete.iter().position(|(k, _)| k == shapes) {
                let entry = c.concrete.remove(i);
                c.concrete.push(entry);
                let p = &mut c.concrete.last_mut().expect("just pushed").1;
                return (PlanKind::Concrete, p.plan.clone(), p.idle.pop());
            }
            if let Some(i) = c.seen.iter().position(|k| k == shapes) {
                c.seen.remove(i);
                drop(c);
                if let Ok(plan) = self.concrete_plan(shapes) {
                    let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
                    if !c.concrete.iter().any(|(k, _)| k == shapes) {
                        if c.concrete.len() >= PLAN_CACHE {
                            c.concrete.remove(0);
                        }
                        c.concrete
                            .push((shapes.to_vec(), Planned::new(plan.clone())));
                        c.built += 1;
                    }
                    return (PlanKind::Concrete, plan, None);
                }
                let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
                c.refused = true;
                return (PlanKind::Symbolic, self.plan.clone(), c.symbolic.idle.pop());
            }
            if c.seen.len() >= SEEN_ONCE {
                c.seen.remove(0);
            }
            c.seen.push(shapes.to_vec());
            return (PlanKind::Symbolic, self.plan.clone(), c.symbolic.idle.pop());
        }
        (PlanKind::Symbolic, self.plan.clone(), c.symbolic.idle.pop())
    }

    /// Gives back a state after a run of `plan` (kept when its plan is still cached and there is
    /// room).
    fn checkin(&self, shapes: &[Vec<usize>], kind: PlanKind, state: TypedSimpleState) {
        let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let slot = match kind {
            PlanKind::Symbolic => Some(&mut c.symbolic),
            PlanKind::Concrete => c
                .concrete
                .iter_mut()
                .find(|(k, _)| k == shapes)
                .map(|(_, p)| p),
        };
        if let Some(p) = slot
            && Arc::ptr_eq(&p.plan, state.plan())
            && p.idle.len() < IDLE_STATES
        {
            p.idle.push(state);
        }
    }

    /// How many concrete plans this model holds now (at most [`PLAN_CACHE`]).
    pub fn plans_cached(&self) -> usize {
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .concrete
            .len()
    }

    /// How many concrete plans this model has built so far (cached or since dropped).
    pub fn plans_built(&self) -> usize {
        self.cache.lock().unwrap_or_else(|e| e.into_inner()).built
    }

    /// The model's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Declared inputs.
    pub fn inputs(&self) -> &[TensorSpec] {
        &self.inputs
    }
    /// Declared outputs.
    pub fn outputs(&self) -> &[TensorSpec] {
        &self.outputs
    }
    /// The metadata for `/v1/infer`, when the model has some.
    pub fn meta(&self) -> Option<&ModelMeta> {
        self.meta.as_ref()
    }

    /// Checks `inputs` (by name, each model input exactly once) against the declared specs;
    /// returns them in the model's input order.
    pub fn check_inputs(
        &self,
        inputs: Vec<(String, HostTensor)>,
    ) -> Result<Vec<HostTensor>, InferError> {
        let mut slots: Vec<Option<HostTensor>> = vec![None; self.inputs.len()];
        for (name, t) in inputs {
            let i = self
                .inputs
                .iter()
                .position(|s| s.name == name)
                .ok_or_else(|| InferError::UnknownInput {
                    name: name.clone(),
                    expected: self.inputs.iter().map(|s| s.name.clone()).collect(),
                })?;
            let spec = &self.inputs[i];
            check_tensor(spec, &t)?;
            if slots[i].is_some() {
                return Err(InferError::DuplicateInput(name));
            }
            slots[i] = Some(t);
        }
        slots
            .into_iter()
            .zip(&self.inputs)
            .map(|(t, s)| t.ok_or_else(|| InferError::MissingInput(s.name.clone())))
            .collect()
    }

    /// Runs the plan on inputs checked by [`Model::check_inputs`] (model order); returns every
    /// output in the model's order.
    pub fn run(&self, inputs: &[HostTensor]) -> Result<Vec<HostTensor>, InferError> {
        self.run_with_plan(inputs).map(|(out, _)| out)
    }

    /// [`Model::run`], also telling which plan ran.
    pub fn run_with_plan(
        &self,
        inputs: &[HostTensor],
    ) -> Result<(Vec<HostTensor>, PlanKind), InferError> {
        let engine = |e: TractError| InferError::Engine(format!("{e:#}"));
        let values: TVec<TValue> = inputs
            .iter()
            .map(|t| t.to_tract().map(|t| t.into_tvalue()))
            .collect::<TractResult<_>>()
            .map_err(engine)?;
        let shapes: Vec<Vec<usize>> = inputs.iter().map(|t| t.shape.clone()).collect();
        let (kind, plan, state) = self.checkout(&shapes);
        let mut state = match state {
            Some(s) => s,
            None => plan.spawn().map_err(engine)?,
        };
        let out = state.run(values).map_err(engine)?;
        self.checkin(&shapes, kind, state);
        let out = out
            .iter()
            .map(|t| HostTensor::from_tract(t))
            .collect::<Result<_, _>>()?;
        Ok((out, kind))
    }

    /// The index of output `name`.
    pub fn output_index(&self, name: &str) -> Result<usize, InferError> {
        self.outputs
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| InferError::UnknownOutput {
                name: name.to_string(),
                expected: self.outputs.iter().map(|s| s.name.clone()).collect(),
            })
    }
}

/// Checks one tensor against its spec: datatype, rank, concrete dimensions, element count.
pub fn check_tensor(spec: &TensorSpec, t: &HostTensor) -> Result<(), InferError> {
    let elements = t.shape.iter().try_fold(1usize, |a, d| a.checked_mul(*d));
    match elements {
        Some(n) if n <= MAX_ELEMENTS => {}
        _ => {
            return Err(InferError::TooLarge {
                name: spec.name.clone(),
                elements: elements.unwrap_or(usize::MAX),
                limit: MAX_ELEMENTS,
            });
        }
    }
    if t.data.datatype() != spec.datatype {
        return Err(InferError::Datatype {
            name: spec.name.clone(),
            expected: spec.datatype,
            received: t.data.datatype(),
        });
    }
    let fits = t.shape.len() == spec.shape.len()
        && spec
            .shape
            .iter()
            .zip(&t.shape)
            .all(|(e, g)| if *e < 0 { *g >= 1 } else { *e as usize == *g });
    if !fits {
        return Err(InferError::Shape {
            name: spec.name.clone(),
            expected: spec.shape.clone(),
            received: t.shape.clone(),
        });
    }
    if elements != Some(t.data.len()) {
        return Err(InferError::Shape {
            name: spec.name.clone(),
            expected: spec.shape.clone(),
            received: t.shape.clone(),
        });
    }
    Ok(())
}

fn check_meta(
    name: &str,
    m: &ModelMeta,
    inputs: &[TensorSpec],
    outputs: &[TensorSpec],
) -> Result<(), InferError> {
    let bad = |why: String| InferError::Load(format!("{name}.json: {why}"));
    let input = match &m.input {
        Some(n) => inputs
            .iter()
            .find(|s| &s.name == n)
            .ok_or_else(|| bad(format!("the model has no input {n:?}")))?,
        None => inputs
            .first()
            .ok_or_else(|| bad("the model has no input".into()))?,
    };
    if let Some(n) = &m.output
        && !outputs.iter().any(|s| &s.name == n)
    {
        return Err(bad(format!("the model has no output {n:?}")));
    }
    if input.shape.len() != 4 || input.datatype != DataType::Fp32 {
        return Err(bad(format!(
            "the image input must be FP32 [N, C, H, W], the model's is {} {:?}",
            input.datatype, input.shape
        )));
    }
    let p = &m.preprocessing;
    let channels = match p.color {
        ColorRule::Gray => 1,
        ColorRule::Rgb => 3,
    };
    if input.shape[1] >= 0 && input.shape[1] != channels {
        return Err(bad(format!(
            "color {:?} makes {channels} channels, the model takes {}",
            p.color, input.shape[1]
        )));
    }
    for (v, what) in [(&p.mean, "mean"), (&p.std, "std")] {
        if !(v.is_empty() || v.len() == 1 || v.len() == channels as usize) {
            return Err(bad(format!("{what} needs 1 or {channels} values")));
        }
    }
    if p.std.iter().any(|s| !(s.is_finite() && *s != 0.0))
        || p.mean.iter().any(|s| !s.is_finite())
        || !(p.scale.is_finite() && p.scale != 0.0)
    {
        return Err(bad(
            "scale, mean and std must be finite, scale and std non-zero".into(),
        ));
    }
    if p.width.is_some() != p.height.is_some() || p.width == Some(0) || p.height == Some(0) {
        return Err(bad("give both width and height (>= 1) or neither".into()));
    }
    if ![1, 2, 4, 8].contains(&m.self_ensemble) {
        return Err(bad(format!(
            "self_ensemble must be 1, 2, 4 or 8, not {}",
            m.self_ensemble
        )));
    }
    if m.self_ensemble > 1
        && (m.kind != ModelKind::Image
            || p.width.is_some()
            || input.shape[2] >= 0
            || input.shape[3] >= 0)
    {
        return Err(bad(
            "self_ensemble needs an image model with free height and width and no resize".into(),
        ));
    }
    Ok(())
}

/// The ONNX file and metadata of each built-in model, from the repository's `models/` folder
/// (made by `python3 training/train.py <name>`).
pub const BUILTIN_FILES: &[(&str, &[u8], &str)] = &[
    (
        "digits",
        include_bytes!("../../models/digits.onnx"),
        include_str!("../../models/digits.json"),
    ),
    (
        "denoise",
        include_bytes!("../../models/denoise.onnx"),
        include_str!("../../models/denoise.json"),
    ),
];

/// The built-in models, loaded and optimised once per process.
pub fn builtins() -> &'static [Arc<Model>] {
    static MODELS: OnceLock<Vec<Arc<Model>>> = OnceLock::new();
    MODELS.get_or_init(|| {
        BUILTIN_FILES
            .iter()
            .map(|(name, bytes, meta)| {
                let meta: ModelMeta = serde_json::from_str(meta)
                    .unwrap_or_else(|e| panic!("models/{name}.json does not parse: {e}"));
                Arc::new(
                    Model::from_onnx(name, bytes, Some(meta))
                        .unwrap_or_else(|e| panic!("built-in model {name}: {e}")),
                )
            })
            .collect()
    })
}

/// The models a server serves, by name.
#[derive(Debug, Default, Clone)]
pub struct Registry {
    models: BTreeMap<String, Arc<Model>>,
}

/// Model names: letters, digits, `_`, `-`, `.`, 1 to 64 characters (they are URL segments).
pub fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'))
}

impl Registry {
    /// Only the built-in models.
    pub fn builtin() -> Self {
        let mut r = Self::default();
        for m in builtins() {
            r.models.insert(m.name().to_string(), m.clone());
        }
        r
    }

    /// The built-ins plus every `DIR/<name>.onnx` (with `DIR/<name>.json` when present); a
    /// model in `dir` replaces a built-in of the same name.
    pub fn with_dir(dir: &Path) -> Result<Self, String> {
        let mut r = Self::builtin();
        let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut paths: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
            .collect();
        paths.sort();
        for p in paths {
            let name = p
                .file_stem()
                .and_then(|s| s.to_str())
                .filter(|s| valid_name(s))
                .ok_or_else(|| {
                    format!("{}: model names are 1-64 of A-Z a-z 0-9 _ - .", p.display())
                })?
                .to_string();
            let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
            let meta_path = p.with_extension("json");
            let meta = match std::fs::read_to_string(&meta_path) {
                Ok(text) => Some(
                    serde_json::from_str::<ModelMeta>(&text)
                        .map_err(|e| format!("{}: {e}", meta_path.display()))?,
                ),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(e) => return Err(format!("{}: {e}", meta_path.display())),
            };
            let model = Model::from_onnx(&name, &bytes, meta)
                .map_err(|e| format!("{}: {e}", p.display()))?;
            r.models.insert(name, Arc::new(model));
        }
        Ok(r)
    }

    /// Adds (or replaces) a model.
    pub fn insert(&mut self, model: Model) {
        self.models
            .insert(model.name().to_string(), Arc::new(model));
    }

    /// The model called `name`.
    pub fn get(&self, name: &str) -> Option<&Arc<Model>> {
        self.models.get(name)
    }

    /// Every model, by name.
    pub fn iter(&self) -> impl Iterator<Item = &Arc<Model>> {
        self.models.values()
    }
}

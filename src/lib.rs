//! Fovea: a computer-vision service.
//!
//! # Layout
//! Data flows one way: `http` decodes and validates -> `jobs` schedules -> `kernels` compute ->
//! `http` encodes.
//!
//! - [`kernels`]: the algorithms; pure synchronous maths on [`kernels::Image`], no HTTP, tokio or
//!   JSON. One module per family (`filter`, `warp`, `features`, `fourier`, `restore`, `color`,
//!   `stereo`, `flow`) over the shared images, paddings (`border`) and instruction-set dispatch
//!   (`cpu`). Could move to its own crate without a change.
//! - [`jobs`]: the worker pool: fixed threads, bounded queue, deadlines with cooperative
//!   cancellation, panic isolation, pool counters.
//! - [`http`]: one router module per family (request/response types, validation, handler), the
//!   image codec, problem+json errors, request ids and logs, metrics and the OpenAPI document.
//! - [`infer`]: the ONNX engine (tract): models loaded and optimised once, tensors in and out,
//!   the preprocessing a model declares.
//! - [`config`]: command-line flags and their environment twins.
//! - [`loadtest`]: the `fovea loadtest` client that drives a running server.

pub mod config;
pub mod http;
pub mod infer;
pub mod jobs;
pub mod kernels;
pub mod loadtest;

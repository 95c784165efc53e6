//! Fovea: a computer-vision service.
//!
//! # Layout
//! Data flows one way: `http` decodes and validates -> `jobs` schedules -> `kernels` compute ->
//! `http` encodes.
//!
//! - [`kernels`]: the algorithms; pure synchronous maths on [`kernels::Image`], no HTTP, tokio or
//!   JSON. Could move to its own crate without a change.
//! - `jobs`: the worker pool: fixed threads, bounded queue, deadlines with cooperative
//!   cancellation, panic isolation, pool metrics.
//! - `http`: one router per family (request/response types, validation, handler), the image
//!   codec, problem+json errors, limits, metrics and the OpenAPI document.
//! - `config`: command-line flags and their environment twins.

pub mod kernels;

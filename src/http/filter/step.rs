//! What a filter route shares with `/v1/pipeline`: its validated kernel call on `f32` images.
//!
//! Each pipeline-capable route keeps its parameters in one `*Options` wire type (its body is
//! `WithImage<XOptions>`); `FilterStep::plan` validates them exactly as the route does and
//! returns the kernel call, so a pipeline step accepts what the route accepts and computes
//! what the route computes on a float image.

use crate::http::codec::ImageKind;
use crate::http::error::ApiError;
use crate::kernels::{Image, KernelError, Stop};

/// A step's kernel call on a float image.
type StepFn = dyn Fn(&Image, Stop<'_>) -> Result<Image, KernelError> + Send + Sync;

/// A validated step: the kernel call and what its output holds.
pub struct StepPlan {
    run: Box<StepFn>,
    /// What the output holds (the pipeline's final encoding follows the last step's kind).
    pub kind: ImageKind,
}

impl StepPlan {
    /// A step whose output is an image in [0, 1] (`png` by default).
    pub fn unit(
        f: impl Fn(&Image, Stop<'_>) -> Result<Image, KernelError> + Send + Sync + 'static,
    ) -> Self {
        Self {
            run: Box::new(f),
            kind: ImageKind::Unit,
        }
    }

    /// A step whose output is a float field (`raw` by default).
    pub fn field(
        f: impl Fn(&Image, Stop<'_>) -> Result<Image, KernelError> + Send + Sync + 'static,
    ) -> Self {
        Self {
            run: Box::new(f),
            kind: ImageKind::Field,
        }
    }

    /// Runs the step.
    pub fn run(&self, img: &Image, stop: Stop<'_>) -> Result<Image, KernelError> {
        (self.run)(img, stop)
    }
}

/// Parameters of a filter route that can run as a pipeline step.
pub trait FilterStep {
    /// Validates the parameters as the route does (errors name the route's fields) and returns
    /// the `f32` kernel call; `max_pixels` bounds the images a step may make.
    fn plan(&self, max_pixels: u64) -> Result<StepPlan, ApiError>;
}

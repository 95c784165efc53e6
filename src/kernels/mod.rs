//! The algorithms: pure, synchronous maths.
//!
//! Nothing in here knows about HTTP, tokio or JSON: a kernel takes [`Image`]s and `*Params`
//! structs and returns a result or a [`KernelError`]. Long kernels take a [`Stop`] and poll it
//! between rows or iterations so the job layer can cancel them at a deadline.
//!
//! One module per family of the course.

pub mod error;
pub mod fft;
pub mod image;
pub mod image8;
pub mod range;
pub mod stop;
#[cfg(test)]
pub(crate) mod testutil;

pub mod color;
pub mod filter;
pub mod flow;
pub mod fourier;
pub mod restore;
pub mod stereo;

pub use error::KernelError;
pub use image::Image;
pub use image8::{AnyImage, Image8};
pub use stop::Stop;

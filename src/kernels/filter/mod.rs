//! Filtering: pixelwise operations, convolution, Gaussian, derivatives and edges, rank filters,
//! morphology, bilateral, Hough transforms, pyramids.

pub mod border;
pub mod convolve;
pub mod derivative;
pub mod edges;
pub mod gaussian;
pub mod separable;
pub mod translate;
pub mod unsharp;

pub use border::Padding;

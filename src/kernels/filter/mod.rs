//! Filtering: pixelwise operations, convolution, Gaussian, derivatives and edges, rank filters,
//! morphology, bilateral, Hough transforms, pyramids.

pub mod border;
pub mod convolve;
pub mod gaussian;
pub mod separable;

pub use border::Padding;

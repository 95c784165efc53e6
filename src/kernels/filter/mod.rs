//! Filtering: pixelwise operations, convolution, Gaussian, derivatives and edges, rank filters,
//! morphology, bilateral, Hough transforms, pyramids.

pub mod border;

pub use border::Padding;
